"""Rotation-minimising section frames along a sampled curve (double reflection, Wang et al. 2008).

A rotation-minimising frame (RMF, also called Bishop frame or parallel-transport frame) has no twist about
the tangent: its normal vectors rotate only as much as the tangent forces them to. Unlike the Frenet frame it
is defined on straight segments and never flips at inflection points.

The double reflection method maps the frame at sample i to sample i + 1 by two reflections: the first in the
plane bisecting the chord x_{i+1} - x_i, the second in the plane that then brings the reflected tangent onto
t_{i+1}. Their product Q_i is a rotation with Q_i t_i = t_{i+1}; the frame is r_{i+1} = Q_i r_i.

The textbook algorithm is a sequential loop. Here it is vectorised exactly: every sample gets an arbitrary
reference frame (a_i, b_i) normal to t_i, Q_i a_i is computed for all i at once, and its angle theta_i in the
next reference frame is the rotation the transport adds on that step. The transported frame is then
r_i = cos(phi_i) a_i + sin(phi_i) b_i with phi = cumsum(theta), a cumulative sum instead of a loop, with no
drift in orthonormality.
"""

from __future__ import annotations

import numba
import numpy as np

from sctqp.errors import InvalidParameterError

__all__ = [
    "arc_length_phases",
    "chord_tangents",
    "estimate_tangents",
    "rotation_minimising_frames",
    "unit_tangents",
]

_DEGENERATE = 1e-24  # squared length below which a reflection vector counts as zero (unit-tangent scale)


def estimate_tangents(phases: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Finite-difference derivative d points / d phase (np.gradient, second order, non-uniform spacing).

    Args:
        phases: (M,) strictly increasing.
        points: (M, 3).

    Returns:
        (M, 3) derivative, not normalised.
    """
    if points.shape[0] == 2:
        d = (points[1] - points[0]) / (phases[1] - phases[0])
        return np.stack([d, d])
    return np.gradient(points, phases, axis=0, edge_order=2)


def arc_length_phases(
    phases: np.ndarray,
    points: np.ndarray,
    n_samples: int,
    *,
    tangents: np.ndarray | None = None,
    phase_weight: float = 0.02,
) -> np.ndarray:
    """Phases (n_samples,) spaced uniformly in (axial) arc length along the polyline through `points`.

    The measure made uniform is (1 - w) sigma(s) / sigma(s_M) + w (s - s_0) / (s_M - s_0), with w =
    `phase_weight` and sigma the polyline's arc length or, with `tangents`, its axial length: each step
    x_{i+1} - x_i counts only with its component along the mean of the unit tangents at its ends (and not
    at all when that is negative), so sideways wiggles of the curve, which do not advance the section
    planes, do not attract samples either. The small share of uniform phase keeps the measure strictly
    increasing where the curve does not move, so the returned phases are strictly increasing, start at
    phases[0] and end at phases[-1]. Where the curve moves slowly (a regression mean near the rest poses at
    the start and the end of a motion) the samples thin out; where it moves fast they crowd.

    Args:
        phases: (M,) strictly increasing phases of `points`, M >= 2.
        points: (M, 3) samples of the curve, m; dense enough that the polyline resolves it.
        n_samples: number of phases returned, >= 2.
        tangents: optional (M, 3) tangent directions at `points` (any positive length).
        phase_weight: w in (0, 1].

    Returns:
        (n_samples,) phases, interpolated linearly in the measure between the given phases.
    """
    step = np.diff(points, axis=0)
    if tangents is None:
        lengths = np.sqrt(np.einsum("ij,ij->i", step, step))
    else:
        norms = np.linalg.norm(tangents, axis=1, keepdims=True)
        unit = tangents / np.where(norms > 0.0, norms, 1.0)
        axis = unit[:-1] + unit[1:]
        axis_norm = np.linalg.norm(axis, axis=1)
        along = np.einsum("ij,ij->i", step, axis) / np.where(axis_norm > 0.0, axis_norm, 1.0)
        lengths = np.maximum(along, 0.0)
    arc = np.concatenate([[0.0], np.cumsum(lengths)])
    span = float(phases[-1] - phases[0])
    uniform = (phases - phases[0]) / span
    measure = phase_weight * uniform
    if arc[-1] > 0.0:
        measure += (1.0 - phase_weight) / arc[-1] * arc
    else:
        measure = uniform
    targets = np.linspace(0.0, float(measure[-1]), n_samples)
    out = np.interp(targets, measure, phases)
    out[0], out[-1] = phases[0], phases[-1]
    return out


def chord_tangents(points: np.ndarray, baseline: float | np.ndarray) -> np.ndarray:
    """Tangent directions from chords spanning `baseline` metres of arc length, centred on each sample.

    t_i is the direction of x(sigma_i + baseline / 2) - x(sigma_i - baseline / 2) on the polyline through
    `points` (sigma: arc length, the window clamped to the curve's ends). Wiggles of the curve shorter than
    the baseline (e.g. a nearly stationary regression mean at the start and end of a motion) then no longer
    turn the section planes. Compiled (numba): a cylinder rebuild during a correction calls it four times.

    Args:
        points: (M, 3), m.
        baseline: chord length, m, > 0: one value, or (M,) one per sample (a local baseline).

    Returns:
        (M, 3) chord vectors (not normalised; zero if the curve does not move).
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    m = pts.shape[0]
    widths = np.ascontiguousarray(np.broadcast_to(np.asarray(baseline, dtype=np.float64), (m,)))
    if m < 2:
        return np.zeros_like(pts)
    return _chord_tangents_kernel(pts, widths)


@numba.njit(cache=True)
def _polyline_point(points: np.ndarray, arc: np.ndarray, target: float, out: np.ndarray) -> None:
    """Point at arc length `target` in [0, arc[-1]] on the polyline (segment: last i, arc[i] <= target)."""
    m = arc.shape[0]
    lo = 0
    hi = m  # first index with arc[index] > target, by bisection (searchsorted, side="right")
    while lo < hi:
        mid = (lo + hi) // 2
        if arc[mid] <= target:
            lo = mid + 1
        else:
            hi = mid
    index = min(max(lo - 1, 0), m - 2)
    span = arc[index + 1] - arc[index]
    weight = (target - arc[index]) / span if span > 0.0 else 0.0
    for k in range(3):
        out[k] = points[index, k] + weight * (points[index + 1, k] - points[index, k])


@numba.njit(cache=True)
def _chord_tangents_kernel(points: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """(M, 3) chords of :func:`chord_tangents`, points (M, 3) with M >= 2, widths (M,) baselines (m)."""
    m = points.shape[0]
    arc = np.empty(m)
    arc[0] = 0.0
    for i in range(m - 1):
        dx = points[i + 1, 0] - points[i, 0]
        dy = points[i + 1, 1] - points[i, 1]
        dz = points[i + 1, 2] - points[i, 2]
        arc[i + 1] = arc[i] + np.sqrt(dx * dx + dy * dy + dz * dz)
    total = arc[m - 1]
    out = np.empty((m, 3))
    low = np.empty(3)
    high = np.empty(3)
    for i in range(m):
        half = 0.5 * widths[i]
        lower = min(max(arc[i] - half, 0.0), total)
        upper = min(max(arc[i] + half, 0.0), total)
        _polyline_point(points, arc, lower, low)
        _polyline_point(points, arc, upper, high)
        for k in range(3):
            out[i, k] = high[k] - low[k]
    return out


def unit_tangents(derivatives: np.ndarray) -> np.ndarray:
    """Normalise tangent vectors; a (near) zero vector takes the direction of its nearest valid neighbour.

    Args:
        derivatives: (M, 3) d m / d s.

    Returns:
        (M, 3) unit tangents.

    Raises:
        InvalidParameterError: when every derivative is zero (the curve is a single point).
    """
    norms = np.sqrt(np.einsum("ij,ij->i", derivatives, derivatives))
    scale = norms.max() if norms.size else 0.0
    valid = norms > 1e-12 * scale
    if not np.isfinite(scale) or scale <= 0.0 or not valid.any():
        raise InvalidParameterError(
            "the directrix does not move: every tangent (d mean / d phase) is zero; "
            "a generalized cylinder needs a curve with a non-zero derivative somewhere"
        )
    if not valid.all():
        # index of the nearest valid sample for each sample (ties go backwards)
        valid_idx = np.flatnonzero(valid)
        pos = np.searchsorted(valid_idx, np.arange(norms.size))
        lower = valid_idx[np.clip(pos - 1, 0, valid_idx.size - 1)]
        upper = valid_idx[np.clip(pos, 0, valid_idx.size - 1)]
        idx = np.arange(norms.size)
        nearest = np.where(np.abs(idx - lower) <= np.abs(upper - idx), lower, upper)
        nearest[valid] = idx[valid]
        derivatives = derivatives[nearest]
        norms = norms[nearest]
    return derivatives / norms[:, None]


def _reference_normals(tangents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arbitrary orthonormal (a_i, b_i) with b_i = t_i x a_i, both normal to t_i. Shapes (M, 3) each."""
    m = tangents.shape[0]
    axis = np.argmin(np.abs(tangents), axis=1)
    a = -tangents * tangents[np.arange(m), axis][:, None]
    a[np.arange(m), axis] += 1.0
    a /= np.sqrt(np.einsum("ij,ij->i", a, a))[:, None]
    b = _cross(tangents, a)
    return a, b


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise cross product of two (M, 3) arrays (written out; faster than np.cross for small M)."""
    out = np.empty_like(u)
    out[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    out[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    out[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return out


def _reflect(vectors: np.ndarray, normals: np.ndarray, squared_norms: np.ndarray) -> np.ndarray:
    """Reflect rows of `vectors` in the planes normal to `normals` (M, 3)."""
    coeff = 2.0 * np.einsum("ij,ij->i", normals, vectors) / squared_norms
    return vectors - coeff[:, None] * normals


def rotation_minimising_frames(
    points: np.ndarray, tangents: np.ndarray, initial_normal: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation-minimising frames by double reflection, vectorised.

    Args:
        points: (M, 3) curve samples x_i (m), M >= 1.
        tangents: (M, 3) unit tangents t_i.
        initial_normal: optional (3,) first normal direction; projected onto the plane normal to t_0.
            Default: the coordinate axis least aligned with t_0, projected.

    Returns:
        e1, e2: (M, 3) each; (e1_i, e2_i, t_i) is a right-handed orthonormal frame, e2 = t x e1, and e1
        is transported along the curve without twist about the tangent.

    Steps whose chord is (nearly) zero, or where the chord reflection already maps t_i onto t_{i+1}
    (a cusp), fall back to the minimal rotation taking t_i to t_{i+1} (reflections normal to t_i and to
    t_i + t_{i+1}); an exact reversal t_{i+1} = -t_i is turned by pi about the reference normal b_i.
    """
    a, b = _reference_normals(tangents)
    m = points.shape[0]
    phi = np.zeros(m)
    if m > 1:
        t0, t1 = tangents[:-1], tangents[1:]
        v1 = points[1:] - points[:-1]
        c1 = np.einsum("ij,ij->i", v1, v1)
        t_l = _reflect(t0, v1, np.where(c1 > 0.0, c1, 1.0))
        v2 = t1 - t_l
        c2 = np.einsum("ij,ij->i", v2, v2)
        # relative test of the chord length against the step's scale keeps this unit-free
        chord_scale = np.maximum(c1, 1e-300)
        degenerate = (c1 <= 1e-24 * np.max(chord_scale)) | (c2 <= _DEGENERATE)
        if degenerate.any():
            v1 = np.where(degenerate[:, None], t0, v1)
            c1 = np.where(degenerate, 1.0, c1)
            v2_alt = t0 + t1
            c2_alt = np.einsum("ij,ij->i", v2_alt, v2_alt)
            reversal = c2_alt <= _DEGENERATE
            v2_alt = np.where(reversal[:, None], a[:-1], v2_alt)
            c2_alt = np.where(reversal, 1.0, c2_alt)
            v2 = np.where(degenerate[:, None], v2_alt, v2)
            c2 = np.where(degenerate, c2_alt, c2)
        transported = _reflect(_reflect(a[:-1], v1, np.where(c1 > 0.0, c1, 1.0)), v2, c2)
        theta = np.arctan2(
            np.einsum("ij,ij->i", transported, b[1:]), np.einsum("ij,ij->i", transported, a[1:])
        )
        np.cumsum(theta, out=phi[1:])
    if initial_normal is not None:
        n0 = np.asarray(initial_normal, dtype=float)
        phi += np.arctan2(n0 @ b[0], n0 @ a[0])
    cos_phi = np.cos(phi)[:, None]
    sin_phi = np.sin(phi)[:, None]
    e1 = cos_phi * a + sin_phi * b
    e2 = cos_phi * b - sin_phi * a
    return e1, e2
