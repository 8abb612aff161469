"""Whole-arm collision avoidance: every link of the arm (and an object in the hand) kept out of the scene's
obstacle boxes, one velocity-damper row per close pair (a
:class:`~sctqp.control.constraints.block.ConstraintBlock`).

Each tick, pinocchio places the links' capsules (:func:`~sctqp.robot.collision_geometry.link_capsules`) and
coal gives, for every (link, obstacle) pair, the signed distance d and the witness points. For the
``max_rows`` closest pairs with d below ``influence_distance``, with p the witness point on the link, n the
unit normal from the obstacle to the link and J_p (3, nv) the Jacobian of p:

    -n . J_p v <= gain (d - security_distance)

so d decreases at most exponentially towards ``security_distance`` and never below it. Between 0 and the
security distance the row forbids any approach (bound 0); a pair already in contact (d < 0, a start there)
is pushed out at ``gain * d``, softened by the shared slack so that the QP stays feasible. mc_rtc's
CollisionConstraint and mink's CollisionAvoidanceLimit have this shape (Faverjon and Tournassoud's velocity
damper). Why capsules and boxes: docs/decisions/0114-whole-arm-collision-rows.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import coal
import numpy as np
import pinocchio as pin

from sctqp.control.constraints import _collision_kernels as kernels
from sctqp.control.constraints.block import BlockViews, TickContext, check_number, pad_rows
from sctqp.errors import InvalidParameterError
from sctqp.robot.collision_geometry import (
    BoxObstacle,
    HeldObject,
    LinkCapsule,
    link_capsules,
    rotation_with_z,
)

__all__ = ["ArmCollisionAvoidance", "CollisionSettings"]

HELD_OBJECT = "held object"


class CollisionSettings:
    """Parameters of the collision rows.

    security_distance m >= 0: the smallest distance allowed between a capsule and an obstacle;
    influence_distance m > security_distance: a pair farther than this has no row; gain 1/s > 0: the
    damper's rate (keep gain * dt well below 1); max_rows >= 1: rows reserved in the QP (the closest pairs
    within the influence distance get them).
    """

    __slots__ = ("gain", "influence_distance", "max_rows", "security_distance")

    def __init__(
        self,
        security_distance: float = 0.01,
        influence_distance: float = 0.08,
        gain: float = 8.0,
        max_rows: int = 4,
    ) -> None:
        self.security_distance = check_number(security_distance, "security_distance", "m", allow_zero=True)
        self.influence_distance = check_number(influence_distance, "influence_distance", "m")
        if not self.influence_distance > self.security_distance:
            raise InvalidParameterError(
                f"influence_distance ({influence_distance!r} m) must be larger than security_distance "
                f"({security_distance!r} m)"
            )
        self.gain = check_number(gain, "gain", "1/s")
        if (
            isinstance(max_rows, bool)
            or not isinstance(max_rows, (int, np.integer))
            or not 1 <= max_rows <= 64
        ):
            raise InvalidParameterError(f"max_rows must be an integer in [1, 64], got {max_rows!r}")
        self.max_rows = int(max_rows)


class ArmCollisionAvoidance:
    """Keep the arm's links (and a held object) at least ``settings.security_distance`` from box obstacles.

    robot: a :class:`~sctqp.robot.model.RobotModel` loaded from MJCF; obstacles: :class:`BoxObstacle`s in the
    world; capsules: the links' capsules (default :func:`link_capsules` of the robot); settings:
    :class:`CollisionSettings`.

    Attributes (after each tick): ``distances`` (n_pairs,) m, signed, per (link, obstacle) pair (inf for an
    inactive pair); ``pair_names`` their "link / obstacle" names; ``closest_distance`` the smallest distance
    seen since construction or :meth:`reset_record`; ``closest_pair`` its name; ``active_count`` the rows in
    use this tick.
    """

    def __init__(
        self,
        robot: object,
        obstacles: Sequence[BoxObstacle] = (),
        *,
        capsules: Sequence[LinkCapsule] | None = None,
        settings: CollisionSettings | None = None,
    ) -> None:
        model = getattr(robot, "model", None)
        if not isinstance(model, pin.Model):
            raise InvalidParameterError(f"robot must be a RobotModel, got {type(robot).__name__}")
        self.settings = settings if settings is not None else CollisionSettings()
        if not isinstance(self.settings, CollisionSettings):
            raise InvalidParameterError(f"settings must be a CollisionSettings, got {self.settings!r}")
        self.robot = robot
        self.model: pin.Model = model
        self.data = model.createData()
        self.capsules = tuple(capsules) if capsules is not None else tuple(link_capsules(robot))
        for capsule in self.capsules:
            if not isinstance(capsule, LinkCapsule) or not model.existFrame(capsule.frame):
                raise InvalidParameterError(
                    f"capsules must be LinkCapsules on frames of the robot, got {capsule!r}"
                )
        self.end_effector_frame = int(robot.frame_id)  # type: ignore[attr-defined]
        self.n_rows = self.settings.max_rows
        self._jacobian = self.data.J  # pinocchio's joint Jacobians (6, nv), a view updated in place
        self._views: BlockViews | None = None
        self._held: HeldObject | None = None
        self.set_obstacles(obstacles)

    # ------------------------------------------------------------------ set-up (outside the tick)
    def set_obstacles(self, obstacles: Sequence[BoxObstacle]) -> None:
        """Replace the obstacles (builds the geometry model; not for the tick)."""
        obstacles = tuple(obstacles)
        for item in obstacles:
            if not isinstance(item, BoxObstacle):
                raise InvalidParameterError(f"obstacles must be BoxObstacles, got {item!r}")
        names = [item.name for item in obstacles]
        if len(set(names)) != len(names):
            raise InvalidParameterError(f"obstacle names must be distinct, got {names}")
        frames = {capsule.frame for capsule in self.capsules}
        for item in obstacles:
            unknown = sorted(set(item.ignore) - frames)
            if unknown:
                raise InvalidParameterError(
                    f"obstacle {item.name!r} ignores {unknown}, which are not capsule frames: "
                    f"{sorted(frames)}"
                )
        self.obstacles = obstacles
        model = self.model
        geometry = pin.GeometryModel()
        link_ids, parents, extents = [], [], []
        for capsule in self.capsules:
            frame = model.frames[model.getFrameId(capsule.frame)]
            axis = capsule.end - capsule.start
            length = float(np.linalg.norm(axis))
            direction = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
            local = pin.SE3(rotation_with_z(direction), 0.5 * (capsule.start + capsule.end))
            shape = coal.Capsule(capsule.radius, length)  # coal takes the full length (lz)
            in_joint = frame.placement * local
            ends = [in_joint.act(np.array([0.0, 0.0, h])) for h in (-0.5 * length, 0.5 * length)]
            extents.append(max(float(np.linalg.norm(end)) for end in ends) + capsule.radius)
            link_ids.append(
                geometry.addGeometryObject(
                    pin.GeometryObject(capsule.frame, frame.parentJoint, frame.placement * local, shape)
                )
            )
            parents.append(frame.parentJoint)
        ee_frame = model.frames[self.end_effector_frame]
        held = self._held
        held_shape = coal.Cylinder(held.radius, held.height) if held else coal.Cylinder(0.01, 0.01)
        held_local = held.placement() if held else pin.SE3.Identity()
        held_in_joint = ee_frame.placement * held_local
        held_id = geometry.addGeometryObject(
            pin.GeometryObject(HELD_OBJECT, ee_frame.parentJoint, held_in_joint, held_shape)
        )
        held_extent = float(np.linalg.norm(held_in_joint.translation)) + (
            math.hypot(held.radius, 0.5 * held.height) if held else 0.0
        )
        obstacle_ids = [
            geometry.addGeometryObject(
                pin.GeometryObject(
                    f"obstacle {item.name}", 0, item.placement(), coal.Box(*(2.0 * item.half_extents))
                )
            )
            for item in obstacles
        ]
        pair_names, pair_links, pair_extents, pair_obstacles, held_pairs = [], [], [], [], []
        for item, obstacle_id in zip(obstacles, obstacle_ids, strict=True):
            for capsule, link_id, parent, extent in zip(
                self.capsules, link_ids, parents, extents, strict=True
            ):
                if capsule.frame in item.ignore:
                    continue
                geometry.addCollisionPair(pin.CollisionPair(link_id, obstacle_id))
                pair_names.append(f"{capsule.frame} / {item.name}")
                pair_links.append(parent)
                pair_extents.append(extent)
                pair_obstacles.append(item)
            geometry.addCollisionPair(pin.CollisionPair(held_id, obstacle_id))
            held_pairs.append(len(pair_names))
            pair_names.append(f"{HELD_OBJECT} / {item.name}")
            pair_links.append(ee_frame.parentJoint)
            pair_extents.append(held_extent)
            pair_obstacles.append(item)
        self.geometry_model = geometry
        self.geometry_data = pin.GeometryData(geometry)
        self._results = list(self.geometry_data.distanceResults)  # live references, updated in place
        self.pair_names = tuple(pair_names)
        n_pairs = len(pair_names)
        self._held_pairs = np.array(held_pairs, dtype=np.int64)
        # packed per-pair state (layouts in sctqp.control.constraints._collision_kernels)
        joints = np.zeros((n_pairs, 2, model.nv))
        joints[:, kernels.CHECKED_Q] = math.nan
        for k, (joint, extent) in enumerate(zip(pair_links, pair_extents, strict=True)):
            chain = [int(j) for j in model.supports[joint] if j > 0]
            for position, support_joint in enumerate(chain):
                index = model.joints[support_joint].idx_v
                below = sum(
                    float(np.linalg.norm(model.jointPlacements[j].translation)) for j in chain[position + 1 :]
                )
                joints[k, kernels.REACH, index : index + model.joints[support_joint].nv] = below + extent
        pairs = np.zeros((n_pairs, kernels.PAIR_SIZE))
        pairs[:, kernels.DISTANCE] = math.inf
        pairs[:, kernels.CHECKED_DISTANCE] = -math.inf
        for k, item in enumerate(pair_obstacles):
            pairs[k, kernels.BOX_CENTER : kernels.BOX_CENTER + 3] = item.center
            pairs[k, kernels.BOX_ROTATION : kernels.BOX_ROTATION + 9] = item.rotation.reshape(9)
            pairs[k, kernels.BOX_HALF : kernels.BOX_HALF + 3] = item.half_extents
        flags = np.zeros((n_pairs, 3), dtype=np.int8)
        flags[:, kernels.ACTIVE] = 1
        flags[self._held_pairs, kernels.ACTIVE] = held is not None
        self._joints, self._pairs, self._flags = joints, pairs, flags
        self._order = np.zeros((3, max(n_pairs, self.n_rows)), dtype=np.int64)
        self.distances = pairs[:, kernels.DISTANCE]  # a view: m, per pair, as last measured
        for k in range(n_pairs):
            self.geometry_data.activeCollisionPairs[k] = False
        self._witnesses = np.zeros((self.n_rows, 3))  # per row: coal's witness point on the link, m
        settings = self.settings
        self._parameters = np.array([settings.gain, settings.security_distance, settings.influence_distance])
        self.reset_record()
        self.active_count = 0

    def hold(self, held: HeldObject | None) -> None:
        """Check ``held`` (an object in the hand) against the obstacles from now on; None: the hand is
        empty. Rebuilds the geometry (call it at a grasp or a release, not every tick)."""
        if held is not None and not isinstance(held, HeldObject):
            raise InvalidParameterError(f"held must be a HeldObject or None, got {held!r}")
        self._held = held
        self.set_obstacles(self.obstacles)

    def measure_every_pair(self) -> None:
        """From now on coal measures every pair every tick (no pair is skipped as far): for checks and
        studies of the geometry, not for the control loop."""
        reach = self._joints[:, kernels.REACH]
        reach[reach != 0.0] = math.inf

    def reset_record(self) -> None:
        """Forget the closest distance seen."""
        self.closest_distance = math.inf
        self.closest_pair = ""

    # ------------------------------------------------------------------ the tick
    def bind(self, views: BlockViews) -> None:
        self._views = views
        pad_rows(views)

    def update(self, tick: TickContext) -> None:
        views = self._views
        if views is None:
            return
        model, data, geometry_data = self.model, self.data, self.geometry_data
        joints, pairs, order, parameters = self._joints, self._pairs, self._order, self._parameters
        pin.forwardKinematics(model, data, tick.configuration)
        n_changed, n_due = kernels.due_pairs(tick.q, joints, pairs, self._flags, order, parameters)
        if n_changed:
            active_pairs, computed = geometry_data.activeCollisionPairs, self._flags[:, kernels.COMPUTED]
            for m in range(n_changed):
                k = int(order[kernels.CHANGED, m])
                active_pairs[k] = bool(computed[k])
        count = 0
        results = self._results
        if n_due:
            pin.updateGeometryPlacements(model, data, self.geometry_model, geometry_data)
            pin.computeDistances(self.geometry_model, geometry_data)
            distances = self.distances
            for k in order[kernels.DUE, :n_due].tolist():
                distances[k] = results[k].min_distance
            count = kernels.record_and_select(tick.q, n_due, joints, pairs, order, parameters, self.n_rows)
        self.active_count = count
        witnesses = self._witnesses
        if count:
            selected = order[kernels.SELECTED, :count].tolist()
            closest = selected[0]
            if pairs[closest, kernels.DISTANCE] < self.closest_distance:
                self.closest_distance = float(pairs[closest, kernels.DISTANCE])
                self.closest_pair = self.pair_names[closest]
            pin.computeJointJacobians(model, data)  # from the placements of forwardKinematics above
            for row, k in enumerate(selected):
                witnesses[row] = results[k].getNearestPoint1()
        kernels.damper_rows(self._jacobian, joints, pairs, order, count, witnesses, parameters, views.rows,
                            views.upper, views.slack)  # fmt: skip

    def pair_distances(self) -> dict[str, float]:
        """The signed distance per pair name, m, as last measured (a pair is measured every tick while it may
        be within the influence distance; inactive pairs are left out)."""
        return {
            name: float(d)
            for name, d, on in zip(
                self.pair_names, self.distances, self._flags[:, kernels.ACTIVE], strict=True
            )
            if on
        }
