"""The KMP covariance C(s) = c R(s) [/ r0(s)]: calibrated scale, cached inverse factor, interpolation split.

R(s) = k(s, s) I_D - k* (K + lambda_c Sigma)^-1 k*^T (kernel width l_c); with the calibrated scale it is
divided by the leverage r0(s) = 1 - k (K_1 + lambda_c sigma0^2 I)^-1 k^T of a homoscedastic reference on the
same phases, and c is a relative least-squares fit of C(s_n) to Sigma_n. Derivation, accuracy and cost:
docs/decisions/0004-calibrated-covariance-scale.md and 0006-covariance-interpolation-split.md. A KMP builds
its operator with :func:`build_covariance` on first use (docs/decisions/0096-lazy-kmp-construction.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.learning.cholesky import inverse_lower
from sctqp.learning.system import FactoredSystem, squared_exponential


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


@dataclass(frozen=True)
class _InverseFactorBlocks:
    """Cached data of :meth:`CovarianceOperator.evaluate`.

    matrix: (N, total) row n holds, for each dimension e, W[starts[e]:, rows[n, e]] (W = L_c^-1) in columns
    offsets[e]:offsets[e + 1], then (calibrated scale only) W_1[:, n] (W_1 = L_1^-1) from offsets[D] on;
    gathered: (D, N, ND) G[c, n] = sum_e Sigma_n[e, c] W[:, rows[n, e]];
    kernel: (N, N) covariance kernel of the reference phases; order: argsort of the reference phases and
    sorted_phases the sorted phases (N,).
    """

    matrix: np.ndarray
    gathered: np.ndarray
    starts: np.ndarray
    offsets: np.ndarray
    kernel: np.ndarray
    order: np.ndarray
    sorted_phases: np.ndarray


class CovarianceOperator:
    """C(s) (Q, D, D) of a KMP for the points (phases (N,), covariances (N, D, D)) in the factor's order.

    ``system`` is the factored K + lambda_c Sigma (kernel width l_c); ``leverage`` (calibrated scale only) the
    factored K_1 + lambda_c sigma0^2 I (D = 1) and ``leverage_noise`` = lambda_c sigma0^2; ``scale`` c.
    Immutable apart from a lazily built cache: W = L^-1 and its gathered columns, about 2 (ND)^2 floats.
    """

    def __init__(
        self,
        phases: np.ndarray,
        covariances: np.ndarray,
        system: FactoredSystem,
        *,
        scale: float,
        leverage: FactoredSystem | None = None,
        leverage_noise: float = 0.0,
    ):
        self.phases = phases
        self.covariances = covariances
        self.system = system
        self.scale = float(scale)
        self.leverage = leverage
        self.leverage_noise = float(leverage_noise)
        self._blocks: _InverseFactorBlocks | None = None

    @classmethod
    def fitted(
        cls, phases: np.ndarray, covariances: np.ndarray, system: FactoredSystem
    ) -> tuple[CovarianceOperator, np.ndarray]:
        """The calibrated operator and C(s_n) (N, D, D) at the points: leverage system from the geometric mean
        of tr(Sigma_n) / D, scale c by the weighted (1 / ||Sigma_n||_F^2) least-squares fit of
        c R(s_n) / r0(s_n) to Sigma_n."""
        d = covariances.shape[1]
        traces = np.trace(covariances, axis1=1, axis2=2) / d
        variance = float(np.exp(np.mean(np.log(traces))))
        homoscedastic = np.full((phases.shape[0], 1, 1), variance)
        leverage = FactoredSystem.build(
            phases, homoscedastic, length_scale=system.length_scale, regularization=system.regularization
        )
        unit = cls(
            phases,
            covariances,
            system,
            scale=1.0,
            leverage=leverage,
            leverage_noise=system.regularization * variance,
        )
        raw = unit.evaluate(phases)
        weight = 1.0 / np.einsum("nde,nde->n", covariances, covariances)
        numerator = float(np.sum(weight * np.einsum("nde,nde->n", raw, covariances)))
        denominator = float(np.sum(weight * np.einsum("nde,nde->n", raw, raw)))
        calibrated = cls(
            phases,
            covariances,
            system,
            scale=numerator / denominator,
            leverage=leverage,
            leverage_noise=unit.leverage_noise,
        )
        calibrated._blocks = unit._blocks  # same factors: keep the inverse built for the fit
        return calibrated, calibrated.scale * raw

    @property
    def calibrated(self) -> bool:
        return self.leverage is not None

    def leverage_variance(self) -> float:
        """sigma0^2 of the leverage system (0 without calibration)."""
        return self.leverage_noise / self.system.regularization if self.calibrated else 0.0

    def updated(
        self,
        phases: np.ndarray,
        covariances: np.ndarray,
        system: FactoredSystem,
        leverage: FactoredSystem | None,
    ) -> CovarianceOperator:
        """The operator on new points and factors (after a via-point), keeping c and sigma0."""
        return CovarianceOperator(
            phases,
            covariances,
            system,
            scale=self.scale,
            leverage=leverage,
            leverage_noise=self.leverage_noise,
        )

    def _build(self) -> _InverseFactorBlocks:
        """One trtri per factor, O((ND)^3) / 3, the gathered columns and the reference kernel matrix."""
        inverse_t = inverse_lower(self.system.factor).T  # W^T: row r is column r of W (contiguous)
        rows = self.system.rows
        m = inverse_t.shape[0]
        n, d = self.phases.shape[0], rows.shape[1]
        starts = [int(x) for x in rows.min(axis=0)]
        columns = [inverse_t[rows[:, e]] for e in range(d)]  # (N, m) each: W[:, rows[n, e]] in row n
        blocks = [columns[e][:, lo:] for e, lo in enumerate(starts)]
        offsets = [0]
        for lo in starts:
            offsets.append(offsets[-1] + m - lo)
        if self.leverage is not None:
            blocks.append(inverse_lower(self.leverage.factor).T)
        order = np.argsort(self.phases, kind="stable")
        gathered = np.empty((d, n, m))  # G[c, n] = sum_e Sigma_n[e, c] W[:, rows[n, e]]
        sigma = self.covariances
        for c in range(d):
            np.multiply(sigma[:, 0, c, None], columns[0], out=gathered[c])
            for e in range(1, d):
                gathered[c] += sigma[:, e, c, None] * columns[e]
        return _InverseFactorBlocks(
            matrix=np.ascontiguousarray(np.concatenate(blocks, axis=1)),
            gathered=gathered,
            starts=np.asarray(starts, dtype=np.intp),
            offsets=np.asarray(offsets, dtype=np.intp),
            kernel=squared_exponential(self.phases, self.phases, self.system.length_scale),
            order=order,
            sorted_phases=self.phases[order],
        )

    def evaluate(self, phases: np.ndarray) -> np.ndarray:
        """C(s) (Q, D, D), symmetric, for finite phases (Q,): one GEMM for every phase, dimension and r0.

        The kernel row k (Q, N) is split as k^T = K alpha + e (alpha: linear interpolation weights between the
        two neighbouring reference phases, A = alpha kron I_D; e the small remainder). With
        K M^-1 K = K - N + N M^-1 N (M = K + N, N = lambda_c Sigma) this gives, exactly,

            R(s) = (1 - 2 alpha^T k + alpha^T K alpha) I + A^T N A - Z^T M^-1 Z,   Z = N A - e kron I_D,

        which keeps the digits that I - |W k*^T|^2 would lose to cancellation
        (docs/decisions/0006-covariance-interpolation-split.md).
        """
        if self._blocks is None:
            self._blocks = self._build()
        op = self._blocks
        matrix = op.matrix
        d = self.covariances.shape[1]
        q = phases.shape[0]
        n = self.phases.shape[0]
        m = self.system.factor.shape[0]
        kq = squared_exponential(phases, self.phases, self.system.length_scale)  # (Q, N)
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
        lam = self.system.regularization
        sigma = self.covariances
        gram = np.empty((q, d, d))  # Z^T M^-1 Z
        leverage_gram = np.zeros(q)
        calibrated = self.leverage is not None
        _covariance_grams(
            solved,
            op.gathered,
            matrix,
            j0,
            j1,
            lam * a0,
            lam * a1,
            (self.leverage_noise * a0) if calibrated else a0,
            (self.leverage_noise * a1) if calibrated else a1,
            op.starts,
            op.offsets,
            m,
            calibrated,
            gram,
            leverage_gram,
        )
        out = (lam * (a0 * a0)[:, None, None]) * sigma[j0]
        out += (lam * (a1 * a1)[:, None, None]) * sigma[j1]
        out -= gram
        out[:, np.arange(d), np.arange(d)] += bracket[:, None]
        out = 0.5 * (out + out.transpose(0, 2, 1))
        if not calibrated:
            out *= self.scale
        else:
            leverage = bracket + self.leverage_noise * (a0 * a0 + a1 * a1) - leverage_gram
            out *= (self.scale / leverage)[:, None, None]
        return out


def build_covariance(
    phases: np.ndarray,
    covariances: np.ndarray,
    mean_system: FactoredSystem | None,
    *,
    length_scale: float,
    regularization: float,
    scale: float | None,
) -> tuple[CovarianceOperator, np.ndarray]:
    """A KMP's covariance operator on its points (phases (N,), covariances (N, D, D), factor order) and
    C(s_n) (N, D, D) there.

    ``mean_system``: the mean's factored system when it is also the covariance's (same l and lambda), else
    None and K + lambda_c Sigma is factorised here (dimension-major). ``scale``: c, or None to calibrate
    (:meth:`CovarianceOperator.fitted`). Raises InvalidParameterError when C(s_n) is not positive definite.
    """
    if mean_system is None:
        system = FactoredSystem.build(
            phases,
            covariances,
            length_scale=length_scale,
            regularization=regularization,
            dimension_major=True,
        )
    else:
        system = mean_system
    if scale is None:
        operator, at_points = CovarianceOperator.fitted(phases, covariances, system)
    else:
        operator = CovarianceOperator(phases, covariances, system, scale=scale)
        at_points = operator.evaluate(phases)
    c = operator.scale
    if not (math.isfinite(c) and c > 0.0 and np.all(np.linalg.eigvalsh(at_points)[:, 0] > 0.0)):
        raise InvalidParameterError(
            f"the KMP covariance is not positive definite at the reference phases (covariance_scale "
            f"{c!r}): the reference covariances are too small for the kernel's conditioning; "
            "increase them, the covariance_regularization or decrease the number of phases"
        )
    return operator, at_points
