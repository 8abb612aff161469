"""Input devices of the simulated users: how a wanted 3-D direction becomes a joystick's axes and buttons.

An interface is called once per tick as ``interface(view, wanted) -> DeviceOutput`` where ``wanted`` is the
intent's :class:`~sctqp.trials.view.UserOutput` (a world-frame direction (3,) in [-1, 1] and buttons). A
2-axis device sends its two axes as ``[x, y, 0]``; the trial maps them by the joystick mode shown in the view
("z" mode: the y axis means up/down), see :mod:`sctqp.trials.view`. A keyboard sends each axis as 0 or
+-1, through the live program's key handling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.study.impairments import as_float, check_rng, clip_unit
from sctqp.trials.keys import MOVE_KEY, KeyboardInput
from sctqp.trials.view import PersonView, UserOutput

__all__ = ["DeviceOutput", "KeyboardInterface", "ThreeAxisJoystick", "TwoAxisJoystick"]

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


class KeyboardInterface:
    """A person at the keyboard of ``sctqp teleop``: each axis 0 or +-1 through the live program's own key
    handling (:class:`~sctqp.trials.keys.KeyboardInput`), fed with the presses a terminal would report.

    The person holds the key of each axis whose wanted value reaches ``press_at`` (kept while it stays above
    ``release_at``), at most ``max_keys`` keys (1 or 2, drawn per person; a second key only for an axis at
    least half as wanted as the first), the largest first, a held key kept until another axis is wanted twice
    as much; pressing a new key takes a finger move drawn in
    ``key_gap`` s, and a change of the displayed state a reading pause drawn in ``reading_pause`` s with no
    key held. The terminal reports a new press at once and, after the keyboard's repeat delay (drawn in
    ``repeat_delay`` s, per person), repeats only the key pressed last at ``repeat_rate`` Hz; a press of
    another key (or the gripper's "g") ends the repeats of the one before, as terminals do, and the person,
    seeing that axis stop, presses its key again. Motor impairments act on the wanted direction before it is
    turned into keys (``motor_on_intent``).
    """

    n_axes = 3
    mode_switches = 0
    motor_on_intent = True

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        press_at: float = 0.2,
        release_at: float = 0.1,
        key_gap: tuple[float, float] = (0.1, 0.3),
        reading_pause: tuple[float, float] = (0.5, 2.0),
        repeat_delay: tuple[float, float] = (0.25, 0.66),
        repeat_rate: tuple[float, float] = (25.0, 33.0),
    ) -> None:
        check_rng(rng)
        if not (0.0 < release_at <= press_at <= 1.0):
            raise InvalidParameterError(
                f"press_at and release_at must satisfy 0 < release_at <= press_at <= 1, got {press_at}, "
                f"{release_at}"
            )
        for name, (low, high) in (
            ("key_gap", key_gap),
            ("reading_pause", reading_pause),
            ("repeat_delay", repeat_delay),
            ("repeat_rate", repeat_rate),
        ):
            if not (math.isfinite(low) and math.isfinite(high) and 0.0 <= low <= high):
                raise InvalidParameterError(
                    f"{name} must be (low, high) with 0 <= low <= high, got {(low, high)}"
                )
        if repeat_rate[0] <= 0.0:
            raise InvalidParameterError(f"repeat_rate must be > 0 Hz, got {repeat_rate}")
        self.rng = rng
        self.press_at = float(press_at)
        self.release_at = float(release_at)
        self.key_gap = key_gap
        self.reading_pause = reading_pause
        self.max_keys = int(rng.integers(1, 3))
        self.repeat_delay = float(rng.uniform(*repeat_delay))
        self.repeat_period = 1.0 / float(rng.uniform(*repeat_rate))
        self.keyboard = KeyboardInput()
        self._held: dict[str, int] = {}  # key -> its axis, in press order
        self._repeating: tuple[str, float] | None = None  # the key that repeats and its press time (s)
        self._last_time = -math.inf
        self._busy_until = -math.inf
        self._state: str | None = None

    def _wanted_keys(self, command: np.ndarray) -> list[tuple[str, int]]:
        held_axes = {axis: key for key, axis in self._held.items()}
        # a held key keeps its place until another axis is wanted twice as much (no dithering between keys)
        order = sorted(range(3), key=lambda i: -abs(float(command[i])) * (2.0 if i in held_axes else 1.0))
        largest = abs(float(command[order[0]]))
        keys: list[tuple[str, int]] = []
        for rank, axis in enumerate(order[: self.max_keys]):
            value = float(command[axis])
            key = MOVE_KEY[(axis, 1 if value > 0.0 else -1)] if value != 0.0 else ""
            threshold = self.release_at if held_axes.get(axis) == key else self.press_at
            if abs(value) >= threshold and (rank == 0 or abs(value) >= 0.5 * largest):
                keys.append((key, axis))
        return keys

    def _press(self, key: str, t: float) -> None:
        self.keyboard.feed([key], t)
        self._repeating = (key, t)

    def _repeats(self, t: float) -> None:
        """Feed the repeats of the repeating key in (last call, t]."""
        if self._repeating is None:
            return
        key, pressed = self._repeating
        first = pressed + self.repeat_delay
        start = max(self._last_time, pressed)
        k = 0 if start < first else math.floor((start - first) / self.repeat_period) + 1
        while (when := first + k * self.repeat_period) <= t:
            if when > start:
                self.keyboard.feed([key], when)
            k += 1

    def __call__(self, view: PersonView, wanted: UserOutput) -> DeviceOutput:
        t = as_float(view.time)
        if not math.isfinite(t) or wanted.command is None:
            return DeviceOutput(None, wanted.buttons, held=False)
        self._repeats(t)
        for key in [k for k in self._held if not self.keyboard.hold.held(k, t)]:
            del self._held[key]  # its repeats stopped (another key was pressed): the person presses it again
        if view.state is not None and view.state != self._state:
            if self._state is not None:  # the screen changed: stop and read it
                self._held.clear()
                self._repeating = None
                self._busy_until = t + float(self.rng.uniform(*self.reading_pause))
            self._state = view.state
        command = clip_unit(np.asarray(wanted.command, dtype=np.float64))
        wanted_keys = self._wanted_keys(command) if np.isfinite(command).all() else []
        for key in [k for k in self._held if (k, self._held[k]) not in wanted_keys]:
            del self._held[key]  # the finger lifts: the terminal's repeats stop, the program notices later
            if self._repeating is not None and self._repeating[0] == key:
                self._repeating = None
        if t >= self._busy_until:
            for key, axis in wanted_keys:
                if key not in self._held:
                    self._held[key] = axis
                    self._press(key, t)
                    self._busy_until = t + float(self.rng.uniform(*self.key_gap))
                    break
        if wanted.buttons:  # a press of "g" (or another action key) ends the repeats of the held key
            self._repeating = None
        self._last_time = t
        return DeviceOutput(self.keyboard.intent([], t).axes, wanted.buttons)
