"""Hypothesis fuzz of SharedController.step: arbitrary readings, commands, timestamps and cylinder swaps.

Properties of every tick: step never raises; the velocity is a finite (nv,) float array within the joint
speed limits; it is exactly zero when the tick refused the state or the QP (INVALID_STATE, QP_FAILED); an
invalid command asks for no linear velocity. After any such sequence, a valid reading inside the joint limits
with a valid command gives an accepted QP at once (issue 11, items 1 and 7).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sctqp.control import ControlStatus, SharedController
from sctqp.cylinder import GeneralizedCylinder
from sctqp.cylinder.examples import analytic_approach_cylinder
from sctqp.demos import load_example_demonstrations
from sctqp.robot import RobotModel
from sctqp.skills import Skill

NV = 7
MOVING = (
    ControlStatus.OK,
    ControlStatus.SLACK_ACTIVE,
    ControlStatus.RECOVERING,
    ControlStatus.STALE_INPUT,
    ControlStatus.CLOCK_FAULT,
)
REFUSED = (ControlStatus.INVALID_STATE, ControlStatus.QP_FAILED)


@pytest.fixture(scope="module")
def skill() -> Skill:
    return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))


@pytest.fixture(scope="module")
def cylinders(skill: Skill) -> list[GeneralizedCylinder]:
    moved = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))
    moved.begin_correction(0.5)
    for _ in range(30):
        moved.correct([0.0, 1.0, -0.5], 0.01)
    return [skill.cylinder, analytic_approach_cylinder(), moved.cylinder]


@pytest.fixture(scope="module")
def controller(panda: RobotModel, skill: Skill) -> SharedController:
    return SharedController(panda, skill.cylinder)


# ------------------------------------------------------------------------------------------- strategies
unit = st.floats(0.0, 1.0)
special = st.sampled_from([np.nan, np.inf, -np.inf, 1e30, -1e30, 1e308, 5e-324, 100.0, -4.6, 4.6])


@st.composite
def readings(draw: Any, panda: RobotModel) -> Any:
    """Joint readings: inside, near or beyond the limits, absurd, wrong shape, dtype, layout or type."""
    low, high = panda.q_min, panda.q_max
    fractions = np.array(draw(st.lists(st.floats(-0.5, 1.5), min_size=NV, max_size=NV)))
    q = low + fractions * (high - low)
    kind = draw(st.integers(0, 11))
    if kind == 0:
        return np.clip(q, low, high)
    if kind == 1:
        q[draw(st.integers(0, NV - 1))] = draw(special)
        return q
    if kind == 2:
        return q.astype(draw(st.sampled_from([np.float32, np.int64, np.complex128, np.float16])))
    if kind == 3:
        return np.repeat(q, 2)[::2]  # non-contiguous
    if kind == 4:
        q.flags.writeable = False
        return q
    if kind == 5:
        size = draw(st.integers(0, 10).filter(lambda n: n != NV))
        return np.zeros(size)
    if kind == 6:
        return q.reshape(1, NV)
    if kind == 7:
        return q.tolist()
    if kind == 8:
        return draw(st.sampled_from([None, "home", {"q": 1}, [1.0] * 6, [None] * NV, ["0"] * NV]))
    if kind == 9:
        return q.astype(object)
    if kind == 10:
        return np.asfortranarray(np.stack([q, q]))[0]
    return q


commands = st.one_of(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=3, max_size=3).map(np.array),
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(np.array),
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(tuple),
    st.sampled_from(
        [
            ["1", "0", "0"],
            [True, False, True],
            np.array([True, False, False]),
            (1 + 2j, 0.0, 0.0),
            np.array([1.0, 0.0, 0.0], dtype=object),
            "abc",
            {"x": 1},
            None,
            np.zeros(4),
            np.zeros((3, 1)),
            [10**400, 0, 0],
            np.array([1, 0, -1], dtype=np.int8),
            b"\x00\x01\x02",
        ]
    ),
)

clock_events = st.sampled_from(
    ["tick", "tick", "tick", "skew_ahead", "skew_behind", "now_back", "now_nan", "time_nan", "inf", "huge",
     "string", "none", "int"]
)  # fmt: skip


def _times(event: str, t: float) -> tuple[Any, Any]:
    """(command_time, now) for a clock event at arm time t."""
    return {
        "tick": (t, t),
        "skew_ahead": (t + 5.0, t),
        "skew_behind": (t - 5.0, t),
        "now_back": (t - 1.0, t - 1.0),
        "now_nan": (t, float("nan")),
        "time_nan": (float("nan"), t),
        "inf": (t, float("inf")),
        "huge": (1e300, -1e300),
        "string": ("abc", str(t)),
        "none": (None, t),
        "int": (int(t), int(t)),
    }[event]


operations = st.tuples(
    st.integers(0, 5),  # 0: swap the cylinder first
    st.integers(0, 2),  # which cylinder
    st.booleans(),  # with a section velocity
    commands,
    clock_events,
)


def _check_tick(controller: SharedController, panda: RobotModel, result: Any) -> None:
    velocity = result.velocity
    assert type(velocity) is np.ndarray and velocity.dtype == np.float64 and velocity.shape == (NV,)
    assert np.all(np.isfinite(velocity))
    assert np.all(np.abs(velocity) <= panda.v_max)
    assert isinstance(result.status, ControlStatus)
    if result.status in REFUSED:
        assert not np.any(velocity), result.status
    elif result.status is ControlStatus.INVALID_INPUT:
        assert not np.any(result.diagnostics.desired_linear_velocity)
    else:
        assert result.status in MOVING


@settings(
    max_examples=120,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@pytest.mark.slow
@given(data=st.data())
def test_step_never_raises_and_recovers_at_once(controller, cylinders, panda, data) -> None:
    controller.reset()
    controller.set_cylinder(cylinders[0])
    t = 0.0
    for _ in range(data.draw(st.integers(1, 8), label="ticks")):
        swap, which, moving, command, clock = data.draw(operations, label="operation")
        if swap == 0:
            controller.set_cylinder(cylinders[which], np.array([0.0, 0.01, 0.0]) if moving else None)
        q = data.draw(readings(panda), label="q")
        t += 0.001
        command_time, now = _times(clock, t)
        result = controller.step(q, command, command_time, now)  # must not raise
        _check_tick(controller, panda, result)
    # a valid reading inside the limits, a valid command on a sane clock: an accepted QP within one tick
    fractions = np.array(data.draw(st.lists(unit, min_size=NV, max_size=NV), label="valid q"))
    q_valid = panda.q_min + fractions * (panda.q_max - panda.q_min)
    t += 0.001
    result = controller.step(q_valid, np.array([0.5, -0.2, 0.1]), t, t)
    _check_tick(controller, panda, result)
    assert result.status not in REFUSED, (result.status, result.diagnostics.message)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    fractions=st.lists(st.lists(unit, min_size=NV, max_size=NV), min_size=5, max_size=40),
    swaps=st.lists(st.integers(0, 2), min_size=5, max_size=40),
)
def test_readings_inside_the_limits_never_give_qp_failed(controller, cylinders, panda, fractions, swaps):
    """Any stream of readings inside the limits (jumps anywhere in the range) and cylinder swaps."""
    controller.reset()
    for k, (fraction, which) in enumerate(zip(fractions, swaps, strict=False)):
        controller.set_cylinder(cylinders[which])
        q = panda.q_min + np.array(fraction) * (panda.q_max - panda.q_min)
        t = 0.001 * (k + 1)
        result = controller.step(q, np.array([1.0, 1.0, -1.0]), t, t)
        _check_tick(controller, panda, result)
        assert result.status in (ControlStatus.OK, ControlStatus.SLACK_ACTIVE, ControlStatus.RECOVERING), (
            result.status,
            result.diagnostics.message,
        )
