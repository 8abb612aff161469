"""The kernel and the factored KMP system K + lambda Sigma, with its via-point updates.

Notation (D output dimensions, N reference points): K = [k(s_i, s_j)] kron I_D, Sigma = blockdiag(Sigma_n);
the factor's rows follow a row map ``rows`` (N, D): row ``rows[n, d]`` is dimension d of point n. The
choice of kernel threshold and row orderings: docs/decisions/0002-kernel-threshold-and-row-orderings.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sctqp.learning.cholesky import border_factor, cho_solve_lower, cholesky_lower, modify_factor

#: Kernel entries below this are set to exactly zero (subnormals slow the factorisation, change nothing).
KERNEL_THRESHOLD = 1e-16


def squared_exponential(a: ArrayLike, b: ArrayLike, length_scale: float) -> np.ndarray:
    """Kernel matrix (len(a), len(b)) of k(s, s') = exp(-(s - s')^2 / (2 l^2)); entries < 1e-16 set to 0."""
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    diff = np.subtract.outer(a, b)  # callers keep |a - b| moderate (KMP clips far query phases)
    out = (-0.5 / (length_scale * length_scale)) * diff  # same operation order as c * diff * diff
    out *= diff
    np.exp(out, out=out)
    out[out < KERNEL_THRESHOLD] = 0.0
    return out


def point_major_rows(n: int, d: int) -> np.ndarray:
    """Row map (n, D): row of (point i, dimension e) is i * D + e (the mean's ordering)."""
    return np.arange(n * d).reshape(n, d)


def dimension_major_rows(n: int, d: int) -> np.ndarray:
    """Row map (n, D): row of (point i, dimension e) is e * n + i (the covariance factor's ordering).

    The right-hand side of dimension e is then zero above row e * n, which triangular solves can skip.
    """
    return np.arange(n * d).reshape(d, n).T.copy()


def kernel_blocks_transposed(kq: np.ndarray, d: int) -> np.ndarray:
    """k*^T (N D, Q D) for kernel rows kq (Q, N), point-major: block (n, q) = k(s_q, s_n) I_D."""
    q, n = kq.shape
    out = np.zeros((n, d, q, d))
    kt = kq.T
    for i in range(d):
        out[:, i, :, i] = kt
    return out.reshape(n * d, q * d)


@dataclass(frozen=True)
class FactoredSystem:
    """Lower Cholesky factor (ND, ND) of K + regularization Sigma, its row map (N, D) and kernel width.

    Immutable: the via-point updates return a new system (the factor may be shared between KMP copies).
    """

    factor: np.ndarray
    rows: np.ndarray
    length_scale: float
    regularization: float

    @classmethod
    def build(
        cls,
        phases: np.ndarray,
        covariances: np.ndarray,
        *,
        length_scale: float,
        regularization: float,
        dimension_major: bool = False,
    ) -> FactoredSystem:
        """Factorise K + regularization Sigma for phases (N,), covariances (N, D, D). Cost O((ND)^3 / 3)."""
        n, d = covariances.shape[0], covariances.shape[1]
        rows = dimension_major_rows(n, d) if dimension_major else point_major_rows(n, d)
        k = squared_exponential(phases, phases, length_scale)
        # A[rows[i, e], rows[j, f]] = k_ij [e == f] + regularization Sigma_i[e, f] [i == j], column-major
        # (LAPACK factorises it in place), written through its row-major transpose At[c, r] = A[r, c]
        matrix = np.zeros((n * d, n * d), order="F")
        blocks = matrix.T.reshape((d, n, d, n) if dimension_major else (n, d, n, d))
        idx = np.arange(n)
        sigma_t = regularization * covariances.transpose(0, 2, 1)  # (N, D, D): [i, f, e]
        if dimension_major:  # At[f n + j, e n + i]
            for e in range(d):
                blocks[e, :, e, :] = k.T
            blocks[:, idx, :, idx] += sigma_t
        else:  # At[j D + f, i D + e]
            for e in range(d):
                blocks[:, e, :, e] = k.T
            blocks[idx, :, idx, :] += sigma_t
        return cls(cholesky_lower(matrix, overwrite=True), rows, float(length_scale), float(regularization))

    @property
    def dim(self) -> int:
        return int(self.rows.shape[1])

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """(K + lambda Sigma)^-1 rhs for rhs (ND,) or (ND, k), rows in this system's ordering."""
        return cho_solve_lower(self.factor, rhs)

    def with_block_changed(self, index: int, old: np.ndarray, new: np.ndarray) -> FactoredSystem:
        """The system with Sigma_index changed from ``old`` to ``new`` (D, D): a rank <= D update/downdate,
        O((ND)^2)."""
        change = self.regularization * (new - old)
        eigval, eigvec = np.linalg.eigh(0.5 * (change + change.T))
        keep = np.abs(eigval) > 1e-15 * max(1.0, float(np.abs(eigval).max()))
        vectors = np.zeros((self.factor.shape[0], int(keep.sum())))
        vectors[self.rows[index]] = eigvec[:, keep] * np.sqrt(np.abs(eigval[keep]))
        factor = modify_factor(self.factor, vectors, np.sign(eigval[keep]))
        return FactoredSystem(factor, self.rows, self.length_scale, self.regularization)

    def without_point(self, index: int) -> FactoredSystem:
        """The system with point ``index`` (its D rows) removed: for each removed row r (last first) the
        trailing factor gets the rank-1 update by column r below it, O((ND)^2) per row."""
        factor = self.factor
        rows = self.rows
        for r in sorted((int(x) for x in rows[index]), reverse=True):
            column = factor[r + 1 :, r].copy()
            keep = np.r_[0:r, r + 1 : factor.shape[0]]
            out = factor[np.ix_(keep, keep)]
            if column.size:
                out[r:, r:] = modify_factor(factor[r + 1 :, r + 1 :], column[:, None], np.ones(1))
            factor = out
        removed = np.sort(rows[index])
        remaining = np.delete(rows, index, axis=0)
        remaining = remaining - np.searchsorted(removed, remaining)
        return FactoredSystem(factor, remaining, self.length_scale, self.regularization)

    def with_point_appended(self, phases: np.ndarray, phase: float, covariance: np.ndarray) -> FactoredSystem:
        """The system with a point {phase, covariance (D, D)} appended to the points at ``phases`` (N,):
        the factor is bordered with D columns (O((ND)^2)); the new point takes the next D rows."""
        d = self.dim
        size = self.factor.shape[0]
        k_new = squared_exponential(phases, [phase], self.length_scale)[:, 0]
        border = np.zeros((size, d))
        for e in range(d):
            border[self.rows[:, e], e] = k_new
        corner = np.eye(d) + self.regularization * covariance  # k(s, s) = 1
        factor = border_factor(self.factor, border, corner)
        rows = np.vstack([self.rows, size + np.arange(d)[None, :]])
        return FactoredSystem(factor, rows, self.length_scale, self.regularization)
