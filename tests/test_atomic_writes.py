"""Atomic writes of a user's files: a kill, a full disk, a read-only folder or an exception mid-write leaves
the old file byte-identical and no partial or temporary file (real files, real processes, real mounts)."""

from __future__ import annotations

import contextlib
import csv
import os
import random
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import matplotlib.figure
import numpy as np
import pytest

import sctqp
from sctqp.cli.demo import write_report_json
from sctqp.demos import OrientationDemonstrationSet, load_example_demonstrations
from sctqp.demos.atomic import temporary_pattern
from sctqp.demos.fileio import open_for_writing
from sctqp.errors import InvalidFileError
from sctqp.skills import Skill, load_skill, save_skill
from sctqp.study.analysis import write_report
from sctqp.study.plots import figures
from sctqp.tasks.pick import pick_data_path
from sctqp.templates.files import StateSpec, TemplateSpec, save_template
from sctqp.viz import SkillScene
from sctqp.viz.figures import plot_correction_preview, plot_skill

ROOT = Path(sctqp.__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def skill() -> Skill:
    return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), name="approach")


def _snapshot(folder: Path) -> dict[str, bytes]:
    """Every regular file below ``folder`` (relative name -> bytes)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") and p.name.endswith(".tmp"))


@contextlib.contextmanager
def _tmpfs(folder: Path, size: str) -> Iterator[Path]:
    """A tmpfs of ``size`` mounted at ``folder`` (skips the test when mounting is not permitted)."""
    folder.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True, timeout=30
    )
    if done.returncode != 0:
        pytest.skip(f"mounting a tmpfs is not permitted here: {done.stderr.decode().strip()}")
    try:
        yield folder
    finally:
        if subprocess.run(["umount", str(folder)], capture_output=True, timeout=30).returncode != 0:
            subprocess.run(["umount", "-l", str(folder)], capture_output=True, timeout=30)


def _fill(folder: Path) -> None:
    """Fill the filesystem of ``folder`` with a filler file until it is full."""
    with open(folder / "filler", "wb", buffering=0) as f:
        with contextlib.suppress(OSError):
            while True:
                f.write(b"\0" * 4096)
        with contextlib.suppress(OSError):
            while True:
                f.write(b"\0")


# --- the writer itself --------------------------------------------------------------------------------------


def test_an_exception_mid_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "notes.txt"
    target.write_text("the good old content\n")
    for error in (RuntimeError("boom"), KeyboardInterrupt(), OSError(28, "No space left on device")):
        raised = InvalidFileError if isinstance(error, OSError) else type(error)
        with pytest.raises(raised) as info, open_for_writing(target, "text", binary=False) as handle:
            handle.write("half of the new con")
            handle.flush()
            raise error
        assert target.read_text() == "the good old content\n"
        assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
        if raised is InvalidFileError:
            assert str(info.value) == f"{target}: cannot be written (No space left on device)"
    with open_for_writing(target, "text", binary=False) as handle:
        handle.write("new\r\n")
    assert target.read_bytes() == b"new\r\n" and sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_the_existing_checks_keep_their_messages(tmp_path: Path) -> None:
    with pytest.raises(InvalidFileError, match=r"is a directory; give the path of the CSV file to write"):
        open_for_writing(tmp_path, "CSV", binary=False)
    with pytest.raises(InvalidFileError, match=r"cannot be written \(the folder .*missing does not exist\)"):
        open_for_writing(tmp_path / "missing" / "a.csv", "CSV", binary=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(InvalidFileError, match=r"cannot be written \(.*file is not a folder\)"):
        open_for_writing(tmp_path / "file" / "a.csv", "CSV", binary=False)


def test_permission_bits_are_kept_and_a_new_file_gets_the_umask_default(tmp_path: Path) -> None:
    kept = tmp_path / "kept.txt"
    kept.write_text("old")
    kept.chmod(0o640)
    with open_for_writing(kept, "text", binary=False) as handle:
        handle.write("new")
    assert stat.S_IMODE(kept.stat().st_mode) == 0o640 and kept.read_text() == "new"
    previous = os.umask(0o027)
    try:
        with open_for_writing(tmp_path / "fresh.txt", "text", binary=False) as handle:
            handle.write("x")
    finally:
        os.umask(previous)
    assert stat.S_IMODE((tmp_path / "fresh.txt").stat().st_mode) == 0o640


def test_a_symbolic_link_stays_a_link_to_the_rewritten_file(tmp_path: Path) -> None:
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    with open_for_writing(link, "text", binary=False) as handle:
        handle.write("new")
    assert link.is_symlink() and real.read_text() == "new"


_HOLD_A_TEMPORARY = """
import sys, time
from sctqp.demos.fileio import open_for_writing
writer = open_for_writing(sys.argv[1], "skill NPZ", binary=True)
handle = writer.__enter__()
handle.write(b"PK\\x03\\x04 half a skill")
handle.flush()
print(writer.temporary, flush=True)
time.sleep(60)
"""


def test_a_live_writers_temporary_is_kept_and_a_killed_ones_removed_by_the_next_write(tmp_path: Path) -> None:
    target = tmp_path / "s.npz"
    target.write_bytes(b"old")
    (tmp_path / ".s.npz.notours.tmp").write_text("someone else's")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-c", _HOLD_A_TEMPORARY, str(target)], stdout=subprocess.PIPE, env=env, text=True
    )
    try:
        temporary = Path(child.stdout.readline().strip())  # type: ignore[union-attr]
        assert temporary.parent == tmp_path and temporary_pattern(target).fullmatch(temporary.name)
        with open_for_writing(target, "skill NPZ", binary=True) as handle:
            handle.write(b"new while the other writer is alive")
        assert temporary.exists(), "a live writer's temporary was removed"
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
        assert temporary.read_bytes() == b"PK\x03\x04 half a skill"  # the orphan, target untouched by it
        assert target.read_bytes() == b"new while the other writer is alive"
        with open_for_writing(target, "skill NPZ", binary=True) as handle:
            handle.write(b"newer")
        assert not temporary.exists(), "the next write did not remove the orphaned temporary"
        assert target.read_bytes() == b"newer"
        assert sorted(p.name for p in tmp_path.iterdir()) == [".s.npz.notours.tmp", "s.npz"]
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(timeout=10)
        child.stdout.close()  # type: ignore[union-attr]


# --- SIGKILL during `sctqp learn` ---------------------------------------------------------------------------


def _kill_during_write(command: list[str], folder: Path, target: Path, delay: float, env: dict) -> str:
    """Run ``command`` and SIGKILL it ``delay`` s after its write to ``target`` starts (a temporary appears
    or the target changes); return "killed" or "finished" (the write ended before the kill)."""
    before = target.stat()
    pattern = temporary_pattern(target)
    earlier = set(os.listdir(folder))
    child = subprocess.Popen(
        command, cwd=folder, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 120.0
        while child.poll() is None and time.monotonic() < deadline:
            if any(pattern.fullmatch(name) for name in set(os.listdir(folder)) - earlier):
                break
            now = target.stat()
            if (now.st_ino, now.st_size, now.st_mtime_ns) != (
                before.st_ino,
                before.st_size,
                before.st_mtime_ns,
            ):
                break
            time.sleep(0.0002)
        if delay > 0:
            time.sleep(delay)
        if child.poll() is not None:
            return "finished"
        child.send_signal(signal.SIGKILL)
        return "killed"
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(timeout=30)


@pytest.mark.slow
def test_sigkill_during_learn_leaves_the_old_or_the_new_skill(tmp_path: Path) -> None:
    load_example_demonstrations().save_csv(tmp_path / "new.csv")
    (tmp_path / "old.csv").write_bytes((tmp_path / "new.csv").read_bytes())
    command = [sys.executable, "-m", "sctqp.cli", "learn"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([*command, "old.csv", "-o", "old.npz"], cwd=tmp_path, env=env, timeout=300)
    assert run.returncode == 0 and load_skill(tmp_path / "old.npz").name == "old"
    old = (tmp_path / "old.npz").read_bytes()
    target = tmp_path / "s.npz"
    rng = random.Random(19)
    seen: dict[str, int] = {"old": 0, "new": 0, "orphans": 0}
    for run_index in range(24):
        (tmp_path / "s.tmp").write_bytes(old)
        os.replace(tmp_path / "s.tmp", target)
        delay = rng.choice([0.0, rng.uniform(0.0, 0.004), rng.uniform(0.0, 0.02)])
        _kill_during_write([*command, "new.csv", "-o", "s.npz"], tmp_path, target, delay, env)
        name = load_skill(target).name  # raises InvalidFileError for a partial file
        assert name in ("old", "new"), name
        seen[name] += 1
        if name == "old":
            assert target.read_bytes() == old, f"run {run_index}: the old skill was changed"
        left = [p for p in tmp_path.iterdir() if p.name not in ("old.csv", "new.csv", "old.npz", "s.npz")]
        assert all(temporary_pattern(target).fullmatch(p.name) for p in left), left
        assert len(left) <= 1, left  # an orphan of this run only: the run's write removed the earlier ones
        seen["orphans"] += len(left)
    assert seen["old"] > 0 and seen["new"] > 0, seen
    run = subprocess.run([*command, "new.csv", "-o", "s.npz"], cwd=tmp_path, env=env, timeout=300)
    assert run.returncode == 0 and load_skill(target).name == "new"
    assert _temporaries(tmp_path) == [], "a complete write left an orphaned temporary"
    print(f"after 24 kills: {seen}")


# --- full disk, read-only folder ----------------------------------------------------------------------------


def test_a_full_disk_keeps_the_old_skill_and_names_the_file(tmp_path: Path, skill: Skill) -> None:
    with _tmpfs(tmp_path / "disk", "64k") as disk:
        target = save_skill(skill, disk / "s.npz")
        old = target.read_bytes()
        demos = load_example_demonstrations()
        (disk / "demos.npz").write_bytes(b"a small good file")
        before = _snapshot(disk)
        with pytest.raises(InvalidFileError) as info:
            demos.save_npz(disk / "demos.npz")  # larger than the 46 KB left
        assert str(info.value).startswith(f"{disk / 'demos.npz'}: cannot be written (No space left")
        assert _snapshot(disk) == before
        _fill(disk)
        with pytest.raises(
            InvalidFileError, match=rf"^{target}: cannot be written \(No space left on device\)$"
        ):
            save_skill(skill, target)
        assert target.read_bytes() == old and _temporaries(disk) == []
        assert load_skill(target).name == "approach"


def test_a_read_only_folder_keeps_the_old_file_and_names_it(tmp_path: Path, skill: Skill) -> None:
    with _tmpfs(tmp_path / "disk", "1m") as disk:
        target = save_skill(skill, disk / "s.npz")
        before = _snapshot(disk)
        done = subprocess.run(["mount", "-o", "remount,ro", str(disk)], capture_output=True, timeout=30)
        if done.returncode != 0:
            pytest.skip(f"remounting read-only is not permitted here: {done.stderr.decode().strip()}")
        with pytest.raises(
            InvalidFileError, match=rf"^{target}: cannot be written \(Read-only file system\)$"
        ):
            save_skill(skill, target)
        assert _snapshot(disk) == before


# --- every writer -------------------------------------------------------------------------------------------


def _study_rows() -> list[dict[str, str]]:
    rows = []
    for seed in range(3):
        for severity in ("moderate", "severe"):
            for condition in ("C0", "C2"):
                rows.append(
                    {
                        "task": "T1", "condition": condition, "interface": "2axis", "severity": severity,
                        "user_seed": str(seed), "perception_error": "0.0", "success": str(seed % 2),
                        "time_s": str(5.0 + seed), "effort": str(3.0 + seed), "mode_switches": "2",
                        "collisions": "0", "deadlock": "0", "touched_box": "0", "peak_bottle_force": "9.0",
                        "time_on_wall": "0.5", "depth_beyond_wall": "0.0", "simulated_s": "10", "wall_s": "1",
                    }
                )  # fmt: skip
    return rows


def _write_trials(folder: Path) -> None:
    from sctqp.study.runner import COLUMNS

    defaults = {"path_length": "0.5", "longest_state_s": "3.0", "lift": "0.1", "tilt_deg": "1.0"}
    defaults |= {"final_state": "hold", "states": "approach>hold", "corrections": "0", "fallbacks": "0"}
    rows = [
        {column: row.get(column, defaults.get(column, "60.0")) for column in COLUMNS} for row in _study_rows()
    ]
    with open(folder / "trials.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(COLUMNS))
        writer.writeheader()
        writer.writerows(rows)


def _writers(skill: Skill) -> dict[str, Callable[[Path], object]]:
    """Each writer of a user's file, as (folder) -> writes its files into folder."""
    demos = load_example_demonstrations()
    orientations = OrientationDemonstrationSet.load_csv(pick_data_path("pick_descend_orientations.csv"))
    spec = TemplateSpec("a", (StateSpec("a", "s.npz", {"type": "linear", "max_speed": 0.08}),))
    mean, covariance = skill.kmp.predict(skill.phases)

    def scene_page(folder: Path) -> None:
        scene = SkillScene()
        scene.add_point("goal", np.zeros(3))
        scene.save_html(folder / "scene.html")

    def report(folder: Path) -> None:
        _write_trials(folder)
        write_report(folder)

    return {
        "skill": lambda folder: save_skill(skill, folder / "s.npz"),
        "demonstrations npz": lambda folder: demos.save_npz(folder / "demos.npz"),
        "demonstrations csv": lambda folder: demos.save_csv(folder / "demos.csv"),
        "orientation csv": lambda folder: orientations.save_csv(folder / "orientations.csv"),
        "template and its skill": lambda folder: save_template(folder / "t.toml", spec, {"s.npz": skill}),
        "skill figure": lambda folder: plot_skill(
            folder / "skill.png", demos, skill.phases, mean, covariance, skill.cylinder
        ),
        "correction figure": lambda folder: plot_correction_preview(folder / "preview.svg", skill, 0.2, 0.4),
        "study figures": lambda folder: figures(_study_rows(), folder),
        "study reports": report,
        "meshcat page": scene_page,
        "demo report.json": lambda folder: write_report_json(folder / "report.json", {"runs": {"a": 1.0}}),
    }


WRITERS = [
    "skill",
    "demonstrations npz",
    "demonstrations csv",
    "orientation csv",
    "template and its skill",
    "skill figure",
    "correction figure",
    "study figures",
    "study reports",
    "meshcat page",
    "demo report.json",
]


@pytest.mark.parametrize("writer", WRITERS)
def test_every_writer_on_a_full_disk_keeps_the_old_files(writer: str, tmp_path: Path, skill: Skill) -> None:
    write = _writers(skill)[writer]
    with _tmpfs(tmp_path / "disk", "8m") as disk:
        write(disk)
        before = _snapshot(disk)
        assert before, "the writer wrote nothing"
        _fill(disk)
        with pytest.raises(
            InvalidFileError, match=rf"^{disk}/\S+: cannot be written \(No space left on device\)$"
        ):
            write(disk)
        after = _snapshot(disk)
        del after["filler"]
        assert after == before and _temporaries(disk) == []


class _Interrupted(Exception):
    """Raised by a patched producer half-way through its output."""


def _half_then_raise(error: BaseException) -> Callable[..., None]:
    def produce(file: object, *args: object, **kwargs: object) -> None:
        file.write(b"PK\x03\x04 half of the new bytes")  # type: ignore[attr-defined]
        file.flush()  # type: ignore[attr-defined]
        raise error

    return produce


@pytest.mark.parametrize(
    "error", [_Interrupted("producer failed"), KeyboardInterrupt()], ids=["error", "ctrl-c"]
)
@pytest.mark.parametrize("writer", ["skill", "demonstrations npz", "template and its skill"])
def test_an_npz_producer_raising_mid_write_leaves_the_old_files(
    writer: str, error: BaseException, tmp_path: Path, skill: Skill, monkeypatch: pytest.MonkeyPatch
) -> None:
    write = _writers(skill)[writer]
    write(tmp_path)
    before = _snapshot(tmp_path)
    monkeypatch.setattr(np, "savez", _half_then_raise(error))
    with pytest.raises(type(error)):
        write(tmp_path)
    assert _snapshot(tmp_path) == before and _temporaries(tmp_path) == []


@pytest.mark.parametrize("writer", ["skill figure", "correction figure", "study figures", "study reports"])
def test_a_figure_raising_mid_write_leaves_the_old_files(
    writer: str, tmp_path: Path, skill: Skill, monkeypatch: pytest.MonkeyPatch
) -> None:
    write = _writers(skill)[writer]
    write(tmp_path)
    before = _snapshot(tmp_path)
    produce = _half_then_raise(_Interrupted("savefig failed"))
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda figure, file, **_: produce(file))
    with pytest.raises(_Interrupted):
        write(tmp_path)
    assert _snapshot(tmp_path) == before and _temporaries(tmp_path) == []
