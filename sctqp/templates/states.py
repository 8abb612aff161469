"""States and transitions of a Shared Control Template: :class:`TemplateState` (a skill, an input mapping,
a gripper action, transitions, a way back) and :class:`Transition` (a target and its guard)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from sctqp.control.input_mapping import AngularVelocityMapping, LinearVelocityMapping
from sctqp.control.protocols import OrientationReference
from sctqp.cylinder import GeneralizedCylinder
from sctqp.errors import InvalidParameterError
from sctqp.skills import Skill
from sctqp.templates.guards import Guard, checked_name

__all__ = [
    "GRIPPER_ACTIONS",
    "GripperAction",
    "InputMapping",
    "TemplateController",
    "TemplateState",
    "Transition",
]

InputMapping = LinearVelocityMapping | AngularVelocityMapping
GripperAction = Literal["open", "close"]
GRIPPER_ACTIONS = ("open", "close")


class TemplateController(Protocol):
    """What a template drives: a controller with swappable cylinder and input mapping (SharedController)."""

    def set_cylinder(
        self, cylinder: GeneralizedCylinder, section_velocity: np.ndarray | None = None
    ) -> None: ...

    def set_mapping(self, mapping: InputMapping) -> None: ...

    def reset(self) -> None: ...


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
        checked_name("Transition.target", self.target)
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
        checked_name("TemplateState.name", self.name)
        if self.back is not None:
            checked_name(f"state {self.name!r}: back", self.back)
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
        if self.gripper is not None and self.gripper not in GRIPPER_ACTIONS:
            raise InvalidParameterError(
                f"state {self.name!r}: gripper must be 'open', 'close' or None, got {self.gripper!r}"
            )
