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
import numba
import numpy as np
import pinocchio as pin

from sctqp.control.constraints.block import PAD_UPPER, BlockViews, TickContext, check_number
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
        max_rows: int = 8,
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


@numba.njit(cache=True)
def _closest_pairs(distances: np.ndarray, active: np.ndarray, influence: float, out: np.ndarray) -> int:
    """Write into ``out`` the indices of the active pairs with distance < ``influence``, closest first, at
    most ``out.shape[0]`` of them; return how many (a NaN distance counts as in contact: selected first)."""
    count = 0
    n_out = out.shape[0]
    for k in range(distances.shape[0]):
        if not active[k]:
            continue
        d = distances[k]
        if d != d:
            d = -math.inf
        if not d < influence:
            continue
        # insertion into the sorted prefix out[:count]
        position = count
        while position > 0:
            other = distances[out[position - 1]]
            if other != other:
                other = -math.inf
            if other <= d:
                break
            position -= 1
        if position >= n_out:
            continue
        last = min(count, n_out - 1)
        for i in range(last, position, -1):
            out[i] = out[i - 1]
        out[position] = k
        if count < n_out:
            count += 1
    return count


@numba.njit(cache=True)
def _damper_rows(
    jacobian: np.ndarray,
    supports: np.ndarray,
    selected: np.ndarray,
    count: int,
    witnesses: np.ndarray,
    distances: np.ndarray,
    parameters: np.ndarray,
    rows: np.ndarray,
    upper: np.ndarray,
    slack: np.ndarray,
) -> None:
    """The damper rows of the ``count`` selected pairs (the others padded).

    Row r = -n . J_p, with p = witnesses[r, :3] (3,) m the pair's witness point on the link, n =
    -witnesses[r, 3:6] (coal's normal points from the link to the obstacle) and J_p the Jacobian of p from
    pinocchio's joint Jacobians ``jacobian`` (6, nv) in the world frame (linear part at the world origin):
    J_p[:, k] = J_v[:, k] + J_w[:, k] x p on the columns of the link's support. parameters: [gain 1/s,
    security distance m].
    """
    gain, security = parameters[0], parameters[1]
    for r in range(rows.shape[0]):
        if r >= count:
            if upper[r] != PAD_UPPER:
                rows[r, :] = 0.0
                upper[r] = PAD_UPPER
                slack[r] = 0.0
            continue
        pair = selected[r]
        px, py, pz = witnesses[r, 0], witnesses[r, 1], witnesses[r, 2]
        nx, ny, nz = -witnesses[r, 3], -witnesses[r, 4], -witnesses[r, 5]
        for k in range(rows.shape[1]):
            if supports[pair, k]:
                vx = jacobian[0, k] + jacobian[4, k] * pz - jacobian[5, k] * py
                vy = jacobian[1, k] + jacobian[5, k] * px - jacobian[3, k] * pz
                vz = jacobian[2, k] + jacobian[3, k] * py - jacobian[4, k] * px
                rows[r, k] = -(nx * vx + ny * vy + nz * vz)
            else:
                rows[r, k] = 0.0
        distance = distances[pair]
        if not math.isfinite(distance):
            upper[r] = 0.0
        elif distance >= security:
            upper[r] = gain * (distance - security)
        elif distance >= 0.0:
            upper[r] = 0.0
        else:
            upper[r] = gain * distance  # in contact: out at gain * depth, softened by the slack
        slack[r] = -1.0 if distance < 0.0 else 0.0


@numba.njit(cache=True)
def _due_pairs(
    q: np.ndarray,
    checked_q: np.ndarray,
    checked_distance: np.ndarray,
    reach: np.ndarray,
    active: np.ndarray,
    influence: float,
    needed: np.ndarray,
    computed: np.ndarray,
    changed: np.ndarray,
    due: np.ndarray,
) -> tuple[int, int]:
    """Which pairs need coal's distance this tick: those that may be within ``influence`` m now.

    A pair last measured at distance D with the joints at checked_q[k] (nv,) rad is at least
    D - sum_i |q_i - checked_q[k, i]| reach[k, i] away now (each joint's rotation moves a point of the link at
    most by the angle times its distance from the axis), so it is skipped while that bound stays above the
    influence distance. Writes needed (n_pairs,) bool; the pairs whose need changed since the last tick go to
    ``changed`` (and ``computed`` is updated), the needed ones to ``due``. Returns (n_changed, n_due).
    """
    n_changed = 0
    n_due = 0
    for k in range(needed.shape[0]):
        need = False
        if active[k]:
            moved = 0.0
            for i in range(q.shape[0]):
                if reach[k, i] != 0.0:
                    moved += abs(q[i] - checked_q[k, i]) * reach[k, i]
            need = not (checked_distance[k] - moved >= influence)  # NaN (never measured): needed
        needed[k] = need
        if need != computed[k]:
            computed[k] = need
            changed[n_changed] = k
            n_changed += 1
        if need:
            due[n_due] = k
            n_due += 1
    return n_changed, n_due


@numba.njit(cache=True)
def _record_checks(q: np.ndarray, due: np.ndarray, n_due: int, distances: np.ndarray, checked_q: np.ndarray,
                   checked_distance: np.ndarray) -> None:  # fmt: skip
    """Remember, for each pair measured this tick (due[:n_due]), its distance and the joints q (nv,) rad."""
    for m in range(n_due):
        k = due[m]
        checked_distance[k] = distances[k]
        for i in range(q.shape[0]):
            checked_q[k, i] = q[i]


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
        self._selected = np.zeros(self.n_rows, dtype=np.int64)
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
        pair_names, pair_links, pair_extents, held_pairs = [], [], [], []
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
            geometry.addCollisionPair(pin.CollisionPair(held_id, obstacle_id))
            held_pairs.append(len(pair_names))
            pair_names.append(f"{HELD_OBJECT} / {item.name}")
            pair_links.append(ee_frame.parentJoint)
            pair_extents.append(held_extent)
        self.geometry_model = geometry
        self.geometry_data = pin.GeometryData(geometry)
        self._results = list(self.geometry_data.distanceResults)  # live references, updated in place
        self.pair_names = tuple(pair_names)
        n_pairs = len(pair_names)
        self._held_pairs = np.array(held_pairs, dtype=np.int64)
        self._active = np.ones(n_pairs, dtype=np.bool_)
        self._active[self._held_pairs] = held is not None
        supports = np.zeros((n_pairs, model.nv), dtype=np.bool_)
        # reach[k, i]: a bound on the distance of pair k's link shape from joint i's axis, m (any posture)
        reach = np.zeros((n_pairs, model.nv))
        for k, (joint, extent) in enumerate(zip(pair_links, pair_extents, strict=True)):
            chain = [int(j) for j in model.supports[joint] if j > 0]
            for position, support_joint in enumerate(chain):
                index = model.joints[support_joint].idx_v
                supports[k, index : index + model.joints[support_joint].nv] = True
                below = sum(
                    float(np.linalg.norm(model.jointPlacements[j].translation)) for j in chain[position + 1 :]
                )
                reach[k, index : index + model.joints[support_joint].nv] = below + extent
        self._supports = supports
        self._reach = reach
        self._checked_q = np.full((n_pairs, model.nv), math.nan)  # q (nv,) rad at each pair's last distance
        self._checked_distance = np.full(n_pairs, -math.inf)
        self._needed = np.zeros(n_pairs, dtype=np.bool_)
        self._computed = np.zeros(n_pairs, dtype=np.bool_)  # what pinocchio's activeCollisionPairs holds
        self._changed = np.zeros(n_pairs, dtype=np.int64)
        self._due = np.zeros(n_pairs, dtype=np.int64)
        for k in range(n_pairs):
            self.geometry_data.activeCollisionPairs[k] = False
        self.distances = np.full(n_pairs, math.inf)
        self._witnesses = np.zeros((self.n_rows, 6))  # per row: the witness point on the link, coal's normal
        self._parameters = np.array([self.settings.gain, self.settings.security_distance])
        self.reset_record()
        self.active_count = 0

    def hold(self, held: HeldObject | None) -> None:
        """Check ``held`` (an object in the hand) against the obstacles from now on; None: the hand is
        empty. Rebuilds the geometry (call it at a grasp or a release, not every tick)."""
        if held is not None and not isinstance(held, HeldObject):
            raise InvalidParameterError(f"held must be a HeldObject or None, got {held!r}")
        self._held = held
        self.set_obstacles(self.obstacles)

    def reset_record(self) -> None:
        """Forget the closest distance seen."""
        self.closest_distance = math.inf
        self.closest_pair = ""

    # ------------------------------------------------------------------ the tick
    def bind(self, views: BlockViews) -> None:
        self._views = views
        views.slack[:] = 0.0
        views.rows[:] = 0.0
        views.upper[:] = PAD_UPPER

    def update(self, tick: TickContext) -> None:
        views = self._views
        if views is None:
            return
        model, data, geometry_data = self.model, self.data, self.geometry_data
        settings = self.settings
        distances, results, due = self.distances, self._results, self._due
        pin.computeJointJacobians(model, data, tick.configuration)
        n_changed, n_due = _due_pairs(tick.q, self._checked_q, self._checked_distance, self._reach,
                                      self._active, settings.influence_distance, self._needed,
                                      self._computed, self._changed, due)  # fmt: skip
        if n_changed:
            active_pairs = geometry_data.activeCollisionPairs
            for m in range(n_changed):
                k = int(self._changed[m])
                active_pairs[k] = bool(self._computed[k])
        count = 0
        if n_due:
            pin.updateGeometryPlacements(model, data, self.geometry_model, geometry_data)
            pin.computeDistances(self.geometry_model, geometry_data)
            for m in range(n_due):
                k = int(due[m])
                distances[k] = results[k].min_distance
            _record_checks(tick.q, due, n_due, distances, self._checked_q, self._checked_distance)
            count = _closest_pairs(distances, self._needed, settings.influence_distance, self._selected)
        self.active_count = count
        if count:
            closest = int(self._selected[0])
            if distances[closest] < self.closest_distance:
                self.closest_distance = float(distances[closest])
                self.closest_pair = self.pair_names[closest]
        witnesses, selected = self._witnesses, self._selected
        for row in range(count):
            result = results[int(selected[row])]
            witnesses[row, :3] = result.getNearestPoint1()
            witnesses[row, 3:] = result.normal
        _damper_rows(self._jacobian, self._supports, selected, count, witnesses, distances, self._parameters,
                     views.rows, views.upper, views.slack)  # fmt: skip

    def pair_distances(self) -> dict[str, float]:
        """The signed distance per pair name, m, as last measured (a pair is measured every tick while it may
        be within the influence distance; inactive pairs are left out)."""
        return {
            name: float(d)
            for name, d, on in zip(self.pair_names, self.distances, self._active, strict=True)
            if on
        }
