"""Arms other than the Panda: the Kinova JACO2 (continuous joints) and the UR5, in pinocchio and MuJoCo.

The JACO2 comes twice: example-robot-data's URDF (pinocchio's continuous joints: (cos, sin) per joint, nq = 9,
nv = 6) and the bundled MJCF derived from it (models/jaco2: a hinge without range per continuous joint, one
unwrapped angle, nq = nv = 6). Closed loops use the bundled learned skill at its own positions (the JACO2
mounted where the Panda is reaches them); the stated tolerance is test_closed_loop.py's (level <= 1.02).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sctqp.control import ControllerConfig, ControlStatus, LinearVelocityMapping, SharedController
from sctqp.control.constraints.joint_limits import JointVelocityBox
from sctqp.errors import InvalidParameterError, ModelLoadError
from sctqp.robot import JACO2_ARM_JOINTS, UR5_ARM_JOINTS, RobotModel
from sctqp.robot.ik import solve_position_ik
from sctqp.sim import MujocoArm
from sctqp.sim.arms import ADVERSARIAL_USERS
from sctqp.sim.loop import ClosedLoop, Observation

LEVEL_TOLERANCE = 1.02
ADVERSARIAL = ADVERSARIAL_USERS  # shared with benchmarks/arms.py


@pytest.fixture(scope="module")
def jaco_urdf() -> RobotModel:
    return RobotModel.from_example_robot_data("kinova", "j2s6s200_end_effector")


@pytest.fixture(scope="module")
def jaco() -> RobotModel:
    return RobotModel.jaco2()


# ------------------------------------------------------------------ the models


def test_urdf_jaco2_has_continuous_joints(jaco_urdf) -> None:
    assert (jaco_urdf.nq, jaco_urdf.nv) == (9, 6)
    assert jaco_urdf.joint_names == list(JACO2_ARM_JOINTS)
    np.testing.assert_array_equal(jaco_urdf.continuous, [True, False, False, True, False, True])
    np.testing.assert_array_equal(jaco_urdf.unbounded, jaco_urdf.continuous)
    assert np.all(np.isinf(jaco_urdf.q_min[jaco_urdf.continuous]))
    assert np.all(np.isinf(jaco_urdf.q_max[jaco_urdf.continuous]))
    bounded = ~jaco_urdf.continuous
    assert np.all(np.isfinite(jaco_urdf.q_min[bounded])) and np.all(jaco_urdf.q_min[bounded] > 0.3)
    np.testing.assert_allclose(jaco_urdf.v_max, [0.2 * math.pi] * 3 + [0.8377580409572781] * 3, rtol=1e-9)


def test_configuration_round_trip_and_integrate(jaco_urdf) -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = jaco_urdf.random_configuration(rng)
        jaco_urdf.check_configuration(q)
        positions = jaco_urdf.joint_positions(q)
        np.testing.assert_allclose(jaco_urdf.configuration(positions), q, atol=1e-15)
        v = rng.uniform(-1.0, 1.0, 6)
        q_next = jaco_urdf.integrate(q, v, 0.01)
        np.testing.assert_allclose(jaco_urdf.difference(q, q_next), 0.01 * v, atol=1e-12)
    # a continuous joint turns through pi and stays on its circle
    q = jaco_urdf.configuration([math.pi - 0.01, 2.0, 2.0, 0.0, 2.0, 0.0])
    q_next = jaco_urdf.integrate(q, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.02)
    assert jaco_urdf.joint_positions(q_next)[0] == pytest.approx(-math.pi + 0.01, abs=1e-12)
    assert math.hypot(q_next[0], q_next[1]) == pytest.approx(1.0, abs=1e-15)


def test_bad_configurations_are_refused(jaco_urdf) -> None:
    q = jaco_urdf.q_home.copy()
    with pytest.raises(InvalidParameterError, match="shape"):
        jaco_urdf.check_configuration(q[:6])
    off = q.copy()
    off[0] = 2.0  # (cos, sin) = (2, 0)
    with pytest.raises(InvalidParameterError, match="unit circle"):
        jaco_urdf.check_configuration(off)
    with pytest.raises(InvalidParameterError, match="joint positions"):
        jaco_urdf.configuration([0.0] * 5)


def _assert_engines_agree(mjcf: RobotModel, urdf: RobotModel, joint_names, unwrap: bool):
    """pinocchio on the MJCF, pinocchio on the URDF and MuJoCo agree on the end effector and its Jacobian."""
    model = mujoco.MjModel.from_xml_path(str(mjcf.source))
    data = mujoco.MjData(model)
    site = model.site("ee_site").id
    joint_ids = [model.joint(name).id for name in joint_names]
    qpos = [model.jnt_qposadr[j] for j in joint_ids]
    dofs = [model.jnt_dofadr[j] for j in joint_ids]
    rng = np.random.default_rng(0)
    jac_p, jac_r = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for k in range(30):
        q = mjcf.random_configuration(rng)
        if unwrap and k % 3 == 0:
            q[mjcf.unbounded] += rng.choice([-2.0, 2.0], int(mjcf.unbounded.sum())) * math.pi  # beyond +-pi
        p, rotation, jacobian = mjcf.kinematics(q)
        p_u, rotation_u, jacobian_u = urdf.kinematics(urdf.configuration(q))
        np.testing.assert_allclose(p, p_u, atol=1e-9)
        np.testing.assert_allclose(jacobian, jacobian_u, atol=1e-9)
        data.qpos[qpos] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jac_p, jac_r, site)
        np.testing.assert_allclose(data.site_xpos[site], p, atol=1e-9)
        np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3), rotation, atol=1e-9)
        np.testing.assert_allclose(jac_p[:, dofs], jacobian[:3], atol=1e-9)
        np.testing.assert_allclose(jac_r[:, dofs], jacobian[3:], atol=1e-9)
    return rotation, rotation_u


def test_jaco2_mjcf_agrees_with_urdf_and_mujoco(jaco, jaco_urdf) -> None:
    rotation, rotation_urdf = _assert_engines_agree(jaco, jaco_urdf, JACO2_ARM_JOINTS, unwrap=True)
    np.testing.assert_allclose(rotation, rotation_urdf, atol=1e-9)  # ee_site is the URDF's end-effector frame


def test_ur5_mjcf_agrees_with_urdf_and_mujoco() -> None:
    ur5 = RobotModel.ur5()
    assert ur5.joint_names == list(UR5_ARM_JOINTS) and not ur5.unbounded.any()
    rotation, rotation_urdf = _assert_engines_agree(
        ur5, RobotModel.from_example_robot_data("ur5", "tool0"), UR5_ARM_JOINTS, unwrap=False
    )
    np.testing.assert_allclose(rotation, rotation_urdf, atol=1e-9)  # ee_site is tool0


@pytest.mark.parametrize("folder", ["jaco2", "ur5"])
def test_derivation_reproduces_the_committed_mjcf(folder) -> None:
    import subprocess
    import sys

    script = RobotModel.jaco2().source.parent.parent / folder / "derive_from_urdf.py"
    result = subprocess.run(
        [sys.executable, str(script), "--check"], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_mujoco_arm_refuses_a_two_entry_configuration(jaco_urdf) -> None:
    with pytest.raises(ModelLoadError, match="nq = nv"):
        MujocoArm(RobotModel.jaco2().source.parent / "scene.xml", jaco_urdf, ee_site="ee_site")


# ------------------------------------------------------------------ the joint box and the controller


def test_joint_box_leaves_unbounded_joints_to_the_velocity_limit(jaco_urdf) -> None:
    box = JointVelocityBox(jaco_urdf.q_min, jaco_urdf.q_max, jaco_urdf.v_max)
    positions = jaco_urdf.joint_positions(jaco_urdf.q_home)
    for angle in (-1e3, -math.pi, 0.0, 7.0, 1e3):
        positions[jaco_urdf.continuous] = angle
        lower, upper = box.bounds(positions)
        np.testing.assert_array_equal(lower[jaco_urdf.continuous], -jaco_urdf.v_max[jaco_urdf.continuous])
        np.testing.assert_array_equal(upper[jaco_urdf.continuous], jaco_urdf.v_max[jaco_urdf.continuous])
    positions[1] = jaco_urdf.q_min[1]  # a bounded joint at its limit: no motion further out
    lower, _ = box.bounds(positions)
    assert lower[1] == 0.0
    with pytest.raises(InvalidParameterError, match="together"):
        JointVelocityBox([-np.inf, 0.0], [1.0, 1.0], [1.0, 1.0])  # half-bounded


def _start(robot: RobotModel, cylinder, index: int = 10) -> np.ndarray:
    return solve_position_ik(robot, cylinder.centers[index], robot.q_home)


def test_controller_reads_pinocchio_configurations(jaco_urdf, learned_cylinder) -> None:
    controller = SharedController(jaco_urdf, learned_cylinder, LinearVelocityMapping("world"))
    q = _start(jaco_urdf, learned_cylinder)
    assert q.shape == (9,)
    result = controller.step(q, np.array([1.0, 0.0, 0.0]), 0.0, 0.0)
    assert result.status is ControlStatus.OK and result.velocity.shape == (6,)
    assert np.all(np.abs(result.velocity) <= jaco_urdf.v_max + 1e-9)
    angles = controller.step(jaco_urdf.joint_positions(q), np.zeros(3), 0.0, 0.0)  # (nv,) is not a config
    assert angles.status is ControlStatus.INVALID_STATE and "(9,)" in angles.diagnostics.message
    off = q.copy()
    off[0] *= 1.01  # off the unit circle
    refused = controller.step(off, np.zeros(3), 0.0, 0.0)
    assert refused.status is ControlStatus.INVALID_STATE and "unit circle" in refused.diagnostics.message
    beyond = q.copy()
    beyond[2] = jaco_urdf.q_min[1] - 0.1  # joint 2 (a bounded joint, entry 2 of q) beyond its limit
    refused = controller.step(beyond, np.zeros(3), 0.0, 0.0)
    assert refused.status is ControlStatus.INVALID_STATE and "limits" in refused.diagnostics.message


def test_posture_term_takes_the_short_way_round(jaco_urdf, learned_cylinder) -> None:
    """A continuous joint 2 pi away from home is at home: the tick is the same as at home's angle."""
    controller = SharedController(jaco_urdf, learned_cylinder, LinearVelocityMapping("world"))
    q = _start(jaco_urdf, learned_cylinder)
    positions = jaco_urdf.joint_positions(q)
    first = controller.step(q, np.zeros(3), 0.0, 0.0).velocity
    controller.reset()
    turned = positions.copy()
    turned[jaco_urdf.continuous] += 2.0 * math.pi
    second = controller.step(jaco_urdf.configuration(turned), np.zeros(3), 0.0, 0.0).velocity
    np.testing.assert_allclose(second, first, atol=1e-9)


@pytest.mark.parametrize("name", list(ADVERSARIAL))
def test_kinematic_loop_with_continuous_joints(jaco_urdf, learned_cylinder, name) -> None:
    """The URDF JACO2 integrated with pinocchio.integrate (no physics): inside the tube and the limits."""
    controller = SharedController(jaco_urdf, learned_cylinder, LinearVelocityMapping("world"))
    dt = controller.config.dt
    q = _start(jaco_urdf, learned_cylinder)
    user = ADVERSARIAL[name]()
    levels, margins = [], []
    margin = controller.joint_box.margin
    bounded = ~jaco_urdf.continuous
    query = learned_cylinder.locate(jaco_urdf.kinematics(q)[0], None)
    command, command_time, status = np.zeros(3), -math.inf, None
    for k in range(3000):
        t = k * dt
        p, _, _ = jaco_urdf.kinematics(q)
        observation = Observation(
            t, q, p, query.phase, query.level, query.margin, query.center, query.tangent, query.basis, status
        )
        new_command = user(t, observation)
        if new_command is not None:
            command, command_time = new_command, t
        result = controller.step(q, command, command_time, t)
        status = result.status
        assert status not in (ControlStatus.QP_FAILED, ControlStatus.INVALID_STATE), (
            result.diagnostics.message
        )
        assert np.all(np.abs(result.velocity) <= jaco_urdf.v_max + 1e-9)
        query = controller.last_query
        q = jaco_urdf.integrate(q, result.velocity, dt)
        positions = jaco_urdf.joint_positions(q)
        margins.append(min(np.min(positions[bounded] - jaco_urdf.q_min[bounded]),
                           np.min(jaco_urdf.q_max[bounded] - positions[bounded])))  # fmt: skip
        levels.append(learned_cylinder.locate(jaco_urdf.kinematics(q)[0]).level)
    assert max(levels) <= LEVEL_TOLERANCE
    assert min(margins) >= margin - 1e-3


# ------------------------------------------------------------------ MuJoCo


@pytest.mark.slow
@pytest.mark.parametrize("arm_name", ["jaco2", "ur5"])
def test_mujoco_closed_loop_adversarial(arm_name, learned_cylinder) -> None:
    """4 users x 5 s in MuJoCo: inside the tube, inside the limits, no MuJoCo warning."""
    robot = getattr(RobotModel, arm_name)()
    arm = getattr(MujocoArm, arm_name)(robot)
    controller = SharedController(robot, learned_cylinder, LinearVelocityMapping("world"), ControllerConfig())
    loop = ClosedLoop(arm, controller, control_rate=1000.0)
    q0 = _start(robot, learned_cylinder)
    margin = controller.joint_box.margin
    for make_user in ADVERSARIAL.values():
        rollout = loop.run(make_user(), 5.0, q0=q0)
        levels = learned_cylinder.levels(rollout.ee_position)
        assert np.all(np.isfinite(levels)), "left the cylinder span"
        assert levels.max() <= LEVEL_TOLERANCE
        assert rollout.joint_limit_violation() == 0.0
        bounded = np.isfinite(rollout.q_min)
        assert np.all(rollout.q[:, bounded] <= rollout.q_max[bounded] - margin + 1e-3)
        assert np.all(rollout.q[:, bounded] >= rollout.q_min[bounded] + margin - 1e-3)
        assert arm.warnings() == {}
        counts = rollout.summary()["status_counts"]
        assert "QP_FAILED" not in counts and "INVALID_STATE" not in counts
        assert rollout.summary()["max_ee_speed"] <= 0.25


# ------------------------------------------------------------------ casadi kinematics (the exact reference)


@pytest.mark.parametrize("name", ["panda", "jaco2", "ur5", "jaco2_urdf"])
def test_casadi_kinematics_match_pinocchio(name, jaco_urdf) -> None:
    pytest.importorskip("casadi")
    from sctqp.robot.casadi_kinematics import frame_position_function

    robot = jaco_urdf if name == "jaco2_urdf" else getattr(RobotModel, name)()
    position = frame_position_function(robot)
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = robot.random_configuration(rng)
        expected = robot.kinematics(q)[0]
        np.testing.assert_allclose(np.array(position(robot.joint_positions(q))).ravel(), expected, atol=1e-10)


def test_a_continuous_joint_can_be_locked_at_an_angle(jaco_urdf) -> None:
    locked = RobotModel.from_urdf(
        jaco_urdf.source,
        "j2s6s200_end_effector",
        joints=list(JACO2_ARM_JOINTS[:5]),
        locked_positions={"j2s6s200_joint_6": 1.2},
    )
    assert (locked.nq, locked.nv) == (7, 5)
    assert locked.locked_positions["j2s6s200_joint_6"] == pytest.approx(1.2, abs=1e-15)
    positions = jaco_urdf.joint_positions(jaco_urdf.q_home)
    positions[5] = 1.2
    expected = jaco_urdf.kinematics(jaco_urdf.configuration(positions))
    actual = locked.kinematics(locked.configuration(positions[:5]))
    np.testing.assert_allclose(actual[0], expected[0], atol=1e-12)
    np.testing.assert_allclose(actual[2][:, :5], expected[2][:, :5], atol=1e-12)
