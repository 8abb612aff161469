"""Simulated users of the study, driven by a point-mass hand (no MuJoCo): p += speed * u * dt."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np
import pytest

from sctqp.errors import InvalidParameterError
from sctqp.study.impairments import (
    SEVERITIES,
    SEVERITY_TABLE,
    Fatigue,
    IntermittentRelease,
    LowPassNoise,
    PerceptionBias,
    ReactionDelay,
    Tremor,
    WrongAxisBursts,
)
from sctqp.study.interfaces import ThreeAxisJoystick, TwoAxisJoystick
from sctqp.study.users import ObstacleAwarePickIntent, PickIntent, SampledUser, SimulatedUser, make_user
from sctqp.trials.view import PersonView, UserOutput

BOTTLE = np.array([0.6, 0.0, 0.0])
BOTTLE_SIZE = np.array([0.07, 0.07, 0.2])
GRASP = BOTTLE + np.array([0.0, 0.0, 0.17])  # 3 cm below the bottle's top
START = np.array([0.3, 0.2, 0.35])
OPEN, ON_BOTTLE = 0.08, 0.07
SPEED = 0.15  # m/s at full deflection
DT = 0.01


@dataclass
class Run:
    times: np.ndarray
    hands: np.ndarray  # (n, 3) hand before the tick's command
    commands: np.ndarray  # (n, 3) device axes (NaN for None)
    buttons: list[frozenset[str]]
    openings: np.ndarray
    states: list[str | None] = field(default_factory=list)
    correcting: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def press_ticks(self, name: str) -> list[int]:
        return [k for k, pressed in enumerate(self.buttons) if name in pressed]

    @property
    def holds_bottle(self) -> bool:
        return abs(self.openings[-1] - ON_BOTTLE) < 1e-3


def simulate(
    user,
    *,
    duration=40.0,
    two_axis=False,
    template=False,
    objects=None,
    sizes=None,
    start=START,
    display=None,
    dt=DT,
):
    """A point-mass hand and a gripper; ``template``: a display stepping approach -> descend -> grasp -> lift
    with an automatic gripper (the user is never told where the tube is); ``display``: a fixed state shown
    instead. "correct" presses toggle the correction flag shown in the view."""
    objects = objects if objects is not None else {"bottle": BOTTLE}
    sizes = sizes if sizes is not None else {"bottle": BOTTLE_SIZE}
    hand, mode, opening, target_opening = np.array(start, float), "xy", OPEN, OPEN
    closing, state, grasp_closed_at = False, ("approach" if template else display), None
    correcting = False
    n = round(duration / dt)
    log = Run(np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), [], np.zeros(n))
    log.correcting = np.zeros(n, dtype=bool)
    for k in range(n):
        t = k * dt
        view = PersonView(
            t, hand.copy(), opening, objects, sizes, state, mode if two_axis else "xyz", correcting=correcting
        )
        out = user(view)
        axes = np.full(3, np.nan) if out.command is None else np.asarray(out.command, float)
        log.times[k], log.hands[k], log.commands[k], log.openings[k] = t, hand, axes, opening
        log.buttons.append(out.buttons)
        log.states.append(state)
        log.correcting[k] = correcting
        u = np.nan_to_num(axes)
        velocity = (
            (np.array([u[0], u[1], 0.0]) if mode == "xy" else np.array([0.0, 0.0, u[1]])) if two_axis else u
        )
        hand = hand + SPEED * velocity * dt
        if "mode" in out.buttons:
            mode = "z" if mode == "xy" else "xy"
        if "gripper" in out.buttons:
            closing = not closing
        if "correct" in out.buttons:
            correcting = not correcting
        if template:
            above = GRASP + np.array([0.0, 0.0, 0.10])
            if state == "approach" and np.linalg.norm(hand - above) < 0.02:
                state = "descend"
            elif state == "descend" and np.linalg.norm(hand - GRASP) < 0.01:
                state, closing = "grasp", True
            elif state == "grasp" and opening <= ON_BOTTLE + 1e-4:
                grasp_closed_at = grasp_closed_at if grasp_closed_at is not None else t
                if t - grasp_closed_at > 0.5:
                    state = "lift"
        if closing and target_opening == OPEN:
            target_opening = ON_BOTTLE if np.linalg.norm(hand - GRASP) < 0.015 else 0.0
        elif not closing:
            target_opening = OPEN
        opening += float(np.clip(target_opening - opening, -0.1 * dt, 0.1 * dt))
    return log


def lifted(run: Run) -> bool:
    """The gripper holds the bottle and the hand ended at least 10 cm above the grasp."""
    return run.holds_bottle and run.hands[-1, 2] >= GRASP[2] + 0.10


# -- the unimpaired intent -------------------------------------------------------------------------


def test_unimpaired_three_axis_user_reaches_the_grasp_presses_once_there_and_lifts():
    user = make_user("none", "3-axis", np.random.default_rng(0))
    run = simulate(user)
    presses = run.press_ticks("gripper")
    assert len(presses) == 1
    assert np.linalg.norm(run.hands[presses[0]] - GRASP) < 0.005  # it kept steering while it settled
    assert lifted(run)
    assert run.hands[-1, 2] == pytest.approx(GRASP[2] + 0.15, abs=0.01)
    assert run.press_ticks("mode") == [] and user.mode_switches == 0


def test_the_intent_alone_is_a_user_and_sees_only_the_view():
    read: set[str] = set()

    @dataclass(frozen=True)
    class WatchedView(PersonView):
        def __getattribute__(self, name):
            if not name.startswith("__"):
                read.add(name)
            return super().__getattribute__(name)

    fields = {f.name for f in dataclasses.fields(PersonView)}
    user = make_user("severe", "2-axis", np.random.default_rng(3))
    intent = PickIntent()
    for k in range(200):
        view = WatchedView(k * DT, START, OPEN, {"bottle": BOTTLE}, {"bottle": BOTTLE_SIZE}, "approach", "xy")
        for model in (user, intent):
            out = model(view)
            assert isinstance(out, UserOutput)
            assert out.buttons <= {"gripper", "mode", "back", "correct"}
    assert read and read <= fields
    # A bare view (no sizes, no display, no 2-axis mode) is enough.
    run = simulate(PickIntent(), sizes={})
    assert lifted(run)


def test_the_user_follows_the_display_and_does_not_press_when_the_system_grips():
    user = make_user("none", "3-axis", np.random.default_rng(1))
    run = simulate(user, template=True)
    assert run.press_ticks("gripper") == []
    assert {"descend", "grasp", "lift"} <= set(run.states)
    assert lifted(run)
    # While the display shows "grasp" the user waits (no motion commanded).
    gripping = [k for k, state in enumerate(run.states) if state == "grasp"]
    assert np.abs(run.commands[gripping]).max() == 0.0


def test_a_person_told_the_gripper_is_automatic_waits_for_it_then_presses_if_it_does_not_close():
    def run(told: bool) -> Run:
        user = make_user("none", "3-axis", np.random.default_rng(1), automatic_gripper=told)
        return simulate(user, display="descend")  # a display that never shows "grasp"

    told, untold = run(True), run(False)
    first_told, first_untold = told.press_ticks("gripper")[0], untold.press_ticks("gripper")[0]
    assert (first_told - first_untold) * DT == pytest.approx(3.0, abs=2 * DT)  # the patience
    np.testing.assert_array_equal(told.hands[first_told], untold.hands[first_untold])
    assert lifted(told) and lifted(untold)


def test_a_gripper_that_does_not_close_gets_a_bounded_number_of_presses_then_the_user_lifts():
    user = PickIntent(max_presses=3, grip_wait=1.0)
    for k in range(3000):  # the opening never changes: every press is ignored
        user(PersonView(k * DT, GRASP, OPEN, {"bottle": BOTTLE}, {"bottle": BOTTLE_SIZE}))
    assert user.presses == 3
    assert user.phase in ("lift", "done")


def test_a_non_finite_view_gives_no_sample_and_does_not_raise():
    user = make_user("moderate", "2-axis", np.random.default_rng(0))
    out = user(PersonView(0.0, np.array([np.nan, 0.0, 0.0]), OPEN, {"bottle": BOTTLE}))
    assert out.command is None or np.all(out.command == 0.0)
    intent = PickIntent()
    assert intent(PersonView(float("nan"), START, OPEN, {"bottle": BOTTLE})).command is None
    garbage = [
        PersonView(None, START, OPEN, {"bottle": BOTTLE}),  # type: ignore[arg-type]
        PersonView(0.1, "here", None, {"bottle": BOTTLE}),  # type: ignore[arg-type]
        PersonView(0.2, START, OPEN, {"bottle": "there"}, {"bottle": [1.0]}),  # type: ignore[dict-item]
        PersonView(0.3, START, OPEN, {"bottle": [np.nan, 0.0, 0.0]}, joystick_mode="q", state=["lift"]),
        PersonView(0.4, START, OPEN, {"bottle": BOTTLE, "box": "x"}, {"box": None}),  # type: ignore[dict-item]
    ]
    for model in (user, intent, make_user("severe", "3-axis", np.random.default_rng(1), "pick_obstacle")):
        for view in garbage:
            out = model(view)  # never raises inside a tick
            assert out.command is None or np.all(np.isfinite(out.command))


# -- reproducibility and severity ------------------------------------------------------------------


@pytest.mark.parametrize("interface", ["3-axis", "2-axis"])
def test_same_seed_same_outputs_and_another_seed_differs(interface):
    runs = [
        simulate(make_user("severe", interface, np.random.default_rng(seed)), duration=15.0)
        for seed in (7, 7, 8)
    ]
    np.testing.assert_array_equal(runs[0].commands, runs[1].commands)
    assert runs[0].buttons == runs[1].buttons
    assert not np.array_equal(np.nan_to_num(runs[0].commands), np.nan_to_num(runs[2].commands))


def _replayed_deviation(severity: str, seed: int, views: list[PersonView]) -> float:
    """Mean |u_impaired - u_unimpaired| (device axes) over the same sequence of views."""
    impaired = make_user(severity, "3-axis", np.random.default_rng(seed))
    ideal = make_user("none", "3-axis", np.random.default_rng(seed))
    gaps = [
        np.linalg.norm(np.nan_to_num(impaired(v).command) - np.nan_to_num(ideal(v).command)) for v in views
    ]
    return float(np.mean(gaps))


@pytest.mark.slow
def test_severity_levels_are_ordered():
    reference = simulate(make_user("none", "3-axis", np.random.default_rng(0)), duration=20.0)
    views = [
        PersonView(t, hand, OPEN, {"bottle": BOTTLE}, {"bottle": BOTTLE_SIZE})
        for t, hand in zip(reference.times, reference.hands, strict=True)
    ]
    for seed in range(3):  # on the same seed, each level deviates more from the unimpaired user
        deviations = [_replayed_deviation(severity, seed, views) for severity in SEVERITIES]
        assert deviations[0] == 0.0
        assert all(a < b for a, b in pairwise(deviations)), deviations
    # Closed loop: the hand's path is longer and the effort larger, on average over seeds, at each level.
    path, effort = [], []
    for severity in SEVERITIES:
        runs = [
            simulate(make_user(severity, "3-axis", np.random.default_rng(s)), duration=30.0) for s in range(4)
        ]
        path.append(np.mean([np.linalg.norm(np.diff(r.hands, axis=0), axis=1).sum() for r in runs]))
        effort.append(np.mean([np.abs(np.nan_to_num(r.commands)).sum() * DT for r in runs]))
    assert all(a < b for a, b in pairwise(path)), path
    assert all(a < b for a, b in pairwise(effort)), effort


def test_severity_table_grows_with_severity_and_respects_the_issue_ranges():
    levels = [SEVERITY_TABLE[name] for name in SEVERITIES]
    for name in ("perception_sigma_xy", "noise_sigma", "tremor_amplitude", "delay_s", "burst_rate_hz"):
        values = [getattr(level, name) for level in levels]
        assert values[0] == 0.0 and all(a < b for a, b in pairwise(values)), name
    assert all(level.delay_s <= 0.3 for level in levels)
    assert all(4.0 <= level.tremor_frequency_hz[0] <= level.tremor_frequency_hz[1] <= 8.0 for level in levels)


# -- impairments -----------------------------------------------------------------------------------


def _spectrum_peak(signal: np.ndarray, rate: float, above_hz: float = 0.0) -> float:
    power = np.abs(np.fft.rfft(signal - signal.mean())) ** 2
    frequencies = np.fft.rfftfreq(len(signal), 1.0 / rate)
    power[frequencies < above_hz] = 0.0
    return float(frequencies[np.argmax(power)])


@pytest.mark.parametrize("seed", range(4))
def test_tremor_spectrum_peaks_between_4_and_8_hz(seed):
    tremor = Tremor(np.random.default_rng(seed), amplitude=0.3)
    rate = 1000.0
    times = np.arange(0.0, 8.0, 1.0 / rate)
    signal = np.array([tremor(t, 1.0 / rate, np.zeros(3)) for t in times])
    axis = int(np.argmax(tremor.weights))
    assert 4.0 <= _spectrum_peak(signal[:, axis], rate) <= 8.0
    assert _spectrum_peak(signal[:, axis], rate) == pytest.approx(tremor.frequency_hz, abs=1.0 / 8.0)
    # A severe user at rest (nothing to pick): above the 1 Hz low-pass noise the command peaks at the tremor.
    user = make_user("severe", "3-axis", np.random.default_rng(seed))
    commands = np.array([user(PersonView(t, START, OPEN, {})).command for t in np.arange(0.0, 8.0, 0.005)])
    peak = _spectrum_peak(commands[:, int(np.argmax(user.motor[1].weights))], 200.0, above_hz=2.5)
    assert 4.0 <= peak <= 8.0
    assert peak == pytest.approx(user.motor[1].frequency_hz, abs=0.25)


@pytest.mark.parametrize("delay", [0.1, 0.25])
def test_reaction_delay_shifts_the_response_by_the_configured_amount(delay):
    def views():  # the bottle appears at t = 1 s; the hand moves on a fixed path
        for k in range(300):
            t = k * DT
            objects = {"bottle": BOTTLE} if t >= 1.0 else {}
            yield PersonView(
                t, START + np.array([0.001 * k, 0.0, 0.0]), OPEN, objects, {"bottle": BOTTLE_SIZE}
            )

    prompt = SimulatedUser(PickIntent())
    delayed = SimulatedUser(PickIntent(), delay=ReactionDelay(delay))
    direct = np.array([prompt(v).command for v in views()])
    late = np.array([delayed(v).command for v in views()])
    shift = round(delay / DT)
    np.testing.assert_array_equal(late[shift:], direct[:-shift])
    assert np.all(late[:shift] == 0.0)
    first_motion = int(np.argmax(np.abs(late).sum(axis=1) > 0))
    assert first_motion * DT == pytest.approx(1.0 + delay, abs=1e-9)
    # The composed user of the table is its undelayed self shifted by the table's delay (buttons too).
    for severity in ("mild", "severe"):
        table_user = make_user(severity, "3-axis", np.random.default_rng(5))
        undelayed = make_user(severity, "3-axis", np.random.default_rng(5))
        undelayed.delay = None
        a = simulate(undelayed, duration=20.0)
        b_outputs = [
            table_user(PersonView(t, h, o, {"bottle": BOTTLE}, {"bottle": BOTTLE_SIZE}))
            for t, h, o in zip(a.times, a.hands, a.openings, strict=True)
        ]
        n = round(SEVERITY_TABLE[severity].delay_s / DT)
        np.testing.assert_allclose(np.array([o.command for o in b_outputs])[n:], a.commands[:-n], atol=1e-12)
        assert [o.buttons for o in b_outputs][n:] == a.buttons[:-n]
        assert a.press_ticks("gripper")


def test_releases_rest_the_stick_and_bursts_send_it_the_wrong_way():
    release = IntermittentRelease(np.random.default_rng(0), rate_hz=0.5, duration_s=(0.3, 0.6))
    push = np.array([1.0, 0.0, 0.0])
    released = [np.all(release(k * DT, DT, push) == 0.0) for k in range(6000)]
    assert release.count > 10 and 0.1 < np.mean(released) < 0.4
    bursts = WrongAxisBursts(np.random.default_rng(0), rate_hz=0.5, n_axes=2)
    outputs = np.array([bursts(k * DT, DT, np.array([0.5, 0.25, 0.0])) for k in range(6000)])
    wrong = np.any(outputs != [0.5, 0.25, 0.0], axis=1)
    assert bursts.count > 10 and 0.05 < wrong.mean() < 0.4
    assert np.all(outputs[:, 2] == 0.0)  # a 2-axis device's third axis stays at rest
    assert np.allclose(np.sort(np.abs(outputs[wrong]), axis=1)[:, 1:], [0.25, 0.5])  # swapped or sign-flipped


def test_fatigue_grows_the_noise_over_time():
    fatigue = Fatigue(per_minute=0.4)
    assert fatigue.factor(0.0) == 1.0 and fatigue.factor(60.0) == pytest.approx(1.4)
    noise = LowPassNoise(np.random.default_rng(2), sigma=0.1, cutoff_hz=5.0)
    samples = np.array([noise(k * DT, DT, np.zeros(3), fatigue.factor(k * DT)) for k in range(12000)])
    early, late = samples[:3000].std(), samples[-3000:].std()
    assert early == pytest.approx(0.1 * 1.05, rel=0.15)
    assert late == pytest.approx(0.1 * 1.75, rel=0.15)


def test_perception_bias_is_fixed_per_trial_and_seeded():
    bias = PerceptionBias(np.random.default_rng(4), sigma_xy=0.02, sigma_z=0.01)
    seen = [bias(PersonView(k * DT, START, OPEN, {"bottle": BOTTLE})).objects["bottle"] for k in range(5)]
    assert all(np.array_equal(s, seen[0]) for s in seen)
    assert 0.0 < np.linalg.norm(seen[0] - BOTTLE) < 0.1
    again = PerceptionBias(np.random.default_rng(4), sigma_xy=0.02, sigma_z=0.01)
    np.testing.assert_array_equal(
        again(PersonView(0.0, START, OPEN, {"bottle": BOTTLE})).objects["bottle"], seen[0]
    )
    offset = np.array([0.01, 0.0, 0.0])
    fixed = PerceptionBias(np.random.default_rng(0), offsets={"bottle": offset})
    seen_fixed = fixed(PersonView(0.0, START, OPEN, {"bottle": BOTTLE})).objects["bottle"]
    np.testing.assert_allclose(seen_fixed, BOTTLE + offset)
    # A biased unimpaired intent presses at the grasp it believes in, 1 cm off the real one.
    user = SimulatedUser(PickIntent(), perception=fixed)
    run = simulate(user)
    press = run.press_ticks("gripper")[0]
    assert np.linalg.norm(run.hands[press] - (GRASP + offset)) < 0.01
    assert np.linalg.norm(run.hands[press] - GRASP) > 0.005


# -- interfaces ------------------------------------------------------------------------------------


def test_two_axis_user_switches_modes_pays_the_time_and_still_picks():
    user = make_user("none", "2-axis", np.random.default_rng(0))
    run = simulate(user, two_axis=True)
    switches = run.press_ticks("mode")
    assert len(switches) == user.mode_switches >= 2
    assert lifted(run)
    assert np.all(run.commands[:, 2] == 0.0)  # two axes only
    pauses = []
    for k in switches:
        still = k
        while still < len(run.commands) and np.all(run.commands[still] == 0.0):
            still += 1
        pauses.append((still - k) * DT)
    assert all(0.5 - DT <= p <= 1.0 + 2 * DT for p in pauses), pauses
    assert sum(pauses) == pytest.approx(user.interface.switching_time, abs=len(pauses) * 2 * DT)
    assert len(set(np.round(pauses, 2))) > 1  # the pause is drawn per switch
    # The same person is slower with two axes: every switch costs its pause.
    three = simulate(make_user("none", "3-axis", np.random.default_rng(0)))
    done_two = run.press_ticks("gripper")[0] * DT
    done_three = three.press_ticks("gripper")[0] * DT
    assert done_two > done_three + 0.5 * len([k for k in switches if k * DT < done_two])


def test_two_axis_mode_switch_has_hysteresis():
    device = TwoAxisJoystick(np.random.default_rng(0), switch_ratio=2.0)

    def press(t: float, wanted, mode: str) -> bool:
        out = device(PersonView(t, START, OPEN, {}, joystick_mode=mode), UserOutput(np.array(wanted, float)))
        return "mode" in out.buttons

    assert not press(0.0, [0.5, 0.0, 0.6], "xy")  # mixed: stay in xy
    assert not press(1.0, [0.5, 0.0, 0.6], "z")  # mixed: stay in z
    assert not press(2.0, [0.0, 0.0, 0.02], "xy")  # too small to bother
    assert press(3.0, [0.1, 0.0, 0.6], "xy")  # mostly vertical: switch
    out = device(PersonView(3.2, START, OPEN, {}, joystick_mode="xy"), UserOutput(np.array([0.1, 0.0, 0.6])))
    assert "mode" not in out.buttons and np.all(out.axes == 0.0) and not out.held  # paying the switch
    out = device(PersonView(5.0, START, OPEN, {}, joystick_mode="z"), UserOutput(np.array([0.1, 0.0, 0.6])))
    np.testing.assert_array_equal(out.axes, [0.0, 0.6, 0.0])  # z mode: the y axis means up/down
    assert device.mode_switches == 1
    three = ThreeAxisJoystick()
    np.testing.assert_array_equal(
        three(PersonView(0.0, START, OPEN, {}), UserOutput(np.array([2.0, -0.5, 0.1]))).axes, [1.0, -0.5, 0.1]
    )


# -- obstacles -------------------------------------------------------------------------------------


def test_obstacle_aware_user_routes_over_the_box_it_sees():
    box, box_size = np.array([0.45, 0.1, 0.0]), np.array([0.08, 0.08, 0.3])
    objects, sizes = {"bottle": BOTTLE, "box": box}, {"bottle": BOTTLE_SIZE, "box": box_size}
    start = np.array([0.3, 0.2, 0.2])

    def inside_box(hands: np.ndarray) -> np.ndarray:
        return np.all(np.abs(hands[:, :2] - box[:2]) <= box_size[:2] / 2 + 0.01, axis=1) & (
            hands[:, 2] <= box_size[2]
        )

    plain = simulate(PickIntent(), objects=objects, sizes=sizes, start=start)
    assert inside_box(plain.hands).any()  # the straight way goes through the box
    aware = simulate(ObstacleAwarePickIntent(), objects=objects, sizes=sizes, start=start)
    assert not inside_box(aware.hands).any()
    assert lifted(aware)
    assert aware.press_ticks("correct") == []  # no template shown: nothing to correct
    obstacle_user = make_user("none", "3-axis", np.random.default_rng(0), task_kind="pick_obstacle")
    run = simulate(obstacle_user, objects=objects, sizes=sizes, start=start, display="approach")
    assert not inside_box(run.hands).any() and lifted(run)
    # Under a template the person turns the correction mode on for the detour and off once past the box.
    presses = run.press_ticks("correct")
    assert len(presses) == 2
    on, off = presses
    assert run.hands[on, 2] < box_size[2]  # switched on where the straight way was blocked
    assert np.all(run.correcting[on + 1 : off + 1]) and not run.correcting[off + 1 :].any()
    plain_template = simulate(PickIntent(), objects=objects, sizes=sizes, start=start, display="approach")
    assert plain_template.press_ticks("correct") == []


# -- sampling -----------------------------------------------------------------------------------------


def test_sampled_user_runs_the_person_at_its_rate_and_holds_the_axes_between_samples():
    calls = []

    def counting_user(view: PersonView) -> UserOutput:
        calls.append(view.time)
        return UserOutput(np.array([view.time, 0.0, 0.0]), frozenset({"gripper"}))

    sampled = SampledUser(counting_user, rate_hz=100.0)
    outputs = [sampled(PersonView(k * 0.001, START, OPEN, {})) for k in range(1000)]
    assert len(calls) == 100
    np.testing.assert_allclose(np.diff(calls), 0.01, atol=1e-9)
    assert sum("gripper" in out.buttons for out in outputs) == 100  # a press is not repeated
    held = np.array([out.command[0] for out in outputs])
    np.testing.assert_allclose(held, np.repeat(calls, 10))
    # A sampled unimpaired user still picks at 1 kHz ticks.
    user = SampledUser(make_user("none", "2-axis", np.random.default_rng(0)), rate_hz=100.0)
    run = simulate(user, dt=0.001, two_axis=True)
    assert lifted(run) and user.mode_switches == len(run.press_ticks("mode")) >= 2


# -- bad input -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"severity": "extreme"}, "severity"),
        ({"interface": "mouse"}, "interface"),
        ({"task_kind": "pour"}, "task_kind"),
        ({"rng": 3}, "rng"),
    ],
)
def test_make_user_refuses_bad_arguments(kwargs, word):
    arguments = {"severity": "mild", "interface": "3-axis", "rng": np.random.default_rng(0), **kwargs}
    with pytest.raises(InvalidParameterError, match=word):
        make_user(**arguments)


def test_components_refuse_bad_parameters():
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidParameterError, match="switch_time"):
        TwoAxisJoystick(rng, switch_time=(1.0, 0.5))
    with pytest.raises(InvalidParameterError, match="switch_ratio"):
        TwoAxisJoystick(rng, switch_ratio=0.5)
    with pytest.raises(InvalidParameterError, match="delay_s"):
        ReactionDelay(-0.1)
    with pytest.raises(InvalidParameterError, match="frequency_hz"):
        Tremor(rng, 0.1, frequency_hz=(8.0, 4.0))
    with pytest.raises(InvalidParameterError, match="saturation_distance"):
        PickIntent(saturation_distance=0.0)
    with pytest.raises(InvalidParameterError, match="state_phases"):
        PickIntent(state_phases={"approach": "fly"})
    with pytest.raises(InvalidParameterError, match="offsets"):
        PerceptionBias(rng, offsets={"bottle": [0.0, 0.0]})
    with pytest.raises(InvalidParameterError, match="intent"):
        SimulatedUser(intent=3)
    with pytest.raises(InvalidParameterError, match="rate_hz"):
        SampledUser(PickIntent(), rate_hz=0.0)
