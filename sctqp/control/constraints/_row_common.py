"""Shared parts of the cylinder rows' numba kernels: the parameter and state layouts, one row, padding,
the recovery velocity, the floors and the projection of the rows on v.

Parameters live in float vectors (``P_*``: section rows, ``C_*``: cap rows) written once by the row blocks
(:mod:`sctqp.control.constraints.cylinder_rows`); the kernels that use them are in
:mod:`sctqp.control.constraints._row_kernels` (section rows, the blocks), ``._slope_kernels`` (the section's
slope along the tangent) and ``._cap_kernels`` (cap rows).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sctqp.control.constraints.block import PAD_UPPER
from sctqp.cylinder.section_query import LOCATE_SIZE

# ------------------------------------------------------------------ kernel parameters
# section rows (float64 vector written by CylinderRows; chi and the search settings per cylinder)
P_MODE, P_N_SIDES, P_GAIN, P_RECOVERY, P_CHI, P_WALL_SCALE, P_COS_HALF = 0, 1, 2, 3, 4, 5, 6
P_TANGENT_STEP, P_SLOPE, P_MAX_JUMP, P_REUSE_SQ = 7, 8, 9, 10  # tangent_step NaN: no slope
P_WINDOW, P_UNIFORM_STEP, P_END_TOLERANCE = 11, 12, 13  # the cylinder's search settings (difference slope)
P_NORMALS = 16  # polygon normals a_k = (cos, sin) at P_NORMALS + 2 k
MODE_POLYTOPE, MODE_BARRIER = 0.0, 1.0  # P_MODE codes (RowMode)
SLOPE_ANALYTIC, SLOPE_DIFFERENCE = 0.0, 1.0  # P_SLOPE codes (SlopeMethod)
# slope state: [0] cached (1/0), [1:4] where, [4:6] the slope dz/dt; [8:8 + LOCATE_SIZE] probe scratch
S_CACHED, S_WHERE, S_SLOPE, S_PROBE = 0, 1, 4, 8
STATE_SIZE = S_PROBE + LOCATE_SIZE
# cap rows (float64 vector written by CapRows; the planes and gates per cylinder)
C_GAIN, C_RECOVERY, C_MARGIN, C_END_ON, C_END_PHASE, C_START_ON, C_START_PHASE = 0, 1, 2, 3, 4, 5, 6
C_END_PLANE, C_START_PLANE = 8, 12  # (a (3,), b) of the plane a . p <= b
CAP_PARAMS_SIZE = 16
# the status says RECOVERING beyond this depth (m) outside the ellipse or a cap plane; a point held on the
# wall sits within the linearisation's error of it (micrometres), and that is not recovering
RECOVERING_DEPTH = 1e-4


@numba.njit(cache=True)
def _set_row(
    directions: np.ndarray, upper: np.ndarray, k: int, ex: float, ey: float, ez: float, rate: float
) -> None:
    """Row k: unit direction e and its raw distance rate (m/s; floors and feed-forward: `finish_rows`)."""
    directions[k, 0], directions[k, 1], directions[k, 2] = ex, ey, ez
    upper[k] = rate


@numba.njit(cache=True)
def _pad_row(directions: np.ndarray, upper: np.ndarray, k: int) -> None:
    directions[k, 0] = directions[k, 1] = directions[k, 2] = 0.0
    upper[k] = PAD_UPPER


@numba.njit(cache=True)
def recovery_velocity(
    section_speed: float,
    ix: float,
    iy: float,
    iz: float,
    cx: float,
    cy: float,
    cz: float,
    speed: float,
) -> tuple[float, float, float]:
    """The recovery velocity w (3,) m/s: section_speed along the section's inward unit direction i plus the
    caps' inward velocities c, scaled down to |w| <= speed (recovery_speed)."""
    wx, wy, wz = section_speed * ix + cx, section_speed * iy + cy, section_speed * iz + cz
    norm = math.sqrt(wx * wx + wy * wy + wz * wz)
    if not math.isfinite(norm):
        return 0.0, 0.0, 0.0
    if norm > speed:
        scale = speed / norm
        return wx * scale, wy * scale, wz * scale
    return wx, wy, wz


@numba.njit(cache=True)
def finish_rows(
    directions: np.ndarray,
    upper: np.ndarray,
    wx: float,
    wy: float,
    wz: float,
    section_velocity: np.ndarray,
    has_velocity: bool,
) -> None:
    """Floor the raw rates of the active rows at G_k . w and add the section's velocity: r_k = max(rate_k,
    G_k . w) + G_k . c_dot. w is the recovery velocity (zero inside the rows' wall): pdot = w meets every
    row, so the return is never faster than |w| <= recovery_speed whatever the number of violated rows, and
    a point inside the section rows but in a cap's margin band is held, never pushed."""
    for k in range(upper.shape[0]):
        if upper[k] >= PAD_UPPER:
            continue
        ex, ey, ez = directions[k, 0], directions[k, 1], directions[k, 2]
        floor = ex * wx + ey * wy + ez * wz
        r = upper[k] if upper[k] > floor else floor
        if has_velocity:
            r += ex * section_velocity[0] + ey * section_velocity[1] + ez * section_velocity[2]
        upper[k] = r


@numba.njit(cache=True)
def project_rows_into(directions: np.ndarray, jacobian: np.ndarray, rows: np.ndarray) -> None:
    """rows (n, nv) = directions (n, 3) J_p, with J_p = jacobian[:3] (6, nv): the rows on v."""
    nv = rows.shape[1]
    for r in range(directions.shape[0]):
        gx, gy, gz = directions[r, 0], directions[r, 1], directions[r, 2]
        for a in range(nv):
            rows[r, a] = gx * jacobian[0, a] + gy * jacobian[1, a] + gz * jacobian[2, a]
