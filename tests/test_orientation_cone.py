"""Orientation tracking and the orientation cone: references, the cone row, closed loops under adversarial
users (pinocchio kinematic loop and MuJoCo Panda, 100 Hz and 1 kHz), degenerate inputs.

Stated bounds on the angle beyond the cone (the issue asks for at most 1 degree): KINEMATIC_CONE_TOLERANCE
(0.01 degree) in the kinematic loops, MUJOCO_CONE_TOLERANCE (0.1 degree) in MuJoCo;
docs/decisions/0092-orientation-cone-row.md has the figures.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from sctqp.control import (
    AngularVelocityMapping,
    BlockViews,
    ControllerConfig,
    ControlStatus,
    LinearVelocityMapping,
    SharedController,
    TickContext,
)
from sctqp.control.constraints import PAD_UPPER, OrientationCone
from sctqp.control.orientation import FixedOrientation, TabulatedOrientation
from sctqp.control.protocols import OrientationReference
from sctqp.cylinder.section_query import LOCATE_SIZE, PHASE
from sctqp.errors import InvalidParameterError
from sctqp.robot.ik import solve_position_ik
from sctqp.sim import MujocoArm
from sctqp.sim import users as scripted
from sctqp.sim.loop import ClosedLoop, Observation

MUJOCO_CONE_TOLERANCE = math.radians(0.1)  # the simulated servo's lag included (0.022 measured)
KINEMATIC_CONE_TOLERANCE = math.radians(0.01)  # what the kinematic loops are held to (0.002 measured)
HALF_ANGLE = math.radians(10.0)
TOOL = np.array([0.0, 0.0, 1.0])
RATES = {"100 Hz": 0.01, "1 kHz": 0.001}


def _cone_angle(rotation: np.ndarray, reference: np.ndarray, axis: np.ndarray = TOOL) -> float:
    return math.acos(float(np.clip((rotation @ axis) @ (reference @ axis), -1.0, 1.0)))


def _start(panda, cylinder, index: int = 40) -> np.ndarray:
    return solve_position_ik(panda, cylinder.centers[index], panda.q_home)


# ------------------------------------------------------------------ users
class _AngularUser:
    """Angular-velocity commands (world frame) that try to take the tool axis out of the cone.

    kind: "outward" (full deflection away from z_ref, plus a tangential part), "random" (uniform, held for
    0.05 s), "bang_bang" (random full-deflection signs every 5 ticks), "switching" (outward and back every 3
    ticks, alternating with a pure tangential turn).
    """

    def __init__(self, kind: str, robot, reference: OrientationReference, dt: float, seed: int = 0) -> None:
        self.kind = kind
        self.robot = robot
        self.reference = reference
        self.dt = dt
        self.rng = np.random.default_rng(seed)
        self.held = np.zeros(3)
        self.k = 0
        self._ref = np.eye(3)

    def _outward(self, q, phase) -> tuple[np.ndarray, np.ndarray]:
        rotation = self.robot.kinematics(q)[1]
        z = rotation @ self.reference.tool_axis
        self.reference.orientation_at(phase, self._ref)
        z_ref = self._ref @ self.reference.tool_axis
        axis = np.cross(z_ref, z)  # turning about z_ref x z increases the angle
        if np.linalg.norm(axis) < 1e-9:
            axis = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        tangential = np.cross(z, axis)  # turns z along the cone's rim
        return axis, tangential

    def __call__(self, q: np.ndarray, phase: float) -> np.ndarray:
        k = self.k
        self.k += 1
        if self.kind == "outward":
            axis, tangential = self._outward(q, phase)
            return axis + 0.5 * tangential
        if self.kind == "random":
            if k % max(1, round(0.05 / self.dt)) == 0:
                self.held = self.rng.uniform(-1.0, 1.0, 3)
            return self.held
        if self.kind == "bang_bang":
            if k % 5 == 0:  # full deflection: outward (with a random tangential sign) or random signs
                axis, tangential = self._outward(q, phase)
                outward = axis + np.sign(self.rng.uniform(-1.0, 1.0)) * tangential
                self.held = outward if self.rng.uniform() < 0.6 else np.sign(self.rng.uniform(-1.0, 1.0, 3))
            return self.held
        axis, tangential = self._outward(q, phase)  # switching
        cycle = (k // 3) % 4
        return (axis, -axis, tangential, axis + tangential)[cycle]


ANGULAR_USERS = ["outward", "random", "bang_bang", "switching"]


def _observation(t, q, p, query) -> Observation:
    return Observation(t, q, p, query.phase, query.level, query.margin, query.center, query.tangent,
                       query.basis, None)  # fmt: skip


def _kinematic_run(
    robot, cylinder, controller, q0, duration, *, angular_user=None, user=None, reference=None
):
    """Pinocchio kinematic loop; returns (cone angle - half-angle (n,), level (n,), q (n, nq), statuses)."""
    dt = controller.config.dt
    controller.reset()
    q = q0.copy()
    query = cylinder.locate(robot.kinematics(q)[0], None)
    excess, levels, configurations, statuses = [], [], [], []
    reference_rotation = np.eye(3)
    for k in range(round(duration / dt)):
        t = k * dt
        p = robot.kinematics(q)[0]
        if angular_user is not None:
            command = angular_user(q, query.phase)
        else:
            command = user(t, _observation(t, q, p, query))
        result = controller.step(q, command, t, t)
        statuses.append(result.status)
        query = controller.last_query or query
        q = robot.integrate(q, result.velocity, dt)
        p, rotation, _ = robot.kinematics(q)
        located = cylinder.locate(p, query.phase)
        half_angle = reference.orientation_at(located.phase, reference_rotation)
        excess.append(_cone_angle(rotation, reference_rotation, reference.tool_axis) - half_angle)
        levels.append(located.level)
        configurations.append(q.copy())
    return np.array(excess), np.array(levels), np.array(configurations), statuses


def _assert_limits_and_statuses(robot, configurations, statuses) -> None:
    assert np.all(configurations <= robot.q_max + 1e-9) and np.all(configurations >= robot.q_min - 1e-9)
    bad = {ControlStatus.QP_FAILED, ControlStatus.INVALID_STATE}
    assert not bad.intersection(statuses)


# ------------------------------------------------------------------ references
def test_fixed_orientation_writes_in_place_and_captures() -> None:
    start = Rotation.from_euler("xyz", [0.2, -0.4, 1.0]).as_matrix()
    reference = FixedOrientation(start, 0.3, tool_axis=(0.0, 0.0, 2.0))
    assert isinstance(reference, OrientationReference)
    np.testing.assert_allclose(reference.tool_axis, TOOL)
    out = np.zeros((3, 3))
    assert reference.orientation_at(math.nan, out) == 0.3
    np.testing.assert_allclose(out, start, atol=1e-12)
    later = Rotation.from_euler("z", 0.7).as_matrix()
    reference.capture(later)
    reference.orientation_at(0.5, out)
    np.testing.assert_allclose(out, later, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rotation": np.eye(3) * 2.0, "half_angle": 0.1}, "orthonormal"),
        ({"rotation": np.diag([1.0, 1.0, -1.0]), "half_angle": 0.1}, "determinant"),
        ({"rotation": np.eye(2), "half_angle": 0.1}, "rotation"),
        ({"rotation": "eye", "half_angle": 0.1}, "rotation"),
        ({"rotation": np.eye(3), "half_angle": 0.0}, "half_angle"),
        ({"rotation": np.eye(3), "half_angle": math.pi}, "half_angle"),
        ({"rotation": np.eye(3), "half_angle": True}, "half_angle"),
        ({"rotation": np.eye(3), "half_angle": math.nan}, "half_angle"),
        ({"rotation": np.eye(3), "half_angle": 0.1, "tool_axis": (0.0, 0.0, 0.0)}, "tool_axis"),
        ({"rotation": np.eye(3), "half_angle": 0.1, "tool_axis": (1.0, math.nan, 0.0)}, "tool_axis"),
    ],
)
def test_fixed_orientation_rejects_bad_arguments(kwargs, match) -> None:
    with pytest.raises(InvalidParameterError, match=match):
        FixedOrientation(**kwargs)


def test_tabulated_orientation_is_the_geodesic_between_knots() -> None:
    knots = Rotation.from_euler("xyz", [[0.0, 0.0, 0.0], [0.5, -0.3, 0.8], [0.2, 0.9, -0.4]])
    phases = np.array([0.1, 0.5, 1.0])
    reference = TabulatedOrientation(phases, knots.as_matrix(), [0.1, 0.3, 0.2])
    expected = Slerp(phases, knots)
    out = np.zeros((3, 3))
    for phase in np.linspace(0.1, 1.0, 37):
        half_angle = reference.orientation_at(phase, out)
        np.testing.assert_allclose(out, expected([phase]).as_matrix()[0], atol=1e-12)
        assert half_angle == pytest.approx(np.interp(phase, phases, [0.1, 0.3, 0.2]), abs=1e-15)
    assert reference.orientation_at(0.0, out) == pytest.approx(0.1)  # clamped
    np.testing.assert_allclose(out, np.eye(3), atol=1e-15)
    assert reference.orientation_at(math.nan, out) == pytest.approx(0.1)  # NaN: the first knot
    assert reference.orientation_at(7.0, out) == pytest.approx(0.2)
    np.testing.assert_allclose(out, knots[2].as_matrix(), atol=1e-12)


@pytest.mark.parametrize(
    ("phases", "rotations", "half_angles", "match"),
    [
        ([0.5, 0.2], np.stack([np.eye(3)] * 2), [0.1, 0.1], "increasing"),
        ([0.0, 1.5], np.stack([np.eye(3)] * 2), [0.1, 0.1], r"\[0, 1\]"),
        ([0.0, 1.0], np.stack([np.eye(3)] * 3), [0.1, 0.1], "shape"),
        ([0.0, 1.0], np.stack([np.eye(3)] * 2), [0.1], "half_angles"),
        ([0.0, 1.0], np.stack([np.eye(3), np.diag([1.0, -1.0, -1.0])]), [0.1, 0.1], "pi apart"),
    ],
)
def test_tabulated_orientation_rejects_bad_tables(phases, rotations, half_angles, match) -> None:
    with pytest.raises(InvalidParameterError, match=match):
        TabulatedOrientation(phases, rotations, half_angles)


# ------------------------------------------------------------------ the row itself
def _bound_cone(reference, nv=7, dt=0.001, **kwargs):
    cone = OrientationCone(reference, **kwargs)
    rows, slack, upper = np.zeros((1, nv)), np.zeros(1), np.zeros(1)
    cone.bind(BlockViews(rows, slack, upper, np.zeros(nv), np.zeros(nv)))
    tick = TickContext(nv, np.zeros(LOCATE_SIZE), dt)
    tick.query[PHASE] = 0.5
    tick.jacobian = np.random.default_rng(0).normal(size=(6, nv))
    return cone, tick, rows, slack, upper


def test_cone_row_is_the_angle_rate_toward_the_reference() -> None:
    cone, tick, rows, slack, upper = _bound_cone(FixedOrientation(np.eye(3), HALF_ANGLE), gain=20.0)
    tick.rotation = Rotation.from_rotvec([0.15, 0.0, 0.0]).as_matrix()  # 0.15 rad about x, inside
    cone.update(tick)
    assert cone.angle == pytest.approx(0.15) and cone.excess == 0.0 and slack[0] == 0.0
    assert upper[0] == pytest.approx(20.0 * (HALF_ANGLE - 0.15))
    # -n . J_w v with n = z x z_ref: the rate of the angle; check by a finite difference along a random v
    v = np.random.default_rng(1).normal(size=7)
    w = tick.jacobian[3:] @ v
    h = 1e-7
    turned = Rotation.from_rotvec(w * h).as_matrix() @ tick.rotation
    rate = (_cone_angle(turned, np.eye(3)) - 0.15) / h
    assert rows[0] @ v == pytest.approx(rate, rel=1e-5)


def test_cone_row_includes_the_reference_turning_along_the_tube(panda, analytic_cylinder) -> None:
    """With a phase-varying reference the row is the full first-order rate of phi - theta: the tool turning,
    the reference turning and the half-angle changing as the end effector moves along the tube (finite
    difference along random v)."""
    q = _start(panda, analytic_cylinder, 60)
    start = Rotation.from_matrix(panda.kinematics(q)[1])
    knots = [Rotation.from_rotvec([0.0, 0.3, 0.0]) * start, Rotation.from_rotvec([0.4, -0.2, 0.0]) * start]
    reference = TabulatedOrientation([0.0, 1.0], [r.as_matrix() for r in knots], [0.4, 0.6])
    cone = OrientationCone(reference)
    controller = SharedController(panda, analytic_cylinder, LinearVelocityMapping("world"),
                                  extra_blocks=[cone])  # fmt: skip
    controller.step(q, np.zeros(3), 0.0, 0.0)
    row = controller.qp.C[-1, : panda.nv].copy()
    phase = controller.last_query.phase

    def angle(v, h):  # phi - theta at q + v h
        q_next = panda.integrate(q, v, h)
        p, rotation, _ = panda.kinematics(q_next)
        out = np.eye(3)
        half_angle = reference.orientation_at(analytic_cylinder.locate(p, phase).phase, out)
        return _cone_angle(rotation, out) - half_angle

    rng = np.random.default_rng(4)
    for _ in range(5):
        v = rng.normal(size=panda.nv) * 0.3
        h = 1e-6
        rate = (angle(v, h) - angle(v, -h)) / (2.0 * h)
        assert row @ v == pytest.approx(rate, rel=2e-2, abs=1e-4)
    # without the reference's term the rate would be off: the term is not negligible here
    jacobian = panda.kinematics(q)[2]
    z, out = panda.kinematics(q)[1] @ TOOL, np.eye(3)
    reference.orientation_at(phase, out)
    n = np.cross(z, out @ TOOL)
    n /= np.linalg.norm(n)
    assert np.abs(row + n @ jacobian[3:]).max() > 0.05


def test_cone_row_recovers_at_the_floor_outside_and_is_soft() -> None:
    cone, tick, _rows, slack, upper = _bound_cone(FixedOrientation(np.eye(3), HALF_ANGLE), recovery_speed=0.2)
    tick.rotation = Rotation.from_rotvec([0.0, 0.5, 0.0]).as_matrix()
    cone.update(tick)
    assert cone.excess == pytest.approx(0.5 - HALF_ANGLE)
    assert slack[0] == -1.0 and cone.softened
    assert upper[0] == pytest.approx(-0.2)  # the floor: back at 0.2 rad/s, not in one tick


def test_cone_turned_off_writes_an_inactive_row_and_back_on_binds_again() -> None:
    """set_reference(None) (a state without an orientation constraint): the row is off even far outside;
    a reference set again binds from the next tick."""
    cone, tick, rows, slack, upper = _bound_cone(FixedOrientation(np.eye(3), HALF_ANGLE))
    tick.rotation = Rotation.from_rotvec([0.0, 0.5, 0.0]).as_matrix()  # outside the cone
    cone.update(tick)
    assert slack[0] == -1.0 and cone.excess > 0.0
    cone.set_reference(None)
    cone.update(tick)
    assert np.all(rows == 0.0) and upper[0] == PAD_UPPER and slack[0] == 0.0
    assert cone.excess == 0.0 and not cone.softened and cone.reference is None
    cone.set_reference(FixedOrientation(np.eye(3), HALF_ANGLE))
    cone.update(tick)
    assert slack[0] == -1.0 and upper[0] == pytest.approx(-0.2)
    off = OrientationCone(None)  # built off
    assert off.reference is None
    with pytest.raises(InvalidParameterError, match="capture_first_tick"):
        OrientationCone(FixedOrientation(np.eye(3), HALF_ANGLE), capture_first_tick=True).set_reference(None)


@pytest.mark.parametrize("case", ["aligned", "anti_parallel", "nan_rotation", "failing_reference"])
def test_cone_row_degenerate_inputs_do_not_raise_or_leak_nan(case) -> None:
    class Failing:
        tool_axis = TOOL

        def __init__(self) -> None:
            self.calls = 0

        def orientation_at(self, phase, rotation_out):
            self.calls += 1
            if self.calls > 1:
                raise RuntimeError("broken reference")
            rotation_out[:] = np.eye(3)
            return HALF_ANGLE

    reference = Failing() if case == "failing_reference" else FixedOrientation(np.eye(3), HALF_ANGLE)
    cone, tick, rows, _slack, upper = _bound_cone(reference)
    tick.rotation = {
        "aligned": np.eye(3),
        "anti_parallel": np.diag([1.0, -1.0, -1.0]),
        "nan_rotation": np.full((3, 3), np.nan),
        "failing_reference": Rotation.from_rotvec([0.1, 0.0, 0.0]).as_matrix(),
    }[case]
    cone.update(tick)
    cone.update(tick)
    if case == "aligned":
        assert upper[0] == PAD_UPPER and np.all(rows == 0.0)
    elif case == "anti_parallel":
        assert np.all(np.isfinite(rows)) and upper[0] == pytest.approx(-cone.recovery_speed)
        assert cone.angle == pytest.approx(math.pi)
        # n is perpendicular to z: any turn about it reduces the angle
        n = -np.linalg.lstsq(tick.jacobian[3:].T, rows[0], rcond=None)[0]
        assert abs(n @ tick.rotation[:, 2]) < 1e-9 and np.linalg.norm(n) == pytest.approx(1.0)
    elif case == "nan_rotation":
        assert np.isnan(upper[0])  # non-finite: the QP's input check stops the tick (never a silent row)
    else:
        assert np.all(np.isfinite(rows)) and upper[0] == pytest.approx(
            cone.gain * (HALF_ANGLE - 0.1), rel=1e-6
        )


def test_cone_rejects_bad_arguments() -> None:
    with pytest.raises(InvalidParameterError, match="reference"):
        OrientationCone(object())
    with pytest.raises(InvalidParameterError, match="gain"):
        OrientationCone(FixedOrientation(np.eye(3), 0.1), gain=0.0)
    with pytest.raises(InvalidParameterError, match="recovery_speed"):
        OrientationCone(FixedOrientation(np.eye(3), 0.1), recovery_speed=math.inf)
    table = TabulatedOrientation([0.0], np.eye(3)[None], [0.1])
    with pytest.raises(InvalidParameterError, match="capture_first_tick"):
        OrientationCone(table, capture_first_tick=True)


# ------------------------------------------------------------------ kinematic closed loops
@pytest.mark.parametrize("rate", list(RATES))
@pytest.mark.parametrize("kind", ANGULAR_USERS)
def test_angular_users_cannot_leave_the_cone(panda, analytic_cylinder, kind, rate) -> None:
    dt = RATES[rate]
    q0 = _start(panda, analytic_cylinder)
    reference = FixedOrientation(panda.kinematics(q0)[1], HALF_ANGLE)
    cone = OrientationCone(reference)
    controller = SharedController(panda, analytic_cylinder, AngularVelocityMapping("world"),
                                  ControllerConfig(dt=dt), extra_blocks=[cone])  # fmt: skip
    user = _AngularUser(kind, panda, reference, dt)
    excess, levels, configurations, statuses = _kinematic_run(
        panda, analytic_cylinder, controller, q0, 4.0, angular_user=user, reference=reference
    )
    assert excess.max() <= KINEMATIC_CONE_TOLERANCE
    if kind != "random":
        assert excess.max() > -math.radians(0.5)  # the user did reach the wall
    assert levels.max() <= 1.0 + 1e-3
    _assert_limits_and_statuses(panda, configurations, statuses)


TRANSLATION_USERS = {
    "random": lambda: scripted.RandomUser(np.random.default_rng(2), hold_time=0.2),
    "outward_push": lambda: scripted.OutwardPushUser(forward=0.3),
    "oscillating": lambda: scripted.OscillatingUser(
        axis=(0.0, 1.0, 1.0), frequency=3.0, offset=(0.3, 0.0, 0.0)
    ),
    "stuck": lambda: scripted.StuckUser((1.0, -1.0, 1.0)),
}


@pytest.mark.parametrize("rate", list(RATES))
@pytest.mark.parametrize("orientation", ["track", "free"])
@pytest.mark.parametrize("name", list(TRANSLATION_USERS))
def test_translation_users_keep_the_tool_in_its_cone(
    panda, analytic_cylinder, name, orientation, rate
) -> None:
    """Translation users with tracking on (or the orientation left free: only the cone holds it), a narrow
    cone (3 degrees) about a phase-varying reference."""
    dt = RATES[rate]
    q0 = _start(panda, analytic_cylinder, 20)
    start = Rotation.from_matrix(panda.kinematics(q0)[1])
    knots = [
        start,
        Rotation.from_rotvec([0.0, 0.2, 0.0]) * start,
        Rotation.from_rotvec([0.15, 0.0, 0.1]) * start,
    ]
    reference = TabulatedOrientation(
        [0.0, 0.5, 1.0], [r.as_matrix() for r in knots], np.radians([3.0, 3.0, 5.0])
    )
    mapping = LinearVelocityMapping("world", orientation=orientation, orientation_reference=reference)
    controller = SharedController(panda, analytic_cylinder, mapping, ControllerConfig(dt=dt),
                                  extra_blocks=[OrientationCone(reference)])  # fmt: skip
    excess, levels, configurations, statuses = _kinematic_run(
        panda, analytic_cylinder, controller, q0, 4.0, user=TRANSLATION_USERS[name](), reference=reference
    )
    assert excess.max() <= KINEMATIC_CONE_TOLERANCE
    assert levels.max() <= 1.0 + 1e-3
    _assert_limits_and_statuses(panda, configurations, statuses)


def test_tracking_converges_with_a_zero_rotation_input(panda, analytic_cylinder) -> None:
    """From 20 degrees off, tracking (gain 2 / s, 0.5 rad/s at most) reaches the reference within 0.2 degree
    in 3 s; the cone (10 degrees) brings the axis in first, at its recovery speed or faster."""
    q0 = _start(panda, analytic_cylinder)
    start = Rotation.from_matrix(panda.kinematics(q0)[1])
    target = (Rotation.from_rotvec([0.0, math.radians(20.0), 0.0]) * start).as_matrix()
    reference = FixedOrientation(target, HALF_ANGLE)
    cone = OrientationCone(reference)
    mapping = LinearVelocityMapping("world", orientation="track", orientation_reference=reference)
    controller = SharedController(panda, analytic_cylinder, mapping, ControllerConfig(dt=0.01),
                                  extra_blocks=[cone])  # fmt: skip
    q = q0.copy()
    errors = []
    for k in range(300):
        t = k * 0.01
        result = controller.step(q, np.zeros(3), t, t)
        assert result.status in (ControlStatus.OK, ControlStatus.SLACK_ACTIVE, ControlStatus.RECOVERING)
        q = panda.integrate(q, result.velocity, 0.01)
        rotation = panda.kinematics(q)[1]
        errors.append(Rotation.from_matrix(rotation.T @ target).magnitude())
    errors = np.degrees(errors)
    assert errors[0] > 19.0
    assert errors[-1] < 0.2
    assert np.argmax(errors < 10.0) * 0.01 < 1.5  # inside the cone well before the end


def test_a_phase_varying_reference_is_followed_along_the_tube(panda, analytic_cylinder) -> None:
    q0 = _start(panda, analytic_cylinder, 3)
    start = Rotation.from_matrix(panda.kinematics(q0)[1])
    knots = [
        start,
        Rotation.from_rotvec([0.0, 0.0, 0.4]) * start,
        Rotation.from_rotvec([0.3, 0.0, 0.4]) * start,
    ]
    reference = TabulatedOrientation([0.0, 0.5, 1.0], [r.as_matrix() for r in knots], np.radians([8.0] * 3))
    mapping = LinearVelocityMapping("cylinder", orientation="track", orientation_reference=reference)
    controller = SharedController(panda, analytic_cylinder, mapping, ControllerConfig(dt=0.01),
                                  extra_blocks=[OrientationCone(reference)])  # fmt: skip
    q = q0.copy()
    errors, phases = [], []
    out = np.eye(3)
    for k in range(600):
        t = k * 0.01
        result = controller.step(q, np.array([0.6, 0.0, 0.0]), t, t)
        q = panda.integrate(q, result.velocity, 0.01)
        p, rotation, _ = panda.kinematics(q)
        phase = analytic_cylinder.locate(p, controller.last_query.phase).phase
        reference.orientation_at(phase, out)
        errors.append(math.degrees(Rotation.from_matrix(rotation.T @ out).magnitude()))
        phases.append(phase)
    assert phases[-1] > 0.9  # went along the tube
    turned = math.degrees(Rotation.from_matrix(knots[-1].as_matrix().T @ start.as_matrix()).magnitude())
    assert turned > 25.0  # the reference turned a lot over the way
    assert max(errors) < 1.5  # and was followed within 1.5 degrees all along (0.8 measured)


def test_capture_first_tick_holds_the_entry_orientation(panda, analytic_cylinder) -> None:
    """ "Hold the grasp orientation within 10 degrees": the cone captures the rotation at its first tick."""
    q0 = _start(panda, analytic_cylinder)
    reference = FixedOrientation(np.eye(3), HALF_ANGLE)  # replaced at the first tick
    cone = OrientationCone(reference, capture_first_tick=True)
    controller = SharedController(panda, analytic_cylinder, AngularVelocityMapping("world"),
                                  ControllerConfig(dt=0.01), extra_blocks=[cone])  # fmt: skip
    excess, _, configurations, statuses = _kinematic_run(
        panda, analytic_cylinder, controller, q0, 2.0,
        angular_user=_AngularUser("outward", panda, reference, 0.01), reference=reference,
    )  # fmt: skip
    np.testing.assert_allclose(reference.rotation, panda.kinematics(q0)[1], atol=1e-12)
    assert excess.max() <= KINEMATIC_CONE_TOLERANCE and excess.max() > -math.radians(0.5)
    _assert_limits_and_statuses(panda, configurations, statuses)


def test_anti_parallel_reference_recovers_without_nan(panda, analytic_cylinder) -> None:
    q0 = _start(panda, analytic_cylinder)
    start = panda.kinematics(q0)[1]
    flipped = start @ np.diag([1.0, -1.0, -1.0])  # tool axis exactly reversed
    reference = FixedOrientation(flipped, HALF_ANGLE)
    cone = OrientationCone(reference, recovery_speed=0.3)
    controller = SharedController(panda, analytic_cylinder, AngularVelocityMapping("world"),
                                  ControllerConfig(dt=0.01), extra_blocks=[cone])  # fmt: skip
    q = q0.copy()
    angles = []
    for k in range(100):
        result = controller.step(q, np.zeros(3), k * 0.01, k * 0.01)
        assert np.all(np.isfinite(result.velocity))
        assert result.status not in (ControlStatus.QP_FAILED, ControlStatus.INVALID_STATE)
        q = panda.integrate(q, result.velocity, 0.01)
        angles.append(cone.angle)
    assert angles[0] == pytest.approx(math.pi, abs=1e-6)
    assert angles[-1] < math.pi - 0.2  # turning back


def test_tracking_mapping_modes_and_validation() -> None:
    target = Rotation.from_rotvec([0.0, 0.4, 0.0]).as_matrix()
    reference = TabulatedOrientation([0.0, 1.0], [np.eye(3), target], [0.1, 0.1])
    mapping = LinearVelocityMapping("world", orientation="track", orientation_reference=reference,
                                    orientation_gain=1.0, max_angular_speed=10.0)  # fmt: skip
    linear, angular = np.zeros(3), np.zeros(3)
    mapping.desired_twist(np.zeros(3), 0.0, 0.0, np.eye(3), None, None, linear, angular, 1.0)
    np.testing.assert_allclose(angular, [0.0, 0.4, 0.0], atol=1e-12)
    mapping.desired_twist(np.zeros(3), 0.0, 0.0, np.eye(3), None, None, linear, angular, math.nan)
    np.testing.assert_allclose(angular, [0.0, 0.4, 0.0], atol=1e-12)  # NaN: the last phase seen
    mapping.desired_twist(np.zeros(3), 0.0, 0.0, np.eye(3), None, None, linear, angular, 0.0)
    np.testing.assert_allclose(angular, 0.0, atol=1e-12)
    assert mapping.tracks_orientation
    with pytest.raises(InvalidParameterError, match="orientation_reference"):
        LinearVelocityMapping("world", orientation="track")
    with pytest.raises(InvalidParameterError, match="orientation_reference"):
        mapping.set_orientation_reference(object())


# ------------------------------------------------------------------ MuJoCo
@pytest.mark.parametrize("rate", list(RATES))
@pytest.mark.parametrize("kind", ["outward", "bang_bang", "switching"])
def test_mujoco_panda_angular_users_stay_in_the_cone(panda, analytic_cylinder, kind, rate) -> None:
    dt = RATES[rate]
    arm = MujocoArm.panda(panda)
    q0 = _start(panda, analytic_cylinder)
    reference = FixedOrientation(panda.kinematics(q0)[1], HALF_ANGLE)
    cone = OrientationCone(reference)
    controller = SharedController(panda, analytic_cylinder, AngularVelocityMapping("world"),
                                  ControllerConfig(dt=dt), extra_blocks=[cone])  # fmt: skip
    loop = ClosedLoop(arm, controller, control_rate=1.0 / dt)
    angular_user = _AngularUser(kind, panda, reference, dt)
    rollout = loop.run(lambda t, observation: angular_user(observation.q, observation.phase), 4.0, q0=q0)
    # measured on MuJoCo's joint positions (the site's rotation equals pinocchio's there)
    angles = [_cone_angle(panda.kinematics(q)[1], reference.rotation) for q in rollout.q]
    excess = np.array(angles) - HALF_ANGLE
    assert excess.max() <= MUJOCO_CONE_TOLERANCE
    assert excess.max() > -math.radians(0.5)
    assert analytic_cylinder.levels(rollout.ee_position).max() <= 1.02
    assert rollout.joint_limit_violation() == 0.0 and arm.warnings() == {}
    counts = rollout.summary()["status_counts"]
    assert "QP_FAILED" not in counts and "INVALID_STATE" not in counts


@pytest.mark.parametrize("arm_name", ["jaco2", "ur5"])
def test_other_arms_keep_the_tool_in_its_cone(learned_cylinder, arm_name) -> None:
    """The JACO2 (continuous joints, slow wrist) and the UR5, kinematic loop at 100 Hz, outward and
    bang-bang angular users."""
    from sctqp.robot import RobotModel

    robot = getattr(RobotModel, arm_name)()
    q0 = solve_position_ik(robot, learned_cylinder.centers[10], robot.q_home)
    for kind in ("outward", "bang_bang"):
        reference = FixedOrientation(robot.kinematics(q0)[1], HALF_ANGLE)
        cone = OrientationCone(reference)
        controller = SharedController(robot, learned_cylinder, AngularVelocityMapping("world"),
                                      ControllerConfig(dt=0.01), extra_blocks=[cone])  # fmt: skip
        user = _AngularUser(kind, robot, reference, 0.01)
        excess, levels, configurations, statuses = _kinematic_run(
            robot, learned_cylinder, controller, q0, 4.0, angular_user=user, reference=reference
        )
        assert excess.max() <= KINEMATIC_CONE_TOLERANCE
        assert excess.max() > -math.radians(0.5)
        assert levels.max() <= 1.0 + 1e-3
        positions = np.array([robot.joint_positions(q) for q in configurations])
        assert np.all(positions <= robot.q_max + 1e-9) and np.all(positions >= robot.q_min - 1e-9)
        assert not {ControlStatus.QP_FAILED, ControlStatus.INVALID_STATE}.intersection(statuses)


def test_ticks_compile_nothing(panda, analytic_cylinder) -> None:
    """The cone's and the tabulated reference's kernels are compiled (or loaded) when the controller is
    built, for the tick's layouts: ticking adds no signature (a tick that compiled would take ms)."""
    from sctqp.control.constraints.orientation_cone import cone_row_into
    from sctqp.control.orientation import _tabulated_into

    q = _start(panda, analytic_cylinder)
    start = panda.kinematics(q)[1]
    references = [
        FixedOrientation(start, HALF_ANGLE),
        TabulatedOrientation([0.0, 1.0], [start, start], [0.2, 0.3]),
    ]
    controllers = []
    for reference in references:
        mapping = LinearVelocityMapping("world", orientation="track", orientation_reference=reference)
        controllers.append(
            SharedController(panda, analytic_cylinder, mapping, extra_blocks=[OrientationCone(reference)])
        )
    compiled = (len(cone_row_into.signatures), len(_tabulated_into.signatures))
    for controller in controllers:
        for k in range(3):
            controller.step(q, np.array([0.3, 0.0, 0.0]), 0.001 * k, 0.001 * k)
    assert (len(cone_row_into.signatures), len(_tabulated_into.signatures)) == compiled
