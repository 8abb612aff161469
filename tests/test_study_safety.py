"""One study per output folder, trials.csv read line by line, and no worker left behind (issue 19).

Real processes and signals: two ``sctqp study`` runs into one folder, a lock held by a live process and one
left by a killed process, a study killed with SIGKILL, damaged trials.csv files through the command line.
Every wait is bounded and every process started here is killed in a ``finally``.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from sctqp.errors import InvalidFileError
from sctqp.study.analysis import write_report
from sctqp.study.lock import LOCK_FILE, StudyLock, StudyLockedError, study_lock
from sctqp.study.runner import COLUMNS, TrialSpec, quick_grid
from sctqp.study.trials_file import TrialsLog, load_trials

ROOT = Path(__file__).resolve().parents[1]
#: The smallest study the command line runs: the quick grid's 12 cells, 1 user, 1 s trials.
TINY_STUDY = ["study", "--quick", "--users", "1", "--max-time", "1"]


def _env() -> dict[str, str]:
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(ROOT))
    env.pop("PYTHONSTARTUP", None)
    return env


def _sctqp(args: list[str], **kwargs: object) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "sctqp.cli", *args],
        cwd=ROOT,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def _kill_tree(process: subprocess.Popen, extra: list[psutil.Process] = ()) -> None:
    """SIGKILL ``process`` (if still running), its descendants and ``extra``, whatever is still alive."""
    procs = list(extra)
    if process.poll() is None:
        try:
            top = psutil.Process(process.pid)
            procs = [top, *top.children(recursive=True), *procs]
        except psutil.NoSuchProcess:
            pass
    for proc in procs:
        try:
            proc.kill()
        except psutil.NoSuchProcess:
            pass
    process.wait(timeout=10)


def _wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"waited {timeout} s for {what}")
        time.sleep(0.05)


def _fake_row(spec: TrialSpec, time_s: float = 1.0) -> dict[str, str]:
    """A well-formed row of ``spec`` (made-up metrics: the analysis only needs them to be numbers)."""
    row = dict.fromkeys(COLUMNS, "0")
    row.update(
        task=spec.task,
        condition=spec.condition,
        interface=spec.interface,
        severity=spec.severity,
        user_seed=str(spec.user_seed),
        perception_error=repr(spec.perception_error),
        success="1",
        time_s=repr(time_s),
        effort="0.5",
        final_state="",
        states="",
        simulated_s=repr(time_s),
        wall_s="0.1",
        max_time=repr(spec.max_time),
    )
    return row


def _csv_line(row: dict[str, str]) -> str:
    return ",".join(row[column] for column in COLUMNS) + "\r\n"


def _finished_study(folder: Path) -> str:
    """A trials.csv with every trial of the tiny study done; returns its text."""
    folder.mkdir(parents=True, exist_ok=True)
    text = ",".join(COLUMNS) + "\r\n" + "".join(_csv_line(_fake_row(s)) for s in quick_grid(1, 1.0))
    (folder / "trials.csv").write_text(text, newline="")
    return text


def _dead_pid() -> int:
    """The PID of a process that has ended (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait(timeout=30)
    return child.pid


def _holder(folder: Path) -> subprocess.Popen:
    """A process that takes ``folder``'s study lock, says "held" and sleeps."""
    code = (
        "import sys, time\nfrom sctqp.study.lock import StudyLock\n"
        f"StudyLock({str(folder)!r}).acquire()\nprint('held', flush=True)\ntime.sleep(120)\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, env=_env(), stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout.readline().strip() == "held"
    return holder


# --- the lock -------------------------------------------------------------------------------------------


def test_a_lock_held_by_a_live_process_refuses_and_a_killed_holders_lock_is_taken_over(tmp_path):
    holder = _holder(tmp_path)
    try:
        with pytest.raises(StudyLockedError, match=rf"PID {holder.pid} on host {socket.gethostname()}"):
            StudyLock(tmp_path).acquire()
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=10)
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait(timeout=10)
    # the kernel dropped the flock; the file still names the killed holder: taken over, and said so
    lock = StudyLock(tmp_path)
    note = lock.acquire()
    try:
        assert note is not None and f"stale lock of PID {holder.pid}" in note and "gone" in note
        assert f'"pid": {os.getpid()}' in (tmp_path / LOCK_FILE).read_text()
    finally:
        lock.release()
    assert (tmp_path / LOCK_FILE).read_text() == ""  # released: free again, without a note
    again = StudyLock(tmp_path)
    assert again.acquire() is None
    again.release()


def test_a_lock_named_by_another_host_is_refused_with_how_to_clear_it(tmp_path):
    (tmp_path / LOCK_FILE).write_text('{"pid": 4242, "host": "elsewhere.example", "since": "2026-01-01"}')
    with pytest.raises(
        StudyLockedError, match=r"PID 4242 on host elsewhere\.example.*delete .*\.study\.lock"
    ):
        StudyLock(tmp_path).acquire()
    assert "elsewhere.example" in (tmp_path / LOCK_FILE).read_text()  # left as it was


def test_the_lock_is_reentrant_in_one_process(tmp_path):
    with study_lock(tmp_path) as outer, study_lock(tmp_path) as inner:
        assert inner is outer and outer.held
    assert not outer.held


def test_a_stale_lock_is_taken_over_by_the_command_line(tmp_path):
    out = tmp_path / "study"
    text = _finished_study(out)
    pid = _dead_pid()
    lock = f'{{"pid": {pid}, "host": "{socket.gethostname()}", "since": "2026-01-01T00:00:00+00:00"}}'
    (out / LOCK_FILE).write_text(lock)
    run = _sctqp([*TINY_STUDY, "--workers", "1", "--out", str(out)])
    try:
        stdout, stderr = run.communicate(timeout=120)
    finally:
        _kill_tree(run)
    assert run.returncode == 0, stderr
    assert f"took over the stale lock of PID {pid}" in stderr and "Traceback" not in stderr
    assert "0 trials run, 12 already done, of 12" in stdout
    assert (out / "trials.csv").read_bytes() == text.encode() and (out / LOCK_FILE).read_text() == ""


@pytest.mark.slow
def test_a_second_study_into_a_busy_folder_refuses_and_leaves_trials_csv_alone(tmp_path):
    out = tmp_path / "study"
    first = _sctqp([*TINY_STUDY, "--workers", "1", "--out", str(out)])
    second = None
    try:
        _wait_for(lambda: (out / LOCK_FILE).exists() and (out / LOCK_FILE).read_text(), 60, "the lock")
        second = _sctqp([*TINY_STUDY, "--workers", "1", "--out", str(out)])
        _, refused = second.communicate(timeout=60)
        stdout, stderr = first.communicate(timeout=120)
    finally:
        _kill_tree(first)
        if second is not None:
            _kill_tree(second)
    assert second.returncode == 2  # and its message names the first: it held the lock then
    assert refused.count("\n") == 1 and refused.startswith("error: ")
    assert f"in use by another study run (PID {first.pid} on host {socket.gethostname()}, since " in refused
    assert first.returncode == 0, stderr
    assert "12 trials run, 0 already done, of 12" in stdout
    lines = (out / "trials.csv").read_text().splitlines()
    assert lines[0] == ",".join(COLUMNS) and lines.count(lines[0]) == 1 and len(lines) == 13
    checked = load_trials(out / "trials.csv")
    assert len(checked.rows) == 12 and checked.problems == []


# --- no orphans -----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_sigkill_of_a_study_leaves_none_of_its_processes(tmp_path):
    run = _sctqp(["study", "--quick", "--users", "3", "--max-time", "30", "--workers", "2", "--out",
                  str(tmp_path / "study")])  # fmt: skip
    tree: list[psutil.Process] = []
    try:
        parent = psutil.Process(run.pid)

        def workers_started() -> bool:
            names = [" ".join(p.cmdline()) for p in parent.children(recursive=True)]
            return sum("spawn_main" in n for n in names) == 2 and any("resource_tracker" in n for n in names)

        _wait_for(workers_started, 60, "2 workers and the resource tracker")
        _wait_for(lambda: (tmp_path / "study" / "trials.csv").exists(), 60, "trials.csv")
        tree = parent.children(recursive=True)
        run.send_signal(signal.SIGKILL)
        run.wait(timeout=10)
        _, alive = psutil.wait_procs(tree, timeout=5)
        assert alive == [], [" ".join(p.cmdline())[:100] for p in alive]
    finally:
        _kill_tree(run, tree)


# --- trials.csv -----------------------------------------------------------------------------------------


def _damaged(folder: Path) -> None:
    """The finished tiny study, then a second header, a word in a numeric column, a duplicate trial, a row
    of an unknown condition, and an unfinished last line."""
    _finished_study(folder)
    spec = quick_grid(1, 1.0)[0]
    bad = _fake_row(spec)
    bad["time_s"] = "perception_error"
    unknown = _fake_row(spec)
    unknown["condition"] = "C9"
    with (folder / "trials.csv").open("a", newline="") as handle:
        handle.write(",".join(COLUMNS) + "\r\n")  # line 14
        handle.write(_csv_line(bad))  # line 15
        handle.write(_csv_line(_fake_row(spec, time_s=7.0)))  # line 16: trial of line 2 again
        handle.write(_csv_line(unknown))  # line 17
        handle.write(_csv_line(_fake_row(spec))[:40])  # line 18: cut short


def test_load_trials_skips_bad_lines_by_number_and_keeps_the_first_of_a_duplicate(tmp_path):
    _damaged(tmp_path)
    checked = load_trials(tmp_path / "trials.csv")
    assert len(checked.rows) == 12
    assert [number for number, _ in checked.problems] == [14, 15, 16, 17, 18]
    why = dict(checked.problems)
    assert "second header" in why[14] and "time_s 'perception_error' is not a number" in why[15]
    assert "again (first on line 2, which is kept)" in why[16] and "condition 'C9'" in why[17]
    assert "unfinished last line" in why[18]
    assert checked.rows[0]["time_s"] == "1.0"  # the first row of the duplicated trial, not the 7.0 one
    messages = []
    summary = write_report(tmp_path, report=messages.append)
    assert [m.split(": ")[0] for m in messages] == [f"{tmp_path / 'trials.csv'}:{n}" for n in range(14, 19)]
    assert "12 trials" in summary and "5 lines of trials.csv were skipped" in summary
    assert "lines 14, 15, 16, 17, 18" in summary


def test_a_damaged_trials_csv_gives_a_report_and_one_message_per_line_from_the_command_line(tmp_path):
    out = tmp_path / "study"
    _damaged(out)
    run = _sctqp([*TINY_STUDY, "--workers", "1", "--out", str(out)])
    try:
        stdout, stderr = run.communicate(timeout=120)
    finally:
        _kill_tree(run)
    assert run.returncode == 0, stderr
    assert "Traceback" not in stderr and "0 trials run, 12 already done, of 12" in stdout
    assert "cut an unfinished last line (40 bytes" in stderr  # the run cut it before appending
    for number in (14, 15, 16, 17):
        assert f"trials.csv:{number}: skipped: " in stderr
    assert "| T1 | 3axis | moderate | C0 | 1/1 |" in stdout
    assert (out / "summary.md").stat().st_size > 0
    # nothing else was taken away: every line but the cut one is still there
    assert len((out / "trials.csv").read_text().splitlines()) == 17


def test_a_trials_csv_without_one_good_row_is_a_one_line_error(tmp_path):
    out = tmp_path / "study"
    out.mkdir()
    bad = _fake_row(quick_grid(1, 1.0)[0])
    bad["user_seed"] = "x"
    (out / "trials.csv").write_text(",".join(COLUMNS) + "\n" + _csv_line(bad))
    with pytest.raises(InvalidFileError, match="no finished trial"):
        write_report(out, report=lambda line: None)
    (out / "trials.csv").write_text("task,condition\nT1,C0\n")
    run = _sctqp([*TINY_STUDY, "--workers", "1", "--out", str(out)])
    try:
        _, stderr = run.communicate(timeout=60)
    finally:
        _kill_tree(run)
    assert run.returncode == 2 and stderr.count("\n") == 1
    assert stderr.startswith("error: ") and "trials.csv:1 is not a trials.csv header" in stderr
    assert (out / "trials.csv").read_text() == "task,condition\nT1,C0\n"


def test_trials_log_writes_one_header_and_whole_rows(tmp_path):
    path = tmp_path / "trials.csv"
    rows = [_fake_row(spec) for spec in quick_grid(1, 1.0)[:3]]
    with TrialsLog(path) as log:
        log.append(rows[0])
    with TrialsLog(path) as log:  # an existing file: no second header
        log.append(rows[1])
    path.write_bytes(path.read_bytes() + b"T1,C0,3ax")  # a killed writer's fragment
    with TrialsLog(path) as log:
        assert log.dropped == 9
        log.append(rows[2])
    lines = path.read_text().splitlines()
    assert lines == [",".join(COLUMNS), *(_csv_line(r).rstrip() for r in rows)]
    other = tmp_path / "other.csv"
    other.write_text("task,condition,interface\n")
    with pytest.raises(InvalidFileError, match="header is not this version's columns"):
        TrialsLog(other)
    assert other.read_text() == "task,condition,interface\n"
