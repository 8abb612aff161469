"""The pick's objects in the bundled scenes: the bottle (and T3's box), their sizes, frames and MuJoCo access.

The object frame of the pick skills: origin at the bottle's base centre on the table, axes of the world (the
bottle is a cylinder standing upright; a yaw would rotate the frame about z).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sctqp.robot.collision_geometry import BoxObstacle
from sctqp.tasks.task import MujocoScene

__all__ = [
    "BOTTLE_GRASP_POINT",
    "BOTTLE_HEIGHT",
    "BOTTLE_NOMINAL_BASE",
    "BOTTLE_RADIUS",
    "BOX_HALF_SIZE",
    "GRASP_MIN_OPENING",
    "GRASP_OFFSET",
    "LIFT_HEIGHT",
    "PREGRASP_OFFSET",
    "bottle_base",
    "bottle_sizes",
    "bottle_tilt",
    "nominal_object_frames",
    "place_bottle",
    "place_box",
    "place_obstacle",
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
#: The grasp holds the bottle when the closed fingers stay at least this far apart (m, both fingers).
GRASP_MIN_OPENING = 0.3 * 2 * BOTTLE_RADIUS
#: Half-extents (m) of T3's box (a tall box standing on the table, its top just above the approach path).
BOX_HALF_SIZE = (0.035, 0.035, 0.25)


def bottle_sizes() -> np.ndarray:
    """(3,) m, the bottle's extents as a person sees them (diameter, diameter, height)."""
    return np.array([2 * BOTTLE_RADIUS, 2 * BOTTLE_RADIUS, BOTTLE_HEIGHT])


def nominal_object_frames() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The object frames of the bundled pick scene at its nominal placement: name -> (rotation (3, 3), origin
    (3,) m) in the world; "bottle": world axes at :data:`BOTTLE_NOMINAL_BASE` (where a skill learned in the
    bottle's frame is anchored when no trial places the bottle elsewhere)."""
    return {"bottle": (np.eye(3), np.array(BOTTLE_NOMINAL_BASE, dtype=np.float64))}


def place_bottle(scene: MujocoScene, base: np.ndarray, yaw: float = 0.0) -> None:
    """Stand the bottle upright with its base centre at ``base`` (3,) m, rotated by ``yaw`` rad, at rest."""
    joint = scene.model.joint("bottle_free")
    address, dof = int(joint.qposadr[0]), int(joint.dofadr[0])
    position = np.asarray(base, dtype=np.float64) + np.array([0.0, 0.0, BOTTLE_HEIGHT / 2])
    scene.data.qpos[address : address + 3] = position
    scene.data.qpos[address + 3 : address + 7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    scene.data.qvel[dof : dof + 6] = 0.0
    mujoco.mj_forward(scene.model, scene.data)


def bottle_base(scene: MujocoScene) -> np.ndarray:
    """(3,) m, the bottle's base centre now (the body centre minus half its height along its axis)."""
    body = scene.data.body("bottle")
    axis = body.xmat.reshape(3, 3)[:, 2]
    return body.xpos - 0.5 * BOTTLE_HEIGHT * axis


def bottle_tilt(scene: MujocoScene) -> float:
    """Degrees between the bottle's axis and the vertical."""
    axis_z = float(scene.data.body("bottle").xmat.reshape(3, 3)[2, 2])
    return math.degrees(math.acos(min(1.0, max(-1.0, axis_z))))


def place_obstacle(scene: MujocoScene, obstacle: BoxObstacle) -> None:
    """Give the scene's static box (the geom "box" of scene_box.xml) the pose and size of ``obstacle``."""
    model = scene.model
    body = model.body("box").id
    geom = model.geom("box").id
    model.body_pos[body] = obstacle.center
    quaternion = np.zeros(4)
    mujoco.mju_mat2Quat(quaternion, obstacle.rotation.reshape(9))
    model.body_quat[body] = quaternion
    model.geom_size[geom] = obstacle.half_extents
    model.geom_rbound[geom] = float(np.linalg.norm(obstacle.half_extents))
    model.geom_aabb[geom] = [0.0, 0.0, 0.0, *obstacle.half_extents]
    mujoco.mj_forward(model, scene.data)


def place_box(scene: MujocoScene, centre_xy: np.ndarray, top: float) -> None:
    """Put T3's box (a static body) with its footprint centred at ``centre_xy`` (2,) m and its top at ``top``
    m; a box lower than its full height sinks into the table, which it cannot touch (both are static)."""
    centre = [float(centre_xy[0]), float(centre_xy[1]), float(top) - BOX_HALF_SIZE[2]]
    place_obstacle(scene, BoxObstacle("box", np.array(centre), np.array(BOX_HALF_SIZE)))
