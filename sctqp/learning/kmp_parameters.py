"""The KMP's defaults, limits and argument checks (query phases, the variance floor).

Why these defaults and limits: docs/decisions/0003-two-kernel-widths.md, 0007-variance-floor.md and
0011-learning-limits.md. Every name here is re-exported by :mod:`sctqp.learning.kmp`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sctqp.errors import InvalidParameterError
from sctqp.learning.checks import real_array

#: Default hyper-parameters, chosen so that the calibrated covariance reproduces the bundled demos' GMR
#: covariances (see tests/test_kmp.py for the tolerance reached).
DEFAULT_LENGTH_SCALE = 0.07
DEFAULT_COVARIANCE_LENGTH_SCALE = 0.05
DEFAULT_REGULARIZATION = 0.1
DEFAULT_COVARIANCE_REGULARIZATION = 0.1
DEFAULT_CORRECTION_SPEED = 0.1  # m/s
#: Full width at half maximum of an "arc_bump" correction, metres of path.
DEFAULT_CORRECTION_WIDTH = 0.1

#: Largest system N * D a KMP accepts (construction, fit and appended via-points): 1365 points at D = 3. The
#: factors and the cached covariance operator take about 4 (ND)^2 floats (0.5 GB at the limit).
MAX_SYSTEM_SIZE = 4096

#: Variance floor: lambda * Sigma_n (and lambda_c * Sigma_n) must have eigenvalues >= this (the kernel has
#: unit amplitude; the KMP covariance loses its digits below it). lambda = 0.1: Sigma_n >= (10 um)^2.
MIN_REGULARIZED_VARIANCE = 1e-11

#: Largest length scale accepted (phase units; the phases span [0, 1]).
MAX_LENGTH_SCALE = 10.0

#: Largest correction time step accepted by :meth:`KMP.apply_correction_command` (s).
MAX_CORRECTION_DT = 1.0

# kernel entries vanish (< KERNEL_THRESHOLD) beyond 8.6 length scales: 100 MAX_LENGTH_SCALE is far enough
_FAR_PHASE = 100.0 * MAX_LENGTH_SCALE

#: The keyword arguments of the KMP constructor (also accepted by :meth:`KMP.fit`).
KMP_OPTIONS = frozenset(
    {
        "length_scale",
        "covariance_length_scale",
        "regularization",
        "covariance_regularization",
        "covariance_scale",
        "correction_speed",
    }
)


def query_phases(phases: ArrayLike, what: str = "phases") -> np.ndarray:
    """Query phases (Q,) from a scalar or a 1-D array of finite real numbers (outside [0, 1] allowed).

    Phases farther than _FAR_PHASE from [0, 1] are moved to that distance: every kernel entry is exactly 0
    there already (l <= MAX_LENGTH_SCALE), so the predictions are the same, without overflow.
    """
    s = np.atleast_1d(real_array(phases, what, copy=False))
    if s.ndim != 1:
        raise InvalidParameterError(f"{what} must be a scalar or a 1-D array, got shape {s.shape}")
    return np.clip(s, -_FAR_PHASE, 1.0 + _FAR_PHASE)


def check_variance_floor(covariances: np.ndarray, what: str, regularization: float) -> None:
    """``regularization`` (min(lambda, lambda_c)) times the smallest eigenvalue of each covariance (N, D, D)
    must reach :data:`MIN_REGULARIZED_VARIANCE`; the covariances must be positive definite."""
    smallest = float(np.linalg.eigvalsh(covariances)[:, 0].min())
    lam = regularization
    if not smallest > 0.0:
        raise InvalidParameterError(
            f"{what} must be symmetric positive definite, got smallest eigenvalue {smallest:.3g}"
        )
    if not lam * smallest >= MIN_REGULARIZED_VARIANCE:
        raise InvalidParameterError(
            f"{what}: smallest eigenvalue {smallest:.3g} times min(regularization, "
            f"covariance_regularization) = {lam:g} is {lam * smallest:.3g}; it must be >= "
            f"{MIN_REGULARIZED_VARIANCE:g} (the kernel has unit amplitude; below that the KMP covariance "
            "loses its digits): use larger covariances or regularization"
        )
