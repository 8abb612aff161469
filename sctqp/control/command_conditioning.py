"""Command conditioning shared by the input mappings (:mod:`sctqp.control.input_mapping`).

:class:`CommandConditioner` validates a command (3 finite real numbers, else INVALID), clips each axis to
[-1, 1], applies the per-axis deadzone, limits the norm to 1, and decides staleness and clock faults (the
fraction of the last fresh velocity to send while ramping to zero). The rules are listed in
:mod:`sctqp.control.input_mapping`.
"""

from __future__ import annotations

import math

import numpy as np

from sctqp.errors import InvalidParameterError

__all__ = ["CommandConditioner"]

_REAL_SCALARS = (float, int, np.floating, np.integer)  # bool (an int subclass) is refused separately
_REAL_KINDS = frozenset("fiu")  # numpy dtype kinds accepted in a command array: float, signed, unsigned


class CommandConditioner:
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
