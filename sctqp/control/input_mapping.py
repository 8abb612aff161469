"""Input mappings: user command u in [-1, 1]^3 -> desired end-effector twist (world frame).

Command conditioning (all mappings):

* a command that is not 3 finite real numbers (a (3,) array of a float or integer dtype, or a list/tuple of
  int, float or numpy real scalars; no bool, str, complex or object) is replaced by zero and reported
  ``InputStatus.INVALID``;
* each axis is clipped to [-1, 1];
* a per-axis deadzone d: |u_i| <= d -> 0, otherwise sign(u_i) (|u_i| - d) / (1 - d), continuous at d;
* the conditioned vector's norm is limited to 1, so the speed never exceeds ``max_speed`` (m/s or rad/s),
  also on diagonals;
* a command older than ``timeout`` (s) is stale: the last fresh desired velocity is ramped linearly to zero
  over ``stop_time`` (s) and the status is ``InputStatus.STALE``; a non-finite time stops at once (STALE);
* a clock fault (``now`` earlier than on the previous tick, or a command stamped more than ``clock_tolerance``
  (s) in the future, which then stays refused) ramps to zero the same way with ``InputStatus.CLOCK_FAULT``.

Linear mapping frames: "world" (u in world axes), "tool" (u in the end-effector frame, rotated by R),
"cylinder" (u[0] along the directrix tangent t(s), u[1:3] along the section basis columns B(s)).

Orientation of the linear mapping: "hold" keeps the orientation captured at the first tick (or by
``reset_orientation``), "reference" follows ``reference_rotation`` (3, 3), "track" follows an
:class:`~sctqp.control.protocols.OrientationReference` at the end effector's phase on the cylinder (the
phase the tick located; the last one seen, 0 at first, when the tick passes none), "free" leaves it
unconstrained. The desired angular velocity is gain * log3(R_ref R^T) (world frame, rad/s), norm-limited to
``max_angular_speed``; "track" adds the reference's own angular velocity over the last tick
(log3(R_ref(k) R_ref(k-1)^T) / (now_k - now_k-1), ``orientation_feedforward``, gaps up to 0.1 s) so that a
reference turning along the path is followed without lag; zero on a tick where the tracked reference fails
(raises or writes non-finite values).

:class:`AngularVelocityMapping` maps u to a world- or tool-frame angular velocity and asks for zero linear
velocity.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from sctqp.control.protocols import OrientationReference
from sctqp.control.status import InputStatus
from sctqp.errors import InvalidParameterError

LinearFrame = Literal["world", "tool", "cylinder"]
OrientationMode = Literal["hold", "reference", "track", "free"]


def rotation_log(rotation: np.ndarray) -> tuple[float, float, float]:
    """Rotation vector (axis * angle, rad) of a rotation matrix (3, 3), as Python floats.

    Robust near 0 and near pi. Cheaper than array-returning alternatives for a single 3x3 matrix.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(rotation, dtype=np.float64).tolist()
    return _rotation_log_entries(r00, r01, r02, r10, r11, r12, r20, r21, r22)


def _rotation_log_entries(
    r00: float,
    r01: float,
    r02: float,
    r10: float,
    r11: float,
    r12: float,
    r20: float,
    r21: float,
    r22: float,
) -> tuple[float, float, float]:
    """:func:`rotation_log` of the matrix with these entries (row-major), Python floats."""
    cos_angle = 0.5 * (r00 + r11 + r22 - 1.0)
    cos_angle = min(1.0, max(-1.0, cos_angle))
    sx = 0.5 * (r21 - r12)
    sy = 0.5 * (r02 - r20)
    sz = 0.5 * (r10 - r01)
    sin_angle = math.sqrt(sx * sx + sy * sy + sz * sz)
    angle = math.atan2(sin_angle, cos_angle)
    if angle < 1e-6:
        return sx, sy, sz  # first order: log(R) ~ vee((R - R^T) / 2)
    if angle < math.pi - 1e-4:
        k = angle / sin_angle
        return k * sx, k * sy, k * sz
    # near pi: axis from the symmetric part, sign from the skew part
    xx = max(0.0, (r00 + 1.0) * 0.5)
    yy = max(0.0, (r11 + 1.0) * 0.5)
    zz = max(0.0, (r22 + 1.0) * 0.5)
    ax, ay, az = math.sqrt(xx), math.sqrt(yy), math.sqrt(zz)
    if ax >= ay and ax >= az:
        ay = math.copysign(ay, r01 + r10)
        az = math.copysign(az, r02 + r20)
        if sx < 0.0:
            ax, ay, az = -ax, -ay, -az
    elif ay >= az:
        ax = math.copysign(ax, r01 + r10)
        az = math.copysign(az, r12 + r21)
        if sy < 0.0:
            ax, ay, az = -ax, -ay, -az
    else:
        ax = math.copysign(ax, r02 + r20)
        ay = math.copysign(ay, r12 + r21)
        if sz < 0.0:
            ax, ay, az = -ax, -ay, -az
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    return angle * ax / norm, angle * ay / norm, angle * az / norm


def _relative_log(a: list[list[float]], b: list[list[float]]) -> tuple[float, float, float]:
    """log3(A B^T) (3,) rad of two rotations given as nested lists of entries (row-major)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = b
    # entry (i, j) of A B^T = row i of A . row j of B
    return _rotation_log_entries(
        a00 * b00 + a01 * b01 + a02 * b02,
        a00 * b10 + a01 * b11 + a02 * b12,
        a00 * b20 + a01 * b21 + a02 * b22,
        a10 * b00 + a11 * b01 + a12 * b02,
        a10 * b10 + a11 * b11 + a12 * b12,
        a10 * b20 + a11 * b21 + a12 * b22,
        a20 * b00 + a21 * b01 + a22 * b02,
        a20 * b10 + a21 * b11 + a22 * b12,
        a20 * b20 + a21 * b21 + a22 * b22,
    )


_FEEDFORWARD_MAX_GAP = 0.1  # s: the tracked reference's rate is not taken over a longer gap between ticks

_REAL_SCALARS = (float, int, np.floating, np.integer)  # bool (an int subclass) is refused separately
_REAL_KINDS = frozenset("fiu")  # numpy dtype kinds accepted in a command array: float, signed, unsigned


class _CommandConditioner:
    """Validation, clipping, deadzone, norm limit, staleness and clock checks, shared by the mappings.

    clock_tolerance (s): how far in the future (negative age) a command may be stamped before it counts as
    a clock fault.
    """

    def __init__(
        self, max_speed: float, deadzone: float, timeout: float, stop_time: float, clock_tolerance: float
    ) -> None:
        if not (math.isfinite(max_speed) and max_speed > 0.0):
            raise InvalidParameterError(f"max_speed must be a finite value > 0, got {max_speed}")
        if not (math.isfinite(deadzone) and 0.0 <= deadzone < 1.0):
            raise InvalidParameterError(f"deadzone must be in [0, 1), got {deadzone}")
        if not (math.isfinite(timeout) and timeout > 0.0):
            raise InvalidParameterError(f"timeout must be > 0 s, got {timeout}")
        if not (math.isfinite(stop_time) and stop_time >= 0.0):
            raise InvalidParameterError(f"stop_time must be >= 0 s, got {stop_time}")
        if not (math.isfinite(clock_tolerance) and clock_tolerance >= 0.0):
            raise InvalidParameterError(f"clock_tolerance must be finite and >= 0 s, got {clock_tolerance}")
        self.max_speed = float(max_speed)
        self.deadzone = float(deadzone)
        self.timeout = float(timeout)
        self.stop_time = float(stop_time)
        self.clock_tolerance = float(clock_tolerance)
        self._deadzone_scale = 1.0 / (1.0 - self.deadzone)
        self.last_fresh = np.zeros(6)  # last fresh desired (linear, angular), world frame
        self.clock_fault = False  # the last stale_factor call found a clock fault
        self.reset_clock()

    def reset_clock(self) -> None:
        """Forget the previous tick's time, a command stamped in the future and any stop ramp."""
        self._previous_now = -math.inf
        self._future_stamp = math.nan  # command_time of the last command found stamped in the future
        self._factor = 1.0  # fraction of last_fresh sent on the previous tick
        self._ramp_now = math.nan  # now at the start of the current clock-fault ramp
        self._ramp_from = 1.0  # factor at the start of that ramp

    def condition(self, command: object) -> tuple[float, float, float] | None:
        """Clip, deadzone, norm-limit; None if the command is not 3 real numbers (bool, str, complex,
        object: invalid) or not finite."""
        if type(command) is np.ndarray and command.dtype == np.float64:
            if command.shape != (3,):
                return None
            c0, c1, c2 = command.tolist()
        else:
            values = _real_triple(command)
            if values is None:
                return None
            c0, c1, c2 = values
        if not (math.isfinite(c0) and math.isfinite(c1) and math.isfinite(c2)):
            return None
        dz = self.deadzone
        scale = self._deadzone_scale
        # clip to [-1, 1], then the deadzone (continuous at dz), per axis
        c0 = 1.0 if c0 > 1.0 else (-1.0 if c0 < -1.0 else c0)
        c1 = 1.0 if c1 > 1.0 else (-1.0 if c1 < -1.0 else c1)
        c2 = 1.0 if c2 > 1.0 else (-1.0 if c2 < -1.0 else c2)
        m0 = abs(c0) - dz
        m1 = abs(c1) - dz
        m2 = abs(c2) - dz
        o0 = math.copysign(m0 * scale, c0) if m0 > 0.0 else 0.0
        o1 = math.copysign(m1 * scale, c1) if m1 > 0.0 else 0.0
        o2 = math.copysign(m2 * scale, c2) if m2 > 0.0 else 0.0
        norm_sq = o0 * o0 + o1 * o1 + o2 * o2
        if norm_sq > 1.0:
            norm = math.sqrt(norm_sq)
            return o0 / norm, o1 / norm, o2 / norm
        return o0, o1, o2

    def stale_factor(self, command_time: float, now: float) -> float | None:
        """None if the command is fresh; else the fraction in [0, 1] of the last fresh velocity to send.

        Stale: age = now - command_time above ``timeout`` (ramp to zero over ``stop_time`` from the
        timeout), or a time that is not finite (zero at once). Clock fault (``clock_fault`` set): ``now``
        earlier than the previous call's, or a command stamped more than ``clock_tolerance`` in the future
        (that command stays refused); the velocity ramps to zero over ``stop_time`` of ``now``. The factor
        never rises before a fresh command.
        """
        previous = self._previous_now
        age = now - command_time
        if now >= previous and age >= -self.clock_tolerance and command_time != self._future_stamp:
            self._previous_now = now
            self.clock_fault = False
            if age <= self.timeout:  # fresh (NaN or inf fails the test)
                self._factor = 1.0
                return None
            if not math.isfinite(age):
                factor = 0.0
                if now == math.inf:
                    self._previous_now = previous  # keep a finite reference for the next tick
            elif self.stop_time <= 0.0:
                factor = 0.0
            else:
                factor = max(0.0, 1.0 - (age - self.timeout) / self.stop_time)
            if factor > self._factor:
                factor = self._factor
            self._factor = factor
            self._ramp_now = math.nan
            return factor
        if not math.isfinite(age):  # a time that is not finite: stale, stop at once
            if math.isfinite(now):
                self._previous_now = now
            self.clock_fault = False
            self._factor = 0.0
            self._ramp_now = math.nan
            return 0.0
        self.clock_fault = True
        self._previous_now = now
        if age < -self.clock_tolerance:
            self._future_stamp = command_time
        if not (now >= self._ramp_now):  # a new ramp, or the clock went back during one: restart from here
            self._ramp_now = now
            self._ramp_from = self._factor
        if self.stop_time <= 0.0:
            factor = 0.0
        else:
            factor = max(0.0, self._ramp_from - (now - self._ramp_now) / self.stop_time)
        self._factor = factor
        return factor


def _real_triple(command: object) -> tuple[float, float, float] | None:
    """Three Python floats from a sequence or array of 3 real numbers; None for anything else."""
    if isinstance(command, (list, tuple)):
        if len(command) != 3:
            return None
        for c in command:
            if not isinstance(c, _REAL_SCALARS) or type(c) is bool:
                return None
        try:
            return float(command[0]), float(command[1]), float(command[2])
        except (OverflowError, TypeError, ValueError):
            return None
    try:
        array = np.asarray(command)
        if array.dtype.kind not in _REAL_KINDS or array.shape != (3,):
            return None
        c0, c1, c2 = array.astype(np.float64).tolist()
    except Exception:  # an object whose conversion raises is an invalid command
        return None
    return c0, c1, c2


class LinearVelocityMapping:
    """u -> desired linear velocity (max ``max_speed`` m/s) in a chosen frame, orientation held or tracked."""

    def __init__(
        self,
        frame: LinearFrame = "world",
        *,
        max_speed: float = 0.15,
        deadzone: float = 0.05,
        timeout: float = 0.1,
        stop_time: float = 0.2,
        clock_tolerance: float = 0.005,
        orientation: OrientationMode = "hold",
        orientation_gain: float = 2.0,
        max_angular_speed: float = 0.5,
        reference_rotation: np.ndarray | None = None,
        orientation_reference: OrientationReference | None = None,
        orientation_feedforward: bool = True,
    ) -> None:
        if frame not in ("world", "tool", "cylinder"):
            raise InvalidParameterError(f"frame must be 'world', 'tool' or 'cylinder', got {frame!r}")
        if orientation not in ("hold", "reference", "track", "free"):
            raise InvalidParameterError(
                f"orientation must be 'hold', 'reference', 'track' or 'free', got {orientation!r}"
            )
        if orientation == "track" and orientation_reference is None:
            raise InvalidParameterError(
                "orientation='track' needs orientation_reference (an OrientationReference)"
            )
        if not (math.isfinite(orientation_gain) and orientation_gain >= 0.0):
            raise InvalidParameterError(f"orientation_gain must be >= 0 (1/s), got {orientation_gain}")
        if not (math.isfinite(max_angular_speed) and max_angular_speed > 0.0):
            raise InvalidParameterError(f"max_angular_speed must be > 0 rad/s, got {max_angular_speed}")
        self.frame = frame
        self.orientation = orientation
        self.orientation_gain = float(orientation_gain)
        self.max_angular_speed = float(max_angular_speed)
        self._conditioner = _CommandConditioner(max_speed, deadzone, timeout, stop_time, clock_tolerance)
        self.reference_rotation: np.ndarray | None = None
        if reference_rotation is not None:
            self.set_reference_rotation(reference_rotation)
        elif orientation == "reference":
            raise InvalidParameterError("orientation='reference' needs reference_rotation (3, 3)")
        self._reference_source: np.ndarray | None = None  # the array _reference_entries was read from
        self._reference_entries: list[list[float]] = []
        self.orientation_reference: OrientationReference | None = None
        self._tracked = np.eye(3)  # the tracked reference's rotation at this tick (written in place)
        self._tracked_phase = 0.0  # the last finite phase seen (used on a tick without one)
        self._tracked_previous: list[list[float]] | None = None  # the last tick's tracked rotation
        self._tracked_time = math.nan  # and its time (s)
        if not isinstance(orientation_feedforward, bool):
            raise InvalidParameterError(
                f"orientation_feedforward must be a bool, got {orientation_feedforward!r}"
            )
        self.orientation_feedforward = orientation_feedforward
        if orientation_reference is not None:
            self.set_orientation_reference(orientation_reference)

    @property
    def max_speed(self) -> float:
        return self._conditioner.max_speed

    @property
    def tracks_orientation(self) -> bool:
        """True when the mapping asks for an angular velocity (the QP then weights the angular task)."""
        return self.orientation != "free"

    def set_reference_rotation(self, rotation: np.ndarray) -> None:
        """Set the orientation (3, 3) to hold or follow (orthonormal, det +1 within 1e-6)."""
        rotation = np.array(rotation, dtype=np.float64)
        if rotation.shape != (3, 3) or not np.all(np.isfinite(rotation)):
            raise InvalidParameterError(
                f"reference rotation must be a finite (3, 3) array, got {rotation.shape}"
            )
        if np.abs(rotation @ rotation.T - np.eye(3)).max() > 1e-6 or np.linalg.det(rotation) < 0.0:
            raise InvalidParameterError("reference rotation must be orthonormal with determinant +1")
        rotation.flags.writeable = False  # its entries are cached per array: replace it, never edit it
        self.reference_rotation = rotation

    def set_orientation_reference(self, reference: OrientationReference) -> None:
        """Follow ``reference`` (an OrientationReference) in the "track" mode (the mode is not changed)."""
        if not isinstance(reference, OrientationReference):
            raise InvalidParameterError(
                f"orientation_reference must provide tool_axis (3,) and orientation_at(phase, rotation_out), "
                f"got {type(reference).__name__}"
            )
        probe = np.eye(3)
        half_angle = reference.orientation_at(0.0, probe)
        if not (np.all(np.isfinite(probe)) and math.isfinite(half_angle)):
            raise InvalidParameterError(
                "orientation_reference.orientation_at(0, R) wrote or returned non-finite values"
            )
        self.orientation_reference = reference
        self._tracked_previous = None  # no feed-forward across two references

    def reset_orientation(self) -> None:
        """Forget the held orientation; the next tick captures the current one."""
        if self.orientation == "hold":
            self.reference_rotation = None

    def reset(self) -> None:
        """Forget held orientation, the tracked reference's last tick, the last fresh command and the clock
        history."""
        self.reset_orientation()
        self._tracked_previous = None
        self._conditioner.last_fresh.fill(0.0)
        self._conditioner.reset_clock()

    def desired_twist(
        self,
        command: object,
        command_time: float,
        now: float,
        rotation: np.ndarray,
        tangent: np.ndarray | None,
        basis: np.ndarray | None,
        linear_out: np.ndarray,
        angular_out: np.ndarray,
        phase: float = math.nan,
    ) -> InputStatus:
        """Write the desired linear (3,) m/s and angular (3,) rad/s velocity, world frame.

        rotation: (3, 3) current end-effector rotation; tangent (3,) and basis (3, 2): the cylinder section
        frame at the end effector (needed by frame="cylinder"; if None there, the command is treated as
        invalid); phase: the end effector's phase on the cylinder (the "track" mode's; NaN: none this tick).
        """
        cond = self._conditioner
        if self.orientation == "track":
            self._track(rotation, phase, now, angular_out)
        else:
            self._angular(rotation, angular_out)
        stale = cond.stale_factor(command_time, now)
        if stale is not None:
            f = stale
            lf = cond.last_fresh
            linear_out[0] = f * lf[0]
            linear_out[1] = f * lf[1]
            linear_out[2] = f * lf[2]
            return InputStatus.CLOCK_FAULT if cond.clock_fault else InputStatus.STALE
        u = cond.condition(command)
        if u is None or (self.frame == "cylinder" and (tangent is None or basis is None)):
            linear_out.fill(0.0)
            cond.last_fresh.fill(0.0)
            return InputStatus.INVALID
        s = cond.max_speed
        u0, u1, u2 = u[0] * s, u[1] * s, u[2] * s
        if self.frame == "world":
            vx, vy, vz = u0, u1, u2
        elif self.frame == "tool":
            (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation.tolist()
            vx = r00 * u0 + r01 * u1 + r02 * u2
            vy = r10 * u0 + r11 * u1 + r12 * u2
            vz = r20 * u0 + r21 * u1 + r22 * u2
        else:
            t0, t1, t2 = tangent.tolist()
            (b00, b01), (b10, b11), (b20, b21) = basis.tolist()
            vx = t0 * u0 + b00 * u1 + b01 * u2
            vy = t1 * u0 + b10 * u1 + b11 * u2
            vz = t2 * u0 + b20 * u1 + b21 * u2
        linear_out[0] = vx
        linear_out[1] = vy
        linear_out[2] = vz
        lf = cond.last_fresh
        lf[0] = vx
        lf[1] = vy
        lf[2] = vz
        return InputStatus.OK

    def _track(self, rotation: np.ndarray, phase: float, now: float, angular_out: np.ndarray) -> None:
        """The "track" mode: the reference's rotation at ``phase`` (the last finite one if NaN), plus the
        reference's own angular velocity over the last tick (``orientation_feedforward``)."""
        if phase == phase and abs(phase) != math.inf:
            self._tracked_phase = phase
        try:
            self.orientation_reference.orientation_at(self._tracked_phase, self._tracked)  # type: ignore[union-attr]
            entries = self._tracked.tolist()
        except Exception:  # a failing reference: no angular command this tick (the tick never raises)
            angular_out.fill(0.0)
            self._tracked_previous = None
            return
        fx = fy = fz = 0.0
        previous = self._tracked_previous
        elapsed = now - self._tracked_time
        if previous is not None and 0.0 < elapsed <= _FEEDFORWARD_MAX_GAP:
            fx, fy, fz = _relative_log(entries, previous)
            inv = 1.0 / elapsed
            fx, fy, fz = fx * inv, fy * inv, fz * inv
        if self.orientation_feedforward:
            self._tracked_previous = entries
            self._tracked_time = now
        self._angular_error(entries, rotation.tolist(), angular_out, fx, fy, fz)

    def _angular(self, rotation: np.ndarray, angular_out: np.ndarray) -> None:
        if self.orientation == "free":
            angular_out.fill(0.0)
            return
        if self.reference_rotation is None:
            captured = np.array(rotation, dtype=np.float64)
            captured.flags.writeable = False  # its entries are cached per array: replace it, never edit it
            self.reference_rotation = captured
        reference = self.reference_rotation
        if reference is not self._reference_source:  # the held or followed orientation changed
            self._reference_source = reference
            self._reference_entries = reference.tolist()
        self._angular_error(self._reference_entries, rotation.tolist(), angular_out)

    def _angular_error(
        self,
        reference_entries: list[list[float]],
        rotation_entries: list[list[float]],
        angular_out: np.ndarray,
        fx: float = 0.0,
        fy: float = 0.0,
        fz: float = 0.0,
    ) -> None:
        """f + gain * log3(R_ref R^T), norm-limited, into angular_out (3,); zero if not finite."""
        ex, ey, ez = _relative_log(reference_entries, rotation_entries)
        k = self.orientation_gain
        wx, wy, wz = fx + k * ex, fy + k * ey, fz + k * ez
        norm = math.sqrt(wx * wx + wy * wy + wz * wz)
        if not norm <= self.max_angular_speed:
            if not math.isfinite(norm):  # a non-finite reference: no angular command
                angular_out.fill(0.0)
                return
            scale = self.max_angular_speed / norm
            wx, wy, wz = wx * scale, wy * scale, wz * scale
        angular_out[0] = wx
        angular_out[1] = wy
        angular_out[2] = wz


class AngularVelocityMapping:
    """u -> desired angular velocity (max ``max_speed`` rad/s), world or tool frame; zero linear velocity."""

    tracks_orientation = True

    def __init__(
        self,
        frame: Literal["world", "tool"] = "world",
        *,
        max_speed: float = 0.5,
        deadzone: float = 0.05,
        timeout: float = 0.1,
        stop_time: float = 0.2,
        clock_tolerance: float = 0.005,
    ) -> None:
        if frame not in ("world", "tool"):
            raise InvalidParameterError(f"frame must be 'world' or 'tool', got {frame!r}")
        self.frame = frame
        self._conditioner = _CommandConditioner(max_speed, deadzone, timeout, stop_time, clock_tolerance)

    @property
    def max_speed(self) -> float:
        return self._conditioner.max_speed

    def reset(self) -> None:
        """Forget the last fresh command and the clock history."""
        self._conditioner.last_fresh.fill(0.0)
        self._conditioner.reset_clock()

    def desired_twist(
        self,
        command: object,
        command_time: float,
        now: float,
        rotation: np.ndarray,
        tangent: np.ndarray | None,
        basis: np.ndarray | None,
        linear_out: np.ndarray,
        angular_out: np.ndarray,
        phase: float = math.nan,
    ) -> InputStatus:
        """Write linear (3,) = 0 and angular (3,) rad/s velocity (world frame); see LinearVelocityMapping
        (``phase`` is not used)."""
        cond = self._conditioner
        linear_out.fill(0.0)
        stale = cond.stale_factor(command_time, now)
        if stale is not None:
            lf = cond.last_fresh
            angular_out[0] = stale * lf[3]
            angular_out[1] = stale * lf[4]
            angular_out[2] = stale * lf[5]
            return InputStatus.CLOCK_FAULT if cond.clock_fault else InputStatus.STALE
        u = cond.condition(command)
        if u is None:
            angular_out.fill(0.0)
            cond.last_fresh.fill(0.0)
            return InputStatus.INVALID
        s = cond.max_speed
        u0, u1, u2 = u[0] * s, u[1] * s, u[2] * s
        if self.frame == "world":
            wx, wy, wz = u0, u1, u2
        else:
            r = rotation
            wx = float(r[0, 0]) * u0 + float(r[0, 1]) * u1 + float(r[0, 2]) * u2
            wy = float(r[1, 0]) * u0 + float(r[1, 1]) * u1 + float(r[1, 2]) * u2
            wz = float(r[2, 0]) * u0 + float(r[2, 1]) * u1 + float(r[2, 2]) * u2
        angular_out[0] = wx
        angular_out[1] = wy
        angular_out[2] = wz
        lf = cond.last_fresh
        lf[3] = wx
        lf[4] = wy
        lf[5] = wz
        return InputStatus.OK


InputMapping = LinearVelocityMapping | AngularVelocityMapping
