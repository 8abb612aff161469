"""Keyboard input from a terminal: raw mode, non-blocking reads, key names from raw bytes, the key help.

What the keys mean and how a held key is told from its repeats (:class:`KeyHold`, :class:`KeyboardInput`)
live in :mod:`sctqp.trials.keys`, shared with the study's simulated keyboard user, and are re-exported here.
"""

from __future__ import annotations

import contextlib
import io
import os
import select
import sys
import termios

from sctqp.errors import InvalidParameterError
from sctqp.trials.keys import ACTION_KEYS, AXIS_KEYS, PREVIEW_KEYS, Intent, KeyboardInput, KeyHold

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
