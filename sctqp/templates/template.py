"""The Shared Control Template: a state machine over :class:`~sctqp.templates.states.TemplateState` objects
that checks the active state's guards every tick and, on a transition, swaps the controller's cylinder,
input mapping and orientation-cone reference (:meth:`SharedControlTemplate.attach`).

No state need deadlock: :func:`~sctqp.templates.guards.any_of` combines a guard with a time-out fallback, a
state's ``back`` names the state :meth:`SharedControlTemplate.step_back` returns to, a ``holds`` state
ignores the user's commands so the arm holds, and a ``user_gripper`` state puts the gripper on the user's
button. :meth:`SharedControlTemplate.untimed_states` lists the states that time alone cannot leave.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sctqp.control.constraints.orientation_cone import OrientationCone
from sctqp.errors import InvalidParameterError
from sctqp.templates.guards import TemplateContext, checked_name, checked_number
from sctqp.templates.states import GripperAction, TemplateController, TemplateState

__all__ = ["PROGRESS_PHASE", "SharedControlTemplate", "StateChange"]

#: The phase must rise this much above its best in the state to count as progress (it resets the stalled
#: time; smaller rises, such as the jitter of an arm pushed against the tube's wall, do not).
PROGRESS_PHASE = 1e-3


@dataclass
class StateChange:
    """A logged transition: at ``time`` s from state ``source`` to ``target`` because of ``reason``."""

    time: float
    source: str
    target: str
    reason: str


class SharedControlTemplate:
    """A state machine over :class:`TemplateState` objects, starting at ``initial``.

    Validated once, here: at least one state, unique names, a known initial state, every transition's target
    a known state.

    Attributes:
        states: the states, in the order given (a tuple). initial: the initial state's name.
        active: the current state; entered_at: s, when it was entered; events: names raised since then.
        history: the state changes since the last :meth:`reset`.

    Raises:
        InvalidParameterError: no states, an element that is not a TemplateState, duplicate names, an unknown
            initial state or transition target (the message lists the states).
    """

    def __init__(self, states: Sequence[TemplateState], initial: str) -> None:
        if isinstance(states, (str, bytes)) or not isinstance(states, Sequence):
            raise InvalidParameterError(f"states must be a sequence of TemplateState, got {states!r}")
        states = tuple(states)
        if not states:
            raise InvalidParameterError("a template needs at least one state, got none")
        for state in states:
            if not isinstance(state, TemplateState):
                raise InvalidParameterError(f"states must be TemplateState objects, got {state!r}")
        names = [state.name for state in states]
        duplicates = sorted({name for name in names if names.count(name) > 1})
        if duplicates:
            raise InvalidParameterError(f"state names must be unique; repeated: {duplicates}")
        by_name = {state.name: state for state in states}
        if initial not in by_name:
            raise InvalidParameterError(f"initial state {initial!r} is not one of {names}")
        for state in states:
            for transition in state.transitions:
                if transition.target not in by_name:
                    raise InvalidParameterError(
                        f"state {state.name!r} has a transition to unknown state {transition.target!r}; "
                        f"states are {names}"
                    )
            if state.back is not None and state.back not in by_name:
                raise InvalidParameterError(
                    f"state {state.name!r} steps back to unknown state {state.back!r}; states are {names}"
                )
        self.states: tuple[TemplateState, ...] = states
        self.initial: str = initial
        self._by_name = by_name
        self._controller: TemplateController | None = None
        self._cone: OrientationCone | None = None
        self.history: list[StateChange] = []
        self.active: TemplateState = by_name[initial]
        self.entered_at = 0.0
        self._stalled = 0.0  # s pushed since the phase last progressed, in this state
        self._best_phase = -math.inf
        self._last_update = 0.0
        self.events: set[str] = set()
        self.visits: dict[str, int] = {}
        self._pending_gripper: GripperAction | None = None
        self.reset()

    def reset(self, time: float = 0.0) -> None:
        """Back to the initial state at ``time`` s; clears the events and the history."""
        self.active = self._by_name[self.initial]
        self.entered_at = checked_number("time", time)
        self._restart_clocks(self.entered_at)
        self.events.clear()
        self.history.clear()
        self.visits = {self.initial: 1}
        self._pending_gripper = self.active.gripper
        if self._controller is not None:
            self._apply(self._controller)

    @property
    def state_names(self) -> list[str]:
        """The states' names, in the order given."""
        return [state.name for state in self.states]

    def attach(self, controller: TemplateController) -> None:
        """Let the template drive ``controller`` (``set_cylinder``, ``set_mapping``, ``reset``; and the
        reference of its :class:`~sctqp.control.OrientationCone` extra block, if it has one).

        Raises:
            InvalidParameterError: a state has an ``orientation_cone`` but the controller has no
                OrientationCone among its ``extra_blocks``, or that block captures its first tick.
        """
        cones = [b for b in getattr(controller, "extra_blocks", ()) if isinstance(b, OrientationCone)]
        wanting = [state.name for state in self.states if state.orientation_cone is not None]
        if wanting and not cones:
            raise InvalidParameterError(
                f"states {wanting} have an orientation_cone but the controller has no OrientationCone block: "
                f"build it with SharedController(..., extra_blocks=[OrientationCone(None)])"
            )
        if cones and cones[0].capture_first_tick:
            raise InvalidParameterError(
                "the controller's OrientationCone captures its first tick's orientation; a template sets the "
                "cone's reference per state: build it with OrientationCone(None)"
            )
        self._controller = controller
        self._cone = cones[0] if cones else None
        self._apply(controller)

    def _apply(self, controller: TemplateController) -> None:
        controller.set_cylinder(self.active.skill.cylinder)
        controller.set_mapping(self.active.mapping)
        if self._cone is not None:
            self._cone.set_reference(self.active.orientation_cone)
        controller.reset()

    def raise_event(self, name: str) -> None:
        """Record an event (e.g. a button press) for the guards of the active state."""
        self.events.add(checked_name("event name", name))

    def take_gripper_action(self) -> GripperAction | None:
        """The gripper action of the last entered state, once ("open", "close" or None)."""
        action, self._pending_gripper = self._pending_gripper, None
        return action

    @property
    def holding(self) -> bool:
        """True in a state that holds the arm (``TemplateState.holds``)."""
        return self.active.holds

    def _enter(self, time: float, target: str, reason: str) -> StateChange:
        change = StateChange(time, self.active.name, target, reason)
        self.active = self._by_name[target]
        self.entered_at = time
        self._restart_clocks(time)
        self.events.clear()
        self.visits[target] = self.visits.get(target, 0) + 1
        self._pending_gripper = self.active.gripper
        self.history.append(change)
        if self._controller is not None:
            self._apply(self._controller)
        return change

    def _restart_clocks(self, time: float) -> None:
        self._stalled = 0.0
        self._best_phase = -math.inf
        self._last_update = time

    def _stalled_time(self, time: float, phase: float, pushing: bool | None) -> float:
        """The stalled time after this update: pushing time since the phase last rose by PROGRESS_PHASE
        (every second counts when ``pushing`` is None: the caller cannot tell)."""
        step = max(time - self._last_update, 0.0)
        self._last_update = time
        if pushing is None:
            self._stalled += step
            return self._stalled
        if phase > self._best_phase + PROGRESS_PHASE or self._best_phase == -math.inf:
            self._best_phase = phase
            self._stalled = 0.0
        elif pushing:
            self._stalled += step
        return self._stalled

    def go_to(self, time: float, target: str, reason: str) -> StateChange:
        """Switch to state ``target`` at ``time`` s because of ``reason`` (e.g. the user asked for the next
        state); logged in :attr:`history` like any transition, its gripper action taken on entry.

        Raises:
            InvalidParameterError: an unknown state (the message lists the states).
        """
        if target not in self._by_name:
            raise InvalidParameterError(f"unknown state {target!r}; states are {self.state_names}")
        return self._enter(checked_number("time", time), target, str(reason))

    def step_back(self, time: float) -> StateChange | None:
        """Go to the active state's ``back`` state at ``time`` s (its gripper action is taken on entry);
        None when the active state has no way back."""
        if self.active.back is None:
            return None
        return self._enter(time, self.active.back, "back")

    def update(
        self,
        time: float,
        phase: float,
        margin: float,
        ee_position: np.ndarray,
        *,
        holding: bool | None = None,
        pushing: bool | None = None,
    ) -> StateChange | None:
        """Check the active state's transitions; on one that fires, switch state and return the change.

        Args:
            time: s; phase, margin: of the end-effector's section in the active cylinder; ee_position: (3,) m;
            holding: the grasp sensor (:attr:`TemplateContext.holding`); pushing: the user commands motion
            now (None: unknown, every second counts as stalled: :attr:`TemplateContext.stalled_time`).
        """
        stalled = self._stalled_time(time, phase, pushing)
        context = TemplateContext(
            time=time,
            time_in_state=time - self.entered_at,
            phase=phase,
            margin=margin,
            ee_position=ee_position,
            events=frozenset(self.events),
            holding=holding,
            visits=self.visits,
            stalled_time=stalled,
        )
        for transition in self.active.transitions:
            if transition.guard(context):
                return self._enter(time, transition.target, transition.description)
        return None

    def untimed_states(self, horizon: float) -> list[str]:
        """The states that time alone cannot leave within ``horizon`` s: no transition fires after ``horizon``
        s in the state for some grasp verdict (None, True, False), with no event, phase 0, margin -inf, the
        end effector far from everything and the user pushing all that time without progress. A well-built
        template lists only its final state (holding the object) and states the user is in charge of
        (``user_gripper`` and not ``holds``)."""
        horizon = checked_number("horizon", horizon)
        stuck = []
        for state in self.states:
            for holding in (None, True, False):
                context = TemplateContext(
                    time=horizon,
                    time_in_state=horizon,
                    phase=0.0,
                    margin=-math.inf,
                    ee_position=np.full(3, 1e3),
                    holding=holding,
                    visits={name: 1 for name in self._by_name},
                    stalled_time=horizon,
                )
                if not any(transition.guard(context) for transition in state.transitions):
                    stuck.append(state.name)
                    break
        return stuck
