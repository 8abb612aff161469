"""The KMP's defaults, limits and argument checks (query phases, the variance floor).

Why these defaults and limits: docs/decisions/0003-two-kernel-widths.md, 0007-variance-floor.md,
0011-learning-limits.md and, for the hyper-parameters' ranges (:data:`HYPERPARAMETER_RANGES`, measured on the
bundled demonstrations), 0104-kmp-hyperparameter-ranges.md. The KMP checks its hyper-parameters with
:func:`checked_hyperparameter`, and so does every loader of a skill file.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sctqp.errors import InvalidParameterError
from sctqp.learning.checks import bounded_number, real_array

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

#: Length scales l and l_c accepted (phase units; the phases span [0, 1]). Below MIN_LENGTH_SCALE the
#: kernel no longer couples the neighbours of the densest reference a KMP takes (1365 points, spacing
#: 7.3e-4: k = 0.77 at l = 1e-3, 2.8e-12 at 1e-4) and the mean falls to zero between reference points; the
#: arithmetic itself fails below 5e-155 (l^2 underflows). Above MAX_LENGTH_SCALE the kernel is flat on [0, 1].
MIN_LENGTH_SCALE = 1e-3
MAX_LENGTH_SCALE = 10.0

#: Regularizations lambda and lambda_c accepted (dimensionless). cond(K + lambda Sigma) on the bundled
#: demonstrations is 1e13 to 1e14 at lambda = 1e-6 and 1e16 to 3e18 at 1e-9 (no digit left); above
#: MAX_REGULARIZATION lambda Sigma swamps the unit kernel and the mean shrinks towards the origin (off by 27 %
#: of the path's span at 1e3, 80 % at 1e4, all of it at 1e6). The variance floor still applies.
MIN_REGULARIZATION = 1e-6
MAX_REGULARIZATION = 1e3

#: A fixed covariance scale c accepted (units of the reference covariances: m^2, rad^2 for orientation):
#: the range of variances a reference may hold, from the variance floor to reference.MAX_REFERENCE_VALUE.
#: Outside it the cylinder is degenerate (c <= 1e-100: no tangent) or overflows (c = 1e300).
MIN_COVARIANCE_SCALE = 1e-11
MAX_COVARIANCE_SCALE = 1e6

#: correction_speed accepted (m/s; rad/s for an orientation KMP). At MAX_CORRECTION_SPEED the mean moves
#: faster than any modelled arm can follow (the Panda's 1.7 m/s and 2.5 rad/s are the fastest); at
#: MIN_CORRECTION_SPEED a unit command held for MAX_CORRECTION_DT moves it 1 um, below any arm's
#: repeatability.
MIN_CORRECTION_SPEED = 1e-6
MAX_CORRECTION_SPEED = 2.0

#: Every hyper-parameter's (minimum, maximum, unit), in the order of a skill file's ``kmp_hyperparameters``.
HYPERPARAMETER_RANGES: dict[str, tuple[float, float, str]] = {
    "length_scale": (MIN_LENGTH_SCALE, MAX_LENGTH_SCALE, "phase units"),
    "covariance_length_scale": (MIN_LENGTH_SCALE, MAX_LENGTH_SCALE, "phase units"),
    "regularization": (MIN_REGULARIZATION, MAX_REGULARIZATION, ""),
    "covariance_regularization": (MIN_REGULARIZATION, MAX_REGULARIZATION, ""),
    "correction_speed": (MIN_CORRECTION_SPEED, MAX_CORRECTION_SPEED, "m/s, rad/s for orientation"),
    "covariance_scale": (MIN_COVARIANCE_SCALE, MAX_COVARIANCE_SCALE, "m^2, rad^2 for orientation"),
}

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


def checked_hyperparameter(name: str, value: object) -> float:
    """``value`` as a float within ``HYPERPARAMETER_RANGES[name]``, else InvalidParameterError naming ``name``
    and the range."""
    minimum, maximum, unit = HYPERPARAMETER_RANGES[name]
    return bounded_number(value, name, minimum=minimum, maximum=maximum, unit=unit)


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
