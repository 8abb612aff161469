"""Reference trajectory distribution {s_n, mu_n, Sigma_n} and its estimation by GMM + GMR.

A Gaussian mixture model (scikit-learn, full covariances) is fitted to the joint samples (s, x) of all
demonstrations resampled on a common phase grid; Gaussian mixture regression then conditions it on s at
``n_phases`` evenly spaced phases in [0, 1]:

    h_k(s) = pi_k N(s | m_k^s, S_k^ss) / sum_j pi_j N(s | m_j^s, S_j^ss)
    m_k(s) = m_k^x + S_k^xs (S_k^ss)^-1 (s - m_k^s),     C_k = S_k^xx - S_k^xs (S_k^ss)^-1 S_k^sx
    mu(s) = sum_k h_k m_k(s),                             Sigma(s) = sum_k h_k (C_k + m_k m_k^T) - mu mu^T
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sctqp.demos import DemonstrationSet
from sctqp.errors import InvalidParameterError

#: Added to the diagonal of every GMM covariance (phase^2 and m^2 alike; 1e-6 m^2 = (1 mm)^2).
DEFAULT_REG_COVAR = 1e-6


@dataclass(frozen=True)
class ReferenceDistribution:
    """Phases (N,) in [0, 1], means (N, D), covariances (N, D, D) symmetric positive definite."""

    phases: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def __post_init__(self) -> None:
        s = np.array(self.phases, dtype=np.float64)
        m = np.array(self.means, dtype=np.float64)
        c = np.array(self.covariances, dtype=np.float64)
        if s.ndim != 1 or s.shape[0] < 1:
            raise InvalidParameterError(f"reference phases must have shape (N,) with N >= 1, got {s.shape}")
        n = s.shape[0]
        if m.ndim != 2 or m.shape[0] != n or m.shape[1] < 1:
            raise InvalidParameterError(f"reference means must have shape ({n}, D), got {m.shape}")
        d = m.shape[1]
        if c.shape != (n, d, d):
            raise InvalidParameterError(
                f"reference covariances must have shape ({n}, {d}, {d}), got {c.shape}"
            )
        for name, a in (("phases", s), ("means", m), ("covariances", c)):
            if not np.all(np.isfinite(a)):
                raise InvalidParameterError(f"reference {name} contain NaN or inf; all values must be finite")
        asym = np.abs(c - np.swapaxes(c, 1, 2)).max(axis=(1, 2))
        scale = np.abs(c).max(axis=(1, 2))
        bad = np.flatnonzero(asym > 1e-9 * np.maximum(scale, 1e-300))
        if bad.size:
            raise InvalidParameterError(
                f"reference covariance {int(bad[0])} is not symmetric (max |C - C^T| = {asym[bad[0]]:.3g}); "
                "covariances must be symmetric positive definite"
            )
        c = 0.5 * (c + np.swapaxes(c, 1, 2))
        eig_min = np.linalg.eigvalsh(c)[:, 0]
        bad = np.flatnonzero(eig_min <= 0.0)
        if bad.size:
            raise InvalidParameterError(
                f"reference covariance {int(bad[0])} is not positive definite (smallest eigenvalue "
                f"{eig_min[bad[0]]:.3g}); covariances must be symmetric positive definite"
            )
        for a in (s, m, c):
            a.flags.writeable = False
        object.__setattr__(self, "phases", s)
        object.__setattr__(self, "means", m)
        object.__setattr__(self, "covariances", c)

    @property
    def n_points(self) -> int:
        return int(self.phases.shape[0])

    @property
    def dim(self) -> int:
        return int(self.means.shape[1])


@dataclass(frozen=True)
class GaussianMixtureRegression:
    """A GMM on (s, x) (weights (K,), means (K, 1 + D), covariances (K, 1 + D, 1 + D)) conditioned on s."""

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def condition(self, phases: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Conditional mean (Q, D) and covariance (Q, D, D) of x given s, for phases (Q,). Vectorised."""
        s = np.atleast_1d(np.asarray(phases, dtype=np.float64))
        ms = self.means[:, 0]  # (K,)
        mx = self.means[:, 1:]  # (K, D)
        sss = self.covariances[:, 0, 0]  # (K,)
        sxs = self.covariances[:, 1:, 0]  # (K, D)
        sxx = self.covariances[:, 1:, 1:]  # (K, D, D)
        # responsibilities in log space for robustness far from a component
        diff = s[:, None] - ms[None, :]  # (Q, K)
        log_h = np.log(self.weights)[None, :] - 0.5 * (diff**2 / sss + np.log(2.0 * np.pi * sss))
        log_h -= log_h.max(axis=1, keepdims=True)
        h = np.exp(log_h)
        h /= h.sum(axis=1, keepdims=True)
        gain = sxs / sss[:, None]  # (K, D)
        cond_means = mx[None, :, :] + diff[:, :, None] * gain[None, :, :]  # (Q, K, D)
        cond_cov = sxx - gain[:, :, None] * sxs[:, None, :]  # (K, D, D)
        mean = np.einsum("qk,qkd->qd", h, cond_means)
        second = np.einsum("qk,kde->qde", h, cond_cov) + np.einsum(
            "qk,qkd,qke->qde", h, cond_means, cond_means
        )
        cov = second - mean[:, :, None] * mean[:, None, :]
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        return mean, cov


def fit_gmm(
    demos: DemonstrationSet,
    *,
    n_components: int | None = None,
    rng: np.random.Generator,
    n_samples: int = 100,
    max_components: int = 10,
    reg_covar: float = DEFAULT_REG_COVAR,
) -> GaussianMixtureRegression:
    """GMM (full covariances) on (s, x) of the demos resampled to ``n_samples`` phases; K by BIC when None.

    BIC is evaluated for K = 1 .. ``max_components``. On densely resampled demonstrations it usually keeps
    improving up to the cap (samples along one demonstration are strongly correlated, so BIC overcounts the
    data), so the cap matters: 10 keeps the GMR mean free of blending wiggles on the bundled demos, while 15
    narrowed the goal covariance towards the sample spread but made the mean wiggle near the slow start.
    """
    from sklearn.mixture import GaussianMixture

    demos.require_spread(2)
    grid, positions = demos.resample(n_samples)
    n_demos = positions.shape[0]
    data = np.concatenate([np.broadcast_to(grid, (n_demos, n_samples))[..., None], positions], axis=2)
    data = data.reshape(-1, 1 + positions.shape[2])
    if n_components is not None:
        if int(n_components) != n_components or not 1 <= n_components <= n_samples:
            raise InvalidParameterError(
                f"n_components must be an integer in [1, {n_samples}], got {n_components!r}"
            )
        candidates = [int(n_components)]
    else:
        candidates = list(range(1, max(1, min(max_components, n_samples)) + 1))
    seed = int(rng.integers(0, 2**31 - 1))
    best = None
    best_bic = np.inf
    for k in candidates:
        gmm = GaussianMixture(
            n_components=k,
            covariance_type="full",
            reg_covar=reg_covar,
            random_state=seed,
            n_init=1,
            max_iter=200,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ConvergenceWarning: the BIC comparison still holds
            gmm.fit(data)
        bic = gmm.bic(data)
        if bic < best_bic:
            best, best_bic = gmm, bic
    assert best is not None
    return GaussianMixtureRegression(
        weights=np.asarray(best.weights_, dtype=np.float64),
        means=np.asarray(best.means_, dtype=np.float64),
        covariances=np.asarray(best.covariances_, dtype=np.float64),
    )


def fit_reference_distribution(
    demos: DemonstrationSet,
    *,
    n_phases: int = 100,
    n_components: int | None = None,
    rng: np.random.Generator,
    n_samples: int = 100,
    reg_covar: float = DEFAULT_REG_COVAR,
) -> ReferenceDistribution:
    """GMM on (s, x) (components by BIC when ``n_components`` is None), GMR at linspace(0, 1, n_phases).

    Needs at least 2 demonstrations. ``n_samples`` phases per demonstration feed the GMM.
    """
    if int(n_phases) != n_phases or n_phases < 2:
        raise InvalidParameterError(f"n_phases must be an integer >= 2, got {n_phases!r}")
    gmr = fit_gmm(demos, n_components=n_components, rng=rng, n_samples=n_samples, reg_covar=reg_covar)
    phases = np.linspace(0.0, 1.0, int(n_phases))
    means, covariances = gmr.condition(phases)
    return ReferenceDistribution(phases, means, covariances)
