"""numba kernels of the whole-arm collision rows (:mod:`sctqp.control.constraints.arm_collision`).

Per-pair state lives in packed arrays, so that each kernel takes few arguments (numba's dispatch costs per
argument, and the tick calls these at 1 kHz):

- ``joints`` (n_pairs, 2, nv) float: [k, CHECKED_Q] the joints q (rad) at pair k's last distance (NaN:
  never measured); [k, REACH] a bound (m) on the distance of the pair's link shape from each joint's axis in
  any posture, 0 for the joints that do not move it (so REACH > 0 is the pair's Jacobian support);
- ``pairs`` (n_pairs, PAIR_SIZE) float: the last measured distance (m), the distance at the last check, and
  the obstacle box (centre (3,) m, rotation (3, 3) row-major, half extents (3,) m);
- ``flags`` (n_pairs, 3) int8: ACTIVE (the pair is checked at all), NEEDED (measured this tick), COMPUTED
  (what pinocchio's activeCollisionPairs holds);
- ``order`` (3, n_pairs) int: CHANGED, DUE and SELECTED pair indices of this tick;
- ``parameters`` (3,) float: gain (1/s), security distance (m), influence distance (m).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sctqp.control.constraints.block import PAD_UPPER

CHECKED_Q, REACH = 0, 1  # joints[k, ...]
DISTANCE, CHECKED_DISTANCE, BOX_CENTER, BOX_ROTATION, BOX_HALF = 0, 1, 2, 5, 14  # pairs[k, ...]
PAIR_SIZE = 17
ACTIVE, NEEDED, COMPUTED = 0, 1, 2  # flags[k, ...]
CHANGED, DUE, SELECTED = 0, 1, 2  # order[...]
GAIN, SECURITY, INFLUENCE = 0, 1, 2  # parameters[...]


@numba.njit(cache=True)
def due_pairs(q: np.ndarray, joints: np.ndarray, pairs: np.ndarray, flags: np.ndarray, order: np.ndarray,
              parameters: np.ndarray) -> tuple[int, int]:  # fmt: skip
    """Which pairs need coal's distance this tick: those that may be within the influence distance now.

    A pair last measured at distance D with the joints at q_c is at least D - sum_i |q_i - q_c,i| reach_i
    away now (a joint's rotation moves a point of the link by at most the angle times its distance from the
    axis), so it is skipped while that bound stays at or above the influence distance. Sets NEEDED; the pairs
    whose need changed go to order[CHANGED] (COMPUTED follows), the needed ones to order[DUE]. Returns
    (n_changed, n_due).
    """
    influence = parameters[INFLUENCE]
    n_changed = 0
    n_due = 0
    for k in range(flags.shape[0]):
        need = False
        if flags[k, ACTIVE]:
            moved = 0.0
            for i in range(q.shape[0]):
                reach = joints[k, REACH, i]
                if reach != 0.0:
                    moved += abs(q[i] - joints[k, CHECKED_Q, i]) * reach
            need = not (pairs[k, CHECKED_DISTANCE] - moved >= influence)  # NaN (never measured): needed
        flags[k, NEEDED] = need
        if need != (flags[k, COMPUTED] != 0):
            flags[k, COMPUTED] = need
            order[CHANGED, n_changed] = k
            n_changed += 1
        if need:
            order[DUE, n_due] = k
            n_due += 1
    return n_changed, n_due


@numba.njit(cache=True)
def record_and_select(q: np.ndarray, n_due: int, joints: np.ndarray, pairs: np.ndarray, order: np.ndarray,
                      parameters: np.ndarray, n_rows: int) -> int:  # fmt: skip
    """Remember, for each pair measured this tick (order[DUE, :n_due]), its distance and q (nv,) rad; put in
    order[SELECTED, :n_rows] the measured pairs within the influence distance, closest first (a NaN distance
    counts as contact: first). Returns how many were selected."""
    influence = parameters[INFLUENCE]
    count = 0
    for m in range(n_due):
        k = order[DUE, m]
        d = pairs[k, DISTANCE]
        pairs[k, CHECKED_DISTANCE] = d
        for i in range(q.shape[0]):
            joints[k, CHECKED_Q, i] = q[i]
        if d != d:
            d = -math.inf
        if not d < influence:
            continue
        position = count  # insertion into the sorted prefix
        while position > 0:
            other = pairs[order[SELECTED, position - 1], DISTANCE]
            if other != other:
                other = -math.inf
            if other <= d:
                break
            position -= 1
        if position >= n_rows:
            continue
        for i in range(min(count, n_rows - 1), position, -1):
            order[SELECTED, i] = order[SELECTED, i - 1]
        order[SELECTED, position] = k
        if count < n_rows:
            count += 1
    return count


@numba.njit(cache=True)
def _box_normal(pair: np.ndarray, px: float, py: float, pz: float) -> tuple[float, float, float]:
    """The unit normal (world) from the pair's obstacle box to the point p: the direction from the box's
    closest point to p, or, with p on or inside the box, the outward normal of the face of least
    penetration."""
    dx = px - pair[BOX_CENTER]
    dy = py - pair[BOX_CENTER + 1]
    dz = pz - pair[BOX_CENTER + 2]
    rotation = pair[BOX_ROTATION : BOX_ROTATION + 9]  # row-major: world <- box
    local = (rotation[0] * dx + rotation[3] * dy + rotation[6] * dz,
             rotation[1] * dx + rotation[4] * dy + rotation[7] * dz,
             rotation[2] * dx + rotation[5] * dy + rotation[8] * dz)  # fmt: skip
    g0 = local[0] - min(max(local[0], -pair[BOX_HALF]), pair[BOX_HALF])
    g1 = local[1] - min(max(local[1], -pair[BOX_HALF + 1]), pair[BOX_HALF + 1])
    g2 = local[2] - min(max(local[2], -pair[BOX_HALF + 2]), pair[BOX_HALF + 2])
    norm2 = g0 * g0 + g1 * g1 + g2 * g2
    if norm2 > 1e-18:
        scale = 1.0 / math.sqrt(norm2)
        g0, g1, g2 = g0 * scale, g1 * scale, g2 * scale
    else:  # on or inside the box
        d0 = pair[BOX_HALF] - abs(local[0])
        d1 = pair[BOX_HALF + 1] - abs(local[1])
        d2 = pair[BOX_HALF + 2] - abs(local[2])
        g0 = g1 = g2 = 0.0
        if d0 <= d1 and d0 <= d2:
            g0 = 1.0 if local[0] >= 0.0 else -1.0
        elif d1 <= d2:
            g1 = 1.0 if local[1] >= 0.0 else -1.0
        else:
            g2 = 1.0 if local[2] >= 0.0 else -1.0
    return (rotation[0] * g0 + rotation[1] * g1 + rotation[2] * g2,
            rotation[3] * g0 + rotation[4] * g1 + rotation[5] * g2,
            rotation[6] * g0 + rotation[7] * g1 + rotation[8] * g2)  # fmt: skip


@numba.njit(cache=True)
def damper_rows(jacobian: np.ndarray, joints: np.ndarray, pairs: np.ndarray, order: np.ndarray, count: int,
                witnesses: np.ndarray, parameters: np.ndarray, rows: np.ndarray, upper: np.ndarray,
                slack: np.ndarray) -> None:  # fmt: skip
    """The damper rows of the ``count`` selected pairs; the other rows padded.

    For pair k with witness point p = witnesses[r] (3,) m on the link (coal's), n is the unit normal from the
    obstacle box to p: the direction from the box's closest point to p, or, with p on or inside the box, the
    outward normal of the face of least penetration. Row r = -n . J_p, J_p the Jacobian of p from pinocchio's
    joint Jacobians ``jacobian`` (6, nv) in the world frame (linear part at the world origin): J_p[:, i] =
    J_v[:, i] + J_w[:, i] x p on the columns of the link's support; bound gain (d - security) beyond the
    security distance, 0 within it, gain d in contact (softened by the shared slack).
    """
    gain, security = parameters[GAIN], parameters[SECURITY]
    for r in range(rows.shape[0]):
        if r >= count:
            if upper[r] != PAD_UPPER:
                rows[r, :] = 0.0
                upper[r] = PAD_UPPER
                slack[r] = 0.0
            continue
        k = order[SELECTED, r]
        px, py, pz = witnesses[r, 0], witnesses[r, 1], witnesses[r, 2]
        nx, ny, nz = _box_normal(pairs[k], px, py, pz)
        for i in range(rows.shape[1]):
            if joints[k, REACH, i] != 0.0:
                vx = jacobian[0, i] + jacobian[4, i] * pz - jacobian[5, i] * py
                vy = jacobian[1, i] + jacobian[5, i] * px - jacobian[3, i] * pz
                vz = jacobian[2, i] + jacobian[3, i] * py - jacobian[4, i] * px
                rows[r, i] = -(nx * vx + ny * vy + nz * vz)
            else:
                rows[r, i] = 0.0
        distance = pairs[k, DISTANCE]
        if not math.isfinite(distance):
            upper[r] = 0.0
        elif distance >= security:
            upper[r] = gain * (distance - security)
        elif distance >= 0.0:
            upper[r] = 0.0
        else:
            upper[r] = gain * distance
        slack[r] = -1.0 if distance < 0.0 else 0.0
