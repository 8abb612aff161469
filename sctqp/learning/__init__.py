"""Learning: reference distribution (GMM/GMR) and Kernelized Movement Primitives (via-points, corrections).

Modules: :mod:`~sctqp.learning.reference` (GMM/GMR), :mod:`~sctqp.learning.kmp` (the KMP),
:mod:`~sctqp.learning.system` (kernel, factored K + lambda Sigma, via-point updates),
:mod:`~sctqp.learning.covariance` (C(s)), :mod:`~sctqp.learning.corrections` (eq. 2 corrections),
:mod:`~sctqp.learning.cholesky` (factor helpers), :mod:`~sctqp.learning.orientation` (the orientation KMP on
quaternions' tangent vectors and its OrientationTrack table), :mod:`~sctqp.learning.kmp_parameters` (defaults,
limits), :mod:`~sctqp.learning.kmp_corrections` (the KMP's correction API), :mod:`~sctqp.learning.lazy`
(parts built on first use), :mod:`~sctqp.learning.checks` (boundary checks). The building blocks in system,
covariance and corrections are used by :class:`KMP` and take already validated arrays; the names below
validate their arguments.
"""

from sctqp.learning.corrections import Corrections
from sctqp.learning.kmp import (
    HYPERPARAMETER_RANGES,
    KMP,
    MAX_CORRECTION_DT,
    MAX_LENGTH_SCALE,
    MAX_SYSTEM_SIZE,
    MIN_REGULARIZED_VARIANCE,
)
from sctqp.learning.orientation import (
    OrientationKMP,
    OrientationTrack,
    markley_mean,
    quaternion_exp,
    quaternion_log,
)
from sctqp.learning.reference import (
    MAX_PHASES,
    GaussianMixtureRegression,
    ReferenceDistribution,
    fit_gmm,
    fit_reference_distribution,
)
from sctqp.learning.system import KERNEL_THRESHOLD

__all__ = [
    "HYPERPARAMETER_RANGES",
    "KERNEL_THRESHOLD",
    "KMP",
    "MAX_CORRECTION_DT",
    "MAX_LENGTH_SCALE",
    "MAX_PHASES",
    "MAX_SYSTEM_SIZE",
    "MIN_REGULARIZED_VARIANCE",
    "Corrections",
    "GaussianMixtureRegression",
    "OrientationKMP",
    "OrientationTrack",
    "ReferenceDistribution",
    "fit_gmm",
    "fit_reference_distribution",
    "markley_mean",
    "quaternion_exp",
    "quaternion_log",
]
