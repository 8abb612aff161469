"""What the assistance is doing and what the person does next, in plain words, from what the session knows.

:func:`guidance` maps a :class:`Situation` (the condition, the template's active state, who operates the
gripper, the correction mode, the trial's outcome, the last state change) to one line for the status line and
the live board. The words per state are data (:data:`STATE_GUIDANCE`, keyed by state name: the pick
template's states); a state the table does not name (a template file's own) gets a line made from the state
itself (:func:`generic_guidance`: it holds the arm or follows a path, its gripper action, the keys its
transitions wait for, where it goes next). Nothing here reads the scene's geometry: the line never says which
way the path runs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sctqp.tasks.pick.template import FALLBACK_TOLERANCE

if TYPE_CHECKING:
    from sctqp.templates.files import TemplateSpec
    from sctqp.trials.trial import Trial

__all__ = [
    "AT_GOAL",
    "BLOCKED",
    "BLOCKED_AFTER",
    "CORRECTION_GUIDANCE",
    "EVENT_KEYS",
    "STATE_GUIDANCE",
    "Situation",
    "generic_guidance",
    "guidance",
    "situation",
    "state_events",
]

#: Per state name, per gripper owner ("person": the person's g opens and closes the gripper, C1 or a manual
#: state; "robot": the template does, C2/C3): what the assistance does and what comes next. "any" applies to
#: both; "done" replaces it once the task has succeeded; "closed" when the person's gripper is closed here;
#: "slipped" after a lift or hold; OWNER_at_goal once the hand is at the state's goal (:data:`AT_GOAL`).
STATE_GUIDANCE: dict[str, dict[str, str]] = {
    "approach": {
        "any": "go above the bottle with the move keys (w a s d r f); the path guides you",
        "closed": "the gripper is closed: press g to open it before you reach the bottle",
    },
    "descend": {
        "person": "above the bottle: push down (f), then press g to close the gripper",
        "person_at_goal": "at the grasp: press g to close the gripper",
        "robot": "above the bottle: push down (f); the gripper closes by itself (g: close now)",
    },
    "grasp": {
        "person": "at the grasp: the gripper is closing; next: lift (r). g opens it again",
        "robot": "at the grasp: closing the gripper; next: lift (r)",
    },
    "lift": {
        "person": "holding the bottle: push up (r) to lift it (g lets it go)",
        "robot": "holding the bottle: push up (r) to lift it",
        "done": "lifted: done! press q to finish (x starts again)",
    },
    "hold": {
        "any": "the bottle is up: the arm holds it",
        "done": "lifted: done! press q to finish (x starts again)",
    },
    "release": {
        "any": "grasp missed: opening the gripper, then backing off to try again",
        "slipped": "the bottle slipped: opening the gripper, then backing off to try again",
    },
    "manual": {
        "any": "you have the arm now: move keys, g gripper; b gives it back to the template",
        "done": "lifted: done! press q to finish (x starts again)",
    },
}
#: The correction mode's steps: the placed correction ("placing", "correcting") and C3's by driving.
CORRECTION_GUIDANCE: dict[str, str] = {
    "placing": "correction 1/2: hold , or . to move the red dot to the wrong part, then c",
    "correcting": "correction 2/2: move keys bend the path at the red dot ([ ] width); c: done",
    "driving": "correction: drive the arm where the path should go; press c when it is right",
}
#: The key that raises a template event, as the person reads it.
EVENT_KEYS: dict[str, str] = {
    "gripper_closed": "press g to close the gripper",
    "gripper_opened": "press g to open the gripper",
    "gripper": "press g to grasp",
}
#: m, the hand is at the active state's goal within this distance (the pick template's fallback tolerance).
AT_GOAL = FALLBACK_TOLERANCE
_NO_TEMPLATE = "you drive the arm: go to the bottle, g closes the gripper, then lift it (r)"
#: Said once the person has pushed the hand against the tube's wall for :data:`BLOCKED_AFTER` s: the keys are
#: named, never the path's direction.
BLOCKED = "the path does not go that way: try another move key (w a s d r f)"
BLOCKED_AFTER = 1.0
_DONE = "lifted: done! press q to finish (x starts again)"


@dataclass(frozen=True)
class Situation:
    """What the session knows at an instant, as :func:`guidance` reads it.

    condition: "C0" ... "C3"; state: the template's active state (None: no template, C0); person_gripper: the
    person's g opens and closes the gripper now; gripper: "open" or "closed"; correction: "off", "placing",
    "correcting" or "driving" (C3); succeeded: the task's success test holds now; failed: why the trial
    failed ("" none); came_from, reason: the last state change's source and reason ("" none); holds: the
    active state holds the arm; gripper_action: the state's own ("open", "close" or None); next_states: its
    transitions' targets; events: the template events its transitions wait for (e.g. "gripper_closed");
    at_goal: the hand is within :data:`AT_GOAL` m of the end of the active state's path; blocked: the person
    has pushed the hand against the tube's wall for :data:`BLOCKED_AFTER` s.
    """

    condition: str
    state: str | None
    person_gripper: bool
    gripper: str = "open"
    correction: str = "off"
    succeeded: bool = False
    failed: str = ""
    came_from: str = ""
    reason: str = ""
    holds: bool = False
    gripper_action: str | None = None
    next_states: tuple[str, ...] = ()
    events: tuple[str, ...] = ()
    at_goal: bool = False
    blocked: bool = False


def _unique(items: Sequence[str]) -> list[str]:
    return list(dict.fromkeys(items))


def generic_guidance(situation: Situation) -> str:
    """A line for a state :data:`STATE_GUIDANCE` does not name, made from the state's own description."""
    s = situation
    if s.person_gripper:
        doing = "you have the arm: move keys, g opens or closes the gripper"
    elif s.gripper_action == "close":
        doing = "the arm holds while the gripper closes" if s.holds else "the gripper closes; move along"
    elif s.gripper_action == "open":
        doing = "the arm holds while the gripper opens" if s.holds else "the gripper opens; move along"
    elif s.holds:
        doing = "the arm holds: wait"
    else:
        doing = "move along the path with the move keys"
    keys = _unique([EVENT_KEYS[e] for e in s.events if e in EVENT_KEYS])
    parts = [doing, *keys]
    targets = _unique([t for t in s.next_states if t != "manual"])
    if targets:
        parts.append("next: " + " or ".join(targets))
    return "; ".join(parts)


def guidance(situation: Situation, table: Mapping[str, Mapping[str, str]] = STATE_GUIDANCE) -> str:
    """One line (plain words, the keys in parentheses) on what the assistance does and what comes next."""
    s = situation
    if s.failed:
        return f"{s.failed}: press x to start again"
    if s.correction in CORRECTION_GUIDANCE:
        return CORRECTION_GUIDANCE[s.correction]
    if s.state is None:
        return _DONE if s.succeeded else _NO_TEMPLATE
    words = table.get(s.state)
    if words is None:
        return _DONE if s.succeeded else generic_guidance(s)
    if s.succeeded and "done" in words:
        return words["done"]
    if s.person_gripper and s.gripper == "closed" and "closed" in words:
        return words["closed"]
    if s.came_from in ("lift", "hold") and "slipped" in words:
        return words["slipped"]
    owner = "person" if s.person_gripper else "robot"
    if s.blocked and not (s.holds or s.at_goal or s.succeeded or s.state == "manual"):
        return BLOCKED
    if s.at_goal and f"{owner}_at_goal" in words:
        return words[f"{owner}_at_goal"]
    return words.get(owner) or words.get("any") or generic_guidance(s)


def situation(
    trial: Trial, gripper: str, events: Mapping[str, tuple[str, ...]], *, blocked: bool = False
) -> Situation:
    """``trial``'s :class:`Situation` now; ``gripper``: "open" or "closed"; ``events``: per state, the events
    its transitions wait for (:func:`state_events` of a template file; empty for the task's template);
    ``blocked``: the person pushes against the tube's wall (the session's count)."""
    correction, mode = trial.correction, "off"
    if correction is not None and correction.engaged:
        mode = str(getattr(correction, "mode", "driving"))  # the placed correction's step, or C3's driving
    failed = ""
    if trial.metrics.touched_obstacle:
        failed = "the arm touched the obstacle"
    elif trial.monitor.failed:
        failed = "the bottle fell over"
    condition, succeeded, template = trial.condition, bool(trial.monitor.succeeded), trial.template
    if template is None:
        return Situation(condition.name, None, True, gripper, mode, succeeded, failed)
    active = template.active
    change = template.history[-1] if template.history else None
    goal = active.skill.cylinder.centers[-1]
    return Situation(
        condition=condition.name,
        state=active.name,
        person_gripper=condition.user_gripper or active.user_gripper,
        gripper=gripper,
        correction=mode,
        succeeded=succeeded,
        failed=failed,
        came_from="" if change is None else change.source,
        reason="" if change is None else change.reason,
        holds=active.holds,
        gripper_action=active.gripper,
        next_states=tuple(t.target for t in active.transitions),
        events=tuple(events.get(active.name, ())),
        at_goal=bool(np.linalg.norm(trial.arm.ee_position() - goal) <= AT_GOAL),
        blocked=blocked,
    )


def _guard_events(guard: object) -> list[str]:
    """The names of the ``{"event": NAME}`` guards anywhere in a template file's ``guard`` table."""
    if isinstance(guard, Mapping):
        own = [str(value) for key, value in guard.items() if key == "event"]
        return own + [name for value in guard.values() for name in _guard_events(value)]
    if isinstance(guard, (list, tuple)):
        return [name for item in guard for name in _guard_events(item)]
    return []


def state_events(spec: TemplateSpec) -> dict[str, tuple[str, ...]]:
    """Per state of a template file's ``spec``, the events its transitions' guards wait for, in order."""
    return {
        state.name: tuple(_unique([name for t in state.transitions for name in _guard_events(t.guard)]))
        for state in spec.states
    }
