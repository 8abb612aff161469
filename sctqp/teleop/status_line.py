"""The terminal's one-line status: state, phase, level, status, hand position, real-time factor, misses."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Snapshot", "format_status"]


@dataclass
class Snapshot:
    """What the person sees at an instant (SI units, world frame).

    time: simulated s; state: the template state; phase, level: of the hand's section in the active tube;
    status: the tick's ControlStatus name; position: (3,) m, the hand; command: (3,) in [-1, 1] as sent by
    the person; gripper: "open" or "closed"; correction: "off", "placing" or "correcting"; width: m of path;
    preview_phase: the preview point's phase (NaN when off); real_time_factor: simulated / wall time;
    missed, ticks: deadlines missed and ticks run; message: the last event ("" when none); rate,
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
    rate: float = math.nan
    requested_rate: float = math.nan


def _axis_word(command: np.ndarray) -> str:
    names = ("x", "y", "z")
    words = [f"{'+' if value > 0 else '-'}{names[i]}" for i, value in enumerate(command) if abs(value) > 1e-9]
    return "".join(words) if words else "none"


def _lowered(snapshot: Snapshot) -> str:
    """E.g. " at 250 Hz" when the loop runs below the asked rate (the terminal said why), else ""."""
    if snapshot.rate < snapshot.requested_rate:
        return f" at {snapshot.rate:g} Hz"
    return ""


def format_status(snapshot: Snapshot, width: int = 160) -> str:
    """One line (at most ``width`` characters) describing ``snapshot``; ``missed`` is always shown."""
    p = snapshot.position
    correction = snapshot.correction
    if correction != "off" and math.isfinite(snapshot.preview_phase):
        correction = f"{correction}@{snapshot.preview_phase:.2f}"
    share = 100.0 * snapshot.missed / snapshot.ticks if snapshot.ticks else 0.0
    s = snapshot
    parts = [
        f"t {s.time:6.1f}s",
        s.state,
        f"phase {s.phase:4.2f} level {s.level:4.2f} {s.status}",
        f"rtf {s.real_time_factor:4.2f}",
        f"missed {s.missed} ({share:.1f}%){_lowered(s)}",
        f"hand x {p[0]:+.3f} y {p[1]:+.3f} z {p[2]:+.3f} m",
        f"cmd {_axis_word(s.command)}",
        f"grip {s.gripper}",
        f"corr {correction} w {s.width:.2f}",
    ]
    line = " | ".join(parts)
    if snapshot.message:
        line += f" | {snapshot.message}"
    return line[:width]
