"""Cholesky factor helpers: factorise once, extend by bordering, and modify by rank-1 updates/downdates.

All factors are dense lower-triangular float64 arrays with an exactly zero upper triangle, A = L L^T.
Functions here never modify their input factor: they return a new array, so a factor can be shared between
objects.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from sctqp.errors import InvalidParameterError


def cholesky_lower(matrix: np.ndarray, *, overwrite: bool = False) -> np.ndarray:
    """Lower Cholesky factor L (n, n) of a symmetric positive definite ``matrix`` (n, n), via cho_factor.

    ``overwrite``: ``matrix`` may be used as LAPACK's work array (no copy when it is column-major).
    """
    try:
        factor, _ = scipy.linalg.cho_factor(matrix, lower=True, overwrite_a=overwrite, check_finite=False)
    except np.linalg.LinAlgError as exc:
        raise InvalidParameterError(
            f"matrix of size {matrix.shape[0]} is not positive definite ({exc}); check the covariances and "
            "regularisation"
        ) from exc
    return np.tril(factor)


def cho_solve_lower(factor: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve (L L^T) x = rhs for x, with L the lower factor (n, n) and rhs (n,) or (n, k).

    LAPACK wants column-major storage: a C-ordered L passed as lower would be copied on every call. Its
    transpose is the column-major upper factor U = L^T of the same matrix, so that is passed instead.
    """
    return scipy.linalg.cho_solve((factor.T, False), rhs, check_finite=False)


def inverse_lower(factor: np.ndarray) -> np.ndarray:
    """L^-1 (n, n), lower triangular, of the lower factor L (LAPACK trtri on U = L^T)."""
    inverse_upper, info = scipy.linalg.lapack.dtrtri(factor.T, lower=0, overwrite_c=0)
    if info != 0:
        raise InvalidParameterError(f"the Cholesky factor is singular (trtri info {info})")
    return np.triu(inverse_upper).T


def border_factor(factor: np.ndarray, border: np.ndarray, corner: np.ndarray) -> np.ndarray:
    """Factor of [[A, B], [B^T, C]] from the factor L (n, n) of A, B (n, k), C (k, k). Cost O(n^2 k).

    L' = [[L, 0], [l^T, L22]] with l = L^-1 B (one triangular solve) and L22 = chol(C - l^T l).
    """
    n = factor.shape[0]
    k = corner.shape[0]
    cross = scipy.linalg.solve_triangular(factor, border, lower=True, check_finite=False)  # (n, k)
    schur = corner - cross.T @ cross
    out = np.zeros((n + k, n + k))
    out[:n, :n] = factor
    out[n:, :n] = cross.T
    out[n:, n:] = cholesky_lower(0.5 * (schur + schur.T))
    return out


def modify_factor(
    factor: np.ndarray, vectors: np.ndarray, signs: np.ndarray, *, block: int = 48
) -> np.ndarray:
    """Factor of A + sum_j signs[j] w_j w_j^T from the factor L (n, n) of A; w_j = vectors[:, j], (n, r).

    A sequence of rank-1 updates (sign +1) and downdates (sign -1) in two passes, all updates first, so the
    intermediate matrix stays positive definite whenever the result is. Only the trailing block from the first
    non-zero row of the vectors changes. Each pass modifies k vectors at once without a Python loop over
    columns, using the structure of the Cholesky factor of an identity plus low-rank matrix:

        A + W S W^T = L (I + P S P^T) L^T,  P = L^-1 W (one triangular solve),  S = +-I,
        chol(I + P S P^T) = M = diag(d) + tril(P B^T, -1),

    where, with T_j = S^-1 + sum_{i<j} p_i p_i^T (a cumulative sum of k x k outer products; the Schur
    complement recursion of each column is Sherman-Morrison on T), d_j^2 = 1 + p_j^T T_j^-1 p_j and
    b_j = T_j^-1 p_j / d_j. Then L' = L M = L diag(d) + L tril(P B^T, -1), the second term evaluated by
    column blocks of ``block`` columns: a suffix sum of L[:, J] P_J over later blocks J (matrix products) plus
    one small triangular product inside each block. Cost O(n^2 (k + block)), no (n, n) solve or inverse.
    Raises InvalidParameterError when the downdated matrix is not positive definite.
    """
    out = np.array(factor, dtype=np.float64, copy=True)
    n = out.shape[0]
    w = np.asarray(vectors, dtype=np.float64).reshape(n, -1)
    sgn = np.asarray(signs, dtype=np.float64).reshape(-1)
    if sgn.shape[0] != w.shape[1] or not np.all(np.abs(sgn) == 1.0):
        raise InvalidParameterError(f"signs must hold +1 or -1 for each of the {w.shape[1]} vectors")
    rows = np.flatnonzero(np.any(w != 0.0, axis=1))
    if rows.size == 0:
        return out
    start = int(rows[0])
    sub = out[start:, start:]  # view: the only part that changes
    m = sub.shape[0]
    starts = list(range(0, m, block))
    for group in (1.0, -1.0):
        cols = np.flatnonzero(sgn == group)
        if cols.size == 0:
            continue
        k = cols.size
        p = scipy.linalg.solve_triangular(sub, w[start:, cols], lower=True, check_finite=False)  # (m, k)
        t = np.empty((m, k, k))
        t[0] = 0.0
        np.cumsum(p[:-1, :, None] * p[:-1, None, :], axis=0, out=t[1:])
        t += group * np.eye(k)
        tp = np.linalg.solve(t, p[:, :, None])[:, :, 0]  # T_j^-1 p_j, (m, k)
        d2 = 1.0 + np.einsum("ma,ma->m", p, tp)
        if not np.all(d2 > 0.0):
            bad = int(np.flatnonzero(~(d2 > 0.0))[0]) + start
            raise InvalidParameterError(
                "Cholesky downdate failed: the modified matrix is not positive definite "
                f"(pivot {bad}); reduce the downdate or refactorise"
            )
        d = np.sqrt(d2)
        b = tp / d[:, None]
        suffix = np.zeros((len(starts) + 1, m, k))  # suffix[i] = sum over blocks J >= i of L[:, J] P_J
        for i in range(len(starts) - 1, -1, -1):
            a, e = starts[i], min(starts[i] + block, m)
            suffix[i] = suffix[i + 1]
            suffix[i, a:] += sub[a:, a:e] @ p[a:e]
        new = sub * d[None, :]
        for i, a in enumerate(starts):
            e = min(a + block, m)
            inner = np.tril(p[a:e] @ b[a:e].T, -1)
            new[a:, a:e] += sub[a:, a:e] @ inner + suffix[i + 1, a:] @ b[a:e].T
        sub[:] = new
    return out
