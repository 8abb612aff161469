"""Input mappings: user command u in [-1, 1]^3 -> desired end-effector twist (world frame).

Command conditioning (all mappings; :class:`~sctqp.control.command_conditioning.CommandConditioner`):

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
"cylinder" (u[0] along the directrix tangent t(s), u[1:3] along the section basis columns B(s)), "path"
(u in world axes, but a command within ``path_angle`` degrees of the tangent t(s), or of -t(s), moves along
the path at the command's speed: "forward" becomes progress along the skill, as per-state input mappings
allow; between ``path_angle`` and ``path_angle + path_blend`` the motion turns back linearly in angle to the
world direction, beyond it the command is the world one; without a tangent this tick, the world one).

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

from sctqp.control.command_conditioning import CommandConditioner
from sctqp.control.protocols import OrientationReference
from sctqp.control.rotations import relative_log, rotation_log
from sctqp.control.status import InputStatus
from sctqp.errors import InvalidParameterError

__all__ = [
    "AngularVelocityMapping",
    "InputMapping",
    "LinearFrame",
    "LinearVelocityMapping",
    "OrientationMode",
    "rotation_log",  # moved to sctqp.control.rotations; re-exported here
]

LinearFrame = Literal["world", "tool", "cylinder", "path"]
OrientationMode = Literal["hold", "reference", "track", "free"]


_FEEDFORWARD_MAX_GAP = 0.1  # s: the tracked reference's rate is not taken over a longer gap between ticks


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
        path_angle: float = 45.0,
        path_blend: float = 30.0,
    ) -> None:
        if frame not in ("world", "tool", "cylinder", "path"):
            raise InvalidParameterError(f"frame must be 'world', 'tool', 'cylinder' or 'path', got {frame!r}")
        for name, value in (("path_angle", path_angle), ("path_blend", path_blend)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InvalidParameterError(f"{name} must be a finite number of degrees, got {value!r}")
        if not (0.0 <= path_angle and 0.0 < path_blend and path_angle + path_blend <= 90.0):
            raise InvalidParameterError(
                f"path_angle and path_blend must satisfy 0 <= path_angle, 0 < path_blend and "
                f"path_angle + path_blend <= 90 degrees, got {path_angle} and {path_blend}"
            )
        #: The "path" frame's full-progress cone and blend (rad).
        self.path_angle = math.radians(path_angle)
        self.path_blend = math.radians(path_blend)
        self._path_end = self.path_angle + self.path_blend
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
        self._conditioner = CommandConditioner(max_speed, deadzone, timeout, stop_time, clock_tolerance)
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
        if self.frame == "world" or (self.frame == "path" and tangent is None):
            vx, vy, vz = u0, u1, u2
        elif self.frame == "path":
            vx, vy, vz = self._along_path(u0, u1, u2, tangent)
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

    def _along_path(self, u0: float, u1: float, u2: float, tangent: np.ndarray) -> tuple[float, float, float]:
        """The "path" frame: the world velocity (u0, u1, u2) m/s turned onto the unit tangent (3,) (the
        cylinder query's, unit by construction) when it points within the cone around +-t (see the module
        docstring)."""
        speed = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        if speed == 0.0:
            return u0, u1, u2
        t0, t1, t2 = tangent.tolist()
        along = (u0 * t0 + u1 * t1 + u2 * t2) / speed
        angle = math.acos(min(1.0, abs(along)))
        weight = min(1.0, max(0.0, (self._path_end - angle) / self.path_blend))
        if weight == 0.0:
            return u0, u1, u2
        progress = math.copysign(weight * speed, along)
        keep = 1.0 - weight
        return keep * u0 + progress * t0, keep * u1 + progress * t1, keep * u2 + progress * t2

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
            fx, fy, fz = relative_log(entries, previous)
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
        ex, ey, ez = relative_log(reference_entries, rotation_entries)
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
        self._conditioner = CommandConditioner(max_speed, deadzone, timeout, stop_time, clock_tolerance)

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
