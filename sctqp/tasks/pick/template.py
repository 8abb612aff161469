"""The pick template: approach, descend, grasp, lift, hold, with grasp verification (release, retry) and a
manual fallback; one description (:func:`pick_template_spec`, the template file's data) builds it
(:func:`build_pick_states`) and writes it (:func:`sctqp.templates.files.save_template`).

Every goal guard has a fallback (:data:`FALLBACK_TIME`, :data:`FALLBACK_TOLERANCE`) and every moving state a
time-out to ``manual`` after :data:`STATE_TIMEOUT` s of pushing without progress, a person who pauses being
waited for (``lift``'s to ``hold``: the object is held); ``grasp`` waits
:data:`CLOSE_TIME` and then lifts unless the grasp sensor says the gripper holds nothing (without a sensor,
``holding`` None, it lifts); then ``release`` opens the gripper and the template retries from ``approach``,
at most :data:`GRASP_ATTEMPTS` grasps, then hands over to ``manual`` (a workspace-wide tube, the gripper on
the user's button: the user finishes the task). A grasp lost in lift or hold also goes to ``release``;
``hold`` holds the arm. With ``user_gripper`` (condition C1) the user's "gripper_closed" event in descend
starts the grasp check and "gripper_opened" in grasp, lift or hold returns to descend.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import numpy as np

from sctqp.control.input_mapping import LinearVelocityMapping
from sctqp.errors import InvalidParameterError
from sctqp.learning import OrientationTrack
from sctqp.skills import Skill
from sctqp.tasks.pick.objects import BOTTLE_GRASP_POINT, GRASP_OFFSET
from sctqp.tasks.pick.skills import learn_pick_skills, manual_skill
from sctqp.templates import SharedControlTemplate, anchor_skill
from sctqp.templates.files import StateSpec, TemplateSpec, TransitionSpec, build_template

__all__ = [
    "CLOSE_TIME",
    "FALLBACK_TIME",
    "FALLBACK_TOLERANCE",
    "GOAL_TOLERANCE",
    "GRASP_ATTEMPTS",
    "OPEN_TIME",
    "SKILL_FILE_SUFFIX",
    "STATE_TIMEOUT",
    "build_pick_states",
    "build_pick_template",
    "pick_template_spec",
]

#: Guards: the goal is reached within GOAL_TOLERANCE (m); after FALLBACK_TIME s in the state, within
#: FALLBACK_TOLERANCE (m) is enough.
GOAL_TOLERANCE = 0.008
FALLBACK_TIME = 4.0
FALLBACK_TOLERANCE = 0.02
#: The gripper closes for this long (s) before the grasp sensor is read; release opens it for OPEN_TIME s.
CLOSE_TIME = 0.8
OPEN_TIME = 0.6
#: A moving state (approach, descend, lift) hands over to the manual fallback after the user has pushed this
#: long (s) without the state's phase progressing (``stalled_for``): idle time is not failure.
STATE_TIMEOUT = 9.0
#: Grasps tried before the manual fallback.
GRASP_ATTEMPTS = 2
SKILL_FILE_SUFFIX = ".npz"
"""Suffix of the skill files :func:`pick_template_spec` names (approach.npz, descend.npz, lift.npz,
manual.npz)."""
_WORLD = {"type": "linear", "frame": "world"}
#: approach's mapping: a push roughly along the skill's path becomes progress along it, so a keyboard user's
#: "forward" follows a path that also goes down (decision 0112). descend and lift stay in the world frame
#: (straight down and up, what f and r give): with the path frame the hand reached the grasp where the lift
#: tube starts narrow, and left it by up to 11 % of its width once the bottle was lifted (Panda, JACO2).
_PATH = {"type": "linear", "frame": "path"}


def _file(skill: str) -> str:
    return skill + SKILL_FILE_SUFFIX


def _arrived() -> dict[str, Any]:
    """The goal guard: at the skill's end, or nearly so after FALLBACK_TIME s."""
    return {
        "any_of": [
            {"all_of": [{"phase_reached": 0.5}, {"near_end": GOAL_TOLERANCE}]},
            {"all_of": [{"time_in_state": FALLBACK_TIME}, {"near_end": FALLBACK_TOLERANCE}]},
        ]
    }


_TIMEOUT = TransitionSpec(
    "manual", {"stalled_for": STATE_TIMEOUT}, "no progress for a while: the user takes over"
)
_LOST = TransitionSpec("release", {"grasp_holds": False}, "the gripper holds nothing")
_OPENED = TransitionSpec("descend", {"event": "gripper_opened"}, "the user opened the gripper")
_CLOSED = {"time_in_state": CLOSE_TIME}
_EMPTY = TransitionSpec("release", {"all_of": [_CLOSED, {"grasp_holds": False}]}, "the gripper holds nothing")


def _grasp_states(user_gripper: bool) -> tuple[StateSpec, ...]:
    """descend and grasp: the robot's grasp (C2), or the user's gripper button (C1)."""
    if user_gripper:
        descend = (
            TransitionSpec("grasp", {"event": "gripper_closed"}, "the user closed the gripper"),
            _TIMEOUT,
        )
        grasp = (_OPENED, _EMPTY, TransitionSpec("lift", _CLOSED, "gripper closed"))
        opening: dict[str, Any] = {}
        closing: dict[str, Any] = {}
    else:
        descend = (
            TransitionSpec("grasp", _arrived(), "fingers around the object"),
            TransitionSpec("grasp", {"event": "gripper"}, "the user asked to grasp"),
            _TIMEOUT,
        )
        grasp = (_EMPTY, TransitionSpec("lift", _CLOSED, "gripper closed"))
        opening, closing = {"gripper": "open"}, {"gripper": "close"}
    return (
        StateSpec("descend", _file("descend"), _WORLD, descend, back="approach", **opening),
        StateSpec("grasp", _file("descend"), _WORLD, grasp, back="descend", holds=True, **closing),
    )


def _holding_states(user_gripper: bool) -> tuple[StateSpec, ...]:
    """lift, hold, release (and retry) and the manual fallback."""
    opened = (_OPENED,) if user_gripper else ()
    lift = (
        *opened,
        _LOST,
        TransitionSpec("hold", _arrived(), "lifted"),
        TransitionSpec("hold", {"stalled_for": STATE_TIMEOUT}, "no progress with the object held: hold it"),
    )
    released = {"time_in_state": OPEN_TIME}
    retries = {"visits_at_least": {"state": "release", "count": GRASP_ATTEMPTS}}
    release = (
        TransitionSpec("manual", {"all_of": [released, retries]}, "grasp failed again: the user takes over"),
        TransitionSpec("approach", released, "retry the grasp"),
    )
    return (
        StateSpec("lift", _file("lift"), _WORLD, lift, back="descend"),
        StateSpec("hold", _file("lift"), _WORLD, (*opened, _LOST), back="lift", holds=True),
        StateSpec("release", _file("descend"), _WORLD, release, gripper="open", back="approach", holds=True),
        StateSpec("manual", _file("manual"), _WORLD, back="approach", user_gripper=True),
    )


def pick_template_spec(*, user_gripper: bool = False) -> TemplateSpec:
    """The pick template as the data of a template file (states name their skill files approach.npz,
    descend.npz, lift.npz and manual.npz; :func:`~sctqp.tasks.pick.skills.manual_skill`).

    ``user_gripper``: condition C1's variant (the user's gripper button drives descend -> grasp)."""
    approach = StateSpec(
        "approach",
        _file("approach"),
        _PATH,
        (TransitionSpec("descend", _arrived(), "above the object"), _TIMEOUT),
        gripper=None if user_gripper else "open",
    )
    return TemplateSpec("approach", (approach, *_grasp_states(user_gripper), *_holding_states(user_gripper)))


def build_pick_states(
    skills: dict[str, Skill],
    *,
    user_gripper: bool,
    orientation: Literal["hold", "track"] = "hold",
    alignment: np.ndarray | None = None,
) -> SharedControlTemplate:
    """The pick template (:func:`pick_template_spec`) on anchored ``skills`` ("approach", "descend",
    "lift").

    ``orientation``: "hold" keeps the orientation each state enters with; "track" (skills with an
    orientation, :func:`~sctqp.tasks.pick.skills.pick_skills` ``with_orientation``): every skill state follows
    its skill's learned orientation and bounds the tool axis by its cone (the controller needs an
    :class:`~sctqp.control.OrientationCone` extra block); ``alignment`` (3, 3): the arm's grasp frame to the
    demonstrations' hand frame (:attr:`sctqp.sim.arms.ArmSpec.hand_alignment`; None: the same frame). The
    manual fallback holds its orientation, without a cone.
    """
    mappings, cones = _orientation_parts(skills, orientation, alignment)
    files = {_file(name): skills[name] for name in ("approach", "descend", "lift")}
    files[_file("manual")] = manual_skill()
    template = build_template(pick_template_spec(user_gripper=user_gripper), files)
    if orientation == "hold":
        return template
    by_skill = {id(skills[name]): name for name in ("approach", "descend", "lift")}
    states = [
        dataclasses.replace(state, mapping=mappings[key], orientation_cone=cones[key])
        if (key := by_skill.get(id(state.skill))) is not None
        else state
        for state in template.states
    ]
    return SharedControlTemplate(states, initial=template.initial)


def build_pick_template(
    approach: Skill,
    *,
    rng: np.random.Generator,
    grasp_point: tuple[float, float, float] = BOTTLE_GRASP_POINT,
    user_gripper: bool = False,
) -> tuple[SharedControlTemplate, dict[str, Skill]]:
    """The pick template with a world-frame ``approach`` skill and the recorded descend and lift skills
    anchored at the bottle whose grasp point is ``grasp_point`` (m).

    ``approach`` should end at the pre-grasp point 13 cm above ``grasp_point`` (the bundled approach skill
    does); ``rng`` seeds the learning of the recorded skills.

    Returns:
        the template (attach it to a controller) and its skills by state name.
    """
    base = np.asarray(grasp_point, dtype=np.float64) - np.asarray(GRASP_OFFSET)
    learned = learn_pick_skills(rng, ("descend", "lift"))
    skills = {"approach": approach}
    for name, skill in learned.items():
        skills[name] = anchor_skill(skill, np.eye(3), base)
    template = build_pick_states(skills, user_gripper=user_gripper)
    by_state = {state.name: state.skill for state in template.states}
    return template, by_state


def _orientation_parts(
    skills: dict[str, Skill], orientation: str, alignment: np.ndarray | None
) -> tuple[dict[str, LinearVelocityMapping], dict[str, OrientationTrack]]:
    """Per skill ("approach", "descend", "lift"), with ``orientation`` "track": the tracking mapping and the
    cone's reference (the skill's orientation in the arm's grasp frame); empty with "hold"."""
    if orientation not in ("hold", "track"):
        raise InvalidParameterError(f"orientation must be 'hold' or 'track', got {orientation!r}")
    if orientation == "hold":
        return {}, {}
    mappings, cones = {}, {}
    for name in ("approach", "descend", "lift"):
        track = skills[name].orientation
        if track is None:
            raise InvalidParameterError(
                f"orientation='track' needs skills with an orientation; {name!r} has none "
                f"(pick_skills(..., with_orientation=True))"
            )
        if alignment is not None:
            track = track.for_end_effector(alignment)
        cones[name] = track
        frame = "path" if name == "approach" else "world"
        mappings[name] = LinearVelocityMapping(frame, orientation="track", orientation_reference=track)
    return mappings, cones
