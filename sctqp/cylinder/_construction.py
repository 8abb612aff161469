"""Numeric helpers of the cylinder's constructors: input arrays, section chords, SPD inverses."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sctqp.cylinder.frames import chord_tangents
from sctqp.errors import InvalidParameterError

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
