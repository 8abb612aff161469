"""Shared Control Templates (SCT): a task as a sequence of states, each with its own mapping and cylinder.

A :class:`TemplateState` owns an input mapping (how the joystick maps to end-effector velocity), a
:class:`~sctqp.skill.Skill` (whose cylinder is the state's active constraint), an optional gripper action
taken on entry, and transitions. A :class:`Transition` fires when its guard holds on the current
:class:`TemplateContext`; guards are plain callables, and :func:`phase_reached`, :func:`near_end`,
:func:`time_in_state` and :func:`event` build the usual ones (combine them with :func:`all_of`).
:class:`SharedControlTemplate` checks the guards of the active state every tick and, on a transition, swaps
the controller's cylinder and mapping (see :meth:`SharedControlTemplate.attach`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.skill import Skill

__all__ = [
    "SharedControlTemplate",
    "TemplateContext",
    "TemplateState",
    "Transition",
    "all_of",
    "event",
    "near_end",
    "phase_reached",
    "time_in_state",
]


@dataclass
class TemplateContext:
    """What guards see at a tick.

    time: s; time_in_state: s since the state was entered; phase, margin: of the end-effector's section in
    the active state's cylinder; ee_position: (3,) m; events: names raised by the user or the task (e.g. a
    button press, "grasped") since the state was entered.
    """

    time: float
    time_in_state: float
    phase: float
    margin: float
    ee_position: np.ndarray
    events: frozenset[str] = frozenset()


Guard = Callable[[TemplateContext], bool]


@dataclass(frozen=True)
class Transition:
    """Go to state ``target`` when ``guard(context)`` is true; ``description`` names the condition."""

    target: str
    guard: Guard
    description: str = ""


@dataclass
class TemplateState:
    """One SCT state: input mapping, active constraint (the skill's cylinder), gripper action, transitions.

    ``mapping`` is a :mod:`sctqp.control.input_mapping` object; ``gripper`` is "open", "close" or None (leave
    it); ``transitions`` are checked in order, the first whose guard holds wins.
    """

    name: str
    skill: Skill
    mapping: Any
    transitions: Sequence[Transition] = ()
    gripper: Literal["open", "close"] | None = None


def phase_reached(phase: float) -> Guard:
    """Guard: the end-effector's section phase is at least ``phase`` (in [0, 1])."""
    if not (math.isfinite(phase) and 0.0 <= phase <= 1.0):
        raise InvalidParameterError(f"phase must be in [0, 1], got {phase!r}")
    return lambda context: context.phase >= phase


def near_end(skill: Skill, distance: float) -> Guard:
    """Guard: the end-effector is within ``distance`` m of the end of ``skill``'s directrix (its goal)."""
    if not (math.isfinite(distance) and distance > 0.0):
        raise InvalidParameterError(f"distance must be > 0 m, got {distance!r}")

    def guard(context: TemplateContext) -> bool:
        goal = skill.cylinder.centers[-1]
        return float(np.linalg.norm(context.ee_position - goal)) <= distance

    return guard


def time_in_state(seconds: float) -> Guard:
    """Guard: the state has been active for at least ``seconds`` s."""
    if not (math.isfinite(seconds) and seconds >= 0.0):
        raise InvalidParameterError(f"seconds must be >= 0, got {seconds!r}")
    return lambda context: context.time_in_state >= seconds


def event(name: str) -> Guard:
    """Guard: the event ``name`` was raised since the state was entered."""
    return lambda context: name in context.events


def all_of(*guards: Guard) -> Guard:
    """Guard: every one of ``guards`` holds."""
    if not guards:
        raise InvalidParameterError("all_of needs at least one guard")
    return lambda context: all(guard(context) for guard in guards)


@dataclass
class StateChange:
    """A logged transition: at ``time`` s from state ``source`` to ``target`` because of ``reason``."""

    time: float
    source: str
    target: str
    reason: str


@dataclass
class SharedControlTemplate:
    """A state machine over :class:`TemplateState` objects, starting at ``initial``.

    Raises:
        InvalidParameterError: duplicate state names, an unknown initial state or transition target.
    """

    states: Sequence[TemplateState]
    initial: str
    history: list[StateChange] = field(default_factory=list)

    def __post_init__(self) -> None:
        names = [state.name for state in self.states]
        if not names:
            raise InvalidParameterError("a template needs at least one state")
        duplicates = sorted({name for name in names if names.count(name) > 1})
        if duplicates:
            raise InvalidParameterError(f"state names must be unique; repeated: {duplicates}")
        self._by_name = {state.name: state for state in self.states}
        if self.initial not in self._by_name:
            raise InvalidParameterError(f"initial state {self.initial!r} is not one of {names}")
        for state in self.states:
            for transition in state.transitions:
                if transition.target not in self._by_name:
                    raise InvalidParameterError(
                        f"state {state.name!r} has a transition to unknown state {transition.target!r}; "
                        f"states are {names}"
                    )
        self._controller: Any = None
        self.reset()

    def reset(self, time: float = 0.0) -> None:
        """Back to the initial state at ``time`` s; clears the events and the history."""
        self.active = self._by_name[self.initial]
        self.entered_at = float(time)
        self.events: set[str] = set()
        self.history.clear()
        self._pending_gripper: str | None = self.active.gripper
        if self._controller is not None:
            self._apply(self._controller)

    @property
    def state_names(self) -> list[str]:
        """The states' names, in the order given."""
        return [state.name for state in self.states]

    def attach(self, controller: Any) -> None:
        """Let the template drive ``controller`` (``set_cylinder``, ``set_mapping``, ``reset``)."""
        self._controller = controller
        self._apply(controller)

    def _apply(self, controller: Any) -> None:
        controller.set_cylinder(self.active.skill.cylinder)
        controller.set_mapping(self.active.mapping)
        controller.reset()

    def raise_event(self, name: str) -> None:
        """Record an event (e.g. a button press) for the guards of the active state."""
        self.events.add(str(name))

    def take_gripper_action(self) -> str | None:
        """The gripper action of the last entered state, once ("open", "close" or None)."""
        action, self._pending_gripper = self._pending_gripper, None
        return action

    def update(self, time: float, phase: float, margin: float, ee_position: np.ndarray) -> StateChange | None:
        """Check the active state's transitions; on one that fires, switch state and return the change.

        Args:
            time: s; phase, margin: of the end-effector's section in the active cylinder; ee_position: (3,) m.
        """
        context = TemplateContext(
            time=time,
            time_in_state=time - self.entered_at,
            phase=phase,
            margin=margin,
            ee_position=ee_position,
            events=frozenset(self.events),
        )
        for transition in self.active.transitions:
            if transition.guard(context):
                change = StateChange(time, self.active.name, transition.target, transition.description)
                self.active = self._by_name[transition.target]
                self.entered_at = time
                self.events.clear()
                self._pending_gripper = self.active.gripper
                self.history.append(change)
                if self._controller is not None:
                    self._apply(self._controller)
                return change
        return None
