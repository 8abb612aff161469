"""Ready-made closed-loop scenarios on the bundled Panda scene: the demo, experiments and benchmarks use them.

:func:`build_panda_setup` learns (or takes) a skill, loads the Panda model for pinocchio and MuJoCo, places
the arm at the start of the skill's directrix with the hand pointing down, and wires a
:class:`~sctqp.control.controller.SharedController` into a :class:`~sctqp.sim.loop.ClosedLoop`, together with
a set of scripted users (cooperative and adversarial).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sctqp import moved_attributes
from sctqp.control.controller import ControllerConfig, SharedController
from sctqp.control.input_mapping import LinearVelocityMapping
from sctqp.demos import DemonstrationSet, load_example_demonstrations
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
from sctqp.skills import Skill
from sctqp.templates import InputMapping

__all__ = ["PandaSetup", "build_panda_setup", "scripted_users"]

#: Names this module held before the pick moved to :mod:`sctqp.tasks.pick` (deprecated here, one release).
_MOVED_TO_PICK = (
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
    "build_pick_states",
    "build_pick_template",
    "load_pick_demonstrations",
    "load_pick_orientations",
    "manual_skill",
    "pick_skills",
)
__getattr__ = moved_attributes(__name__, "sctqp.tasks.pick", _MOVED_TO_PICK)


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
