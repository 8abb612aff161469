"""The study's simulated keyboard user: keys 0 or +-1 through the live program's key handling, a terminal's
repeats, one or two keys, reading pauses; and the path mapping that turns "forward" into progress."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_study_users import GRASP, lifted, simulate

from sctqp.control.input_mapping import LinearVelocityMapping
from sctqp.control.status import InputStatus
from sctqp.errors import InvalidParameterError
from sctqp.study.interfaces import KeyboardInterface
from sctqp.study.users import make_user
from sctqp.trials.keys import KeyHold
from sctqp.trials.view import PersonView, UserOutput


def _view(t: float, state: str | None = None) -> PersonView:
    return PersonView(t, np.zeros(3), 0.08, {}, state=state)


def _drive(keyboard: KeyboardInterface, wanted, times, states=None) -> np.ndarray:
    """The device's axes (n, 3) for a wanted direction (3,) or a callable t -> (3,), at ``times`` (s)."""
    rows = []
    for k, t in enumerate(times):
        command = wanted(t) if callable(wanted) else wanted
        state = None if states is None else states[k]
        rows.append(keyboard(_view(float(t), state), UserOutput(np.asarray(command, float))).axes)
    return np.array(rows)


def _keyboard(seed: int = 0, **kwargs) -> KeyboardInterface:
    return KeyboardInterface(np.random.default_rng(seed), **kwargs)


TIMES = np.arange(0.0, 3.0, 0.01)


def test_axes_are_zero_or_one_and_the_largest_wanted_axis_is_pressed_first() -> None:
    keyboard = _keyboard()
    axes = _drive(keyboard, [0.3, -0.9, 0.05], TIMES)
    assert set(np.unique(axes)) <= {-1.0, 0.0, 1.0}
    assert axes[0].tolist() == [0.0, -1.0, 0.0]  # "d": -y, the largest
    assert not axes[:, 2].any()  # 0.05 is below the press threshold


def test_the_keyboard_is_drawn_per_person() -> None:
    keyboards = [_keyboard(seed) for seed in range(40)]
    assert all(0.25 <= k.repeat_delay <= 0.66 and 1 / 33 <= k.repeat_period <= 1 / 25 for k in keyboards)
    assert {k.max_keys for k in keyboards} == {1, 2}


def test_the_key_stops_after_the_release_at_the_live_programs_timeout() -> None:
    keyboard = _keyboard(next(s for s in range(40) if _keyboard(s).repeat_delay < 0.5))
    times = np.arange(0.0, 4.0, 0.01)
    axes = _drive(keyboard, lambda t: [1.0, 0.0, 0.0] if t < 2.0 else [0.0, 0.0, 0.0], times)
    assert axes[(times > 1.0) & (times < 2.0), 0].min() == 1.0  # held on its repeats
    released = times[(times >= 2.0) & (axes[:, 0] == 0.0)][0]  # the program sees the repeats stop
    assert 2.0 < released <= 2.0 + KeyHold().repeat_timeout + 0.011
    assert not axes[times > 2.2].any()


def test_a_tap_is_a_short_step_and_a_hold_continues_after_the_repeat_delay() -> None:
    keyboard = _keyboard(next(s for s in range(40) if _keyboard(s).repeat_delay > 0.3))
    axes = _drive(keyboard, lambda t: [1.0, 0.0, 0.0] if t < 0.05 else [0.0, 0.0, 0.0], TIMES)
    assert axes[:, 0].sum() * 0.01 == pytest.approx(KeyHold().step_time, abs=0.011)  # a tap: one step
    seed = next(s for s in range(40) if 0.3 < _keyboard(s).repeat_delay < 0.5)
    axes = _drive(_keyboard(seed), [1.0, 0.0, 0.0], TIMES)
    delay = _keyboard(seed).repeat_delay
    moving = axes[:, 0] == 1.0
    assert moving[TIMES < 0.09].all() and not moving[(TIMES > 0.11) & (TIMES < delay - 0.01)].any()
    assert moving[TIMES > delay + 0.6].all()


def test_only_the_last_key_repeats_so_a_second_key_ends_the_first() -> None:
    seeds = [s for s in range(40) if _keyboard(s).max_keys == 2 and _keyboard(s).repeat_delay < 0.5]
    keyboard = _keyboard(seeds[0])
    axes = _drive(keyboard, [0.8, 0.0, -0.7], np.arange(0.0, 6.0, 0.01))
    both = (axes[:, 0] != 0.0) & (axes[:, 2] != 0.0)
    only_one = (axes[:, 0] != 0.0) ^ (axes[:, 2] != 0.0)
    assert both.any() and only_one.any()  # two keys for a moment, then the terminal repeats one of them
    one_key = next(s for s in range(40) if _keyboard(s).max_keys == 1)
    axes = _drive(_keyboard(one_key), [0.8, 0.0, -0.7], np.arange(0.0, 6.0, 0.01))
    assert not ((axes[:, 0] != 0.0) & (axes[:, 2] != 0.0)).any()


def test_a_held_key_is_kept_until_another_axis_is_wanted_twice_as_much() -> None:
    keyboard = _keyboard(next(s for s in range(40) if _keyboard(s).max_keys == 1))
    # x and z wanted about equally, the larger alternating: no dithering between w and f
    pressed = set()
    for t in TIMES:
        wanted = [0.7, 0.0, -0.69] if int(t * 50) % 2 else [0.69, 0.0, -0.7]
        keyboard(_view(float(t)), UserOutput(np.array(wanted)))
        pressed |= set(keyboard._held)
    assert len(pressed) == 1


def test_a_new_screen_is_read_with_no_key_held() -> None:
    keyboard = _keyboard(2, reading_pause=(1.0, 1.0))
    states = ["approach" if t < 1.0 else "descend" for t in TIMES]
    axes = _drive(keyboard, [0.0, 0.0, -1.0], TIMES, states)
    assert axes[TIMES < 0.9, 2].min() == -1.0
    assert not axes[(TIMES > 1.0 + KeyHold().initial_timeout) & (TIMES < 1.95), 2].any()  # reading
    assert axes[TIMES > 2.2, 2].min() == -1.0


def test_keyboard_users_pick_the_bottle_and_are_reproducible() -> None:
    run = simulate(make_user("none", "keyboard", np.random.default_rng(4)), duration=60.0)
    assert lifted(run)
    assert set(np.unique(run.commands[np.isfinite(run.commands)])) <= {-1.0, 0.0, 1.0}
    runs = [
        simulate(make_user("severe", "keyboard", np.random.default_rng(seed)), duration=10.0)
        for seed in (7, 7, 8)
    ]
    np.testing.assert_array_equal(runs[0].commands, runs[1].commands)
    assert not np.array_equal(np.nan_to_num(runs[0].commands), np.nan_to_num(runs[2].commands))
    assert np.abs(run.hands[-1, :2] - GRASP[:2]).max() < 0.05


def test_impairments_reach_the_keys_as_wrong_or_missing_presses() -> None:
    times = np.arange(0.0, 30.0, 0.01)
    ideal = make_user("none", "keyboard", np.random.default_rng(5))
    impaired = make_user("severe", "keyboard", np.random.default_rng(5))
    views = [PersonView(float(t), np.array([0.3, 0.2, 0.35]), 0.08, {"bottle": np.zeros(3)}) for t in times]
    a = np.array([np.nan_to_num(ideal(v).command) for v in views])
    b = np.array([np.nan_to_num(impaired(v).command) for v in views])
    assert set(np.unique(b)) <= {-1.0, 0.0, 1.0}
    assert (a != b).any(axis=1).mean() > 0.05


def test_keyboard_interface_refuses_bad_parameters() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidParameterError, match="press_at"):
        KeyboardInterface(rng, press_at=0.1, release_at=0.2)
    with pytest.raises(InvalidParameterError, match="key_gap"):
        KeyboardInterface(rng, key_gap=(0.3, 0.1))
    with pytest.raises(InvalidParameterError, match="repeat_rate"):
        KeyboardInterface(rng, repeat_rate=(0.0, 10.0))


# -- the path mapping ----------------------------------------------------------------------------


def _path_twist(mapping, command, tangent):
    linear, angular = np.zeros(3), np.zeros(3)
    status = mapping.desired_twist(
        np.asarray(command, float), 0.0, 0.0, np.eye(3), tangent, None, linear, angular
    )
    return status, linear


TANGENT = np.array([0.8, 0.0, -0.6])  # forward and down


def test_a_push_near_the_path_moves_along_it_at_the_push_speed() -> None:
    mapping = LinearVelocityMapping("path", max_speed=0.15, deadzone=0.0)
    status, linear = _path_twist(mapping, [1.0, 0.0, 0.0], TANGENT)  # 37 degrees from the tangent
    assert status is InputStatus.OK
    np.testing.assert_allclose(linear, 0.15 * TANGENT, atol=1e-15)
    _, back = _path_twist(mapping, [-1.0, 0.0, 0.0], TANGENT)  # backwards along the path
    np.testing.assert_allclose(back, -0.15 * TANGENT, atol=1e-15)
    _, slow = _path_twist(mapping, [0.5, 0.0, 0.0], TANGENT)
    np.testing.assert_allclose(slow, 0.075 * TANGENT, atol=1e-15)


def test_a_push_across_the_path_is_the_world_push_and_the_blend_is_continuous() -> None:
    mapping = LinearVelocityMapping("path", max_speed=0.1, deadzone=0.0)
    _, across = _path_twist(mapping, [0.0, 1.0, 0.0], TANGENT)  # 90 degrees: untouched
    np.testing.assert_allclose(across, [0.0, 0.1, 0.0], atol=1e-15)
    previous = None
    for angle in np.linspace(0.0, math.pi / 2, 181):  # a push turning from the tangent to across it
        push = math.cos(angle) * TANGENT + math.sin(angle) * np.array([0.0, 1.0, 0.0])
        _, linear = _path_twist(mapping, push, TANGENT)
        if angle <= math.radians(45.0):
            np.testing.assert_allclose(linear, 0.1 * TANGENT, atol=1e-12)
        if angle >= math.radians(75.0):
            np.testing.assert_allclose(linear, 0.1 * push, atol=1e-12)
        if previous is not None:
            assert np.linalg.norm(linear - previous) < 0.01  # no jump
        previous = linear


def test_without_a_tangent_the_path_mapping_is_the_world_one() -> None:
    mapping = LinearVelocityMapping("path", max_speed=0.1, deadzone=0.0)
    status, linear = _path_twist(mapping, [1.0, 0.0, 0.0], None)
    assert status is InputStatus.OK
    np.testing.assert_allclose(linear, [0.1, 0.0, 0.0])


@pytest.mark.parametrize(
    "kwargs", [{"path_angle": -1.0}, {"path_blend": 0.0}, {"path_angle": 70.0, "path_blend": 30.0}]
)
def test_the_path_mapping_refuses_bad_cones(kwargs) -> None:
    with pytest.raises(InvalidParameterError, match="path_angle"):
        LinearVelocityMapping("path", **kwargs)
