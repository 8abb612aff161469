"""Shared Control Templates: a task as a sequence of states, each with its own skill, input mapping, gripper
action and guarded transitions.

- :mod:`~sctqp.templates.guards`: what a guard sees and the usual guards;
- :mod:`~sctqp.templates.states`: :class:`TemplateState`, :class:`Transition`;
- :mod:`~sctqp.templates.template`: :class:`SharedControlTemplate`, the state machine driving a controller;
- :mod:`~sctqp.templates.anchoring`: object-relative skills anchored at an object's pose;
- :mod:`~sctqp.templates.files`: the TOML template format;
- :mod:`~sctqp.templates.supervisors`: user wrappers that run a template or the correction mode in a loop.
"""

from sctqp.templates.anchoring import anchor_skill, transform_reference
from sctqp.templates.guards import (
    Guard,
    TemplateContext,
    all_of,
    any_of,
    event,
    grasp_holds,
    near_end,
    phase_reached,
    stalled_for,
    time_in_state,
    visits_at_least,
)
from sctqp.templates.states import (
    GripperAction,
    InputMapping,
    TemplateController,
    TemplateState,
    Transition,
)
from sctqp.templates.template import SharedControlTemplate, StateChange

__all__ = [
    "GripperAction",
    "Guard",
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
    "stalled_for",
    "time_in_state",
    "transform_reference",
    "visits_at_least",
]
