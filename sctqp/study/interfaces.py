"""Input devices of the simulated users: how a wanted 3-D direction becomes a joystick's axes and buttons.

An interface is called once per tick as ``interface(view, wanted) -> DeviceOutput`` where ``wanted`` is the
intent's :class:`~sctqp.trials.view.UserOutput` (a world-frame direction (3,) in [-1, 1] and buttons). A
2-axis device sends its two axes as ``[x, y, 0]``; the trial maps them by the joystick mode shown in the view
("z" mode: the y axis means up/down), see :mod:`sctqp.trials.view`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.study.impairments import as_float, check_rng, clip_unit
from sctqp.trials.view import PersonView, UserOutput

__all__ = ["DeviceOutput", "ThreeAxisJoystick", "TwoAxisJoystick"]

_ZERO = np.zeros(3)


@dataclass(frozen=True)
class DeviceOutput:
    """The device at one tick: axes (3,) in [-1, 1] (None: no new sample), buttons pressed, and whether the
    hand is on the stick (False while a mode switch is being made: the motor impairments then add nothing)."""

    axes: np.ndarray | None
    buttons: frozenset[str] = frozenset()
    held: bool = True


class ThreeAxisJoystick:
    """A 3-axis joystick: the wanted world-frame direction is sent as it is (no modes)."""

    n_axes = 3
    mode_switches = 0

    def __call__(self, view: PersonView, wanted: UserOutput) -> DeviceOutput:
        if wanted.command is None:
            return DeviceOutput(None, wanted.buttons, held=False)
        command = wanted.command
        if type(command) is np.ndarray and command.dtype == np.float64:
            return DeviceOutput(clip_unit(command), wanted.buttons)
        return DeviceOutput(np.clip(command, -1.0, 1.0), wanted.buttons)


class TwoAxisJoystick:
    """A 2-axis joystick with an "xy" and a "z" mode switched by the "mode" button.

    The user switches only when the wanted direction lies mostly in the other mode: from "xy" to "z" when
    ``|w_z| > switch_ratio * |w_xy|`` and ``|w_z| >= min_magnitude`` (and symmetrically), so that the band
    between the two ratios is a hysteresis. A switch is a "mode" press followed by a pause drawn uniformly in
    ``switch_time`` (s, seeded by ``rng``) during which the stick is left at rest. Axes sent: "xy" mode
    ``[w_x, w_y, 0]``, "z" mode ``[0, w_z, 0]``. ``mode_switches`` counts the presses.

    Outside a switch's pause the mode is read from ``view.joystick_mode`` when it is "xy" or "z" (so a press
    the trial did not honour is noticed); otherwise (a view without a 2-axis mode, e.g. a bare simulation) the
    device keeps track of its own mode, starting at ``initial_mode``.
    """

    n_axes = 2

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        switch_time: tuple[float, float] = (0.5, 1.0),
        switch_ratio: float = 2.0,
        min_magnitude: float = 0.05,
        initial_mode: str = "xy",
    ) -> None:
        check_rng(rng)
        low, high = (float(v) for v in switch_time)
        if not (math.isfinite(low) and math.isfinite(high) and 0.0 <= low <= high):
            raise InvalidParameterError(
                f"switch_time must be (low, high) s with 0 <= low <= high, got {switch_time}"
            )
        if not (math.isfinite(switch_ratio) and switch_ratio >= 1.0):
            raise InvalidParameterError(f"switch_ratio must be a finite value >= 1, got {switch_ratio}")
        if not (math.isfinite(min_magnitude) and 0.0 <= min_magnitude <= 1.0):
            raise InvalidParameterError(f"min_magnitude must be in [0, 1], got {min_magnitude}")
        if initial_mode not in ("xy", "z"):
            raise InvalidParameterError(f"initial_mode must be 'xy' or 'z', got {initial_mode!r}")
        self.rng = rng
        self.switch_time = (low, high)
        self.switch_ratio = float(switch_ratio)
        self.min_magnitude = float(min_magnitude)
        self.mode_switches = 0
        #: Total time spent switching modes (s).
        self.switching_time = 0.0
        self._own_mode = initial_mode
        self._busy_until = -math.inf

    def _mode(self, view: PersonView) -> str:
        if view.joystick_mode in ("xy", "z"):
            # After a switch's pause the display shows the mode in force (a lost press shows the old one).
            self._own_mode = view.joystick_mode
        return self._own_mode

    def _wants_other_mode(self, mode: str, wanted: np.ndarray) -> bool:
        horizontal = math.hypot(float(wanted[0]), float(wanted[1]))
        vertical = abs(float(wanted[2]))
        if mode == "xy":
            return vertical >= self.min_magnitude and vertical > self.switch_ratio * horizontal
        return horizontal >= self.min_magnitude and horizontal > self.switch_ratio * vertical

    def __call__(self, view: PersonView, wanted: UserOutput) -> DeviceOutput:
        t = as_float(view.time)
        if not math.isfinite(t):
            return DeviceOutput(None, wanted.buttons, held=False)
        if t < self._busy_until:
            return DeviceOutput(_ZERO.copy(), wanted.buttons, held=False)
        mode = self._mode(view)
        if wanted.command is None:
            return DeviceOutput(None, wanted.buttons, held=False)
        command = clip_unit(np.asarray(wanted.command, dtype=np.float64))
        if not np.isfinite(command).all():
            return DeviceOutput(None, wanted.buttons, held=False)
        if self._wants_other_mode(mode, command):
            pause = float(self.rng.uniform(*self.switch_time))
            self._busy_until = t + pause
            self.switching_time += pause
            self.mode_switches += 1
            self._own_mode = "z" if mode == "xy" else "xy"
            return DeviceOutput(_ZERO.copy(), wanted.buttons | {"mode"}, held=False)
        if mode == "xy":
            return DeviceOutput(np.array([command[0], command[1], 0.0]), wanted.buttons)
        return DeviceOutput(np.array([0.0, command[2], 0.0]), wanted.buttons)
