"""What a person sees during a live session: the guidance per state and condition (sctqp.teleop.guidance), the
status block within 80 and 120 columns, the live board's lines; a scripted pick in a 120-column tmux pane."""

from __future__ import annotations

import io
import json
import math
import re
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from sctqp.teleop.guidance import CORRECTION_GUIDANCE, STATE_GUIDANCE, Situation, guidance, state_events
from sctqp.teleop.live_view import BOARD_COLUMNS, board_lines
from sctqp.teleop.status_line import GUIDANCE_MARK, Snapshot, StatusScreen, status_lines

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- the words per state and condition
def test_descend_says_to_press_g_in_c1_and_that_the_robot_grasps_in_c2() -> None:
    c1 = guidance(Situation("C1", "descend", person_gripper=True))
    c2 = guidance(Situation("C2", "descend", person_gripper=False))
    assert "push down (f)" in c1 and "press g to close the gripper" in c1
    assert "push down (f)" in c2 and "closes by itself" in c2 and "press g to close" not in c2
    at_grasp = guidance(Situation("C1", "descend", person_gripper=True, at_goal=True))
    assert at_grasp == "at the grasp: press g to close the gripper"
    assert "closing" in guidance(Situation("C2", "grasp", person_gripper=False))


def test_a_push_the_path_does_not_take_is_named_but_not_while_holding_or_in_manual() -> None:
    from sctqp.teleop.guidance import BLOCKED

    assert guidance(Situation("C2", "approach", False, blocked=True)) == BLOCKED
    assert guidance(Situation("C1", "lift", True, blocked=True)) == BLOCKED
    assert guidance(Situation("C2", "grasp", False, holds=True, blocked=True)) != BLOCKED
    assert guidance(Situation("C2", "manual", True, blocked=True)) != BLOCKED
    assert guidance(Situation("C2", "descend", False, at_goal=True, blocked=True)) != BLOCKED
    assert "w a s d r f" in BLOCKED and "forward" not in BLOCKED  # names keys, never the path's direction


def test_each_pick_state_has_its_words_and_what_comes_next() -> None:
    def say(state: str, **more: object) -> str:
        return guidance(Situation("C1", state, person_gripper=True, **more))  # type: ignore[arg-type]

    assert "above the bottle" in say("approach")
    assert "press g to open it" in say("approach", gripper="closed")  # C1: closed too early
    assert "next: lift (r)" in say("grasp")
    assert "push up (r)" in say("lift")
    assert say("lift", succeeded=True).startswith("lifted: done")
    assert say("hold", succeeded=True).startswith("lifted: done")
    assert "grasp missed" in say("release", came_from="grasp") and "try again" in say("release")
    assert "slipped" in say("release", came_from="lift")
    manual = guidance(Situation("C2", "manual", person_gripper=True))
    assert "you have the arm" in manual and "b gives it back to the template" in manual
    assert "press x" in say("lift", failed="the bottle fell over")
    assert "g closes the gripper" in guidance(Situation("C0", None, person_gripper=True))


def test_the_correction_modes_steps_replace_the_state_words() -> None:
    for mode in ("placing", "correcting", "driving"):
        line = guidance(Situation("C2", "approach", person_gripper=False, correction=mode))
        assert line == CORRECTION_GUIDANCE[mode]
    assert "1/2" in CORRECTION_GUIDANCE["placing"] and "2/2" in CORRECTION_GUIDANCE["correcting"]


def test_an_unknown_state_is_described_from_its_own_transitions_and_gripper() -> None:
    from sctqp.templates.files import StateSpec, TemplateSpec, TransitionSpec

    spec = TemplateSpec(
        "reach",
        (
            StateSpec("reach", "a.npz", transitions=(TransitionSpec("pinch", {"event": "gripper_closed"}),)),
            StateSpec(
                "pinch",
                "a.npz",
                transitions=(TransitionSpec("carry", {"all_of": [{"time_in_state": 1.0}]}),),
                holds=True,
                gripper="close",
            ),
            StateSpec("carry", "a.npz"),
        ),
    )
    events = state_events(spec)
    assert events == {"reach": ("gripper_closed",), "pinch": (), "carry": ()}
    reach = guidance(Situation("C1", "reach", False, events=events["reach"], next_states=("pinch", "manual")))
    assert reach == "move along the path with the move keys; press g to close the gripper; next: pinch"
    pinch = guidance(
        Situation("C2", "pinch", False, holds=True, gripper_action="close", next_states=("carry",))
    )
    assert pinch == "the arm holds while the gripper closes; next: carry"


# ---------------------------------------------------------------- the block within the terminal's width
def _longest(**changes: object) -> Snapshot:
    base: dict[str, object] = {
        "time": 86399.9,
        "state": "approach",
        "phase": 0.99,
        "level": 12.34,
        "status": "INVALID_STATE",
        "position": np.array([-1.234, -1.234, -1.234]),
        "command": np.array([-1.0, -1.0, -1.0]),
        "gripper": "closed",
        "correction": "correcting",
        "width": 2.0,
        "preview_phase": 0.5,
        "real_time_factor": 0.12,
        "missed": 86_400_000,
        "ticks": 86_400_000,
        "message": "descend -> manual: time-out: the user takes over " * 4,
        "guidance": CORRECTION_GUIDANCE["placing"],
    }
    base.update(changes)
    return Snapshot(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize("columns", [80, 120])
def test_the_status_block_fits_80_and_120_columns_with_the_longest_values(columns: int) -> None:
    width = columns - 1
    lines_of_every_line = [
        *(words for table in STATE_GUIDANCE.values() for words in table.values()),
        *CORRECTION_GUIDANCE.values(),
    ]
    for words in lines_of_every_line:
        lines = status_lines(_longest(guidance=words), width)
        assert len(lines) == 3 and all(len(line) <= width for line in lines), lines
        assert lines[0] == GUIDANCE_MARK + words  # the guidance is never cut
        assert "missed 86400000 (100.0%)" in lines[2]  # never silent on missed deadlines
        assert lines[1].endswith("...")  # the long event is cut, within the width
    short = status_lines(_longest(status="OK", correction="off", preview_phase=math.nan, message=""), width)
    assert short[1] == ""
    for field in ("approach", "grip closed", "cmd -x-y-z"):
        assert field in short[2]


def test_the_screen_redraws_the_block_in_place() -> None:
    out = io.StringIO()
    screen = StatusScreen(out, width=79)
    screen.draw(_longest())
    first = out.getvalue()
    assert first.startswith("\r") and "\x1b[" not in first.split("\r", 2)[1][:4]  # nothing above to go up to
    screen.draw(_longest(guidance="next"))
    second = out.getvalue()[len(first) :]
    assert second.startswith("\r\x1b[2A")  # back up to the block's first line
    assert second.count("\x1b[K") == 3 and second.count("\r\n") == 2
    screen.draw(_longest(), final=True)
    assert out.getvalue().endswith("\r\n")


def test_the_live_board_shows_the_guidance_within_its_columns() -> None:
    lines = board_lines(_longest())
    assert len(lines) == 5 and all(len(line) <= BOARD_COLUMNS for line in lines)
    joined = " ".join(line.strip() for line in lines[:2])
    assert joined == "> " + CORRECTION_GUIDANCE["placing"]  # wrapped on two lines, every word there
    assert lines[2].startswith("last: descend -> manual") and "state approach" in lines[3]


# ---------------------------------------------------------------- as a person sees it, in tmux
PICK_SCRIPT = """\
0.5 w 4.0    # forward and down: along the approach to above the bottle
0.5 f 6.0    # and on down in descend
7.5 g        # close the gripper at the grasp (C1)
9.0 r 4.0    # lift
15.0 q
"""
NUMBERS = re.compile(r"^t +\d+\.\ds \| (?P<state>\w+) \|")


def _pane(name: str) -> list[str]:
    text = subprocess.run(
        ["tmux", "capture-pane", "-p", "-J", "-t", name], capture_output=True, text=True, check=True
    ).stdout
    return [line.rstrip() for line in text.splitlines()]


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (apt-get install tmux)")
def test_a_scripted_pick_in_a_120_column_pane_shows_each_states_guidance_within_the_pane(
    tmp_path: Path,
) -> None:
    script = tmp_path / "pick.txt"
    script.write_text(PICK_SCRIPT)
    name = f"sctqp-screen-{uuid.uuid4().hex[:8]}"
    command = (
        f"cd {ROOT} && MUJOCO_GL=egl {sys.executable} -m sctqp.teleop bundled --input script:{script} "
        "--condition C1 --no-view; echo EXIT=$?; sleep 60"
    )
    subprocess.run(["tmux", "new-session", "-d", "-s", name, "-x", "120", "-y", "30", command], check=True)
    seen: dict[str, set[str]] = {}
    try:
        deadline = time.monotonic() + 150.0
        while time.monotonic() < deadline:
            lines = _pane(name)
            ours = [line for line in lines if line.startswith(("status:", GUIDANCE_MARK, "  last:", "t "))]
            assert all(len(line) <= 120 for line in ours), [line for line in ours if len(line) > 120]
            marks = [i for i, line in enumerate(lines) if line.startswith(GUIDANCE_MARK)]
            assert len(marks) <= 1, lines  # the block is redrawn in place, never repeated
            if marks and marks[0] + 2 < len(lines) and (match := NUMBERS.match(lines[marks[0] + 2])):
                seen.setdefault(match["state"], set()).add(lines[marks[0]][len(GUIDANCE_MARK) :])
            if any(line.startswith("EXIT=") for line in lines):
                break
            time.sleep(0.2)
        screen = "\n".join(lines)
        assert "EXIT=0" in screen and "succeeded" in screen, screen
    finally:
        subprocess.run(["tmux", "kill-session", "-t", name], capture_output=True)
    person = {state: table.get("person") or table.get("any") for state, table in STATE_GUIDANCE.items()}
    assert person["approach"] in seen["approach"]
    assert seen["descend"] <= {person["descend"], STATE_GUIDANCE["descend"]["person_at_goal"]}
    assert STATE_GUIDANCE["descend"]["person_at_goal"] in seen["descend"]  # the hand waited at the grasp
    assert person["lift"] in seen["lift"] or STATE_GUIDANCE["lift"]["done"] in seen["lift"]
    assert seen["hold"] == {STATE_GUIDANCE["hold"]["done"]}


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (apt-get install tmux)")
def test_a_person_at_the_keyboard_finishes_the_pick_in_c2_reading_the_screen(tmp_path: Path) -> None:
    # experiments/keyboard_person.py: 15 s of reading, one move at a time with the keys the screen suggests,
    # key repeat as a terminal sends it, 2-5 s rests; EXPERIMENTS.md has the 10-run figures per rate.
    report = tmp_path / "runs.json"
    person = [sys.executable, str(ROOT / "experiments" / "keyboard_person.py"), "--condition", "C2"]
    options = ["--runs", "1", "--seed", "3", "--json", str(report)]
    done = subprocess.run([*person, *options], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    (run,) = json.loads(report.read_text())
    assert run["success"] and run["time_s"] <= 90.0, run
    assert run["outcome"].startswith("succeeded") and run["moves"] >= 2
