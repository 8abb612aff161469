"""Keyboard input from a terminal: raw mode, non-blocking reads, hold-to-move with key-repeat handled.

A terminal reports key presses, never releases: a held key arrives once, then (after the keyboard's repeat
delay, typically 0.25-0.6 s) repeatedly at its repeat rate. :class:`KeyHold` treats a key as held while its
repeats keep arriving: for ``initial_timeout`` s after the first press (covering the repeat delay), then for
``repeat_timeout`` s after each repeat. Pressing the opposite key of an axis releases the first one.
"""

from __future__ import annotations

import contextlib
import io
import os
import select
import sys
import termios
from dataclasses import dataclass, field

import numpy as np

from sctqp.errors import InvalidParameterError

__all__ = [
    "ACTION_KEYS",
    "AXIS_KEYS",
    "KEY_HELP",
    "PREVIEW_KEYS",
    "Intent",
    "KeyHold",
    "KeyboardInput",
    "RawTerminal",
    "parse_keys",
    "terminal_problem",
]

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
KEY_HELP = (
    "keys: hold w/s or up/down = +x/-x (forward/back), a/d or left/right = +y/-y, r/f = +z/-z (up/down); "
    "space stop\n"
    "      g gripper open/close | c correction: off -> place (hold , . to move the preview point) -> "
    "correct (move keys deform the skill) -> off\n"
    "      [ ] correction width narrower/wider | b/n previous/next state | x reset | q, Esc or Ctrl-C quit\n"
    "      (an action key acts once per press: a second press within 0.55 s counts as its key-repeat)"
)

_ESCAPES = {
    b"\x1b[A": "up",
    b"\x1b[B": "down",
    b"\x1b[C": "right",
    b"\x1b[D": "left",
    b"\x1bOA": "up",
    b"\x1bOB": "down",
    b"\x1bOC": "right",
    b"\x1bOD": "left",
}


def parse_keys(data: bytes) -> list[str]:
    """Split raw terminal bytes into key names: printable characters as themselves (lower case), arrow keys
    as "up"/"down"/"left"/"right", a lone ESC as "esc", Ctrl-C as "ctrl-c"; other escape sequences and control
    bytes are dropped."""
    keys: list[str] = []
    i = 0
    while i < len(data):
        byte = data[i : i + 1]
        if byte == b"\x1b":
            chunk = data[i : i + 3]
            if chunk in _ESCAPES:
                keys.append(_ESCAPES[chunk])
                i += 3
                continue
            if i + 1 < len(data) and data[i + 1 : i + 2] in (b"[", b"O"):
                # an unknown sequence: skip to its final byte (0x40-0x7e)
                j = i + 2
                while j < len(data) and not 0x40 <= data[j] <= 0x7E:
                    j += 1
                i = j + 1
                continue
            keys.append("esc")
            i += 1
            continue
        if byte == b"\x03":
            keys.append("ctrl-c")
        elif 0x20 <= data[i] < 0x7F:
            keys.append(byte.decode("ascii").lower())
        i += 1
    return keys


@dataclass
class KeyHold:
    """Which keys count as held, from press reports alone (times in s on any monotonic clock).

    A key is held from its first press for ``initial_timeout`` s; once it repeats (pressed again while
    held), for ``repeat_timeout`` s after its last repeat. :meth:`press` returns True for a new press (not a
    repeat), which action keys use to fire once per press.
    """

    initial_timeout: float = 0.55
    repeat_timeout: float = 0.15
    _last: dict[str, float] = field(default_factory=dict, init=False, repr=False)
    _repeating: dict[str, bool] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("initial_timeout", "repeat_timeout"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0.0:
                raise InvalidParameterError(f"{name} must be a duration > 0 s, got {value!r}")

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


def terminal_problem(fd: int | None = None) -> str | None:
    """Why the terminal on ``fd`` (default stdin) cannot give keys, in one line; None when it can.

    It cannot when ``fd`` is not a terminal, or when this process is not in the terminal's foreground process
    group (run in the background, e.g. by ``timeout``, which runs its command in a background group): raw
    mode or a read from there would stop the process (SIGTTOU, SIGTTIN).
    """
    try:
        fd = sys.stdin.fileno() if fd is None else fd
    except (AttributeError, ValueError, io.UnsupportedOperation):  # closed, or replaced by a pseudo-file
        return "stdin is not a terminal"
    if not os.isatty(fd):
        return "stdin is not a terminal"
    try:
        foreground = os.tcgetpgrp(fd)
    except OSError:  # not this process's controlling terminal: no job control, nothing stops the process
        return None
    if foreground != os.getpgrp():
        return (
            "this process runs in the background of its terminal (e.g. under timeout: use "
            "'timeout --foreground')"
        )
    return None


class RawTerminal:
    """Context manager: the terminal on ``fd`` in raw mode (no echo, no line buffering, no signals: Ctrl-C
    arrives as a key) with output processing kept; restored on exit, whatever ends the block.

    Raises:
        InvalidParameterError: ``fd`` is not a terminal.
    """

    def __init__(self, fd: int | None = None) -> None:
        self.fd = sys.stdin.fileno() if fd is None else fd
        if not os.isatty(self.fd):
            raise InvalidParameterError(
                "keyboard input needs a terminal: stdin is not a TTY (run it in a terminal, "
                "or use --input gamepad)"
            )
        self._saved: list | None = None

    def __enter__(self) -> RawTerminal:
        self._saved = termios.tcgetattr(self.fd)
        mode = termios.tcgetattr(self.fd)
        mode[0] &= ~(termios.BRKINT | termios.ICRNL | termios.INPCK | termios.ISTRIP | termios.IXON)
        mode[3] &= ~(termios.ECHO | termios.ICANON | termios.IEXTEN | termios.ISIG)
        mode[6][termios.VMIN] = 0
        mode[6][termios.VTIME] = 0
        termios.tcsetattr(self.fd, termios.TCSAFLUSH, mode)
        sys.stdout.write("\x1b[?25l")  # hide the cursor
        sys.stdout.flush()
        return self

    def restore(self) -> None:
        """Put the terminal back as it was (idempotent)."""
        if self._saved is not None:
            with contextlib.suppress(termios.error, OSError):
                termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None
            sys.stdout.write("\x1b[?25h\n")
            sys.stdout.flush()

    def __exit__(self, *exc: object) -> None:
        self.restore()

    def read(self) -> bytes:
        """All bytes available now (b"" when none); never blocks."""
        chunks = []
        while select.select([self.fd], [], [], 0.0)[0]:
            chunk = os.read(self.fd, 1024)
            if not chunk:
                break
            chunks.append(chunk)
        return b"".join(chunks)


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
            if key in AXIS_KEYS:
                axis, sign = AXIS_KEYS[key]
                axes[axis] = sign
            elif key in PREVIEW_KEYS:
                preview = PREVIEW_KEYS[key]
        return Intent(axes=axes, preview=preview, actions=actions)
