"""The casadi kinematics (the exact reference of experiments/linearisation.py) against pinocchio."""

from __future__ import annotations

import numpy as np
import pytest

from sctqp.robot import RobotModel

ca = pytest.importorskip("casadi")

from sctqp.robot.casadi_kinematics import frame_pose_function, frame_position_function  # noqa: E402


@pytest.fixture(scope="module", params=["panda", "jaco2", "ur5", "jaco2_urdf"])
def robot(request) -> RobotModel:
    if request.param == "jaco2_urdf":
        return RobotModel.from_example_robot_data("kinova", "j2s6s200_end_effector")
    return getattr(RobotModel, request.param)()


def test_casadi_pose_matches_pinocchio(robot) -> None:
    """Position and rotation of the end effector to 1e-10 at 50 random configurations (continuous joints
    included: the JACO2 from its URDF)."""
    pose = frame_pose_function(robot)
    position = frame_position_function(robot)
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = robot.random_configuration(rng)
        expected_p, expected_r, _ = robot.kinematics(q)
        positions = robot.joint_positions(q)
        p, rotation = pose(positions)
        np.testing.assert_allclose(np.array(p).ravel(), expected_p, atol=1e-10)
        np.testing.assert_allclose(np.array(rotation), expected_r, atol=1e-10)
        np.testing.assert_allclose(np.array(position(positions)).ravel(), expected_p, atol=1e-10)


def test_casadi_rotation_derivative_is_the_angular_jacobian(robot) -> None:
    """d(R a)/dq of the symbolic rotation equals J_w x (R a) (pinocchio's world angular Jacobian), so the
    NLP's cone and the tick's linearised cone row see the same first-order motion."""
    pose = frame_pose_function(robot)
    positions = ca.SX.sym("positions", robot.nv)
    axis = ca.DM([0.0, 0.0, 1.0])
    jacobian_of_axis = ca.Function("d", [positions], [ca.jacobian(pose(positions)[1] @ axis, positions)])
    rng = np.random.default_rng(8)
    for _ in range(10):
        q = robot.random_configuration(rng)
        _, rotation, jacobian = robot.kinematics(q)
        z = rotation[:, 2]
        expected = np.cross(jacobian[3:].T, z).T  # column j: J_w[:, j] x z
        actual = np.array(jacobian_of_axis(robot.joint_positions(q)))
        np.testing.assert_allclose(actual, expected, atol=1e-9)
