"""Numba kernels of the cylinder rows (the math: :mod:`sctqp.control.constraints.cylinder_rows`): the section
rows and the tick's blocks (section, caps, both in one call).

They read the locate buffer and the section table by their named slots and columns
(:mod:`sctqp.cylinder.section_query`); their parameters live in float vectors (``P_*``: section rows, ``C_*``:
cap rows) written once by the row blocks. The layouts and the shared row kernels (recovery velocity, floors,
projection) are in :mod:`~sctqp.control.constraints._row_common`, the tangent slope in
:mod:`~sctqp.control.constraints._slope_kernels`, the cap rows in
:mod:`~sctqp.control.constraints._cap_kernels`; all are re-exported here.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sctqp.control.constraints._cap_kernels import (
    cap_rows_finished_into,
    cap_rows_into,
)
from sctqp.control.constraints._row_common import (
    C_END_ON,
    C_END_PHASE,
    C_END_PLANE,
    C_GAIN,
    C_MARGIN,
    C_RECOVERY,
    C_START_ON,
    C_START_PHASE,
    C_START_PLANE,
    CAP_PARAMS_SIZE,
    MODE_BARRIER,
    MODE_POLYTOPE,
    P_CHI,
    P_COS_HALF,
    P_END_TOLERANCE,
    P_GAIN,
    P_MAX_JUMP,
    P_MODE,
    P_N_SIDES,
    P_NORMALS,
    P_RECOVERY,
    P_REUSE_SQ,
    P_SLOPE,
    P_TANGENT_STEP,
    P_UNIFORM_STEP,
    P_WALL_SCALE,
    P_WINDOW,
    RECOVERING_DEPTH,
    S_CACHED,
    S_PROBE,
    S_SLOPE,
    S_WHERE,
    SLOPE_ANALYTIC,
    SLOPE_DIFFERENCE,
    STATE_SIZE,
    _pad_row,
    _set_row,
    finish_rows,
    project_rows_into,
    recovery_velocity,
)
from sctqp.control.constraints._slope_kernels import (
    tangent_slope_into,
    whitened_query_offset,
)
from sctqp.cylinder.section_query import (
    LEVEL,
    LOCAL,
    TANGENT,
    WORLD_WHITENING_1,
    WORLD_WHITENING_2,
)

# the parameter layouts and the slope and cap kernels live in their own modules; re-exported here
__all__ = [
    "CAP_PARAMS_SIZE",
    "C_END_ON",
    "C_END_PHASE",
    "C_END_PLANE",
    "C_GAIN",
    "C_MARGIN",
    "C_RECOVERY",
    "C_START_ON",
    "C_START_PHASE",
    "C_START_PLANE",
    "MODE_BARRIER",
    "MODE_POLYTOPE",
    "P_CHI",
    "P_COS_HALF",
    "P_END_TOLERANCE",
    "P_GAIN",
    "P_MAX_JUMP",
    "P_MODE",
    "P_NORMALS",
    "P_N_SIDES",
    "P_RECOVERY",
    "P_REUSE_SQ",
    "P_SLOPE",
    "P_TANGENT_STEP",
    "P_UNIFORM_STEP",
    "P_WALL_SCALE",
    "P_WINDOW",
    "RECOVERING_DEPTH",
    "SLOPE_ANALYTIC",
    "SLOPE_DIFFERENCE",
    "STATE_SIZE",
    "S_CACHED",
    "S_PROBE",
    "S_SLOPE",
    "S_WHERE",
    "cap_block_into",
    "cap_rows_finished_into",
    "cap_rows_into",
    "cylinder_block_into",
    "finish_rows",
    "project_rows_into",
    "recovery_velocity",
    "section_block_into",
    "section_depth",
    "section_rows_finished_into",
    "section_rows_into",
    "tangent_slope_into",
    "whitened_query_offset",
]


@numba.njit(cache=True)
def section_depth(query: np.ndarray) -> float:
    """Depth (m, >= 0) of the located point beyond its section's ellipse along the ray from the centre."""
    level = query[LEVEL]
    if not level > 1.0:
        return 0.0
    return math.hypot(query[LOCAL], query[LOCAL + 1]) * (1.0 - 1.0 / level)


@numba.njit(cache=True)
def section_rows_into(
    table: np.ndarray,
    query: np.ndarray,
    px: float,
    py: float,
    pz: float,
    params: np.ndarray,
    state: np.ndarray,
    directions: np.ndarray,
    upper: np.ndarray,
) -> tuple[float, float, float, float]:
    """Fill directions (n_rows, 3) and the raw distance rates upper (n_rows,) of the section rows for p on
    the cylinder with section table `table` and locate buffer `query` (params / state as laid out above);
    return the unit inward direction of steepest level decrease (zero at the centre) and the depth (m, >= 0)
    of p beyond the rows' wall (the n-gon's worst face, or the barrier's linearised distance; wall_margin
    included). `finish_rows` then applies the floors and the section velocity."""
    gain = params[P_GAIN]
    chi = params[P_CHI]
    r1, r2 = WORLD_WHITENING_1, WORLD_WHITENING_2
    r1x, r1y, r1z = query[r1], query[r1 + 1], query[r1 + 2]
    r2x, r2y, r2z = query[r2], query[r2 + 1], query[r2 + 2]
    tx, ty, tz = query[TANGENT], query[TANGENT + 1], query[TANGENT + 2]
    z1, z2 = whitened_query_offset(query)
    ok, s1, s2 = tangent_slope_into(table, query, px, py, pz, params, state)
    deepest = 0.0
    if params[P_MODE] == MODE_POLYTOPE:
        # row k: direction a_k (L + dz/dt t^T) / |a_k L|, distance (chi cos(pi/n) - a_k . z) / |a_k L|
        n_sides = int(params[P_N_SIDES])
        g0 = r1x * r1x + r1y * r1y + r1z * r1z
        g1 = r1x * r2x + r1y * r2y + r1z * r2z
        g2 = r2x * r2x + r2y * r2y + r2z * r2z
        if ok:  # the section moves with p along the tangent: row k gains a_k . dz/dt / |a_k L| along t
            l1x, l1y, l1z = r1x + s1 * tx, r1y + s1 * ty, r1z + s1 * tz
            l2x, l2y, l2z = r2x + s2 * tx, r2y + s2 * ty, r2z + s2 * tz
        else:
            l1x, l1y, l1z, l2x, l2y, l2z = r1x, r1y, r1z, r2x, r2y, r2z
        wall = chi * params[P_WALL_SCALE] * params[P_COS_HALF]
        for k in range(n_sides):
            # (the distance of face k is gain-free: (wall - a_k . z) / |a_k L|; deepest tracks the worst)
            c = params[P_NORMALS + 2 * k]
            s = params[P_NORMALS + 2 * k + 1]
            inv_norm = 1.0 / math.sqrt(c * c * g0 + 2.0 * c * s * g1 + s * s * g2)
            ex = (c * l1x + s * l2x) * inv_norm
            ey = (c * l1y + s * l2y) * inv_norm
            ez = (c * l1z + s * l2z) * inv_norm
            distance = (wall - (c * z1 + s * z2)) * inv_norm
            if -distance > deepest:
                deepest = -distance
            _set_row(directions, upper, k, ex, ey, ez, gain * distance)
    else:
        # barrier h = chi^2 - |z|^2 (wall pulled in to level 1 - wall_margin), grad h = -2 L^T z (+ slope t)
        wall_scale = params[P_WALL_SCALE]
        h = chi * chi - (z1 * z1 + z2 * z2)
        if wall_scale != 1.0:
            h -= chi * chi * (1.0 - wall_scale * wall_scale)
        gx = -2.0 * (z1 * r1x + z2 * r2x)
        gy = -2.0 * (z1 * r1y + z2 * r2y)
        gz = -2.0 * (z1 * r1z + z2 * r2z)
        if ok:  # d h / d t = -2 z . dz/dt (the section moves with p along the tangent)
            slope = -2.0 * (z1 * s1 + z2 * s2)
            gx += slope * tx
            gy += slope * ty
            gz += slope * tz
        gnorm = math.sqrt(gx * gx + gy * gy + gz * gz)
        if gnorm < 1e-12 or not math.isfinite(gnorm):
            _pad_row(directions, upper, 0)
        else:
            inv = 1.0 / gnorm
            if -h * inv > deepest:
                deepest = -h * inv
            _set_row(directions, upper, 0, -gx * inv, -gy * inv, -gz * inv, gain * h * inv)
    # the inward direction of steepest level decrease: -(L^T z + (z . dz/dt) t), normalised
    ix = z1 * r1x + z2 * r2x
    iy = z1 * r1y + z2 * r2y
    iz = z1 * r1z + z2 * r2z
    if ok:
        slope = z1 * s1 + z2 * s2
        ix += slope * tx
        iy += slope * ty
        iz += slope * tz
    norm = math.sqrt(ix * ix + iy * iy + iz * iz)
    if not (norm > 1e-300 and math.isfinite(norm)):
        return 0.0, 0.0, 0.0, deepest
    return -ix / norm, -iy / norm, -iz / norm, deepest


@numba.njit(cache=True)
def section_rows_finished_into(
    table: np.ndarray,
    query: np.ndarray,
    px: float,
    py: float,
    pz: float,
    section_velocity: np.ndarray,
    has_velocity: bool,
    params: np.ndarray,
    state: np.ndarray,
    directions: np.ndarray,
    upper: np.ndarray,
) -> bool:
    """The section rows alone, floors and section velocity included; returns True when the point is more
    than RECOVERING_DEPTH outside the section ellipse."""
    ix, iy, iz, deepest = section_rows_into(table, query, px, py, pz, params, state, directions, upper)
    v_rec = params[P_RECOVERY]
    wx, wy, wz = recovery_velocity(min(v_rec, params[P_GAIN] * deepest), ix, iy, iz, 0.0, 0.0, 0.0, v_rec)
    finish_rows(directions, upper, wx, wy, wz, section_velocity, has_velocity)
    return section_depth(query) > RECOVERING_DEPTH


@numba.njit(cache=True)
def section_block_into(
    table: np.ndarray,
    query: np.ndarray,
    position: np.ndarray,
    jacobian: np.ndarray,
    workspace: np.ndarray,
    directions: np.ndarray,
    upper: np.ndarray,
    rows: np.ndarray,
) -> bool:
    """The tick's section block in one call (few arguments: the dispatch is paid every tick):
    `section_rows_finished_into` at p = position (3,), then the rows on v; returns True when recovering.
    workspace: [params (n_params,) | state (STATE_SIZE,) | section velocity (3,)]."""
    n_params = workspace.shape[0] - STATE_SIZE - 3
    params = workspace[:n_params]
    state = workspace[n_params : n_params + STATE_SIZE]
    velocity = workspace[n_params + STATE_SIZE :]
    px, py, pz = position[0], position[1], position[2]
    outside = section_rows_finished_into(
        table, query, px, py, pz, velocity, True, params, state, directions, upper
    )
    project_rows_into(directions, jacobian, rows)
    return outside


@numba.njit(cache=True)
def cap_block_into(
    query: np.ndarray,
    position: np.ndarray,
    jacobian: np.ndarray,
    workspace: np.ndarray,
    directions: np.ndarray,
    upper: np.ndarray,
    rows: np.ndarray,
) -> tuple[int, bool]:
    """The tick's cap block in one call: `cap_rows_finished_into` at p = position (3,), then the rows on v;
    returns (active cap rows, beyond a cap). workspace: [params (CAP_PARAMS_SIZE,) | section velocity
    (3,)]."""
    params = workspace[:CAP_PARAMS_SIZE]
    velocity = workspace[CAP_PARAMS_SIZE:]
    px, py, pz = position[0], position[1], position[2]
    active_rows, outside = cap_rows_finished_into(
        query, px, py, pz, velocity, True, params, directions, upper
    )
    project_rows_into(directions, jacobian, rows)
    return active_rows, outside


@numba.njit(cache=True)
def cylinder_block_into(
    table: np.ndarray,
    query: np.ndarray,
    position: np.ndarray,
    jacobian: np.ndarray,
    rows_workspace: np.ndarray,
    caps_workspace: np.ndarray,
    directions: np.ndarray,
    upper: np.ndarray,
    rows: np.ndarray,
) -> bool:
    """Section rows then cap rows, and all of them on v, in one call (directions (n, 3), upper (n,), rows
    (n, nv)), with one recovery velocity for both: outside the section and beyond a cap at once, the return
    is still at most recovery_speed. Returns True when recovering (more than RECOVERING_DEPTH outside the
    ellipse or beyond a cap)."""
    n_params = rows_workspace.shape[0] - STATE_SIZE - 3
    params = rows_workspace[:n_params]
    state = rows_workspace[n_params : n_params + STATE_SIZE]
    velocity = rows_workspace[n_params + STATE_SIZE :]
    n_section = int(params[P_N_SIDES]) if params[P_MODE] == MODE_POLYTOPE else 1
    px, py, pz = position[0], position[1], position[2]
    ix, iy, iz, deepest = section_rows_into(
        table, query, px, py, pz, params, state, directions[:n_section], upper[:n_section]
    )
    _, cap_depth, cx, cy, cz = cap_rows_into(
        query, px, py, pz, caps_workspace[:CAP_PARAMS_SIZE], directions[n_section:], upper[n_section:]
    )
    v_rec = params[P_RECOVERY]
    wx, wy, wz = recovery_velocity(min(v_rec, params[P_GAIN] * deepest), ix, iy, iz, cx, cy, cz, v_rec)
    finish_rows(directions, upper, wx, wy, wz, velocity, True)
    project_rows_into(directions, jacobian, rows)
    return section_depth(query) > RECOVERING_DEPTH or cap_depth > RECOVERING_DEPTH
