"""Numba kernels of the section's slope along the tangent, dz/dt (the math:
:mod:`sctqp.control.constraints.cylinder_rows`): analytic (implicit differentiation on the located segment)
or a forward difference over one extra location, reused within the reuse distance.

Parameter and state slots: :mod:`sctqp.control.constraints._row_common`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sctqp.control.constraints._row_common import (
    P_CHI,
    P_END_TOLERANCE,
    P_MAX_JUMP,
    P_REUSE_SQ,
    P_SLOPE,
    P_TANGENT_STEP,
    P_UNIFORM_STEP,
    P_WINDOW,
    S_CACHED,
    S_PROBE,
    S_SLOPE,
    S_WHERE,
    SLOPE_ANALYTIC,
)
from sctqp.cylinder import locate_into
from sctqp.cylinder.section_query import (
    CENTER,
    INDEX,
    LOCAL,
    LOCATE_SIZE,
    PHASE,
    REGION,
    REGION_INSIDE_SPAN,
    T_CENTER,
    T_PHASE,
    T_TANGENT,
    T_WORLD_WHITENING_1,
    T_WORLD_WHITENING_2,
    TANGENT,
    WEIGHT,
    WHITENING_11,
    WHITENING_12,
    WHITENING_22,
    WORLD_WHITENING_1,
    WORLD_WHITENING_2,
)


@numba.njit(cache=True)
def whitened_query_offset(query: np.ndarray) -> tuple[float, float]:
    """z = W y (2,) of a locate buffer: the located point's whitened offset from its section centre."""
    y1, y2 = query[LOCAL], query[LOCAL + 1]
    return query[WHITENING_11] * y1 + query[WHITENING_12] * y2, query[WHITENING_22] * y2


@numba.njit(cache=True)
def _analytic_slope(
    table: np.ndarray, query: np.ndarray, px: float, py: float, pz: float, step: float, max_jump: float
) -> tuple[bool, float, float]:
    """Implicit-differentiation dz/dt on the located segment (module docstring): (ok, dz1/dt, dz2/dt)."""
    m = table.shape[0]
    i = int(query[INDEX])
    u = query[WEIGHT]
    if u >= 1.0 - 1e-9 and i + 2 < m:
        i, u = i + 1, 0.0  # on section i + 1 itself: the slope ahead (motion along +t) is segment i + 1's
    if i < 0 or i + 1 >= m:
        return False, 0.0, 0.0
    a = table[i]
    b = table[i + 1]
    v = 1.0 - u
    c, t = T_CENTER, T_TANGENT
    ox, oy, oz = px - query[CENTER], py - query[CENTER + 1], pz - query[CENTER + 2]  # p - m
    tx, ty, tz = query[TANGENT], query[TANGENT + 1], query[TANGENT + 2]
    gx, gy, gz = b[c] - a[c], b[c + 1] - a[c + 1], b[c + 2] - a[c + 2]  # dm / du
    hx, hy, hz = b[t] - a[t], b[t + 1] - a[t + 1], b[t + 2] - a[t + 2]  # dt~ / du
    wx, wy, wz = v * a[t] + u * b[t], v * a[t + 1] + u * b[t + 1], v * a[t + 2] + u * b[t + 2]  # t~(u)
    t_norm = math.sqrt(wx * wx + wy * wy + wz * wz)
    denominator = t_norm * (gx * tx + gy * ty + gz * tz) - (ox * hx + oy * hy + oz * hz)
    if not denominator > 0.0:  # f does not decrease through the section: a fold, or degenerate
        return False, 0.0, 0.0
    du_dt = t_norm / denominator
    if abs(du_dt * (b[T_PHASE] - a[T_PHASE])) * step > max_jump:
        return False, 0.0, 0.0  # the phase would jump: sections wider than the bend radius (a fold)
    l1, l2 = T_WORLD_WHITENING_1, T_WORLD_WHITENING_2
    r1, r2 = WORLD_WHITENING_1, WORLD_WHITENING_2
    dz1 = (b[l1] - a[l1]) * ox + (b[l1 + 1] - a[l1 + 1]) * oy + (b[l1 + 2] - a[l1 + 2]) * oz
    dz1 -= query[r1] * gx + query[r1 + 1] * gy + query[r1 + 2] * gz
    dz2 = (b[l2] - a[l2]) * ox + (b[l2 + 1] - a[l2 + 1]) * oy + (b[l2 + 2] - a[l2 + 2]) * oz
    dz2 -= query[r2] * gx + query[r2 + 1] * gy + query[r2 + 2] * gz
    d0 = dz1 * du_dt
    d1 = dz2 * du_dt
    if not (math.isfinite(d0) and math.isfinite(d1)):
        return False, 0.0, 0.0
    return True, d0, d1


@numba.njit(cache=True)
def _difference_slope(
    table: np.ndarray,
    query: np.ndarray,
    px: float,
    py: float,
    pz: float,
    params: np.ndarray,
    probe: np.ndarray,
) -> tuple[bool, float, float]:
    """Forward difference of z over one extra location at p + tangent_step t: (ok, dz1/dt, dz2/dt)."""
    step = params[P_TANGENT_STEP]
    locate_into(
        table,
        px + step * query[TANGENT],
        py + step * query[TANGENT + 1],
        pz + step * query[TANGENT + 2],
        query[PHASE],
        int(params[P_WINDOW]),
        params[P_UNIFORM_STEP],
        params[P_END_TOLERANCE],
        params[P_CHI],
        probe,
    )
    if probe[REGION] != REGION_INSIDE_SPAN or abs(probe[PHASE] - query[PHASE]) > params[P_MAX_JUMP]:
        return False, 0.0, 0.0  # the end of the span, or a fold (sections wider than the bend radius)
    a0, a1 = whitened_query_offset(probe)
    b0, b1 = whitened_query_offset(query)
    inv = 1.0 / step
    d0 = (a0 - b0) * inv
    d1 = (a1 - b1) * inv
    if not (math.isfinite(d0) and math.isfinite(d1)):
        return False, 0.0, 0.0
    return True, d0, d1


@numba.njit(cache=True)
def tangent_slope_into(
    table: np.ndarray,
    query: np.ndarray,
    px: float,
    py: float,
    pz: float,
    params: np.ndarray,
    state: np.ndarray,
) -> tuple[bool, float, float]:
    """dz/dt (2,) per metre along the tangent, reused within the reuse distance: (ok, dz1/dt, dz2/dt)."""
    if query[REGION] != REGION_INSIDE_SPAN or not math.isfinite(params[P_TANGENT_STEP]):
        return False, 0.0, 0.0
    reuse_sq = params[P_REUSE_SQ]
    if reuse_sq > 0.0:
        if state[S_CACHED] != 0.0:
            w = S_WHERE
            dx, dy, dz = px - state[w], py - state[w + 1], pz - state[w + 2]
            if dx * dx + dy * dy + dz * dz < reuse_sq:
                return True, state[S_SLOPE], state[S_SLOPE + 1]
        state[S_CACHED] = 0.0
    if params[P_SLOPE] == SLOPE_ANALYTIC:
        ok, d0, d1 = _analytic_slope(table, query, px, py, pz, params[P_TANGENT_STEP], params[P_MAX_JUMP])
    else:
        ok, d0, d1 = _difference_slope(
            table, query, px, py, pz, params, state[S_PROBE : S_PROBE + LOCATE_SIZE]
        )
    if reuse_sq > 0.0 and ok:
        state[S_CACHED] = 1.0
        state[S_WHERE], state[S_WHERE + 1], state[S_WHERE + 2] = px, py, pz
        state[S_SLOPE], state[S_SLOPE + 1] = d0, d1
    return ok, d0, d1
