"""Input mappings: frames, clipping, deadzone, invalid and stale commands, orientation hold."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sctqp.control.input_mapping import AngularVelocityMapping, LinearVelocityMapping, rotation_log
from sctqp.control.status import InputStatus
from sctqp.errors import InvalidParameterError

IDENTITY = np.eye(3)


def _twist(mapping, command, *, command_time=0.0, now=0.0, rotation=IDENTITY, tangent=None, basis=None):
    linear = np.zeros(3)
    angular = np.zeros(3)
    status = mapping.desired_twist(command, command_time, now, rotation, tangent, basis, linear, angular)
    return status, linear, angular


def test_world_mapping_scales_by_max_speed_and_keeps_direction() -> None:
    mapping = LinearVelocityMapping("world", max_speed=0.15, deadzone=0.0)
    status, linear, _ = _twist(mapping, np.array([0.6, -0.2, 0.0]))
    assert status is InputStatus.OK
    np.testing.assert_allclose(linear, 0.15 * np.array([0.6, -0.2, 0.0]), atol=1e-15)


def test_tool_mapping_rotates_by_end_effector_orientation() -> None:
    rotation = Rotation.from_euler("xyz", [0.3, -0.7, 1.1]).as_matrix()
    mapping = LinearVelocityMapping("tool", max_speed=0.1, deadzone=0.0, orientation="free")
    u = np.array([0.2, 0.5, -0.4])
    _, linear, angular = _twist(mapping, u, rotation=rotation)
    np.testing.assert_allclose(linear, 0.1 * rotation @ u, atol=1e-15)
    np.testing.assert_array_equal(angular, 0.0)


def test_cylinder_mapping_uses_tangent_and_section_basis() -> None:
    rotation = Rotation.from_euler("zyx", [0.4, 0.2, -0.5]).as_matrix()
    tangent, basis = rotation[:, 0], rotation[:, 1:]
    mapping = LinearVelocityMapping("cylinder", max_speed=0.2, deadzone=0.0)
    _, forward, _ = _twist(mapping, np.array([1.0, 0.0, 0.0]), tangent=tangent, basis=basis)
    np.testing.assert_allclose(forward, 0.2 * tangent, atol=1e-15)
    _, sideways, _ = _twist(mapping, np.array([0.0, 0.0, -0.5]), tangent=tangent, basis=basis)
    np.testing.assert_allclose(sideways, -0.1 * basis[:, 1], atol=1e-15)
    # without a section frame the cylinder mapping cannot interpret the command
    status, linear, _ = _twist(mapping, np.array([1.0, 0.0, 0.0]))
    assert status is InputStatus.INVALID
    np.testing.assert_array_equal(linear, 0.0)


@pytest.mark.parametrize("deadzone", [0.0, 0.05, 0.2])
def test_deadzone_is_continuous_and_reaches_full_speed(deadzone: float) -> None:
    mapping = LinearVelocityMapping("world", max_speed=1.0, deadzone=deadzone)
    values = np.linspace(-1.0, 1.0, 2001)
    out = np.array([_twist(mapping, np.array([x, 0.0, 0.0]))[1][0] for x in values])
    assert np.all(out[np.abs(values) <= deadzone] == 0.0)
    assert out[-1] == pytest.approx(1.0) and out[0] == pytest.approx(-1.0)
    assert np.all(np.diff(out) >= -1e-15)  # monotone
    assert np.abs(np.diff(out)).max() <= (values[1] - values[0]) / (1.0 - deadzone) + 1e-12  # no jump


def test_out_of_range_commands_are_clipped_per_axis_and_speed_never_exceeds_max() -> None:
    mapping = LinearVelocityMapping("world", max_speed=0.15, deadzone=0.05)
    status, linear, _ = _twist(mapping, np.array([7.0, 0.0, 0.0]))
    assert status is InputStatus.OK
    np.testing.assert_allclose(linear, [0.15, 0.0, 0.0])
    rng = np.random.default_rng(3)
    for u in rng.uniform(-5.0, 5.0, size=(200, 3)):
        _, linear, _ = _twist(mapping, u)
        assert np.linalg.norm(linear) <= 0.15 + 1e-12
    # full diagonal deflection is norm limited to max_speed along the diagonal
    _, diagonal, _ = _twist(mapping, np.array([1.0, 1.0, 1.0]))
    np.testing.assert_allclose(diagonal, 0.15 * np.ones(3) / math.sqrt(3.0))


@pytest.mark.parametrize(
    "command",
    [np.array([np.nan, 0.0, 0.0]), np.array([0.0, np.inf, 0.0]), np.zeros(2), np.zeros((3, 1)), "up", None],
)
def test_invalid_commands_become_zero(command: object) -> None:
    mapping = LinearVelocityMapping("world", deadzone=0.0)
    _twist(mapping, np.array([1.0, 0.0, 0.0]))  # a previous valid command must not leak through
    status, linear, _ = _twist(mapping, command)
    assert status is InputStatus.INVALID
    np.testing.assert_array_equal(linear, 0.0)


def test_stale_command_ramps_to_rest() -> None:
    mapping = LinearVelocityMapping("world", max_speed=0.1, deadzone=0.0, timeout=0.1, stop_time=0.2)
    status, fresh, _ = _twist(mapping, np.array([1.0, 0.0, 0.0]), command_time=0.0, now=0.05)
    assert status is InputStatus.OK and fresh[0] == pytest.approx(0.1)
    speeds = []
    for now in np.arange(0.11, 0.40, 0.01):
        status, linear, _ = _twist(mapping, np.array([1.0, 0.0, 0.0]), command_time=0.0, now=now)
        assert status is InputStatus.STALE
        speeds.append(linear[0])
    speeds = np.array(speeds)
    assert np.all(np.diff(speeds) <= 1e-15)  # decelerating
    assert speeds[0] > 0.09  # no jump at the timeout
    assert speeds[-1] == 0.0  # at rest after timeout + stop_time
    # a fresh command resumes at once
    status, linear, _ = _twist(mapping, np.array([0.0, 1.0, 0.0]), command_time=0.5, now=0.5)
    assert status is InputStatus.OK and linear[1] == pytest.approx(0.1)


def test_orientation_hold_drives_back_toward_start_orientation() -> None:
    mapping = LinearVelocityMapping("world", orientation="hold", orientation_gain=2.0, max_angular_speed=10.0)
    start = Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix()
    _, _, angular = _twist(mapping, np.zeros(3), rotation=start)
    np.testing.assert_allclose(angular, 0.0, atol=1e-12)  # captured at the first tick
    perturbation = Rotation.from_rotvec([0.0, 0.0, 0.05])
    rotated = (perturbation * Rotation.from_matrix(start)).as_matrix()  # rotated by +0.05 rad about world z
    _, _, angular = _twist(mapping, np.zeros(3), rotation=rotated)
    np.testing.assert_allclose(angular, [0.0, 0.0, -0.1], atol=1e-9)


def test_reference_orientation_and_speed_limit() -> None:
    target = Rotation.from_rotvec([0.0, 1.0, 0.0]).as_matrix()
    mapping = LinearVelocityMapping(
        "world",
        orientation="reference",
        reference_rotation=target,
        orientation_gain=5.0,
        max_angular_speed=0.5,
    )
    _, _, angular = _twist(mapping, np.zeros(3), rotation=IDENTITY)
    np.testing.assert_allclose(angular, [0.0, 0.5, 0.0], atol=1e-12)
    with pytest.raises(InvalidParameterError):
        LinearVelocityMapping("world", orientation="reference")


def test_angular_mapping_maps_to_angular_velocity_only() -> None:
    rotation = Rotation.from_euler("x", 0.5).as_matrix()
    mapping = AngularVelocityMapping("tool", max_speed=0.4, deadzone=0.0)
    status, linear, angular = _twist(mapping, np.array([0.0, 1.0, 0.0]), rotation=rotation)
    assert status is InputStatus.OK
    np.testing.assert_array_equal(linear, 0.0)
    np.testing.assert_allclose(angular, 0.4 * rotation[:, 1])


def test_rotation_log_matches_scipy_including_near_pi() -> None:
    rng = np.random.default_rng(0)
    vectors = list(Rotation.random(50, random_state=1).as_rotvec())
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    vectors += [axis * (math.pi - 1e-7), axis * 1e-9, np.zeros(3)]
    for vector in vectors:
        log = np.array(rotation_log(Rotation.from_rotvec(vector).as_matrix()))
        angle = np.linalg.norm(vector)
        if angle > math.pi - 1e-6:  # axis sign is ambiguous at pi
            assert np.linalg.norm(log) == pytest.approx(angle, abs=1e-6)
            assert abs(abs(log @ vector) / angle**2 - 1.0) < 1e-6
        else:
            np.testing.assert_allclose(log, vector, atol=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [{"max_speed": 0.0}, {"deadzone": 1.0}, {"timeout": -1.0}, {"frame": "joint"}, {"orientation": "spin"}],
)
def test_invalid_parameters_raise(kwargs: dict) -> None:
    with pytest.raises(InvalidParameterError):
        LinearVelocityMapping(**kwargs)


def test_track_mode_feeds_the_reference_rate_forward() -> None:
    """The reference turning at 0.8 rad per unit phase, the phase advancing 0.5 per second: on the
    reference, the tracked angular velocity is the reference's own, 0.4 rad/s about z; a reset forgets it."""
    from sctqp.control.orientation import TabulatedOrientation

    reference = TabulatedOrientation(
        [0.0, 1.0], [np.eye(3), Rotation.from_rotvec([0.0, 0.0, 0.8]).as_matrix()], [0.2, 0.2]
    )
    mapping = LinearVelocityMapping(
        "world", orientation="track", orientation_reference=reference, max_angular_speed=10.0
    )
    linear, angular = np.zeros(3), np.zeros(3)
    on_reference = np.eye(3)
    for k in range(5):
        now, phase = 0.01 * k, 0.1 + 0.005 * k
        on_reference = Rotation.from_rotvec([0.0, 0.0, 0.8 * phase]).as_matrix()
        mapping.desired_twist(np.zeros(3), now, now, on_reference, None, None, linear, angular, phase)
        expected = [0.0, 0.0, 0.4] if k > 0 else [0.0, 0.0, 0.0]
        np.testing.assert_allclose(angular, expected, atol=1e-9)
    mapping.reset()
    mapping.desired_twist(np.zeros(3), 0.05, 0.05, on_reference, None, None, linear, angular, 0.12)
    np.testing.assert_allclose(angular, 0.0, atol=1e-9)
    without = LinearVelocityMapping(
        "world", orientation="track", orientation_reference=reference, orientation_feedforward=False
    )
    for k in range(3):
        now, phase = 0.01 * k, 0.1 + 0.005 * k
        rotation = Rotation.from_rotvec([0.0, 0.0, 0.8 * phase]).as_matrix()
        without.desired_twist(np.zeros(3), now, now, rotation, None, None, linear, angular, phase)
        np.testing.assert_allclose(angular, 0.0, atol=1e-9)
