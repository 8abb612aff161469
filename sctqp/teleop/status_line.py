"""The terminal's status block, redrawn in place: what to do (the guidance), the last event, and one line of
numbers (state, gripper, command, phase, level, status, real-time factor, missed deadlines, hand position).

Every line fits the terminal's width: the guidance is written to fit 80 columns, the event is cut, and the
numbers line drops its least needed fields first (the hand position, then phase/level/status...); the
missed deadlines are always shown.
"""

from __future__ import annotations

import io
import math
import os
import shutil
import sys
from dataclasses import dataclass, replace
from typing import TextIO

import numpy as np

__all__ = ["GUIDANCE_MARK", "Snapshot", "StatusScreen", "format_status", "status_lines", "terminal_width"]

#: The guidance line starts with this mark.
GUIDANCE_MARK = "> "
#: Columns of a status line in a log or pipe (not a terminal: nothing wraps); COLUMNS, when set, instead.
LOG_COLUMNS = 200
MIN_WIDTH = 40


@dataclass
class Snapshot:
    """What the person sees at an instant (SI units, world frame).

    time: simulated s; state: the template state; phase, level: of the hand's section in the active tube;
    status: the tick's ControlStatus name; position: (3,) m, the hand; command: (3,) in [-1, 1] as sent by
    the person; gripper: "open" or "closed"; correction: "off", "placing" or "correcting"; width: m of path;
    preview_phase: the preview point's phase (NaN when off); real_time_factor: simulated / wall time;
    missed, ticks: deadlines missed and ticks run; message: the last event ("" when none); guidance: what
    the assistance does and what the person does next (:func:`sctqp.teleop.guidance.guidance`); rate,
    requested_rate: Hz the loop runs at and was asked for (the rate check may lower it; NaN: not known).
    """

    time: float
    state: str
    phase: float
    level: float
    status: str
    position: np.ndarray
    command: np.ndarray
    gripper: str
    correction: str
    width: float
    preview_phase: float
    real_time_factor: float
    missed: int
    ticks: int
    message: str = ""
    guidance: str = ""
    rate: float = math.nan
    requested_rate: float = math.nan


def _axis_word(command: np.ndarray) -> str:
    names = ("x", "y", "z")
    words = [f"{'+' if value > 0 else '-'}{names[i]}" for i, value in enumerate(command) if abs(value) > 1e-9]
    return "".join(words) if words else "none"


def _cut(text: str, width: int) -> str:
    """``text`` within ``width`` characters ("..." ends a cut one)."""
    return text if len(text) <= width else text[: max(width - 3, 0)] + "..."


def _lowered(snapshot: Snapshot) -> str:
    """E.g. " at 250 Hz" when the loop runs below the asked rate (the terminal said why), else ""."""
    if snapshot.rate < snapshot.requested_rate:
        return f" at {snapshot.rate:g} Hz"
    return ""


def format_status(snapshot: Snapshot, width: int = 160) -> str:
    """The numbers line (at most ``width`` characters) of ``snapshot``: the fields that fit, the least needed
    dropped first; ``missed`` is always shown; the last event follows when there is room."""
    p = snapshot.position
    s = snapshot
    correction = s.correction
    if correction != "off" and math.isfinite(s.preview_phase):
        correction = f"{correction}@{s.preview_phase:.2f}"
    share = 100.0 * s.missed / s.ticks if s.ticks else 0.0
    # (priority: lower is kept longer, text), in display order
    fields = [
        (3, f"t {s.time:6.1f}s"),
        (1, s.state),
        (2, f"grip {s.gripper}"),
        (2, f"cmd {_axis_word(s.command)}"),
        (4, f"phase {s.phase:4.2f} level {s.level:4.2f} {s.status}"),
        (0, f"rtf {s.real_time_factor:4.2f} missed {s.missed} ({share:.1f}%){_lowered(s)}"),
        (3 if s.correction != "off" else 5, f"corr {correction} w {s.width:.2f}"),
        (6, f"hand x {p[0]:+.3f} y {p[1]:+.3f} z {p[2]:+.3f} m"),
    ]
    while len(fields) > 1 and len(" | ".join(text for _, text in fields)) > width:
        worst = max(range(len(fields)), key=lambda i: (fields[i][0], i))
        del fields[worst]
    line = " | ".join(text for _, text in fields)
    room = width - len(line) - 3
    if s.message and room >= 20:
        line += " | " + _cut(s.message, room)
    return _cut(line, width)


def status_lines(snapshot: Snapshot, width: int = 119) -> list[str]:
    """The status block of ``snapshot``, three lines of at most ``width`` characters: the guidance, the last
    event, the numbers (:func:`format_status` without the event)."""
    width = max(width, MIN_WIDTH)
    guidance = _cut(GUIDANCE_MARK + (snapshot.guidance or "-"), width)
    event = _cut(f"  last: {snapshot.message}", width) if snapshot.message else ""
    numbers = format_status(_without_message(snapshot), width)
    return [guidance, event, numbers]


def _without_message(snapshot: Snapshot) -> Snapshot:
    return replace(snapshot, message="")


def terminal_width(out: TextIO | None = None) -> int:
    """The columns a status line may use on ``out`` (default stdout): one less than its terminal's (the
    last column wraps in some terminals); not a terminal (a log, a pipe) or one that reports no width (a
    fresh pty: 0 columns): COLUMNS, else :data:`LOG_COLUMNS`."""
    stream = sys.stdout if out is None else out
    try:
        columns = os.get_terminal_size(stream.fileno()).columns
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        columns = 0
    if columns <= 0:
        columns = shutil.get_terminal_size((LOG_COLUMNS + 1, 24)).columns
    return max(columns - 1, MIN_WIDTH)


class StatusScreen:
    """Draws the status block on ``out`` and redraws it in place (carriage return, cursor up, erase line);
    the cursor stays at the end of the block's last line. Lines end with \\r\\n (raw mode)."""

    def __init__(self, out: TextIO, width: int | None = None) -> None:
        self.out = out
        self.width = width
        self._drawn = 0

    def draw(self, snapshot: Snapshot, *, final: bool = False) -> None:
        """Draw ``snapshot``'s block over the last one; ``final``: leave the cursor below it."""
        width = self.width if self.width is not None else terminal_width(self.out)
        lines = status_lines(snapshot, width)
        up = f"\x1b[{self._drawn - 1}A" if self._drawn > 1 else ""
        text = "\r" + up + "\r\n".join(line + "\x1b[K" for line in lines)
        self._drawn = len(lines)
        if final:
            text += "\r\n"
            self._drawn = 0
        self.out.write(text)
        self.out.flush()
