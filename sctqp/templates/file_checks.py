"""The checks of a template file's contents (:mod:`sctqp.templates.files`), before anything is built: guard
nesting (on the text, before parsing, and on entry to every level, without recursion), guards' and mappings'
numbers within their physical bounds. Every failure is an :class:`~sctqp.errors.InvalidFileError` of one line
naming the file and the place. The bounds and why: docs/decisions/0105-template-file-bounds.md.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from sctqp.errors import InvalidFileError

__all__ = [
    "MAX_ANGULAR_SPEED",
    "MAX_GUARD_DEPTH",
    "MAX_INPUT_TIME",
    "MAX_LINEAR_SPEED",
    "MAX_NEAR_END",
    "MAX_ORIENTATION_GAIN",
    "MAX_STATE_TIME",
    "MAX_TOML_NESTING",
    "check_guard",
    "check_mapping",
    "check_nesting",
    "check_number",
    "fail",
    "guard_states",
]

MAX_GUARD_DEPTH = 16
"""Deepest nesting of all_of / any_of in a guard."""
MAX_TOML_NESTING = 2 * MAX_GUARD_DEPTH + 8
"""Deepest nesting of brackets ([ and {) in a template's text: a guard at MAX_GUARD_DEPTH written inline in
inline states and transitions, with room to spare (checked before parsing: tomllib recurses per level)."""
MAX_LINEAR_SPEED = 2.0
"""Largest linear ``max_speed`` of a mapping (m/s): above the fastest modelled arm's Cartesian limit (the
Panda's 1.7 m/s); a larger value is a typo or a unit error (mm/s). ISO 10218-1's reduced speed, 0.25 m/s, is
the reference for work beside a person (the pick uses 0.15); it is not enforced."""
MAX_ANGULAR_SPEED = 3.0
"""Largest angular speed of a mapping (rad/s; ``max_speed`` of an angular mapping, ``max_angular_speed``):
above the Panda's 2.5 rad/s."""
MAX_INPUT_TIME = 1.0
"""Largest ``timeout``, ``stop_time`` and ``clock_tolerance`` of a mapping (s): a lost input keeps the arm
moving on its last command for timeout + stop_time."""
MAX_ORIENTATION_GAIN = 100.0
"""Largest ``orientation_gain`` of a linear mapping (1/s): half the discrete stability limit (gain dt < 2) at
the slowest control rate the project runs (100 Hz)."""
MAX_STATE_TIME = 3600.0
"""Largest ``time_in_state`` (s): an hour, longer than any session; a larger value never fires."""
MAX_NEAR_END = 2.0
"""Largest ``near_end`` distance (m): more than the diameter of any modelled arm's reach (under 1 m), so a
larger value holds everywhere."""

_GUARD_KEYS = (
    "phase_reached",
    "near_end",
    "time_in_state",
    "stalled_for",
    "event",
    "grasp_holds",
    "visits_at_least",
    "all_of",
    "any_of",
)
#: a file's numeric mapping options: (minimum, maximum, unit, whether the minimum itself is allowed)
_COMMAND_NUMBERS = {
    "deadzone": (0.0, 1.0, "of a unit command; below 1", True),
    "timeout": (0.0, MAX_INPUT_TIME, "s", False),
    "stop_time": (0.0, MAX_INPUT_TIME, "s", True),
    "clock_tolerance": (0.0, MAX_INPUT_TIME, "s", True),
}
_MAPPING_NUMBERS: dict[str, dict[str, tuple[float, float, str, bool]]] = {
    "linear": {
        "max_speed": (0.0, MAX_LINEAR_SPEED, "m/s", False),
        "max_angular_speed": (0.0, MAX_ANGULAR_SPEED, "rad/s", False),
        "orientation_gain": (0.0, MAX_ORIENTATION_GAIN, "1/s", True),
        "path_angle": (0.0, 90.0, "degrees", True),
        "path_blend": (0.0, 90.0, "degrees", False),
        **_COMMAND_NUMBERS,
    },
    "angular": {"max_speed": (0.0, MAX_ANGULAR_SPEED, "rad/s", False), **_COMMAND_NUMBERS},
}
#: guards taking a number: (minimum, maximum, unit, whether the minimum itself is allowed)
_GUARD_NUMBERS = {
    "phase_reached": (0.0, 1.0, "a phase", True),
    "near_end": (0.0, MAX_NEAR_END, "m", False),
    "time_in_state": (0.0, MAX_STATE_TIME, "s", True),
    "stalled_for": (0.0, MAX_STATE_TIME, "s", True),
}
# the TOML tokens that matter for bracket depth: string openers, comments, brackets
_BRACKETS = re.compile(r"\"\"\"|'''|[\"'#\[\]{}]")
_BASIC_END = re.compile(r'(?:\\.|[^"\\\n])*"')
_MULTILINE_BASIC_END = re.compile(r'(?:\\.|[^\\])*?"""', re.DOTALL)


def fail(where: str, message: str) -> InvalidFileError:
    """The one-line error ``where: message`` (whitespace runs in the message folded to one space)."""
    return InvalidFileError(f"{where}: {' '.join(message.split())}")


def check_number(where: str, what: str, value: Any, bounds: tuple[float, float, str, bool]) -> None:
    """``value`` is a finite real number (not a bool) within ``bounds`` (minimum, maximum, unit, whether the
    minimum itself is allowed)."""
    low, high, unit, closed = bounds
    allowed = f"a number in {'[' if closed else '('}{low:g}, {high:g}] ({unit})"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(where, f"{what} takes {allowed}, got {value!r:.60}")
    inside = (low <= value if closed else low < value) and value <= high  # NaN fails both
    if not inside:
        raise fail(where, f"{what} takes {allowed}, got {value!r:.60}")


def check_guard(where: str, guard: Any, depth: int = 0) -> None:
    """A guard as written in a file; its nesting depth is checked on entry to every level, and the levels are
    walked with an explicit stack (no recursion)."""
    pending = [(guard, depth)]
    while pending:
        guard, depth = pending.pop()
        if depth > MAX_GUARD_DEPTH:
            raise fail(where, f"guard nested deeper than {MAX_GUARD_DEPTH} levels")
        if not (isinstance(guard, Mapping) and len(guard) == 1):
            raise fail(
                where,
                f"a guard is a table with exactly one of the keys {', '.join(_GUARD_KEYS)}; "
                f"got {guard!r:.80}",
            )
        ((key, value),) = guard.items()
        if key not in _GUARD_KEYS:
            raise fail(where, f"unknown guard {key!r:.40}; allowed: {', '.join(_GUARD_KEYS)}")
        if key in ("all_of", "any_of"):
            if not (isinstance(value, (list, tuple)) and value):
                raise fail(where, f"{key} takes a non-empty list of guards, got {value!r:.60}")
            pending.extend((inner, depth + 1) for inner in reversed(value))  # in order, depth first
        elif key == "event":
            if not (isinstance(value, str) and value):
                raise fail(where, f"event takes a non-empty name, got {value!r:.60}")
        elif key == "grasp_holds":
            if not isinstance(value, bool):
                raise fail(where, f"grasp_holds takes true or false, got {value!r:.60}")
        elif key == "visits_at_least":
            if not (
                isinstance(value, Mapping)
                and set(value) == {"state", "count"}
                and isinstance(value["state"], str)
                and value["state"]
                and isinstance(value["count"], int)
                and not isinstance(value["count"], bool)
                and value["count"] >= 1
            ):
                raise fail(
                    where,
                    f"visits_at_least takes {{ state = name, count = integer >= 1 }}, got {value!r:.60}",
                )
        else:
            check_number(where, key, value, _GUARD_NUMBERS[key])


def guard_states(guard: Mapping[str, Any]) -> list[str]:
    """The states a checked guard names (its visits_at_least guards), in order."""
    names = []
    pending = [guard]
    while pending:
        ((key, value),) = pending.pop().items()
        if key in ("all_of", "any_of"):
            pending.extend(reversed(value))
        elif key == "visits_at_least":
            names.append(value["state"])
    return names


def check_mapping(where: str, mapping: Any) -> None:
    """A mapping table: its type, and its numeric options within their bounds."""
    if not (isinstance(mapping, Mapping) and mapping.get("type") in _MAPPING_NUMBERS):
        raise fail(where, f"mapping must be a table with type = 'linear' or 'angular', got {mapping!r:.80}")
    numbers = _MAPPING_NUMBERS[mapping["type"]]
    for key, value in mapping.items():
        if key in numbers:
            check_number(where, f"mapping {key}", value, numbers[key])


def check_nesting(where: str, text: str) -> None:
    """Brackets in ``text`` (outside strings and comments) nest at most MAX_TOML_NESTING deep: checked on the
    text, before tomllib (which recurses per level) sees it. An unterminated string ends the scan (tomllib
    then refuses the text)."""
    depth = 0
    position = 0
    while (match := _BRACKETS.search(text, position)) is not None:
        token, position = match.group(), match.end()
        if token in "[{":
            depth += 1
            if depth > MAX_TOML_NESTING:
                line = text.count("\n", 0, match.start()) + 1
                raise fail(
                    where,
                    f"line {line}: brackets nested more than {MAX_TOML_NESTING} deep; guards nest at most "
                    f"{MAX_GUARD_DEPTH} levels of all_of / any_of",
                )
        elif token in "]}":
            depth = max(0, depth - 1)
        elif token == "#":
            position = text.find("\n", position)
        elif token in ('"""', "'''"):
            if token == "'''":
                close = text.find("'''", position)
                position = -1 if close < 0 else close + 3
            else:
                rest = _MULTILINE_BASIC_END.match(text, position)
                position = -1 if rest is None else rest.end()
            while 0 <= position < len(text) and text[position] == token[0]:  # up to 2 quotes end the string
                position += 1
        elif token == '"':
            rest = _BASIC_END.match(text, position)
            position = -1 if rest is None else rest.end()
        else:  # a literal string, one line
            close = text.find("'", position)
            position = -1 if close < 0 else close + 1
        if position < 0:
            return
