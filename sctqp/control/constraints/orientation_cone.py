"""The orientation cone: the tool axis stays within a cone about a reference axis (a
:class:`~sctqp.control.constraints.block.ConstraintBlock`, plugged in with
``SharedController(..., extra_blocks=[OrientationCone(reference)])``).

With a the tool axis (end-effector frame, the reference's ``tool_axis``), z = R a the tool axis and
z_ref = R_ref(s) a the reference axis at the end effector's phase s, theta(s) the reference's half-angle and
phi = angle(z, z_ref), one row on v through the angular velocity w = J_w v (rad/s) and, for a reference
that varies with the phase, the linear velocity J_p v:

    -(n . J_w v + (e . dz_ref/ds + dtheta/ds) (ds/dp . J_p v)) <= gain (theta - phi) - phi2 / dt

n = (z x z_ref) / |z x z_ref| (turning about n brings z toward z_ref: dphi/dt = -n . w);
e = (z - (z . z_ref) z_ref) / |z x z_ref| (from z_ref toward z); dz_ref/ds and dtheta/ds: forward
differences of the reference over a phase step of 1e-4; ds/dp: the phase gradient, the section plane
(p - m(u)) . t~(u) = 0 differentiated on the located segment (zero outside the span). So moving along the
tube, which turns the reference and changes the half-angle, is in the row at first order.
phi2 = d^2 / (2 tan phi) (phi < pi / 2) is the second-order growth of phi for a tangential turn of angle d,
with d = |z - z_prev| of the last tick (at most theta / 2). ``gain`` (1/s, at most 1 / dt: the discrete
phi(t + dt) <= theta) sets how fast the axis may approach the wall.

Hard while v = 0 meets it (upper >= 0: inside the cone); otherwise soft through
the shared slack with a recovery floor: the upper bound is at least -``recovery_speed`` (rad/s), so the
return is never asked faster than that, and the slack keeps the QP feasible when the joint limits prevent
it. z aligned with z_ref (|z x z_ref| < 1e-9, phi < theta): the row is off (zero row, ``PAD_UPPER``). z
anti-parallel to z_ref: n is a unit vector perpendicular to z (any turn about it reduces phi). Why one
row and these terms: docs/decisions/0092-orientation-cone-row.md.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sctqp.control.constraints.block import PAD_UPPER, BlockViews, TickContext, pad_rows
from sctqp.control.orientation import FixedOrientation
from sctqp.control.protocols import OrientationReference
from sctqp.cylinder.section_query import (
    CENTER,
    INDEX,
    PHASE,
    REGION,
    REGION_INSIDE_SPAN,
    T_CENTER,
    T_PHASE,
    T_TANGENT,
    WEIGHT,
)
from sctqp.errors import InvalidParameterError

__all__ = ["OrientationCone"]

# kernel parameters and state (float64 vector): gain, recovery, theta, dt, then the previous z
K_GAIN, K_RECOVERY, K_THETA, K_DT = 0, 1, 2, 3
K_HAVE_PREVIOUS, K_PREVIOUS_Z = 4, 8
# outputs: angle phi (rad), excess max(phi - theta, 0), softened (1/0)
K_ANGLE, K_EXCESS, K_SOFT = 11, 12, 13
WORKSPACE_SIZE = 16
_ALIGNED = 1e-9  # |z x z_ref| below this: aligned or anti-parallel
_PHASE_STEP = 1e-4  # phase step of the reference's derivative along the phase (a forward difference)


@numba.njit(cache=True)
def _phase_gradient(table: np.ndarray, query: np.ndarray, position: np.ndarray) -> tuple[float, float, float]:
    """ds/dp (3,) 1/m at ``position`` (3,) m located as ``query``: the section plane (p - m(u)) . t~(u) = 0
    differentiated on the located segment, ds/dp = (s_i+1 - s_i) t~ / (t~ . dm - (p - m) . dt~); zero
    outside the span or where the denominator is not positive (a fold)."""
    i = int(query[INDEX])
    if query[REGION] != REGION_INSIDE_SPAN or i < 0 or i + 1 >= table.shape[0]:
        return 0.0, 0.0, 0.0
    u = query[WEIGHT]
    c, t = T_CENTER, T_TANGENT
    a, b = table[i], table[i + 1]
    wx, wy, wz = (
        (1.0 - u) * a[t] + u * b[t],
        (1.0 - u) * a[t + 1] + u * b[t + 1],
        (1.0 - u) * a[t + 2] + u * b[t + 2],
    )
    ox, oy, oz = position[0] - query[CENTER], position[1] - query[CENTER + 1], position[2] - query[CENTER + 2]
    denominator = (
        wx * (b[c] - a[c]) + wy * (b[c + 1] - a[c + 1]) + wz * (b[c + 2] - a[c + 2])
        - (ox * (b[t] - a[t]) + oy * (b[t + 1] - a[t + 1]) + oz * (b[t + 2] - a[t + 2]))
    )  # fmt: skip
    if not denominator > 1e-12:
        return 0.0, 0.0, 0.0
    k = (b[T_PHASE] - a[T_PHASE]) / denominator
    return k * wx, k * wy, k * wz


@numba.njit(cache=True)
def cone_row_into(
    rotation: np.ndarray,
    reference: np.ndarray,
    reference_ahead: np.ndarray,
    half_angle_ahead: float,
    phase_step: float,
    tool_axis: np.ndarray,
    jacobian: np.ndarray,
    table: np.ndarray,
    query: np.ndarray,
    position: np.ndarray,
    workspace: np.ndarray,
    row: np.ndarray,
    slack: np.ndarray,
    upper: np.ndarray,
) -> None:
    """Write the cone row (module docstring) into row (nv,), slack (1,), upper (1,); state in workspace.

    reference_ahead, half_angle_ahead: the reference rotation and half-angle at phase + phase_step (phase_step
    0: a constant reference)."""
    ax, ay, az = tool_axis[0], tool_axis[1], tool_axis[2]
    zx = rotation[0, 0] * ax + rotation[0, 1] * ay + rotation[0, 2] * az
    zy = rotation[1, 0] * ax + rotation[1, 1] * ay + rotation[1, 2] * az
    zz = rotation[2, 0] * ax + rotation[2, 1] * ay + rotation[2, 2] * az
    rx = reference[0, 0] * ax + reference[0, 1] * ay + reference[0, 2] * az
    ry = reference[1, 0] * ax + reference[1, 1] * ay + reference[1, 2] * az
    rz = reference[2, 0] * ax + reference[2, 1] * ay + reference[2, 2] * az
    c = zx * rx + zy * ry + zz * rz
    nx, ny, nz = zy * rz - zz * ry, zz * rx - zx * rz, zx * ry - zy * rx  # z x z_ref
    s = math.sqrt(nx * nx + ny * ny + nz * nz)
    phi = math.atan2(s, c)
    theta = workspace[K_THETA]
    dt = workspace[K_DT]
    # the last tick's turn of z (before the state is overwritten)
    have_previous = workspace[K_HAVE_PREVIOUS] != 0.0
    p = K_PREVIOUS_Z
    dzx, dzy, dzz = zx - workspace[p], zy - workspace[p + 1], zz - workspace[p + 2]
    workspace[p], workspace[p + 1], workspace[p + 2] = zx, zy, zz
    workspace[K_HAVE_PREVIOUS] = 1.0
    workspace[K_ANGLE] = phi
    workspace[K_EXCESS] = phi - theta if phi > theta else 0.0
    if not (math.isfinite(phi) and math.isfinite(theta)):  # non-finite inputs: let the QP's check stop
        for j in range(row.shape[0]):
            row[j] = math.nan
        upper[0] = math.nan
        slack[0] = 0.0
        return
    follow = 0.0  # e . dz_ref/ds + dtheta/ds: the margin theta - phi gained per unit phase
    if s > _ALIGNED:
        inv = 1.0 / s
        nx, ny, nz = nx * inv, ny * inv, nz * inv
        if phase_step != 0.0:
            ex, ey, ez = (zx - c * rx) * inv, (zy - c * ry) * inv, (zz - c * rz) * inv
            bx = reference_ahead[0, 0] * ax + reference_ahead[0, 1] * ay + reference_ahead[0, 2] * az
            by = reference_ahead[1, 0] * ax + reference_ahead[1, 1] * ay + reference_ahead[1, 2] * az
            bz = reference_ahead[2, 0] * ax + reference_ahead[2, 1] * ay + reference_ahead[2, 2] * az
            follow = (
                ex * (bx - rx) + ey * (by - ry) + ez * (bz - rz) + half_angle_ahead - theta
            ) / phase_step
            if not math.isfinite(follow):
                follow = 0.0
    elif c < 0.0:  # anti-parallel: any axis perpendicular to z
        bx, by, bz = 0.0, 0.0, 0.0
        if abs(zx) <= abs(zy) and abs(zx) <= abs(zz):
            bx = 1.0
        elif abs(zy) <= abs(zz):
            by = 1.0
        else:
            bz = 1.0
        nx, ny, nz = zy * bz - zz * by, zz * bx - zx * bz, zx * by - zy * bx
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx / norm, ny / norm, nz / norm
    else:  # aligned with the reference: deep inside, the row is off
        for j in range(row.shape[0]):
            row[j] = 0.0
        upper[0] = PAD_UPPER
        slack[0] = 0.0
        workspace[K_SOFT] = 0.0
        return
    second = 0.0
    if have_previous and dt > 0.0 and 0.0 < phi < 0.5 * math.pi:
        turn_sq = dzx * dzx + dzy * dzy + dzz * dzz
        second = turn_sq / (2.0 * math.tan(phi))
        if second > 0.5 * theta:
            second = 0.5 * theta
        second /= dt
    bound = workspace[K_GAIN] * (theta - phi) - second
    if bound >= 0.0:
        slack[0] = 0.0
        workspace[K_SOFT] = 0.0
    else:
        floor = -workspace[K_RECOVERY]
        bound = bound if bound > floor else floor
        slack[0] = -1.0
        workspace[K_SOFT] = 1.0
    upper[0] = bound
    gx, gy, gz = 0.0, 0.0, 0.0
    if follow != 0.0:
        gx, gy, gz = _phase_gradient(table, query, position)
        gx, gy, gz = follow * gx, follow * gy, follow * gz
    for j in range(row.shape[0]):
        angular = nx * jacobian[3, j] + ny * jacobian[4, j] + nz * jacobian[5, j]
        linear = gx * jacobian[0, j] + gy * jacobian[1, j] + gz * jacobian[2, j]
        row[j] = -(angular + linear)


def _positive(value: object, name: str, unit: str) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    out = float(value) if ok else math.nan  # type: ignore[arg-type]
    if not (math.isfinite(out) and out > 0.0):
        raise InvalidParameterError(f"{name} must be a finite number > 0 ({unit}), got {value!r}")
    return out


class OrientationCone:
    """Keep the tool axis within ``reference``'s cone at the end effector's phase (module docstring).

    reference: an OrientationReference (its ``tool_axis`` is the axis bounded); gain (1/s, > 0; capped at
    1 / dt per tick): approach rate of the wall; recovery_speed (rad/s, > 0): the fastest return asked when
    outside; capture_first_tick: with a :class:`~sctqp.control.orientation.FixedOrientation`, the first
    tick after construction or :meth:`reset` with a finite rotation captures it as the reference ("hold
    the orientation within the half-angle").

    Attributes after each tick: ``angle`` phi (rad), ``half_angle`` theta (rad), ``excess`` max(phi - theta,
    0) (rad), ``max_excess`` the largest excess since construction or :meth:`reset_record`, ``softened``
    (the row used the slack this tick).
    """

    n_rows = 1

    def __init__(
        self,
        reference: OrientationReference | None,
        *,
        gain: float = 50.0,
        recovery_speed: float = 0.2,
        capture_first_tick: bool = False,
    ) -> None:
        if reference is not None and not isinstance(reference, OrientationReference):
            raise InvalidParameterError(
                f"reference must provide tool_axis (3,) and orientation_at(phase, rotation_out), or be None "
                f"(the cone is off), got {type(reference).__name__}"
            )
        if not isinstance(capture_first_tick, bool):
            raise InvalidParameterError(f"capture_first_tick must be a bool, got {capture_first_tick!r}")
        if capture_first_tick and not isinstance(reference, FixedOrientation):
            raise InvalidParameterError("capture_first_tick needs a FixedOrientation reference")
        self.gain = _positive(gain, "gain", "1/s")
        self.recovery_speed = _positive(recovery_speed, "recovery_speed", "rad/s")
        self.capture_first_tick = capture_first_tick
        self._workspace = np.zeros(WORKSPACE_SIZE)
        self._workspace[K_RECOVERY] = self.recovery_speed
        self._reference_rotation = np.eye(3)
        self._reference_ahead = np.eye(3)  # the reference a small phase step ahead (its phase derivative)
        self._fixed: FixedOrientation | None = None  # a constant reference, read in place
        self._no_table = np.zeros((0, 1))  # the section table when the tick has no cylinder
        self._tool_axis = np.zeros(3)
        self.set_reference(reference)
        self.max_excess = 0.0
        self._capture_pending = capture_first_tick
        self._views: BlockViews | None = None
        self._row = np.zeros(0)
        self._dt = math.nan
        self._warmed = False

    def set_reference(self, reference: OrientationReference | None) -> None:
        """Bound the tool axis by ``reference`` from the next tick (a state change); None turns the cone off
        (its row stays inactive until a reference is set again)."""
        if reference is None:
            if self.capture_first_tick:
                raise InvalidParameterError("capture_first_tick needs a FixedOrientation reference, got None")
            self.reference = None
            self._fixed = None
            self._workspace[K_HAVE_PREVIOUS] = 0.0
            self._workspace[K_EXCESS] = 0.0
            return
        if not isinstance(reference, OrientationReference):
            raise InvalidParameterError(
                f"reference must provide tool_axis (3,) and orientation_at(phase, rotation_out), or be None, "
                f"got {type(reference).__name__}"
            )
        axis = np.asarray(reference.tool_axis, dtype=np.float64)
        norm = float(np.linalg.norm(axis)) if axis.shape == (3,) else math.nan
        if not (math.isfinite(norm) and abs(norm - 1.0) < 1e-6):
            raise InvalidParameterError(
                f"reference.tool_axis must be a unit (3,) vector, got {reference.tool_axis!r}"
            )
        half_angle = reference.orientation_at(0.0, self._reference_rotation)
        if not (math.isfinite(half_angle) and 0.0 < half_angle < math.pi):
            raise InvalidParameterError(f"reference half-angle must be in (0, pi) rad, got {half_angle!r}")
        self.reference = reference
        self._fixed = reference if type(reference) is FixedOrientation else None
        self._tool_axis[:] = axis
        self._workspace[K_HAVE_PREVIOUS] = 0.0
        self._workspace[K_THETA] = half_angle

    @property
    def angle(self) -> float:
        return float(self._workspace[K_ANGLE])

    @property
    def half_angle(self) -> float:
        return float(self._workspace[K_THETA])

    @property
    def excess(self) -> float:
        return float(self._workspace[K_EXCESS])

    @property
    def softened(self) -> bool:
        return bool(self._workspace[K_SOFT])

    def reset(self) -> None:
        """Forget the last tick (reference velocity, last turn) and re-arm ``capture_first_tick``."""
        self._workspace[K_HAVE_PREVIOUS] = 0.0
        self._capture_pending = self.capture_first_tick

    def reset_record(self) -> None:
        self.max_excess = 0.0

    def bind(self, views: BlockViews) -> None:
        self._views = views
        self._row = views.rows[0]
        pad_rows(views)

    def update(self, tick: TickContext) -> None:
        """Write the cone row of this tick (see :class:`ConstraintBlock`); never raises."""
        views = self._views
        if views is None:
            return
        workspace = self._workspace
        if tick.dt != self._dt:
            self._dt = tick.dt
            workspace[K_DT] = tick.dt
            workspace[K_GAIN] = min(self.gain, 1.0 / tick.dt)
        if self.reference is None:  # off: an inactive row
            self._row[:] = 0.0
            views.slack[:] = 0.0
            views.upper[:] = PAD_UPPER
            workspace[K_EXCESS] = 0.0
            workspace[K_SOFT] = 0.0
            return
        if self._capture_pending and math.isfinite(float(tick.rotation.sum())):
            self.reference.rotation[:] = tick.rotation  # type: ignore[attr-defined]
            self._capture_pending = False
        step = 0.0
        half_angle_ahead = 0.0
        fixed = self._fixed
        if fixed is not None:  # constant: read in place, no call
            reference_rotation = fixed.rotation
            workspace[K_THETA] = fixed.half_angle
        else:
            reference_rotation = self._reference_rotation
            phase = float(tick.query[PHASE])
            try:
                workspace[K_THETA] = self.reference.orientation_at(phase, reference_rotation)
                step = _PHASE_STEP if phase + _PHASE_STEP <= 1.0 else -_PHASE_STEP
                half_angle_ahead = self.reference.orientation_at(phase + step, self._reference_ahead)
            except Exception:  # a failing reference: keep the last rotation and half-angle (never raise)
                step = 0.0
        cylinder = tick.cylinder
        table = cylinder.section_table if cylinder is not None else self._no_table
        cone_row_into(
            tick.rotation, reference_rotation, self._reference_ahead, half_angle_ahead, step,
            self._tool_axis, tick.jacobian, table, tick.query, tick.position, workspace, self._row,
            views.slack, views.upper,
        )  # fmt: skip
        excess = workspace[K_EXCESS]
        if excess > self.max_excess:
            self.max_excess = float(excess)
