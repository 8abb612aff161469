"""A trial's world, set up once: the task's placement in the arm's MuJoCo scene, the anchored skills, the
robot model and the arm at its start (:func:`build_world`)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sctqp.learning.threads import with_one_blas_thread
from sctqp.robot import RobotModel
from sctqp.sim.arms import ArmSpec, arm_spec
from sctqp.sim.scene import MujocoArm
from sctqp.skills import Skill
from sctqp.tasks import Task, TaskMonitor, TaskSetup, get_task
from sctqp.trials.settings import TrialSettings

__all__ = ["TrialWorld", "build_world", "scene_arm"]

_SCENES = threading.local()


def scene_arm(spec: ArmSpec, scene: str, robot: RobotModel) -> MujocoArm:
    """The arm's bundled ``scene`` ("scene" or "scene_box") as a MujocoArm, loaded once per thread, arm and
    scene (a trial resets it to a keyframe, which leaves MjData as a fresh one)."""
    arms = _SCENES.__dict__.setdefault("arms", {})
    with_box = scene == "scene_box"
    key = (spec.name, with_box, id(robot))
    if key not in arms:
        arms[key] = spec.make_arm(robot, with_box=with_box)
    return arms[key]


@dataclass
class TrialWorld:
    """Everything a trial's conditions and ticks share.

    settings; task; spec: the arm's ArmSpec; robot: pinocchio model; arm: the MuJoCo arm, reset to
    ``q_start`` (rad) with the objects placed; setup: the task's placement; skills: state skill name -> Skill
    (fresh: a correction changes only this trial's); monitor: the task's view of the scene; substeps: physics
    steps per control tick; finger_gap: () -> m between the fingers; arm_geoms: (ngeom,) bool, the arm's.
    """

    settings: TrialSettings
    task: Task
    spec: ArmSpec
    robot: RobotModel
    arm: MujocoArm
    setup: TaskSetup
    skills: dict[str, Skill]
    q_start: np.ndarray
    substeps: int
    finger_gap: Callable[[], float]
    arm_geoms: np.ndarray
    monitor: TaskMonitor | None = None

    def place(self) -> None:
        """Arm back to ``q_start``, the task's objects where the placement says, the gripper open; a fresh
        monitor (it reads the objects' start)."""
        self.arm.reset(self.q_start)
        self.task.place(self.arm, self.setup)
        gripper = self.arm.gripper
        assert gripper is not None  # every bundled scene has one
        gripper.open()
        self.monitor = self.task.monitor(self.arm, self.setup)


def _finger_gap(spec: ArmSpec, arm: MujocoArm) -> Callable[[], float]:
    qpos = arm.data.qpos
    if spec.tip_sites is not None:
        return lambda: spec.finger_gap(arm)
    # sliding pads: the finger joint positions add up to the gap
    finger_1, finger_2 = (arm.model.joint(name).qposadr[0] for name in spec.finger_joints)
    return lambda: float(qpos[finger_1] + qpos[finger_2])


@with_one_blas_thread
def build_world(settings: TrialSettings) -> TrialWorld:
    """Sample the task's placement (seeded by ``settings.seed``), anchor its skills there, load the arm's
    scene and put the arm at the start of the task's first skill, hand down (with one BLAS thread: the same
    skills whatever the caller's thread settings). Call :meth:`TrialWorld.place` (after the condition is
    built) to place the objects."""
    task = get_task(settings.task)
    spec = arm_spec(settings.arm)
    rng = np.random.default_rng(settings.seed)
    setup = task.sample(
        rng,
        perception_error=settings.perception_error,
        displacement=settings.displacement,
        skill_seed=settings.skill_seed,
        arm=settings.arm,
        obstacles=settings.obstacles,
    )
    skills = task.skills(setup, settings.skill_seed, settings.orientation == "track")
    skills.update(settings.skills or {})
    robot = spec.robot()
    arm = scene_arm(spec, task.scene, robot)
    start = skills[task.start_skill].kmp.predict_mean([task.start_phase])[0]
    q_start = spec.start_configuration(robot, start)
    model = arm.model
    arm_root = int(model.body_rootid[model.jnt_bodyid[model.joint(arm.joint_names[0]).id]])
    return TrialWorld(
        settings=settings,
        task=task,
        spec=spec,
        robot=robot,
        arm=arm,
        setup=setup,
        skills=skills,
        q_start=q_start,
        substeps=round(settings.dt / arm.timestep),
        finger_gap=_finger_gap(spec, arm),
        arm_geoms=model.body_rootid[model.geom_bodyid] == arm_root,
    )
