"""Live teleoperation: pacing, key-repeat, gamepad layout and session logic as units; the terminal session
driven through tmux as a person would (keys sent with send-keys, the screen read with capture-pane)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from sctqp.errors import InvalidParameterError
from sctqp.teleop.gamepad import ABS_X, ABS_Y, EV_ABS, EV_KEY, JoystickState
from sctqp.teleop.keyboard import Intent, KeyboardInput, KeyHold, parse_keys
from sctqp.teleop.live_view import arrow_transforms
from sctqp.teleop.pacing import Pacer
from sctqp.teleop.status_line import Snapshot, format_status

ROOT = Path(__file__).resolve().parents[1]


class FakeClock:
    """A clock the test advances: ``work`` advances it as a tick's computation would, sleep as sleeping."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0.0
        self.slept.append(seconds)
        self.now += seconds

    def work(self, seconds: float) -> None:
        self.now += seconds


# ---------------------------------------------------------------- pacing
def test_pacer_on_schedule_sleeps_to_each_deadline_and_misses_none() -> None:
    clock = FakeClock()
    pacer = Pacer(1000.0, clock=clock, sleep=clock.sleep)
    for _ in range(500):
        clock.work(0.0003)
        assert pacer.wait() is False
    assert pacer.missed == 0
    assert pacer.ticks == 500
    assert clock.now == pytest.approx(100.5, abs=1e-9)  # exactly 500 periods: no drift
    assert np.allclose(clock.slept, 0.0007, atol=1e-9)
    assert pacer.real_time_factor() == pytest.approx(1.0, abs=1e-9)


def test_pacer_counts_every_late_tick_and_catches_up() -> None:
    clock = FakeClock()
    pacer = Pacer(1000.0, clock=clock, sleep=clock.sleep)
    for _ in range(10):
        clock.work(0.0003)
        pacer.wait()
    clock.work(0.003)  # one 3 ms tick: 2 ms late, then 1.3 ms, then 0.6 ms, then on time again
    late = [pacer.wait()]
    for _ in range(5):
        clock.work(0.0003)
        late.append(pacer.wait())
    assert late == [True, True, True, False, False, False]
    assert pacer.missed == 3
    assert pacer.worst_lateness == pytest.approx(0.002, abs=1e-9)
    assert pacer.dropped_time == 0.0
    assert clock.now == pytest.approx(100.016, abs=1e-9)  # back on the original schedule


def test_pacer_gives_up_the_schedule_beyond_max_lag_instead_of_bursting() -> None:
    clock = FakeClock()
    pacer = Pacer(1000.0, max_lag=0.05, clock=clock, sleep=clock.sleep)
    clock.work(0.2)  # a 200 ms stall
    assert pacer.wait() is True
    assert pacer.dropped_time == pytest.approx(0.199, abs=1e-9)
    late = []
    for _ in range(5):
        clock.work(0.0003)
        late.append(pacer.wait())
    assert late == [False] * 5  # rescheduled from now: no burst of catch-up ticks
    assert pacer.missed == 1
    assert pacer.real_time_factor() < 0.05  # simulated time fell behind the wall clock, and it shows


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan"), float("inf"), True, "1000"])
def test_pacer_rejects_bad_rates(rate: object) -> None:
    with pytest.raises(InvalidParameterError, match="rate"):
        Pacer(rate)  # type: ignore[arg-type]


# ---------------------------------------------------------------- keyboard
def test_parse_keys_names_arrows_escape_and_ctrl_c() -> None:
    assert parse_keys(b"wA\x1b[A\x1b[D\x1bOB\x03 ,") == ["w", "a", "up", "left", "down", "ctrl-c", " ", ","]
    assert parse_keys(b"\x1b") == ["esc"]
    assert parse_keys(b"\x1b[15~q\x01") == ["q"]  # unknown sequence (F5) and control bytes dropped


def test_key_hold_covers_the_repeat_delay_then_the_repeat_gaps() -> None:
    hold = KeyHold(initial_timeout=0.5, repeat_timeout=0.15)
    assert hold.press("w", 0.0) is True
    assert hold.held("w", 0.45)  # the keyboard's repeat delay: no repeat yet, still held
    assert not hold.held("w", 0.51)
    assert hold.press("w", 0.40) is False  # first repeat
    for t in np.arange(0.43, 2.0, 0.033):  # 30 Hz repeats
        assert hold.press("w", float(t)) is False
        assert hold.held("w", float(t) + 0.14)
    last = float(np.arange(0.43, 2.0, 0.033)[-1])
    assert not hold.held("w", last + 0.16)  # released 0.15 s after the last repeat
    assert hold.press("w", last + 0.5) is True  # a new press again


def test_key_hold_rejects_bad_timeouts() -> None:
    with pytest.raises(InvalidParameterError, match="repeat_timeout"):
        KeyHold(repeat_timeout=0.0)


def test_keyboard_input_holds_axes_fires_actions_once_and_opposites_release() -> None:
    keyboard = KeyboardInput(KeyHold(initial_timeout=0.5, repeat_timeout=0.15))
    intent = keyboard.intent(["w", "g"], 0.0)
    assert intent.axes.tolist() == [1.0, 0.0, 0.0]
    assert intent.actions == ["gripper"]
    for t in (0.4, 0.45, 0.5):
        intent = keyboard.intent(["w", "g"], t)  # both repeating: the action does not fire again
        assert intent.actions == []
        assert intent.axes.tolist() == [1.0, 0.0, 0.0]
    intent = keyboard.intent(["s"], 0.55)  # the opposite key releases w at once
    assert intent.axes.tolist() == [-1.0, 0.0, 0.0]
    intent = keyboard.intent(["r", "d"], 0.56)
    assert intent.axes.tolist() == [-1.0, -1.0, 1.0]
    assert keyboard.intent([" "], 0.57).axes.tolist() == [0.0, 0.0, 0.0]  # space stops everything
    assert keyboard.intent([], 0.58).axes.tolist() == [0.0, 0.0, 0.0]
    intent = keyboard.intent(["."], 1.0)
    assert intent.preview == 1.0
    assert keyboard.intent(["q"], 1.1).actions == ["quit"]


def test_raw_terminal_reads_without_blocking_and_restores_the_mode_even_on_errors() -> None:
    import termios

    from sctqp.teleop.keyboard import RawTerminal

    controller, follower = os.openpty()
    try:
        saved = termios.tcgetattr(follower)
        assert saved[3] & termios.ICANON and saved[3] & termios.ECHO
        with pytest.raises(RuntimeError, match="inside"), RawTerminal(follower) as terminal:
            mode = termios.tcgetattr(follower)
            assert not mode[3] & (termios.ICANON | termios.ECHO | termios.ISIG)
            assert terminal.read() == b""  # nothing typed: returns at once
            os.write(controller, b"w\x1b[A\x03")
            deadline = time.monotonic() + 5.0
            data = b""
            while len(data) < 5 and time.monotonic() < deadline:
                data += terminal.read()
            assert parse_keys(data) == ["w", "up", "ctrl-c"]  # Ctrl-C is a key, not a signal, in raw mode
            raise RuntimeError("an error inside the session")
        assert termios.tcgetattr(follower) == saved
    finally:
        os.close(controller)
        os.close(follower)


def test_raw_terminal_refuses_what_is_not_a_terminal(tmp_path: Path) -> None:
    from sctqp.teleop.keyboard import RawTerminal

    with open(tmp_path / "file", "w") as handle, pytest.raises(InvalidParameterError, match="not a TTY"):
        RawTerminal(handle.fileno())


# ---------------------------------------------------------------- gamepad (logic only: no device here)
def test_joystick_state_deadzone_and_wheelchair_mode_switching() -> None:
    state = JoystickState({ABS_X: (0, 255), ABS_Y: (0, 255)}, deadzone=0.1)
    state.handle(EV_ABS, ABS_Y, 0)  # stick fully forward (evdev's y grows towards the person)
    state.handle(EV_ABS, ABS_X, 130)  # inside the deadzone
    intent = state.intent()
    assert intent.axes.tolist() == pytest.approx([1.0, 0.0, 0.0])
    state.handle(EV_KEY, 0x130, 1)  # BTN_SOUTH: mode
    state.handle(EV_KEY, 0x130, 0)  # its release does nothing
    intent = state.intent()
    assert state.mode == "z"
    assert intent.actions == ["mode"]
    assert intent.axes.tolist() == pytest.approx([0.0, 0.0, 1.0])
    state.handle(EV_KEY, 0x120, 1)  # BTN_TRIGGER (a joystick's): mode again
    state.handle(EV_ABS, ABS_X, 255)  # full right
    intent = state.intent()
    assert state.mode == "xy"
    assert intent.axes.tolist() == pytest.approx([1.0, -1.0, 0.0])
    state.handle(EV_KEY, 0x131, 1)
    state.handle(EV_KEY, 0x13B, 1)
    assert state.intent().actions == ["gripper", "quit"]
    state.centre()
    assert state.intent().axes.tolist() == [0.0, 0.0, 0.0]


def test_gamepad_without_device_says_so_in_one_line_and_exits_2() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "sctqp.teleop", "bundled", "--input", "gamepad", "--no-view"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "gamepad" in lines[0]
    assert "Traceback" not in result.stdout + result.stderr


# ---------------------------------------------------------------- status line and arrow
def _snapshot(**changes: object) -> Snapshot:
    base = {
        "time": 1.0,
        "state": "approach",
        "phase": 0.25,
        "level": 0.5,
        "status": "OK",
        "position": np.array([0.4, 0.0, 0.5]),
        "command": np.array([1.0, 0.0, -1.0]),
        "gripper": "open",
        "correction": "off",
        "width": 0.1,
        "preview_phase": float("nan"),
        "real_time_factor": 0.98,
        "missed": 7,
        "ticks": 700,
        "message": "x" * 300,
    }
    base.update(changes)
    return Snapshot(**base)  # type: ignore[arg-type]


def test_status_line_always_shows_the_missed_deadlines_within_its_width() -> None:
    line = format_status(_snapshot(), width=160)
    assert len(line) <= 160
    assert "missed 7 (1.0%)" in line
    assert "approach" in line and "phase 0.25" in line and "level 0.50" in line and "OK" in line
    assert "rtf 0.98" in line and "cmd +x-z" in line and "x +0.400" in line
    assert "placing@0.30" in format_status(_snapshot(correction="placing", preview_phase=0.3, message=""))


def test_arrow_points_along_the_command_from_the_hand() -> None:
    origin = np.array([0.4, 0.1, 0.5])
    for command in ([1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -0.5], [0.3, -0.4, 0.5]):
        shaft, tip = arrow_transforms(origin, np.array(command))
        direction = np.array(command) / np.linalg.norm(command)
        # the head's local y axis (the arrow's axis) is the command's direction, the tip beyond the shaft
        assert np.allclose(tip[:3, 1] / np.linalg.norm(tip[:3, 1]), direction, atol=1e-9)
        assert np.dot(tip[:3, 3] - origin, direction) > np.dot(shaft[:3, 3] - origin, direction) > 0.0
    assert arrow_transforms(origin, np.zeros(3)) is None


# ---------------------------------------------------------------- the session's logic on the real arm
@pytest.fixture(scope="module")
def session():  # type: ignore[no-untyped-def]
    from sctqp.teleop.session import BUNDLED, TeleopSession, load_source

    return TeleopSession(load_source(BUNDLED), condition="C1")  # the person's gripper key


@pytest.mark.slow
def test_pushing_where_the_path_does_not_go_says_so_and_the_right_key_clears_it() -> None:
    from sctqp.teleop.guidance import BLOCKED, guidance
    from sctqp.teleop.session import BUNDLED, TeleopSession, load_source

    session = TeleopSession(load_source(BUNDLED), control_rate=250.0)
    forward = Intent(np.array([1.0, 0.0, 0.0]))
    for _ in range(500):  # 2 s of w: along the approach until it turns straight down (phase ~0.77)
        session.tick(forward)
    assert guidance(session.situation()) != BLOCKED
    for _ in range(500):  # 2 s more of w against the wall: the phase no longer rises
        session.tick(forward)
    assert session.situation().blocked and guidance(session.situation()) == BLOCKED
    stalled_at = session.phase
    for _ in range(100):  # f: down, where the path goes now
        session.tick(Intent(np.array([0.0, 0.0, -1.0])))
    assert session.phase > stalled_at + 0.05 or session.template.active.name == "descend"
    assert not session.situation().blocked and guidance(session.situation()) != BLOCKED
    for _ in range(500):  # idle time is not pushing: never blocked
        session.tick(Intent(np.zeros(3)))
    assert not session.situation().blocked


def test_a_live_session_runs_the_studys_full_template_by_default() -> None:
    from sctqp.teleop.session import BUNDLED, TeleopSession, load_source

    session = TeleopSession(load_source(BUNDLED), task="T3")
    assert session.trial.settings.condition == "C2" and session.trial.settings.task == "T3"
    (obstacle,) = session.trial.world.setup.obstacles
    assert obstacle.name in session.trial.monitor.objects()
    assert not session.template.active.user_gripper


@pytest.mark.slow
def test_session_moves_the_arm_corrects_the_skill_and_steps_states(session) -> None:  # type: ignore[no-untyped-def]
    start = session.arm.ee_position().copy()
    for _ in range(300):
        session.tick(Intent(np.array([1.0, 0.0, 0.0])))
    moved = session.arm.ee_position()
    assert moved[0] > start[0] + 0.01  # forward along the approach tube
    assert session.phase > 0.05

    skill = session.template.active.skill
    directrix = skill.cylinder.centers.copy()
    session.tick(Intent(np.zeros(3), actions=["correct"]))
    assert session.correction == "placing"
    for _ in range(100):
        session.tick(Intent(np.zeros(3), preview=1.0))
    assert session.preview_phase == pytest.approx(session.phase + 0.1 * 0.2, abs=0.02)
    session.tick(Intent(np.zeros(3), actions=["wider", "correct"]))
    assert session.correction == "correcting"
    held = session.arm.ee_position().copy()
    for _ in range(200):
        session.tick(Intent(np.array([0.0, 0.0, 1.0])))  # deforms the skill upwards, the arm holds
    assert np.linalg.norm(session.arm.ee_position() - held) < 0.005
    assert np.max(skill.cylinder.centers[:, 2] - directrix[:, 2]) > 0.005
    assert session.original_directrix is not None
    session.tick(Intent(np.zeros(3), actions=["correct"]))
    assert session.correction == "off"
    assert session.original_directrix is None

    session.tick(Intent(np.zeros(3), actions=["next_state"]))
    assert session.template.active.name == "descend"
    session.tick(Intent(np.zeros(3), actions=["previous_state"]))
    assert session.template.active.name == "approach"
    session.tick(Intent(np.zeros(3), actions=["gripper"]))
    assert session.snapshot().gripper == "closed"
    session.tick(Intent(np.zeros(3), actions=["reset", "quit"]))
    assert np.allclose(session.arm.ee_position(), start, atol=0.005)
    assert session.snapshot().gripper == "open"
    assert session.quit


def test_bad_arguments_give_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sctqp.teleop.run import run_teleop

    cases = [
        (dict(input_device="mouse"), "--input must be one of keyboard, gamepad"),
        (dict(duration=-1.0), "--duration must be"),
        (dict(control_rate=0.0), "control rate must be in (0, 1000]"),
        (dict(control_rate=300.0), "must divide the 1000 Hz physics rate"),
    ]
    for options, message in cases:
        assert run_teleop(Path("bundled"), view=False, **options) == 2  # type: ignore[arg-type]
        assert message in capsys.readouterr().err
    (tmp_path / "t.toml").write_text("")
    for source, message in [
        (tmp_path / "missing.npz", "no such file"),
        (tmp_path / "t.toml", "empty file"),  # a template file is read (load_template), and refused here
    ]:
        assert run_teleop(source, view=False, input_device="none") == 2
        error = capsys.readouterr().err
        assert message in error and str(source) in error and error.count("\n") == 1


# ---------------------------------------------------------------- in a real terminal, through tmux
STATUS = re.compile(r"\| cmd (?P<cmd>\S+) \| phase (?P<phase>\d\.\d\d) .*\| hand x (?P<x>[-+]\d\.\d{3})")


def _tmux(*args: str) -> str:
    return subprocess.run(["tmux", *args], capture_output=True, text=True, check=True).stdout


def _status(name: str) -> re.Match[str] | None:
    lines = [line for line in _tmux("capture-pane", "-p", "-t", name).splitlines() if STATUS.search(line)]
    return STATUS.search(lines[-1]) if lines else None


def _wait_for(predicate, timeout: float, what: str):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (apt-get install tmux)")
def test_terminal_session_in_tmux_holding_a_key_moves_the_arm_and_quit_restores_the_terminal() -> None:
    name = f"sctqp-teleop-{uuid.uuid4().hex[:8]}"
    command = (
        f"cd {ROOT} && MUJOCO_GL=egl {sys.executable} -m sctqp.teleop bundled --no-view --duration 20; "
        "echo EXIT=$?; "
        "echo TTY=$(stty -a | tr ' ;' '\\n\\n' | grep -x -e -icanon -e icanon -e -echo -e echo); "
        "sleep 30"
    )
    _tmux("new-session", "-d", "-s", name, "-x", "160", "-y", "40", command)
    try:
        before = _wait_for(lambda: _status(name), 90.0, "the status line")
        assert "keys: hold w/s" in _tmux("capture-pane", "-p", "-t", name)  # the key map is on screen
        holding = []
        for _ in range(40):  # hold w for about 2 s: the key repeats every 50 ms
            _tmux("send-keys", "-t", name, "w")
            time.sleep(0.05)
            holding.append(_status(name))
        seen_commands = {match["cmd"] for match in holding if match}
        assert "+x" in seen_commands
        released = _wait_for(
            lambda: (m := _status(name)) is not None and m["cmd"] == "none" and m, 5.0, "the key's release"
        )
        assert float(released["x"]) > float(before["x"]) + 0.02  # forward (+x), as w means
        assert float(released["phase"]) > float(before["phase"])  # along the approach
        _tmux("send-keys", "-t", name, "q")
        screen = _wait_for(
            lambda: (text := _tmux("capture-pane", "-p", "-t", name)) and "TTY=" in text and text,
            15.0,
            "the session to end",
        )
        assert "EXIT=0" in screen
        assert re.search(r"teleop: .* missed \d+ deadlines", screen)
        tty = screen.split("TTY=")[1].split()
        assert tty[:2] == ["icanon", "echo"]  # cooked mode and echo are back
    finally:
        subprocess.run(["tmux", "kill-session", "-t", name], capture_output=True)


def test_live_view_serves_on_localhost_only_and_draws_frames(session) -> None:  # type: ignore[no-untyped-def]
    import urllib.parse
    import urllib.request

    from sctqp.teleop.live_view import LiveView

    view = LiveView(session)
    try:
        url = urllib.parse.urlparse(view.url)
        assert url.hostname == "127.0.0.1"
        page = urllib.request.urlopen(view.url, timeout=10).read()
        assert b"<html" in page.lower()
        for _ in range(50):
            session.tick(Intent(np.array([0.0, 0.0, 1.0])))
            view.update(session.snapshot())
            time.sleep(0.01)
        _wait_for(lambda: view.frames_sent >= 2, 20.0, "the view to draw")
        assert view.error == ""
        if shutil.which("ss"):
            listening = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout.split("\n")
            local = [
                line.split()[3]
                for line in listening
                if line.split() and line.split()[3].endswith(f":{url.port}")
            ]
            assert local and all(address.startswith("127.0.0.1:") for address in local)
    finally:
        view.close()


@pytest.mark.slow
def test_sigterm_ends_the_session_with_130_and_restores_the_terminal() -> None:
    import select
    import signal
    import termios

    controller, follower = os.openpty()
    saved = termios.tcgetattr(follower)
    process = subprocess.Popen(
        [sys.executable, "-m", "sctqp.teleop", "bundled", "--no-view", "--duration", "60"],
        cwd=ROOT,
        stdin=follower,
        stdout=follower,
        stderr=follower,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    try:
        screen = b""
        deadline = time.monotonic() + 90.0
        while b"hand x" not in screen and time.monotonic() < deadline and process.poll() is None:
            if select.select([controller], [], [], 0.2)[0]:
                screen += os.read(controller, 65536)
        assert b"hand x" in screen, screen.decode(errors="replace")[-500:]
        assert not termios.tcgetattr(follower)[3] & termios.ICANON  # the session has the terminal raw
        process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 30.0
        while process.poll() is None and time.monotonic() < deadline:  # keep reading: the output drains
            if select.select([controller], [], [], 0.1)[0]:
                screen += os.read(controller, 65536)
        assert process.poll() == 130, screen.decode(errors="replace")[-500:]
        assert termios.tcgetattr(follower) == saved
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        os.close(controller)
        os.close(follower)
