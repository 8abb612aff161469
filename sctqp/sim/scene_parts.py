"""The parts of a MuJoCo scene around the arm: its gripper (:class:`MujocoGripper`) and the environment's
geoms (:class:`SceneGeom`, :func:`environment_geoms`), and the offscreen renderers' clean-up."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Literal

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco

from sctqp.errors import InvalidParameterError, ModelLoadError

__all__ = ["GeomKind", "MujocoGripper", "SceneGeom", "close_renderers", "environment_geoms"]

GeomKind = Literal["box", "sphere", "cylinder", "capsule", "ellipsoid"]
_GEOM_KINDS: dict[int, GeomKind] = {
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
}


@dataclass(frozen=True)
class SceneGeom:
    """One environment geom of a scene, for drawing it elsewhere (e.g. ``SkillScene.add_environment``).

    kind: MuJoCo geom type; size: MuJoCo's geom size (m): half-extents (box, ellipsoid), radius (sphere),
    radius and half-length along the local z axis (cylinder, capsule); pose: (4, 4) world transform;
    rgba: colour and opacity in [0, 1].
    """

    name: str
    kind: GeomKind
    size: tuple[float, float, float]
    pose: np.ndarray
    rgba: tuple[float, float, float, float]


class MujocoGripper:
    """A gripper driven by one MuJoCo position actuator whose control is the finger opening.

    The opening range (m per finger) is the actuator's ctrlrange: its low end is closed, its high end open
    (0 and 0.04 m for the bundled Panda).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, actuator_id: int) -> None:
        self._data = data
        self._actuator_id = int(actuator_id)
        self.name = model.actuator(actuator_id).name
        if not bool(model.actuator_ctrllimited[actuator_id]):
            raise ModelLoadError(
                f"gripper actuator {self.name!r} needs a ctrlrange (its closed and open finger openings)"
            )
        low, high = (float(v) for v in model.actuator_ctrlrange[actuator_id])
        self.closed_opening = low
        self.open_opening = high

    def open(self) -> None:
        """Command the fully open opening (the ctrlrange's high end)."""
        self._data.ctrl[self._actuator_id] = self.open_opening

    def close(self) -> None:
        """Command the closed opening (the ctrlrange's low end)."""
        self._data.ctrl[self._actuator_id] = self.closed_opening

    def set_opening(self, opening: float) -> None:
        """Command a finger opening in m per finger, clipped to [closed_opening, open_opening].

        Raises:
            InvalidParameterError: opening not a finite number.
        """
        try:
            value = float(opening)
        except (TypeError, ValueError):
            value = math.nan
        if isinstance(opening, bool) or not math.isfinite(value):
            raise InvalidParameterError(f"gripper opening must be a finite number in m, got {opening!r}")
        self._data.ctrl[self._actuator_id] = min(max(value, self.closed_opening), self.open_opening)

    @property
    def target(self) -> float:
        """The commanded opening, m per finger."""
        return float(self._data.ctrl[self._actuator_id])


def environment_geoms(model: mujoco.MjModel, data: mujoco.MjData, arm_joints: list[str]) -> list[SceneGeom]:
    """The geoms not carried by the arm (table, objects...) at their current poses (runs mj_kinematics).

    The arm is every body under the root bodies of the joints ``arm_joints``. Planes, meshes and height
    fields are left out (a plane is infinite; meshes are not needed for the bundled scenes).
    """
    mujoco.mj_kinematics(model, data)  # also after direct edits of data.qpos
    robot_roots = {int(model.body_rootid[model.jnt_bodyid[model.joint(n).id]]) for n in arm_joints}
    geoms = []
    for g in range(model.ngeom):
        kind = _GEOM_KINDS.get(int(model.geom_type[g]))
        if kind is None or int(model.body_rootid[model.geom_bodyid[g]]) in robot_roots:
            continue
        pose = np.eye(4)
        pose[:3, :3] = data.geom_xmat[g].reshape(3, 3)
        pose[:3, 3] = data.geom_xpos[g]
        material = int(model.geom_matid[g])
        rgba = model.mat_rgba[material] if material >= 0 else model.geom_rgba[g]
        name = model.geom(g).name or f"geom{g}"
        size = tuple(float(v) for v in model.geom_size[g])
        geoms.append(SceneGeom(name, kind, size, pose, tuple(float(v) for v in rgba)))
    return geoms


def close_renderers(renderers: dict[tuple[int, int], mujoco.Renderer]) -> None:
    """Close and forget every renderer in ``renderers`` (the finalizer: it holds no reference to the arm)."""
    while renderers:
        _, renderer = renderers.popitem()
        renderer.close()
