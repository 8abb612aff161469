"""Shared Control Templates (SCT): a task as a sequence of states, each with its own mapping and cylinder.

A :class:`TemplateState` owns an input mapping (how the joystick maps to end-effector velocity), a
:class:`~sctqp.skill.Skill` (whose cylinder is the state's active constraint), an optional gripper action
taken on entry, and transitions. A :class:`Transition` fires when its guard holds on the current
:class:`TemplateContext`; guards are plain callables, and :func:`phase_reached`, :func:`near_end`,
:func:`time_in_state` and :func:`event` build the usual ones (combine them with :func:`all_of`);
:func:`grasp_holds` reads the grasp sensor and :func:`visits_at_least` counts retries.
:class:`SharedControlTemplate` checks the guards of the active state every tick and, on a transition, swaps
the controller's cylinder and mapping (see :meth:`SharedControlTemplate.attach`).

Object-relative skills: a skill learned in an object's frame is anchored at the object's (perceived) pose with
:func:`anchor_skill` (its reference distribution moved rigidly, means R mu + t, covariances R Sigma R^T, and
the KMP rebuilt on it: the same skill as one learned from the moved demonstrations).
No state need deadlock: :func:`any_of` combines a guard with a time-out fallback, a state's ``back`` names
the state :meth:`SharedControlTemplate.step_back` returns to, a ``holds`` state (e.g. the last one) ignores
the user's commands so the arm holds, and a ``user_gripper`` state (e.g. a manual fallback) puts the gripper
on the user's button. :meth:`SharedControlTemplate.untimed_states` lists the states that time alone cannot
leave (docs/design.md, study).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from sctqp.control.constraints.orientation_cone import OrientationCone
from sctqp.control.input_mapping import AngularVelocityMapping, LinearVelocityMapping
from sctqp.control.protocols import OrientationReference
from sctqp.cylinder import GeneralizedCylinder
from sctqp.errors import InvalidParameterError
from sctqp.learning import KMP, ReferenceDistribution
from sctqp.skill import Skill

__all__ = [
    "GripperAction",
    "InputMapping",
    "SharedControlTemplate",
    "StateChange",
    "TemplateContext",
    "TemplateController",
    "TemplateState",
    "Transition",
    "all_of",
    "anchor_skill",
    "any_of",
    "event",
    "grasp_holds",
    "near_end",
    "phase_reached",
    "time_in_state",
    "transform_reference",
    "visits_at_least",
]


@dataclass
class TemplateContext:
    """What guards see at a tick.

    time: s; time_in_state: s since the state was entered; phase, margin: of the end-effector's section in
    the active state's cylinder; ee_position: (3,) m; events: names raised by the user or the task (e.g. a
    button press, "grasped") since the state was entered; holding: the grasp sensor (True: the closed gripper
    holds the object, False: it closed on nothing, None: no verdict, e.g. the gripper is open); visits: how
    many times each state was entered since the template's reset (the initial state counts once).
    """

    time: float
    time_in_state: float
    phase: float
    margin: float
    ee_position: np.ndarray
    events: frozenset[str] = frozenset()
    holding: bool | None = None
    visits: Mapping[str, int] = field(default_factory=dict)


Guard = Callable[[TemplateContext], bool]
InputMapping = LinearVelocityMapping | AngularVelocityMapping
GripperAction = Literal["open", "close"]
_GRIPPER_ACTIONS = ("open", "close")


class TemplateController(Protocol):
    """What a template drives: a controller with swappable cylinder and input mapping (SharedController)."""

    def set_cylinder(
        self, cylinder: GeneralizedCylinder, section_velocity: np.ndarray | None = None
    ) -> None: ...

    def set_mapping(self, mapping: InputMapping) -> None: ...

    def reset(self) -> None: ...


def _name(what: str, value: object) -> str:
    if not (isinstance(value, str) and value):
        raise InvalidParameterError(f"{what} must be a non-empty string, got {value!r}")
    return value


def _finite(what: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidParameterError(f"{what} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise InvalidParameterError(f"{what} must be finite, got {value!r}")
    return number


@dataclass(frozen=True)
class Transition:
    """Go to state ``target`` when ``guard(context)`` is true; ``description`` names the condition.

    Raises:
        InvalidParameterError: an empty or non-string target, a guard that is not callable.
    """

    target: str
    guard: Guard
    description: str = ""

    def __post_init__(self) -> None:
        _name("Transition.target", self.target)
        if not callable(self.guard):
            raise InvalidParameterError(
                f"the guard of the transition to {self.target!r} must be callable(context) -> bool, "
                f"got {self.guard!r}"
            )
        if not isinstance(self.description, str):
            raise InvalidParameterError(f"Transition.description must be a string, got {self.description!r}")


@dataclass(frozen=True)
class TemplateState:
    """One SCT state: input mapping, active constraint (the skill's cylinder), gripper action, transitions.

    ``mapping`` is a :mod:`sctqp.control.input_mapping` object; ``gripper`` is "open", "close" or None (leave
    it); ``transitions`` are checked in order, the first whose guard holds wins (stored as a tuple); ``back``:
    the state :meth:`SharedControlTemplate.step_back` goes to (None: no way back); ``holds``: the arm holds in
    this state (a supervisor sends the controller a zero command whatever the user does); ``user_gripper``:
    the user's gripper button opens and closes the gripper in this state (a manual fallback), whatever the
    condition; ``orientation_cone``: the OrientationReference whose cone bounds the tool axis in this state
    (e.g. the skill's ``orientation`` or a FixedOrientation), through the controller's
    :class:`~sctqp.control.OrientationCone` block; None: the cone is off.

    Raises:
        InvalidParameterError: an empty name, a skill or mapping of the wrong type, a transition that is not a
            :class:`Transition`, an unknown gripper action.
    """

    name: str
    skill: Skill
    mapping: InputMapping
    transitions: Sequence[Transition] = ()
    gripper: GripperAction | None = None
    back: str | None = None
    holds: bool = False
    user_gripper: bool = False
    orientation_cone: OrientationReference | None = None

    def __post_init__(self) -> None:
        _name("TemplateState.name", self.name)
        if self.back is not None:
            _name(f"state {self.name!r}: back", self.back)
        for flag in ("holds", "user_gripper"):
            value = getattr(self, flag)
            if not isinstance(value, bool):
                raise InvalidParameterError(f"state {self.name!r}: {flag} must be a bool, got {value!r}")
        if not isinstance(self.skill, Skill):
            raise InvalidParameterError(f"state {self.name!r}: skill must be a Skill, got {self.skill!r}")
        if self.orientation_cone is not None and not isinstance(self.orientation_cone, OrientationReference):
            raise InvalidParameterError(
                f"state {self.name!r}: orientation_cone must be an OrientationReference (tool_axis, "
                f"orientation_at) or None, got {self.orientation_cone!r}"
            )
        if not isinstance(self.mapping, (LinearVelocityMapping, AngularVelocityMapping)):
            raise InvalidParameterError(
                f"state {self.name!r}: mapping must be a LinearVelocityMapping or AngularVelocityMapping, "
                f"got {self.mapping!r}"
            )
        if isinstance(self.transitions, (str, bytes)) or not isinstance(self.transitions, Sequence):
            raise InvalidParameterError(
                f"state {self.name!r}: transitions must be a sequence of Transition, got {self.transitions!r}"
            )
        transitions = tuple(self.transitions)
        for transition in transitions:
            if not isinstance(transition, Transition):
                raise InvalidParameterError(
                    f"state {self.name!r}: transitions must be Transition objects, got {transition!r}"
                )
        object.__setattr__(self, "transitions", transitions)
        if self.gripper is not None and self.gripper not in _GRIPPER_ACTIONS:
            raise InvalidParameterError(
                f"state {self.name!r}: gripper must be 'open', 'close' or None, got {self.gripper!r}"
            )


def phase_reached(phase: float) -> Guard:
    """Guard: the end-effector's section phase is at least ``phase`` (in [0, 1])."""
    phase = _finite("phase", phase)
    if not 0.0 <= phase <= 1.0:
        raise InvalidParameterError(f"phase must be in [0, 1], got {phase!r}")
    return lambda context: context.phase >= phase


def near_end(skill: Skill, distance: float) -> Guard:
    """Guard: the end-effector is within ``distance`` m of the end of ``skill``'s directrix (its goal)."""
    if not isinstance(skill, Skill):
        raise InvalidParameterError(f"near_end needs a Skill, got {skill!r}")
    distance = _finite("distance", distance)
    if distance <= 0.0:
        raise InvalidParameterError(f"distance must be > 0 m, got {distance!r}")

    def guard(context: TemplateContext) -> bool:
        goal = skill.cylinder.centers[-1]
        return float(np.linalg.norm(context.ee_position - goal)) <= distance

    return guard


def time_in_state(seconds: float) -> Guard:
    """Guard: the state has been active for at least ``seconds`` s."""
    seconds = _finite("seconds", seconds)
    if seconds < 0.0:
        raise InvalidParameterError(f"seconds must be >= 0, got {seconds!r}")
    return lambda context: context.time_in_state >= seconds


def event(name: str) -> Guard:
    """Guard: the event ``name`` was raised since the state was entered."""
    _name("event name", name)
    return lambda context: name in context.events


def grasp_holds(expected: bool = True) -> Guard:
    """Guard: the grasp sensor's verdict (:attr:`TemplateContext.holding`) is ``expected`` (True: the gripper
    holds the object; False: it closed on nothing). No verdict (None) never fires."""
    if not isinstance(expected, bool):
        raise InvalidParameterError(f"grasp_holds: expected must be a bool, got {expected!r}")
    return lambda context: context.holding is expected


def visits_at_least(state: str, count: int) -> Guard:
    """Guard: ``state`` was entered at least ``count`` times since the template's reset (a retry limit)."""
    _name("visits_at_least: state", state)
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise InvalidParameterError(f"visits_at_least: count must be an integer >= 1, got {count!r}")
    limit = int(count)
    return lambda context: context.visits.get(state, 0) >= limit


def _checked_guards(combinator: str, guards: tuple[Guard, ...]) -> tuple[Guard, ...]:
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
    _checked_guards("all_of", guards)
    return lambda context: all(guard(context) for guard in guards)


def any_of(*guards: Guard) -> Guard:
    """Guard: at least one of ``guards`` holds (e.g. a goal test or a time-out fallback)."""
    _checked_guards("any_of", guards)
    return lambda context: any(guard(context) for guard in guards)


def _rigid_transform(rotation: object, translation: object) -> tuple[np.ndarray, np.ndarray]:
    try:
        r = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"rotation must be a (3, 3) array and translation a (3,) array, got {rotation!r}, {translation!r}"
        ) from None
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise InvalidParameterError(f"rotation must be a finite (3, 3) array, got shape {r.shape}")
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-9 or np.linalg.det(r) <= 0.0:
        raise InvalidParameterError("rotation must be a proper rotation matrix (R^T R = I, det R = +1)")
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise InvalidParameterError(f"translation must be a finite (3,) array in m, got {translation!r}")
    return r, t


def transform_reference(
    reference: ReferenceDistribution, rotation: np.ndarray, translation: np.ndarray
) -> ReferenceDistribution:
    """The reference moved by the rigid transform x -> R x + t: means R mu + t, covariances R Sigma R^T.

    Args:
        reference: a 3-D reference distribution; rotation: (3, 3) proper rotation; translation: (3,) m.

    Raises:
        InvalidParameterError: not a 3-D ReferenceDistribution, not a rotation, a non-finite translation.
    """
    if not isinstance(reference, ReferenceDistribution) or reference.dim != 3:
        raise InvalidParameterError(f"reference must be a 3-D ReferenceDistribution, got {reference!r:.80}")
    r, t = _rigid_transform(rotation, translation)
    covariances = np.einsum("ij,njk,lk->nil", r, reference.covariances, r)
    covariances = 0.5 * (covariances + np.swapaxes(covariances, 1, 2))
    return ReferenceDistribution(reference.phases.copy(), reference.means @ r.T + t, covariances)


def anchor_skill(
    skill: Skill,
    rotation: np.ndarray,
    translation: np.ndarray,
    *,
    name: str | None = None,
    covariance_scale: float | Literal["calibrated"] = "calibrated",
) -> Skill:
    """A skill learned in an object's frame, anchored at the object's pose (R, t) in the world.

    The KMP's reference distribution is moved by :func:`transform_reference` and a KMP with the same
    hyperparameters is built on it (``covariance_scale``: "calibrated", as :meth:`Skill.learn` does, is
    invariant under rigid transforms; or a fixed scale); the cylinder has the same number of sections and
    confidence; its orientation, if any, is left-multiplied by R. Corrections of ``skill`` are not carried
    over. Cost: one KMP factorisation and one cylinder build (a few ms for 100 phases).

    Raises:
        InvalidParameterError: not a Skill, a bad rotation or translation.
    """
    if not isinstance(skill, Skill):
        raise InvalidParameterError(f"skill must be a Skill, got {skill!r}")
    kmp, model = skill.kmp, skill.orientation_model
    reference = transform_reference(kmp.original_reference, rotation, translation)
    anchored = KMP(
        reference,
        length_scale=kmp.length_scale,
        covariance_length_scale=kmp.covariance_length_scale,
        regularization=kmp.regularization,
        covariance_regularization=kmp.covariance_regularization,
        covariance_scale=covariance_scale,
        correction_speed=kmp.correction_speed,
    )
    return Skill(
        anchored,
        n_sections=skill.n_sections,
        confidence=skill.confidence,
        name=skill.name if name is None else _name("name", name),
        orientation=None if model is None else model.transformed(rotation),
    )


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
        self.events: set[str] = set()
        self.visits: dict[str, int] = {}
        self._pending_gripper: GripperAction | None = None
        self.reset()

    def reset(self, time: float = 0.0) -> None:
        """Back to the initial state at ``time`` s; clears the events and the history."""
        self.active = self._by_name[self.initial]
        self.entered_at = _finite("time", time)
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
        self.events.add(_name("event name", name))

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
        self.events.clear()
        self.visits[target] = self.visits.get(target, 0) + 1
        self._pending_gripper = self.active.gripper
        self.history.append(change)
        if self._controller is not None:
            self._apply(self._controller)
        return change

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
    ) -> StateChange | None:
        """Check the active state's transitions; on one that fires, switch state and return the change.

        Args:
            time: s; phase, margin: of the end-effector's section in the active cylinder; ee_position: (3,) m;
            holding: the grasp sensor (:attr:`TemplateContext.holding`).
        """
        context = TemplateContext(
            time=time,
            time_in_state=time - self.entered_at,
            phase=phase,
            margin=margin,
            ee_position=ee_position,
            events=frozenset(self.events),
            holding=holding,
            visits=self.visits,
        )
        for transition in self.active.transitions:
            if transition.guard(context):
                return self._enter(time, transition.target, transition.description)
        return None

    def untimed_states(self, horizon: float) -> list[str]:
        """The states that time alone cannot leave within ``horizon`` s: no transition fires after ``horizon``
        s in the state for some grasp verdict (None, True, False), with no event, phase 0, margin -inf and
        the end effector far from everything. A well-built template lists only its final state (holding the
        object) and states the user is in charge of (``user_gripper`` and not ``holds``)."""
        horizon = _finite("horizon", horizon)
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
                )
                if not any(transition.guard(context) for transition in state.transitions):
                    stuck.append(state.name)
                    break
        return stuck
