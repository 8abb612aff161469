"""Reference trajectory distribution {s_n, mu_n, Sigma_n} and its estimation by GMM + GMR.

A Gaussian mixture model (full covariances) is fitted to the joint samples (s, x) of all demonstrations
resampled on a common phase grid; Gaussian mixture regression then conditions it on s at ``n_phases`` evenly
spaced phases in [0, 1] (the second-moment form of Sigma(s) includes the spread of the component means):

    h_k(s) = pi_k N(s | m_k^s, S_k^ss) / sum_j pi_j N(s | m_j^s, S_j^ss)
    m_k(s) = m_k^x + S_k^xs (S_k^ss)^-1 (s - m_k^s),     C_k = S_k^xx - S_k^xs (S_k^ss)^-1 S_k^sx
    mu(s) = sum_k h_k m_k(s),                             Sigma(s) = sum_k h_k (C_k + m_k m_k^T) - mu mu^T

By default the components are phase windows (Calinon's time-based segmentation, kept fixed instead of being
handed to EM) and their number is chosen by leave-one-demonstration-out predictive likelihood, so the
covariance follows the demonstrations' spread (measurements and the comparison with EM + BIC:
docs/decisions/0012-phase-window-gmm.md).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from sctqp.demos import DemonstrationSet
from sctqp.errors import InvalidParameterError
from sctqp.learning.checks import integer, positive_number, real_array

#: Added to the diagonal of every GMM covariance (phase^2 and m^2 alike; 1e-6 m^2 = (1 mm)^2).
DEFAULT_REG_COVAR = 1e-6

#: Standard deviation of the phase gate of a phase-windowed component, in units of the window width 1 / K
#: (its effect: docs/decisions/0012-phase-window-gmm.md).
PHASE_GATE_WIDTH = 0.5


#: Largest magnitude accepted for a reference mean or covariance entry (m and m^2 for positions).
MAX_REFERENCE_VALUE = 1e6

#: Largest number of phases (GMR output points or resampled demonstration samples) the fitting functions take.
MAX_PHASES = 100_000

#: Smallest ratio of the smallest to the largest eigenvalue of a reference covariance.
MIN_CONDITION_RATIO = 1e-12


@dataclass(frozen=True)
class ReferenceDistribution:
    """Phases (N,) strictly increasing in [0, 1], means (N, D), covariances (N, D, D) symmetric positive
    definite (condition number <= 1 / MIN_CONDITION_RATIO), entries of magnitude <= MAX_REFERENCE_VALUE."""

    phases: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def __post_init__(self) -> None:
        s = real_array(self.phases, "reference phases")
        m = real_array(self.means, "reference means")
        c = real_array(self.covariances, "reference covariances")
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
        if np.any(s < 0.0) or np.any(s > 1.0):
            bad = s[(s < 0.0) | (s > 1.0)][:3]
            raise InvalidParameterError(f"reference phases must lie in [0, 1], got {bad}")
        steps = np.diff(s)
        if np.any(steps <= 0.0):
            i = int(np.flatnonzero(steps <= 0.0)[0])
            raise InvalidParameterError(
                "reference phases must be strictly increasing (sorted, no duplicates), got "
                f"phases[{i}] = {s[i]!r} >= phases[{i + 1}] = {s[i + 1]!r}"
            )
        for name, a in (("means", m), ("covariances", c)):
            if np.abs(a).max() > MAX_REFERENCE_VALUE:
                raise InvalidParameterError(
                    f"reference {name} must have entries of magnitude <= {MAX_REFERENCE_VALUE:g}, got "
                    f"{np.abs(a).max():.3g}"
                )
        asym = np.abs(c - np.swapaxes(c, 1, 2)).max(axis=(1, 2))
        scale = np.abs(c).max(axis=(1, 2))
        bad = np.flatnonzero(asym > 1e-9 * np.maximum(scale, 1e-300))
        if bad.size:
            raise InvalidParameterError(
                f"reference covariance {int(bad[0])} is not symmetric (max |C - C^T| = {asym[bad[0]]:.3g}); "
                "covariances must be symmetric positive definite"
            )
        c = 0.5 * (c + np.swapaxes(c, 1, 2))
        eig = np.linalg.eigvalsh(c)
        eig_min = eig[:, 0]
        bad = np.flatnonzero(~(eig_min > MIN_CONDITION_RATIO * eig[:, -1]) | ~(eig_min > 0.0))
        if bad.size:
            raise InvalidParameterError(
                f"reference covariance {int(bad[0])} is not positive definite (smallest eigenvalue "
                f"{eig_min[bad[0]]:.3g}, largest {eig[bad[0], -1]:.3g}); covariances must be symmetric "
                f"positive definite with eigenvalues within a ratio {MIN_CONDITION_RATIO:g} of each other"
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

    def __post_init__(self) -> None:
        w = real_array(self.weights, "GMM weights")
        m = real_array(self.means, "GMM means")
        c = real_array(self.covariances, "GMM covariances")
        if w.ndim != 1 or w.shape[0] < 1 or np.any(w <= 0.0):
            raise InvalidParameterError(f"GMM weights must be K >= 1 positive numbers, got shape {w.shape}")
        k = w.shape[0]
        if m.ndim != 2 or m.shape[0] != k or m.shape[1] < 2:
            raise InvalidParameterError(f"GMM means must have shape ({k}, 1 + D) with D >= 1, got {m.shape}")
        if c.shape != (k, m.shape[1], m.shape[1]) or np.any(c[:, 0, 0] <= 0.0):
            raise InvalidParameterError(
                f"GMM covariances must have shape ({k}, {m.shape[1]}, {m.shape[1]}) with a positive phase "
                f"variance, got {c.shape}"
            )
        for a in (w, m, c):
            a.flags.writeable = False
        object.__setattr__(self, "weights", w / w.sum())
        object.__setattr__(self, "means", m)
        object.__setattr__(self, "covariances", c)

    def condition(self, phases: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Conditional mean (Q, D) and covariance (Q, D, D) of x given s, for phases (Q,). Vectorised."""
        s = np.atleast_1d(real_array(phases, "phases"))
        if s.ndim != 1:
            raise InvalidParameterError(f"phases must be a scalar or a 1-D array, got shape {s.shape}")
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


def _check_demonstrations(demos: object) -> None:
    if not isinstance(demos, DemonstrationSet):
        raise InvalidParameterError(f"demos must be a DemonstrationSet, got {type(demos).__name__}")


def _check_generator(rng: object) -> None:
    if not isinstance(rng, np.random.Generator):
        raise InvalidParameterError(
            f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got {type(rng).__name__}"
        )


def _joint_samples(grid: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Rows (s, x) (n_demos * n_samples, 1 + D) of grid (n_samples,) and positions (n_demos, n_samples, D)."""
    n_demos, n_samples, _ = positions.shape
    data = np.concatenate([np.broadcast_to(grid, (n_demos, n_samples))[..., None], positions], axis=2)
    return data.reshape(-1, 1 + positions.shape[2])


def _phase_window_statistics(
    grid: np.ndarray, positions: np.ndarray, n_components: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-demonstration weighted sums of the K phase windows: mass (K,), first (n_demos, K, 1 + D), second
    (n_demos, K, 1 + D, 1 + D) moments of z = (s, x).

    Window k weighs the sample at phase s by r_k(s) proportional to N(s | (k + 1/2) / K,
    (PHASE_GATE_WIDTH / K)^2), normalised over k (soft-edged equal-width windows). The weights depend on
    the phase only, so they are shared by all demonstrations and the mass is per demonstration.
    """
    n_demos, n_samples, _ = positions.shape
    centres = (np.arange(n_components) + 0.5) / n_components
    log_r = -0.5 * ((grid[:, None] - centres[None, :]) * (n_components / PHASE_GATE_WIDTH)) ** 2
    r = np.exp(log_r - log_r.max(axis=1, keepdims=True))
    r /= r.sum(axis=1, keepdims=True)  # (n_samples, K)
    z = np.concatenate([np.broadcast_to(grid, (n_demos, n_samples))[..., None], positions], axis=2)
    first = np.einsum("qk,nqi->nki", r, z)
    second = np.einsum("qk,nqi,nqj->nkij", r, z, z)
    return r.sum(axis=0), first, second


def _gmm_from_window_statistics(
    mass: np.ndarray, first: np.ndarray, second: np.ndarray, n_demos: int, reg_covar: float
) -> GaussianMixtureRegression:
    """Weights, means and full covariances (+ ``reg_covar`` I) from summed window moments (see above)."""
    total = mass * n_demos  # (K,)
    means = first / total[:, None]
    covariances = second / total[:, None, None] - means[:, :, None] * means[:, None, :]
    covariances = 0.5 * (covariances + np.swapaxes(covariances, 1, 2)) + reg_covar * np.eye(means.shape[1])
    return GaussianMixtureRegression(weights=total / total.sum(), means=means, covariances=covariances)


def _phase_windowed_gmm(
    grid: np.ndarray, positions: np.ndarray, n_components: int, reg_covar: float
) -> GaussianMixtureRegression:
    """GMM whose K components are local in phase: one M-step with responsibilities fixed by the phase.

    Component k covers the k-th of K equal-width phase windows with soft edges (weights r_k(s), see
    :func:`_phase_window_statistics`); its weight, mean and full covariance (+ ``reg_covar`` I) are the
    r-weighted moments of (s, x) over all demonstrations.
    """
    origin = positions.mean(axis=(0, 1))  # centred moments: no cancellation at mm spreads metres away
    mass, first, second = _phase_window_statistics(grid, positions - origin, n_components)
    gmr = _gmm_from_window_statistics(
        mass, first.sum(axis=0), second.sum(axis=0), positions.shape[0], reg_covar
    )
    means = gmr.means.copy()
    means[:, 1:] += origin
    return GaussianMixtureRegression(weights=gmr.weights, means=means, covariances=gmr.covariances)


def _held_out_log_likelihood(
    gmr: GaussianMixtureRegression, grid: np.ndarray, held_out: np.ndarray, n_fit: int
) -> float:
    """Student-t predictive log-likelihood of one held-out demonstration (n_samples, D) under the GMR.

    A Gaussian fitted to ``n_fit`` demonstrations is over-confident about a new one; the predictive of a new
    draw is a multivariate t with nu = n_fit - D + 1 degrees of freedom and scale Sigma (n_fit + 1) / nu.
    """
    from scipy.special import gammaln

    mean, cov = gmr.condition(grid)
    d = held_out.shape[1]
    nu = float(n_fit - d + 1)
    scale = cov * ((n_fit + 1.0) / nu)
    diff = held_out - mean
    maha = np.einsum("ni,ni->n", diff, np.linalg.solve(scale, diff[..., None])[..., 0])
    log_det = np.linalg.slogdet(scale)[1]
    per_sample = (
        gammaln(0.5 * (nu + d))
        - gammaln(0.5 * nu)
        - 0.5 * d * np.log(nu * np.pi)
        - 0.5 * log_det
        - 0.5 * (nu + d) * np.log1p(maha / nu)
    )
    return float(per_sample.sum())


def select_phase_components(
    demos: DemonstrationSet,
    candidates: Sequence[int],
    *,
    n_samples: int = 100,
    reg_covar: float = DEFAULT_REG_COVAR,
) -> tuple[int, np.ndarray]:
    """Number of phase windows maximising the leave-one-demonstration-out predictive log-likelihood.

    Each demonstration in turn is held out whole (its samples are strongly correlated, so they are never
    split between fit and test), the phase-windowed GMM is fitted on the others and the held-out one is scored
    with the Student-t predictive of :func:`_held_out_log_likelihood`. Needs at least 4 demonstrations (the
    predictive of 3-D positions needs nu >= 1 with one held out). Returns the best K and the scores
    (len(candidates),), summed over the held-out demonstrations, nats.
    """
    _check_demonstrations(demos)
    if len(demos) < 4:
        raise InvalidParameterError(
            "selecting the number of components by leave-one-out needs at least 4 demonstrations, "
            f"got {len(demos)}"
        )
    n_samples = integer(n_samples, "n_samples", minimum=3, maximum=MAX_PHASES)
    reg_covar = positive_number(reg_covar, "reg_covar", maximum=1.0)
    allowed = int(n_samples) // 3
    try:
        valid = len(candidates) > 0 and all(
            integer(k, "candidate", minimum=1, maximum=allowed) == k for k in candidates
        )
    except (InvalidParameterError, TypeError):
        valid = False
    if not valid:
        raise InvalidParameterError(
            f"candidates must be a non-empty list of integers in [1, {allowed}] (n_samples // 3), "
            f"got {list(candidates)!r}"
        )
    grid, positions = demos.resample(int(n_samples))
    positions = positions - positions.mean(axis=(0, 1))  # the score is translation invariant
    n_demos = positions.shape[0]
    scores = np.zeros(len(candidates))
    for c, k in enumerate(candidates):
        # window sums are additive over demonstrations: leaving one out is a subtraction
        mass, first, second = _phase_window_statistics(grid, positions, int(k))
        first_all, second_all = first.sum(axis=0), second.sum(axis=0)
        for held in range(n_demos):
            gmr = _gmm_from_window_statistics(
                mass, first_all - first[held], second_all - second[held], n_demos - 1, reg_covar
            )
            scores[c] += _held_out_log_likelihood(gmr, grid, positions[held], n_demos - 1)
    return int(candidates[int(np.argmax(scores))]), scores


def fit_gmm(
    demos: DemonstrationSet,
    *,
    n_components: int | None = None,
    rng: np.random.Generator,
    n_samples: int = 100,
    max_components: int | None = None,
    reg_covar: float = DEFAULT_REG_COVAR,
    init: Literal["phase", "kmeans"] = "phase",
) -> GaussianMixtureRegression:
    """GMM (full covariances) on (s, x) of the demos resampled to ``n_samples`` phases.

    ``init="phase"`` (default): K components local in phase (see :func:`_phase_windowed_gmm`), K by
    leave-one-demonstration-out predictive likelihood over 2 .. ``max_components`` (default 30, at most
    ``n_samples // 3``) when ``n_components`` is None; with fewer than 4 demonstrations K defaults to
    min(10, cap). Deterministic (``rng`` unused; free EM is not run:
    docs/decisions/0012-phase-window-gmm.md).

    ``init="kmeans"``: scikit-learn EM (k-means initialisation, seeded from ``rng``), K by BIC over
    1 .. ``max_components`` (default 10); its goal covariance comes out several times too wide.
    ``n_samples`` in [3, MAX_PHASES], ``reg_covar`` in (0, 1].
    """
    _check_demonstrations(demos)
    _check_generator(rng)
    demos.require_spread(2)
    if not isinstance(init, str) or init not in ("phase", "kmeans"):
        raise InvalidParameterError(f"init must be 'phase' or 'kmeans', got {init!r}")
    n_samples = integer(n_samples, "n_samples", minimum=3, maximum=MAX_PHASES)
    reg_covar = positive_number(reg_covar, "reg_covar", maximum=1.0)
    limit = n_samples // 3 if init == "phase" else n_samples
    if n_components is not None:
        try:
            n_components = integer(n_components, "n_components", minimum=1, maximum=limit)
        except InvalidParameterError:
            raise InvalidParameterError(
                f"n_components must be an integer in [1, {limit}] (init={init!r}, n_samples={n_samples}), "
                f"got {n_components!r}"
            ) from None
    if max_components is None:
        max_components = 30 if init == "phase" else 10
    else:
        max_components = integer(max_components, "max_components", minimum=1, maximum=MAX_PHASES)
    cap = max(1, min(int(max_components), limit))
    if init == "phase":
        if n_components is not None:
            k = int(n_components)
        elif len(demos) < 4:
            k = min(10, cap)
        else:
            k, _ = select_phase_components(
                demos, list(range(min(2, cap), cap + 1)), n_samples=n_samples, reg_covar=reg_covar
            )
        grid, positions = demos.resample(n_samples)
        return _phase_windowed_gmm(grid, positions, k, reg_covar)
    return _fit_gmm_em(demos, n_components, rng=rng, n_samples=n_samples, cap=cap, reg_covar=reg_covar)


def _fit_gmm_em(
    demos: DemonstrationSet,
    n_components: int | None,
    *,
    rng: np.random.Generator,
    n_samples: int,
    cap: int,
    reg_covar: float,
) -> GaussianMixtureRegression:
    """scikit-learn EM (k-means initialisation) with K = ``n_components`` or the BIC-best in 1 .. ``cap``."""
    from sklearn.mixture import GaussianMixture

    grid, positions = demos.resample(n_samples)
    data = _joint_samples(grid, positions)
    candidates = [int(n_components)] if n_components is not None else list(range(1, cap + 1))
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
    init: Literal["phase", "kmeans"] = "phase",
) -> ReferenceDistribution:
    """GMM on (s, x) (:func:`fit_gmm`; K chosen when ``n_components`` is None), GMR at n_phases phases.

    Needs at least 2 demonstrations. ``n_samples`` phases per demonstration feed the GMM; ``n_phases`` in
    [2, MAX_PHASES].
    """
    n_phases = integer(n_phases, "n_phases", minimum=2, maximum=MAX_PHASES)
    gmr = fit_gmm(
        demos, n_components=n_components, rng=rng, n_samples=n_samples, reg_covar=reg_covar, init=init
    )
    phases = np.linspace(0.0, 1.0, int(n_phases))
    means, covariances = gmr.condition(phases)
    return ReferenceDistribution(phases, means, covariances)


def empirical_reference_distribution(
    demos: DemonstrationSet, *, n_phases: int = 100, ddof: int = 1
) -> ReferenceDistribution:
    """Direct estimate: per-phase sample mean (N, 3) and covariance (N, 3, 3) of the phase-resampled demos.

    The ground truth the GMR is checked against (the covariance may be singular with fewer than 4 demos,
    in which case ReferenceDistribution rejects it).
    """
    _check_demonstrations(demos)
    n_phases = integer(n_phases, "n_phases", minimum=2, maximum=MAX_PHASES)
    ddof = integer(ddof, "ddof", minimum=0, maximum=1)
    demos.require_spread(ddof + 1)
    grid, positions = demos.resample(n_phases)
    centred = positions - positions.mean(axis=0)
    cov = np.einsum("nqi,nqj->qij", centred, centred) / (positions.shape[0] - ddof)
    return ReferenceDistribution(grid, positions.mean(axis=0), cov)
