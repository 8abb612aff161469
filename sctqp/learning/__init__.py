"""Learning: reference distribution (GMM/GMR) and Kernelized Movement Primitives (via-points, corrections)."""

from sctqp.learning.kmp import KERNEL_THRESHOLD, KMP
from sctqp.learning.reference import (
    GaussianMixtureRegression,
    ReferenceDistribution,
    fit_gmm,
    fit_reference_distribution,
)

__all__ = [
    "KERNEL_THRESHOLD",
    "KMP",
    "GaussianMixtureRegression",
    "ReferenceDistribution",
    "fit_gmm",
    "fit_reference_distribution",
]
