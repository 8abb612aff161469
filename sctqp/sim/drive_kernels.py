"""The compiled drive of :class:`~sctqp.sim.scene.MujocoArm`: the velocity command clipped to the actuators'
range and cut at the joint range, written to MuJoCo's ctrl (servo target rate and damper feed-forward).

The inputs are packed (numba's dispatch costs ~0.25 us per argument): a (7, nv) float table whose rows are
named below and a (3, nv) int table (where the target position is read, the servo and the damper ctrl index,
-1: no such actuator).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "COMMAND",
    "COMMAND_MAX",
    "COMMAND_MIN",
    "EFFECTIVE",
    "FEEDFORWARD",
    "RANGE_MAX",
    "RANGE_MIN",
    "as_slice",
    "drive_kernel",
    "limit_kernel",
]

#: Rows of MujocoArm's drive table: command range (rad/s), target range (rad), damper feed-forward gain, the
#: command (rad/s) and the effective (cut) command (rad/s).
COMMAND_MIN, COMMAND_MAX, RANGE_MIN, RANGE_MAX, FEEDFORWARD, COMMAND, EFFECTIVE = range(7)


@numba.njit(cache=True)
def _minimum(a: float, b: float) -> float:
    """np.minimum of two floats (NaN propagates)."""
    return a if (a <= b or a != a) else b


@numba.njit(cache=True)
def _maximum(a: float, b: float) -> float:
    """np.maximum of two floats (NaN propagates)."""
    return a if (a >= b or a != a) else b


@numba.njit(cache=True)
def limit_kernel(
    rate: float, table: np.ndarray, indices: np.ndarray, position_source: np.ndarray, ctrl: np.ndarray
) -> None:
    """table[EFFECTIVE] = table[COMMAND] cut so that the target moving at it for 1 / rate s stays within
    [range_min, range_max]; written to ctrl at the servo indices, times the feed-forward at the damper ones.

    table: (7, nv) float rows (see ``MujocoArm._map_actuators``); indices: (3, nv) int rows position index
    into position_source, servo ctrl index, damper ctrl index (-1: no such actuator).
    """
    for j in range(table.shape[1]):
        position = position_source[indices[0, j]]
        low = _minimum((table[RANGE_MIN, j] - position) * rate, 0.0)
        high = _maximum((table[RANGE_MAX, j] - position) * rate, 0.0)
        value = _minimum(_maximum(table[COMMAND, j], low), high)
        table[EFFECTIVE, j] = value
        if indices[1, j] >= 0:
            ctrl[indices[1, j]] = value
        if indices[2, j] >= 0:
            ctrl[indices[2, j]] = value * table[FEEDFORWARD, j]


@numba.njit(cache=True)
def drive_kernel(
    v: np.ndarray,
    rate: float,
    table: np.ndarray,
    indices: np.ndarray,
    position_source: np.ndarray,
    ctrl: np.ndarray,
) -> None:
    """table[COMMAND] = v (nv,) clipped to [command_min, command_max], or zero when v . v is not finite (NaN
    or inf anywhere, or an absurd magnitude), then `limit_kernel`."""
    square = 0.0
    for j in range(v.shape[0]):
        square += v[j] * v[j]
    finite = math.isfinite(square)
    for j in range(v.shape[0]):
        clipped = _maximum(_minimum(v[j], table[COMMAND_MAX, j]), table[COMMAND_MIN, j])
        table[COMMAND, j] = clipped if finite else 0.0
    limit_kernel(rate, table, indices, position_source, ctrl)


def as_slice(indices: np.ndarray) -> slice | np.ndarray:
    """A slice when the indices are consecutive (cheaper to assign through), else the index array."""
    if len(indices) and np.all(np.diff(indices) == 1):
        return slice(int(indices[0]), int(indices[-1]) + 1)
    return indices
