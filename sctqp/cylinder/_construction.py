"""Numeric helpers of the cylinder's constructors: input arrays, section chords, SPD inverses, and the
steps of `GeneralizedCylinder.from_trajectory` / `from_kmp` / `from_demonstrations` (checks, tangents,
whitenings, the KMP's sections, the demonstrations' moments)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sctqp.cylinder.frames import arc_length_phases, chord_tangents, estimate_tangents, unit_tangents
from sctqp.errors import InvalidDemonstrationError, InvalidParameterError

#: from_kmp's default chord baseline, in units of the local in-plane section size chi sqrt(tr C - t^T C t)
#: (measured trade-off: docs/decisions/0015-regular-tubes.md).
SECTION_BASELINE_FACTOR = 1.5


def as_float_array(name: str, value: ArrayLike, shape_text: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name} must be a numeric array of shape {shape_text}: {exc}") from exc
    return array


def section_chords(points: np.ndarray, covariance: np.ndarray, chi: float) -> np.ndarray:
    """(M, 3) from_kmp's tangents: chords over SECTION_BASELINE_FACTOR x the local in-plane section size.

    The in-plane size is chi sqrt(tr C - t^T C t) (m), the root of the trace of the covariance projected on
    the section plane (>= the largest semi-axis of the section), with t from a first pass of chords over
    chi sqrt(tr C): the tangential variance (the demonstrations' spread in timing) does not widen it.
    """
    trace = covariance[:, 0, 0] + covariance[:, 1, 1] + covariance[:, 2, 2]
    first = chord_tangents(points, chi * np.sqrt(np.maximum(trace, 0.0)))
    norm = np.sqrt(np.einsum("ij,ij->i", first, first))
    unit = first / np.where(norm > 0.0, norm, 1.0)[:, None]
    in_plane = trace - np.einsum("ni,nij,nj->n", unit, covariance, unit)
    return chord_tangents(points, (SECTION_BASELINE_FACTOR * chi) * np.sqrt(np.maximum(in_plane, 0.0)))


def check_sections(n_sections: int) -> int:
    if isinstance(n_sections, bool) or not isinstance(n_sections, (int, np.integer)) or n_sections < 2:
        raise InvalidParameterError(f"n_sections must be an integer >= 2, got {n_sections!r}")
    return int(n_sections)


def symmetric_pd_inverse(cov: np.ndarray) -> np.ndarray:
    """Vectorised inverse of (M, 3, 3) symmetric positive definite matrices (adjugate formula).

    Raises:
        InvalidParameterError: a matrix is not symmetric (relative 1e-9) or not positive definite
            (Sylvester's criterion on the leading minors).
    """
    scale = np.abs(cov).max(axis=(1, 2))
    asym = np.abs(cov - cov.transpose(0, 2, 1)).max(axis=(1, 2))
    bad = np.flatnonzero(asym > 1e-9 * scale)
    if bad.size:
        raise InvalidParameterError(
            f"covariances must be symmetric; covariances[{int(bad[0])}] differs from its transpose by "
            f"{float(asym[bad[0]]):.3g}"
        )
    c = 0.5 * (cov + cov.transpose(0, 2, 1))
    a, b, cc = c[:, 0, 0], c[:, 0, 1], c[:, 0, 2]
    d, e, f = c[:, 1, 1], c[:, 1, 2], c[:, 2, 2]
    cof00 = d * f - e * e
    cof01 = cc * e - b * f
    cof02 = b * e - cc * d
    det = a * cof00 + b * cof01 + cc * cof02
    minor2 = a * d - b * b
    tiny = 1e-15 * np.maximum(scale, 1e-300)
    not_pd = (a <= tiny) | (minor2 <= tiny * tiny) | (det <= tiny**3)
    if not_pd.any():
        k = int(np.flatnonzero(not_pd)[0])
        eig = np.linalg.eigvalsh(c[k])
        raise InvalidParameterError(
            f"covariances must be positive definite; covariances[{k}] has eigenvalues {eig.tolist()} "
            f"(add a variance floor or regularise the model)"
        )
    inv = np.empty_like(c)
    inv[:, 0, 0] = cof00
    inv[:, 0, 1] = inv[:, 1, 0] = cof01
    inv[:, 0, 2] = inv[:, 2, 0] = cof02
    inv[:, 1, 1] = a * f - cc * cc
    inv[:, 1, 2] = inv[:, 2, 1] = b * cc - a * e
    inv[:, 2, 2] = minor2
    inv /= det[:, None, None]
    return inv


def check_trajectory(
    phases: ArrayLike, means: ArrayLike, covariances: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """from_trajectory's arrays, checked: phases (M,) strictly increasing with M >= 2, means (M, 3) m,
    covariances (M, 3, 3) m^2, all finite float64 (symmetry and definiteness: `symmetric_pd_inverse`)."""
    s = as_float_array("phases", phases, "(M,)")
    mu = as_float_array("means", means, "(M, 3)")
    cov = as_float_array("covariances", covariances, "(M, 3, 3)")
    if s.ndim != 1 or s.shape[0] < 2:
        raise InvalidParameterError(f"phases must have shape (M,) with M >= 2, got shape {s.shape}")
    m = s.shape[0]
    if mu.shape != (m, 3):
        raise InvalidParameterError(f"means must have shape ({m}, 3) to match phases, got {mu.shape}")
    if cov.shape != (m, 3, 3):
        raise InvalidParameterError(
            f"covariances must have shape ({m}, 3, 3) to match phases, got {cov.shape}"
        )
    for name, array in (("phases", s), ("means", mu), ("covariances", cov)):
        if not np.isfinite(array).all():
            raise InvalidParameterError(f"{name} must be finite; found NaN or inf")
    steps = np.diff(s)
    if not (steps > 0.0).all():
        bad = int(np.flatnonzero(steps <= 0.0)[0])
        raise InvalidParameterError(
            f"phases must be strictly increasing; phases[{bad + 1}] = {s[bad + 1]!r} "
            f"<= phases[{bad}] = {s[bad]!r}"
        )
    return s, mu, cov


def section_tangents(
    s: np.ndarray, mu: np.ndarray, tangents: ArrayLike | None, tangent_baseline: float | None
) -> np.ndarray:
    """(M, 3) unit tangents of from_trajectory: chords over `tangent_baseline` (m), else the directions of
    `tangents` (M, 3), else finite differences of the means mu (M, 3) over the phases s (M,)."""
    m = s.shape[0]
    if tangent_baseline is not None:
        if tangents is not None:
            raise InvalidParameterError("give either tangents or tangent_baseline, not both")
        if not (
            isinstance(tangent_baseline, (int, float))
            and math.isfinite(tangent_baseline)
            and tangent_baseline > 0.0
        ):
            raise InvalidParameterError(
                f"tangent_baseline must be a finite length > 0 (m), got {tangent_baseline!r}"
            )
        derivative = chord_tangents(mu, float(tangent_baseline))
    elif tangents is None:
        derivative = estimate_tangents(s, mu)
    else:
        derivative = as_float_array("tangents", tangents, "(M, 3)")
        if derivative.shape != (m, 3):
            raise InvalidParameterError(
                f"tangents must have shape ({m}, 3) to match phases, got {derivative.shape}"
            )
        if not np.isfinite(derivative).all():
            raise InvalidParameterError("tangents must be finite; found NaN or inf")
    return unit_tangents(derivative)


def section_whitenings(cov: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """(M, 2, 2) upper-triangular whitenings W with W^T W = B^T C^-1 B of the covariances cov (M, 3, 3) m^2
    in the section bases B = [e1 e2] (e1, e2 (M, 3) each)."""
    m = cov.shape[0]
    precision = symmetric_pd_inverse(cov)  # (M, 3, 3) C^-1, validates symmetry and definiteness
    # P = B^T C^-1 B (the inverse section shape), entries p11, p12, p22
    pe1 = np.einsum("nij,nj->ni", precision, e1)
    p11 = np.einsum("ni,ni->n", e1, pe1)
    p12 = np.einsum("ni,ni->n", e2, pe1)
    p22 = np.einsum("ni,nij,nj->n", e2, precision, e2)
    # W = L^T with P = L L^T (2x2 Cholesky), so W^T W = P = S^-1
    w11 = np.sqrt(p11)
    w12 = p12 / w11
    w22 = np.sqrt(p22 - w12 * w12)
    whitening = np.zeros((m, 2, 2))
    whitening[:, 0, 0] = w11
    whitening[:, 0, 1] = w12
    whitening[:, 1, 1] = w22
    return whitening


def kmp_sections(
    kmp: Any,
    grid: np.ndarray,
    grid_mean: np.ndarray,
    grid_covariance: np.ndarray,
    sampling: str,
    chi_value: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """from_kmp's section phases (n,), means (n, 3) m and covariances (n, 3, 3) m^2 from the KMP's
    prediction on the uniform grid (n,) of phases: the grid itself (`sampling="phase"`) or sections uniform
    in axial arc length."""
    n = grid.shape[0]
    if sampling == "phase":
        phases, mean, covariance = grid, grid_mean, grid_covariance
    else:
        # axial arc length: progress along the smoothed tangent (sideways wiggles do not count)
        grid_axis = section_chords(grid_mean, grid_covariance, chi_value)
        phases = arc_length_phases(grid, grid_mean, n, tangents=grid_axis)
        # the mean alone (a KMP caches the grid's covariance; predicting it here would evict that)
        predict_mean = getattr(kmp, "predict_mean", None)
        mean = predict_mean(phases) if predict_mean is not None else kmp.predict(phases)[0]
        index = np.minimum((phases * (n - 1)).astype(np.intp), n - 2)
        weight = (phases - grid[index]) * (n - 1)
        covariance = grid_covariance[index]
        covariance *= (1.0 - weight)[:, None, None]
        covariance += weight[:, None, None] * grid_covariance[index + 1]
    return phases, mean, covariance


def demonstration_moments(
    demos: Any, n: int, variance_floor: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """from_demonstrations' phases (n,), mean positions (n, 3) m and sample covariances (n, 3, 3) m^2 (ddof
    = 1, plus variance_floor * I) of `demos.resample(n)`."""
    if hasattr(demos, "require_spread"):
        demos.require_spread(2)
    phases, positions = demos.resample(n)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[1:] != (n, 3):
        raise InvalidDemonstrationError(
            f"demos.resample({n}) must return positions of shape (n_demos, {n}, 3), got {positions.shape}"
        )
    n_demos = positions.shape[0]
    if n_demos < 2:
        raise InvalidDemonstrationError(
            f"a cylinder from raw demonstrations needs at least 2 demonstrations to estimate a spread, "
            f"got {n_demos}"
        )
    mean = positions.mean(axis=0)
    offsets = positions - mean
    covariance = np.einsum("dni,dnj->nij", offsets, offsets) / (n_demos - 1)
    covariance[:, [0, 1, 2], [0, 1, 2]] += variance_floor
    return phases, mean, covariance
