"""Generalized cylinder: a directrix m(s) with an elliptic section in the plane normal to it at every s.

Section shape. The covariance C(s) at a confidence radius chi is the ellipsoid (x-m)^T C^-1 (x-m) <= chi^2.
Its slice by the plane through m(s) normal to the tangent t(s) is, in plane coordinates y = B^T (x - m),
y^T (B^T C^-1 B) y <= chi^2, so the section shape is S = (B^T C^-1 B)^-1. This is the conditional
covariance of the normal offset given a zero tangential offset, and it is smaller than the projection
B^T C B whenever C correlates the tangent with the normal directions.

Confidence radius. Because S is the covariance of a 2-D Gaussian (the position within the section plane,
given the section), chi^2 is the chi-square quantile with **2** degrees of freedom: the section ellipse holds
`confidence` of that conditional distribution, chi^2 = -2 ln(1 - confidence) (5.991 at 95 %). The 3-dof
quantile (7.815 at 95 %) is the radius of the 3-D ellipsoid holding 95 % of the 3-D mass; its slice is
wider by sqrt(7.815 / 5.991) = 1.14 and holds 98 % of the in-plane distribution, so "95 %" would not describe
the section the user moves in. Pass `chi` to set the radius directly (chi = sqrt(7.815): 3-D convention).

Sections are stored on a grid of phases and linearly interpolated between grid points (centre, tangent,
basis re-orthonormalised, whitening). A point is located on the section whose plane contains it.

Folds. Where a section is wider than the directrix's radius of curvature (wide covariance on a bend, or a
learned mean that barely moves and wiggles where the demonstrations start or stop at rest), neighbouring
section planes cross inside the wall and a point can lie on several of them. `locate` then keeps the one
nearest the phase hint (continuity) or, without a hint, the one with the lowest level. `fold_levels()` tells
where this happens; `tangent_baseline` (chord tangents over an arc length) removes folds caused by short
wiggles.

Regular tubes (`from_kmp`, the construction a Skill uses): sections spaced uniformly in axial arc length of
the mean (:func:`arc_length_phases`) and chord tangents over a baseline proportional to the section's in-plane
size, so that no directrix feature shorter than the tube is wide can fold the planes (why and measurements:
docs/decisions/0015-regular-tubes.md).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from sctqp.cylinder._construction import (
    as_float_array,
    check_sections,
    check_trajectory,
    demonstration_moments,
    kmp_sections,
    section_chords,
    section_tangents,
    section_whitenings,
)
from sctqp.cylinder._locate import levels_into, locate_into
from sctqp.cylinder._mesh import section_rings, tube_faces, wall_point
from sctqp.cylinder.frames import rotation_minimising_frames
from sctqp.cylinder.section_query import LOCATE_SIZE, Region, SectionQuery, query_from_buffer
from sctqp.errors import InvalidParameterError

__all__ = ["GeneralizedCylinder", "Region", "SectionQuery", "chi_from_confidence"]


def chi_from_confidence(confidence: float) -> float:
    """Radius chi of the section ellipse holding `confidence` of a 2-D Gaussian: chi^2 = -2 ln(1 - conf).

    Args:
        confidence: in the open interval (0, 1).
    """
    if not (isinstance(confidence, (int, float)) and 0.0 < float(confidence) < 1.0):
        raise InvalidParameterError(f"confidence must be a number in (0, 1), got {confidence!r}")
    return math.sqrt(-2.0 * math.log1p(-float(confidence)))


class GeneralizedCylinder:
    """A tube of elliptic sections along a directrix, with fast point location, cap planes and mesh.

    Attributes:
        phases: (M,) strictly increasing section phases.
        centers: (M, 3) directrix points m(s_i), m.
        tangents: (M, 3) unit tangents.
        bases: (M, 3, 2) rotation-minimising section bases B_i = [e1 e2], e2 = t x e1.
        shapes: (M, 2, 2) section shapes S_i (m^2): the wall is y^T S^-1 y = chi^2.
        whitenings: (M, 2, 2) upper-triangular W_i with W_i^T W_i = S_i^-1.
        chi: confidence radius (dimensionless).
        confidence: the 2-D confidence level chi corresponds to, 1 - exp(-chi^2 / 2).
        search_window: how many sections `locate` walks from the hinted section before it falls back to a
            global search.

    Build with `from_trajectory`, `from_kmp` or `from_demonstrations`; the constructor trusts its inputs.
    """

    def __init__(
        self,
        phases: np.ndarray,
        centers: np.ndarray,
        tangents: np.ndarray,
        bases: np.ndarray,
        whitenings: np.ndarray,
        chi: float,
        *,
        search_window: int = 12,
    ) -> None:
        for array in (phases, centers, tangents, bases, whitenings):
            array.flags.writeable = False  # the scalar query path caches them
        self.phases = phases
        self.centers = centers
        self.tangents = tangents
        self.bases = bases
        self.whitenings = whitenings
        self.chi = float(chi)
        self.confidence = -math.expm1(-0.5 * self.chi * self.chi)
        self.search_window = int(search_window)
        self._shapes: np.ndarray | None = None
        m = phases.shape[0]
        self.n_sections = m
        self._plane_offsets = np.einsum("ij,ij->i", tangents, centers)  # t_i . m_i, (M,)
        # points this close (m) to an end plane count as on it (round-off of points built on the plane)
        self._end_tolerance = 1e-12 * max(1.0, float(np.abs(centers).max()))
        # per-section table of the compiled query path, (M, SECTION_TABLE_COLUMNS); columns named T_* in
        # cylinder.section_query (this concatenation is their order)
        self.section_table = np.concatenate(
            [
                centers,
                tangents,
                bases[:, :, 0],
                whitenings[:, 0, :],
                whitenings[:, 1, 1:],
                self._plane_offsets[:, None],
                phases[:, None],
                np.einsum("iab,icb->iac", whitenings, bases).reshape(m, 6),  # L = W B^T, row-major
            ],
            axis=1,
        ).astype(np.float64, order="C")
        steps = np.diff(phases)
        uniform = float(np.abs(steps - steps[0]).max()) <= 1e-9 * float(steps[0])
        self._uniform_step = float(steps[0]) if uniform else 0.0  # 0: use bisection for hints

    def __repr__(self) -> str:
        length = float(np.linalg.norm(np.diff(self.centers, axis=0), axis=1).sum())
        radii = np.sqrt(np.linalg.eigvalsh(self.shapes)) * self.chi  # (M, 2) semi-axes of the sections, m
        start, goal = (
            "[" + ", ".join(f"{v:.3f}" for v in p) + "]" for p in (self.centers[0], self.centers[-1])
        )
        return (
            f"GeneralizedCylinder({self.n_sections} sections, directrix {length:.3f} m from {start} "
            f"to {goal} m, section semi-axes {1e3 * radii.min():.1f}-{1e3 * radii.max():.1f} mm at "
            f"confidence "
            f"{self.confidence:.3g})"
        )

    @property
    def uniform_step(self) -> float:
        """Phase step of a uniform section grid, or 0.0 when the grid is not uniform (hints then bisect)."""
        return self._uniform_step

    @property
    def end_tolerance(self) -> float:
        """Distance (m) within which a point beyond an end plane counts as on it (round-off of points built
        on the plane)."""
        return self._end_tolerance

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_trajectory(
        cls,
        phases: ArrayLike,
        means: ArrayLike,
        covariances: ArrayLike,
        *,
        confidence: float = 0.95,
        chi: float | None = None,
        tangents: ArrayLike | None = None,
        tangent_baseline: float | None = None,
    ) -> GeneralizedCylinder:
        """Build the cylinder from a mean trajectory and its covariances.

        Args:
            phases: (M,) strictly increasing, M >= 2.
            means: (M, 3) directrix points, m.
            covariances: (M, 3, 3) symmetric positive definite, m^2.
            confidence: 2-D confidence level of the section ellipse (see the module docstring).
            chi: radius set directly; overrides `confidence` when given (> 0).
            tangents: optional (M, 3) d mean / d phase (e.g. the KMP's analytic derivative); default:
                finite differences of `means`. Only the direction is used.
            tangent_baseline: if given (m, > 0), tangents are instead the directions of chords spanning this
                much arc length (see `chord_tangents`); this keeps sub-baseline wiggles of the directrix from
                turning (and folding) the sections. Cannot be combined with `tangents`.

        Raises:
            InvalidParameterError: on wrong shapes, non-finite values, non-increasing phases,
                non-symmetric or non-positive-definite covariances, or a directrix that does not move.
        """
        s, mu, cov = check_trajectory(phases, means, covariances)
        if chi is None:
            chi_value = chi_from_confidence(confidence)
        else:
            if not (isinstance(chi, (int, float)) and math.isfinite(chi) and chi > 0.0):
                raise InvalidParameterError(f"chi must be a finite number > 0, got {chi!r}")
            chi_value = float(chi)
        unit_t = section_tangents(s, mu, tangents, tangent_baseline)
        e1, e2 = rotation_minimising_frames(mu, unit_t)
        whitening = section_whitenings(cov, e1, e2)  # validates symmetry and definiteness
        bases = np.stack([e1, e2], axis=2)
        return cls(s.copy(), mu.copy(), unit_t, bases, whitening, chi_value)

    @classmethod
    def from_kmp(
        cls,
        kmp: Any,
        *,
        n_sections: int = 200,
        confidence: float = 0.95,
        chi: float | None = None,
        tangent_baseline: float | Literal["section_radius"] | None = "section_radius",
        sampling: Literal["arc_length", "phase"] = "arc_length",
    ) -> GeneralizedCylinder:
        """Cylinder of a KMP with `n_sections` sections: the one construction used for learned skills.

        Sections (see the module docstring, "Regular tubes"):

        - `sampling="arc_length"` (default): the mean is first predicted on `n_sections` equally spaced phases
          in [0, 1]; the sections are then placed uniformly in arc length of that polyline (2 % of the spacing
          uniform in phase, :func:`arc_length_phases`) and labelled with their KMP phase, the section centres
          being the KMP mean predicted there. `sampling="phase"`: sections on the equally spaced phases.
        - The covariance is predicted once on the equally spaced phases (the KMP caches it, so rebuilding
          during a correction costs a copy) and linearly interpolated to the section phases (a convex
          combination of SPD matrices is SPD; corrections leave the covariance unchanged).
        - Tangents: `"section_radius"` (default): chords over a local arc-length baseline of
          `SECTION_BASELINE_FACTOR` (1.5) times the section's in-plane size chi sqrt(tr C - t^T C t) (m),
          so directrix features shorter than the tube is wide do not turn the sections; a number: chords over
          that fixed baseline (m); None: the analytic derivative `kmp.predict_mean_derivative` (includes
          active corrections).

        Uses `kmp.predict(phases) -> (mean (Q, 3), covariance (Q, 3, 3))`, `kmp.predict_mean(phases)` if the
        KMP has it, and `kmp.predict_mean_derivative(phases)` for `tangent_baseline=None`.
        """
        n = check_sections(n_sections)
        if sampling not in ("arc_length", "phase"):
            raise InvalidParameterError(f"sampling must be 'arc_length' or 'phase', got {sampling!r}")
        grid = np.linspace(0.0, 1.0, n)
        grid_mean, grid_covariance = kmp.predict(grid)
        if chi is not None and not (isinstance(chi, (int, float)) and math.isfinite(chi) and chi > 0.0):
            raise InvalidParameterError(f"chi must be a finite number > 0, got {chi!r}")
        chi_value = chi_from_confidence(confidence) if chi is None else float(chi)
        phases, mean, covariance = kmp_sections(kmp, grid, grid_mean, grid_covariance, sampling, chi_value)
        if tangent_baseline is None:
            return cls.from_trajectory(
                phases,
                mean,
                covariance,
                confidence=confidence,
                chi=chi,
                tangents=kmp.predict_mean_derivative(phases),
            )
        if isinstance(tangent_baseline, str):
            if tangent_baseline != "section_radius":
                raise InvalidParameterError(
                    f"tangent_baseline must be a length > 0 (m), 'section_radius' or None, got "
                    f"{tangent_baseline!r}"
                )
            chords = section_chords(mean, covariance, chi_value)
            return cls.from_trajectory(
                phases, mean, covariance, confidence=confidence, chi=chi, tangents=chords
            )
        return cls.from_trajectory(
            phases, mean, covariance, confidence=confidence, chi=chi, tangent_baseline=tangent_baseline
        )

    @classmethod
    def from_demonstrations(
        cls,
        demos: Any,
        *,
        n_sections: int = 200,
        confidence: float = 0.95,
        chi: float | None = None,
        variance_floor: float = 1e-6,
        tangent_baseline: float | None = None,
    ) -> GeneralizedCylinder:
        """Raw-data baseline: directrix and covariance straight from the phase-resampled demonstrations.

        The directrix is the mean of `demos.resample(n_sections)` positions, the section covariance their
        sample covariance (ddof = 1) plus `variance_floor` * I (m^2; default 1e-6 m^2, a 1 mm standard
        deviation), which keeps it positive definite where the demonstrations coincide or with few demos.

        Raises:
            InvalidDemonstrationError: fewer than two demonstrations.
        """
        n = check_sections(n_sections)
        if not (isinstance(variance_floor, (int, float)) and math.isfinite(variance_floor)):
            raise InvalidParameterError(
                f"variance_floor must be a finite number >= 0, got {variance_floor!r}"
            )
        if variance_floor < 0.0:
            raise InvalidParameterError(f"variance_floor must be >= 0 m^2, got {variance_floor!r}")
        phases, mean, covariance = demonstration_moments(demos, n, variance_floor)
        return cls.from_trajectory(
            phases, mean, covariance, confidence=confidence, chi=chi, tangent_baseline=tangent_baseline
        )

    # ------------------------------------------------------------------ geometry

    @property
    def shapes(self) -> np.ndarray:
        """(M, 2, 2) section shapes S_i = (W_i^T W_i)^-1, m^2 (computed on first use)."""
        if self._shapes is None:
            w = self.whitenings
            w11, w12, w22 = w[:, 0, 0], w[:, 0, 1], w[:, 1, 1]
            inv = np.zeros_like(w)  # W^-1, upper triangular
            inv[:, 0, 0] = 1.0 / w11
            inv[:, 0, 1] = -w12 / (w11 * w22)
            inv[:, 1, 1] = 1.0 / w22
            self._shapes = inv @ inv.transpose(0, 2, 1)
        return self._shapes

    def section_areas(self) -> np.ndarray:
        """(M,) section ellipse areas pi chi^2 sqrt(det S), m^2: the user's motion freedom per phase."""
        w = self.whitenings
        return math.pi * self.chi**2 / (w[:, 0, 0] * w[:, 1, 1])

    def fold_levels(self) -> np.ndarray:
        """(M - 1,) whitened distance / chi from centre i to the line where plane i + 1 cuts plane i.

        Below 1 the two neighbouring sections cross inside the wall: the tube folds there and a point may
        lie on several section planes (its location becomes ambiguous and the frame can jump). +inf where
        the planes are parallel. A regular tube has every value well above 1 (the sections' radius is
        smaller than the directrix's radius of curvature).
        """
        t_next = self.tangents[1:]
        normal = np.einsum("nia,ni->na", self.bases[:-1], t_next)  # B_i^T t_{i+1}
        offset = np.einsum("ni,ni->n", t_next, self.centers[1:] - self.centers[:-1])
        w = self.whitenings[:-1]
        # line n.y = r, in whitened z = W y: (W^-T n).z = r; distance |r| / ||W^-T n||
        g1 = normal[:, 0] / w[:, 0, 0]
        g2 = (normal[:, 1] - w[:, 0, 1] * g1) / w[:, 1, 1]
        norm = np.hypot(g1, g2)
        with np.errstate(divide="ignore"):
            return np.where(norm > 0.0, np.abs(offset) / np.where(norm > 0.0, norm, 1.0), np.inf) / self.chi

    def section_boundaries(self, n_around: int = 32) -> np.ndarray:
        """(M, n_around, 3) wall points of each section at angles 2 pi k / n_around, anticlockwise about t."""
        if not (isinstance(n_around, int) and n_around >= 3):
            raise InvalidParameterError(f"n_around must be an integer >= 3, got {n_around!r}")
        return section_rings(self.centers, self.bases, self.whitenings, self.chi, n_around)

    def mesh(self, n_around: int = 32) -> tuple[np.ndarray, np.ndarray]:
        """Closed triangle mesh of the tube with both end caps, faces wound outwards.

        Returns:
            vertices (M * n_around + 2, 3): the section rings, then the start and the end cap centres;
            faces (2 * (M - 1) * n_around + 2 * n_around, 3) int64 vertex indices, counter-clockwise seen
            from outside (normals point out of the tube).
        """
        rings = self.section_boundaries(n_around)
        vertices = np.concatenate([rings.reshape(-1, 3), self.centers[:1], self.centers[-1:]], axis=0)
        return vertices, tube_faces(rings.shape[0], rings.shape[1])

    def sample_surface(self, n_points: int, *, rng: np.random.Generator) -> np.ndarray:
        """(n_points, 3) random points on the tube wall (uniform in phase index and angle), for plots."""
        idx = rng.integers(0, self.n_sections - 1, size=n_points)
        u = rng.random(n_points)
        angle = rng.random(n_points) * 2.0 * math.pi
        points = np.empty((n_points, 3))
        for j in range(n_points):
            points[j] = wall_point(self.section_table, self.chi, int(idx[j]), float(u[j]), float(angle[j]))
        return points

    # ------------------------------------------------------------------ point location

    def locate(self, point: ArrayLike, phase_hint: float | None = None) -> SectionQuery:
        """Find the section whose normal plane contains `point` and measure the point in it.

        The section solves f(s) = (p - m(s)) . t(s) = 0 with f decreasing through zero (p lies behind the
        planes before s and ahead of those after). With `phase_hint` the search walks from the hinted
        section towards the sign change, at most `search_window` sections; without a hint, or when the walk
        finds none, every sign change on the grid is examined and the one with the lowest level wins.
        Between grid sections m, t, B and W are linearly interpolated (t and B re-orthonormalised) and the
        interpolation weight solves f = 0 exactly (a quadratic).

        A point behind the start plane (and on no section plane the search examined) gets region
        "before_start" and is measured in section 0; beyond the end plane "after_end" with the last section.
        There `local` is the in-plane part of p - m and `inside` is False (the end planes close the tube).

        Args:
            point: (3,) world position, m, finite.
            phase_hint: previous phase, e.g. the last tick's `query.phase`.

        Raises:
            InvalidParameterError: point not a finite 3-vector (the caller validates in a control tick).
        """
        if isinstance(point, np.ndarray) and point.shape == (3,):
            px, py, pz = point.tolist()
        else:
            try:
                px, py, pz = (float(v) for v in np.asarray(point, dtype=float).reshape(-1))
            except (TypeError, ValueError) as exc:
                raise InvalidParameterError(f"point must be a finite (3,) position, got {point!r}") from exc
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            raise InvalidParameterError(f"point must be finite, got ({px}, {py}, {pz})")
        hint = math.nan if phase_hint is None else float(phase_hint)
        out = np.empty(LOCATE_SIZE)
        self.locate_into(px, py, pz, hint, out)
        return query_from_buffer(out)

    def locate_into(self, px: float, py: float, pz: float, phase_hint: float, out: np.ndarray) -> None:
        """`locate` without checks or objects: point (px, py, pz) m as finite floats, phase_hint NaN for none;
        writes the locate buffer `out` (LOCATE_SIZE,) float64 (layout: `cylinder.section_query`)."""
        locate_into(
            self.section_table,
            px,
            py,
            pz,
            phase_hint,
            self.search_window,
            self._uniform_step,
            self._end_tolerance,
            self.chi,
            out,
        )

    def levels(self, points: ArrayLike) -> np.ndarray:
        """(P,) level of each point on its section (lowest over all sections whose plane holds it).

        Points on no section plane (behind the start or beyond the end) get +inf. Compiled (the same kernel as
        `locate`'s global search).
        """
        pts = as_float_array("points", points, "(P, 3)")
        if pts.ndim == 1 and pts.shape == (3,):
            pts = pts[None, :]
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InvalidParameterError(f"points must have shape (P, 3), got {pts.shape}")
        if not np.isfinite(pts).all():
            raise InvalidParameterError("points must be finite; found NaN or inf")
        result = np.empty(pts.shape[0])
        levels_into(self.section_table, np.ascontiguousarray(pts), self._end_tolerance, self.chi, result)
        return result

    def contains(self, points: ArrayLike) -> np.ndarray:
        """(P,) bool: the point lies on some section plane within that section's wall (level <= 1)."""
        return self.levels(points) <= 1.0

    # ------------------------------------------------------------------ planes and cones

    def end_cap_row(self, query: SectionQuery | None = None) -> tuple[np.ndarray, float]:
        """The end plane as a half-space a^T p <= b: a = t(1) (3,), b = t(1) . m(1). `query` is unused."""
        return self.tangents[-1].copy(), float(self._plane_offsets[-1])

    def start_cap_row(self, query: SectionQuery | None = None) -> tuple[np.ndarray, float]:
        """The start plane as a half-space a^T p <= b: a = -t(0) (3,), b = -t(0) . m(0). `query` is unused."""
        return -self.tangents[0], -float(self._plane_offsets[0])

    def exact_conic_constraint(self, query: SectionQuery) -> tuple[np.ndarray, np.ndarray]:
        """Second-order cone of the exact section: ||L p - c|| <= chi, L = W B^T (2, 3), c = L m (2,).

        For a reference solver (clarabel, casadi): with p = p0 + J_p v dt this is ||L J_p dt v + L p0 - c||
        <= chi, the exact (non-linearised) section constraint.
        """
        lin = query.world_whitening.copy()
        return lin, lin @ query.center
