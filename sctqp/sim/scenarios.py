"""Ready-made closed-loop scenarios on the bundled Panda scene: the demo, experiments and benchmarks use them.

:func:`build_panda_setup` learns (or takes) a skill, loads the Panda model for pinocchio and MuJoCo, places
the arm at the start of the skill's directrix with the hand pointing down, and wires a
:class:`~sctqp.control.controller.SharedController` into a :class:`~sctqp.sim.loop.ClosedLoop`, together with
a set of scripted users (cooperative and adversarial).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from importlib import resources
from typing import Literal

import numpy as np

from sctqp.control.controller import ControllerConfig, SharedController
from sctqp.control.input_mapping import LinearVelocityMapping
from sctqp.demos import DemonstrationSet, OrientationDemonstrationSet, load_example_demonstrations
from sctqp.errors import InvalidParameterError
from sctqp.learning import KMP, OrientationKMP, OrientationTrack, ReferenceDistribution
from sctqp.robot import RobotModel
from sctqp.robot.ik import solve_position_ik
from sctqp.sim.loop import ClosedLoop, User
from sctqp.sim.scene import MujocoArm
from sctqp.sim.users import (
    AlongDirectrixUser,
    NaNInjectorUser,
    OscillatingUser,
    OutwardPushUser,
    RandomUser,
    StaleUser,
    StuckUser,
)
from sctqp.skill import Skill
from sctqp.template import (
    Guard,
    InputMapping,
    SharedControlTemplate,
    TemplateState,
    Transition,
    all_of,
    anchor_skill,
    any_of,
    event,
    grasp_holds,
    near_end,
    phase_reached,
    time_in_state,
    visits_at_least,
)

__all__ = [
    "BOTTLE_GRASP_POINT",
    "BOTTLE_HEIGHT",
    "BOTTLE_NOMINAL_BASE",
    "BOTTLE_RADIUS",
    "CLOSE_TIME",
    "GRASP_ATTEMPTS",
    "GRASP_MIN_OPENING",
    "GRASP_OFFSET",
    "LIFT_HEIGHT",
    "OPEN_TIME",
    "PICK_SKILLS",
    "PREGRASP_OFFSET",
    "STATE_TIMEOUT",
    "PandaSetup",
    "build_panda_setup",
    "build_pick_states",
    "build_pick_template",
    "load_pick_demonstrations",
    "load_pick_orientations",
    "manual_skill",
    "pick_skills",
    "scripted_users",
]

#: The bottle's nominal base centre (m, world): the bundled scene's bottle stands there.
BOTTLE_NOMINAL_BASE = (0.6, 0.0, 0.0)
BOTTLE_RADIUS = 0.035
BOTTLE_HEIGHT = 0.2
#: The grasp point and the pre-grasp point above it, in the object frame (m): the TCP 3 cm below the top.
GRASP_OFFSET = (0.0, 0.0, 0.17)
PREGRASP_OFFSET = (0.0, 0.0, 0.30)
#: How far the lift skill raises the grasp point (m).
LIFT_HEIGHT = 0.2
#: Where the bundled scene's bottle is grasped from above: the TCP between the fingers, 3 cm below its top.
BOTTLE_GRASP_POINT = (0.6, 0.0, 0.17)
PICK_SKILLS = ("approach", "descend", "lift")
#: Guards: the goal is reached within GOAL_TOLERANCE (m); after FALLBACK_TIME s in the state, within
#: FALLBACK_TOLERANCE (m) is enough.
GOAL_TOLERANCE = 0.008
FALLBACK_TIME = 4.0
FALLBACK_TOLERANCE = 0.02
#: The gripper closes for this long (s) before the grasp sensor is read; release opens it for OPEN_TIME s.
CLOSE_TIME = 0.8
OPEN_TIME = 0.6
#: A moving state (approach, descend, lift) hands over to the manual fallback after this long (s).
STATE_TIMEOUT = 9.0
#: Grasps tried before the manual fallback.
GRASP_ATTEMPTS = 2
#: The grasp holds the bottle when the closed fingers stay at least this far apart (m, both fingers).
GRASP_MIN_OPENING = 0.3 * 2 * BOTTLE_RADIUS
#: Standard deviation (m) of the manual fallback's tube (its sections are metres wide).
MANUAL_TUBE_SIGMA = 2.5


@dataclass
class PandaSetup:
    """Everything a closed-loop run on the Panda needs.

    robot: pinocchio model; arm: MuJoCo arm; skill: the learned skill whose cylinder constrains the arm;
    controller, loop: the shared controller and its closed loop; q_start: (7,) rad, a configuration with the
    end-effector on the directrix near its start; users: scripted users by name.
    """

    robot: RobotModel
    arm: MujocoArm
    skill: Skill
    controller: SharedController
    loop: ClosedLoop
    q_start: np.ndarray
    users: dict[str, User] = field(default_factory=dict)


def scripted_users(rng: np.random.Generator) -> dict[str, User]:
    """Cooperative and adversarial scripted users, by name (seeded by ``rng``)."""
    return {
        "along_directrix": AlongDirectrixUser(frame="world"),
        "random": RandomUser(rng),
        "outward_push": OutwardPushUser(forward=0.3),
        "oscillating": OscillatingUser(),
        "stuck_full_deflection": StuckUser(),
        "nan_injector": NaNInjectorUser(AlongDirectrixUser(frame="world")),
        "stale": StaleUser(AlongDirectrixUser(frame="world"), stop_after=1.0),
    }


def build_panda_setup(
    *,
    rng: np.random.Generator,
    demos: DemonstrationSet | None = None,
    skill: Skill | None = None,
    config: ControllerConfig | None = None,
    mapping: InputMapping | None = None,
    control_rate: float = 1000.0,
    start_phase: float = 0.02,
) -> PandaSetup:
    """Learn a skill (unless given), load the Panda and wire the closed loop.

    Args:
        rng: seeds the learning and the random users.
        demos: demonstrations to learn from (default: the bundled example set).
        skill: an already learned skill (then ``demos`` is ignored).
        config: controller settings; its ``dt`` is set to ``1 / control_rate``.
        mapping: input mapping (default: world-frame linear velocity, orientation held).
        control_rate: Hz, a divisor of the 1 kHz physics rate.
        start_phase: phase of the directrix point the arm starts at.
    """
    if skill is None:
        skill = Skill.learn(demos if demos is not None else load_example_demonstrations(), rng=rng)
    robot = RobotModel.panda()
    arm = MujocoArm.panda(robot)
    base = config if config is not None else ControllerConfig()
    config = ControllerConfig(**{**base.__dict__, "dt": 1.0 / control_rate})
    controller = SharedController(
        robot, skill.cylinder, mapping if mapping is not None else LinearVelocityMapping(), config
    )
    start = skill.kmp.predict_mean([start_phase])[0]
    q_start = solve_position_ik(robot, start, robot.q_home)
    loop = ClosedLoop(arm, controller, control_rate=control_rate)
    return PandaSetup(robot, arm, skill, controller, loop, q_start, scripted_users(rng))


def build_pick_template(
    approach: Skill,
    *,
    rng: np.random.Generator,
    grasp_point: tuple[float, float, float] = BOTTLE_GRASP_POINT,
    user_gripper: bool = False,
) -> tuple[SharedControlTemplate, dict[str, Skill]]:
    """The pick template (:func:`build_pick_states`) with a world-frame ``approach`` skill and the recorded
    descend and lift skills anchored at the bottle whose grasp point is ``grasp_point`` (m).

    ``approach`` should end at the pre-grasp point 13 cm above ``grasp_point`` (the bundled approach skill
    does); ``rng`` seeds the learning of the recorded skills.

    Returns:
        the template (attach it to a controller) and its skills by state name.
    """
    base = np.asarray(grasp_point, dtype=np.float64) - np.asarray(GRASP_OFFSET)
    learned = _learn_pick_skills(rng, ("descend", "lift"))
    skills = {"approach": approach}
    for name, skill in learned.items():
        skills[name] = anchor_skill(skill, np.eye(3), base)
    template = build_pick_states(skills, user_gripper=user_gripper)
    by_state = {state.name: state.skill for state in template.states}
    return template, by_state


def load_pick_demonstrations(skill: str) -> DemonstrationSet:
    """The recorded demonstrations of ``skill`` ("approach", "descend", "lift"), object frame, m.

    Shipped as sctqp/data/pick_{skill}.csv; experiments/record_demonstrations.py regenerates them.
    """
    if skill not in PICK_SKILLS:
        raise InvalidParameterError(f"skill must be one of {PICK_SKILLS}, got {skill!r}")
    return DemonstrationSet.load_csv(str(resources.files("sctqp") / "data" / f"pick_{skill}.csv"))


def load_pick_orientations(skill: str) -> OrientationDemonstrationSet:
    """The hand orientations of the recorded demonstrations of ``skill``, object frame (the recording's
    bottle stands at yaw 0, so world = object axes): sctqp/data/pick_{skill}_orientations.csv."""
    if skill not in PICK_SKILLS:
        raise InvalidParameterError(f"skill must be one of {PICK_SKILLS}, got {skill!r}")
    path = resources.files("sctqp") / "data" / f"pick_{skill}_orientations.csv"
    return OrientationDemonstrationSet.load_csv(str(path))


def _learn_pick_skills(rng: np.random.Generator, names: tuple[str, ...] = PICK_SKILLS) -> dict[str, Skill]:
    return {name: Skill.learn(load_pick_demonstrations(name), rng=rng, name=name) for name in names}


@functools.lru_cache(maxsize=4)
def pick_skills(seed: int = 0, *, with_orientation: bool = False) -> dict[str, Skill]:
    """The pick skills learned from the recorded demonstrations (seeded by ``seed``), in the object frame
    (origin at the bottle's base centre, world axes); cached per seed: anchor them, do not correct them.

    ``with_orientation``: the skills also carry the hand's orientation (an OrientationKMP per skill, learned
    with its own generator seeded by ``seed``, so the position parts equal those without it).
    """
    skills = _learn_pick_skills(np.random.default_rng(seed))
    if not with_orientation:
        return skills
    rng = np.random.default_rng([seed, 1])
    return {
        name: Skill(
            skill.kmp,
            n_sections=skill.n_sections,
            confidence=skill.confidence,
            name=name,
            orientation=OrientationKMP.fit(load_pick_orientations(name), rng=rng),
        )
        for name, skill in skills.items()
    }


def manual_skill() -> Skill:
    """The manual fallback's skill: a vertical tube about 5 m wide through the workspace (it never
    constrains the arm; the controller keeps its joint limits and speed bound)."""
    return _manual_skill()


@functools.lru_cache(maxsize=1)
def _manual_skill() -> Skill:
    phases = np.linspace(0.0, 1.0, 11)
    centres = np.column_stack([np.full(11, 0.4), np.zeros(11), np.linspace(-2.0, 3.0, 11)])
    covariances = np.repeat((MANUAL_TUBE_SIGMA**2 * np.eye(3))[None], 11, axis=0)
    kmp = KMP(ReferenceDistribution(phases, centres, covariances), covariance_scale=1.0)
    return Skill(kmp, n_sections=11, name="manual")


def build_pick_states(
    skills: dict[str, Skill],
    *,
    user_gripper: bool,
    orientation: Literal["hold", "track"] = "hold",
    alignment: np.ndarray | None = None,
) -> SharedControlTemplate:
    """The pick template on anchored ``skills``: approach, descend, grasp, lift, hold, with grasp
    verification (release, retry) and a manual fallback.

    ``orientation``: "hold" keeps the orientation each state enters with; "track" (skills with an
    orientation, :func:`pick_skills` ``with_orientation``): every skill state follows its skill's learned
    orientation and bounds the tool axis by its cone (the controller needs an
    :class:`~sctqp.control.OrientationCone` extra block); ``alignment`` (3, 3): the arm's grasp frame to the
    demonstrations' hand frame (:attr:`sctqp.sim.arms.ArmSpec.hand_alignment`; None: the same frame).
    The manual fallback holds its orientation, without a cone.

    Every goal guard has a fallback (:data:`FALLBACK_TIME`, :data:`FALLBACK_TOLERANCE`) and every moving state
    a time-out (:data:`STATE_TIMEOUT`) to ``manual`` (``lift``'s to ``hold``: the object is held); ``grasp``
    waits :data:`CLOSE_TIME` and then lifts unless the grasp sensor says the gripper holds nothing (without a
    sensor, ``holding`` None, it lifts); then ``release`` opens the gripper and the template retries from
    ``approach``, at most :data:`GRASP_ATTEMPTS` grasps, then hands over to ``manual`` (a workspace-wide tube,
    the gripper on the user's button: the user finishes the task). A grasp lost in lift or hold also goes to
    ``release``; ``hold`` holds the arm. ``user_gripper`` (condition C1): the user's "gripper_closed" event in
    descend starts the grasp check, "gripper_opened" in lift or hold returns to descend.
    """
    approach, descend, lift = skills["approach"], skills["descend"], skills["lift"]
    mappings, cones = _orientation_parts(skills, orientation, alignment)
    world = LinearVelocityMapping("world")

    def arrived(skill: Skill) -> Guard:
        return any_of(
            all_of(phase_reached(0.5), near_end(skill, GOAL_TOLERANCE)),
            all_of(time_in_state(FALLBACK_TIME), near_end(skill, FALLBACK_TOLERANCE)),
        )

    timeout = Transition("manual", time_in_state(STATE_TIMEOUT), "time-out: the user takes over")
    lost = Transition("release", grasp_holds(False), "the gripper holds nothing")
    states = [
        TemplateState(
            "approach",
            approach,
            world,
            [Transition("descend", arrived(approach), "above the object"), timeout],
            gripper=None if user_gripper else "open",
        ),
    ]
    if user_gripper:
        states += [
            TemplateState(
                "descend",
                descend,
                world,
                [Transition("grasp", event("gripper_closed"), "the user closed the gripper"), timeout],
                back="approach",
            ),
            TemplateState(
                "grasp",
                descend,
                world,
                [
                    Transition("descend", event("gripper_opened"), "the user opened the gripper"),
                    Transition(
                        "release",
                        all_of(time_in_state(CLOSE_TIME), grasp_holds(False)),
                        "the gripper holds nothing",
                    ),
                    Transition("lift", time_in_state(CLOSE_TIME), "gripper closed"),
                ],
                back="descend",
                holds=True,
            ),
        ]
        opened = [Transition("descend", event("gripper_opened"), "the user opened the gripper")]
    else:
        states += [
            TemplateState(
                "descend",
                descend,
                world,
                [
                    Transition("grasp", arrived(descend), "fingers around the object"),
                    Transition("grasp", event("gripper"), "the user asked to grasp"),
                    timeout,
                ],
                gripper="open",
                back="approach",
            ),
            TemplateState(
                "grasp",
                descend,
                world,
                [
                    Transition(
                        "release",
                        all_of(time_in_state(CLOSE_TIME), grasp_holds(False)),
                        "the gripper holds nothing",
                    ),
                    Transition("lift", time_in_state(CLOSE_TIME), "gripper closed"),
                ],
                gripper="close",
                back="descend",
                holds=True,
            ),
        ]
        opened = []
    states += [
        TemplateState(
            "lift",
            lift,
            world,
            [
                *opened,
                lost,
                Transition("hold", arrived(lift), "lifted"),
                Transition("hold", time_in_state(STATE_TIMEOUT), "time-out with the object held: hold it"),
            ],
            back="descend",
        ),
        TemplateState("hold", lift, world, [*opened, lost], back="lift", holds=True),
        TemplateState(
            "release",
            descend,
            world,
            [
                Transition(
                    "manual",
                    all_of(time_in_state(OPEN_TIME), visits_at_least("release", GRASP_ATTEMPTS)),
                    "grasp failed again: the user takes over",
                ),
                Transition("approach", time_in_state(OPEN_TIME), "retry the grasp"),
            ],
            gripper="open",
            back="approach",
            holds=True,
        ),
        TemplateState("manual", manual_skill(), world, user_gripper=True, back="approach"),
    ]
    if orientation == "track":  # the skill states follow their skill's orientation, inside its cone
        by_skill = {
            id(skill): name for name, skill in (("approach", approach), ("descend", descend), ("lift", lift))
        }
        states = [
            dataclasses.replace(state, mapping=mappings[key], orientation_cone=cones[key])
            if (key := by_skill.get(id(state.skill))) is not None
            else state
            for state in states
        ]
    return SharedControlTemplate(states, initial="approach")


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
        mappings[name] = LinearVelocityMapping("world", orientation="track", orientation_reference=track)
    return mappings, cones
