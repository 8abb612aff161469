"""The package's layers: moved modules and names keep working for one release (with a DeprecationWarning),
files written by sctqp 0.1.0 still load to the same predictions, tasks are found by the registry."""

from __future__ import annotations

import importlib
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
import tomllib

import sctqp
from sctqp.errors import InvalidParameterError
from sctqp.skills import Skill, load_skill, save_skill
from sctqp.tasks import Task, get_task, registry, task_names
from sctqp.templates.files import load_template, template_to_toml

OLD_FILES = Path(__file__).parent / "data" / "written_by_0.1.0"
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("old", "new"), sorted(sctqp.MOVED_MODULES.items()))
def test_a_moved_module_imports_under_its_old_name_with_a_warning(old: str, new: str) -> None:
    code = textwrap.dedent(
        f"""
        import warnings, importlib
        warnings.simplefilter("error")
        try:
            importlib.import_module({old!r})
        except DeprecationWarning as warning:
            assert {new!r} in str(warning), warning
        else:
            raise SystemExit("no DeprecationWarning")
        warnings.simplefilter("ignore")
        assert importlib.import_module({old!r}) is importlib.import_module({new!r})
        """
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=120)


@pytest.mark.parametrize(
    ("module", "name", "new"),
    [
        ("sctqp.sim.scenarios", "build_pick_states", "sctqp.tasks.pick"),
        ("sctqp.sim.scenarios", "BOTTLE_NOMINAL_BASE", "sctqp.tasks.pick"),
        ("sctqp.study.tasks", "sample_task", "sctqp.tasks.pick"),
        ("sctqp.study.trial", "pick_skills", "sctqp.tasks.pick"),
        ("sctqp.sim.users", "PersonViewUser", "sctqp.trials.view"),
    ],
)
def test_a_moved_name_reads_from_its_old_module_with_a_warning(module: str, name: str, new: str) -> None:
    old = importlib.import_module(module)
    with pytest.warns(DeprecationWarning, match=f"use {new}.{name}"):
        value = getattr(old, name)
    assert value is getattr(importlib.import_module(new), name)
    with pytest.raises(AttributeError, match="no attribute"):
        old.no_such_name  # noqa: B018


def test_study_tasks_keeps_its_task_names_without_a_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from sctqp.study.tasks import TASKS
    assert TASKS == ("T1", "T2", "T3")


def test_skill_save_and_load_methods_still_work_with_a_warning(tmp_path: Path) -> None:
    skill = load_skill(OLD_FILES / "corrected_approach.npz")
    with pytest.warns(DeprecationWarning, match="save_skill"):
        path = skill.save(tmp_path / "s.npz")  # type: ignore[attr-defined]
    with pytest.warns(DeprecationWarning, match="load_skill"):
        again = Skill.load(path)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(again.cylinder.centers, skill.cylinder.centers)


@pytest.fixture
def one_blas_thread():
    """The files were written with one BLAS thread; more threads round the last bits differently."""
    from threadpoolctl import ThreadpoolController

    with ThreadpoolController().limit(limits=1, user_api="blas"):
        yield


@pytest.mark.usefixtures("one_blas_thread")
def test_skill_files_written_by_0_1_0_load_to_the_same_predictions(tmp_path: Path) -> None:
    expected = np.load(OLD_FILES / "expected.npz")
    phases = expected["phases"]
    corrected = load_skill(OLD_FILES / "corrected_approach.npz")
    np.testing.assert_array_equal(corrected.kmp.predict_mean(phases), expected["corrected_mean"])
    np.testing.assert_array_equal(corrected.kmp.predict_covariance(phases), expected["corrected_covariance"])
    np.testing.assert_array_equal(corrected.cylinder.centers, expected["corrected_centers"])
    lift = load_skill(OLD_FILES / "lift_with_orientation.npz")
    np.testing.assert_array_equal(lift.kmp.predict_mean(phases), expected["lift_mean"])
    assert lift.orientation is not None
    rotations = []
    for phase in phases:
        out = np.zeros((3, 3))
        angle = lift.orientation.orientation_at(float(phase), out)
        rotations.append(np.concatenate([out.ravel(), [angle]]))
    np.testing.assert_array_equal(np.array(rotations), expected["lift_orientation"])
    # and the current writer writes them back to the same predictions
    again = load_skill(save_skill(corrected, tmp_path / "again.npz"))
    np.testing.assert_array_equal(again.kmp.predict_mean(phases), expected["corrected_mean"])


def test_a_template_written_by_0_1_0_loads_and_is_written_back_as_the_same_document() -> None:
    path = OLD_FILES / "pick" / "pick.toml"
    loaded = load_template(path)
    assert loaded.template.state_names == [
        "approach",
        "descend",
        "grasp",
        "lift",
        "hold",
        "release",
        "manual",
    ]
    assert loaded.skills["grasp"] is loaded.skills["descend"]  # states naming one file share its skill
    written = tomllib.loads(template_to_toml(loaded.spec))
    assert written == tomllib.loads(path.read_text())


def test_the_pick_template_file_matches_the_template_the_study_builds() -> None:
    from sctqp.tasks.pick import build_pick_states, pick_skills, pick_template_spec

    spec = pick_template_spec()
    # the file of 0.1.0, but for its time-outs: since 2026-12-22 they count only time the user pushes
    # without progress (``stalled_for``, docs/decisions/0111-idle-time-is-not-failure.md)
    old = (OLD_FILES / "pick" / "pick.toml").read_text()
    old = old.replace("time_in_state = 9.0", "stalled_for = 9.0")
    old = old.replace('"time-out: the user takes over"', '"no progress for a while: the user takes over"')
    old = old.replace(
        '"time-out with the object held: hold it"', '"no progress with the object held: hold it"'
    )
    # and since decision 0112 approach maps a push near the path onto it (frame "path")
    written = tomllib.loads(old)
    for state in written["states"]:
        if state["name"] == "approach":
            state["mapping"]["frame"] = "path"
    assert tomllib.loads(template_to_toml(spec)) == written
    template = build_pick_states(pick_skills(0), user_gripper=False)
    assert template.state_names == [state.name for state in spec.states]
    for state, written in zip(template.states, spec.states, strict=True):
        assert [t.target for t in state.transitions] == [t.target for t in written.transitions]
        assert (state.gripper, state.back, state.holds, state.user_gripper) == (
            written.gripper,
            written.back,
            written.holds,
            written.user_gripper,
        )


def test_the_registry_finds_the_pick_tasks_and_names_them_in_its_error() -> None:
    assert task_names() == ("T1", "T2", "T3")
    t3 = get_task("T3")
    assert isinstance(t3, Task) and t3.scene == "scene_box" and t3.time_limit == 60.0
    with pytest.raises(InvalidParameterError, match=r"one of \('T1', 'T2', 'T3'\)"):
        get_task("T9")


def test_a_new_task_is_a_new_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sctqp.tasks

    folder = tmp_path / "reach"
    folder.mkdir()
    (folder / "__init__.py").write_text(
        textwrap.dedent(
            """
            from sctqp.tasks.pick import tasks as pick
            from sctqp.tasks.task import Task

            TASKS = (
                Task(
                    name="R1",
                    description="the pick's T1 under another name",
                    scene="scene",
                    time_limit=5.0,
                    sample=pick.sampler("T1"),
                    place=pick.place_objects,
                    skills=pick.anchored_skills,
                    template=pick.pick_template,
                    monitor=pick.PickMonitor,
                ),
            )
            """
        )
    )
    monkeypatch.setattr(sctqp.tasks, "__path__", [*sctqp.tasks.__path__, str(tmp_path)])
    monkeypatch.delitem(sys.modules, "sctqp.tasks.reach", raising=False)
    registry._catalogue.cache_clear()
    try:
        assert task_names() == ("R1", "T1", "T2", "T3")
        assert get_task("R1").time_limit == 5.0
    finally:
        registry._catalogue.cache_clear()
    assert "R1" not in task_names() or str(tmp_path) in sctqp.tasks.__path__


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [("scene", "kitchen", "scene must be"), ("time_limit", 0.0, "time_limit"), ("sample", None, "callable")],
)
def test_a_task_declaration_is_checked(field: str, value: object, message: str) -> None:
    import dataclasses

    with pytest.raises(InvalidParameterError, match=message):
        dataclasses.replace(get_task("T1"), **{field: value})
