"""Paper section 3.2: null-space (NS-KMP) correction vs via-point adaptation.

Claims checked with measured numbers:

1. cost: a via-point refactorises (K + lambda Sigma), O((ND)^3); an NS-KMP correction reuses the cached
   factor, O((ND)^2). Measured across N, with the fitted growth exponents.
2. motion freedom: a via-point needs a small covariance to be met, so the cylinder shrinks there; the NS-KMP
   correction keeps the covariance, so the section areas stay as learned. Both are set to move the directrix
   by the same amount at the same phase, and the section area there is compared.

3. correction methods (issue 8): paper eq. (2) ("paper_eq2") against the arc-length bump ("arc_bump"):
   profiles along s, opposite lobe, direction error, speed along s, cost per command, the largest push that
   leaves the tube unfolded; and the closed-loop keep-out test's closest approach to a box.

Run: ``python experiments/adaptation.py [--quick]``; writes out/experiments/adaptation.json, adaptation.png,
correction_profiles.png and correction_preview.png.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import load_example_demonstrations
from sctqp.learning import KMP, MAX_CORRECTION_DT
from sctqp.skills import Skill


def _median_seconds(function, repeats: int) -> float:
    function()  # warm up (first calls compile numba kernels and fill caches)
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        samples.append(time.perf_counter() - start)
    return float(np.median(samples))


def cost_scaling(sizes: tuple[int, ...], repeats: int) -> dict[str, object]:
    """Median seconds of a correction update and of a via-point insertion (full and incremental) per N."""
    demos = load_example_demonstrations()
    phases = np.linspace(0.0, 1.0, 200)
    rows = []
    for n_ref in sizes:
        kmp = KMP.fit(demos, n_phases=n_ref, n_components=8, rng=np.random.default_rng(0))
        covariance = kmp.predict_covariance(phases)
        hats = iter(np.linspace(0.1, 0.9, 10 * repeats + 10))

        def correction(kmp: KMP = kmp, hats=hats, covariance=covariance) -> None:
            kmp.clear_corrections()
            kmp.start_correction(float(next(hats)))
            kmp.apply_correction_command(np.array([0.0, 0.0, 1.0]), 0.02)
            GeneralizedCylinder.from_trajectory(phases, kmp.predict_mean(phases), covariance)

        def via_point(method: str, kmp: KMP = kmp) -> float:
            times = []
            for phase in np.linspace(0.2, 0.8, repeats):
                model = kmp.copy()
                target = model.predict_mean([phase])[0] + [0.0, 0.0, 0.02]
                start = time.perf_counter()
                model.add_via_point(float(phase), target, 1e-6 * np.eye(3), method=method, tolerance=0.0)
                times.append(time.perf_counter() - start)
            return float(np.median(times))

        row = {
            "N": n_ref,
            "correction_update_s": _median_seconds(correction, repeats),
            "via_point_full_s": via_point("full"),
            "via_point_incremental_s": via_point("incremental"),
        }
        row["full_over_correction"] = row["via_point_full_s"] / row["correction_update_s"]
        rows.append(row)
    n = np.log([r["N"] for r in rows])
    exponents = {
        key: float(np.polyfit(n, np.log([r[key] for r in rows]), 1)[0])
        for key in ("correction_update_s", "via_point_full_s", "via_point_incremental_s")
    }
    return {"rows": rows, "growth_exponents": exponents}


def _areas_on(grid: np.ndarray, skill: Skill) -> np.ndarray:
    """Section areas (m^2) of ``skill``'s cylinder interpolated onto the phases ``grid``."""
    return np.interp(grid, skill.cylinder.phases, skill.cylinder.section_areas())


def motion_freedom(phase: float = 0.45, displacement: float = 0.02) -> dict[str, object]:
    """Move the directrix by ``displacement`` m (+z) at ``phase`` with both methods; compare section areas."""
    demos = load_example_demonstrations()
    base = Skill.learn(demos, rng=np.random.default_rng(0), name="learned")
    s_hat = float(phase)
    grid = np.linspace(0.0, 1.0, 401)
    area_learned = _areas_on(grid, base)

    # NS-KMP: integrate a +z command until the directrix moved by `displacement` at s_hat (eq. 2 is linear)
    ns = Skill(base.kmp.copy(), name="ns-kmp")
    ns.begin_correction(s_hat, method="paper_eq2")
    unit = ns.kmp.correction_projector([s_hat], s_hat)[0] @ (
        ns.kmp.correction_gain * np.array([0.0, 0.0, 1.0])
    )
    seconds = displacement / unit[2]
    steps = max(1, math.ceil(seconds / MAX_CORRECTION_DT))  # Skill.correct takes dt <= 1 s per command
    for _ in range(steps):
        ns.correct(np.array([0.0, 0.0, 1.0]), seconds / steps)
    ns.end_correction()

    # via-point: the displaced point with a covariance small enough to be met (the classic adaptation)
    via_kmp = base.kmp.copy()
    target = base.kmp.predict_mean([s_hat])[0] + [0.0, 0.0, displacement]
    via_kmp.add_via_point(s_hat, target, 1e-6 * np.eye(3))
    via = Skill(via_kmp, name="via-point")

    def moved(skill: Skill) -> float:
        return float(skill.kmp.predict_mean([s_hat])[0, 2] - base.kmp.predict_mean([s_hat])[0, 2])

    at = int(np.argmin(np.abs(grid - s_hat)))
    near = np.abs(grid - s_hat) <= 0.05
    ratio_ns = _areas_on(grid, ns) / area_learned
    ratio_via = _areas_on(grid, via) / area_learned
    return {
        "phase": s_hat,
        "requested_displacement_m": displacement,
        "ns_kmp": {
            "displacement_m": moved(ns),
            "joystick_seconds_at_full_deflection": float(seconds),
            "area_ratio_at_phase": float(ratio_ns[at]),
            "min_area_ratio_within_0.05": float(ratio_ns[near].min()),
        },
        "via_point": {
            "displacement_m": moved(via),
            "area_ratio_at_phase": float(ratio_via[at]),
            "min_area_ratio_within_0.05": float(ratio_via[near].min()),
        },
        "_curves": {
            "phases": grid.tolist(),
            "learned": area_learned.tolist(),
            "ns": (ratio_ns * area_learned).tolist(),
            "via": (ratio_via * area_learned).tolist(),
        },
    }


METHODS = ("paper_eq2", "arc_bump")
AXES = np.vstack([np.eye(3), -np.eye(3)])


def _shape(kmp: KMP, s_hat: float, u: np.ndarray, method: str, grid: np.ndarray) -> dict[str, float]:
    """Full command ``u`` held 1 s at 50 Hz at ``s_hat`` (no fold limit): peak speed m/s along u at s_hat,
    opposite lobe (fraction of the peak), direction error (degrees, largest where the path moves > 10 % of its
    largest move), full width at half maximum in m of path."""
    model = kmp.copy()
    model.clear_corrections()
    before = model.predict_mean(grid)
    model.start_correction(s_hat, method=method)
    for _ in range(50):
        model.apply_correction_command(u, 0.02)
    moved = model.predict_mean(grid) - before
    along = moved @ u
    norms = np.linalg.norm(moved, axis=1)
    big = norms > 0.1 * norms.max()
    angle = np.degrees(np.arccos(np.clip(along[big] / norms[big], -1.0, 1.0)))
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(before, axis=0), axis=1))])
    half = arc[along >= 0.5 * along.max()]
    at = int(np.argmin(np.abs(grid - s_hat)))
    return {
        "speed_at_s_hat_m_s": float(along[at]),
        "peak_m": float(along.max()),
        "lobe_fraction": float(max(0.0, -along.min()) / along.max()),
        "direction_error_deg": float(angle.max()),
        "direction_error_at_peak_deg": float(angle[np.argmax(norms[big])]),
        "fwhm_m_of_path": float(half.max() - half.min()),
    }


def _largest_unfolded_push(
    base: Skill, s_hat: float, u: np.ndarray, method: str, step: float = 0.002
) -> float:
    """Largest command displacement (m, in steps of ``step``, up to 0.15 m) whose tube keeps every fold level
    >= 1 (the limiter switched off to measure)."""
    skill = Skill(base.kmp.copy())
    skill.fold_floor = -math.inf
    skill.begin_correction(s_hat, method=method)
    dt = step / skill.kmp.correction_speed
    reached = 0.0
    while reached < 0.15 - 1e-9:
        skill.correct(u, dt)
        if skill.cylinder.fold_levels().min() < 1.0:
            break
        reached += step
    return reached


def correction_methods(quick: bool = False) -> dict[str, object]:
    """Both correction methods on the bundled skill: shape numbers across s_hat and the six axis directions,
    the cost per command and at the start, and the largest push that leaves the tube unfolded."""
    base = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))
    grid = np.linspace(0.0, 1.0, 1001)
    hats = np.linspace(0.1, 0.9, 5 if quick else 9)
    out: dict[str, object] = {"s_hat": hats.tolist()}
    for method in METHODS:
        rows = [_shape(base.kmp, float(s), u, method, grid) for s in hats for u in AXES]
        speeds = np.array([r["speed_at_s_hat_m_s"] for r in rows])
        kmp = base.kmp.copy()
        kmp.start_correction(0.5, method=method)
        command = np.array([0.0, 0.3, 0.9])
        per_command = _median_seconds(
            lambda kmp=kmp, command=command: kmp.apply_correction_command(command, 0.02), 200
        )

        def start(kmp=kmp, method=method) -> None:
            kmp.clear_corrections()
            kmp.start_correction(0.5, method=method)

        folds = [
            _largest_unfolded_push(base, float(s), u, method)
            for s in hats[:: 2 if quick else 1]
            for u in AXES
        ]
        out[method] = {
            "max_lobe_fraction": max(r["lobe_fraction"] for r in rows),
            "max_direction_error_deg": max(r["direction_error_deg"] for r in rows),
            "max_direction_error_at_peak_deg": max(r["direction_error_at_peak_deg"] for r in rows),
            "speed_min_m_s": float(speeds.min()),
            "speed_max_m_s": float(speeds.max()),
            "speed_spread_around_median": [
                float(speeds.min() / np.median(speeds)),
                float(speeds.max() / np.median(speeds)),
            ],
            "fwhm_m_of_path_median": float(np.median([r["fwhm_m_of_path"] for r in rows])),
            "per_command_s": per_command,
            "start_s": _median_seconds(start, 20),
            "largest_unfolded_push_m_min": float(min(folds)),
            "largest_unfolded_push_m_median": float(np.median(folds)),
            "_rows": rows,
        }
    return out


def keep_out_closed_loop() -> dict[str, float]:
    """The bundled skill bent 3 cm up at s = 0.5 around a 4 cm box on its learned path (margin 1.5 cm), a user
    pushing forward and at the box for 8 s on the MuJoCo Panda, with and without the keep-out rows."""
    from sctqp.control import BoxKeepOut, ControllerConfig, LinearVelocityMapping, SharedController
    from sctqp.sim.loop import ClosedLoop
    from sctqp.sim.scenarios import build_panda_setup

    learned = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))
    centre = learned.preview_position(0.5)
    skill = Skill(learned.kmp.copy())
    skill.begin_correction(0.5)
    for _ in range(15):
        skill.correct([0.0, 0.0, 1.0], 0.02)
    skill.end_correction()
    setup = build_panda_setup(rng=np.random.default_rng(0), skill=skill)

    def toward_the_box(t, observation):
        to_box = centre - observation.ee_position
        return 0.7 * np.asarray(observation.tangent) + 0.7 * to_box / np.linalg.norm(to_box)

    result = {}
    for name, with_rows in (("with_keep_out", True), ("without", False)):
        block = BoxKeepOut(centre, [0.02, 0.02, 0.02], margin=0.015)
        controller = SharedController(
            setup.robot,
            skill.cylinder,
            LinearVelocityMapping(),
            ControllerConfig(dt=1e-3),
            extra_blocks=[block] if with_rows else [],
        )
        rollout = ClosedLoop(setup.arm, controller).run(toward_the_box, 8.0, q0=setup.q_start)
        result[f"closest_to_inflated_box_m_{name}"] = float(
            min(block.signed_distance(p) for p in rollout.ee_position)
        )
    return result


def run(quick: bool = False) -> dict[str, object]:
    """All experiments; smaller sizes and fewer repeats with ``quick``."""
    sizes = (50, 100, 200) if quick else (100, 200, 500, 1000)
    return {
        "cost": cost_scaling(sizes, repeats=5 if quick else 15),
        "motion_freedom": motion_freedom(),
        "correction_methods": correction_methods(quick),
        "keep_out": keep_out_closed_loop(),
    }


def correction_figures(out: Path, methods: dict[str, object]) -> None:
    """correction_profiles.png (profiles at s = 0.5 and speed along s) and correction_preview.png."""
    from sctqp.viz.figures import plot_correction_preview, plot_correction_profiles

    base = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))
    grid = np.linspace(0.0, 1.0, 1001)
    up = np.array([0.0, 0.0, 1.0])
    profiles, speeds = {}, {}
    hats = np.array(methods["s_hat"])
    for method in METHODS:
        kmp = base.kmp.copy()
        before = kmp.predict_mean(grid)
        kmp.start_correction(0.5, method=method)
        for _ in range(50):
            kmp.apply_correction_command(up, 0.02)
        profiles[method] = (kmp.predict_mean(grid) - before) @ up
        rows = methods[method]["_rows"]  # type: ignore[index]
        speeds[method] = (hats, np.array([r["speed_at_s_hat_m_s"] for r in rows[2 :: len(AXES)]]))  # +z rows
    plot_correction_profiles(out / "correction_profiles.png", grid, profiles, 0.5, speeds=speeds)
    corrected = Skill(base.kmp.copy())
    corrected.begin_correction(0.55)
    for _ in range(25):
        corrected.correct(up, 0.02)
    corrected.end_correction()
    plot_correction_preview(out / "correction_preview.png", base, 0.3, 0.55, corrected=corrected)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("out/experiments"))
    args = parser.parse_args()
    result = run(args.quick)
    args.out.mkdir(parents=True, exist_ok=True)
    curves = result["motion_freedom"].pop("_curves")
    correction_figures(args.out, result["correction_methods"])
    for method in METHODS:
        result["correction_methods"][method].pop("_rows")
    print("N      correction [ms]  via full [ms]  via incremental [ms]  full/correction")
    for row in result["cost"]["rows"]:
        print(
            f"{row['N']:<6} {1e3 * row['correction_update_s']:>14.3f}  {1e3 * row['via_point_full_s']:>13.3f}"
            f"  {1e3 * row['via_point_incremental_s']:>20.3f}  {row['full_over_correction']:>15.1f}"
        )
    print("growth exponents (time ~ N^k):", json.dumps(result["cost"]["growth_exponents"]))
    print("motion freedom:", json.dumps(result["motion_freedom"], indent=2))
    print("correction methods:", json.dumps(result["correction_methods"], indent=2))
    print("keep-out:", json.dumps(result["keep_out"], indent=2))
    (args.out / "adaptation.json").write_text(json.dumps(result, indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(curves["phases"], np.array(curves["learned"]) * 1e4, label="learned")
    ax.plot(curves["phases"], np.array(curves["ns"]) * 1e4, "--", label="NS-KMP correction")
    ax.plot(curves["phases"], np.array(curves["via"]) * 1e4, label="via-point")
    ax.axvline(result["motion_freedom"]["phase"], color="k", lw=0.8)
    ax.set_xlabel("phase s")
    ax.set_ylabel("section area [cm²]")
    ax.set_title("motion freedom after moving the directrix by 2 cm")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "adaptation.png", dpi=110)
    print(f"written {args.out / 'adaptation.json'} and adaptation.png")


if __name__ == "__main__":
    main()
