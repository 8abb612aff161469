"""What keys mean to a trial: axis, preview and action keys, and hold-to-move from press reports.

A terminal reports key presses, never releases: a held key arrives once, then (after the keyboard's repeat
delay, typically 0.25-0.66 s) repeatedly at its repeat rate (typically 25-33 Hz), and only the key pressed
last repeats. :class:`KeyHold` treats a key as held while its repeats keep arriving: for ``initial_timeout``
s after the first press (covering the repeat delay), then for ``repeat_timeout`` s after each repeat. A held
key moves like a text cursor: one step of ``step_time`` s at the press, then, once it repeats, continuously
(so a tap moves the hand 1.5 cm at 0.15 m/s, not the 8 cm of a whole repeat delay).
:class:`KeyboardInput` turns press reports into an :class:`Intent` (pressing the opposite key of an axis
releases the first one). The live keyboard (:mod:`sctqp.teleop.keyboard`) and the study's simulated keyboard
user (:class:`sctqp.study.interfaces.KeyboardInterface`) share them, so both move the arm the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sctqp.errors import InvalidParameterError

__all__ = ["ACTION_KEYS", "AXIS_KEYS", "MOVE_KEY", "PREVIEW_KEYS", "Intent", "KeyHold", "KeyboardInput"]

#: Held keys that move the arm (or, while correcting, deform the skill): key -> (axis, sign), world frame.
AXIS_KEYS: dict[str, tuple[int, float]] = {
    "w": (0, 1.0),
    "s": (0, -1.0),
    "up": (0, 1.0),
    "down": (0, -1.0),
    "a": (1, 1.0),
    "d": (1, -1.0),
    "left": (1, 1.0),
    "right": (1, -1.0),
    "r": (2, 1.0),
    "f": (2, -1.0),
}
#: The first key of :data:`AXIS_KEYS` for each (axis, sign): the key a person presses to move that way.
MOVE_KEY: dict[tuple[int, int], str] = {}
for _key, (_axis, _sign) in AXIS_KEYS.items():
    MOVE_KEY.setdefault((_axis, int(_sign)), _key)
del _key, _axis, _sign
#: Held keys that move the preview point along the skill: key -> sign of the phase change.
PREVIEW_KEYS: dict[str, float] = {",": -1.0, ".": 1.0}
#: Keys that trigger an action once per press (repeats of a held key are ignored).
ACTION_KEYS: dict[str, str] = {
    "g": "gripper",
    "c": "correct",
    "[": "narrower",
    "]": "wider",
    "b": "previous_state",
    "n": "next_state",
    "x": "reset",
    " ": "stop",
    "q": "quit",
    "esc": "quit",
    "ctrl-c": "quit",
}


@dataclass
class KeyHold:
    """Which keys count as held, from press reports alone (times in s on any monotonic clock).

    A key is held from its first press for ``initial_timeout`` s; once it repeats (pressed again while
    held), for ``repeat_timeout`` s after its last repeat. :meth:`press` returns True for a new press (not a
    repeat), which action keys use to fire once per press. A held key moves (:meth:`moving`) for
    ``step_time`` s after its first press, then while it repeats.
    """

    initial_timeout: float = 0.55
    repeat_timeout: float = 0.15
    step_time: float = 0.1
    _last: dict[str, float] = field(default_factory=dict, init=False, repr=False)
    _repeating: dict[str, bool] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("initial_timeout", "repeat_timeout", "step_time"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0.0:
                raise InvalidParameterError(f"{name} must be a duration > 0 s, got {value!r}")
        if self.step_time > self.initial_timeout:
            raise InvalidParameterError(
                f"step_time must be at most initial_timeout ({self.initial_timeout} s), got {self.step_time}"
            )

    def press(self, key: str, now: float) -> bool:
        """Report a press (or repeat) of ``key`` at ``now``; True when it is a new press."""
        repeat = self.held(key, now)
        self._repeating[key] = repeat
        self._last[key] = now
        return not repeat

    def release(self, key: str) -> None:
        """Forget ``key`` (e.g. its opposite was pressed, or "stop")."""
        self._last.pop(key, None)
        self._repeating.pop(key, None)

    def release_all(self) -> None:
        self._last.clear()
        self._repeating.clear()

    def held(self, key: str, now: float) -> bool:
        """True while ``key`` counts as held at ``now``."""
        last = self._last.get(key)
        if last is None:
            return False
        timeout = self.repeat_timeout if self._repeating.get(key, False) else self.initial_timeout
        return now - last <= timeout

    def held_keys(self, now: float) -> list[str]:
        return [key for key in self._last if self.held(key, now)]

    def moving(self, key: str, now: float) -> bool:
        """True while ``key`` moves the arm at ``now``: within ``step_time`` s of its first press, or held
        on its repeats."""
        last = self._last.get(key)
        if last is None:
            return False
        if self._repeating.get(key, False):
            return now - last <= self.repeat_timeout
        return now - last <= self.step_time


@dataclass
class Intent:
    """What the person asks for at a poll: axes (3,) in [-1, 1] (world x, y, z), preview in [-1, 1]
    (phase direction of the preview point), and the actions triggered since the last poll, in order."""

    axes: np.ndarray
    preview: float = 0.0
    actions: list[str] = field(default_factory=list)


class KeyboardInput:
    """Turns key reports into :class:`Intent`: held axis and preview keys, once-per-press action keys."""

    def __init__(self, hold: KeyHold | None = None) -> None:
        self.hold = hold if hold is not None else KeyHold()

    def feed(self, keys: list[str], now: float) -> list[str]:
        """Take the keys read at ``now`` (s); returns the actions of new presses, in order."""
        actions = []
        for key in keys:
            new = self.hold.press(key, now)
            if key in AXIS_KEYS:
                axis, sign = AXIS_KEYS[key]
                for other, (other_axis, other_sign) in AXIS_KEYS.items():
                    if other_axis == axis and other_sign != sign:
                        self.hold.release(other)
            elif key in PREVIEW_KEYS:
                for other in PREVIEW_KEYS:
                    if other != key:
                        self.hold.release(other)
            elif key in ACTION_KEYS and new:
                action = ACTION_KEYS[key]
                if action == "stop":
                    self.hold.release_all()
                actions.append(action)
        return actions

    def intent(self, keys: list[str], now: float) -> Intent:
        """The intent after the keys read at ``now``: the actions of new presses and the held axes."""
        actions = self.feed(keys, now)
        axes = np.zeros(3)
        preview = 0.0
        for key in self.hold.held_keys(now):
            if not self.hold.moving(key, now):
                continue  # between the press's step and the first repeat
            if key in AXIS_KEYS:
                axis, sign = AXIS_KEYS[key]
                axes[axis] = sign
            elif key in PREVIEW_KEYS:
                preview = PREVIEW_KEYS[key]
        return Intent(axes=axes, preview=preview, actions=actions)
