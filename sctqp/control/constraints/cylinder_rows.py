"""Generalized-cylinder constraint rows on the end-effector velocity.

Every row is written in velocity units (m/s) on the end-effector linear velocity pdot = J_p v:

    G_k . pdot - slack <= r_k,   G_k unit (3,), slack >= 0 (m/s, shared by all cylinder rows)

Polytope mode (inscribed n-gon of the section ellipse, conservative; the same rows as
``GeneralizedCylinder.polytope_rows``, normalised), with A_k unit rows of A p <= b:

    r_k = max(gain * (b_k - A_k p), -recovery_speed) + A_k . c_dot

Barrier mode (vector-field inequality, Marinho et al. 2019) on h = chi^2 - y^T S^-1 y >= 0:

    grad_h . (pdot - c_dot) >= -gain * h   ->   G = -grad_h / |grad_h|,
    r = max(gain * h / |grad_h|, -recovery_speed) + G . c_dot

``gain`` (1/s) is the rate at which the end effector may close its distance to the wall: with gain = 1/dt this
is the discrete "p + J_p v dt stays inside" condition; smaller gains slow down before the wall.
``c_dot`` (3,) m/s is the velocity of the section (moving or deforming cylinder); zero by default.
Outside the cylinder (b_k - A_k p < 0) the row asks for motion back inside at ``recovery_speed`` (m/s)
at most, so recovery speed is bounded; the slack keeps the QP feasible when the joint limits (which stay hard)
prevent even that, at a cost (see ``ControllerConfig``). Cap rows (same form): the end cap
t(1) . p <= t(1) . m(1) - cap_margin once the phase is past ``end_cap_phase``, or the section is within
``cap_distance`` m of the end along the directrix, or the point is after the end; the start cap
-t(0) . p <= -t(0) . m(0) - cap_margin likewise before ``start_cap_phase`` or within ``cap_distance`` of the
start (``cap_margin`` m keeps the end effector, including tracking overshoot, inside the span). The distance
gate matters where the directrix barely moves over its last phases (demonstrations that come to rest): an end
effector resting at the cap then sits well inside the gate, so the cap row cannot switch on and off between
ticks (which made the wrist chatter).

Moving sections. The section of p changes as p moves along the tangent, and in a curved or narrowing cylinder
that changes the level too; with ``tangent_step`` set, the rows get their tangential slope, so they bound the
level as a function of p (first order) rather than with the section held fixed. Without it, motion along the
tangent is unconstrained by the section rows and the level can creep past 1 where the cylinder curves or
narrows (measured: up to 1.3 in a 20 s run on a learned cylinder with a user pushing outward and forward).

The slope (``slope="analytic"``, default) is d z / d t, the change of the whitened section coordinates
z = L(s) (p - m(s)), L = W B^T, per metre of motion along the tangent, by implicit differentiation of the
section condition f(p, s) = (p - m(s)) . t~(s) = 0 on the located segment [i, i + 1] with L, m and the
unnormalised tangent t~ linear in the interpolation weight u (differences of consecutive rows of the
cylinder's ``section_table``: centres, tangents and L = W B^T):

    du/dt = |t~| / (|t~| (dm . t) - (p - m) . dt~),   dz/dt = (dL (p - m) - L dm) du/dt

(dm, dt~, dL: differences of section i + 1 and i). ``slope="difference"`` instead locates p + tangent_step t
(one extra cylinder location, about 1 us a tick) and takes the forward difference; both agree to first order
in the segment length (tested). The slope is discarded where the section does not move smoothly with p: where
du/dt <= 0 or the phase would move faster than ``max_phase_jump`` per ``tangent_step`` (0.01 per 0.2 mm: the
sections are wider than the directrix's bend radius, the cylinder folds onto itself and the level is not a
smooth function of p, so no linearisation is reliable), and outside the span. The slope may be reused while p
stays within ``slope_reuse_distance`` (m) of where it was computed (default 0: every tick; 0.5 mm let the
level reach 1.028 in a fold of a learned cylinder, where the slope changes quickly).

``wall_margin`` (level units, default 0) pulls the wall in to level 1 - wall_margin, a buffer for tracking
errors of the real (or simulated) arm.

Inactive rows are padded (G = 0, r = PAD_UPPER) so the row count is fixed at construction.

The rows are computed by the numba kernel ``rows_into`` from the flat location buffer of
``GeneralizedCylinder.locate_into`` (``compute`` packs a SectionQuery into one); parameters live in a float
vector (``P_*`` indices) so that the tick's call passes few arguments.
"""

from __future__ import annotations

import enum
import math
from typing import Any

import numba
import numpy as np

from sctqp.cylinder.generalized_cylinder import (
    LOCATE_SIZE,
    OUT_INDEX,
    OUT_PHASE,
    OUT_REGION,
    OUT_WEIGHT,
    locate_into,
    query_to_buffer,
)
from sctqp.errors import InvalidParameterError

PAD_UPPER = 1.0e20  # upper bound of an inactive row (never binding)
SLOPE_METHODS = ("analytic", "difference")  # how the rows' tangential slope is obtained


# ------------------------------------------------------------------ compiled rows
# Parameter vector of `rows_into` (float64), written once by CylinderRows (chi per cylinder):
P_MODE, P_N_SIDES, P_GAIN, P_RECOVERY, P_CHI, P_WALL_SCALE, P_COS_HALF = 0, 1, 2, 3, 4, 5, 6
P_TANGENT_STEP, P_SLOPE, P_MAX_JUMP, P_REUSE_SQ = 7, 8, 9, 10  # tangent_step NaN: no slope; slope 0 analytic
P_END_CAP, P_END_PHASE, P_START_CAP, P_START_PHASE, P_CAP_MARGIN = 11, 12, 13, 14, 15
P_WINDOW, P_UNIFORM_STEP, P_END_TOLERANCE = 16, 17, 18  # the cylinder's search settings (difference slope)
P_NORMALS = 20  # polygon normals a_k = (cos, sin) at P_NORMALS + 2 k
# state vector: [0] slope cached (1/0), [1:4] where, [4:6] the slope dz/dt; [8:8+LOCATE_SIZE] probe scratch
STATE_SIZE = 8 + LOCATE_SIZE


@numba.njit(cache=True)
def _whitened(query: np.ndarray) -> tuple[float, float]:
    """z = W y (2,) of a locate buffer."""
    return (
        query[12] * query[16] + query[13] * query[17],
        query[14] * query[16] + query[15] * query[17],
    )


@numba.njit(cache=True)
def _analytic_slope(
    table: np.ndarray, query: np.ndarray, px: float, py: float, pz: float, step: float, max_jump: float
) -> tuple[bool, float, float]:
    """Implicit-differentiation dz/dt on the located segment (module docstring): (ok, dz1/dt, dz2/dt)."""
    m = table.shape[0]
    i = int(query[OUT_INDEX])
    u = query[OUT_WEIGHT]
    if u >= 1.0 - 1e-9 and i + 2 < m:
        i, u = i + 1, 0.0  # on section i + 1 itself: the slope ahead (motion along +t) is segment i + 1's
    if i < 0 or i + 1 >= m:
        return False, 0.0, 0.0
    a = table[i]
    b = table[i + 1]
    v = 1.0 - u
    ox, oy, oz = px - query[0], py - query[1], pz - query[2]  # p - m
    tx, ty, tz = query[3], query[4], query[5]
    gx, gy, gz = b[0] - a[0], b[1] - a[1], b[2] - a[2]  # dm / du
    hx, hy, hz = b[3] - a[3], b[4] - a[4], b[5] - a[5]  # dt~ / du
    wx, wy, wz = v * a[3] + u * b[3], v * a[4] + u * b[4], v * a[5] + u * b[5]  # t~(u)
    t_norm = math.sqrt(wx * wx + wy * wy + wz * wz)
    denominator = t_norm * (gx * tx + gy * ty + gz * tz) - (ox * hx + oy * hy + oz * hz)
    if not denominator > 0.0:  # f does not decrease through the section: a fold, or degenerate
        return False, 0.0, 0.0
    du_dt = t_norm / denominator
    if abs(du_dt * (b[13] - a[13])) * step > max_jump:
        return False, 0.0, 0.0  # the phase would jump: sections wider than the bend radius (a fold)
    dz1 = (b[14] - a[14]) * ox + (b[15] - a[15]) * oy + (b[16] - a[16]) * oz
    dz1 -= query[21] * gx + query[22] * gy + query[23] * gz
    dz2 = (b[17] - a[17]) * ox + (b[18] - a[18]) * oy + (b[19] - a[19]) * oz
    dz2 -= query[24] * gx + query[25] * gy + query[26] * gz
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
        px + step * query[3],
        py + step * query[4],
        pz + step * query[5],
        query[OUT_PHASE],
        int(params[P_WINDOW]),
        params[P_UNIFORM_STEP],
        params[P_END_TOLERANCE],
        params[P_CHI],
        probe,
    )
    if probe[OUT_REGION] != 0.0 or abs(probe[OUT_PHASE] - query[OUT_PHASE]) > params[P_MAX_JUMP]:
        return False, 0.0, 0.0  # the end of the span, or a fold (sections wider than the bend radius)
    a0, a1 = _whitened(probe)
    b0, b1 = _whitened(query)
    inv = 1.0 / step
    d0 = (a0 - b0) * inv
    d1 = (a1 - b1) * inv
    if not (math.isfinite(d0) and math.isfinite(d1)):
        return False, 0.0, 0.0
    return True, d0, d1


@numba.njit(cache=True)
def _tangent_derivative(
    table: np.ndarray,
    query: np.ndarray,
    px: float,
    py: float,
    pz: float,
    params: np.ndarray,
    state: np.ndarray,
) -> tuple[bool, float, float]:
    """dz/dt (2,) per metre along the tangent, reused within the reuse distance: (ok, dz1/dt, dz2/dt)."""
    if query[OUT_REGION] != 0.0 or not math.isfinite(params[P_TANGENT_STEP]):
        return False, 0.0, 0.0
    reuse_sq = params[P_REUSE_SQ]
    if reuse_sq > 0.0:
        if state[0] != 0.0:
            dx, dy, dz = px - state[1], py - state[2], pz - state[3]
            if dx * dx + dy * dy + dz * dz < reuse_sq:
                return True, state[4], state[5]
        state[0] = 0.0
    if params[P_SLOPE] == 0.0:
        ok, d0, d1 = _analytic_slope(table, query, px, py, pz, params[P_TANGENT_STEP], params[P_MAX_JUMP])
    else:
        ok, d0, d1 = _difference_slope(table, query, px, py, pz, params, state[8 : 8 + LOCATE_SIZE])
    if reuse_sq > 0.0 and ok:
        state[0] = 1.0
        state[1], state[2], state[3], state[4], state[5] = px, py, pz, d0, d1
    return ok, d0, d1


@numba.njit(cache=True)
def _cap_row(
    directions: np.ndarray,
    upper: np.ndarray,
    k: int,
    active: bool,
    ax: float,
    ay: float,
    az: float,
    b: float,
    px: float,
    py: float,
    pz: float,
    params: np.ndarray,
    section_velocity: np.ndarray,
    has_velocity: bool,
) -> None:
    """Row k for the cap plane a . p <= b (normalised), or padding when inactive or degenerate."""
    an = math.sqrt(ax * ax + ay * ay + az * az)
    if not active or an < 1e-12 or not math.isfinite(an) or not math.isfinite(b):
        directions[k, 0] = directions[k, 1] = directions[k, 2] = 0.0
        upper[k] = PAD_UPPER
        return
    inv = 1.0 / an
    ux, uy, uz = ax * inv, ay * inv, az * inv
    directions[k, 0], directions[k, 1], directions[k, 2] = ux, uy, uz
    dist = b * inv - ux * px - uy * py - uz * pz - params[P_CAP_MARGIN]
    r = max(params[P_GAIN] * dist, -params[P_RECOVERY])
    if has_velocity:
        r += ux * section_velocity[0] + uy * section_velocity[1] + uz * section_velocity[2]
    upper[k] = r


@numba.njit(cache=True)
def rows_into(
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
) -> None:
    """Fill directions (n_rows, 3) and upper (n_rows,) for p on the cylinder with section table `table`
    (M, 20) and locate buffer `query` (LOCATE_SIZE,); params / state as laid out above."""
    gain = params[P_GAIN]
    v_rec = params[P_RECOVERY]
    chi = params[P_CHI]
    r1x, r1y, r1z, r2x, r2y, r2z = query[21], query[22], query[23], query[24], query[25], query[26]
    tx, ty, tz = query[3], query[4], query[5]
    dx, dy, dz = px - query[0], py - query[1], pz - query[2]
    z1 = r1x * dx + r1y * dy + r1z * dz
    z2 = r2x * dx + r2y * dy + r2z * dz
    ok, s1, s2 = _tangent_derivative(table, query, px, py, pz, params, state)
    if params[P_MODE] == 0.0:
        # row k: a_k . L (p - m) <= chi cos(pi / n), a_k the unit polygon normals, L = W B^T (2, 3),
        # z = L (p - m):
        # direction a_k (L + dz/dt t^T) / |a_k L|, distance (chi cos(pi/n) - a_k . z) / |a_k L|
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
            c = params[P_NORMALS + 2 * k]
            s = params[P_NORMALS + 2 * k + 1]
            inv_norm = 1.0 / math.sqrt(c * c * g0 + 2.0 * c * s * g1 + s * s * g2)
            ex = (c * l1x + s * l2x) * inv_norm
            ey = (c * l1y + s * l2y) * inv_norm
            ez = (c * l1z + s * l2z) * inv_norm
            directions[k, 0], directions[k, 1], directions[k, 2] = ex, ey, ez
            r = max(gain * (wall - (c * z1 + s * z2)) * inv_norm, -v_rec)
            if has_velocity:
                r += ex * section_velocity[0] + ey * section_velocity[1] + ez * section_velocity[2]
            upper[k] = r
        k = n_sides
    else:
        # barrier h = chi^2 - |z|^2 (wall pulled in to level 1 - wall_margin), grad h = -2 L^T z (+ slope t)
        wall_scale = params[P_WALL_SCALE]
        z1, z2 = _whitened(query)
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
            directions[0, 0] = directions[0, 1] = directions[0, 2] = 0.0
            upper[0] = PAD_UPPER
        else:
            inv = 1.0 / gnorm
            ex, ey, ez = -gx * inv, -gy * inv, -gz * inv
            directions[0, 0], directions[0, 1], directions[0, 2] = ex, ey, ez
            r = max(gain * h * inv, -v_rec)
            if has_velocity:
                r += ex * section_velocity[0] + ey * section_velocity[1] + ez * section_velocity[2]
            upper[0] = r
        k = 1
    region = query[OUT_REGION]
    phase = query[OUT_PHASE]
    last = table.shape[0] - 1
    if params[P_END_CAP] != 0.0:  # end plane t(1) . p <= t(1) . m(1)
        active = region == 2.0 or phase >= params[P_END_PHASE]
        e = table[last]
        _cap_row(directions, upper, k, active, e[3], e[4], e[5], e[12], px, py, pz, params,
                 section_velocity, has_velocity)  # fmt: skip
        k += 1
    if params[P_START_CAP] != 0.0:  # start plane -t(0) . p <= -t(0) . m(0)
        active = region == 1.0 or phase <= params[P_START_PHASE]
        s0 = table[0]
        _cap_row(directions, upper, k, active, -s0[3], -s0[4], -s0[5], -s0[12], px, py, pz, params,
                 section_velocity, has_velocity)  # fmt: skip


class RowMode(enum.Enum):
    """How the cylinder is turned into QP rows."""

    POLYTOPE = "polytope"
    BARRIER = "barrier"


class CylinderRows:
    """Preallocated cylinder rows.

    After :meth:`compute`, ``directions`` (n_rows, 3) and ``upper`` (n_rows,) hold G and r above.
    """

    def __init__(
        self,
        mode: RowMode | str = RowMode.POLYTOPE,
        *,
        n_sides: int = 8,
        gain: float = 50.0,
        recovery_speed: float = 0.05,
        end_cap: bool = True,
        end_cap_phase: float = 0.9,
        start_cap: bool = True,
        start_cap_phase: float = 0.1,
        cap_distance: float = 0.05,
        cap_margin: float = 0.002,
        tangent_step: float | None = 0.0002,
        wall_margin: float = 0.0,
        slope_reuse_distance: float = 0.0,
        slope: str = "analytic",
    ) -> None:
        try:
            self.mode = RowMode(mode)
        except ValueError:
            raise InvalidParameterError(
                f"row mode must be one of {[m.value for m in RowMode]}, got {mode!r}"
            ) from None
        if int(n_sides) != n_sides or n_sides < 3:
            raise InvalidParameterError(f"n_sides must be an integer >= 3, got {n_sides}")
        if not (math.isfinite(gain) and gain > 0.0):
            raise InvalidParameterError(f"gain must be a finite value > 0 (1/s), got {gain}")
        if not (math.isfinite(recovery_speed) and recovery_speed > 0.0):
            raise InvalidParameterError(f"recovery_speed must be > 0 (m/s), got {recovery_speed}")
        if not (0.0 <= end_cap_phase <= 1.0 and 0.0 <= start_cap_phase <= 1.0):
            raise InvalidParameterError(
                f"end_cap_phase and start_cap_phase must be in [0, 1], got {end_cap_phase}, {start_cap_phase}"
            )
        if not (math.isfinite(cap_margin) and cap_margin >= 0.0):
            raise InvalidParameterError(f"cap_margin must be >= 0 (m), got {cap_margin}")
        self.n_sides = int(n_sides)
        self.gain = float(gain)
        self.recovery_speed = float(recovery_speed)
        if not (math.isfinite(cap_distance) and cap_distance >= 0.0):
            raise InvalidParameterError(f"cap_distance must be >= 0 (m), got {cap_distance}")
        self.cap_distance = float(cap_distance)
        self.end_cap = bool(end_cap)
        self.end_cap_phase = float(end_cap_phase)
        self.start_cap = bool(start_cap)
        self.start_cap_phase = float(start_cap_phase)
        self.cap_margin = float(cap_margin)
        if tangent_step is not None and not (math.isfinite(tangent_step) and tangent_step > 0.0):
            raise InvalidParameterError(f"tangent_step must be > 0 (m) or None, got {tangent_step}")
        self.tangent_step = None if tangent_step is None else float(tangent_step)
        if slope not in SLOPE_METHODS:
            raise InvalidParameterError(f"slope must be one of {list(SLOPE_METHODS)}, got {slope!r}")
        self.slope = slope
        if not (math.isfinite(slope_reuse_distance) and slope_reuse_distance >= 0.0):
            raise InvalidParameterError(f"slope_reuse_distance must be >= 0 (m), got {slope_reuse_distance}")
        self._reuse_distance = float(slope_reuse_distance)
        if not (math.isfinite(wall_margin) and 0.0 <= wall_margin < 1.0):
            raise InvalidParameterError(f"wall_margin must be in [0, 1) (level units), got {wall_margin}")
        self.wall_margin = float(wall_margin)
        self._wall_scale = 1.0 - self.wall_margin
        n_main = self.n_sides if self.mode is RowMode.POLYTOPE else 1
        self.n_main = n_main
        self.n_rows = n_main + (1 if self.end_cap else 0) + (1 if self.start_cap else 0)
        self.directions = np.zeros((self.n_rows, 3))
        self.upper = np.full(self.n_rows, PAD_UPPER)
        angles = 2.0 * math.pi * np.arange(self.n_sides) / self.n_sides
        self._params = np.zeros(P_NORMALS + 2 * self.n_sides)
        self._params[P_NORMALS::2] = np.cos(angles)  # unit polygon normals a_k
        self._params[P_NORMALS + 1 :: 2] = np.sin(angles)
        self._params[P_MODE] = 0.0 if self.mode is RowMode.POLYTOPE else 1.0
        self._params[P_N_SIDES] = self.n_sides
        self._params[P_GAIN] = self.gain
        self._params[P_RECOVERY] = self.recovery_speed
        self._params[P_WALL_SCALE] = self._wall_scale
        self._params[P_COS_HALF] = math.cos(math.pi / self.n_sides)
        self._params[P_TANGENT_STEP] = math.nan if self.tangent_step is None else self.tangent_step
        self._params[P_SLOPE] = float(SLOPE_METHODS.index(self.slope))
        self._params[P_MAX_JUMP] = 0.01
        self._params[P_REUSE_SQ] = self._reuse_distance**2
        self._params[P_END_CAP] = float(self.end_cap)
        self._params[P_END_PHASE] = self.end_cap_phase
        self._params[P_START_CAP] = float(self.start_cap)
        self._params[P_START_PHASE] = self.start_cap_phase
        self._params[P_CAP_MARGIN] = self.cap_margin
        self._state = np.zeros(STATE_SIZE)
        self._params_cylinder: Any = None  # the cylinder whose chi and search settings are in _params
        self._query_buffer = np.zeros(LOCATE_SIZE)
        self._no_velocity = np.zeros(3)

    @property
    def max_phase_jump(self) -> float:
        """Phase change per ``tangent_step`` above which the slope is dropped (a fold of the cylinder)."""
        return float(self._params[P_MAX_JUMP])

    @max_phase_jump.setter
    def max_phase_jump(self, value: float) -> None:
        self._params[P_MAX_JUMP] = float(value)

    @property
    def reuse_distance_sq(self) -> float:
        """Squared slope reuse distance, m^2."""
        return float(self._params[P_REUSE_SQ])

    def pad(self) -> None:
        """Make every row inactive."""
        self.directions.fill(0.0)
        self.upper.fill(PAD_UPPER)

    def compute(
        self,
        cylinder: Any,
        query: Any,
        position: np.ndarray,
        section_velocity: np.ndarray | None = None,
    ) -> None:
        """Fill ``directions`` and ``upper`` for the end effector at ``position`` (3,) m.

        cylinder: a GeneralizedCylinder; query: its SectionQuery for ``position``;
        section_velocity: (3,) m/s velocity of the section, or None for a static cylinder.
        """
        query_to_buffer(query, self._query_buffer)
        px, py, pz = (float(v) for v in position)
        self.compute_from_buffer(cylinder, self._query_buffer, px, py, pz, section_velocity)

    def compute_from_buffer(
        self,
        cylinder: Any,
        query: np.ndarray,
        px: float,
        py: float,
        pz: float,
        section_velocity: np.ndarray | None = None,
    ) -> None:
        """`compute` for a `GeneralizedCylinder.locate_into` buffer `query` (LOCATE_SIZE,) and p = (px, py,
        pz) m (the control tick's entry: no query object)."""
        if cylinder is not self._params_cylinder:
            self._use_cylinder(cylinder)
        has_velocity = section_velocity is not None
        rows_into(
            cylinder.section_table,
            query,
            px,
            py,
            pz,
            section_velocity if has_velocity else self._no_velocity,
            has_velocity,
            self._params,
            self._state,
            self.directions,
            self.upper,
        )

    def _use_cylinder(self, cylinder: Any) -> None:
        """Load the cylinder's chi and search settings into the kernel parameters; drop the cached slope."""
        params = self._params
        params[P_CHI] = float(cylinder.chi)
        params[P_WINDOW] = float(cylinder.search_window)
        params[P_UNIFORM_STEP] = float(cylinder._uniform_step)
        params[P_END_TOLERANCE] = float(cylinder._end_tolerance)
        # cap gates: the configured phase, widened to the phases within cap_distance of either end
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(cylinder.centers, axis=0), axis=1))])
        phases = cylinder.phases
        near_end = float(np.interp(arc[-1] - self.cap_distance, arc, phases))
        near_start = float(np.interp(self.cap_distance, arc, phases))
        params[P_END_PHASE] = min(self.end_cap_phase, near_end)
        params[P_START_PHASE] = max(self.start_cap_phase, near_start)
        self._state[0] = 0.0
        self._params_cylinder = cylinder

    def _tangent_derivative(
        self, cylinder: Any, query: Any, px: float, py: float, pz: float
    ) -> tuple[float, float] | None:
        """d z / d t (2,): whitened section coordinates' change per metre along the tangent (see the module
        docstring); None outside the span or where the section does not move smoothly with p."""
        if cylinder is not self._params_cylinder:
            self._use_cylinder(cylinder)
        query_to_buffer(query, self._query_buffer)
        ok, d0, d1 = _tangent_derivative(
            cylinder.section_table, self._query_buffer, px, py, pz, self._params, self._state
        )
        return (d0, d1) if ok else None

    def forget(self) -> None:
        """Drop the cached slope and cylinder settings (call when the cylinder is replaced or deformed; a new
        cylinder object is detected by identity anyway)."""
        self._state[0] = 0.0
        self._params_cylinder = None
