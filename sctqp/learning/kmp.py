"""Kernelized Movement Primitives (Huang et al. 2019) with via-points and null-space corrections.

Notation (D output dimensions, N reference points, Q query phases):

- kernel: squared exponential k(s, s') = exp(-(s - s')^2 / (2 l^2)) (phase units): l = ``length_scale`` for
  the mean and the corrections, l_c = ``covariance_length_scale`` for the covariance (see below);
  entries below ``KERNEL_THRESHOLD`` = 1e-16 are set to zero (subnormals slow the Cholesky factorisation down
  several times and change nothing measurable);
- K = [k(s_i, s_j)] kron I_D (ND, ND), Sigma = blockdiag(Sigma_n), mu = [mu_1; ...; mu_N] (ND,);
  state ordering: entry n * D + d is dimension d of reference point n;
- mean (eq. 1):  m(s*) = k* (K + lambda Sigma)^-1 mu, with k* = [k(s*, s_1) ... k(s*, s_N)] kron I_D;
- covariance:    C(s*) = c (k(s*, s*) I_D - k* (K + lambda_c Sigma)^-1 k*^T), c = ``covariance_scale``,
  with the kernel of width l_c in k*, K.

Two kernel widths. The original KMP uses one kernel; here the covariance may use its own width, as it already
uses its own lambda_c. The covariance must follow Sigma_n closely (the cylinder is built from it: narrow at
the grasp), which wants l_c near a few reference spacings. The correction term of eq. (2) is the posterior
cross-covariance with the mean's lambda: with dense, precise references it is only about as wide as the
kernel, so a wider l gives broader, smoother deformations (measured on the bundled demos, full width at half
maximum in phase 0.040 at l = 0.05, 0.055 at l = 0.07, 0.077 at l = 0.1). Default l = 0.07: the mean stays
within 1 mm of the GMR mean (0.1 mm near the goal); with l = 0.1 the cylinder's plane search jumped near the
slow start of one seeded demo set (tests/test_cylinder_integration.py), with 0.07 it does not. Set
``covariance_length_scale=length_scale`` for the classic single-kernel KMP.

Covariance scale. The bracket R(s) is the posterior covariance of a kernel regression whose observation noise
is lambda_c Sigma_n. When lambda_c Sigma is small next to K it is roughly lambda_c Sigma(s) times a leverage
factor that depends on how many reference points lie within the kernel's reach of s: it doubles near the ends
of [0, 1], where there are half as many neighbours, and so would widen the cylinder at the grasp. Peers use a
plain scale, c R(s) with c = N / lambda_c or a free value: pass a number as ``covariance_scale`` to get
exactly that. ``covariance_scale="calibrated"`` (default) divides the leverage out and fits one scalar:

    C(s) = c R(s) / r0(s),   r0(s) = 1 - k(s) (K_1 + lambda_c sigma0^2 I)^-1 k(s)^T,

where r0 is the same formula for a homoscedastic reference (scalar kernel matrix K_1 (N, N), sigma0^2 the
geometric mean of tr(Sigma_n) / D), i.e. the pure effect of where the reference phases lie, and c is the
weighted least-squares fit of c R(s_n) / r0(s_n) to Sigma_n with weights 1 / ||Sigma_n||_F^2 (a relative fit,
so the narrow sections count as much as the wide ones). :meth:`KMP.covariance_reproduction_error` reports the
relative Frobenius error per reference point. c, sigma0 and the correction gain are computed once at
construction and kept when via-points are added, so a via-point's small covariance shows as a narrowing of
C(s).

Null-space corrections (paper eq. 2). With w_c = alpha * integral u dt the accumulated command of correction c
applied at phase s_hat_c,

    m(s*) = k* (K + lambda Sigma)^-1 mu + sum_c P(s*, s_hat_c) w_c,
    P(s*, s_hat) = k(s*, s_hat) I_D - k* (K + lambda Sigma)^-1 K_hat,   K_hat = [k(s_n, s_hat)] kron I_D.

alpha is set from ``correction_speed`` (m/s): alpha = correction_speed / max_{s in I} ||P(s, s)||_2 (spectral
norm), the maximum over the **interior** phases I = [l, 1 - l] (one mean length scale away from both ends; on
201 equally spaced phases, computed once at construction). A unit command held for 1 s then moves the mean by
``correction_speed`` metres at the interior phase where the demonstrations vary the most (along its main axis
of variation), and proportionally less where they agree. The ends are excluded because there ||P(s, s)|| also
carries the end-of-range leverage of the kernel regression (half as many neighbours): normalised over all of
[0, 1], the maximum sat at s = 0 and a full command moved the middle of the bundled skill at only 0.09 x
correction_speed. Near s = 0 a command may now move the mean somewhat faster than correction_speed (by the
ratio of ||P(0, 0)|| to the interior maximum, ``projector_norm_max``). C(s) is unchanged by corrections.
Starting a correction is one solve with D right-hand sides on the cached
factor; each command then costs O(N D^2) (the correction's contribution is folded into the mean's weights).

Covariance evaluation. :meth:`KMP.predict_covariance` does not solve with the factor per call: on first use
after construction or a via-point it caches W = L_c^-1 (trtri; stored as (N, ~7N) column blocks plus an
(D, N, ND) array of W's columns times Sigma_n, together about 2 (ND)^2 floats: 130 MB at N = 1000, built in
~10 ms at N = 200 and ~0.8 s at N = 1000), then evaluates every phase with one GEMM and a compiled reduction.
To keep the digits that I - |L^-1 k*^T|^2 loses to cancellation, the kernel row is split into its linear
interpolation between the two neighbouring reference rows plus a small remainder (see
``KMP._covariance_from_operator``); the result agrees with the triangular solve to ~1e-8 relative and is
closer to an extended-precision reference.

Via-points. ``add_via_point`` replaces the nearest reference point (within a tolerance) or appends one.
"full" refactorises; "incremental" updates the cached factor in O((ND)^2): see
:func:`sctqp.learning.cholesky.modify_factor` (replacement: rank <= D update/downdate of the Sigma_n block)
and :func:`sctqp.learning.cholesky.border_factor` (append).
"""

from __future__ import annotations

import copy as _copy
import math
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from sctqp.demos import DemonstrationSet
from sctqp.errors import CorrectionStateError, InvalidParameterError
from sctqp.learning.cholesky import border_factor, cholesky_lower, modify_factor
from sctqp.learning.reference import ReferenceDistribution, fit_reference_distribution

KERNEL_THRESHOLD = 1e-16

#: Default hyper-parameters, chosen so that the calibrated covariance reproduces the bundled demos' GMR
#: covariances (see tests/test_kmp.py for the tolerance reached).
DEFAULT_LENGTH_SCALE = 0.07
DEFAULT_COVARIANCE_LENGTH_SCALE = 0.05
DEFAULT_REGULARIZATION = 0.1
DEFAULT_COVARIANCE_REGULARIZATION = 0.1
DEFAULT_CORRECTION_SPEED = 0.1  # m/s

_NORMALISATION_GRID = 201


@dataclass
class _Correction:
    phase: float
    solved: np.ndarray  # (N, D, D): (K + lambda Sigma)^-1 K_hat, block n holds rows n*D..n*D+D-1
    amount: np.ndarray  # (D,) w_c = alpha * integral u dt (m)


@numba.njit(cache=True)
def _covariance_grams(
    solved: np.ndarray,
    gathered: np.ndarray,
    matrix: np.ndarray,
    j0: np.ndarray,
    j1: np.ndarray,
    c0: np.ndarray,
    c1: np.ndarray,
    n0: np.ndarray,
    n1: np.ndarray,
    starts: np.ndarray,
    offsets: np.ndarray,
    m: int,
    with_leverage: bool,
    gram: np.ndarray,
    leverage_gram: np.ndarray,
) -> None:
    """Z^T M^-1 Z (Q, D, D) into ``gram`` and |W_1 z_1|^2 (Q,) into ``leverage_gram``, fused, no temporaries.

    Column c of W Z at row r is c0 G[c, j0, r] + c1 G[c, j1, r] - solved[q, offsets[c] + r - starts[c]]
    (the last term from row starts[c] on); W_1 z_1 = n0 W_1[:, j0] + n1 W_1[:, j1] - solved[q, offsets[D]:].
    """
    n_query = solved.shape[0]
    d = gathered.shape[0]
    columns = np.empty((d, m))  # W Z of one phase, column c in row c
    lo = offsets[d]
    n_lev = matrix.shape[1] - lo
    lev = np.empty(n_lev)
    for q in range(n_query):
        a = j0[q]
        b = j1[q]
        for c in range(d):
            for r in range(m):
                columns[c, r] = c0[q] * gathered[c, a, r] + c1[q] * gathered[c, b, r]
            start = starts[c]
            shift = offsets[c] - start
            for r in range(start, m):
                columns[c, r] -= solved[q, shift + r]
        for c in range(d):
            for e in range(c, d):
                value = np.dot(columns[c], columns[e])
                gram[q, c, e] = value
                gram[q, e, c] = value
        if with_leverage:
            for r in range(n_lev):
                lev[r] = n0[q] * matrix[a, lo + r] + n1[q] * matrix[b, lo + r] - solved[q, lo + r]
            leverage_gram[q] = np.dot(lev, lev)


@dataclass
class _CovarianceOperator:
    """Cached data of the covariance prediction (see KMP._covariance_from_operator).

    matrix: (N, total) row n holds, for each dimension e, W[starts[e]:, rows[n, e]] (W = L_c^-1) in columns
    offsets[e]:offsets[e + 1], then (calibrated scale only) W_1[:, n] (W_1 = L_1^-1) from offsets[D] on;
    gathered: (D, N, ND) G[c, n] = sum_e Sigma_n[e, c] W[:, rows[n, e]];
    kernel: (N, N) covariance kernel of the reference phases; order: argsort of the reference phases and
    sorted_phases the sorted phases (N,).
    """

    matrix: np.ndarray
    gathered: np.ndarray
    starts: list[int]
    offsets: list[int]
    kernel: np.ndarray
    order: np.ndarray
    sorted_phases: np.ndarray


def _cho_solve(factor: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve (L L^T) x = rhs for the lower factor L (n, n) and rhs (n,) or (n, k).

    LAPACK wants column-major storage: a C-ordered L passed as lower would be copied on every call (72 MB at
    n = 3000, most of the cost of a solve with few right-hand sides). Its transpose is the column-major upper
    factor U = L^T of the same matrix, so it is passed instead; the two triangular solves are the same.
    """
    return scipy.linalg.cho_solve((factor.T, False), rhs, check_finite=False)


def _inverse_lower(factor: np.ndarray) -> np.ndarray:
    """L^-1 (n, n), lower triangular, of the lower factor L (LAPACK trtri on U = L^T)."""
    inverse_upper, info = scipy.linalg.lapack.dtrtri(factor.T, lower=0, overwrite_c=0)
    if info != 0:
        raise InvalidParameterError(f"the Cholesky factor is singular (trtri info {info})")
    return np.triu(inverse_upper).T


def _finite_phases(phases: ArrayLike, what: str = "phases") -> np.ndarray:
    s = np.atleast_1d(np.asarray(phases, dtype=np.float64))
    if s.ndim != 1:
        raise InvalidParameterError(f"{what} must be a scalar or a 1-D array, got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise InvalidParameterError(f"{what} must be finite, got {s[~np.isfinite(s)][:3]}")
    return s


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise InvalidParameterError(f"{name} must be a finite positive number, got {value!r}")
    return v


class KMP:
    """KMP with a scalar phase input and D-dimensional output; via-points and null-space corrections.

    Parameters: ``length_scale`` l of the squared-exponential kernel of the mean and the corrections and
    ``covariance_length_scale`` l_c of the covariance (phase units), ``regularization`` lambda (mean),
    ``covariance_regularization`` lambda_c, ``covariance_scale`` c or "calibrated", ``correction_speed`` (m/s,
    see the module docstring). Cost: one Cholesky factorisation of an (ND, ND) matrix (two unless lambda =
    lambda_c and l = l_c) at construction.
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
        self.length_scale = _positive(length_scale, "length_scale")
        self.regularization = _positive(regularization, "regularization")
        self.covariance_regularization = _positive(covariance_regularization, "covariance_regularization")
        self.correction_speed = _positive(correction_speed, "correction_speed")
        self.covariance_length_scale = _positive(covariance_length_scale, "covariance_length_scale")
        self._shared_factor = (
            self.covariance_regularization == self.regularization
            and self.covariance_length_scale == self.length_scale
        )
        self.original_reference = reference
        self.reference = reference
        self.dim = reference.dim
        self._eye = np.eye(self.dim)
        self._refactorise()
        if isinstance(covariance_scale, str):
            if covariance_scale != "calibrated":
                raise InvalidParameterError(
                    f"covariance_scale must be a positive number or 'calibrated', got {covariance_scale!r}"
                )
            traces = np.trace(reference.covariances, axis1=1, axis2=2) / self.dim
            self._leverage_noise = self.covariance_regularization * float(np.exp(np.mean(np.log(traces))))
            k1 = self.covariance_kernel(reference.phases, reference.phases)
            self._factor_leverage: np.ndarray | None = cholesky_lower(
                k1 + self._leverage_noise * np.eye(reference.n_points)
            )
            raw = self._raw_covariance(
                reference.phases, self._factor_cov, self.covariance_length_scale, self._cov_rows
            )
            raw /= self._leverage(reference.phases)[:, None, None]
            target = reference.covariances
            weight = 1.0 / np.einsum("nde,nde->n", target, target)
            numerator = float(np.sum(weight * np.einsum("nde,nde->n", raw, target)))
            denominator = float(np.sum(weight * np.einsum("nde,nde->n", raw, raw)))
            self.covariance_scale = numerator / denominator
        else:
            self.covariance_scale = _positive(covariance_scale, "covariance_scale")
            self._factor_leverage = None
        # correction gain: alpha = correction_speed / max_{s in [l, 1 - l]} ||P(s, s)||_2
        grid = np.linspace(0.0, 1.0, _NORMALISATION_GRID)
        interior = grid[(grid >= self.length_scale) & (grid <= 1.0 - self.length_scale)]
        grid = interior if interior.size else np.array([0.5])
        p_diag = self._raw_covariance(
            grid, self._factor_mean, self.length_scale, self._point_major(self.n_points)
        )
        self.projector_norm_max = float(np.linalg.eigvalsh(p_diag)[:, -1].max())
        self.correction_gain = self.correction_speed / self.projector_norm_max
        # (phases' bytes, covariance (Q, D, D), the mean's kernel matrix (Q, N) on those phases or None)
        self._covariance_cache: tuple[bytes, np.ndarray, np.ndarray | None] | None = None
        self._operator: _CovarianceOperator | None = None
        self._corrections: list[_Correction] = []
        self._active: int | None = None
        self._effective_weights = self._weights.copy()
        self._correction_phases = np.empty(0)
        self._correction_amounts = np.empty((0, self.dim))

    # --- construction helpers ------------------------------------------------------------------------------
    @classmethod
    def fit(
        cls,
        demos: DemonstrationSet,
        *,
        n_phases: int = 100,
        n_components: int | None = None,
        rng: np.random.Generator,
        **kmp_kwargs: float | str,
    ) -> KMP:
        """Reference distribution by GMM/GMR on the demos (fit_reference_distribution), then a KMP on it."""
        reference = fit_reference_distribution(demos, n_phases=n_phases, n_components=n_components, rng=rng)
        return cls(reference, **kmp_kwargs)  # type: ignore[arg-type]

    def kernel(self, a: ArrayLike, b: ArrayLike, length_scale: float | None = None) -> np.ndarray:
        """Kernel matrix (len(a), len(b)), width ``length_scale`` (default l), entries < 1e-16 set to 0."""
        a = np.asarray(a, dtype=np.float64).reshape(-1)
        b = np.asarray(b, dtype=np.float64).reshape(-1)
        scale = self.length_scale if length_scale is None else length_scale
        diff = np.subtract.outer(a, b)
        out = (-0.5 / (scale * scale)) * diff  # same operation order as c * diff * diff, in place
        out *= diff
        np.exp(out, out=out)
        out[out < KERNEL_THRESHOLD] = 0.0
        return out

    def covariance_kernel(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Kernel matrix of the covariance (width l_c)."""
        return self.kernel(a, b, self.covariance_length_scale)

    def _point_major(self, n: int) -> np.ndarray:
        """Row map (n, D): row of (point i, dimension d) is i * D + d (the mean's ordering)."""
        return np.arange(n * self.dim).reshape(n, self.dim)

    def _dimension_major(self, n: int) -> np.ndarray:
        """Row map (n, D): row of (point i, dimension d) is d * n + i (the covariance factor's ordering).

        With this ordering the right-hand side of dimension d is zero above row d * n, so the triangular solve
        of the covariance skips those rows: about (1 + 4 + 9) / 27 of the work for D = 3. Appended via-points
        take the next D rows.
        """
        return np.arange(n * self.dim).reshape(self.dim, n).T.copy()

    def _system_matrix(self, lam: float, length_scale: float, rows: np.ndarray) -> np.ndarray:
        """K + lam Sigma (ND, ND) for the current reference, kernel width ``length_scale``, rows ordered."""
        n, d = self.reference.n_points, self.dim
        k = self.kernel(self.reference.phases, self.reference.phases, length_scale)
        a = np.zeros((n, d, n, d))
        for i in range(d):
            a[:, i, :, i] = k
        idx = np.arange(n)
        a[idx, :, idx, :] += lam * self.reference.covariances
        flat = rows.reshape(-1)
        out = np.empty((n * d, n * d))
        out[flat[:, None], flat[None, :]] = a.reshape(n * d, n * d)
        return out

    def _refactorise(self) -> None:
        n = self.reference.n_points
        self._factor_mean = cholesky_lower(
            self._system_matrix(self.regularization, self.length_scale, self._point_major(n))
        )
        if self._shared_factor:
            self._factor_cov = self._factor_mean
            self._cov_rows = self._point_major(n)
        else:
            self._cov_rows = self._dimension_major(n)
            self._factor_cov = cholesky_lower(
                self._system_matrix(
                    self.covariance_regularization, self.covariance_length_scale, self._cov_rows
                )
            )
        self._update_weights()

    def _update_weights(self) -> None:
        mu = self.reference.means.reshape(-1)
        self._weights = _cho_solve(self._factor_mean, mu).reshape(self.reference.n_points, self.dim)

    def _kstar_transposed(self, kq: np.ndarray) -> np.ndarray:
        """(ND, QD) matrix k*^T for all queries stacked: block (n, q) = k(s_q, s_n) I_D."""
        q, n = kq.shape
        d = self.dim
        out = np.zeros((n, d, q, d))
        kt = kq.T
        for i in range(d):
            out[:, i, :, i] = kt
        return out.reshape(n * d, q * d)

    def _raw_covariance(
        self, phases: np.ndarray, factor: np.ndarray, length_scale: float, rows: np.ndarray
    ) -> np.ndarray:
        """k(s,s) I - k* (L L^T)^-1 k*^T for each phase, (Q, D, D), with the factor's row map (N, D).

        One triangular solve for all phases (per output dimension when the rows are dimension-major, each
        starting at the first row where that dimension's right-hand side is non-zero).
        """
        kq = self.kernel(phases, self.reference.phases, length_scale)
        q = kq.shape[0]
        d = self.dim
        m = factor.shape[0]
        starts = rows.min(axis=0)  # (D,) first row of each dimension
        if np.all(starts < d):  # point-major: one solve with every right-hand side
            v = scipy.linalg.solve_triangular(
                factor, self._kstar_transposed(kq), lower=True, check_finite=False
            ).reshape(m, q, d)
        else:
            v = np.zeros((m, q, d))
            kt = kq.T
            for e in range(d):
                lo = int(starts[e])
                rhs = np.zeros((m - lo, q))
                rhs[rows[:, e] - lo] = kt
                v[lo:, :, e] = scipy.linalg.solve_triangular(
                    factor[lo:, lo:], rhs, lower=True, check_finite=False
                )
        gram = np.matmul(v.transpose(1, 2, 0), v.transpose(1, 0, 2))  # (Q, D, D); faster than einsum here
        out = self._eye[None] - gram  # k(s, s) = 1
        return 0.5 * (out + out.transpose(0, 2, 1))

    def _leverage(self, phases: np.ndarray) -> np.ndarray:
        """r0(s) (Q,) of the calibrated covariance (see the module docstring)."""
        assert self._factor_leverage is not None
        kq = self.covariance_kernel(phases, self.reference.phases)
        v = scipy.linalg.solve_triangular(self._factor_leverage, kq.T, lower=True, check_finite=False)
        return 1.0 - np.einsum("nq,nq->q", v, v)

    # --- prediction ----------------------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return self.reference.n_points

    def predict_mean(self, phases: ArrayLike) -> np.ndarray:
        """Mean (Q, D) at phases (Q,) (a scalar gives Q = 1), including every correction."""
        s = _finite_phases(phases)
        out = self.kernel(s, self.reference.phases) @ self._effective_weights
        if self._corrections:
            out += self.kernel(s, self._correction_phases) @ self._correction_amounts
        return out

    def predict_mean_without_corrections(self, phases: ArrayLike) -> np.ndarray:
        """Mean (Q, D) of eq. (1) alone, ignoring corrections."""
        s = _finite_phases(phases)
        return self.kernel(s, self.reference.phases) @ self._weights

    def predict_mean_derivative(self, phases: ArrayLike) -> np.ndarray:
        """d mean / d s (Q, D) at phases (Q,), analytic, including corrections (m per unit phase)."""
        s = _finite_phases(phases)
        ref = self.reference.phases
        dk = self.kernel(s, ref) * ((ref[None, :] - s[:, None]) / self.length_scale**2)
        out = dk @ self._effective_weights
        if self._corrections:
            cp = self._correction_phases
            dkc = self.kernel(s, cp) * ((cp[None, :] - s[:, None]) / self.length_scale**2)
            out += dkc @ self._correction_amounts
        return out

    def predict_covariance(self, phases: ArrayLike) -> np.ndarray:
        """Covariance (Q, D, D) at phases (Q,), symmetric; unchanged by corrections.

        The last result is cached (keyed by the phases' bytes, cleared by via-points), so rebuilding a
        cylinder on the same grid during a correction costs a copy, not a triangular solve.
        """
        s = _finite_phases(phases)
        key = s.tobytes()
        cached = self._covariance_cache
        if cached is not None and cached[0] == key:
            return cached[1].copy()
        out = self._covariance_from_operator(s)
        self._covariance_cache = (key, out, None)
        return out.copy()

    def _covariance_from_operator(self, phases: np.ndarray) -> np.ndarray:
        """C(s) (Q, D, D) with the cached inverse factor W = L^-1: one GEMM for every phase, dimension and r0.

        Evaluating k* M^-1 k*^T (M = K + N, N = lambda_c Sigma) as |W k*^T|^2 directly would cancel: it is
        close to I, and W's entries are large, so R = I - |W k*^T|^2 would keep only ~7 digits. Instead k
        (Q, N) is split as k^T = K alpha + e, alpha the linear interpolation weights of s between its two
        neighbouring reference phases (A = alpha kron I_D) and e the small remainder; with
        K M^-1 K = K - N + N M^-1 N this gives, exactly,

            R(s) = (1 - 2 alpha^T k + alpha^T K alpha) I + A^T N A - Z^T M^-1 Z,   Z = N A - e kron I_D,

        and W Z = -(W (e kron I_D)) + lambda_c sum_j alpha_j W[:, rows[j]] Sigma_j: one GEMM e @ operator (the
        stacked column blocks of W, see :meth:`_build_covariance_operator`) plus two gathered rows per phase.
        The leverage r0 of the calibrated scale is the same formula for M_1 = K + sigma0^2 lambda_c I.
        Accuracy ~1e-10 relative (better than the triangular solve of :meth:`_raw_covariance`).
        """
        if self._operator is None:
            self._operator = self._build_covariance_operator()
        op = self._operator
        matrix, starts, offsets = op.matrix, op.starts, op.offsets
        d = self.dim
        q = phases.shape[0]
        n = self.reference.n_points
        m = self._factor_cov.shape[0]
        kq = self.covariance_kernel(phases, self.reference.phases)  # (Q, N)
        # linear interpolation weights alpha on the two neighbouring reference phases (clamped at the ends)
        if n > 1:
            pos = np.clip(np.searchsorted(op.sorted_phases, phases), 1, n - 1)
            left, right = op.sorted_phases[pos - 1], op.sorted_phases[pos]
            weight = np.clip((phases - left) / (right - left), 0.0, 1.0)
            j0, j1 = op.order[pos - 1], op.order[pos]
        else:
            weight = np.zeros(q)
            j0 = j1 = np.zeros(q, dtype=np.intp)
        a0, a1 = 1.0 - weight, weight
        rows_q = np.arange(q)
        remainder = kq - a0[:, None] * op.kernel[j0] - a1[:, None] * op.kernel[j1]
        bracket = (
            1.0
            - 2.0 * (a0 * kq[rows_q, j0] + a1 * kq[rows_q, j1])
            + (a0 * a0 + a1 * a1 + 2.0 * a0 * a1 * op.kernel[j0, j1])
        )
        solved = remainder @ matrix  # (Q, total): W (e kron I) per dimension block, then W_1 e
        lam = self.covariance_regularization
        sigma = self.reference.covariances
        gram = np.empty((q, d, d))  # Z^T M^-1 Z
        leverage_gram = np.zeros(q)
        _covariance_grams(
            solved,
            op.gathered,
            matrix,
            j0,
            j1,
            lam * a0,
            lam * a1,
            (self._leverage_noise * a0) if self._factor_leverage is not None else a0,
            (self._leverage_noise * a1) if self._factor_leverage is not None else a1,
            np.asarray(starts, dtype=np.intp),
            np.asarray(offsets, dtype=np.intp),
            m,
            self._factor_leverage is not None,
            gram,
            leverage_gram,
        )
        out = (lam * (a0 * a0)[:, None, None]) * sigma[j0]
        out += (lam * (a1 * a1)[:, None, None]) * sigma[j1]
        out -= gram
        out[:, np.arange(d), np.arange(d)] += bracket[:, None]
        out = 0.5 * (out + out.transpose(0, 2, 1))
        if self._factor_leverage is None:
            out *= self.covariance_scale
        else:
            leverage = bracket + self._leverage_noise * (a0 * a0 + a1 * a1) - leverage_gram
            out *= (self.covariance_scale / leverage)[:, None, None]
        return out

    def _build_covariance_operator(self) -> _CovarianceOperator:
        """The cached data of :meth:`_covariance_from_operator`, built on first use after construction or a
        via-point (one trtri per factor, O((ND)^3) / 3, and the reference kernel matrix)."""
        inverse_t = _inverse_lower(self._factor_cov).T  # W^T: row r is column r of W (contiguous)
        rows = self._cov_rows
        m = inverse_t.shape[0]
        n, d = self.reference.n_points, self.dim
        starts = [int(x) for x in rows.min(axis=0)]
        columns = [inverse_t[rows[:, e]] for e in range(d)]  # (N, m) each: W[:, rows[n, e]] in row n
        blocks = [columns[e][:, lo:] for e, lo in enumerate(starts)]
        offsets = [0]
        for lo in starts:
            offsets.append(offsets[-1] + m - lo)
        if self._factor_leverage is not None:
            blocks.append(_inverse_lower(self._factor_leverage).T)
        ref = self.reference.phases
        order = np.argsort(ref, kind="stable")
        gathered = np.empty((d, n, m))  # G[c, n] = sum_e Sigma_n[e, c] W[:, rows[n, e]]
        sigma = self.reference.covariances
        for c in range(d):
            np.multiply(sigma[:, 0, c, None], columns[0], out=gathered[c])
            for e in range(1, d):
                gathered[c] += sigma[:, e, c, None] * columns[e]
        return _CovarianceOperator(
            matrix=np.ascontiguousarray(np.concatenate(blocks, axis=1)),
            gathered=gathered,
            starts=starts,
            offsets=offsets,
            kernel=self.covariance_kernel(ref, ref),
            order=order,
            sorted_phases=ref[order],
        )

    def predict(self, phases: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Mean (Q, D) and covariance (Q, D, D) at phases (Q,).

        On the phases of the cached covariance the mean's kernel matrix (Q, N) is cached as well, so
        rebuilding a cylinder on the same grid during a correction evaluates no kernel on that grid.
        """
        s = _finite_phases(phases)
        covariance = self.predict_covariance(s)
        cached = self._covariance_cache
        assert cached is not None
        kernel = cached[2]
        if kernel is None:
            kernel = self.kernel(s, self.reference.phases)
            self._covariance_cache = (cached[0], cached[1], kernel)
        mean = kernel @ self._effective_weights
        if self._corrections:
            mean += self.kernel(s, self._correction_phases) @ self._correction_amounts
        return mean, covariance

    def covariance_reproduction_error(self) -> np.ndarray:
        """(N,) relative Frobenius error ||C(s_n) - Sigma_n||_F / ||Sigma_n||_F at the reference phases."""
        target = self.reference.covariances
        diff = self.predict_covariance(self.reference.phases) - target
        return np.linalg.norm(diff, axis=(1, 2)) / np.linalg.norm(target, axis=(1, 2))

    # --- via-points ----------------------------------------------------------------------------------------
    def default_via_point_tolerance(self) -> float:
        """Half the smallest spacing between reference phases (0 for a single point)."""
        s = np.unique(self.reference.phases)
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
        """Add {phase, mean (D,), covariance (D, D)} to the reference; returns the index of the point.

        The reference point nearest to ``phase`` is replaced when it lies within ``tolerance`` (default: half
        the smallest reference spacing); it keeps its own phase s_n, so K does not change. Otherwise the point
        is appended. ``method="full"`` refactorises K + lambda Sigma (O((ND)^3)); ``"incremental"`` updates
        the cached factor in O((ND)^2): replacing changes one D x D block of lambda Sigma, a symmetric update
        of rank <= D done as rank-1 updates/downdates; appending borders the factor with D columns.
        Corrections keep their accumulated commands and are re-projected on the new factor; the covariance
        scale and the correction gain keep their values from construction.
        """
        if method not in ("incremental", "full"):
            raise InvalidParameterError(f"method must be 'incremental' or 'full', got {method!r}")
        s_bar = float(phase)
        if not math.isfinite(s_bar):
            raise InvalidParameterError(f"via-point phase must be finite, got {phase!r}")
        d = self.dim
        mu_bar = np.asarray(mean, dtype=np.float64)
        if mu_bar.shape != (d,) or not np.all(np.isfinite(mu_bar)):
            raise InvalidParameterError(
                f"via-point mean must be a finite vector of shape ({d},), got {mu_bar.shape}"
            )
        cov_bar = np.asarray(covariance, dtype=np.float64)
        if cov_bar.shape != (d, d):
            raise InvalidParameterError(
                f"via-point covariance must have shape ({d}, {d}), got {cov_bar.shape}"
            )
        tol = self.default_via_point_tolerance() if tolerance is None else float(tolerance)
        if not math.isfinite(tol) or tol < 0.0:
            raise InvalidParameterError(f"tolerance must be a finite number >= 0, got {tolerance!r}")
        old = self.reference
        distance = np.abs(old.phases - s_bar)
        nearest = int(np.argmin(distance))
        replace = bool(distance[nearest] <= tol)
        if replace:
            means = old.means.copy()
            covs = old.covariances.copy()
            means[nearest] = mu_bar
            covs[nearest] = cov_bar
            new_ref = ReferenceDistribution(old.phases, means, covs)  # validates SPD
            index = nearest
        else:
            new_ref = ReferenceDistribution(
                np.append(old.phases, s_bar),
                np.concatenate([old.means, mu_bar[None]], axis=0),
                np.concatenate([old.covariances, cov_bar[None]], axis=0),
            )
            index = old.n_points
        if method == "full":
            self.reference = new_ref
            self._refactorise()
            if self._factor_leverage is not None:
                k1 = self.covariance_kernel(new_ref.phases, new_ref.phases)
                self._factor_leverage = cholesky_lower(k1 + self._leverage_noise * np.eye(new_ref.n_points))
        else:
            mean_rows = self._point_major(old.n_points)
            kinds = [("mean", self.regularization, self.length_scale, self._factor_mean, mean_rows)]
            if not self._shared_factor:
                kinds.append(
                    (
                        "cov",
                        self.covariance_regularization,
                        self.covariance_length_scale,
                        self._factor_cov,
                        self._cov_rows,
                    )
                )
            factors = {}
            for kind, lam, scale, factor, rows in kinds:
                if replace:
                    change = lam * (new_ref.covariances[nearest] - old.covariances[nearest])
                    eigval, eigvec = np.linalg.eigh(0.5 * (change + change.T))
                    keep = np.abs(eigval) > 1e-15 * max(1.0, float(np.abs(eigval).max()))
                    vectors = np.zeros((factor.shape[0], int(keep.sum())))
                    vectors[rows[nearest]] = eigvec[:, keep] * np.sqrt(np.abs(eigval[keep]))
                    factors[kind] = modify_factor(factor, vectors, np.sign(eigval[keep]))
                else:
                    k_new = self.kernel(old.phases, [s_bar], scale)[:, 0]
                    border = np.zeros((factor.shape[0], d))
                    for e in range(d):
                        border[rows[:, e], e] = k_new
                    corner = self._eye + lam * cov_bar  # k(s, s) = 1
                    factors[kind] = border_factor(factor, border, corner)
            if not replace:
                size = old.n_points * d
                if self._shared_factor:
                    self._cov_rows = self._point_major(old.n_points + 1)
                else:
                    self._cov_rows = np.vstack([self._cov_rows, size + np.arange(d)[None, :]])
            if not replace and self._factor_leverage is not None:
                k_new = self.covariance_kernel(old.phases, [s_bar])
                self._factor_leverage = border_factor(
                    self._factor_leverage, k_new, np.array([[1.0 + self._leverage_noise]])
                )
            self.reference = new_ref
            self._factor_mean = factors["mean"]
            self._factor_cov = factors["mean"] if self._shared_factor else factors["cov"]
            self._update_weights()
        self._covariance_cache = None
        self._operator = None
        for correction in self._corrections:
            correction.solved = self._solve_correction(correction.phase)
        self._rebuild_effective_weights()
        return index

    # --- null-space corrections ----------------------------------------------------------------------------
    def correction_projector(self, phases: ArrayLike, s_hat: float) -> np.ndarray:
        """P(s*, s_hat) (Q, D, D) for phases (Q,): k(s*, s_hat) I - k* (K + lambda Sigma)^-1 K_hat."""
        s = _finite_phases(phases)
        solved = self._solve_correction(float(s_hat))
        kq = self.kernel(s, self.reference.phases)
        n, d = self.reference.n_points, self.dim
        projected = (kq @ solved.reshape(n, d * d)).reshape(-1, d, d)
        return self.kernel(s, [s_hat])[:, 0, None, None] * self._eye[None] - projected

    def _solve_correction(self, s_hat: float) -> np.ndarray:
        """(K + lambda Sigma)^-1 K_hat as (N, D, D): one solve, D right-hand sides, on the cached factor."""
        k_hat = self.kernel(self.reference.phases, [s_hat])[:, 0]
        rhs = self._kstar_transposed(k_hat[None, :])  # (ND, D)
        return _cho_solve(self._factor_mean, rhs).reshape(self.reference.n_points, self.dim, self.dim)

    @property
    def corrections(self) -> list[tuple[float, np.ndarray]]:
        """(phase s_hat, accumulated w_c (D,) in m) for every correction, in the order they were started."""
        return [(c.phase, c.amount.copy()) for c in self._corrections]

    @property
    def active_correction(self) -> int | None:
        return self._active

    def start_correction(self, phase: float) -> int:
        """Start a correction at s_hat = ``phase``; later commands accumulate into it. Returns its index."""
        s_hat = float(phase)
        if not math.isfinite(s_hat):
            raise InvalidParameterError(f"correction phase must be finite, got {phase!r}")
        self._corrections.append(_Correction(s_hat, self._solve_correction(s_hat), np.zeros(self.dim)))
        self._correction_phases = np.append(self._correction_phases, s_hat)
        self._correction_amounts = np.concatenate([self._correction_amounts, np.zeros((1, self.dim))], axis=0)
        self._active = len(self._corrections) - 1
        return self._active

    def end_correction(self) -> None:
        """Stop accumulating into the active correction (it stays applied)."""
        self._active = None

    def apply_correction_command(self, command: ArrayLike, dt: float) -> None:
        """Accumulate alpha * command * dt into the active correction; command (D,) in [-1, 1], dt (s)."""
        if self._active is None:
            raise CorrectionStateError(
                "no active correction: call start_correction(phase) before sending commands"
            )
        u = np.asarray(command, dtype=np.float64)
        if u.shape != (self.dim,):
            raise InvalidParameterError(f"correction command must have shape ({self.dim},), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise InvalidParameterError(f"correction command must be finite, got {u}")
        step = float(dt)
        if not math.isfinite(step) or step < 0.0:
            raise InvalidParameterError(f"dt must be a finite number >= 0 (s), got {dt!r}")
        delta = (self.correction_gain * step) * u
        correction = self._corrections[self._active]
        correction.amount += delta
        self._correction_amounts[self._active] += delta
        self._effective_weights -= correction.solved @ delta

    def clear_corrections(self) -> None:
        """Remove every correction: the mean is eq. (1) again."""
        self._corrections = []
        self._active = None
        self._correction_phases = np.empty(0)
        self._correction_amounts = np.empty((0, self.dim))
        self._effective_weights = self._weights.copy()

    def _rebuild_effective_weights(self) -> None:
        eff = self._weights.copy()
        for c in self._corrections:
            eff -= c.solved @ c.amount
        self._effective_weights = eff
        self._correction_phases = np.array([c.phase for c in self._corrections], dtype=np.float64)
        self._correction_amounts = np.array([c.amount for c in self._corrections], dtype=np.float64).reshape(
            -1, self.dim
        )

    # --- copies --------------------------------------------------------------------------------------------
    def copy(self) -> KMP:
        """An independent KMP sharing the factors (never modified in place); its corrections are copied."""
        other = _copy.copy(self)
        other._corrections = [_Correction(c.phase, c.solved, c.amount.copy()) for c in self._corrections]
        other._effective_weights = self._effective_weights.copy()
        other._correction_phases = self._correction_phases.copy()
        other._correction_amounts = self._correction_amounts.copy()
        return other

    @property
    def factor(self) -> np.ndarray:
        """The cached lower Cholesky factor of K + lambda Sigma (ND, ND); read-only by convention."""
        return self._factor_mean
