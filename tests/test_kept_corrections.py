"""Corrections that last (sctqp.trials.kept_corrections) and the study's C3b: a C3 trial's corrected skills
are kept as files with a record of their room, base and corrections, give the same tube when read back, and
are what the second trial in the same room runs on."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sctqp.errors import InvalidParameterError
from sctqp.study.runner import TrialSpec, kept_from_first_trial, run_spec
from sctqp.trials.kept_corrections import KEPT_FILE, corrected_skills, keep_corrections, load_kept_corrections
from sctqp.trials.settings import TrialSettings
from sctqp.trials.trial import Trial
from sctqp.trials.view import PersonView, UserOutput

ON_PATH_SEED = 14  # a T3 room whose column stands on the approach path (tests/test_study_tasks.py)


def _corrected_trial() -> Trial:
    """C3 on T3: the person turns the correction on at 0.2 s, pushes up for 1 s and turns it off."""
    trial = Trial(TrialSettings(task="T3", condition="C3", seed=ON_PATH_SEED, max_time=2.0))

    def user(view: PersonView) -> UserOutput:
        tick = round(view.time * 100)
        up = np.array([0.0, 0.0, 1.0])
        if tick in (20, 120):
            return UserOutput(up, frozenset({"correct"}))
        return UserOutput(up if 20 < tick < 120 else np.zeros(3))

    while not trial.done:
        trial.tick(user)
    return trial


@pytest.fixture(scope="module")
def corrected() -> Trial:
    return _corrected_trial()


def test_a_kept_correction_reads_back_to_the_same_tube(corrected: Trial, tmp_path: Path) -> None:
    skills = corrected_skills(corrected)
    assert set(skills) == {"approach"}
    files = keep_corrections(corrected, tmp_path)
    assert [f.name for f in files] == ["approach.npz"]
    record = json.loads((tmp_path / KEPT_FILE).read_text())
    assert record["room"] == {"task": "T3", "seed": ON_PATH_SEED, "arm": "panda"}
    entry = record["skills"]["approach"]
    assert len(entry["corrections"]) >= 1 and entry["corrections"][0]["amount_m"][2] > 0.0  # pushed up
    loaded = load_kept_corrections(tmp_path, ("T3", ON_PATH_SEED, "panda"))
    before, after = skills["approach"].cylinder, loaded["approach"].cylinder
    np.testing.assert_allclose(after.centers, before.centers, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(after.section_boundaries(), before.section_boundaries(), rtol=0.0, atol=1e-9)
    assert loaded["approach"].frame == "world"


def test_kept_corrections_are_refused_in_another_room_or_with_another_base(
    corrected: Trial, tmp_path: Path
) -> None:
    keep_corrections(corrected, tmp_path)
    with pytest.raises(InvalidParameterError, match="room"):
        load_kept_corrections(tmp_path, ("T3", ON_PATH_SEED + 1, "panda"))
    record = json.loads((tmp_path / KEPT_FILE).read_text())
    record["skills"]["approach"]["base_digest"] = "0" * 16
    (tmp_path / KEPT_FILE).write_text(json.dumps(record))
    with pytest.raises(InvalidParameterError, match="base skill"):
        load_kept_corrections(tmp_path, ("T3", ON_PATH_SEED, "panda"))
    with pytest.raises(InvalidParameterError, match=r"no kept\.json"):
        load_kept_corrections(tmp_path / "empty", ("T3", ON_PATH_SEED, "panda"))
    plain = Trial(TrialSettings(task="T3", condition="C2", seed=ON_PATH_SEED, max_time=0.1))
    with pytest.raises(InvalidParameterError, match="nothing to keep"):
        keep_corrections(plain, tmp_path / "none")


def test_the_second_trial_runs_on_the_corrected_skills(corrected: Trial, tmp_path: Path) -> None:
    keep_corrections(corrected, tmp_path)
    kept = load_kept_corrections(tmp_path, ("T3", ON_PATH_SEED, "panda"))
    second = Trial(TrialSettings(task="T3", condition="C3b", seed=ON_PATH_SEED, max_time=0.1, skills=kept))
    np.testing.assert_allclose(
        second.world.skills["approach"].cylinder.centers,
        corrected.world.skills["approach"].cylinder.centers,
        atol=1e-9,
    )
    assert second.condition.corrects  # the correction mode is still there


@pytest.mark.slow
def test_c3b_runs_the_second_trial_on_what_the_first_one_kept() -> None:
    """The study's C3b: the same simulated person's C3 trial first (it corrects the approach over the
    column), then a second trial on the kept skills, measured; the pair repeats to the last digit."""
    first_spec = TrialSpec("T3", "C3", "3axis", "none", ON_PATH_SEED, 0.0, 60.0)
    kept = kept_from_first_trial(first_spec)
    assert kept is not None and "approach" in kept
    learned = Trial(TrialSettings(task="T3", condition="C3", seed=ON_PATH_SEED, max_time=0.1))
    moved = np.abs(kept["approach"].cylinder.centers - learned.world.skills["approach"].cylinder.centers)
    assert moved.max() > 0.02  # the kept approach is not the learned one
    spec = TrialSpec("T3", "C3b", "3axis", "none", ON_PATH_SEED, 0.0, 60.0)
    row = run_spec(spec)
    again = run_spec(spec)
    assert row["condition"] == "C3b"
    row.pop("wall_s"), again.pop("wall_s")
    assert row == again
