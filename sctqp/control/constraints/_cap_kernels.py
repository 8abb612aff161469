"""Numba kernels of the cap rows (the end and start planes; the math:
:mod:`sctqp.control.constraints.cylinder_rows`).

Parameter slots (``C_*``): :mod:`sctqp.control.constraints._row_common`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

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
    RECOVERING_DEPTH,
    _pad_row,
    _set_row,
    finish_rows,
    recovery_velocity,
)
from sctqp.cylinder.section_query import (
    PHASE,
    REGION,
    REGION_AFTER_END,
    REGION_BEFORE_START,
)


@numba.njit(cache=True)
def cap_rows_into(
    query: np.ndarray,
    px: float,
    py: float,
    pz: float,
    params: np.ndarray,
    directions: np.ndarray,
    upper: np.ndarray,
) -> tuple[int, float, float, float, float]:
    """Fill directions (n_caps, 3) and the raw rates upper (n_caps,) of the enabled cap rows (end, then
    start); return (active rows, the largest depth beyond a cap plane (m), and the caps' inward recovery
    velocities summed (3,) m/s: min(recovery_speed, gain * depth) along each inward normal)."""
    region = query[REGION]
    phase = query[PHASE]
    k = 0
    active_rows = 0
    deepest = 0.0
    cx, cy, cz = 0.0, 0.0, 0.0
    v_rec = params[C_RECOVERY]
    for on, gate_phase, plane, region_beyond, after in (
        (C_END_ON, C_END_PHASE, C_END_PLANE, REGION_AFTER_END, True),
        (C_START_ON, C_START_PHASE, C_START_PLANE, REGION_BEFORE_START, False),
    ):
        if params[on] == 0.0:
            continue
        gate = phase >= params[gate_phase] if after else phase <= params[gate_phase]
        active = region == region_beyond or gate
        active_rows += int(active)
        depth = _cap_row(px, py, pz, params, plane, active, directions, upper, k)
        if depth > 0.0:
            deepest = max(deepest, depth)
            speed = min(v_rec, params[C_GAIN] * depth)
            cx, cy, cz = (
                cx - speed * directions[k, 0],
                cy - speed * directions[k, 1],
                cz - speed * directions[k, 2],
            )
        k += 1
    return active_rows, deepest, cx, cy, cz


@numba.njit(cache=True)
def _cap_row(
    px: float,
    py: float,
    pz: float,
    params: np.ndarray,
    plane: int,
    active: bool,
    directions: np.ndarray,
    upper: np.ndarray,
    k: int,
) -> float:
    """Row k for the normalised cap plane a . p <= b at params[plane : plane + 4] (raw rate, with the cap
    margin), or padding; returns the depth (m, >= 0) of p beyond the plane itself (0 when inactive)."""
    ax, ay, az, b = params[plane], params[plane + 1], params[plane + 2], params[plane + 3]
    if not active or not math.isfinite(b):
        _pad_row(directions, upper, k)
        return 0.0
    distance = b - ax * px - ay * py - az * pz
    _set_row(directions, upper, k, ax, ay, az, params[C_GAIN] * (distance - params[C_MARGIN]))
    return -distance if distance < 0.0 else 0.0


@numba.njit(cache=True)
def cap_rows_finished_into(
    query: np.ndarray,
    px: float,
    py: float,
    pz: float,
    section_velocity: np.ndarray,
    has_velocity: bool,
    params: np.ndarray,
    directions: np.ndarray,
    upper: np.ndarray,
) -> tuple[int, bool]:
    """The cap rows alone, floors and section velocity included; returns (active rows, recovering: more than
    RECOVERING_DEPTH beyond a cap)."""
    active_rows, deepest, cx, cy, cz = cap_rows_into(query, px, py, pz, params, directions, upper)
    wx, wy, wz = recovery_velocity(0.0, 0.0, 0.0, 0.0, cx, cy, cz, params[C_RECOVERY])
    finish_rows(directions, upper, wx, wy, wz, section_velocity, has_velocity)
    return active_rows, deepest > RECOVERING_DEPTH
