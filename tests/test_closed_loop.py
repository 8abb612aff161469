"""Closed loop in MuJoCo: adversarial scripted users, recovery, bad inputs, no simulator warnings.

Stated tolerance: the MuJoCo end-effector site stays inside the cylinder span and at level <= 1.02 (2 % of
the local section radius: at most 2.8 mm at the widest sections here, 0.3 mm at the goal), with the default
wall_margin = 0. The excess over 1 comes from the simulated velocity servo's tracking lag when the command
reverses (worst seen: 1.011 with a 3 Hz full-deflection oscillation at the narrow end) and from the rows'
first-order treatment of the moving section.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sctqp.control import (
    ControllerConfig,
    ControlStatus,
    CylinderRowSettings,
    LinearVelocityMapping,
    SharedController,
)
from sctqp.errors import InvalidParameterError
from sctqp.robot.ik import solve_position_ik
from sctqp.sim import MujocoArm
from sctqp.sim import users as scripted
from sctqp.sim.arms import ADVERSARIAL_USERS
from sctqp.sim.loop import ClosedLoop, Observation

LEVEL_TOLERANCE = 1.02


@pytest.fixture(scope="module")
def arm(panda) -> MujocoArm:
    return MujocoArm.panda(panda)


def _loop(arm, panda, cylinder, mode="polytope", frame="world") -> ClosedLoop:
    controller = SharedController(
        panda, cylinder, LinearVelocityMapping(frame), ControllerConfig(rows=CylinderRowSettings(mode=mode))
    )
    return ClosedLoop(arm, controller, control_rate=1000.0)


def _start(panda, cylinder, index: int = 10) -> np.ndarray:
    return solve_position_ik(panda, cylinder.centers[index], panda.q_home)


def _assert_safe(rollout, arm, cylinder, controller) -> None:
    levels = cylinder.levels(rollout.ee_position)  # MuJoCo's site, measured independently of the controller
    assert np.all(np.isfinite(levels)), "left the cylinder span"
    assert levels.max() <= LEVEL_TOLERANCE
    assert rollout.joint_limit_violation() == 0.0
    margin = controller.joint_box.margin
    assert np.all(rollout.q <= rollout.q_max - margin + 1e-3)
    assert np.all(rollout.q >= rollout.q_min + margin - 1e-3)
    assert arm.warnings() == {}
    counts = rollout.summary()["status_counts"]
    assert "QP_FAILED" not in counts and "INVALID_STATE" not in counts


ADVERSARIAL = ADVERSARIAL_USERS  # shared with benchmarks/arms.py


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["polytope", "barrier"])
def test_adversarial_users_stay_inside_learned_cylinder(arm, panda, learned_cylinder, mode) -> None:
    """4 users x 5 s = 20 s of simulated time per row mode."""
    loop = _loop(arm, panda, learned_cylinder, mode)
    q0 = _start(panda, learned_cylinder)
    for make_user in ADVERSARIAL.values():
        rollout = loop.run(make_user(), 5.0, q0=q0)
        _assert_safe(rollout, arm, learned_cylinder, loop.controller)
        assert rollout.summary()["max_ee_speed"] <= 0.25  # ISO 10218 reduced speed


@pytest.mark.slow
@pytest.mark.parametrize("name", list(ADVERSARIAL))
@pytest.mark.parametrize("mode", ["polytope", "barrier"])
def test_long_adversarial_runs(arm, panda, learned_cylinder, analytic_cylinder, name, mode) -> None:
    for cylinder in (learned_cylinder, analytic_cylinder):
        loop = _loop(arm, panda, cylinder, mode)
        rollout = loop.run(ADVERSARIAL[name](), 20.0, q0=_start(panda, cylinder))
        _assert_safe(rollout, arm, cylinder, loop.controller)


@pytest.mark.slow
def test_along_directrix_reaches_the_goal(arm, panda, learned_cylinder) -> None:
    loop = _loop(arm, panda, learned_cylinder, frame="cylinder")
    rollout = loop.run(
        scripted.AlongDirectrixUser(frame="cylinder"), 5.0, q0=_start(panda, learned_cylinder, 3)
    )
    _assert_safe(rollout, arm, learned_cylinder, loop.controller)
    # at the end cap: sections are spaced in arc length, and the directrix barely moves over its last phases
    # (the demonstrations come to rest), so "close to the end" is a distance, not a phase
    final = rollout.ee_position[-1]
    assert np.linalg.norm(final - learned_cylinder.centers[-1]) < 0.01
    assert rollout.phase[-1] > 0.9
    speeds = rollout.ee_speed()
    assert np.median(speeds[100:1000]) == pytest.approx(0.15, rel=0.05)  # unconstrained: full commanded speed


def test_start_outside_recovers(arm, panda, analytic_cylinder) -> None:
    query = analytic_cylinder.locate(analytic_cylinder.centers[60])
    outside = analytic_cylinder.centers[60] + query.basis @ np.linalg.solve(
        query.whitening, np.array([1.4 * analytic_cylinder.chi, 0.0])
    )
    q0 = solve_position_ik(panda, outside, panda.q_home)
    loop = _loop(arm, panda, analytic_cylinder)
    rollout = loop.run(scripted.ConstantUser(np.zeros(3)), 3.0, q0=q0)
    levels = analytic_cylinder.levels(rollout.ee_position)
    assert levels[0] > 1.3
    inside = np.flatnonzero(levels <= 1.0)
    assert inside.size and np.all(levels[inside[0] :] <= 1.0 + 1e-3)  # came back and stayed
    assert rollout.summary()["max_ee_speed"] <= 0.05 * np.sqrt(2.0) + 0.01  # bounded recovery speed
    assert rollout.joint_limit_violation() == 0.0 and arm.warnings() == {}


def test_nan_injection_and_stale_user(arm, panda, analytic_cylinder) -> None:
    loop = _loop(arm, panda, analytic_cylinder)
    q0 = _start(panda, analytic_cylinder, 40)
    nan_user = scripted.NaNInjectorUser(scripted.OutwardPushUser(forward=0.2), period=0.25, burst=0.05)
    rollout = loop.run(nan_user, 2.0, q0=q0)
    _assert_safe(rollout, arm, analytic_cylinder, loop.controller)
    invalid = np.array([s is ControlStatus.INVALID_INPUT for s in rollout.statuses()])
    assert 0.15 < invalid.mean() < 0.25
    assert np.all(np.isnan(rollout.command[invalid]).any(axis=1))

    stale_user = scripted.StaleUser(scripted.ConstantUser((0.0, 1.0, 0.5)), stop_after=0.5)
    rollout = loop.run(stale_user, 1.5, q0=q0)
    _assert_safe(rollout, arm, analytic_cylinder, loop.controller)
    statuses = rollout.statuses()
    assert statuses[300] is ControlStatus.OK and statuses[700] is ControlStatus.STALE_INPUT
    speeds = rollout.ee_speed()
    assert speeds[-100:].max() < 0.005  # came to rest


def _arm_state(arm: MujocoArm) -> np.ndarray:
    data = arm.data
    return np.concatenate([data.qpos, data.qvel, data.act, data.ctrl, [data.time]])


def test_drive_is_apply_joint_velocity_then_step(panda) -> None:
    """The loop's fused per-tick call leaves exactly the state of the two-call path: clipping to the
    velocity limits, the cut at the joint range, a non-finite command (hold), several substeps."""
    fused, reference = MujocoArm.panda(panda), MujocoArm.panda(panda)
    near_limit = panda.q_home.copy()
    near_limit[3] = panda.q_max[3] - 0.002  # the target reaches the joint range within a few ticks
    rng = np.random.default_rng(3)
    for arm in (fused, reference):
        arm.reset(near_limit)
    for k in range(400):
        v = rng.uniform(-1.5, 1.5, 7) * panda.v_max  # beyond the limits half of the time
        v[3] = abs(v[3])  # pushes joint 4 into its upper limit
        if k % 50 == 7:
            v[k % 7] = np.nan
        if k % 50 == 8:
            v[0] = np.inf
        n_steps = 1 + k % 3
        fused.drive(v, n_steps)
        reference.apply_joint_velocity(v, n_steps * reference.timestep)
        reference.step(n_steps)
        assert np.array_equal(_arm_state(fused), _arm_state(reference)), k
        assert np.array_equal(fused.ee_position(), reference.ee_position()), k
    assert fused.warnings() == {}
    assert fused.servo_target()[3] <= panda.q_max[3] + 1e-12  # the cut held the target at the limit


def test_drive_rejects_bad_arguments(arm) -> None:
    with pytest.raises(InvalidParameterError, match="v must have shape"):
        arm.drive(np.zeros(6), 1)
    with pytest.raises(InvalidParameterError, match="n_steps"):
        arm.drive(np.zeros(7), 0)


@pytest.mark.parametrize("timestep", [0.0, -1e-3, float("nan"), float("inf"), True, "1e-3"])
def test_arm_timestep_option_rejects_bad_values(panda, timestep) -> None:
    with pytest.raises(InvalidParameterError, match="timestep"):
        MujocoArm.panda(panda, timestep=timestep)


def test_arm_timestep_option_sets_the_physics_step(panda, analytic_cylinder) -> None:
    arm = MujocoArm.panda(panda, timestep=0.002)
    assert arm.timestep == 0.002 and arm.model.opt.timestep == 0.002
    controller = SharedController(panda, analytic_cylinder, config=ControllerConfig(dt=0.002))
    loop = ClosedLoop(arm, controller, control_rate=500.0)
    rollout = loop.run(scripted.AlongDirectrixUser(), 0.2, q0=_start(panda, analytic_cylinder))
    assert loop.substeps == 1 and rollout.n_ticks == 100
    assert arm.time == pytest.approx(0.2) and arm.warnings() == {}


class _KeepingUser:
    """Random commands that ignore the observation; keeps every observation (reading it now or not)."""

    def __init__(self, read_now: bool) -> None:
        self.rng = np.random.default_rng(5)
        self.read_now = read_now
        self.kept: list = []
        self.read: list[tuple] = []

    def __call__(self, t, observation):
        self.kept.append(observation)
        if self.read_now:
            self.read.append(_fields(observation))
        return self.rng.uniform(-1.0, 1.0, 3)


def _fields(observation) -> tuple:
    return (
        observation.phase,
        observation.level,
        observation.margin,
        np.array(observation.center),
        np.array(observation.tangent),
        np.array(observation.basis),
    )


@pytest.mark.parametrize("read_now", [False, True])
def test_kept_observations_hold_their_tick(arm, panda, analytic_cylinder, read_now) -> None:
    """An observation a user keeps shows its own tick's state and the previous step's section, however late
    it is read (the loop builds the section query lazily)."""
    loop = _loop(arm, panda, analytic_cylinder)
    controller = loop.controller
    sections: list[tuple] = []

    def recording_step(*args):  # the section each step leaves (what the next tick's observation shows)
        result = SharedController.step(controller, *args)
        sections.append(_fields(controller.last_query))
        return result

    controller.step = recording_step
    q0 = _start(panda, analytic_cylinder)
    user = _KeepingUser(read_now)
    rollout = loop.run(user, 0.3, q0=q0)
    start = analytic_cylinder.locate(rollout.ee_position[0], None)
    expected = [_fields(start), *sections[:-1]]
    statuses = [None, *rollout.statuses()[:-1]]
    assert len(user.kept) == len(expected) == rollout.n_ticks
    for k, observation in enumerate(user.kept):
        assert isinstance(observation, Observation)
        assert observation.time == rollout.time[k] and observation.status is statuses[k]
        assert np.array_equal(observation.q, rollout.q[k])
        assert np.array_equal(observation.ee_position, rollout.ee_position[k])
        for got, want in zip(_fields(observation), expected[k], strict=True):
            assert np.array_equal(got, want), k
        if read_now:
            for got, want in zip(user.read[k], expected[k], strict=True):
                assert np.array_equal(got, want), k
    assert len({float(o.phase) for o in user.kept}) > 10  # the sections did change over the run
    copy = dataclasses.replace(user.kept[7], time=-1.0)
    assert copy.time == -1.0 and copy.q is user.kept[7].q
    for got, want in zip(_fields(copy), expected[7], strict=True):
        assert np.array_equal(got, want)
