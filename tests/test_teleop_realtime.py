"""The live loop in real time (issue 18 item 7): the pacer's lead, the rate check that lowers the control rate
in one line when the asked one is not kept, the status line's note, the order in which a browser gets the
live scene (the camera first), and the gamepad extra named when evdev is missing."""

from __future__ import annotations

import asyncio
import os
import re
from pathlib import Path

import numpy as np
import pytest
from processes import run_python

from sctqp.teleop.pacing import Pacer
from sctqp.teleop.rate import HEADROOM, LEAD, RateCheck, candidate_rates, check_rate, choose_rate
from sctqp.teleop.status_line import Snapshot, format_status

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MUJOCO_GL": "egl"}


class FakeClock:
    """A clock the test advances: ``work`` as a tick's computation would, ``sleep`` as sleeping."""

    def __init__(self) -> None:
        self.now = 50.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0.0
        self.now += seconds

    def work(self, seconds: float) -> None:
        self.now += seconds


# ---------------------------------------------------------------- the pacer's lead
@pytest.mark.parametrize(("lead", "missed"), [(0.0, 8), (0.02, 0)])
def test_a_lead_absorbs_a_stall_shorter_than_it(lead: float, missed: int) -> None:
    clock = FakeClock()
    pacer = Pacer(1000.0, lead=lead, clock=clock, sleep=clock.sleep)
    start = clock.now
    for k in range(200):
        clock.work(0.006 if k == 100 else 0.0003)  # the CPU taken away for 6 ms once
        pacer.wait()
        assert (k + 1) * 0.001 - (clock.now - start) <= lead + 1e-9  # never more than `lead` ahead
    assert pacer.missed == missed
    assert pacer.busy == pytest.approx(199 * 0.0003 + 0.006, abs=1e-9)
    assert pacer.capacity() == pytest.approx(200 / pacer.busy)


def test_pacer_refuses_a_negative_lead() -> None:
    with pytest.raises(Exception, match="lead"):
        Pacer(1000.0, lead=-0.01)


# ---------------------------------------------------------------- the rate check
def test_candidates_are_the_asked_rate_then_the_ladder_below_it() -> None:
    assert candidate_rates(1000.0) == (1000.0, 500.0, 250.0, 200.0, 100.0)
    assert candidate_rates(250.0) == (250.0, 200.0, 100.0)
    assert candidate_rates(125.0) == (125.0, 100.0)
    assert candidate_rates(50.0) == (50.0,)


def _loaded_ticks(clock: FakeClock, cost: float):  # type: ignore[no-untyped-def]
    """make_tick for choose_rate: every tick costs ``cost`` s of wall time whatever the rate."""
    made: list[float] = []

    def make_tick(rate: float):  # type: ignore[no-untyped-def]
        made.append(rate)
        return lambda: clock.work(cost)

    return make_tick, made


def test_a_rate_the_tick_fits_is_kept_and_said_so() -> None:
    clock = FakeClock()
    make_tick, made = _loaded_ticks(clock, 0.0003)
    choice = choose_rate(make_tick, 1000.0, clock=clock, sleep=clock.sleep)
    assert made == [1000.0] and choice.rate == 1000.0
    assert choice.line().startswith("1000 Hz kept here: a tick takes 0.30 ms of its 1.00 ms")


def test_a_slow_tick_lowers_the_rate_to_the_highest_that_fits_and_says_so_in_one_line() -> None:
    clock = FakeClock()
    make_tick, made = _loaded_ticks(clock, 0.0015)  # 1.5 ms a tick: 500 Hz would be 75 % busy
    choice = choose_rate(make_tick, 1000.0, clock=clock, sleep=clock.sleep)
    assert made == [1000.0, 250.0]  # straight to the highest rate within the headroom, checked there
    assert 250.0 * 0.0015 <= HEADROOM < 500.0 * 0.0015
    assert choice.rate == 250.0 and choice.checks[-1].kept and not choice.checks[0].kept
    line = choice.line()
    assert line.startswith("cannot keep 1000 Hz here: running at 250 Hz (at 1000 Hz a tick took 1.50 ms")
    assert "\n" not in line


def test_when_no_rate_is_kept_the_lowest_runs_and_the_line_says_it_still_misses() -> None:
    clock = FakeClock()
    make_tick, made = _loaded_ticks(clock, 0.02)  # 20 ms a tick: not even 100 Hz
    choice = choose_rate(make_tick, 1000.0, clock=clock, sleep=clock.sleep)
    assert made == [1000.0, 100.0] and choice.rate == 100.0
    assert "running at 100 Hz" in choice.line() and "100 Hz still misses" in choice.line()


def test_a_check_counts_only_after_its_warmup() -> None:
    clock = FakeClock()
    ticks = [0]

    def tick() -> None:  # the first 50 ticks (the warm-up) are slow, the rest fast
        ticks[0] += 1
        clock.work(0.004 if ticks[0] <= 50 else 0.0002)

    result = check_rate(tick, 1000.0, clock=clock, sleep=clock.sleep)
    assert isinstance(result, RateCheck) and result.kept
    assert result.ticks == pytest.approx(1000, abs=LEAD * 1000 + 2)


# ---------------------------------------------------------------- the status line
def _snapshot(**changes: object) -> Snapshot:
    values: dict[str, object] = dict(
        time=1.0,
        state="approach",
        phase=0.1,
        level=0.2,
        status="OK",
        position=np.zeros(3),
        command=np.zeros(3),
        gripper="open",
        correction="off",
        width=0.1,
        preview_phase=float("nan"),
        real_time_factor=1.0,
        missed=3,
        ticks=3000,
    )
    values.update(changes)
    return Snapshot(**values)  # type: ignore[arg-type]


def test_the_missed_deadline_field_names_a_lowered_rate() -> None:
    assert "missed 3 (0.1%) at 250 Hz |" in format_status(_snapshot(rate=250.0, requested_rate=1000.0))
    assert "missed 3 (0.1%) |" in format_status(_snapshot(rate=1000.0, requested_rate=1000.0))
    assert "missed 3 (0.1%) |" in format_status(_snapshot())  # rates not known: as before


# ---------------------------------------------------------------- the command line
def test_sctqp_teleop_checks_its_rate_and_runs_at_the_one_it_names() -> None:
    result = run_python(
        "-m", "sctqp.teleop", "bundled", "--input", "none", "--no-view", "--duration", "1", timeout=120
    )
    assert result.returncode == 0, result.stdout[-800:] + result.stderr
    out = result.stdout
    assert "sctqp teleop: checking that this machine keeps 1000 Hz (1 s)" in out
    said = re.search(
        r"sctqp teleop: (?:1000 Hz kept here|cannot keep 1000 Hz here: running at (\d+) Hz)", out
    )
    assert said, out
    rate = said.group(1) or "1000"
    assert re.search(rf"teleop: [\d.]+ s, \d+ ticks at {rate} Hz, missed", out), out


def test_gamepad_input_without_evdev_names_the_extra_in_one_line() -> None:
    program = (
        "import sys; sys.modules['evdev'] = None\n"  # import evdev now raises ImportError, as when absent
        "from sctqp.teleop.run import run_teleop\nfrom sctqp.teleop.session import BUNDLED\n"
        "sys.exit(run_teleop(BUNDLED, input_device='gamepad', view=False))\n"
    )
    result = run_python("-c", program, timeout=60)
    assert result.returncode == 2, result.stderr
    assert "pip install 'sctqp[gamepad]'" in result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr


def test_the_gamepad_extra_is_declared_and_in_dev() -> None:
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert any(requirement.startswith("evdev") for requirement in extras["gamepad"])
    assert "gamepad" in extras["dev"][0]


# ---------------------------------------------------------------- the live scene's order
def test_a_browser_gets_the_camera_before_anything_drawn() -> None:
    # the server replays its scene to a new browser in the order the nodes were first sent; a browser that
    # takes seconds over the robot's materials must already look from the framed camera
    import msgpack
    from tornado.websocket import websocket_connect

    from sctqp.teleop.live_view import LiveView
    from sctqp.teleop.session import BUNDLED, TeleopSession, load_source

    view = LiveView(TeleopSession(load_source(BUNDLED), control_rate=100.0))
    port = view.url.split(":")[2].split("/")[0]

    async def first_messages() -> list[dict]:
        connection = await websocket_connect(f"ws://127.0.0.1:{port}")
        messages: list[dict] = []
        while len(messages) < 500 and not any("Cameras" in m["path"] for m in messages[-1:]):
            message = await asyncio.wait_for(connection.read_message(), 10.0)
            if message is None:  # the server closed the connection
                break
            messages.append(msgpack.unpackb(message, strict_map_key=False))
        for _ in range(5):  # a few after the camera's
            message = await asyncio.wait_for(connection.read_message(), 10.0)
            if message is not None:
                messages.append(msgpack.unpackb(message, strict_map_key=False))
        connection.close()
        return messages

    try:
        messages = asyncio.run(first_messages())
    finally:
        view.close()
    kinds = [(m["type"], m["path"]) for m in messages]
    assert ("set_property", "/Cameras/default/rotated/<object>") in kinds, kinds
    camera = kinds.index(("set_property", "/Cameras/default/rotated/<object>"))
    first_object = next(i for i, (kind, _) in enumerate(kinds) if kind == "set_object")
    assert camera < first_object, kinds[: camera + 1]
    assert kinds[first_object][1].startswith("/meshcat/cylinders/active")  # then the tube, before the robot
