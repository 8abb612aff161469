"""Matplotlib figures of a learned skill, of a closed-loop rollout and of the correction mode (written to
files, no display)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sctqp.demos.fileio import save_figure

if TYPE_CHECKING:
    from sctqp.cylinder import GeneralizedCylinder
    from sctqp.demos import DemonstrationSet
    from sctqp.sim.loop import Rollout
    from sctqp.skills import Skill

_AXIS_NAMES = ("x", "y", "z")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_skill(
    path: str | Path,
    demos: DemonstrationSet,
    phases: np.ndarray,
    mean: np.ndarray,
    covariance: np.ndarray,
    cylinder: GeneralizedCylinder,
    *,
    reference_cylinder: GeneralizedCylinder | None = None,
    adapted_mean: np.ndarray | None = None,
    reference_label: str = "from raw demos",
    title: str = "Learned shared-control skill",
) -> Path:
    """Write a figure of the demonstrations, the KMP mean and covariance, and the cylinder.

    Args:
        path: output image file (.png or .pdf).
        demos: the demonstrations the skill was learned from.
        phases: (Q,) phases at which ``mean`` and ``covariance`` were predicted.
        mean: (Q, 3) m, KMP mean.
        covariance: (Q, 3, 3) m^2, KMP covariance.
        cylinder: the generalized cylinder derived from the KMP.
        reference_cylinder: optional second cylinder (e.g. built from the raw demonstrations) whose section
            area is drawn for comparison.
        adapted_mean: optional (Q, 3) deformed mean (correction mode) drawn in the 3-D view and over phase.
        reference_label: legend of ``reference_cylinder``'s area curve.
        title: figure title.

    Returns:
        The path written.
    """
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(15, 8.5))
    grid = fig.add_gridspec(3, 3, width_ratios=[1.6, 1.0, 1.0])

    ax3d = fig.add_subplot(grid[:, 0], projection="3d")
    for demo in demos:
        ax3d.plot(*demo.positions.T, color="0.55", lw=0.8, alpha=0.8)
    ax3d.plot(*mean.T, color="tab:blue", lw=2.5, label="KMP mean (directrix)")
    if adapted_mean is not None:
        ax3d.plot(*adapted_mean.T, color="tab:red", lw=2.5, label="adapted mean")
    vertices, faces = cylinder.mesh(n_around=28)
    ax3d.plot_trisurf(
        vertices[:, 0],
        vertices[:, 1],
        vertices[:, 2],
        triangles=faces,
        color="tab:blue",
        alpha=0.18,
        linewidth=0,
    )
    ax3d.set_xlabel("x [m]")
    ax3d.set_ylabel("y [m]")
    ax3d.set_zlabel("z [m]")
    ax3d.set_title("demonstrations (grey), directrix and cylinder")
    ax3d.legend(loc="upper left")
    _set_equal_3d(ax3d, np.vstack([vertices, *[d.positions for d in demos]]))

    std = np.sqrt(np.einsum("qii->qi", covariance))
    for axis in range(3):
        ax = fig.add_subplot(grid[axis, 1])
        for demo in demos:
            t = demo.times
            ax.plot((t - t[0]) / (t[-1] - t[0]), demo.positions[:, axis], color="0.6", lw=0.7)
        ax.fill_between(phases, mean[:, axis] - 2 * std[:, axis], mean[:, axis] + 2 * std[:, axis], alpha=0.3)
        ax.plot(phases, mean[:, axis], color="tab:blue", lw=2)
        if adapted_mean is not None:
            ax.plot(phases, adapted_mean[:, axis], color="tab:red", lw=1.5)
        ax.set_ylabel(f"{_AXIS_NAMES[axis]} [m]")
        if axis == 0:
            ax.set_title("KMP mean ± 2σ over phase")
        if axis == 2:
            ax.set_xlabel("phase s")

    ax_area = fig.add_subplot(grid[0:2, 2])
    ax_area.plot(cylinder.phases, cylinder.section_areas() * 1e4, color="tab:blue", label="from KMP")
    if reference_cylinder is not None:
        ax_area.plot(
            reference_cylinder.phases,
            reference_cylinder.section_areas() * 1e4,
            color="tab:orange",
            ls="--",
            label=reference_label,
        )
    ax_area.set_xlabel("phase s")
    ax_area.set_ylabel("section area [cm²]")
    ax_area.set_title("motion freedom along the skill")
    ax_area.legend()

    ax_std = fig.add_subplot(grid[2, 2])
    ax_std.plot(phases, 1e3 * std)
    ax_std.set_xlabel("phase s")
    ax_std.set_ylabel("σ per axis [mm]")
    ax_std.legend(list(_AXIS_NAMES))

    fig.suptitle(title)
    fig.tight_layout()
    path = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def plot_rollout(
    path: str | Path, rollout: Rollout, cylinder: GeneralizedCylinder, *, title: str = ""
) -> Path:
    """Write a figure of a closed-loop rollout: path in the cylinder, level, speed and statuses over time.

    Args:
        path: output image file.
        rollout: a closed-loop log (time (T,) s, ee_position (T, 3) m, level (T,), phase (T,) are drawn).
        cylinder: the cylinder the rollout was constrained by.
        title: figure title.

    Returns:
        The path written.
    """
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    time = np.asarray(rollout.time)
    ee = np.asarray(rollout.ee_position)
    fig = plt.figure(figsize=(14, 7))
    grid = fig.add_gridspec(3, 2, width_ratios=[1.3, 1.0])
    ax3d = fig.add_subplot(grid[:, 0], projection="3d")
    vertices, faces = cylinder.mesh(n_around=28)
    ax3d.plot_trisurf(
        vertices[:, 0], vertices[:, 1], vertices[:, 2], triangles=faces, color="tab:blue", alpha=0.15, lw=0
    )
    ax3d.plot(*cylinder.centers.T, color="tab:blue", lw=1.5, label="directrix")
    ax3d.plot(*ee.T, color="tab:red", lw=1.5, label="end-effector")
    ax3d.legend(loc="upper left")
    _set_equal_3d(ax3d, np.vstack([vertices, ee]))

    ax = fig.add_subplot(grid[0, 1])
    ax.plot(time, rollout.level, lw=1)
    ax.axhline(1.0, color="k", ls="--", lw=1)
    ax.set_ylabel("level (1 = wall)")
    ax = fig.add_subplot(grid[1, 1])
    speed = np.linalg.norm(np.gradient(ee, time, axis=0), axis=1)
    ax.plot(time, speed * 1e3, lw=1)
    ax.set_ylabel("EE speed [mm/s]")
    ax = fig.add_subplot(grid[2, 1])
    ax.plot(time, rollout.phase, lw=1)
    ax.set_ylabel("phase s")
    ax.set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    path = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _set_equal_3d(ax: Any, points: np.ndarray) -> None:
    """Give a 3-D axis equal scale on all three axes around ``points`` (P, 3)."""
    low, high = points.min(axis=0), points.max(axis=0)
    centre, radius = (low + high) / 2, (high - low).max() / 2 * 1.05
    ax.set_xlim(centre[0] - radius, centre[0] + radius)
    ax.set_ylim(centre[1] - radius, centre[1] + radius)
    ax.set_zlim(centre[2] - radius, centre[2] + radius)
    ax.set_box_aspect((1, 1, 1))


def plot_correction_preview(
    path: str | Path,
    skill: Skill,
    arm_phase: float,
    preview_phase: float,
    *,
    width: float = 0.1,
    corrected: Skill | None = None,
) -> Path:
    """Side view (x-z, m) of ``skill``'s directrix and tube outline, the arm's point, the preview point placed
    ahead of (or behind) it and the stretch of path a correction of ``width`` m (full width at half maximum)
    moves; with ``corrected``, its directrix after the correction. Returns the written path."""
    plt = _pyplot()
    grid = np.linspace(0.0, 1.0, 801)
    mean = skill.kmp.predict_mean(grid)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(mean, axis=0), axis=1))])
    centre = float(np.interp(preview_phase, grid, arc))
    inside = np.abs(arc - centre) < width  # the bump's support (twice its FWHM)
    rings = skill.cylinder.section_boundaries(32)
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.scatter(rings[::4, :, 0], rings[::4, :, 2], s=1, color="0.8", label="tube walls (projected)")
    ax.plot(mean[:, 0], mean[:, 2], color="C0", label="directrix")
    ax.plot(
        mean[inside, 0],
        mean[inside, 2],
        color="C1",
        lw=4,
        alpha=0.5,
        label=f"moved stretch ({width:g} m FWHM)",
    )
    arm = skill.preview_position(arm_phase)
    preview = skill.preview_position(preview_phase)
    ax.plot(arm[0], arm[2], "ks", ms=8, label=f"arm (s = {arm_phase:.2f})")
    ax.plot(preview[0], preview[2], "o", color="C3", ms=10, label=f"preview point (s = {preview_phase:.2f})")
    ax.annotate("", xy=(preview[0], preview[2]), xytext=(arm[0], arm[2]), arrowprops={"arrowstyle": "->"})
    if corrected is not None:
        after = corrected.kmp.predict_mean(grid)
        ax.plot(after[:, 0], after[:, 2], "--", color="C2", label="directrix after the correction")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title("correction preview: placed ahead of the arm before deforming")
    fig.tight_layout()
    out = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return out


def plot_correction_profiles(
    path: str | Path,
    phases: np.ndarray,
    profiles: dict[str, np.ndarray],
    s_hat: float,
    *,
    speeds: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> Path:
    """Displacement along the commanded direction (mm) against phase for each method (``profiles``: name ->
    (Q,) m on ``phases`` (Q,)), the correction point ``s_hat`` marked; with ``speeds`` (name -> (correction
    phases, peak speed m/s)), a second panel of the speed against the correction point."""
    plt = _pyplot()
    panels = 2 if speeds else 1
    fig, axes = plt.subplots(1, panels, figsize=(6 * panels, 4), squeeze=False)
    ax = axes[0, 0]
    for name, values in profiles.items():
        ax.plot(phases, 1e3 * np.asarray(values), label=name)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.axvline(s_hat, color="k", lw=0.6, ls=":")
    ax.set_xlabel("phase s")
    ax.set_ylabel("displacement along the command [mm]")
    ax.set_title(f"profile of a 1 s full command at s = {s_hat:g}")
    ax.legend(fontsize=8)
    if speeds:
        ax2 = axes[0, 1]
        for name, (where, speed) in speeds.items():
            ax2.plot(where, 1e3 * np.asarray(speed), "o-", label=name)
        ax2.set_xlabel("correction point s_hat")
        ax2.set_ylabel("speed of the path at s_hat [mm/s]")
        ax2.set_title("same command, speed along s")
        ax2.legend(fontsize=8)
    fig.tight_layout()
    out = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return out
