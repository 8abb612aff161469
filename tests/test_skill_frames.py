"""Skills know their frame (issue 18 item 4): a skill learned from bottle-frame demonstrations says so in the
skill and in its file, ``sctqp view`` and ``sctqp teleop`` anchor it where the scene's bottle stands, a frame
the scene does not have is refused in one line, and ``sctqp record`` writes every skill it records.
"""

from __future__ import annotations

import base64
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hostile_files import rewrite_npz
from typer.testing import CliRunner

from sctqp.cli import app
from sctqp.demos import DemonstrationSet
from sctqp.demos.frames import read_csv_frame
from sctqp.errors import InvalidFileError, InvalidParameterError
from sctqp.skills import Skill, load_skill, save_skill
from sctqp.tasks import get_task
from sctqp.tasks.pick import BOTTLE_NOMINAL_BASE, PREGRASP_OFFSET, load_pick_demonstrations, pick_data_path
from sctqp.templates import anchor_skill

ROOT = Path(__file__).resolve().parents[1]
OLD_FILES = Path(__file__).parent / "data" / "written_by_0.1.0"
#: Where a bottle-frame approach ends in the world: the pre-grasp point above the nominal bottle.
PREGRASP_WORLD = np.add(BOTTLE_NOMINAL_BASE, PREGRASP_OFFSET)


def _run(args: list[object]):
    return CliRunner().invoke(app, [str(a) for a in args])


def _one_line_error(result, pattern: str) -> str:
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert re.search(pattern, lines[0]), lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def bottle_skill() -> Skill:
    """The approach learned from the shipped bottle-frame demonstrations (the file says '# frame: bottle')."""
    demos = load_pick_demonstrations("approach")
    return Skill.learn(demos, rng=np.random.default_rng(0), name="approach", frame="bottle")


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("frames")


@pytest.fixture(scope="module")
def bottle_file(bottle_skill: Skill, folder: Path) -> Path:
    return save_skill(bottle_skill, folder / "approach.npz")


@pytest.fixture(scope="module")
def cup_file(bottle_skill: Skill, folder: Path) -> Path:
    cup = Skill(bottle_skill.kmp.copy(), name="approach", frame="cup")
    return save_skill(cup, folder / "cup.npz")


# ---------------------------------------------------------------- the skill and its file
@pytest.mark.parametrize("frame", ["", "Bottle", "1st", "bottle frame", "a" * 65, None, 3])
def test_a_skill_frame_must_be_a_name(bottle_skill: Skill, frame: object) -> None:
    with pytest.raises(InvalidParameterError, match="frame must be 'world' or an object's name"):
        Skill(bottle_skill.kmp, frame=frame)  # type: ignore[arg-type]


def test_a_skill_saved_in_the_bottle_frame_reloads_with_its_frame(
    bottle_skill: Skill, bottle_file: Path
) -> None:
    assert bottle_skill.frame == "bottle" and "in the 'bottle' frame" in repr(bottle_skill)
    with np.load(bottle_file, allow_pickle=False) as archive:
        assert int(archive["format_version"][0]) == 3 and str(archive["frame"][0]) == "bottle"
    again = load_skill(bottle_file)
    assert again.frame == "bottle"
    np.testing.assert_array_equal(again.cylinder.centers, bottle_skill.cylinder.centers)
    assert load_skill(bottle_file, frame="bottle").frame == "bottle"
    with pytest.raises(InvalidFileError, match=r"approach.npz: a skill in the 'bottle' frame, not in the"):
        load_skill(bottle_file, frame="world")


def test_version_2_files_load_in_the_world_frame_unless_told_otherwise(
    bottle_file: Path, folder: Path
) -> None:
    old = rewrite_npz(bottle_file, folder / "v2.npz", format_version=np.array([2]), frame=None)
    assert load_skill(old).frame == "world"
    assert load_skill(old, frame="bottle").frame == "bottle"
    for name in ("corrected_approach.npz", "lift_with_orientation.npz"):  # written by sctqp 0.1.0
        assert load_skill(OLD_FILES / name).frame == "world"


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        (None, r"missing the frame field \(frame\)"),
        (np.array(["Bottle!"]), r"its frame must be 'world' or an object's name"),
        (np.array([1.0]), r"array 'frame'"),
    ],
)
def test_a_version_3_file_with_a_bad_frame_is_refused_in_one_line(
    bottle_file: Path, folder: Path, change: object, pattern: str
) -> None:
    bad = rewrite_npz(bottle_file, folder / "bad_frame.npz", frame=change)
    with pytest.raises(InvalidFileError, match=pattern) as caught:
        load_skill(bad)
    assert str(caught.value).startswith(str(bad)) and "\n" not in str(caught.value)


def test_anchoring_returns_a_world_skill_at_the_bottle(bottle_skill: Skill) -> None:
    anchored = anchor_skill(bottle_skill, np.eye(3), np.asarray(BOTTLE_NOMINAL_BASE))
    assert anchored.frame == "world"
    task = get_task("T1")
    assert task.frame_names() == ("world", "bottle")
    placed = task.anchored(bottle_skill, "here")
    assert placed.frame == "world"
    np.testing.assert_allclose(placed.cylinder.centers[-1], PREGRASP_WORLD, atol=0.005)
    assert task.anchored(placed, "here") is placed  # a world skill runs as it is
    from sctqp.trials.settings import TrialSettings

    with pytest.raises(InvalidParameterError, match=r"skills\['approach'\] is in the 'bottle' frame; anchor"):
        TrialSettings(
            "T1", "C1", skills={"approach": bottle_skill}
        )  # a trial never runs an object-frame skill as it is
    assert TrialSettings("T1", "C1", skills={"approach": placed}).skills == {"approach": placed}
    cup = Skill(bottle_skill.kmp, name="approach", frame="cup")
    with pytest.raises(InvalidParameterError) as caught:
        task.anchored(cup, "cup.npz")
    assert str(caught.value) == (
        "cup.npz: skill 'approach' is in the frame 'cup', which the scene of task T1 does not have; "
        "allowed frames: world, bottle"
    )


# ---------------------------------------------------------------- demonstration files and sctqp learn
def test_demonstration_csvs_say_their_frame(tmp_path: Path) -> None:
    demos = load_pick_demonstrations("descend")
    assert read_csv_frame(pick_data_path("pick_descend.csv")) == "bottle"  # the shipped recordings say so
    path = demos.save_csv(tmp_path / "d.csv", frame="bottle")
    assert path.read_text().startswith("# frame: bottle\ndemo,t,x,y,z\n")
    assert len(DemonstrationSet.load(path)) == len(demos)
    assert read_csv_frame(demos.save_csv(tmp_path / "plain.csv")) is None
    text = path.read_text()
    (tmp_path / "bom.csv").write_text("\ufeff#  Frame :  bottle \n" + text.split("\n", 1)[1])
    assert read_csv_frame(tmp_path / "bom.csv") == "bottle"
    (tmp_path / "two.csv").write_text("# frame: bottle\n# frame: cup\n" + text)
    with pytest.raises(InvalidFileError, match=r"two.csv: line 2: says frame 'cup' after frame 'bottle'"):
        read_csv_frame(tmp_path / "two.csv")
    (tmp_path / "bad.csv").write_text("# frame: the bottle\n" + text)
    with pytest.raises(InvalidFileError, match=r"bad.csv: line 1: the frame must be 'world' or an object"):
        read_csv_frame(tmp_path / "bad.csv")
    (tmp_path / "late.csv").write_text(text + "# frame: cup\n")  # after the header: a comment like any
    assert read_csv_frame(tmp_path / "late.csv") == "bottle"
    with pytest.raises(InvalidParameterError, match="frame must be"):
        demos.save_csv(tmp_path / "x.csv", frame="Bottle")


def test_learn_carries_the_csv_frame_into_the_skill_and_refuses_a_contradiction(tmp_path: Path) -> None:
    csv = load_pick_demonstrations("lift").save_csv(tmp_path / "lift.csv", decimals=7, frame="bottle")
    result = _run(["learn", csv, "-o", tmp_path / "lift.npz"])
    assert result.exit_code == 0, result.output
    assert "in the bottle frame" in result.stdout
    assert load_skill(tmp_path / "lift.npz").frame == "bottle"
    line = _one_line_error(_run(["learn", csv, "--frame", "world", "-o", tmp_path / "w.npz"]), "--frame")
    assert "'world', but" in line and "says '# frame: bottle'" in line
    _one_line_error(_run(["learn", csv, "--frame", "Bottle!", "-o", tmp_path / "w.npz"]), r"not a frame name")
    assert not (tmp_path / "w.npz").exists()
    npz = load_pick_demonstrations("lift").save_npz(tmp_path / "lift_demos.npz")
    result = _run(["learn", npz, "--frame", "bottle", "-o", tmp_path / "from_npz.npz"])
    assert result.exit_code == 0, result.output
    assert load_skill(tmp_path / "from_npz.npz").frame == "bottle"
    result = _run(["learn", npz, "-o", tmp_path / "world.npz"])
    assert result.exit_code == 0 and load_skill(tmp_path / "world.npz").frame == "world"


# ---------------------------------------------------------------- sctqp view
def _page_objects(page: Path) -> dict[str, np.ndarray]:
    """The page's tube vertices (V, 3) and directrix points (P, 3) and the bottle's centre (1, 3), m in the
    world, decoded from its embedded meshcat commands."""
    import umsgpack

    html = page.read_text()
    found: dict[str, np.ndarray] = {}
    for blob in re.findall(r'base64,([A-Za-z0-9+/=]+)"', html):
        command = umsgpack.unpackb(base64.b64decode(blob))
        path = str(command.get("path"))
        if command["type"] == "set_transform" and path == "/meshcat/environment/bottle":
            found["bottle"] = np.array(command["matrix"]).reshape(4, 4).T[:3, 3][None]
        if command["type"] == "set_object" and (path.endswith("/surface") or "trajectories" in path):
            obj = command["object"]
            assert np.allclose(np.reshape(obj["object"]["matrix"], (4, 4)), np.eye(4))
            data = obj["geometries"][0]["data"]["attributes"]["position"]["array"].data
            key = "tube" if path.endswith("/surface") else "directrix"
            found[key] = np.frombuffer(data, dtype=np.float32).reshape(-1, 3).astype(np.float64)
    return found


def test_view_draws_a_bottle_frame_skill_at_the_bottle(bottle_file: Path, tmp_path: Path) -> None:
    page = tmp_path / "page.html"
    result = _run(["view", bottle_file, "-o", page])
    assert result.exit_code == 0, result.output
    seen = _page_objects(page)
    bottle_top = np.add(seen["bottle"][0], (0.0, 0.0, 0.1))  # the body's centre + half its 20 cm
    np.testing.assert_allclose(bottle_top, np.add(BOTTLE_NOMINAL_BASE, (0.0, 0.0, 0.2)), atol=1e-6)
    directrix = seen["directrix"]
    # the tube ends 10 cm right above the bottle's top, and starts in front of the robot, not at its shoulder
    np.testing.assert_allclose(directrix[-1], np.add(bottle_top, (0.0, 0.0, 0.1)), atol=0.005)
    assert directrix[0][0] > 0.25 and directrix[0][2] > 0.35, directrix[0]
    tube = seen["tube"]
    assert tube[:, 0].min() > 0.2 and tube[:, 0].max() < 0.7, (tube.min(axis=0), tube.max(axis=0))
    assert np.linalg.norm(tube - directrix[-1], axis=1).min() < 0.03


def test_view_refuses_a_frame_the_scene_does_not_have_in_one_line(cup_file: Path, tmp_path: Path) -> None:
    line = _one_line_error(_run(["view", cup_file, "-o", tmp_path / "page.html"]), r"frame 'cup'")
    assert str(cup_file) in line and "allowed frames: world, bottle" in line
    assert not (tmp_path / "page.html").exists()


# ---------------------------------------------------------------- sctqp teleop
def _template(folder: Path, approach: Skill, frame: str = "bottle") -> Path:
    """The pick template (C1) as a file on the recorded skills in ``frame`` (the approach: ``approach``)."""
    from sctqp.tasks.pick import manual_skill, pick_template_spec
    from sctqp.tasks.pick.skills import learn_pick_skills
    from sctqp.templates.files import save_template

    skills = learn_pick_skills(np.random.default_rng(0), ("descend", "lift"))
    files = {f"{name}.npz": Skill(s.kmp, name=name, frame=frame) for name, s in skills.items()}
    files["approach.npz"] = approach
    files["manual.npz"] = manual_skill()
    folder.mkdir(parents=True, exist_ok=True)
    return save_template(folder / "pick.toml", pick_template_spec(user_gripper=True), files)


@pytest.mark.slow
def test_teleop_starts_the_hand_at_the_anchored_skill_and_drives_its_template(
    bottle_skill: Skill, bottle_file: Path, tmp_path: Path
) -> None:
    from sctqp.teleop.session import TeleopSession, load_source, load_template_source

    anchored = get_task("T1").anchored(bottle_skill, "approach")
    start = anchored.kmp.predict_mean([get_task("T1").start_phase])[0]
    session = TeleopSession(load_source(bottle_file))
    assert session.template.active.skill.frame == "world"
    np.testing.assert_allclose(session.arm.ee_position(), start, atol=0.01)
    np.testing.assert_allclose(session.template.active.skill.cylinder.centers[-1], PREGRASP_WORLD, atol=0.005)

    loaded = load_template_source(_template(tmp_path / "t", bottle_skill))
    session = TeleopSession(template=loaded)
    np.testing.assert_allclose(session.arm.ee_position(), start, atol=0.01)
    by_state = {state.name: state.skill for state in session.template.states}
    assert all(skill.frame == "world" for skill in by_state.values())
    assert by_state["descend"] is by_state["grasp"]  # states sharing a skill file share the anchored skill
    np.testing.assert_allclose(by_state["lift"].cylinder.centers[0][2], 0.17, atol=0.01)  # at the grasp point


def test_teleop_refuses_a_skill_or_template_state_in_a_frame_the_task_lacks(
    bottle_skill: Skill, cup_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sctqp.teleop.run import run_teleop

    assert run_teleop(cup_file, view=False, input_device="none", duration=0.1) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and str(cup_file) in error, error
    assert "frame 'cup'" in error and "allowed frames: world, bottle" in error
    template = _template(tmp_path / "t", bottle_skill, frame="cup")
    assert run_teleop(template, view=False, input_device="none", duration=0.1) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1, error
    assert f"{template}: state 'descend' (descend.npz): skill 'descend' is in the frame 'cup'" in error


# ---------------------------------------------------------------- sctqp record
def test_record_writes_every_skill_with_its_frame_and_says_what_it_wrote(tmp_path: Path) -> None:
    out = tmp_path / "rec" / "demos.csv"
    done = subprocess.run(
        [sys.executable, "-m", "sctqp.cli", "record", "--n-demos", "2", "--seed", "3", "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    names = ("approach", "descend", "lift")
    paths = [out.with_name(f"demos_{name}.csv") for name in names]
    assert sorted(p.name for p in out.parent.iterdir()) == sorted(p.name for p in paths)
    lines = done.stdout.splitlines()
    assert lines[0] == "recording 2 demonstrations of approach, descend and lift in MuJoCo ..."
    said = [f"{p}: 2 demonstrations of {n}, in the bottle frame" for p, n in zip(paths, names, strict=True)]
    assert lines[1:] == said
    for path, name in zip(paths, names, strict=True):
        assert read_csv_frame(path) == "bottle"
        assert DemonstrationSet.load(path).names == [f"{name}_00", f"{name}_01"]
    result = _run(["record", "--skill", "lift", "--n-demos", "2", "-o", tmp_path / "one.csv"])
    assert result.exit_code == 0, result.output
    assert [p.name for p in tmp_path.glob("one*.csv")] == ["one_lift.csv"]
    assert f"{tmp_path / 'one_lift.csv'}: 2 demonstrations of lift" in result.stdout
