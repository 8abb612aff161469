"""Kernelized Movement Primitives (Huang et al. 2019) with via-points and null-space corrections.

Notation (D output dimensions, N reference points, Q query phases): k(s, s') = exp(-(s - s')^2 / (2 l^2))
(phase units), K = [k(s_i, s_j)] kron I_D (ND, ND), Sigma = blockdiag(Sigma_n), mu = [mu_1; ...; mu_N] (ND,),
entry n * D + d is dimension d of point n, k* = [k(s*, s_1) ... k(s*, s_N)] kron I_D.

- mean (eq. 1): m(s*) = k* (K + lambda Sigma)^-1 mu + sum_c P(s*, s_hat_c) w_c (corrections, eq. 2:
  :mod:`sctqp.learning.corrections`);
- covariance: C(s*) = c (I_D - k* (K + lambda_c Sigma)^-1 k*^T) [/ r0(s*)], kernel width l_c, c calibrated or
  given (:mod:`sctqp.learning.covariance`);
- via-points: a reference point replaced or appended, the factors updated in O((ND)^2)
  (:mod:`sctqp.learning.via_points`, :mod:`sctqp.learning.system`).

Construction factorises only the mean's system; the covariance (its factor, inverse and calibrated scale)
and the correction gain are built on first use and kept (:mod:`sctqp.learning.lazy`), with the same values
whatever the order of the calls (docs/decisions/0096-lazy-kmp-construction.md). Defaults and limits:
:mod:`sctqp.learning.kmp_parameters`; the correction API: :mod:`sctqp.learning.kmp_corrections`. Why two
kernel widths, the calibrated scale, the interior normalisation of the correction speed, and the
measurements behind the defaults: docs/decisions/0003-two-kernel-widths.md,
0004-calibrated-covariance-scale.md, 0008-correction-gain-over-interior-phases.md and the other learning
records of docs/decisions/README.md.
"""

from __future__ import annotations

import copy as _copy
from functools import partial
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from sctqp.demos import DemonstrationSet
from sctqp.errors import InvalidParameterError
from sctqp.learning.checks import integer, real_array, real_number, unit_phase
from sctqp.learning.corrections import Corrections
from sctqp.learning.covariance import CovarianceOperator, build_covariance
from sctqp.learning.kmp_corrections import CorrectionMethods, correction_normalisation
from sctqp.learning.kmp_parameters import (
    DEFAULT_CORRECTION_SPEED,
    DEFAULT_CORRECTION_WIDTH,
    DEFAULT_COVARIANCE_LENGTH_SCALE,
    DEFAULT_COVARIANCE_REGULARIZATION,
    DEFAULT_LENGTH_SCALE,
    DEFAULT_REGULARIZATION,
    HYPERPARAMETER_RANGES,
    KMP_OPTIONS,
    MAX_CORRECTION_DT,
    MAX_CORRECTION_SPEED,
    MAX_COVARIANCE_SCALE,
    MAX_LENGTH_SCALE,
    MAX_REGULARIZATION,
    MAX_SYSTEM_SIZE,
    MIN_CORRECTION_SPEED,
    MIN_COVARIANCE_SCALE,
    MIN_LENGTH_SCALE,
    MIN_REGULARIZATION,
    MIN_REGULARIZED_VARIANCE,
    check_variance_floor,
    checked_hyperparameter,
    query_phases,
)
from sctqp.learning.lazy import Lazy
from sctqp.learning.reference import ReferenceDistribution, fit_reference_distribution
from sctqp.learning.system import FactoredSystem, squared_exponential
from sctqp.learning.via_points import PointSet, ViaPointUpdate, insert_via_point

__all__ = [
    "DEFAULT_CORRECTION_SPEED",
    "DEFAULT_CORRECTION_WIDTH",
    "DEFAULT_COVARIANCE_LENGTH_SCALE",
    "DEFAULT_COVARIANCE_REGULARIZATION",
    "DEFAULT_LENGTH_SCALE",
    "DEFAULT_REGULARIZATION",
    "HYPERPARAMETER_RANGES",
    "KMP",
    "MAX_CORRECTION_DT",
    "MAX_CORRECTION_SPEED",
    "MAX_COVARIANCE_SCALE",
    "MAX_LENGTH_SCALE",
    "MAX_REGULARIZATION",
    "MAX_SYSTEM_SIZE",
    "MIN_CORRECTION_SPEED",
    "MIN_COVARIANCE_SCALE",
    "MIN_LENGTH_SCALE",
    "MIN_REGULARIZATION",
    "MIN_REGULARIZED_VARIANCE",
    "checked_hyperparameter",
]

#: The query phases' check, under its earlier name (sctqp.learning.orientation uses it).
_query_phases = query_phases

#: The covariance operator and C(s_n) (N, D, D) at the construction's points (None after a via-point).
_CovarianceState = tuple[CovarianceOperator, np.ndarray | None]


class KMP(CorrectionMethods):
    """KMP with a scalar phase input and D-dimensional output; via-points and null-space corrections.

    Parameters: ``length_scale`` l of the kernel of the mean and the corrections and
    ``covariance_length_scale`` l_c of the covariance (phase units, in (0, 10]), ``regularization``
    lambda (mean),
    ``covariance_regularization`` lambda_c, ``covariance_scale`` c > 0 or "calibrated", ``correction_speed``
    (m/s: a unit command held 1 s moves the mean this far where the demonstrations vary most, away from the
    ends). Cost: one Cholesky factorisation of an (ND, ND) matrix at construction (the mean's); the
    covariance's (unless lambda = lambda_c and l = l_c), its inverse factor and calibrated scale on the first
    covariance query; the correction gain on first use. N D <= :data:`MAX_SYSTEM_SIZE`. A covariance that is
    not positive definite at the reference phases, or a projector that vanishes, raises InvalidParameterError
    where it is first needed.
    """

    def __init__(
        self,
        reference: ReferenceDistribution,
        *,
        length_scale: float = DEFAULT_LENGTH_SCALE,
        covariance_length_scale: float = DEFAULT_COVARIANCE_LENGTH_SCALE,
        regularization: float = DEFAULT_REGULARIZATION,
        covariance_regularization: float = DEFAULT_COVARIANCE_REGULARIZATION,
        covariance_scale: float | Literal["calibrated"] = "calibrated",
        correction_speed: float = DEFAULT_CORRECTION_SPEED,
    ):
        if not isinstance(reference, ReferenceDistribution):
            raise InvalidParameterError(
                f"reference must be a ReferenceDistribution, got {type(reference).__name__}"
            )
        self.length_scale = checked_hyperparameter("length_scale", length_scale)
        self.regularization = checked_hyperparameter("regularization", regularization)
        self.covariance_regularization = checked_hyperparameter(
            "covariance_regularization", covariance_regularization
        )
        self.correction_speed = checked_hyperparameter("correction_speed", correction_speed)
        self.covariance_length_scale = checked_hyperparameter(
            "covariance_length_scale", covariance_length_scale
        )
        calibrate = isinstance(covariance_scale, str)
        if calibrate and covariance_scale != "calibrated":
            raise InvalidParameterError(
                f"covariance_scale must be a positive number or 'calibrated', got {covariance_scale!r}"
            )
        fixed_scale = None if calibrate else checked_hyperparameter("covariance_scale", covariance_scale)
        self.covariance_calibrated = calibrate  # the scale is fitted to the reference (on first use)
        if reference.n_points * reference.dim > MAX_SYSTEM_SIZE:
            raise InvalidParameterError(
                f"the reference has N D = {reference.n_points} x {reference.dim} = "
                f"{reference.n_points * reference.dim} entries; a KMP allows at most {MAX_SYSTEM_SIZE} "
                "(use fewer phases)"
            )
        self._shared_factor = (
            self.covariance_regularization == self.regularization
            and self.covariance_length_scale == self.length_scale
        )
        self.original_reference = reference
        self.reference = reference
        self.dim = reference.dim
        self._eye = np.eye(self.dim)
        # the points in the factors' order (appended via-points last); `reference` is the sorted view
        self._phases = reference.phases
        self._means = reference.means
        self._covariances = reference.covariances
        self._check_variance_floor(reference.covariances, "reference covariances")
        self._mean_system = FactoredSystem.build(
            self._phases,
            self._covariances,
            length_scale=self.length_scale,
            regularization=self.regularization,
        )
        self._update_weights()
        # built on first use: the covariance operator with C(s_n) (which seeds the covariance cache once per
        # KMP, as at construction), and (max ||P(s, s)||, correction gain) on this first factor
        self._covariance_state: Lazy[_CovarianceState] = Lazy(
            partial(
                build_covariance,
                self._phases,
                self._covariances,
                self._mean_system if self._shared_factor else None,
                length_scale=self.covariance_length_scale,
                regularization=self.covariance_regularization,
                scale=fixed_scale,
            )
        )
        self._cache_seeded = False
        self._normalisation = Lazy(
            partial(correction_normalisation, self._mean_system, self._phases, self.correction_speed)
        )
        # (phases' bytes, covariance (Q, D, D), the mean's kernel matrix (Q, N) on those phases or None)
        self._covariance_cache: tuple[bytes, np.ndarray, np.ndarray | None] | None = None
        self._corrections = Corrections(self.n_points, self.dim)

    # --- construction helpers ------------------------------------------------------------------------------
    @classmethod
    def fit(
        cls,
        demos: DemonstrationSet,
        *,
        n_phases: int = 100,
        n_components: int | None = None,
        rng: np.random.Generator,
        **kmp_kwargs: Any,
    ) -> KMP:
        """Reference distribution by GMM/GMR on the demos (fit_reference_distribution), then a KMP on it.

        ``n_phases`` in [2, MAX_SYSTEM_SIZE / 3]; ``kmp_kwargs`` are the constructor's keyword arguments.
        """
        unknown = sorted(set(kmp_kwargs) - KMP_OPTIONS)
        if unknown:
            raise InvalidParameterError(f"unknown KMP option(s) {unknown}; allowed: {sorted(KMP_OPTIONS)}")
        if not isinstance(demos, DemonstrationSet):
            raise InvalidParameterError(f"demos must be a DemonstrationSet, got {type(demos).__name__}")
        integer(n_phases, "n_phases", minimum=2, maximum=MAX_SYSTEM_SIZE // 3)  # demonstrations are 3-D
        reference = fit_reference_distribution(demos, n_phases=n_phases, n_components=n_components, rng=rng)
        return cls(reference, **kmp_kwargs)

    def kernel(self, a: ArrayLike, b: ArrayLike, length_scale: float | None = None) -> np.ndarray:
        """Kernel matrix (len(a), len(b)), width ``length_scale`` (default l), entries < 1e-16 set to 0."""
        scale = (
            self.length_scale
            if length_scale is None
            else checked_hyperparameter("length_scale", length_scale)
        )
        return squared_exponential(query_phases(a, "a"), query_phases(b, "b"), scale)

    def covariance_kernel(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Kernel matrix of the covariance (width l_c)."""
        return squared_exponential(query_phases(a, "a"), query_phases(b, "b"), self.covariance_length_scale)

    def _check_variance_floor(self, covariances: np.ndarray, what: str) -> None:
        """min(lambda, lambda_c) * smallest eigenvalue of each covariance (N, D, D) must reach the floor."""
        check_variance_floor(covariances, what, min(self.regularization, self.covariance_regularization))

    def _update_weights(self) -> None:
        self._weights = self._mean_system.solve(self._means.reshape(-1)).reshape(self.n_points, self.dim)

    @property
    def _covariance(self) -> CovarianceOperator:
        """The covariance operator, built on first use; the first use seeds the cache with C(s_n)."""
        operator, at_points = self._covariance_state.get()
        if not self._cache_seeded:
            self._cache_seeded = True
            if at_points is not None:
                self._covariance_cache = (self._phases.tobytes(), at_points, None)
        return operator

    @property
    def covariance_scale(self) -> float:
        """c of C(s) = c R(s) [/ r0(s)]: given, or calibrated at the construction's points (first use)."""
        return self._covariance.scale

    # --- prediction ----------------------------------------------------------------------------------------
    def _mean_weights(self) -> np.ndarray:
        """(N, D) weights of eq. (1) with every correction folded in."""
        if len(self._corrections):
            return self._weights - self._corrections.weight_shift
        return self._weights

    def _add_correction_term(self, out: np.ndarray, s: np.ndarray) -> None:
        if len(self._corrections):
            out += (
                squared_exponential(s, self._corrections.phases, self.length_scale)
                @ self._corrections.kernel_amounts()
            )

    def predict_mean(self, phases: ArrayLike) -> np.ndarray:
        """Mean (Q, D) at phases (Q,) (a scalar gives Q = 1), including every correction."""
        s = query_phases(phases)
        out = squared_exponential(s, self._phases, self.length_scale) @ self._mean_weights()
        self._add_correction_term(out, s)
        return out

    def predict_mean_without_corrections(self, phases: ArrayLike) -> np.ndarray:
        """Mean (Q, D) of eq. (1) alone, ignoring corrections."""
        s = query_phases(phases)
        return squared_exponential(s, self._phases, self.length_scale) @ self._weights

    def predict_mean_derivative(self, phases: ArrayLike) -> np.ndarray:
        """d mean / d s (Q, D) at phases (Q,), analytic, including corrections (m per unit phase)."""
        s = query_phases(phases)
        ref = self._phases
        dk = squared_exponential(s, ref, self.length_scale) * (
            (ref[None, :] - s[:, None]) / self.length_scale**2
        )
        out = dk @ self._mean_weights()
        if len(self._corrections):
            cp = self._corrections.phases
            dkc = squared_exponential(s, cp, self.length_scale) * (
                (cp[None, :] - s[:, None]) / self.length_scale**2
            )
            out += dkc @ self._corrections.kernel_amounts()
        return out

    def predict_covariance(self, phases: ArrayLike) -> np.ndarray:
        """Covariance (Q, D, D) at phases (Q,), symmetric; unchanged by corrections.

        The last result is cached (keyed by the phases' bytes, cleared by via-points), so rebuilding a
        cylinder on the same grid during a correction costs a copy. The first call builds the operator.
        """
        s = query_phases(phases)
        operator = self._covariance  # before the cache: its first use seeds it
        key = s.tobytes()
        cached = self._covariance_cache
        if cached is not None and cached[0] == key:
            return cached[1].copy()
        out = operator.evaluate(s)
        self._covariance_cache = (key, out, None)
        return out.copy()

    def predict(self, phases: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Mean (Q, D) and covariance (Q, D, D) at phases (Q,).

        On the phases of the cached covariance the mean's kernel matrix (Q, N) is cached as well, so
        rebuilding a cylinder on the same grid during a correction evaluates no kernel on that grid.
        """
        s = query_phases(phases)
        covariance = self.predict_covariance(s)
        cached = self._covariance_cache
        assert cached is not None
        kernel = cached[2]
        if kernel is None:
            kernel = squared_exponential(s, self._phases, self.length_scale)
            self._covariance_cache = (cached[0], cached[1], kernel)
        mean = kernel @ self._mean_weights()
        self._add_correction_term(mean, s)
        return mean, covariance

    def covariance_reproduction_error(self) -> np.ndarray:
        """(N,) relative Frobenius error ||C(s_n) - Sigma_n||_F / ||Sigma_n||_F at the (sorted) reference."""
        target = self.reference.covariances
        diff = self.predict_covariance(self.reference.phases) - target
        return np.linalg.norm(diff, axis=(1, 2)) / np.linalg.norm(target, axis=(1, 2))

    # --- via-points ----------------------------------------------------------------------------------------
    def default_via_point_tolerance(self) -> float:
        """Half the smallest spacing between reference phases (0 for a single point)."""
        s = np.unique(self._phases)
        return 0.5 * float(np.diff(s).min()) if s.size > 1 else 0.0

    def add_via_point(
        self,
        phase: float,
        mean: ArrayLike,
        covariance: ArrayLike,
        *,
        method: Literal["incremental", "full"] = "incremental",
        tolerance: float | None = None,
    ) -> int:
        """Add {phase in [0, 1], mean (D,), covariance (D, D) SPD} to the reference; returns the index of the
        point in the (sorted) :attr:`reference`.

        The point nearest to ``phase`` is replaced when it lies within ``tolerance`` (default: half the
        smallest reference spacing): it is removed and the via-point takes its place at ``phase`` itself (the
        mean meets the via-point at the requested phase). Otherwise the point is appended.
        ``method="full"`` refactorises K + lambda Sigma (O((ND)^3)); ``"incremental"`` updates the cached
        factors in O((ND)^2) (:mod:`sctqp.learning.via_points`). Corrections keep their
        accumulated commands and are re-projected on the new factor; the covariance scale and the correction
        gain keep their values from construction. Nothing changes when an argument is rejected. A covariance
        not built yet is updated when it is first needed (the same values as an update made now).
        """
        if method not in ("incremental", "full"):
            raise InvalidParameterError(f"method must be 'incremental' or 'full', got {method!r}")
        s_bar = unit_phase(phase, "via-point phase")
        d = self.dim
        mu_bar = real_array(mean, "via-point mean", shape=(d,))
        cov_bar = real_array(covariance, "via-point covariance", shape=(d, d))
        if tolerance is None:
            tol = self.default_via_point_tolerance()
        else:
            tol = real_number(tolerance, "tolerance")
            if tol < 0.0:
                raise InvalidParameterError(f"tolerance must be a finite number >= 0, got {tolerance!r}")
        self._check_variance_floor(cov_bar[None], "via-point covariance")
        update = insert_via_point(
            PointSet(self._phases, self._means, self._covariances),
            self._mean_system,
            shared=self._shared_factor,
            phase=s_bar,
            mean=mu_bar,
            cov=cov_bar,
            tolerance=tol,
            method=method,
            max_size=MAX_SYSTEM_SIZE,
        )
        state = self._covariance_state
        step = partial(_covariance_after, update)
        # a covariance in use is updated now (as the factors' update may fail), else on first use
        new_state = Lazy.of(step(state.get())) if state.ready else state.then(step)
        # everything computed: commit
        points = update.points
        self._phases, self._means, self._covariances = points.phases, points.means, points.covariances
        self.reference = update.reference
        self._mean_system = update.mean_system
        self._covariance_state = new_state
        self._cache_seeded = True  # nothing to seed after a via-point
        self._update_weights()
        self._covariance_cache = None
        self._corrections = self._corrections.reprojected(self.correction_columns, self.n_points)
        return update.index

    # --- copies --------------------------------------------------------------------------------------------
    def copy(self) -> KMP:
        """An independent KMP sharing the factors (never modified in place); its corrections are copied."""
        other = _copy.copy(self)
        other._corrections = self._corrections.copy()
        return other

    @property
    def factor(self) -> np.ndarray:
        """The cached lower Cholesky factor of K + lambda Sigma (ND, ND); read-only by convention."""
        return self._mean_system.factor


def _covariance_after(update: ViaPointUpdate, state: _CovarianceState) -> _CovarianceState:
    """The covariance state after the via-point ``update`` (no C(s_n) to seed the cache with)."""
    return update.covariance(state[0]), None
