"""Live teleoperation in any terminal setting (issue 19): without a TTY, in a background process group (under
``timeout`` in tmux), driven by a key script or no device; its meshcat server a child that never outlives it
(SIGKILL included); no server of ours listening beyond 127.0.0.1 unless asked; one-line messages naming what
a bad source is; template files run in the live session."""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import psutil
import pytest
from processes import run_python

from sctqp.errors import InvalidFileError
from sctqp.teleop.keyboard import Intent
from sctqp.teleop.script import ScriptedInput, parse_key_script, read_key_script

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MUJOCO_GL": "egl"}
LOOPBACK = ("127.0.0.1", "::1")


def _wait_for(predicate, timeout: float, what: str):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while True:  # at least once
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _listening(processes: list[psutil.Process]) -> list[tuple[str, int]]:
    """(address, port) of every listening inet socket of ``processes``."""
    found = []
    for process in processes:
        with_gone = (psutil.NoSuchProcess, psutil.ZombieProcess)
        try:
            connections = process.net_connections(kind="inet")
        except with_gone:
            continue
        found += [(c.laddr.ip, c.laddr.port) for c in connections if c.status == psutil.CONN_LISTEN]
    return found


def _alive(processes: list[psutil.Process]) -> list[psutil.Process]:
    alive = []
    for process in processes:
        try:
            if process.is_running() and process.status() != psutil.STATUS_ZOMBIE:
                alive.append(process)
        except psutil.NoSuchProcess:
            pass
    return alive


def _port_free(port: int) -> bool:
    """A new server can listen on 127.0.0.1:``port`` (as tornado's and zmq's, with SO_REUSEADDR: a closed
    connection's TIME_WAIT does not count)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("127.0.0.1", port))
            probe.listen()
        except OSError:
            return False
    return True


# ---------------------------------------------------------------- key scripts
def test_a_key_script_gives_timed_presses_and_holds_and_bad_lines_are_named(tmp_path: Path) -> None:
    script = parse_key_script("# a comment\n0.5 w 1.0\n0.2 g\n1.0 D 0.5  # right\n1.2 space\n2 q\n", "s.txt")
    assert [(p.time, p.key, p.hold) for p in script.presses] == [
        (0.2, "g", 0.0),
        (0.5, "w", 1.0),
        (1.0, "d", 0.5),
        (1.2, " ", 0.0),
        (2.0, "q", 0.0),
    ]
    inputs = ScriptedInput(script)
    assert inputs.intent(0.1).actions == [] and not inputs.intent(0.1).axes.any()
    assert inputs.intent(0.3).actions == ["gripper"]
    assert inputs.intent(0.6).axes.tolist() == [1.0, 0.0, 0.0] and inputs.intent(0.6).actions == []
    assert inputs.intent(1.1).axes.tolist() == [1.0, -1.0, 0.0]
    stopped = inputs.intent(1.25)  # space: stop, the holds before it end
    assert stopped.actions == ["stop"] and not stopped.axes.any()
    assert inputs.intent(5.0).actions == ["quit"] and inputs.finished
    assert not ScriptedInput(None).intent(3.0).axes.any()  # --input none: the arm holds
    for text, message in [
        ("0.5\n", r"s.txt:1: '0.5' is not 'TIME KEY \[HOLD\]'"),
        ("x w\n", r"s.txt:1: time 'x' is not a number"),
        ("# ok\n1 z\n", r"s.txt:2: 'z' is not a key; keys: "),
        ("1 g 2\n", r"s.txt:1: 'g' acts once per press"),
        ("-1 w\n", r"s.txt:1: time '-1' must be a finite number"),
    ]:
        with pytest.raises(InvalidFileError, match=message):
            parse_key_script(text, "s.txt")
    with pytest.raises(InvalidFileError, match="is a directory, not a key script"):
        read_key_script(tmp_path)
    (tmp_path / "latin1.txt").write_bytes(b"1 w # \xe9\n")
    with pytest.raises(InvalidFileError, match="not UTF-8"):
        read_key_script(tmp_path / "latin1.txt")


# ---------------------------------------------------------------- sources
def _bad_sources(tmp_path: Path) -> list[tuple[Path, str]]:
    folder = tmp_path / "skills.npz"
    folder.mkdir()
    loop = tmp_path / "loop.npz"
    loop.symlink_to(tmp_path / "loop.npz")
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    dangling = tmp_path / "dangling.npz"
    dangling.symlink_to(tmp_path / "gone.npz")
    return [
        (folder, "is a directory, not a skill file"),
        (loop, "is a symlink loop, not a skill file"),
        (fifo, "is a FIFO (named pipe), not a skill file"),
        (tmp_path / "missing.toml", "no such file"),
        (dangling, "a symlink to a missing file"),
    ]


def test_each_bad_source_gets_its_own_line_and_a_fifo_never_blocks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sctqp.teleop.run import run_teleop

    def run(source: Path, codes: list[int]) -> None:
        codes.append(run_teleop(source, view=False))

    for source, message in _bad_sources(tmp_path):
        codes: list[int] = []
        worker = threading.Thread(target=run, args=(source, codes), daemon=True)
        worker.start()
        worker.join(timeout=20.0)
        assert codes == [2], f"{source}: blocked or did not fail ({codes})"
        error = capsys.readouterr().err
        assert message in error and str(source) in error and error.count("\n") == 1, error


def test_the_cli_names_a_fifo_and_a_directory_without_blocking(tmp_path: Path) -> None:
    for source, message in _bad_sources(tmp_path)[:3]:
        result = run_python("-m", "sctqp.cli", "teleop", str(source), "--no-view", timeout=60)
        assert result.returncode == 2
        assert message in result.stderr and str(source) in result.stderr
        assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr


# ---------------------------------------------------------------- template files
@pytest.fixture(scope="module")
def pick_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sctqp.tasks.pick.objects import BOTTLE_NOMINAL_BASE
    from sctqp.tasks.pick.skills import anchored_pick_skills, manual_skill
    from sctqp.tasks.pick.template import pick_template_spec
    from sctqp.templates.files import save_template

    skills = anchored_pick_skills(0, BOTTLE_NOMINAL_BASE)
    files = {f"{name}.npz": skills[name] for name in ("approach", "descend", "lift")}
    files["manual.npz"] = manual_skill()
    return save_template(tmp_path_factory.mktemp("template") / "pick.toml", pick_template_spec(), files)


def test_a_template_file_drives_the_live_session_through_its_guards(pick_toml: Path) -> None:
    from sctqp.teleop.session import TeleopSession, load_template_source

    loaded = load_template_source(pick_toml)
    session = TeleopSession(template=loaded, condition="C2", control_rate=100.0)
    assert session.template.active.name == "approach"
    assert session.template.active.skill is loaded.skills["approach"]  # the file's, not the task's
    assert session.template is not loaded.template  # a fresh template of the file's spec
    goal = loaded.skills["approach"].cylinder.centers[-1]
    assert np.linalg.norm(session.arm.ee_position() - loaded.skills["approach"].cylinder.centers[0]) < 0.02
    for _ in range(1500):  # towards the approach's end
        session.tick(Intent(np.clip((goal - session.arm.ee_position()) / 0.02, -1.0, 1.0)))
        if session.template.active.name != "approach":
            break
    for _ in range(1500):  # down in descend, the robot grasps (C2), up in lift
        down = {"descend": -1.0, "lift": 1.0}.get(session.template.active.name, 0.0)
        session.tick(Intent(np.array([0.0, 0.0, down])))
        if session.template.active.name == "hold":
            break
    changes = [(c.source, c.target, c.reason) for c in session.template.history]
    assert changes == [
        ("approach", "descend", "above the object"),
        ("descend", "grasp", "fingers around the object"),
        ("grasp", "lift", "gripper closed"),
        ("lift", "hold", "lifted"),
    ]
    assert session.trial.success


def test_a_template_with_c0_is_refused_in_one_line(
    pick_toml: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sctqp.teleop.run import run_teleop

    assert run_teleop(pick_toml, view=False, condition="C0", input_device="none") == 2
    error = capsys.readouterr().err
    assert "condition C0 runs no template" in error and error.count("\n") == 1


def test_sctqp_teleop_runs_a_template_file_from_a_key_script_without_a_terminal(
    pick_toml: Path, tmp_path: Path
) -> None:
    script = tmp_path / "keys.txt"
    script.write_text("0.2 w 1.0   # forward along the approach\n1.6 q\n")
    result = run_python(
        "-m", "sctqp.cli", "teleop", str(pick_toml), "--input", f"script:{script}", "--no-view", timeout=120
    )
    assert result.returncode == 0, result.stdout[-500:] + result.stderr
    hands = [float(x) for x in re.findall(r"hand x ([-+]\d\.\d{3})", result.stdout)]
    assert len(hands) >= 2 and hands[-1] > hands[0] + 0.02  # w held for 1 s moved the hand forward
    assert "approach" in result.stdout and "outcome: T1 (C2)" in result.stdout
    assert "keys: hold" not in result.stdout  # no key map: the terminal is not read


# ---------------------------------------------------------------- no terminal, a background process group
def test_keyboard_input_without_a_tty_says_so_in_one_line_and_exits_2() -> None:
    start = time.monotonic()
    result = run_python("-m", "sctqp.teleop", "bundled", "--no-view", timeout=60)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "stdin is not a terminal" in result.stderr
    assert "--input none" in result.stderr and "script:FILE" in result.stderr
    assert time.monotonic() - start < 30.0  # before anything is learned or loaded


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (apt-get install tmux)")
def test_under_timeout_in_tmux_keyboard_refuses_and_none_ends_by_itself_with_the_terminal_restored() -> None:
    name = f"sctqp-timeout-{uuid.uuid4().hex[:8]}"
    teleop = f"MUJOCO_GL=egl timeout 5 {sys.executable} -m sctqp.teleop bundled --no-view"
    command = (
        f"cd {ROOT} && {teleop}; echo KEYBOARD=$?; {teleop} --input none; echo NONE=$?; "
        "echo TTY=$(stty -a | tr ' ;' '\\n\\n' | grep -x -e -icanon -e icanon -e -echo -e echo); sleep 60"
    )

    def screen() -> str:
        return subprocess.run(
            ["tmux", "capture-pane", "-p", "-J", "-t", name], capture_output=True, text=True, check=True
        ).stdout

    subprocess.run(["tmux", "new-session", "-d", "-s", name, "-x", "200", "-y", "50", command], check=True)
    try:
        keyboard = _wait_for(lambda: (text := screen()) and "KEYBOARD=" in text and text, 30.0, "keyboard")
        assert "KEYBOARD=2" in keyboard
        assert "runs in the background of its terminal" in keyboard and "timeout --foreground" in keyboard
        started = time.monotonic()
        text = _wait_for(lambda: (text := screen()) and "TTY=" in text and text, 15.0, "timeout to end it")
        assert time.monotonic() - started < 12.0
        assert "NONE=124" in text  # timeout's code: it stopped the session, which ended when told
        assert "interrupted (SIGTERM)" in text
        assert text.split("TTY=")[1].split()[:2] == ["icanon", "echo"]
    finally:
        subprocess.run(["tmux", "kill-session", "-t", name], capture_output=True)


# ---------------------------------------------------------------- the meshcat server
def test_sigkill_of_teleop_leaves_no_server_and_it_listened_on_localhost_only() -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "sctqp.teleop", "bundled", "--input", "none"],
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=ENV,
    )
    tree: list[psutil.Process] = []
    try:
        assert process.stdout is not None
        output = b""
        deadline = time.monotonic() + 120.0
        while b"status: t |" not in output and time.monotonic() < deadline and process.poll() is None:
            output += process.stdout.read1(4096)
        assert b"live view: http://127.0.0.1:" in output, output.decode(errors="replace")
        parent = psutil.Process(process.pid)
        tree = [parent, *parent.children(recursive=True)]
        assert len(tree) == 2  # teleop and its meshcat server
        listening = _listening(tree)
        assert len(listening) >= 2, listening  # the page and the ZeroMQ socket
        assert all(address in LOOPBACK for address, _ in listening), listening
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
        started = time.monotonic()
        _wait_for(lambda: not _alive(tree), 5.0, "the meshcat server to exit after its parent's SIGKILL")
        _wait_for(
            lambda: all(_port_free(port) for _, port in listening),
            5.0 - (time.monotonic() - started),
            "ports",
        )
    finally:
        for left in _alive(tree):
            left.kill()
        if process.poll() is None:
            process.kill()
            process.wait()


def test_the_server_serves_the_host_asked_for_and_ends_when_its_stdin_closes() -> None:
    from sctqp.teleop import local_meshcat_server

    server, zmq_url, web_url = local_meshcat_server.start("127.0.0.2")
    try:
        assert web_url.startswith("http://127.0.0.2:") and zmq_url.startswith("tcp://127.0.0.1:")
        child = psutil.Process(server.pid)
        listening = _wait_for(lambda: len(found := _listening([child])) >= 2 and found, 10.0, "sockets")
        assert sorted({address for address, _ in listening}) == ["127.0.0.1", "127.0.0.2"]
        assert server.stdin is not None
        server.stdin.close()  # as when this process dies
        server.wait(timeout=5.0)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
        assert server.stdout is not None
        server.stdout.close()
    assert local_meshcat_server.host_problem("0.0.0.0") is None
    assert "IP address" in str(local_meshcat_server.host_problem("example.org"))


def test_view_and_the_demos_scene_start_no_server(tmp_path: Path) -> None:
    """sctqp view and sctqp demo write offline pages: no child process, no listening socket (a plain
    meshcat.Visualizer() would start meshcat's server, its page on every interface)."""
    from sctqp.cli.skills import build_view_scene
    from sctqp.robot.resources import find_model_file
    from sctqp.tasks.pick.objects import BOTTLE_NOMINAL_BASE
    from sctqp.tasks.pick.skills import anchored_pick_skills
    from sctqp.viz import SkillScene

    me = psutil.Process()
    before_children = {child.pid for child in me.children(recursive=True)}
    before = set(_listening([me]))
    skills = anchored_pick_skills(0, BOTTLE_NOMINAL_BASE)
    build_view_scene(dict(skills)).save_html(tmp_path / "view.html")  # sctqp view
    scene = SkillScene()  # sctqp demo's scene.html (cli/demo.py: _write_scene)
    scene.add_robot(find_model_file("panda/panda.xml"), np.zeros(7))
    scene.add_cylinder("lift", skills["lift"].cylinder, colour="green", opacity=0.25)
    scene.animate_robot(np.zeros((10, 7)), duration=1.0)
    scene.save_html(tmp_path / "scene.html")
    assert {child.pid for child in me.children(recursive=True)} == before_children
    assert set(_listening([me])) == before
