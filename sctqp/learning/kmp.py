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

Why two kernel widths, the calibrated scale, the interior normalisation of the correction speed, and the
measurements behind the defaults: docs/design.md.
"""

from __future__ import annotations

import copy as _copy
import math
from typing import Any, Literal

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from sctqp.demos import DemonstrationSet
from sctqp.errors import CorrectionStateError, InvalidParameterError
from sctqp.learning.checks import integer, positive_number, real_array, real_number, unit_phase
from sctqp.learning.corrections import (
    CORRECTION_METHODS,
    BumpProfile,
    Corrections,
    arc_length_profile,
    limit_command,
)
from sctqp.learning.covariance import CovarianceOperator
from sctqp.learning.reference import ReferenceDistribution, fit_reference_distribution
from sctqp.learning.system import FactoredSystem, kernel_blocks_transposed, squared_exponential
from sctqp.learning.via_points import PointSet, insert_via_point

#: Default hyper-parameters, chosen so that the calibrated covariance reproduces the bundled demos' GMR
#: covariances (see tests/test_kmp.py for the tolerance reached).
DEFAULT_LENGTH_SCALE = 0.07
DEFAULT_COVARIANCE_LENGTH_SCALE = 0.05
DEFAULT_REGULARIZATION = 0.1
DEFAULT_COVARIANCE_REGULARIZATION = 0.1
DEFAULT_CORRECTION_SPEED = 0.1  # m/s
#: Full width at half maximum of an "arc_bump" correction, metres of path.
DEFAULT_CORRECTION_WIDTH = 0.1
#: Phases on which the arc length of the mean is sampled for an "arc_bump" correction.
_ARC_GRID = 1001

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

_NORMALISATION_GRID = 201

# kernel entries vanish (< KERNEL_THRESHOLD) beyond 8.6 length scales: 100 MAX_LENGTH_SCALE is far enough
_FAR_PHASE = 100.0 * MAX_LENGTH_SCALE

_KMP_OPTIONS = frozenset(
    {
        "length_scale",
        "covariance_length_scale",
        "regularization",
        "covariance_regularization",
        "covariance_scale",
        "correction_speed",
    }
)


def _query_phases(phases: ArrayLike, what: str = "phases") -> np.ndarray:
    """Query phases (Q,) from a scalar or a 1-D array of finite real numbers (outside [0, 1] allowed).

    Phases farther than _FAR_PHASE from [0, 1] are moved to that distance: every kernel entry is exactly 0
    there already (l <= MAX_LENGTH_SCALE), so the predictions are the same, without overflow.
    """
    s = np.atleast_1d(real_array(phases, what, copy=False))
    if s.ndim != 1:
        raise InvalidParameterError(f"{what} must be a scalar or a 1-D array, got shape {s.shape}")
    return np.clip(s, -_FAR_PHASE, 1.0 + _FAR_PHASE)


class KMP:
    """KMP with a scalar phase input and D-dimensional output; via-points and null-space corrections.

    Parameters: ``length_scale`` l of the kernel of the mean and the corrections and
    ``covariance_length_scale`` l_c of the covariance (phase units, in (0, 10]), ``regularization``
    lambda (mean),
    ``covariance_regularization`` lambda_c, ``covariance_scale`` c > 0 or "calibrated", ``correction_speed``
    (m/s: a unit command held 1 s moves the mean this far where the demonstrations vary most, away from the
    ends). Cost: one Cholesky factorisation of an (ND, ND) matrix (two unless lambda = lambda_c and
    l = l_c) at construction; N D <= :data:`MAX_SYSTEM_SIZE`.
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
        self.length_scale = positive_number(length_scale, "length_scale", maximum=MAX_LENGTH_SCALE)
        self.regularization = positive_number(regularization, "regularization")
        self.covariance_regularization = positive_number(
            covariance_regularization, "covariance_regularization"
        )
        self.correction_speed = positive_number(correction_speed, "correction_speed", unit="m/s")
        self.covariance_length_scale = positive_number(
            covariance_length_scale, "covariance_length_scale", maximum=MAX_LENGTH_SCALE
        )
        calibrate = isinstance(covariance_scale, str)
        if calibrate and covariance_scale != "calibrated":
            raise InvalidParameterError(
                f"covariance_scale must be a positive number or 'calibrated', got {covariance_scale!r}"
            )
        fixed_scale = None if calibrate else positive_number(covariance_scale, "covariance_scale")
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
        self._mean_system, cov_system = self._build_systems()
        if fixed_scale is None:
            self._covariance, at_points = CovarianceOperator.fitted(
                self._phases, self._covariances, cov_system
            )
        else:
            self._covariance = CovarianceOperator(
                self._phases, self._covariances, cov_system, scale=fixed_scale
            )
            at_points = self._covariance.evaluate(self._phases)
        scale = self._covariance.scale
        if not (math.isfinite(scale) and scale > 0.0 and np.all(np.linalg.eigvalsh(at_points)[:, 0] > 0.0)):
            raise InvalidParameterError(
                f"the KMP covariance is not positive definite at the reference phases (covariance_scale "
                f"{scale!r}): the reference covariances are too small for the kernel's conditioning; "
                "increase them, the covariance_regularization or decrease the number of phases"
            )
        self.covariance_scale = self._covariance.scale
        self._update_weights()
        # correction gain: alpha = correction_speed / max_{s in [l, 1 - l]} ||P(s, s)||_2
        grid = np.linspace(0.0, 1.0, _NORMALISATION_GRID)
        interior = grid[(grid >= self.length_scale) & (grid <= 1.0 - self.length_scale)]
        grid = interior if interior.size else np.array([0.5])
        p_diag = self._projector_diagonal(grid)
        self.projector_norm_max = float(np.linalg.eigvalsh(p_diag)[:, -1].max())
        if not (math.isfinite(self.projector_norm_max) and self.projector_norm_max > 0.0):
            raise InvalidParameterError(
                "the correction projector vanishes on the interior phases: the reference leaves no freedom "
                "to correct (check the covariances and the regularization)"
            )
        self.correction_gain = self.correction_speed / self.projector_norm_max
        # (phases' bytes, covariance (Q, D, D), the mean's kernel matrix (Q, N) on those phases or None)
        self._covariance_cache: tuple[bytes, np.ndarray, np.ndarray | None] | None = (
            self._phases.tobytes(),
            at_points,
            None,
        )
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
        unknown = sorted(set(kmp_kwargs) - _KMP_OPTIONS)
        if unknown:
            raise InvalidParameterError(f"unknown KMP option(s) {unknown}; allowed: {sorted(_KMP_OPTIONS)}")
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
            else positive_number(length_scale, "length_scale", maximum=MAX_LENGTH_SCALE)
        )
        return squared_exponential(_query_phases(a, "a"), _query_phases(b, "b"), scale)

    def covariance_kernel(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Kernel matrix of the covariance (width l_c)."""
        return squared_exponential(_query_phases(a, "a"), _query_phases(b, "b"), self.covariance_length_scale)

    def _check_variance_floor(self, covariances: np.ndarray, what: str) -> None:
        """min(lambda, lambda_c) * smallest eigenvalue of each covariance (N, D, D) must reach the floor."""
        smallest = float(np.linalg.eigvalsh(covariances)[:, 0].min())
        lam = min(self.regularization, self.covariance_regularization)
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

    def _build_systems(self) -> tuple[FactoredSystem, FactoredSystem]:  # at construction
        """The factored mean system (point-major) and covariance system (dimension-major, or the mean's)."""
        mean_system = FactoredSystem.build(
            self._phases,
            self._covariances,
            length_scale=self.length_scale,
            regularization=self.regularization,
        )
        if self._shared_factor:
            return mean_system, mean_system
        cov_system = FactoredSystem.build(
            self._phases,
            self._covariances,
            length_scale=self.covariance_length_scale,
            regularization=self.covariance_regularization,
            dimension_major=True,
        )
        return mean_system, cov_system

    def _update_weights(self) -> None:
        self._weights = self._mean_system.solve(self._means.reshape(-1)).reshape(self.n_points, self.dim)

    def _projector_diagonal(self, phases: np.ndarray) -> np.ndarray:
        """P(s, s) = I - |L^-1 k*^T|^2 (Q, D, D) of the mean system for phases (Q,): one triangular solve."""
        kq = squared_exponential(phases, self._phases, self.length_scale)
        v = scipy.linalg.solve_triangular(
            self._mean_system.factor, kernel_blocks_transposed(kq, self.dim), lower=True, check_finite=False
        ).reshape(-1, phases.shape[0], self.dim)
        out = self._eye[None] - np.matmul(v.transpose(1, 2, 0), v.transpose(1, 0, 2))
        return 0.5 * (out + out.transpose(0, 2, 1))

    # --- prediction ----------------------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return int(self._phases.shape[0])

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
        s = _query_phases(phases)
        out = squared_exponential(s, self._phases, self.length_scale) @ self._mean_weights()
        self._add_correction_term(out, s)
        return out

    def predict_mean_without_corrections(self, phases: ArrayLike) -> np.ndarray:
        """Mean (Q, D) of eq. (1) alone, ignoring corrections."""
        s = _query_phases(phases)
        return squared_exponential(s, self._phases, self.length_scale) @ self._weights

    def predict_mean_derivative(self, phases: ArrayLike) -> np.ndarray:
        """d mean / d s (Q, D) at phases (Q,), analytic, including corrections (m per unit phase)."""
        s = _query_phases(phases)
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
        cylinder on the same grid during a correction costs a copy.
        """
        s = _query_phases(phases)
        key = s.tobytes()
        cached = self._covariance_cache
        if cached is not None and cached[0] == key:
            return cached[1].copy()
        out = self._covariance.evaluate(s)
        self._covariance_cache = (key, out, None)
        return out.copy()

    def predict(self, phases: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Mean (Q, D) and covariance (Q, D, D) at phases (Q,).

        On the phases of the cached covariance the mean's kernel matrix (Q, N) is cached as well, so
        rebuilding a cylinder on the same grid during a correction evaluates no kernel on that grid.
        """
        s = _query_phases(phases)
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
        gain keep their values from construction. Nothing changes when an argument is rejected.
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
            self._covariance,
            phase=s_bar,
            mean=mu_bar,
            cov=cov_bar,
            tolerance=tol,
            method=method,
            max_size=MAX_SYSTEM_SIZE,
        )
        # everything computed: commit
        points = update.points
        self._phases, self._means, self._covariances = points.phases, points.means, points.covariances
        self.reference = update.reference
        self._mean_system = update.mean_system
        self._covariance = update.covariance
        self._update_weights()
        self._covariance_cache = None
        self._corrections = self._corrections.reprojected(self._correction_columns, self.n_points)
        return update.index

    # --- null-space corrections ----------------------------------------------------------------------------
    def _projector_columns(self, s_hat: float) -> np.ndarray:
        """(K + lambda Sigma)^-1 K_hat as (N, D, D): one solve, D right-hand sides, on the cached factor."""
        k_hat = squared_exponential(self._phases, [s_hat], self.length_scale)[:, 0]
        rhs = kernel_blocks_transposed(k_hat[None, :], self.dim)  # (ND, D)
        return self._mean_system.solve(rhs).reshape(self.n_points, self.dim, self.dim)

    def _bump_columns(self, profile: BumpProfile) -> np.ndarray:
        """(K + lambda Sigma)^-1 (b kron I_D) G^-1 as (N, D, D), negated (the weight shift is subtracted),
        with b = profile(s_n), G = k(s_hat) (K + lambda Sigma)^-1 (b kron I_D): m(s_hat) moves by w."""
        b = profile(self._phases)
        rhs = np.zeros((self.n_points, self.dim, self.dim))
        rhs[:, self._eye.astype(bool)] = b[:, None]
        solved = self._mean_system.solve(rhs.reshape(-1, self.dim)).reshape(self.n_points, self.dim, self.dim)
        k_hat = squared_exponential([profile.phase], self._phases, self.length_scale)[0]
        response = np.einsum("n,nij->ij", k_hat, solved)
        return -(solved @ np.linalg.inv(response))

    def _correction_columns(self, phase: float, method: str, profile: BumpProfile | None) -> np.ndarray:
        if method == "paper_eq2":
            return self._projector_columns(phase)
        assert profile is not None
        return self._bump_columns(profile)

    def correction_response(self, phases: ArrayLike, index: int | None = None) -> np.ndarray:
        """(Q, D, D): d m(s*) / d w_c for phases (Q,) and correction ``index`` (default: the active one).

        P(s*, s_hat) for "paper_eq2"; k* (K + lambda Sigma)^-1 (b kron I) G^-1 for "arc_bump".
        """
        c = self._corrections
        which = c.active if index is None else index
        if which is None or not isinstance(which, (int, np.integer)) or not 0 <= which < len(c):
            raise InvalidParameterError(f"index must name one of the {len(c)} corrections, got {index!r}")
        if c.methods[which] == "paper_eq2":
            return self.correction_projector(phases, float(c.phases[which]))
        s = _query_phases(phases)
        kq = squared_exponential(s, self._phases, self.length_scale)
        n, d = self.n_points, self.dim
        return -(kq @ c.columns[which].reshape(n, d * d)).reshape(-1, d, d)

    def correction_method(self, index: int) -> str:
        """The method ("paper_eq2" or "arc_bump") of correction ``index``."""
        return self._corrections.methods[index]

    def correction_projector(self, phases: ArrayLike, s_hat: float) -> np.ndarray:
        """P(s*, s_hat) (Q, D, D) for phases (Q,): k(s*, s_hat) I - k* (K + lambda Sigma)^-1 K_hat."""
        s = _query_phases(phases)
        hat = unit_phase(s_hat, "s_hat")
        solved = self._projector_columns(hat)
        kq = squared_exponential(s, self._phases, self.length_scale)
        n, d = self.n_points, self.dim
        projected = (kq @ solved.reshape(n, d * d)).reshape(-1, d, d)
        return (
            squared_exponential(s, [hat], self.length_scale)[:, 0, None, None] * self._eye[None] - projected
        )

    @property
    def corrections(self) -> list[tuple[float, np.ndarray]]:
        """(phase s_hat, accumulated w_c (D,) in m) for every correction, in the order they were started."""
        c = self._corrections
        return [(float(p), a.copy()) for p, a in zip(c.phases, c.amounts, strict=True)]

    @property
    def active_correction(self) -> int | None:
        return self._corrections.active

    def start_correction(
        self, phase: float, *, method: str = "paper_eq2", width: float = DEFAULT_CORRECTION_WIDTH
    ) -> int:
        """Start a correction at s_hat = ``phase`` in [0, 1]; later commands accumulate into it. Returns its
        index.

        ``method``: "paper_eq2" (eq. 2, its width set by the kernel l) or "arc_bump" (a shift of the reference
        means by a raised cosine in arc length of full width at half maximum ``width`` m, in
        (0, 10] m). Cost: one solve with D right-hand sides on the cached factor.
        """
        s_hat = unit_phase(phase, "correction phase")
        if method not in CORRECTION_METHODS:
            raise InvalidParameterError(f"method must be one of {CORRECTION_METHODS}, got {method!r}")
        fwhm = positive_number(width, "width", maximum=10.0, unit="m")
        if method == "paper_eq2":
            return self._corrections.start(s_hat, self._projector_columns(s_hat))
        grid = np.linspace(0.0, 1.0, _ARC_GRID)
        profile = arc_length_profile(grid, self.predict_mean(grid), s_hat, fwhm)
        return self._corrections.start(s_hat, self._bump_columns(profile), method, profile)

    def end_correction(self) -> None:
        """Stop accumulating into the active correction (it stays applied)."""
        self._corrections.end()

    def apply_correction_command(self, command: ArrayLike, dt: float) -> None:
        """Accumulate alpha * u * dt into the active correction (alpha = correction_gain for eq. 2,
        correction_speed for "arc_bump": the mean at s_hat then moves at correction_speed m/s).

        ``command`` (D,) real numbers, clipped to [-1, 1] per axis and then scaled to norm <= 1 (the tick's
        input rule); ``dt`` in [0, MAX_CORRECTION_DT] s. A rejected call changes nothing.
        """
        if self._corrections.active is None:
            raise CorrectionStateError(
                "no active correction: call start_correction(phase) before sending commands"
            )
        u = real_array(command, "correction command", shape=(self.dim,), copy=False)
        step = real_number(dt, "dt")
        if not 0.0 <= step <= MAX_CORRECTION_DT:
            raise InvalidParameterError(
                f"dt must be a finite number in [0, {MAX_CORRECTION_DT:g}] (s), got {dt!r}"
            )
        u = limit_command(u)
        bump = self._corrections.methods[self._corrections.active] == "arc_bump"
        gain = self.correction_speed if bump else self.correction_gain
        self._corrections.accumulate((gain * step) * u)

    def corrections_snapshot(self) -> Corrections:
        """A copy of the corrections' state, for :meth:`restore_corrections`."""
        return self._corrections.copy()

    def restore_corrections(self, snapshot: Corrections) -> None:
        """Return to a state taken by :meth:`corrections_snapshot` on this KMP (same reference points)."""
        if not isinstance(snapshot, Corrections) or snapshot.weight_shift.shape != (self.n_points, self.dim):
            raise InvalidParameterError(
                "snapshot must be a Corrections taken by corrections_snapshot() on this KMP since its last "
                "via-point"
            )
        self._corrections = snapshot.copy()

    def clear_corrections(self) -> None:
        """Remove every correction: the mean is eq. (1) again."""
        self._corrections = Corrections(self.n_points, self.dim)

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
