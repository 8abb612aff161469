"""The arm's collision geometry for the controller: one capsule per moving link, fitted around the link's
collision shapes, and box obstacles, in one pinocchio GeometryModel whose distances coal computes.

Why capsules: coal's GJK on a link's collision mesh (100-150 vertices) against a box costs a few
microseconds per pair, too much for every link against every obstacle at 1 kHz; a capsule against a box costs
a fraction of that, its distance is smooth, and a capsule that contains the mesh is conservative (the true
link is at least as far from an obstacle as its capsule). Decision:
docs/decisions/0114-whole-arm-collision-rows.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from sctqp.errors import InvalidParameterError, ModelLoadError

__all__ = [
    "BoxObstacle",
    "HeldObject",
    "LinkCapsule",
    "fit_capsule",
    "geometry_points",
    "link_capsules",
    "rotation_with_z",
]


@dataclass(frozen=True)
class LinkCapsule:
    """A capsule around one link: the segment ``start`` -> ``end`` (3,) m and ``radius`` m, in the frame
    ``frame`` (a body frame of the robot's pinocchio model)."""

    frame: str
    start: np.ndarray
    end: np.ndarray
    radius: float

    @property
    def length(self) -> float:
        """Length of the capsule's segment, m."""
        return float(np.linalg.norm(self.end - self.start))


@dataclass(frozen=True)
class BoxObstacle:
    """An obstacle box: ``center`` (3,) m, ``half_extents`` (3,) m > 0 and ``rotation`` (3, 3) (box axes in
    the world), all in the world frame. ``name`` names it in messages and diagnostics; ``ignore`` lists the
    robot frames (links) not checked against it (e.g. the base links standing on the table)."""

    name: str
    center: np.ndarray
    half_extents: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    ignore: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name):
            raise InvalidParameterError(f"an obstacle's name must be a non-empty string, got {self.name!r}")
        center = _finite_array(self.center, (3,), f"obstacle {self.name!r}: center", "m")
        half = _finite_array(self.half_extents, (3,), f"obstacle {self.name!r}: half_extents", "m")
        if not np.all(half > 0.0):
            raise InvalidParameterError(
                f"obstacle {self.name!r}: half_extents must be > 0 m on every axis, got {half.tolist()}"
            )
        rotation = _finite_array(self.rotation, (3, 3), f"obstacle {self.name!r}: rotation", "")
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0.0:
            raise InvalidParameterError(f"obstacle {self.name!r}: rotation must be a rotation matrix")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "half_extents", half)
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "ignore", tuple(str(name) for name in self.ignore))

    def placement(self) -> pin.SE3:
        """The box's pose in the world (pinocchio SE3)."""
        return pin.SE3(self.rotation, self.center)


@dataclass(frozen=True)
class HeldObject:
    """An object in the hand, checked against the obstacles like a link: a cylinder of ``radius`` and
    ``height`` m whose centre is ``offset`` (3,) m from the end effector and whose axis is ``axis`` (3,),
    both in the end-effector frame."""

    radius: float
    height: float
    offset: np.ndarray
    axis: np.ndarray

    def __post_init__(self) -> None:
        for name in ("radius", "height"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.0 < value <= 1.0):
                raise InvalidParameterError(f"held object: {name} must be in (0, 1] m, got {value!r}")
        offset = _finite_array(self.offset, (3,), "held object: offset", "m")
        axis = _finite_array(self.axis, (3,), "held object: axis", "")
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise InvalidParameterError("held object: axis must be a non-zero (3,) vector")
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "axis", axis / norm)

    def placement(self) -> pin.SE3:
        """The cylinder's pose in the end-effector frame (its z axis along :attr:`axis`)."""
        return pin.SE3(rotation_with_z(self.axis), self.offset)


def _finite_array(value: ArrayLike, shape: tuple[int, ...], name: str, unit: str) -> np.ndarray:
    unit_text = f" in {unit}" if unit else ""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"{name} must be a finite {shape} array{unit_text}, got {value!r}"
        ) from None
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise InvalidParameterError(f"{name} must be a finite {shape} array{unit_text}, got {value!r}")
    return array


def rotation_with_z(axis: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) whose z column is the unit vector ``axis``."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def fit_capsule(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The capsule (start (3,), end (3,), radius) m that contains every point of ``points`` (n, 3) m.

    The axis is the points' principal direction (PCA) through the centre of their perpendicular extent; the
    radius is the largest distance of a point from that line; the segment is then shortened as far as the
    points allow (each point stays within the radius of the segment).
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 2 or not np.all(np.isfinite(points)):
        raise InvalidParameterError(f"fit_capsule needs finite (n >= 2, 3) points, got shape {points.shape}")
    mean = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - mean, full_matrices=False)
    axis = vt[0]
    along = (points - mean) @ axis
    across = points - mean - np.outer(along, axis)
    # centre the line in the perpendicular plane (midpoint of the extent along the two other directions)
    basis = vt[1:3]
    flat = across @ basis.T
    shift = 0.5 * (flat.max(axis=0) + flat.min(axis=0)) @ basis
    across = across - shift
    rho = np.linalg.norm(across, axis=1)
    radius = float(rho.max())
    reach = np.sqrt(np.maximum(radius * radius - rho * rho, 0.0))
    top = float(np.max(along - reach))
    bottom = float(np.min(along + reach))
    if bottom > top:  # a ball is enough
        bottom = top = 0.5 * (bottom + top)
    origin = mean + shift
    return origin + bottom * axis, origin + top * axis, radius


def _fibonacci_sphere(n: int) -> np.ndarray:
    """n (n, 3) unit vectors spread evenly over the sphere (the golden-angle spiral)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    angle = math.pi * (1.0 + math.sqrt(5.0)) * k
    radius = np.sqrt(1.0 - z * z)
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle), z])


_SPHERE_POINTS = _fibonacci_sphere(64)


def geometry_points(geometry: coal.CollisionGeometry) -> np.ndarray:
    """Points (n, 3) m in the geometry's own frame whose convex hull is the geometry (mesh vertices, box
    corners)."""
    if isinstance(geometry, coal.Box):
        half = np.asarray(geometry.halfSide, dtype=np.float64)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        return signs * half
    vertices = getattr(geometry, "vertices", None)
    if callable(vertices):
        return np.asarray(vertices(), dtype=np.float64).reshape(-1, 3)
    if isinstance(geometry, coal.Cylinder):
        r = float(geometry.radius) / math.cos(math.pi / 16)  # a 16-gon around the circle, not inside it
        h = float(geometry.halfLength)
        angles = np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False)
        ring = np.column_stack([r * np.cos(angles), r * np.sin(angles), np.zeros(16)])
        return np.vstack([ring - np.array([0.0, 0.0, h]), ring + np.array([0.0, 0.0, h])])
    if isinstance(geometry, (coal.Sphere, coal.Capsule)):
        # 64 points on a sphere 7 % larger than the ball: their hull (inscribed radius 0.942 of the
        # points' sphere) contains the ball
        h = float(geometry.halfLength) if isinstance(geometry, coal.Capsule) else 0.0
        ball = _SPHERE_POINTS * (float(geometry.radius) * 1.07)
        return np.vstack([ball - np.array([0.0, 0.0, h]), ball + np.array([0.0, 0.0, h])])
    raise ModelLoadError(f"cannot fit a capsule around a {type(geometry).__name__} collision geometry")


def link_capsules(robot: object, *, frames: Sequence[str] | None = None) -> list[LinkCapsule]:
    """One capsule per moving body of ``robot`` (a :class:`~sctqp.robot.model.RobotModel` loaded from MJCF),
    around its collision geoms as pinocchio reads them from the MJCF file (meshes and boxes).

    frames: the body frames to fit (default: every body that moves with a controlled joint and has collision
    geoms). Raises ModelLoadError for a robot without an MJCF source or with no collision geometry.
    """
    source = getattr(robot, "source", None)
    if source is None or str(source).lower().endswith(".urdf"):
        raise ModelLoadError("link_capsules needs a robot loaded from an MJCF file (RobotModel.from_mjcf)")
    full = pin.buildModelFromMJCF(str(source))
    try:
        geometry = pin.buildGeomFromMJCF(full, str(source), pin.GeometryType.COLLISION)
    except Exception as error:  # pinocchio raises ValueError / RuntimeError on a bad mesh path
        raise ModelLoadError(f"cannot read the collision geometry of {source}: {error}") from error
    reduced: pin.Model = robot.model  # type: ignore[attr-defined]
    points: dict[str, list[np.ndarray]] = {}
    for item in geometry.geometryObjects:
        body = full.frames[item.parentFrame]
        if not reduced.existFrame(body.name):
            continue
        if reduced.frames[reduced.getFrameId(body.name)].parentJoint == 0:
            continue  # fixed to the world: never moves, never needs a row
        in_body = body.placement.inverse() * item.placement
        local = geometry_points(item.geometry)
        scale = np.asarray(getattr(item, "meshScale", np.ones(3)), dtype=np.float64)
        points.setdefault(body.name, []).append(local * scale @ in_body.rotation.T + in_body.translation)
    if frames is not None:
        missing = [name for name in frames if name not in points]
        if missing:
            raise ModelLoadError(
                f"no moving collision geometry for frames {missing}; with geometry: {list(points)}"
            )
        points = {name: points[name] for name in frames}
    if not points:
        raise ModelLoadError(f"{source} has no collision geometry on the moving links")
    capsules = []
    for name, parts in points.items():
        start, end, radius = fit_capsule(np.vstack(parts))
        capsules.append(LinkCapsule(name, start, end, radius))
    return capsules
