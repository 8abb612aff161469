"""Faults a real arm and joystick produce: bad readings and jumps (solver recovery), skewed or backward
clocks, commands that are not real numbers (issue 11, items 1, 2 and 7)."""

from __future__ import annotations

import numpy as np
import pytest

from sctqp.control import ControllerConfig, ControlStatus, LinearVelocityMapping, SharedController
from sctqp.control.input_mapping import AngularVelocityMapping
from sctqp.control.qp import QPOutcome, QPSettings, TickQP
from sctqp.control.status import InputStatus
from sctqp.cylinder import GeneralizedCylinder
from sctqp.cylinder.examples import analytic_approach_cylinder
from sctqp.demos import load_example_demonstrations
from sctqp.errors import InvalidParameterError
from sctqp.robot import RobotModel
from sctqp.robot.ik import solve_position_ik
from sctqp.skills import Skill

DT = 0.001
COMMAND = np.array([0.3, 0.2, -0.1])
ACCEPTED = (ControlStatus.OK, ControlStatus.SLACK_ACTIVE, ControlStatus.RECOVERING)  # a QP answer in use


@pytest.fixture(scope="module")
def skill() -> Skill:
    return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))


@pytest.fixture(scope="module")
def q0(panda: RobotModel, skill: Skill) -> np.ndarray:
    """A start on the skill's directrix (phase 0.02), as in issue 11."""
    return solve_position_ik(panda, skill.kmp.predict_mean([0.02])[0], panda.q_home)


@pytest.fixture(scope="module")
def cylinders(skill: Skill) -> list[GeneralizedCylinder]:
    """The skill's cylinder, an analytic one elsewhere in the workspace and a corrected (moved) skill's."""
    moved = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))
    moved.begin_correction(0.3)
    for _ in range(50):
        moved.correct([1.0, 0.0, 0.5], 0.01)
    return [skill.cylinder, analytic_approach_cylinder(), moved.cylinder]


def _jump(panda: RobotModel, q0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """q0 + up to 1 rad per joint, kept inside the joint limits."""
    return np.clip(q0 + rng.uniform(-1.0, 1.0, q0.shape), panda.q_min, panda.q_max)


# ---------------------------------------------------------------------------------------- solver recovery
def _solved_problem(settings: QPSettings | None = None) -> TickQP:
    rng = np.random.default_rng(3)
    qp = TickQP(4, 3, settings)
    m = rng.normal(size=(4, 4))
    qp.H[:] = m @ m.T + 0.1 * np.eye(4)
    qp.g[:] = rng.normal(size=4)
    qp.C[:] = rng.normal(size=(3, 4))
    qp.u[:] = 0.1
    qp.l_box[:] = -0.5
    qp.u_box[:] = 0.5
    assert qp.solve() is QPOutcome.SOLVED
    return qp


def test_reset_makes_the_next_solve_cold_and_gives_the_same_answer() -> None:
    qp = _solved_problem()
    cold_iterations = qp.iterations
    first = qp.x.copy()
    assert qp.solve() is QPOutcome.SOLVED
    assert qp.iterations < cold_iterations  # warm: from the previous answer
    qp.reset()
    assert qp.solve() is QPOutcome.SOLVED
    assert qp.iterations == cold_iterations  # cold again: the same path as the first solve
    np.testing.assert_allclose(qp.x, first, atol=1e-9)


@pytest.mark.parametrize("cold_retry", [False, True])
def test_a_solve_after_a_failed_one_starts_cold(cold_retry: bool) -> None:
    qp = _solved_problem(QPSettings(cold_retry=cold_retry))
    good_g = qp.g.copy()
    qp.g[:] = 1e26  # an absurd gradient (what q = 1e30 rad gives through the posture term)
    assert qp.solve() is not QPOutcome.SOLVED
    assert qp.retried is cold_retry
    qp.g[:] = good_g
    assert qp.solve() is QPOutcome.SOLVED
    assert not qp.retried  # it started cold: nothing to retry
    qp.g[:] = np.nan
    assert qp.solve() is QPOutcome.NON_FINITE_INPUT
    qp.g[:] = good_g
    assert qp.solve() is QPOutcome.SOLVED


def test_cold_retry_must_be_a_bool() -> None:
    with pytest.raises(InvalidParameterError, match="cold_retry"):
        QPSettings(cold_retry=1)  # type: ignore[arg-type]


@pytest.mark.slow
@pytest.mark.parametrize("cold_retry", [False, True])
def test_one_absurd_reading_does_not_break_the_controller(panda, skill, q0, cold_retry: bool) -> None:
    controller = SharedController(
        panda, skill.cylinder, config=ControllerConfig(qp=QPSettings(cold_retry=cold_retry))
    )
    assert controller.step(q0, COMMAND, 0.0, 0.0).status in ACCEPTED
    bad = q0.copy()
    bad[0] = 1e30
    assert not np.any(controller.step(bad, COMMAND, DT, DT).velocity)
    statuses = {controller.step(q0, COMMAND, k * DT, k * DT).status for k in range(2, 100)}
    assert statuses <= set(ACCEPTED)  # on main before the fix: QP_FAILED on every tick, for good


@pytest.mark.parametrize("seed", range(3))
def test_joint_jumps_inside_the_limits_never_fail(panda, skill, q0, seed: int) -> None:
    # 300 ticks of jumps of up to 1 rad: 74-85 QP_FAILED per seed before (warm start from a failed solve)
    controller = SharedController(panda, skill.cylinder)
    rng = np.random.default_rng(seed)
    statuses = [controller.step(_jump(panda, q0, rng), COMMAND, k * DT, k * DT).status for k in range(300)]
    assert set(statuses) <= set(ACCEPTED)


def test_without_cold_retry_a_failed_tick_is_followed_by_an_accepted_one(panda, skill, q0) -> None:
    controller = SharedController(
        panda, skill.cylinder, config=ControllerConfig(qp=QPSettings(cold_retry=False))
    )
    rng = np.random.default_rng(1)
    failed = 0
    for k in range(300):
        q = _jump(panda, q0, rng)
        first = controller.step(q, COMMAND, 2 * k * DT, 2 * k * DT)
        failed += first.status is ControlStatus.QP_FAILED
        again = controller.step(q, COMMAND, (2 * k + 1) * DT, (2 * k + 1) * DT)
        assert again.status in ACCEPTED  # the same reading, now solved cold
    assert failed > 0  # the sequence does exercise failed warm starts (else this test shows nothing)


@pytest.mark.slow
def test_cylinder_swaps_and_jumps_never_fail(panda, q0, cylinders) -> None:
    # 4000 ticks of swaps + jumps: 236 QP_FAILED before, 43 with a cold start after failures only, 0 with the
    # cold retry; here 1000 ticks
    controller = SharedController(panda, cylinders[0])
    rng = np.random.default_rng(0)
    for k in range(1000):
        controller.set_cylinder(cylinders[rng.integers(len(cylinders))])
        result = controller.step(_jump(panda, q0, rng), rng.uniform(-1.0, 1.0, 3), k * DT, k * DT)
        assert result.status in ACCEPTED, (k, result.diagnostics.message)


def test_controller_reset_resets_the_solver(panda, skill, q0) -> None:
    """Needs SharedController.reset() to call self.qp.reset() (controller change, see the report)."""
    fresh = SharedController(panda, skill.cylinder)
    cold_iterations = fresh.step(q0, COMMAND, 0.0, 0.0).diagnostics.iterations
    controller = SharedController(panda, skill.cylinder)
    for k in range(5):
        controller.step(q0, COMMAND, k * DT, k * DT)
    controller.reset()
    result = controller.step(q0, COMMAND, 0.0, 0.0)
    assert result.status in ACCEPTED
    assert result.diagnostics.iterations == cold_iterations


@pytest.mark.parametrize("joint, value", [(0, 1e30), (3, "above"), (5, "below"), (1, 100.0)])
def test_readings_outside_the_joint_limits_are_invalid_state(panda, skill, q0, joint, value) -> None:
    """Needs the joint-range check in SharedController._step (controller change, see the report)."""
    controller = SharedController(panda, skill.cylinder)
    q = q0.copy()
    if value == "above":
        q[joint] = panda.q_max[joint] + 0.5
    elif value == "below":
        q[joint] = panda.q_min[joint] - 0.5
    else:
        q[joint] = value
    result = controller.step(q, COMMAND, 0.0, 0.0)
    assert result.status is ControlStatus.INVALID_STATE
    assert not np.any(result.velocity)
    assert controller.step(q0, COMMAND, DT, DT).status in ACCEPTED


# ---------------------------------------------------------------------------------------- clocks
def _twist(mapping, command, command_time, now):
    linear = np.zeros(3)
    angular = np.zeros(3)
    status = mapping.desired_twist(command, command_time, now, np.eye(3), None, None, linear, angular)
    return status, linear, angular


def _skewed_joystick_run(controller: SharedController, q: np.ndarray, panda: RobotModel):
    """Joystick on the arm's clock for 0.3 s, then 5 s ahead until 0.5 s, then silent until 6 s.

    Returns times (n,), desired speeds (n,), predicted speeds (n,), statuses."""
    times, desired, predicted, statuses = [], [], [], []
    command_time = 0.0
    for k in range(6000):
        t = k * DT
        if t < 0.3:
            command_time = t
        elif t < 0.5:
            command_time = t + 5.0
        result = controller.step(q, np.array([1.0, 0.0, 0.0]), command_time, t)
        q = q + result.velocity * DT
        times.append(t)
        desired.append(np.linalg.norm(result.diagnostics.desired_linear_velocity))
        predicted.append(np.linalg.norm(result.diagnostics.predicted_linear_velocity))
        statuses.append(result.status)
    return np.array(times), np.array(desired), np.array(predicted), statuses


def test_a_joystick_clock_ahead_then_silence_stops_the_arm(panda, skill, q0) -> None:
    controller = SharedController(panda, skill.cylinder, LinearVelocityMapping(deadzone=0.0))
    times, desired, predicted, statuses = _skewed_joystick_run(controller, q0, panda)
    stop_time, timeout = 0.2, 0.1
    assert desired[250] > 0.1  # moving before the skew
    assert np.all(desired[times >= 0.5 + timeout + stop_time] == 0.0)  # the brief's bound
    assert np.all(desired[times >= 0.3 + stop_time + DT] == 0.0)  # in fact: from the first skewed command
    assert np.all(np.diff(desired[299:]) <= 1e-12)  # decelerates, never speeds up again
    assert desired[310] > 0.0  # a ramp, not a jump to zero
    assert predicted[-1] < 1e-3  # what is left is the posture and cap recovery of a zero command
    assert all(s is not ControlStatus.OK for s in statuses[300:])  # before the fix: OK until t = 5.5 s
    assert all(s in (ControlStatus.STALE_INPUT, ControlStatus.CLOCK_FAULT) for s in statuses[300:])


def test_a_skewed_clock_is_reported_as_clock_fault(panda, skill, q0) -> None:
    """Needs SharedController._step to map InputStatus.CLOCK_FAULT to ControlStatus.CLOCK_FAULT (see the
    report); until then it is reported STALE_INPUT."""
    controller = SharedController(panda, skill.cylinder, LinearVelocityMapping(deadzone=0.0))
    _, _, _, statuses = _skewed_joystick_run(controller, q0, panda)
    assert statuses[250] is ControlStatus.OK
    assert all(s is ControlStatus.CLOCK_FAULT for s in statuses[300:])


@pytest.mark.parametrize("mapping_type", [LinearVelocityMapping, AngularVelocityMapping])
def test_future_stamps_beyond_the_tolerance_are_a_clock_fault(mapping_type) -> None:
    mapping = mapping_type(deadzone=0.0, clock_tolerance=0.005)
    assert _twist(mapping, COMMAND, 1.004, 1.0)[0] is InputStatus.OK  # within the tolerance
    status, linear, angular = _twist(mapping, COMMAND, 1.02, 1.001)
    assert status is InputStatus.CLOCK_FAULT
    assert np.linalg.norm(linear + angular) > 0.0  # ramping down from the last fresh velocity, not a jump


def test_a_future_command_stays_refused_when_its_stamp_becomes_current() -> None:
    mapping = LinearVelocityMapping(deadzone=0.0, stop_time=0.2)
    assert _twist(mapping, COMMAND, 0.0, 0.0)[0] is InputStatus.OK
    speeds = []
    for k in range(1, 800):
        now = k * DT
        status, linear, _ = _twist(mapping, COMMAND, 0.5, now)  # stamped 0.5 s ahead, then silence
        assert status is InputStatus.CLOCK_FAULT
        speeds.append(np.linalg.norm(linear))
    speeds = np.array(speeds)
    assert np.all(np.diff(speeds) <= 1e-15)
    np.testing.assert_allclose(speeds[99], 0.5 * speeds[0], rtol=0.02)  # linear ramp over stop_time
    assert np.all(speeds[200:] == 0.0)  # still zero once now passes the stamp (0.5 s)
    # a new command on the right clock is fresh again
    assert _twist(mapping, COMMAND, 0.8, 0.8)[0] is InputStatus.OK


def test_now_going_backwards_is_a_clock_fault() -> None:
    mapping = LinearVelocityMapping(deadzone=0.0, stop_time=0.2)
    for k in range(10):
        assert _twist(mapping, COMMAND, k * DT, k * DT)[0] is InputStatus.OK
    fresh_speed = np.linalg.norm(_twist(mapping, COMMAND, 0.01, 0.01)[1])
    # the arm's clock jumps back 1 s; the joystick keeps its stamps (now in the future): stop over stop_time
    speeds = []
    for k in range(300):
        now = -1.0 + k * DT
        status, linear, _ = _twist(mapping, COMMAND, 0.01, now)
        assert status is InputStatus.CLOCK_FAULT
        speeds.append(np.linalg.norm(linear))
    assert speeds[0] <= fresh_speed
    assert np.all(np.diff(speeds) <= 1e-15) and speeds[-1] == 0.0
    # one backward glitch with a consistent joystick: one faulty tick, then fresh again
    mapping.reset()
    assert _twist(mapping, COMMAND, 5.0, 5.0)[0] is InputStatus.OK
    assert _twist(mapping, COMMAND, 4.9, 4.9)[0] is InputStatus.CLOCK_FAULT
    assert _twist(mapping, COMMAND, 4.901, 4.901)[0] is InputStatus.OK
    # equal times are not backwards
    assert _twist(mapping, COMMAND, 4.901, 4.901)[0] is InputStatus.OK


@pytest.mark.parametrize(
    "command_time, now", [(np.nan, 1.0), (1.0, np.nan), (-np.inf, 1.0), (1.0, np.inf), (np.inf, 1.0)]
)
def test_non_finite_times_are_stale_at_once_and_do_not_poison_the_clock(command_time, now) -> None:
    mapping = LinearVelocityMapping(deadzone=0.0)
    assert _twist(mapping, COMMAND, 0.9, 0.9)[0] is InputStatus.OK
    status, linear, _ = _twist(mapping, COMMAND, command_time, now)
    assert status in (InputStatus.STALE, InputStatus.CLOCK_FAULT)
    assert not np.any(linear)
    assert _twist(mapping, COMMAND, 1.05, 1.05)[0] is InputStatus.OK  # a finite clock afterwards is trusted


def test_a_forward_spike_of_now_stops_once_and_does_not_stall_the_clock() -> None:
    mapping = LinearVelocityMapping(deadzone=0.0)
    assert _twist(mapping, COMMAND, 1.0, 1.0)[0] is InputStatus.OK
    status, linear, _ = _twist(mapping, COMMAND, 1.001, 1e9)  # a glitched reading of the arm's clock
    assert status is InputStatus.STALE and not np.any(linear)
    status, linear, _ = _twist(mapping, COMMAND, 1.002, 1.002)  # back to normal: behind the spike
    assert status is InputStatus.CLOCK_FAULT and not np.any(linear)  # the factor does not rise again
    assert _twist(mapping, COMMAND, 1.003, 1.003)[0] is InputStatus.OK


def test_stale_ramp_unchanged_by_the_clock_checks() -> None:
    mapping = LinearVelocityMapping(deadzone=0.0, timeout=0.1, stop_time=0.2)
    _, fresh, _ = _twist(mapping, COMMAND, 0.0, 0.0)
    status, linear, _ = _twist(mapping, COMMAND, 0.0, 0.2)  # half way down the ramp
    assert status is InputStatus.STALE
    np.testing.assert_allclose(linear, 0.5 * fresh, atol=1e-15)


def test_clock_tolerance_is_validated() -> None:
    for bad in (-0.001, np.nan, np.inf):
        with pytest.raises(InvalidParameterError, match="clock_tolerance"):
            LinearVelocityMapping(clock_tolerance=bad)


# ---------------------------------------------------------------------------------------- strict commands
@pytest.mark.parametrize(
    "command",
    [
        ["1", "0", "0"],
        np.array(["1", "0", "0"]),
        [True, False, False],
        np.array([True, False, False]),
        [np.bool_(True), 0.0, 0.0],
        (1 + 0j, 0.0, 0.0),
        np.array([1 + 0j, 0.0, 0.0]),
        np.array([1.0, 0.0, 0.0], dtype=object),
        [1.0, 0.0, None],
        [10**400, 0, 0],
        b"abc",
        "abc",
        {"x": 1},
        np.zeros((3, 1)),
        [[1.0], [0.0], [0.0]],
    ],
    ids=repr,
)
def test_commands_that_are_not_three_real_numbers_are_invalid(command) -> None:
    mapping = LinearVelocityMapping(deadzone=0.0)
    assert _twist(mapping, COMMAND, 0.0, 0.0)[0] is InputStatus.OK
    status, linear, _ = _twist(mapping, command, 0.001, 0.001)
    assert status is InputStatus.INVALID
    assert not np.any(linear)
    # the last fresh velocity was dropped: a stale ramp after it starts from zero
    assert not np.any(_twist(mapping, command, 0.001, 0.15)[1])


@pytest.mark.parametrize(
    "command",
    [
        [1, 0, -1],
        (1.0, np.float32(0.0), np.int64(-1)),
        np.array([1, 0, -1], dtype=np.int32),
        np.array([1, 0, 255], dtype=np.uint8)[[0, 1, 1]],
        np.array([1.0, 0.0, -1.0], dtype=np.float32),
        np.array([1.0, 9.0, 0.0, 9.0, -1.0, 9.0])[::2],  # non-contiguous float64
    ],
    ids=repr,
)
def test_real_number_commands_of_any_real_type_are_accepted(command) -> None:
    mapping = LinearVelocityMapping(deadzone=0.0)
    expected = np.array([float(c) for c in np.asarray(command).tolist()])
    status, linear, _ = _twist(mapping, command, 0.0, 0.0)
    reference = _twist(LinearVelocityMapping(deadzone=0.0), expected, 0.0, 0.0)[1]
    assert status is InputStatus.OK
    np.testing.assert_array_equal(linear, reference)
    read_only = np.array(expected)
    read_only.flags.writeable = False
    np.testing.assert_array_equal(_twist(mapping, read_only, 0.0, 0.0)[1], reference)


def test_string_command_moves_nothing_in_the_controller(panda, skill, q0) -> None:
    zero = SharedController(panda, skill.cylinder).step(q0, np.zeros(3), 0.0, 0.0)
    result = SharedController(panda, skill.cylinder).step(q0, ["1", "0", "0"], 0.0, 0.0)
    assert result.status is ControlStatus.INVALID_INPUT
    assert not np.any(result.diagnostics.desired_linear_velocity)
    np.testing.assert_allclose(result.velocity, zero.velocity, atol=1e-12)  # exactly a zero command


# ---------------------------------------------------------------------------------------- recovery (item 3)
def _kinematic_recovery(panda, skill, q, command, ticks=600):
    """Integrate the controller's velocity on the pinocchio model (no servo lag): per tick the
    end-effector speed (m/s), status and level."""
    controller = SharedController(panda, skill.cylinder)
    p_prev = panda.kinematics(q)[0]
    speeds, statuses, levels = [], [], []
    for k in range(ticks):
        result = controller.step(q, command, k * DT, k * DT)
        q = q + result.velocity * DT
        p = panda.kinematics(q)[0]
        speeds.append(float(np.linalg.norm(p - p_prev)) / DT)
        statuses.append(result.status)
        levels.append(result.diagnostics.level)
        p_prev = p
    return np.array(speeds), statuses, np.array(levels)


def _starts_outside(panda, skill, n: int, seed: int):
    rng = np.random.default_rng(seed)
    starts = []
    while len(starts) < n:
        phase = rng.uniform(0.1, 0.9)
        target = skill.kmp.predict_mean([phase])[0] + rng.normal(size=3) * 0.12
        try:
            q = solve_position_ik(panda, target, panda.q_home)
        except InvalidParameterError:
            continue
        if skill.cylinder.locate(panda.kinematics(q)[0]).level > 1.3:
            starts.append(q)
    return starts


def test_recovery_from_outside_is_reported_and_at_most_recovery_speed(panda, skill) -> None:
    # issue 11 item 3: on main a zero command returned at a median 72 mm/s and up to 233 mm/s (recovery_speed
    # 50 mm/s), with status OK on every tick outside
    for q in _starts_outside(panda, skill, 6, seed=1):
        speeds, statuses, levels = _kinematic_recovery(panda, skill, q, np.zeros(3))
        outside = levels > 1.01  # the level each tick saw, before its command
        assert outside[:10].all()
        flagged = [status for status, out in zip(statuses, outside, strict=True) if out]
        assert all(status is ControlStatus.RECOVERING for status in flagged)
        assert speeds[1:].max() <= 0.05 * 1.02  # m/s, whatever the number of violated rows
        assert levels[-1] < levels[0]  # it does go back


def test_recovery_with_a_user_command_stays_below_the_mappings_max_speed(panda, skill) -> None:
    rng = np.random.default_rng(4)
    for q in _starts_outside(panda, skill, 4, seed=2):
        command = rng.uniform(-1.0, 1.0, 3)
        speeds, _, _ = _kinematic_recovery(panda, skill, q, command, ticks=400)
        assert speeds[1:].max() <= LinearVelocityMapping().max_speed * 1.02


# ------------------------------------------------------------------------------------ readings (items 4, 7)
def _kernel_signatures() -> dict[str, int]:
    """How many specialisations each compiled kernel of the tick holds."""
    import numba

    from sctqp.control import objective, qp
    from sctqp.control.constraints import (
        _cap_kernels,
        _row_common,
        _row_kernels,
        _slope_kernels,
        joint_limits,
    )
    from sctqp.cylinder import _locate

    counts = {}
    for module in (
        objective,
        qp,
        _row_kernels,
        _row_common,
        _slope_kernels,
        _cap_kernels,
        joint_limits,
        _locate,
    ):
        for name in dir(module):
            kernel = getattr(module, name)
            if isinstance(kernel, numba.core.registry.CPUDispatcher):
                counts[f"{module.__name__}.{name}"] = len(kernel.signatures)
    return counts


def test_no_reading_layout_makes_the_tick_compile(panda, skill, q0) -> None:
    # issue 11 item 4: a read-only or non-contiguous q made numba specialise anew (450-1600 ms on a fresh
    # install); every valid layout is normalised to the one compiled when the controller is built
    controller = SharedController(panda, skill.cylinder)
    before = _kernel_signatures()
    read_only = q0.copy()
    read_only.flags.writeable = False
    strided = np.repeat(q0, 2)[::2]
    fortran = np.asfortranarray(q0.reshape(7, 1)).reshape(7)
    layouts = [read_only, strided, q0.astype(np.float32), q0.astype(np.float16), list(q0), tuple(q0), fortran]
    layouts.append(np.round(q0).astype(np.int64))
    layouts.append(np.asarray(q0, dtype=np.dtype(">f8")))  # big-endian
    for k, q in enumerate(layouts):
        result = controller.step(q, COMMAND, k * DT, k * DT)
        assert result.status in ACCEPTED or result.status is ControlStatus.INVALID_STATE, result.status
    assert _kernel_signatures() == before


@pytest.mark.parametrize(
    "reading",
    [
        "complex",
        "bool",
        "text",
        "object",
        "hundred_rad",
    ],
)
def test_readings_that_are_not_real_joint_positions_are_invalid_state(panda, skill, q0, reading) -> None:
    controller = SharedController(panda, skill.cylinder)
    q = {
        "complex": q0 + 1e-3j,
        "bool": np.ones(7, dtype=bool),
        "text": [str(v) for v in q0],
        "object": np.array(list(q0), dtype=object),
        "hundred_rad": np.concatenate([[100.0], q0[1:]]),
    }[reading]
    result = controller.step(q, COMMAND, 0.0, 0.0)
    assert result.status is ControlStatus.INVALID_STATE
    np.testing.assert_array_equal(result.velocity, np.zeros(7))
    assert controller.step(q0, COMMAND, DT, DT).status in ACCEPTED  # and the next good reading is served


@pytest.mark.parametrize("stamp", ["1.5", True, 1 + 0j, None, [0.0]])
def test_timestamps_that_are_not_real_numbers_count_as_stale(panda, skill, q0, stamp) -> None:
    controller = SharedController(panda, skill.cylinder)
    result = controller.step(q0, COMMAND, stamp, 0.0)
    assert result.status is ControlStatus.STALE_INPUT
    assert np.allclose(result.diagnostics.desired_linear_velocity, 0.0)


def test_set_cylinder_refuses_what_would_break_the_tick(panda, skill) -> None:
    controller = SharedController(panda, skill.cylinder)
    for cylinder in (None, "cylinder", 3.0):
        with pytest.raises(InvalidParameterError, match="cylinder"):
            controller.set_cylinder(cylinder)
    for velocity in ([1e6, 0.0, 0.0], [np.nan, 0.0, 0.0], [1.0, 2.0], ["0", "0", "0"], [1j, 0, 0]):
        with pytest.raises(InvalidParameterError, match="section_velocity"):
            controller.set_cylinder(skill.cylinder, velocity)
    assert controller.cylinder is skill.cylinder  # nothing changed
    controller.set_cylinder(skill.cylinder, [0.01, 0.0, 0.0])  # a plausible section velocity is taken
