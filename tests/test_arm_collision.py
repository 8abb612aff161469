"""Whole-arm collision rows (sctqp.control.ArmCollisionAvoidance) on the Panda, JACO2 and UR5, closed loop in
MuJoCo: an obstacle placed where the arm's own links pass while its hand follows the pick's approach tube.

The distances checked are MuJoCo's (``mj_geomDistance`` between the obstacle and every collision geom of the
arm: its meshes, boxes and capsules), not the controller's capsules: with the rows every link stays at least
the security distance away (less the servo's tracking lag), and without them the same run collides.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from sctqp.control import ControllerConfig, LinearVelocityMapping, SharedController
from sctqp.control.constraints.arm_collision import ArmCollisionAvoidance, CollisionSettings
from sctqp.control.constraints.block import BlockViews
from sctqp.errors import InvalidParameterError, ModelLoadError
from sctqp.robot.collision_geometry import (
    BoxObstacle,
    HeldObject,
    fit_capsule,
    geometry_points,
    link_capsules,
)
from sctqp.robot.model import RobotModel
from sctqp.sim import users as scripted
from sctqp.sim.arms import ARM_NAMES, arm_spec
from sctqp.sim.loop import ClosedLoop
from sctqp.tasks.pick import BOTTLE_NOMINAL_BASE, pick_skills
from sctqp.templates import anchor_skill

SECURITY = 0.02  # m
#: How much closer than the security distance MuJoCo may measure a link (the servo lags the commanded
#: velocity by a few ms; the capsules contain the meshes, so this is only the lag).
LAG_TOLERANCE = 0.006  # m
#: The links whose paths the obstacle may be put on: each arm's elbow, forearm and wrist.
FOREARM = {
    "panda": ("panda_link4", "panda_link5", "panda_link6"),
    "jaco2": ("j2s6s200_link_3", "j2s6s200_link_4"),
    "ur5": ("forearm_link", "wrist_1_link"),
}
BOX_HALF = np.array([0.04, 0.04, 0.04])  # m, the obstacle (scene_box.xml's box, resized)
DURATION = 6.0  # s
#: How far the arm must be from the box at the start (m): more than the security distance, so the run
#: starts legal (the UR5's links sweep little room, so less than the influence distance).
START_CLEARANCE = SECURITY + 0.02
#: Where the box may stand around a link's point (m), tried in this order.
SHIFTS = [[0.0, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, -0.05, 0.0], [0.0, 0.0, -0.05], [-0.05, 0.0, 0.0],
          [0.0, 0.0, 0.05]]  # fmt: skip


# ---------------------------------------------------------------------------------------------- geometry
def test_a_fitted_capsule_contains_every_point_and_is_tight_on_a_cylinder() -> None:
    rng = np.random.default_rng(0)
    angles = rng.uniform(0, 2 * math.pi, 400)
    heights = rng.uniform(-0.2, 0.2, 400)
    radii = 0.05 * np.sqrt(rng.uniform(0, 1, 400))
    points = np.column_stack([radii * np.cos(angles), radii * np.sin(angles), heights]) + np.array(
        [0.3, -0.1, 0.5]
    )
    start, end, radius = fit_capsule(points)
    axis = (end - start) / np.linalg.norm(end - start)
    t = np.clip((points - start) @ axis, 0.0, np.linalg.norm(end - start))
    distances = np.linalg.norm(points - (start + np.outer(t, axis)), axis=1)
    assert distances.max() <= radius + 1e-12
    assert radius == pytest.approx(0.05, abs=0.005)
    assert abs(axis[2]) > 0.99
    with pytest.raises(InvalidParameterError, match="points"):
        fit_capsule(np.zeros((1, 3)))


@pytest.mark.parametrize("name", ARM_NAMES)
def test_each_link_capsule_contains_its_collision_mesh(name: str) -> None:
    robot = arm_spec(name).robot()
    capsules = link_capsules(robot)
    assert len(capsules) >= 6
    full = pin.buildModelFromMJCF(str(robot.source))
    geometry = pin.buildGeomFromMJCF(full, str(robot.source), pin.GeometryType.COLLISION)
    by_frame = {capsule.frame: capsule for capsule in capsules}
    checked = 0
    for item in geometry.geometryObjects:
        frame = full.frames[item.parentFrame]
        if frame.name not in by_frame:
            continue
        capsule = by_frame[frame.name]
        local = frame.placement.inverse() * item.placement
        points = geometry_points(item.geometry) @ local.rotation.T + local.translation
        axis = capsule.end - capsule.start
        length = np.linalg.norm(axis)
        t = np.clip((points - capsule.start) @ axis / max(length, 1e-12) ** 2, 0.0, 1.0)
        distances = np.linalg.norm(points - (capsule.start + np.outer(t, axis)), axis=1)
        assert distances.max() <= capsule.radius + 1e-9, frame.name
        checked += 1
    assert checked >= 5


def test_bad_obstacles_settings_and_robots_are_refused() -> None:
    with pytest.raises(InvalidParameterError, match="half_extents"):
        BoxObstacle("b", [0, 0, 0], [0.1, 0.0, 0.1])
    with pytest.raises(InvalidParameterError, match="center"):
        BoxObstacle("b", [0, np.nan, 0], [0.1, 0.1, 0.1])
    with pytest.raises(InvalidParameterError, match="rotation"):
        BoxObstacle("b", [0, 0, 0], [0.1, 0.1, 0.1], rotation=2 * np.eye(3))
    with pytest.raises(InvalidParameterError, match="influence_distance"):
        CollisionSettings(security_distance=0.05, influence_distance=0.05)
    with pytest.raises(InvalidParameterError, match="max_rows"):
        CollisionSettings(max_rows=0)
    with pytest.raises(InvalidParameterError, match="radius"):
        HeldObject(0.0, 0.2, [0, 0, 0], [0, 0, 1])
    robot = RobotModel.panda()
    with pytest.raises(InvalidParameterError, match="ignores"):
        ArmCollisionAvoidance(robot, [BoxObstacle("b", [1, 0, 0], [0.1] * 3, ignore=("no_link",))])
    with pytest.raises(InvalidParameterError, match="distinct"):
        ArmCollisionAvoidance(robot, [BoxObstacle("b", [1, 0, 0], [0.1] * 3)] * 2)
    with pytest.raises(ModelLoadError, match="MJCF"):
        link_capsules(RobotModel.from_example_robot_data("panda", "panda_hand"))


def test_the_rows_match_a_finite_difference_of_the_distance() -> None:
    """Each row is -d(distance)/dv: moving the joints by v dt changes coal's distance by -row . v dt."""
    robot = arm_spec("panda").robot()
    q = robot.q_home.copy()
    pin.forwardKinematics(robot.model, robot.data, q)
    elbow = robot.data.oMi[4].translation
    block = ArmCollisionAvoidance(
        robot,
        [BoxObstacle("box", elbow + np.array([0.0, 0.16, 0.0]), [0.05, 0.05, 0.05])],
        settings=CollisionSettings(security_distance=0.01, influence_distance=0.2, max_rows=4),
    )
    controller = SharedController(robot, _approach(), LinearVelocityMapping(), extra_blocks=[block])
    controller.step(q, np.zeros(3), 0.0, 0.0)
    assert block.active_count >= 1
    rows = controller.qp.C[-block.n_rows :, : robot.nv]
    distances = dict(block.pair_distances())
    selected = [block.pair_names[k] for k in block._order[2, : block.active_count]]
    rng = np.random.default_rng(3)
    for _ in range(5):
        v = rng.normal(size=robot.nv)
        dt = 1e-6
        moved = robot.integrate(q, v, dt)
        block.update(_context(controller, moved))
        after = block.pair_distances()
        for row, name in enumerate(selected):
            change = (after[name] - distances[name]) / dt
            assert change == pytest.approx(-rows[row] @ v, rel=1e-3, abs=1e-4), name
        block.update(_context(controller, q))


def test_far_pairs_are_skipped_until_the_joints_could_bring_them_close() -> None:
    robot = arm_spec("panda").robot()
    block = ArmCollisionAvoidance(robot, [BoxObstacle("far", [0.0, 1.5, 0.3], [0.05, 0.05, 0.05])])
    controller = SharedController(robot, _approach(), LinearVelocityMapping(), extra_blocks=[block])
    q = robot.q_home.copy()
    controller.step(q, np.zeros(3), 0.0, 0.0)
    assert not block._flags[:, 1].any()  # every pair is far: measured once, then skipped
    before = block.distances.copy()
    q2 = q.copy()
    q2[0] += 0.01
    controller.step(q2, np.zeros(3), 0.0, 0.0)
    np.testing.assert_array_equal(block.distances, before)  # skipped, not measured again
    q3 = q.copy()
    q3[0] += 1.2  # turns the arm towards the box: the bound falls below the influence distance
    controller.step(q3, np.zeros(3), 0.0, 0.0)
    assert not np.array_equal(block.distances, before)


# ---------------------------------------------------------------------------------------------- closed loop
def _approach():
    base = np.asarray(BOTTLE_NOMINAL_BASE, dtype=np.float64)
    return anchor_skill(pick_skills(0)["approach"], np.eye(3), base).cylinder


def _context(controller: SharedController, q: np.ndarray):
    tick = controller._tick
    tick.q = q
    tick.configuration = q
    return tick


def _robot_geoms(model) -> list[int]:
    return [g for g in range(model.ngeom) if model.geom_contype[g] == 2]


def _run(name: str, user, box: np.ndarray | None, with_rows: bool):
    spec = arm_spec(name)
    robot = spec.robot()
    cylinder = _approach()
    arm = spec.make_arm(robot, with_box=True)
    model = arm.model
    body = model.body("box").id
    model.body_pos[body] = box if box is not None else [0.0, 3.0, -0.3]
    box_geom = _resize_box(model)
    mujoco.mj_forward(model, arm.data)
    blocks = []
    if with_rows:
        obstacle = BoxObstacle("box", model.body_pos[body].copy(), BOX_HALF)
        blocks = [
            ArmCollisionAvoidance(robot, [obstacle], settings=CollisionSettings(security_distance=SECURITY))
        ]
    controller = SharedController(robot, cylinder, LinearVelocityMapping(), ControllerConfig(dt=1e-3),
                                  extra_blocks=blocks)  # fmt: skip
    loop = ClosedLoop(arm, controller, control_rate=1000.0)
    q0 = spec.start_configuration(robot, cylinder.centers[2])
    geoms = _robot_geoms(model)
    closest = [math.inf]
    fromto = np.zeros(6)

    def watched(t, observation):  # MuJoCo's own distance, every 10 ms
        if round(t * 1000) % 10 == 0:
            for g in geoms:
                d = mujoco.mj_geomDistance(model, arm.data, g, box_geom, 0.2, fromto)
                closest[0] = min(closest[0], d)
        return user(t, observation)

    rollout = loop.run(watched, DURATION, q0=q0)
    return rollout, closest[0], robot


def _box_distance(center: np.ndarray, half: np.ndarray, point: np.ndarray) -> float:
    return float(np.linalg.norm(np.maximum(np.abs(point - center) - half, 0.0)))


def _mujoco_clearance(arm, q: np.ndarray, box_geom: int) -> float:
    """MuJoCo's smallest distance m between the arm's collision geoms and the box with the arm at q."""
    arm.reset(q)
    fromto = np.zeros(6)
    return min(
        mujoco.mj_geomDistance(arm.model, arm.data, g, box_geom, 0.3, fromto) for g in _robot_geoms(arm.model)
    )


def _obstacle_on_the_forearm(name: str) -> np.ndarray:
    """A box centre (3,) m on a forearm or wrist link's path in a free run, such that the free run's arm
    (its MuJoCo geoms) goes 1 cm or more into it, while the arm at the start is clear of it by
    START_CLEARANCE and the hand's path by 6 cm: the hand's tube is free, only the links meet the box."""
    rollout, _, robot = _run(name, scripted.AlongDirectrixUser(speed=0.8), None, with_rows=False)
    data = robot.model.createData()
    hand_path = rollout.ee_position[::20]
    arm = arm_spec(name).make_arm(robot, with_box=True)
    box_geom = _resize_box(arm.model)
    body = arm.model.body("box").id
    samples = rollout.q[:: len(rollout.q) // 40]
    for capsule in (c for c in link_capsules(robot) if c.frame in FOREARM[name]):
        for index in np.linspace(len(rollout.q) // 3, len(rollout.q) - 1, 8).astype(int):
            pin.forwardKinematics(robot.model, data, rollout.q[index])
            pin.updateFramePlacements(robot.model, data)
            middle = data.oMf[robot.model.getFrameId(capsule.frame)].act(0.5 * (capsule.start + capsule.end))
            for shift in SHIFTS:
                center = middle + np.array(shift)
                if min(_box_distance(center, BOX_HALF, p) for p in hand_path) < 0.06:
                    continue
                arm.model.body_pos[body] = center
                if _mujoco_clearance(arm, rollout.q[0], box_geom) < START_CLEARANCE:
                    continue
                if min(_mujoco_clearance(arm, q, box_geom) for q in samples) <= -0.01:
                    return center
    raise AssertionError(f"{name}: no placement on the forearm's path is clear of the start and the hand")


def _resize_box(model) -> int:
    """Make scene_box.xml's box BOX_HALF (half extents, m); return its geom id."""
    box_geom = model.geom("box").id
    model.geom_size[box_geom] = BOX_HALF
    model.geom_rbound[box_geom] = float(np.linalg.norm(BOX_HALF))
    model.geom_aabb[box_geom] = [0.0, 0.0, 0.0, *BOX_HALF]
    return box_geom


@pytest.mark.slow
@pytest.mark.parametrize("name", ARM_NAMES)
def test_the_links_keep_the_security_distance_and_without_the_rows_they_collide(name: str) -> None:
    box = _obstacle_on_the_forearm(name)
    forward = scripted.AlongDirectrixUser(speed=0.8)
    _, closest_free, _ = _run(name, forward, box, with_rows=False)
    assert closest_free < 0.0, f"{name}: without the rows the run must collide (closest {closest_free})"
    users = {
        "forward": forward,
        "outward push": scripted.OutwardPushUser(forward=0.8),
        "random": scripted.RandomUser(np.random.default_rng(1), hold_time=0.25),
    }
    for label, user in users.items():
        rollout, closest, _ = _run(name, user, box, with_rows=True)
        assert closest >= SECURITY - LAG_TOLERANCE, f"{name} {label}: {closest:.4f} m"
        assert np.all(np.isfinite(rollout.q))


@pytest.mark.parametrize("name", ARM_NAMES)
def test_the_capsules_are_never_farther_from_an_obstacle_than_mujocos_links(name: str) -> None:
    """Conservative end to end: at random postures, coal's distance from each capsule to a box is at most
    MuJoCo's distance from that link's collision geoms (meshes, boxes, capsules) to the same box."""
    spec = arm_spec(name)
    robot = spec.robot()
    arm = spec.make_arm(robot, with_box=True)
    model = arm.model
    box_geom = _resize_box(model)
    body = model.body("box").id
    rng = np.random.default_rng(7)
    low = np.where(np.isfinite(robot.q_min), robot.q_min, -math.pi)
    high = np.where(np.isfinite(robot.q_max), robot.q_max, math.pi)
    fromto = np.zeros(6)
    compared = 0
    for _ in range(15):
        q = rng.uniform(low, high)
        arm.reset(q)
        link = model.geom_bodyid[rng.choice(_robot_geoms(model))]
        center = arm.data.xpos[link] + rng.normal(scale=0.12, size=3)
        model.body_pos[body] = center
        arm.reset(q)
        block = ArmCollisionAvoidance(robot, [BoxObstacle("box", center, BOX_HALF)])
        block.bind(_padding_views(block.n_rows, robot.nv))
        tick = _context(SharedController(robot, _approach(), extra_blocks=[]), q)
        block.measure_every_pair()
        block.update(tick)
        for pair, distance in block.pair_distances().items():
            frame = pair.split(" / ")[0]
            if frame == "held object":
                continue
            geoms = [g for g in _robot_geoms(model) if model.body(model.geom_bodyid[g]).name == frame]
            measured = min(mujoco.mj_geomDistance(model, arm.data, g, box_geom, 1.0, fromto) for g in geoms)
            if measured < 1.0:
                assert distance <= measured + 1e-6, (name, frame, distance, measured)
                compared += 1
    assert compared >= 30


def _padding_views(n_rows: int, nv: int) -> BlockViews:
    return BlockViews(np.zeros((n_rows, nv)), np.zeros(n_rows), np.zeros(n_rows), np.zeros(nv), np.zeros(nv))
