"""The bundled arms for the pick (Panda, Kinova JACO2 j2s6s200, UR5): scenes, grasp frames, start poses.

The pick skills are object-relative task-space skills (:func:`sctqp.sim.scenarios.pick_skills`), so one set
of skill files drives every arm: what differs per arm is here (:class:`ArmSpec`): the scene, the grasp frame
(the point held between the fingers, the end effector the controller steers), the finger joints and the
gripper's opening in metres. Also the adversarial scripted users shared by the closed-loop tests and
benchmarks/arms.py (:data:`ADVERSARIAL_USERS`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from sctqp.errors import InvalidParameterError
from sctqp.robot.ik import solve_position_ik
from sctqp.robot.model import JACO2_ARM_JOINTS, PANDA_ARM_JOINTS, UR5_ARM_JOINTS, RobotModel
from sctqp.robot.resources import find_model_file
from sctqp.sim import users as scripted
from sctqp.sim.loop import User
from sctqp.sim.scene import MujocoArm

__all__ = ["ADVERSARIAL_USERS", "ARM_NAMES", "ArmSpec", "arm_robot", "arm_spec", "hand_down_configuration"]

ARM_NAMES = ("panda", "jaco2", "ur5")

#: Adversarial scripted users (name -> a factory of a fresh, seeded user), the closed-loop tests' set.
ADVERSARIAL_USERS: dict[str, Callable[[], User]] = {
    "random": lambda: scripted.RandomUser(np.random.default_rng(1), hold_time=0.25),
    "outward_push": lambda: scripted.OutwardPushUser(forward=0.3),
    "oscillating": lambda: scripted.OscillatingUser(
        axis=(0.0, 1.0, 1.0), frequency=3.0, offset=(0.3, 0.0, 0.0)
    ),
    "stuck": lambda: scripted.StuckUser((1.0, -1.0, 1.0)),
}

_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
#: The JACO2's finger tip capsules' radius (m), subtracted from the distance of their sites.
_JACO2_TIP_RADIUS = 0.009


@dataclass(frozen=True)
class ArmSpec:
    """What the pick needs to know about one bundled arm.

    name: "panda", "jaco2" or "ur5"; folder: its folder under models/ (scene.xml, scene_box.xml);
    joints: the controlled joints; grasp_frame: the MJCF site held between the fingers (the controlled end
    effector); finger_joints: the two finger joints; gripper_actuator: the gripper's actuator name;
    tip_sites: sites at the two finger tips (JACO2), or None when the fingers are sliding pads whose joint
    positions add up to the gap (Panda, UR5); hand_down_start: start poses keep the home pose's hand
    orientation exactly (else position IK from home, the Panda's study start); hand_alignment: (3, 3) the
    rotation from the grasp frame to the hand frame the pick demonstrations were recorded in (the Panda's
    ``ee_site``: z the approach axis, y across the fingers), R_hand = R_grasp @ hand_alignment, for the
    skills' orientation (:meth:`sctqp.learning.OrientationTrack.for_end_effector`).
    """

    name: str
    folder: str
    joints: tuple[str, ...]
    grasp_frame: str
    finger_joints: tuple[str, str]
    gripper_actuator: str = "gripper"
    tip_sites: tuple[str, str] | None = None
    hand_down_start: bool = True
    hand_alignment: tuple[tuple[float, float, float], ...] = _IDENTITY

    def alignment(self) -> np.ndarray:
        """(3, 3) ``hand_alignment`` as an array."""
        return np.array(self.hand_alignment, dtype=np.float64)

    def scene_path(self, with_box: bool = False) -> Path:
        """models/<folder>/scene.xml, or scene_box.xml (the same with the study's T3 box)."""
        return find_model_file(f"{self.folder}/{'scene_box.xml' if with_box else 'scene.xml'}")

    def robot(self) -> RobotModel:
        """The arm's RobotModel with the grasp frame as end effector (cached: treat it as read-only)."""
        return arm_robot(self.name)

    def make_arm(self, robot: RobotModel | None = None, *, with_box: bool = False) -> MujocoArm:
        """A MujocoArm on the arm's scene, its end-effector site the grasp frame."""
        return MujocoArm(
            self.scene_path(with_box),
            robot if robot is not None else self.robot(),
            ee_site=self.grasp_frame,
            gripper_actuator=self.gripper_actuator,
        )

    def finger_gap(self, arm: MujocoArm) -> float:
        """m between the fingers now (pads: the sum of the finger joint positions; JACO2: the tips' gap)."""
        data = arm.data
        if self.tip_sites is None:
            model = arm.model
            return float(sum(data.qpos[model.joint(name).qposadr[0]] for name in self.finger_joints))
        first, second = (data.site(name).xpos for name in self.tip_sites)
        return max(0.0, float(np.linalg.norm(first - second)) - 2.0 * _JACO2_TIP_RADIUS)

    def start_configuration(self, robot: RobotModel, position: np.ndarray) -> np.ndarray:
        """(nq,) rad: the grasp frame at ``position`` (3,) m, the hand pointing down (from the home pose)."""
        if self.hand_down_start:
            return hand_down_configuration(robot, position)
        return solve_position_ik(robot, position, robot.q_home)


_SPECS = {
    "panda": ArmSpec(
        "panda",
        "panda",
        PANDA_ARM_JOINTS,
        "ee_site",
        ("panda_finger_joint1", "panda_finger_joint2"),
        hand_down_start=False,
    ),
    "jaco2": ArmSpec(
        "jaco2",
        "jaco2",
        JACO2_ARM_JOINTS,
        "grasp_site",
        ("j2s6s200_joint_finger_1", "j2s6s200_joint_finger_2"),
        tip_sites=("j2s6s200_finger_tip_1", "j2s6s200_finger_tip_2"),
        hand_alignment=((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0)),  # approach axis: the frame's x
    ),
    "ur5": ArmSpec(
        "ur5",
        "ur5",
        UR5_ARM_JOINTS,
        "grasp_site",
        ("gripper_finger_joint1", "gripper_finger_joint2"),
        hand_alignment=((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),  # fingers across the frame's x
    ),
}


def arm_spec(name: str) -> ArmSpec:
    """The :class:`ArmSpec` of a bundled arm.

    Raises:
        InvalidParameterError: ``name`` is not one of :data:`ARM_NAMES`.
    """
    if not isinstance(name, str) or name not in _SPECS:
        raise InvalidParameterError(f"arm must be one of {ARM_NAMES}, got {name!r}")
    return _SPECS[name]


@functools.lru_cache(maxsize=len(ARM_NAMES))
def arm_robot(name: str) -> RobotModel:
    """The RobotModel of bundled arm ``name`` whose end effector is its grasp frame (cached per arm)."""
    spec = arm_spec(name)
    path = find_model_file(f"{spec.folder}/{spec.folder}.xml")
    return RobotModel.from_mjcf(path, spec.grasp_frame, joints=spec.joints)


def hand_down_configuration(
    robot: RobotModel, position: np.ndarray, *, iterations: int = 300, tolerance: float = 1e-6
) -> np.ndarray:
    """(nq,) rad with the end effector at ``position`` (3,) m and its orientation that of ``robot.q_home``.

    The bundled arms' home poses point the hand down, so this keeps it pointing down. Damped least squares on
    the 6-D pose error from q_home, bounded joints clipped to their limits.

    Raises:
        InvalidParameterError: the pose is not reached within ``tolerance`` (m, rad).
    """
    target = np.asarray(position, dtype=np.float64)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise InvalidParameterError(f"position must be 3 finite numbers in m, got {position!r}")
    q = robot.q_home.copy()
    _, rotation, _ = robot.kinematics(q)
    wanted = rotation.copy()
    error = np.zeros(6)
    for _ in range(iterations):
        p, rotation, jacobian = robot.kinematics(q)
        error[:3] = target - p
        error[3:] = pin.log3(wanted @ rotation.T)
        if float(np.linalg.norm(error)) < tolerance:
            return q
        step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + 1e-4 * np.eye(6), error)
        q = robot.clip_to_limits(robot.integrate(q, step, 1.0))
    p, rotation, _ = robot.kinematics(q)
    error[:3] = target - p
    error[3:] = pin.log3(wanted @ rotation.T)
    residual = float(np.linalg.norm(error))
    if not math.isfinite(residual) or residual >= tolerance:
        raise InvalidParameterError(
            f"no hand-down configuration of {robot!r} puts the end effector at {target} "
            f"(residual {residual:.2e})"
        )
    return q
