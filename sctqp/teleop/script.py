"""Inputs of a live session that need no terminal: none (the arm holds) and a key script (timed keys).

A key script (``--input script:FILE``) is UTF-8 text, one key a line::

    # TIME KEY [HOLD]: at TIME s of session time press KEY; a move or preview key is held HOLD s
    0.5  w  2.0      # forward for 2 s
    3.0  g           # the gripper key, once
    4.0  space       # stop (a key name: space, esc, up, down, left, right, or the key itself)
    6.0  q           # quit

Keys are those of the key map (:data:`sctqp.teleop.keyboard.AXIS_KEYS`, ``PREVIEW_KEYS``, ``ACTION_KEYS``);
times are session time (the simulated clock, paced to the wall clock), so a script drives the same ticks on
every run. Text after ``#`` is a comment. Presses fire in order, at the first input poll at or after their
time; of two held keys on one axis the one listed later wins; ``space`` (stop) ends the holds before it.
After its last line the script holds the arm (the session goes on until ``q``, ``--duration`` or a signal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sctqp.errors import InvalidFileError
from sctqp.teleop.keyboard import ACTION_KEYS, AXIS_KEYS, PREVIEW_KEYS, Intent
from sctqp.teleop.sources import source_problem

__all__ = ["MAX_SCRIPT_BYTES", "KeyScript", "ScriptedInput", "read_key_script"]

#: A key script may have at most this many bytes.
MAX_SCRIPT_BYTES = 1_000_000
_NAMED = {"space": " ", "esc": "esc", "ctrl-c": "ctrl-c"}
_HELD = {**AXIS_KEYS, **PREVIEW_KEYS}


@dataclass(frozen=True)
class KeyPress:
    """One line of a script: ``key`` pressed at ``time`` s, held ``hold`` s (0: one press)."""

    time: float
    key: str
    hold: float = 0.0


@dataclass(frozen=True)
class KeyScript:
    """The presses of a key script, in time order (stable: lines at the same time keep their order)."""

    presses: tuple[KeyPress, ...]


def _key(word: str) -> str | None:
    key = _NAMED.get(word.lower(), word.lower())
    return key if key in _HELD or key in ACTION_KEYS else None


def _number(text: str, where: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InvalidFileError(f"{where}: {what} {text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and value >= 0.0):
        raise InvalidFileError(f"{where}: {what} {text!r} must be a finite number of seconds >= 0")
    return value


def parse_key_script(text: str, name: str) -> KeyScript:
    """The presses of script ``text`` (``name`` in messages).

    Raises:
        InvalidFileError: a line that is not ``TIME KEY [HOLD]`` (file:line, the line, what is allowed).
    """
    presses: list[KeyPress] = []
    keys = ", ".join(sorted({*_HELD, *ACTION_KEYS} - {" "})) + ", space"
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        where = f"{name}:{number}"
        words = line.split()
        if len(words) not in (2, 3):
            raise InvalidFileError(f"{where}: {line!r} is not 'TIME KEY [HOLD]' (e.g. '0.5 w 2.0')")
        time = _number(words[0], where, "time")
        key = _key(words[1])
        if key is None:
            raise InvalidFileError(f"{where}: {words[1]!r} is not a key; keys: {keys}")
        hold = 0.0
        if len(words) == 3:
            if key not in _HELD:
                raise InvalidFileError(f"{where}: {words[1]!r} acts once per press; only move keys are held")
            hold = _number(words[2], where, "hold")
        presses.append(KeyPress(time, key, hold))
    presses.sort(key=lambda press: press.time)
    return KeyScript(tuple(presses))


def read_key_script(path: Path) -> KeyScript:
    """The key script in file ``path`` (a regular UTF-8 file of at most :data:`MAX_SCRIPT_BYTES`).

    Raises:
        InvalidFileError: one line naming the file and the problem (missing, a directory, a FIFO..., too
            large, not UTF-8, a bad line).
    """
    problem = source_problem(path, "key script")
    if problem is not None:
        raise InvalidFileError(problem)
    try:
        data = path.read_bytes()[: MAX_SCRIPT_BYTES + 1]
    except OSError as error:
        raise InvalidFileError(f"{path}: cannot be read ({error.strerror})") from None
    if len(data) > MAX_SCRIPT_BYTES:
        raise InvalidFileError(f"{path}: more than the {MAX_SCRIPT_BYTES} bytes a key script may have")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise InvalidFileError(f"{path}: not UTF-8 text ({error.reason} at byte {error.start})") from None
    return parse_key_script(text, str(path))


class ScriptedInput:
    """The intents of a :class:`KeyScript` over session time (``None`` script: no device, the arm holds)."""

    def __init__(self, script: KeyScript | None = None) -> None:
        self.presses = () if script is None else script.presses
        self._next = 0
        self._stopped = -math.inf  # s, the last "stop" (space): it ends the holds pressed before it

    @property
    def finished(self) -> bool:
        """Every press has fired."""
        return self._next >= len(self.presses)

    def intent(self, now: float) -> Intent:
        """The intent at session time ``now`` s: the actions of the presses due since the last call and the
        axes (preview) of the keys held now."""
        actions = []
        while self._next < len(self.presses) and self.presses[self._next].time <= now:
            key = self.presses[self._next].key
            if key in ACTION_KEYS:
                actions.append(ACTION_KEYS[key])
                if ACTION_KEYS[key] == "stop":
                    self._stopped = self.presses[self._next].time
            self._next += 1
        axes = np.zeros(3)
        preview = 0.0
        for press in self.presses[: self._next]:
            if press.hold > 0.0 and self._stopped <= press.time <= now < press.time + press.hold:
                if press.key in AXIS_KEYS:
                    axis, sign = AXIS_KEYS[press.key]
                    axes[axis] = sign
                else:
                    preview = PREVIEW_KEYS[press.key]
        return Intent(axes=axes, preview=preview, actions=actions)
