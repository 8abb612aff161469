"""The devices and arguments of a live session: which inputs are read (the terminal's keys, a gamepad, a key
script, none), whether the terminal can be used, and the one-line problems of the arguments.

:func:`devices` never touches the terminal when the input does not need it (none, a key script, a gamepad
without a usable terminal); keyboard input from a terminal this process does not have in the foreground (under
``timeout``, or ``cmd &``) is refused in one line instead of stopping the process (SIGTTOU, SIGTTIN).
"""

from __future__ import annotations

import math
from pathlib import Path

from sctqp.errors import InvalidParameterError
from sctqp.teleop.gamepad import GamepadInput, open_gamepad
from sctqp.teleop.keyboard import Intent, KeyboardInput, RawTerminal, parse_keys, terminal_problem
from sctqp.teleop.local_meshcat_server import host_problem
from sctqp.teleop.script import ScriptedInput, read_key_script

__all__ = ["INPUT_DEVICES", "SCRIPT_PREFIX", "Inputs", "argument_problem", "devices"]

#: Input devices; a key script is ``script:FILE`` (:mod:`sctqp.teleop.script`).
INPUT_DEVICES = ("keyboard", "gamepad", "none")
SCRIPT_PREFIX = "script:"


def argument_problem(input_device: str, control_rate: float, duration: float | None, host: str) -> str | None:
    """What is wrong with the arguments of :func:`~sctqp.teleop.run.run_teleop`, in one line (None:
    nothing)."""
    if input_device not in INPUT_DEVICES and not input_device.startswith(SCRIPT_PREFIX):
        return (
            f"--input must be one of {', '.join(INPUT_DEVICES)} or {SCRIPT_PREFIX}FILE, got {input_device!r}"
        )
    if duration is not None and (
        isinstance(duration, bool)
        or not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0)
    ):
        return f"--duration must be a number of seconds > 0, got {duration!r}"
    if isinstance(control_rate, bool) or not (
        isinstance(control_rate, (int, float)) and math.isfinite(control_rate) and 0 < control_rate <= 1000
    ):
        return f"control rate must be in (0, 1000] Hz and divide 1000 Hz, got {control_rate!r}"
    if abs(1000.0 / control_rate - round(1000.0 / control_rate)) > 1e-9:
        return f"control rate must divide the 1000 Hz physics rate (1000, 500, 250...), got {control_rate!r}"
    return host_problem(host)


class Inputs:
    """The session's devices, read at each poll: the terminal's keys (raw mode), a gamepad, a key script.

    Held keys win over the script's and the stick's axes; every device's actions count, in that order."""

    def __init__(
        self, terminal: RawTerminal | None, gamepad: GamepadInput | None, script: ScriptedInput | None
    ) -> None:
        self.terminal = terminal
        self.gamepad = gamepad
        self.script = script
        self.keyboard = KeyboardInput()

    def read(self, now: float, session_time: float) -> Intent:
        """The intent at ``now`` s of wall time since the start and ``session_time`` s of session time."""
        keys = parse_keys(self.terminal.read()) if self.terminal is not None else []
        intent = self.keyboard.intent(keys, now)
        for other in (
            self.script.intent(session_time) if self.script is not None else None,
            self.gamepad.poll() if self.gamepad is not None else None,
        ):
            if other is not None:
                axes = intent.axes if intent.axes.any() else other.axes
                preview = intent.preview if intent.preview else other.preview
                intent = Intent(axes, preview, intent.actions + other.actions)
        return intent


def devices(input_device: str) -> tuple[GamepadInput | None, ScriptedInput | None, bool]:
    """(gamepad, script, whether the terminal's keys are read) for ``input_device``.

    Raises:
        SctqpError: no gamepad, a bad key script, or keyboard input without a usable terminal (one line).
    """
    if input_device.startswith(SCRIPT_PREFIX):
        return None, ScriptedInput(read_key_script(Path(input_device[len(SCRIPT_PREFIX) :]))), False
    if input_device == "none":
        return None, None, False
    problem = terminal_problem()
    if input_device == "keyboard" and problem is not None:
        raise InvalidParameterError(
            f"keyboard input needs this terminal, but {problem}; use --input none (the arm holds) or "
            f"--input {SCRIPT_PREFIX}FILE (timed keys) instead"
        )
    gamepad = open_gamepad() if input_device == "gamepad" else None
    return gamepad, None, problem is None
