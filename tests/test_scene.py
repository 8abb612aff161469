"""MujocoArm: pinocchio/MuJoCo agreement, joint-velocity tracking, warnings, rendering, errors."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco

from sctqp.errors import InvalidParameterError, ModelLoadError
from sctqp.robot import RobotModel, find_model_file
from sctqp.sim import MujocoArm, SimulationError


@pytest.fixture(scope="module")
def robot(panda: RobotModel) -> RobotModel:
    return panda


@pytest.fixture
def arm(robot: RobotModel) -> MujocoArm:
    return MujocoArm.panda(robot)


def _robot_contacts(arm: MujocoArm) -> int:
    """Number of active contacts that involve a robot geom (contype 2)."""
    geoms = arm.data.contact.geom[: arm.data.ncon]
    return int(sum(arm.model.geom_contype[g1] == 2 or arm.model.geom_contype[g2] == 2 for g1, g2 in geoms))


def test_pinocchio_and_mujoco_agree_on_the_end_effector_and_jacobian(
    arm: MujocoArm, robot: RobotModel
) -> None:
    rng = np.random.default_rng(10)
    jacp = np.zeros((3, arm.model.nv))
    jacr = np.zeros((3, arm.model.nv))
    site = arm.model.site("ee_site").id
    for _ in range(20):
        q = robot.random_configuration(rng)
        arm.reset(q)
        p, R, J = robot.kinematics(q)
        np.testing.assert_allclose(arm.ee_position(), p, atol=1e-12)
        np.testing.assert_allclose(arm.ee_rotation(), R, atol=1e-12)
        mujoco.mj_jacSite(arm.model, arm.data, jacp, jacr, site)
        np.testing.assert_allclose(jacp[:, arm.dof_indices], J[:3], atol=1e-12)
        np.testing.assert_allclose(jacr[:, arm.dof_indices], J[3:], atol=1e-12)


def test_joint_order_maps_by_name(arm: MujocoArm, robot: RobotModel) -> None:
    for name, qpos_index in zip(robot.joint_names, arm.qpos_indices, strict=True):
        assert arm.model.jnt_qposadr[arm.model.joint(name).id] == qpos_index
    arm.reset(robot.q_home + 0.1)
    np.testing.assert_allclose(arm.q(), robot.q_home + 0.1)
    np.testing.assert_allclose(arm.servo_target(), robot.q_home + 0.1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_constant_joint_velocity_moves_the_joints_by_v_t(
    arm: MujocoArm, robot: RobotModel, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    v = rng.uniform(-0.4, 0.4, size=7) * robot.v_max / 2.0  # up to 0.4 rad/s: stays inside the joint limits
    q0 = arm.q()
    errors = []
    arm.apply_joint_velocity(v, 1.0)
    for k in range(1, 1001):
        arm.step(1)
        errors.append(np.abs(arm.q() - q0 - v * k * arm.timestep).max())
    assert _robot_contacts(arm) == 0
    assert max(errors) < 5e-3  # rad, including the start transient
    assert errors[-1] < 1e-3  # rad after 1 s
    np.testing.assert_allclose(arm.qd(), v, atol=2e-3)
    # Read while moving, the site matches pinocchio at the same q (not the state before the last step).
    np.testing.assert_allclose(arm.ee_position(), robot.kinematics(arm.q())[0], atol=1e-12)
    # After the command's duration the servo holds: the arm settles without drifting away.
    q_end = arm.q()
    arm.step(500)
    np.testing.assert_allclose(arm.q(), q_end, atol=1e-3)
    np.testing.assert_allclose(arm.qd(), 0.0, atol=1e-3)
    assert arm.warnings() == {}


def test_zero_command_holds_still_with_gravity_compensated(arm: MujocoArm, robot: RobotModel) -> None:
    rng = np.random.default_rng(4)
    q = robot.q_home + rng.uniform(-0.3, 0.3, size=7)
    arm.reset(q)
    arm.apply_joint_velocity(np.zeros(7))
    arm.step(1000)
    np.testing.assert_allclose(arm.q(), q, atol=1e-5)
    np.testing.assert_allclose(arm.qd(), 0.0, atol=1e-5)
    # Gravity is compensated by the model, so the servos hold with (almost) no torque.
    servo_torques = arm.data.actuator_force[:14]
    assert np.abs(servo_torques).max() < 0.05


def test_command_expires_after_its_duration(arm: MujocoArm) -> None:
    v = np.array([0.3, -0.2, 0.2, 0.3, -0.3, 0.3, 0.5])
    q0 = arm.q()
    arm.apply_joint_velocity(v, 0.1)
    arm.step(400)
    np.testing.assert_allclose(arm.servo_target() - q0, v * 0.1, atol=1e-12)
    np.testing.assert_allclose(arm.q() - q0, v * 0.1, atol=1e-3)


def test_commands_are_clipped_to_the_velocity_limits_and_nan_holds(arm: MujocoArm, robot: RobotModel) -> None:
    arm.apply_joint_velocity(np.full(7, 10.0), 0.01)
    arm.step(10)
    np.testing.assert_allclose(arm.servo_target() - robot.q_home, robot.v_max * 0.01, atol=1e-12)
    target = arm.servo_target()
    arm.apply_joint_velocity(np.full(7, np.nan), 0.01)
    arm.step(10)
    np.testing.assert_array_equal(arm.servo_target(), target)
    assert arm.warnings() == {}
    with pytest.raises(InvalidParameterError, match=r"shape \(7,\)"):
        arm.apply_joint_velocity(np.zeros(6), 0.01)
    with pytest.raises(InvalidParameterError, match="dt"):
        arm.apply_joint_velocity(np.zeros(7), -1.0)


def test_scene_steps_two_seconds_of_random_velocity_commands_without_warning(arm: MujocoArm, robot) -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):  # a new random command every 10 ms
        arm.apply_joint_velocity(rng.uniform(-robot.v_max, robot.v_max), 0.01)
        arm.set_gripper(rng.uniform(0.0, 0.04))
        arm.step(10)
    assert arm.time == pytest.approx(2.0)
    assert arm.warnings() == {}
    arm.check_warnings()
    assert np.all(np.isfinite(arm.q()))
    assert robot.within_limits(arm.q(), tolerance=0.02)


def test_check_warnings_raises_on_a_diverged_state(arm: MujocoArm, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory on a warning
    arm.data.qvel[arm.dof_indices[0]] = np.nan
    arm.step(1)
    assert "BADQVEL" in arm.warnings()
    with pytest.raises(SimulationError, match="BADQVEL"):
        arm.check_warnings()
    arm.reset()
    assert arm.warnings() == {}


def test_render_returns_a_non_blank_image_that_shows_the_arm(arm: MujocoArm, robot: RobotModel) -> None:
    image = arm.render(160, 120)
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8
    assert image.std() > 10.0
    q = robot.q_home.copy()
    q[0] += 1.0
    arm.reset(q)
    moved = arm.render(160, 120)
    assert np.abs(moved.astype(float) - image.astype(float)).mean() > 0.5
    with pytest.raises(InvalidParameterError, match="workspace"):
        arm.render(160, 120, camera="overhead")
    arm.close()


def test_scene_without_the_robot_joints_lists_its_joints() -> None:
    try:
        ur5 = RobotModel.from_example_robot_data("ur5", "tool0")
    except ModelLoadError:
        pytest.skip("example-robot-data is not installed")
    with pytest.raises(ModelLoadError, match="panda_joint1"):
        MujocoArm(find_model_file("panda/scene.xml"), ur5)


def test_bad_site_and_keyframe_names_list_the_valid_ones(robot: RobotModel) -> None:
    scene = find_model_file("panda/scene.xml")
    with pytest.raises(ModelLoadError, match="ee_site"):
        MujocoArm(scene, robot, ee_site="tool")
    with pytest.raises(ModelLoadError, match="home"):
        MujocoArm(scene, robot, keyframe="ready")
    with pytest.raises(ModelLoadError, match="gripper"):
        MujocoArm(scene, robot, gripper_actuator="hand")


def _move_tcp(arm: MujocoArm, target: np.ndarray, duration: float, opening: float) -> None:
    """Resolved-rate motion of the TCP to target (hand pointing down) at 100 Hz, gripper held at opening."""
    down = np.diag([1.0, -1.0, -1.0])
    for _ in range(round(duration / 0.01)):
        p, R, J = arm.robot.kinematics(arm.q())
        linear = np.clip(target - p, -0.02, 0.02) * 30.0
        angular = (
            np.cross(R[:, 0], down[:, 0]) + np.cross(R[:, 1], down[:, 1]) + np.cross(R[:, 2], down[:, 2])
        )
        twist = np.concatenate([linear, angular])
        arm.apply_joint_velocity(J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), twist), 0.01)
        arm.set_gripper(opening)
        arm.step(10)


def test_the_bottle_can_be_grasped_and_lifted(arm: MujocoArm) -> None:
    bottle_z = arm.data.body("bottle").xpos[2]
    _move_tcp(arm, np.array([0.6, 0.0, 0.35]), 1.5, opening=0.04)
    _move_tcp(arm, np.array([0.6, 0.0, 0.17]), 1.5, opening=0.04)
    np.testing.assert_allclose(arm.ee_position(), [0.6, 0.0, 0.17], atol=2e-3)
    _move_tcp(arm, np.array([0.6, 0.0, 0.17]), 0.5, opening=0.0)
    # The fingers stop on the 0.07 m wide bottle instead of closing.
    fingers = arm.data.qpos[[arm.model.joint(f"panda_finger_joint{i}").qposadr[0] for i in (1, 2)]]
    assert np.all(fingers > 0.03)
    _move_tcp(arm, np.array([0.6, 0.0, 0.40]), 2.0, opening=0.0)
    lifted = arm.data.body("bottle").xpos[2] - bottle_z
    assert lifted > 0.2  # the TCP rose 0.23 m; the bottle follows up to a few mm of slip
    assert arm.warnings() == {}


def test_driving_into_a_joint_limit_stops_there_without_warning(arm: MujocoArm, robot: RobotModel) -> None:
    v = np.zeros(7)
    v[3] = robot.v_max[3]  # joint 4 from -2.23 rad towards its upper limit -0.0698 rad, reached in about 1 s
    arm.apply_joint_velocity(v, 2.0)
    for _ in range(200):
        arm.step(10)
    # The command is limited so that the servo target stops at the joint range; the joint rests at the limit.
    assert arm.servo_target()[3] == pytest.approx(robot.q_max[3])
    assert arm.q()[3] == pytest.approx(robot.q_max[3], abs=2e-3)
    assert abs(arm.qd()[3]) < 1e-3
    assert arm.warnings() == {}


TWO_LINK_MJCF = """
<mujoco model="two_link">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <custom>
    <numeric name="velocity_limit/shoulder" data="1.5"/>
    <numeric name="velocity_limit/elbow" data="2.0"/>
  </custom>
  <worldbody>
    <body name="upper" pos="0 0 0.5" gravcomp="1">
      <joint name="shoulder" axis="0 1 0" range="-2 2" damping="0.5" armature="0.05"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
      <body name="fore" pos="0.3 0 0" gravcomp="1">
        <joint name="elbow" axis="0 1 0" range="-2.5 2.5" damping="0.5" armature="0.05"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025"/>
        <site name="tip" pos="0.25 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="elbow_velocity" joint="elbow" kv="50"/>
    <velocity name="shoulder_velocity" joint="shoulder" kv="80"/>
  </actuator>
</mujoco>
"""


def test_velocity_actuated_scene_maps_actuators_by_joint_name(tmp_path) -> None:
    """A scene with plain <velocity> actuators, listed in another order than the joints, tracks commands."""
    path = tmp_path / "two_link.xml"
    path.write_text(TWO_LINK_MJCF)
    robot = RobotModel.from_mjcf(path, "tip")
    assert robot.joint_names == ["shoulder", "elbow"]
    np.testing.assert_allclose(robot.v_max, [1.5, 2.0])
    arm = MujocoArm(path, robot, ee_site="tip", gripper_actuator=None, keyframe=None)
    v = np.array([0.4, -0.6])
    arm.apply_joint_velocity(v, 0.5)
    arm.step(500)
    np.testing.assert_allclose(arm.q(), v * 0.5, atol=5e-3)
    np.testing.assert_allclose(arm.ee_position(), robot.kinematics(arm.q())[0], atol=1e-12)
    assert arm.warnings() == {}
    with pytest.raises(InvalidParameterError, match="gripper"):
        arm.set_gripper(0.02)


def test_gripper_opening_range_comes_from_the_actuator(arm: MujocoArm) -> None:
    gripper = arm.gripper
    assert gripper is not None
    low, high = arm.model.actuator("gripper").ctrlrange
    assert (gripper.closed_opening, gripper.open_opening) == (low, high) == (0.0, 0.04)
    gripper.close()
    assert arm.data.actuator("gripper").ctrl[0] == low
    gripper.open()
    assert arm.data.actuator("gripper").ctrl[0] == high
    arm.set_gripper(1.0)  # clipped to the range
    assert gripper.target == high
    arm.set_gripper(0.01)
    assert gripper.target == 0.01
    for bad in (float("nan"), "wide", None, True):
        with pytest.raises(InvalidParameterError, match="gripper opening"):
            arm.set_gripper(bad)
    assert gripper.target == 0.01  # a rejected opening leaves the command as it was
    without = MujocoArm(find_model_file("panda/scene.xml"), arm.robot, gripper_actuator=None)
    assert without.gripper is None
    with pytest.raises(InvalidParameterError, match="without a gripper"):
        without.set_gripper(0.02)


@pytest.mark.slow
def test_a_process_that_used_mujoco_exits_without_a_traceback() -> None:
    """Interpreter shutdown after stepping and rendering prints nothing on stderr (no 'Exception ignored')."""
    import subprocess
    import sys
    from pathlib import Path

    script = (
        "from sctqp.sim import MujocoArm\n"
        "arm = MujocoArm.panda()\n"
        "arm.step(20)\n"
        "image = arm.render(64, 48)\n"
        "second = MujocoArm.panda()\n"
        "second.render(32, 32)\n"
        "print(image.shape)\n"
    )
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(root)}
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=root, env=env, check=False
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "(48, 64, 3)"
    assert "Exception ignored" not in result.stderr and "Traceback" not in result.stderr, result.stderr


@pytest.fixture(scope="module")
def panda_setup():
    from sctqp.sim.scenarios import build_panda_setup

    return build_panda_setup(rng=np.random.default_rng(0))


def test_the_scene_itself_holds_the_scenario_start_under_a_zero_command(panda_setup) -> None:
    """Open loop, servo targets at q, gravity compensated: the end-effector stays, first step included."""
    arm = panda_setup.arm
    arm.reset(panda_setup.q_start)
    start = arm.ee_position()
    drift = 0.0
    for _ in range(1000):
        arm.apply_joint_velocity(np.zeros(7), 0.001)
        arm.step(1)
        drift = max(drift, float(np.linalg.norm(arm.ee_position() - start)))
    assert drift <= 1e-9  # m over 1 s (measured ~1e-15)
    np.testing.assert_array_equal(arm.servo_target(), panda_setup.q_start)


@pytest.mark.slow
@pytest.mark.parametrize("start_phase", [0.0, 0.02, 0.3, 0.5, 0.8, 0.99])
def test_a_zero_command_means_no_end_effector_motion_in_the_closed_loop(start_phase: float) -> None:
    from sctqp.sim.scenarios import build_panda_setup
    from sctqp.sim.users import ConstantUser

    setup = build_panda_setup(rng=np.random.default_rng(0), start_phase=start_phase)
    rollout = setup.loop.run(ConstantUser([0.0, 0.0, 0.0]), 1.0, q0=setup.q_start)
    moved = np.linalg.norm(rollout.ee_position - rollout.ee_position[0], axis=1)
    final = np.linalg.norm(setup.arm.ee_position() - rollout.ee_position[0])
    assert max(moved.max(), final) <= 1e-4  # m over 1 s, first tick included


def test_environment_geoms_are_the_table_and_the_bottle_at_their_poses(arm: MujocoArm) -> None:
    geoms = {geom.name: geom for geom in arm.environment_geoms()}
    legs = [f"table_leg_{i}" for i in range(1, 5)]
    assert sorted(geoms) == ["bottle", *legs, "table_top"]  # no geom of the arm
    bottle = geoms["bottle"]
    assert bottle.kind == "cylinder" and bottle.size[:2] == pytest.approx((0.035, 0.1))
    np.testing.assert_allclose(bottle.pose[:3, 3], arm.data.body("bottle").xpos, atol=1e-12)
    assert geoms["table_top"].kind == "box" and geoms["table_top"].size == pytest.approx((0.65, 0.6, 0.02))
    assert all(0.0 <= c <= 1.0 for geom in geoms.values() for c in geom.rgba)
    # the bottle's pose follows the simulation
    address = arm.model.jnt_qposadr[arm.model.body("bottle").jntadr[0]]
    arm.data.qpos[address : address + 3] += [0.05, 0.0, 0.0]
    moved = {geom.name: geom for geom in arm.environment_geoms()}["bottle"]
    np.testing.assert_allclose(moved.pose[:3, 3] - bottle.pose[:3, 3], [0.05, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("arm_name", ["jaco2", "ur5"])
def test_environment_geoms_of_the_other_arms_leave_out_their_hands(arm_name: str) -> None:
    """The grippers (the JACO2's fingers, the UR5's palm and pads) belong to the arm, as the box of
    scene_box.xml belongs to the environment; the module-level function and the method agree."""
    from sctqp.sim.scene_parts import environment_geoms

    robot = getattr(RobotModel, arm_name)()
    arm = MujocoArm(find_model_file(f"{arm_name}/scene_box.xml"), robot)
    names = sorted(geom.name for geom in arm.environment_geoms())
    legs = [f"table_leg_{i}" for i in range(1, 5)]
    assert names == sorted(["bottle", "box", *legs, "table_top"])
    again = environment_geoms(arm.model, arm.data, arm.joint_names)
    assert [geom.name for geom in again] == [geom.name for geom in arm.environment_geoms()]
    assert arm.gripper is not None and arm.gripper.name == "gripper"
