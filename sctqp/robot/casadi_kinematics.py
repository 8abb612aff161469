"""Forward kinematics (position and rotation) as casadi expressions, built from a RobotModel's pinocchio
joint placements.

For exact (non-linearised) references of the tick problem (experiments/linearisation.py), never the control
loop. casadi is an optional dependency (the ``reference`` extra); it is imported when a function is built.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.robot.model import RobotModel

__all__ = ["frame_pose_function", "frame_position_function"]

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _joint_kind(joint: Any) -> tuple[str, np.ndarray]:
    """("revolute" | "prismatic", unit axis (3,)) of a pinocchio 1-DoF or continuous joint model."""
    name = joint.shortname()
    for prefix, kind in (
        ("JointModelRUB", "revolute"),
        ("JointModelR", "revolute"),
        ("JointModelP", "prismatic"),
    ):
        if name.startswith(prefix):
            suffix = name[len(prefix) :]
            if suffix in _AXES:
                return kind, np.array(_AXES[suffix])
            if "Unaligned" in suffix:
                return kind, np.array(joint.extract().axis, dtype=np.float64)
    raise InvalidParameterError(f"casadi kinematics supports revolute and prismatic joints, got {name}")


def _frame_expressions(robot: RobotModel, frame: str | None) -> tuple[Any, Any, Any]:
    """(joint positions symbol (nv,), world position (3,), world rotation (3, 3)) of ``frame``, casadi SX."""
    import casadi as ca

    model = robot.model
    frame_id = robot.frame_id if frame is None else robot.frame_index(frame)
    positions = ca.SX.sym("positions", robot.nv)
    rotations: list[Any] = [ca.SX.eye(3)]
    translations: list[Any] = [ca.SX.zeros(3)]
    for i in range(1, model.njoints):
        joint = model.joints[i]
        kind, axis = _joint_kind(joint)
        placement = model.jointPlacements[i]
        parent = model.parents[i]
        rotation = rotations[parent] @ ca.DM(placement.rotation)
        translation = translations[parent] + rotations[parent] @ ca.DM(placement.translation)
        value = positions[joint.idx_v]
        if kind == "revolute":
            skew = ca.DM([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
            motion = ca.DM.eye(3) + ca.sin(value) * skew + (1.0 - ca.cos(value)) * (skew @ skew)
            rotation = rotation @ motion
        else:
            translation = translation + rotation @ (ca.DM(axis) * value)
        rotations.append(rotation)
        translations.append(translation)
    frame_data = model.frames[frame_id]
    parent = frame_data.parentJoint
    position = translations[parent] + rotations[parent] @ ca.DM(frame_data.placement.translation)
    frame_rotation = rotations[parent] @ ca.DM(frame_data.placement.rotation)
    return positions, position, frame_rotation


def frame_position_function(robot: RobotModel, frame: str | None = None) -> Any:
    """A casadi Function p(positions): joint positions (nv,) (rad or m; a continuous joint's angle) to the
    world position (3,) m of ``frame`` (default the end effector).

    Raises:
        InvalidParameterError: a joint that is neither revolute nor prismatic.
        ModelLoadError: unknown frame.
    """
    import casadi as ca

    positions, position, _ = _frame_expressions(robot, frame)
    return ca.Function("frame_position", [positions], [position], ["positions"], ["p"])


def frame_pose_function(robot: RobotModel, frame: str | None = None) -> Any:
    """A casadi Function (p, R)(positions): joint positions (nv,) to the world position (3,) m and rotation
    (3, 3) (world <- frame) of ``frame`` (default the end effector); raises as
    :func:`frame_position_function`."""
    import casadi as ca

    positions, position, rotation = _frame_expressions(robot, frame)
    return ca.Function("frame_pose", [positions], [position, rotation], ["positions"], ["p", "R"])
