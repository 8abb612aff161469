"""Guards of Shared Control Template transitions: what a guard sees (:class:`TemplateContext`) and the usual
guards (:func:`phase_reached`, :func:`near_end`, :func:`time_in_state`, :func:`event`, :func:`grasp_holds`,
:func:`visits_at_least`) and their combinators (:func:`all_of`, :func:`any_of`). A guard is a plain callable
``guard(context) -> bool``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.skills import Skill

__all__ = [
    "Guard",
    "TemplateContext",
    "all_of",
    "any_of",
    "checked_name",
    "checked_number",
    "event",
    "grasp_holds",
    "near_end",
    "phase_reached",
    "stalled_for",
    "time_in_state",
    "visits_at_least",
]


@dataclass
class TemplateContext:
    """What guards see at a tick.

    time: s; time_in_state: s since the state was entered; phase, margin: of the end-effector's section in
    the active state's cylinder; ee_position: (3,) m; events: names raised by the user or the task (e.g. a
    button press, "grasped") since the state was entered; holding: the grasp sensor (True: the closed gripper
    holds the object, False: it closed on nothing, None: no verdict, e.g. the gripper is open); visits: how
    many times each state was entered since the template's reset (the initial state counts once);
    stalled_time: s the user has pushed in this state since its phase last progressed
    (:data:`~sctqp.templates.template.PROGRESS_PHASE`); time spent not pushing does not count, so a person
    who pauses, reads or rests is waited for (the whole time in the state when the caller cannot tell).
    """

    time: float
    time_in_state: float
    phase: float
    margin: float
    ee_position: np.ndarray
    events: frozenset[str] = frozenset()
    holding: bool | None = None
    visits: Mapping[str, int] = field(default_factory=dict)
    stalled_time: float = 0.0


Guard = Callable[[TemplateContext], bool]


def checked_name(what: str, value: object) -> str:
    """``value`` if it is a non-empty string, else InvalidParameterError naming ``what``."""
    if not (isinstance(value, str) and value):
        raise InvalidParameterError(f"{what} must be a non-empty string, got {value!r}")
    return value


def checked_number(what: str, value: object) -> float:
    """``value`` as a float if it is a finite real number (not a bool), else InvalidParameterError."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidParameterError(f"{what} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise InvalidParameterError(f"{what} must be finite, got {value!r}")
    return number


def phase_reached(phase: float) -> Guard:
    """Guard: the end-effector's section phase is at least ``phase`` (in [0, 1])."""
    phase = checked_number("phase", phase)
    if not 0.0 <= phase <= 1.0:
        raise InvalidParameterError(f"phase must be in [0, 1], got {phase!r}")
    return lambda context: context.phase >= phase


def near_end(skill: Skill, distance: float) -> Guard:
    """Guard: the end-effector is within ``distance`` m of the end of ``skill``'s directrix (its goal)."""
    if not isinstance(skill, Skill):
        raise InvalidParameterError(f"near_end needs a Skill, got {skill!r}")
    distance = checked_number("distance", distance)
    if distance <= 0.0:
        raise InvalidParameterError(f"distance must be > 0 m, got {distance!r}")

    def guard(context: TemplateContext) -> bool:
        goal = skill.cylinder.centers[-1]
        return float(np.linalg.norm(context.ee_position - goal)) <= distance

    return guard


def time_in_state(seconds: float) -> Guard:
    """Guard: the state has been active for at least ``seconds`` s."""
    seconds = checked_number("seconds", seconds)
    if seconds < 0.0:
        raise InvalidParameterError(f"seconds must be >= 0, got {seconds!r}")
    return lambda context: context.time_in_state >= seconds


def stalled_for(seconds: float) -> Guard:
    """Guard: the user has pushed for at least ``seconds`` s in this state without the phase progressing
    (:attr:`TemplateContext.stalled_time`): a time-out that idle time does not feed."""
    seconds = checked_number("seconds", seconds)
    if seconds < 0.0:
        raise InvalidParameterError(f"seconds must be >= 0, got {seconds!r}")
    return lambda context: context.stalled_time >= seconds


def event(name: str) -> Guard:
    """Guard: the event ``name`` was raised since the state was entered."""
    checked_name("event name", name)
    return lambda context: name in context.events


def grasp_holds(expected: bool = True) -> Guard:
    """Guard: the grasp sensor's verdict (:attr:`TemplateContext.holding`) is ``expected`` (True: the gripper
    holds the object; False: it closed on nothing). No verdict (None) never fires."""
    if not isinstance(expected, bool):
        raise InvalidParameterError(f"grasp_holds: expected must be a bool, got {expected!r}")
    return lambda context: context.holding is expected


def visits_at_least(state: str, count: int) -> Guard:
    """Guard: ``state`` was entered at least ``count`` times since the template's reset (a retry limit)."""
    checked_name("visits_at_least: state", state)
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise InvalidParameterError(f"visits_at_least: count must be an integer >= 1, got {count!r}")
    limit = int(count)
    return lambda context: context.visits.get(state, 0) >= limit


def _guard_arguments(combinator: str, guards: tuple[Guard, ...]) -> tuple[Guard, ...]:
    """The guards of ``combinator`` (all_of / any_of), checked: at least one, each callable."""
    if not guards:
        raise InvalidParameterError(f"{combinator} needs at least one guard")
    for guard in guards:
        if not callable(guard):
            raise InvalidParameterError(
                f"{combinator} takes guards, callable(context) -> bool; got {guard!r}"
            )
    return guards


def all_of(*guards: Guard) -> Guard:
    """Guard: every one of ``guards`` holds."""
    _guard_arguments("all_of", guards)
    return lambda context: all(guard(context) for guard in guards)


def any_of(*guards: Guard) -> Guard:
    """Guard: at least one of ``guards`` holds (e.g. a goal test or a time-out fallback)."""
    _guard_arguments("any_of", guards)
    return lambda context: any(guard(context) for guard in guards)
