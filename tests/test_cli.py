"""The command line: every bad file and argument gives one line on stderr and exit code 2, never a traceback.

Checked before any long work (no folder created, nothing written); ``--version``; ``--help`` names the CSV
format and the files each command writes; learn -> skill file -> view, record. The closed-loop run of
``sctqp demo``: tests/test_viz_and_cli.py; the page in a browser: tests/test_browser.py.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hostile_files import BAD_FILES, bad_file, unwritable_folder
from typer.testing import CliRunner

import sctqp
from sctqp.cli import DEMO_FILES, MAX_DURATION_S, MIN_DURATION_S, app
from sctqp.demos import DemonstrationSet, load_example_demonstrations

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str]):
    return CliRunner().invoke(app, [str(a) for a in args])


def _assert_one_line_error(result, pattern: str) -> str:
    """Exit code 2, exactly one line on stderr starting with 'error: ' and matching pattern, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: "), lines[0]
    assert re.search(pattern, lines[0]), lines[0]
    assert "Traceback" not in result.output
    return lines[0]


@pytest.fixture(scope="module")
def demos_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("demos") / "demos.csv"
    load_example_demonstrations().save_csv(path)
    return path


@pytest.mark.parametrize("kind", list(BAD_FILES))
def test_learn_with_a_bad_file(kind: str, tmp_path: Path) -> None:
    path = bad_file(kind, tmp_path)
    figure = tmp_path / "figure.png"
    line = _assert_one_line_error(_run(["learn", path, "--out", figure]), BAD_FILES[kind])
    assert str(path) in line
    assert not figure.exists()


def test_learn_with_bad_demonstrations_content(tmp_path: Path) -> None:
    single = tmp_path / "single.csv"
    DemonstrationSet.from_arrays([np.zeros((3, 3)) + np.arange(3.0)[:, None]], rate=10.0).save_csv(single)
    _assert_one_line_error(_run(["learn", single, "--out", tmp_path / "f.png"]), "at least 2")
    nan = tmp_path / "nan.csv"
    nan.write_text("demo,t,x,y,z\na,0.0,0.1,0.2,nan\na,0.1,0.1,0.2,0.3\n")
    _assert_one_line_error(_run(["learn", nan, "--out", tmp_path / "f.png"]), r"nan.csv: .*NaN")


@pytest.mark.parametrize(
    ("options", "pattern"),
    [
        (["--seed", "-1"], r"'--seed': -1 is not allowed; give an integer from 0"),
        (["--seed", "abc"], r"'--seed'"),
        (["--seed", str(2**64)], r"'--seed'"),
        (["--out", "{tmp}/figure.jpg"], r"must end with .npz, .png, .pdf, .svg"),
        (["-o", "{tmp}/skill.npz", "--figure", "{tmp}/f.jpg"], r"'--figure'.*must end with .png, .pdf, .svg"),
        (["--out", "{tmp}/a_file/figure.png"], r"a_file is a file, not a folder"),
        (["--bogus"], r"No such option: --bogus"),
    ],
)
def test_learn_with_bad_options(options: list[str], pattern: str, tmp_path: Path, demos_csv: Path) -> None:
    (tmp_path / "a_file").write_text("x")
    options = [o.replace("{tmp}", str(tmp_path)) for o in options]
    _assert_one_line_error(_run(["learn", demos_csv, *options]), pattern)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # nothing written


def test_learn_out_directory_is_refused_and_nothing_is_written_beside_it(
    tmp_path: Path, demos_csv: Path
) -> None:
    folder = tmp_path / "figures"
    folder.mkdir()
    _assert_one_line_error(
        _run(["learn", demos_csv, "--out", folder]), r"figures is a directory; give a file name"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figures"] and not any(folder.iterdir())


def test_learn_out_unwritable(tmp_path: Path, demos_csv: Path) -> None:
    target = unwritable_folder(tmp_path) / "sub" / "figure.png"
    _assert_one_line_error(_run(["learn", demos_csv, "--out", target]), r"cannot be written: no permission")


def test_learn_missing_argument() -> None:
    _assert_one_line_error(_run(["learn"]), r"Missing argument")


@pytest.mark.slow
def test_learn_reads_upper_case_npz_and_a_csv_with_a_byte_order_mark(tmp_path: Path, demos_csv: Path) -> None:
    npz = load_example_demonstrations().save_npz(tmp_path / "demos.NPZ")
    result = _run(["learn", npz, "--out", tmp_path / "from_npz.PNG"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "from_npz.PNG").read_bytes()[:4] == b"\x89PNG"
    excel = tmp_path / "excel.csv"
    excel.write_bytes(b"\xef\xbb\xbf" + demos_csv.read_bytes().replace(b"\n", b"\r\n"))
    result = _run(["learn", excel, "--out", tmp_path / "nested" / "from_excel.svg"])
    assert result.exit_code == 0, result.output
    assert b"<svg" in (tmp_path / "nested" / "from_excel.svg").read_bytes()[:500]


@pytest.mark.parametrize(
    ("options", "pattern"),
    [
        (["--duration", "0.0001"], rf"'--duration': 0.0001 s is not allowed; give {MIN_DURATION_S:g} to"),
        (["--duration", "0"], r"'--duration'"),
        (["--duration", "-3"], r"'--duration'"),
        (["--duration", "nan"], r"'--duration'"),
        (["--duration", "1e9"], rf"to {MAX_DURATION_S:g} s"),
        (["--duration", "abc"], r"'--duration'"),
        (["--seed", "-1"], r"'--seed': -1 is not allowed"),
        (["--out", "{tmp}/a_file"], r"a_file is a file; give a folder"),
        (["--out", "{tmp}/a_file/below"], r"a_file is a file, not a folder"),
        (["--out", "{tmp}/occupied"], r"occupied/skill.png is a directory"),
        (["extra"], r"unexpected extra argument"),
    ],
)
def test_demo_with_bad_options(options: list[str], pattern: str, tmp_path: Path) -> None:
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "occupied" / "skill.png").mkdir(parents=True)
    options = [o.replace("{tmp}", str(tmp_path)) for o in options]
    if "--out" not in options:
        options += ["--out", str(tmp_path / "never_created")]
    _assert_one_line_error(_run(["demo", *options]), pattern)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "occupied"]  # checked before any work


def test_demo_out_unwritable(tmp_path: Path) -> None:
    target = unwritable_folder(tmp_path) / "demo_output"
    _assert_one_line_error(_run(["demo", "--out", target]), r"cannot be written: no permission")


def test_unknown_command() -> None:
    _assert_one_line_error(_run(["bogus"]), r"No such command 'bogus'")


def test_version() -> None:
    result = _run(["--version"])
    assert result.exit_code == 0 and result.stdout.strip() == f"sctqp {sctqp.__version__}"


def test_help_names_the_csv_format_and_every_file_written() -> None:
    learn = _run(["learn", "--help"])
    assert learn.exit_code == 0
    text = " ".join(learn.stdout.split())
    assert "demo,t,x,y,z" in text and "time stamp in s" in text and "position in m" in text
    assert "Writes: the skill file at --out (.npz" in text and "the figure (KMP mean, covariance" in text
    demo = _run(["demo", "--help"])
    assert demo.exit_code == 0
    text = " ".join(demo.stdout.replace("│", " ").split())
    for name in (*DEMO_FILES, "rollout_<user>.png"):
        assert name in text, name
    from sctqp.sim.scenarios import scripted_users

    for user in scripted_users(np.random.default_rng(0)):
        assert user in text, user


def test_real_entry_point_prints_one_line_and_no_traceback(tmp_path: Path) -> None:
    junk = tmp_path / "junk.npz"
    junk.write_text("not an archive\n")
    for args, pattern in (
        (["learn", str(junk), "--out", str(tmp_path / "f.png")], r"junk.npz: not an NPZ"),
        (["demo", "--seed", "-1"], r"'--seed'"),
    ):
        done = subprocess.run(
            [sys.executable, "-m", "sctqp.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 2, done.stderr
        lines = done.stderr.splitlines()
        assert len(lines) == 1 and re.search(pattern, lines[0]), done.stderr
    done = subprocess.run(
        [sys.executable, "-m", "sctqp.cli", "--version"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0 and done.stdout.strip() == f"sctqp {sctqp.__version__}"


COMMANDS = ("learn", "view", "record", "teleop", "demo", "study")


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_help_names_what_it_writes(command: str) -> None:
    result = _run([command, "--help"])
    assert result.exit_code == 0, result.output
    text = " ".join(result.stdout.replace("│", " ").split())
    assert re.search(r"\bWrites\b", text), text


@pytest.mark.slow
def test_learn_writes_a_skill_file_identical_to_the_learned_skill(tmp_path: Path, demos_csv: Path) -> None:
    from sctqp.skills import Skill, load_skill

    result = _run(
        [
            "learn",
            demos_csv,
            "-o",
            tmp_path / "out" / "skill.npz",
            "--figure",
            tmp_path / "f.svg",
            "--seed",
            4,
        ]
    )
    assert result.exit_code == 0, result.output
    assert b"<svg" in (tmp_path / "f.svg").read_bytes()[:500]
    loaded = load_skill(tmp_path / "out" / "skill.npz")
    learned = Skill.learn(DemonstrationSet.load(demos_csv), rng=np.random.default_rng(4))
    phases = np.linspace(0.0, 1.0, 51)
    np.testing.assert_array_equal(loaded.kmp.predict_mean(phases), learned.kmp.predict_mean(phases))
    np.testing.assert_array_equal(loaded.cylinder.whitenings, learned.cylinder.whitenings)
    assert loaded.name == "demos"


@pytest.fixture(scope="module")
def skill_npz(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sctqp.skills import Skill, save_skill

    skill = Skill.learn(
        load_example_demonstrations(), rng=np.random.default_rng(0), n_sections=60, name="approach"
    )
    return save_skill(skill, tmp_path_factory.mktemp("skill") / "approach.npz")


@pytest.mark.slow
def test_view_writes_a_self_contained_page_of_the_skill_in_the_scene(tmp_path: Path, skill_npz: Path) -> None:
    page = tmp_path / "pages" / "view.html"
    result = _run(["view", skill_npz, "-o", page])
    assert result.exit_code == 0, result.output
    html = page.read_text()
    paths = _decoded_paths(html)
    assert {"/meshcat/cylinders/approach/surface", "/meshcat/trajectories/approach_directrix"} <= paths
    for path in ("/meshcat/environment/table_top", "/meshcat/environment/bottle", "/meshcat/robot"):
        assert any(p.startswith(path) for p in paths), path
    assert re.findall(r"https?://[^\s\"']+", html) == ["http://www.w3.org/1999/xhtml"] * len(
        re.findall(r"https?://", html)
    )


def _decoded_paths(html: str) -> set[str]:
    """The scene paths named in the page's embedded meshcat commands."""
    import base64

    paths = set()
    for blob in re.findall(r"base64,([A-Za-z0-9+/=]+)", html):
        paths.update(m.decode() for m in re.findall(rb"/meshcat/[A-Za-z0-9_/.-]+", base64.b64decode(blob)))
    return paths


@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        (
            ["view", "{tmp}/skill.csv"],
            r"skill.csv must end with .npz \(a skill file from sctqp learn\) or .toml",
        ),
        (["view", "{tmp}/none.npz", "-o", "{tmp}/v.html"], r"none.npz: no such file"),
        (["view", "{tmp}/junk.npz", "-o", "{tmp}/v.html"], r"junk.npz: not an NPZ \(zip\) archive"),
        (["view", "{tmp}/demos.npz", "-o", "{tmp}/v.html"], r"demos.npz: not a sctqp-skill file"),
        (["view", "{tmp}/junk.toml", "-o", "{tmp}/v.html"], r"junk.toml: not valid TOML"),
        (["view", "{skill}", "-o", "{tmp}/v.png"], r"'--out'.*must end with .html"),
        (["view"], r"Missing argument 'SKILL_OR_TEMPLATE'"),
        (["record", "-o", "{tmp}/d.txt"], r"'--out'.*must end with .csv"),
        (["record", "--skill", "juggle", "-o", "{tmp}/d.csv"], r"'--skill': 'juggle' is not one of approach"),
        (["record", "--n-demos", "1", "-o", "{tmp}/d.csv"], r"'--n-demos': 1 is not allowed; give 2 to 100"),
        (["record", "--seed", "-2", "-o", "{tmp}/d.csv"], r"'--seed'"),
        (["teleop", "{tmp}/x.csv"], r"x.csv must end with .npz"),
        (["teleop", "{skill}", "--input", "mouse"], r"'--input': 'mouse' is not one of keyboard, gamepad"),
        (["teleop", "{skill}", "--rate", "5"], r"'--rate': 5 Hz is not allowed"),
        (["teleop", "{skill}", "--rate", "300"], r"'--rate': 300 Hz is not allowed; give a divisor of 1000"),
        (["teleop", "{skill}", "--task", "T9"], r"'--task': 'T9' is not one of T1, T2, T3"),
        (["teleop", "{skill}", "--condition", "C7"], r"'--condition': 'C7' is not one of C0, C1, C2, C3"),
        (["teleop", "{skill}", "--duration", "-1"], r"'--duration'"),
        (["teleop", "{tmp}/none.npz"], r"none.npz: no such file"),
    ],
)
def test_new_verbs_with_bad_input(args: list[str], pattern: str, tmp_path: Path, skill_npz: Path) -> None:
    (tmp_path / "junk.npz").write_text("junk\n")
    (tmp_path / "junk.toml").write_text("[[[\n")
    load_example_demonstrations().save_npz(tmp_path / "demos.npz")
    before = sorted(p.name for p in tmp_path.iterdir())
    args = [a.replace("{tmp}", str(tmp_path)).replace("{skill}", str(skill_npz)) for a in args]
    _assert_one_line_error(_run(args), pattern)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_teleop_calls_the_live_session_or_says_it_is_missing(skill_npz: Path) -> None:
    import importlib.util

    if importlib.util.find_spec("sctqp.teleop") is None:
        _assert_one_line_error(_run(["teleop", skill_npz]), r"live teleoperation is not available")
    else:
        from sctqp.teleop.run import run_teleop

        assert callable(run_teleop)  # the live session itself is tested in the teleop package's tests


def test_study_help_shows_the_real_user_defaults() -> None:
    from sctqp.cli.sessions import QUICK_USERS, STUDY_USERS, TARGET_USERS
    from sctqp.study.analysis import MIN_USERS_FOR_TARGETS

    result = _run(["study", "--help"])
    assert result.exit_code == 0, result.output
    text = " ".join(result.stdout.replace("│", " ").split())
    users = text[text.index("--users") : text.index("--engine")]
    assert "[default: (50; 3 with --quick)]" in users and "[default: 0]" not in users, users
    assert "fewer than 20 is too few to judge the study's targets" in users, users
    assert (STUDY_USERS, QUICK_USERS, TARGET_USERS) == (50, 3, MIN_USERS_FOR_TARGETS)
    assert "EXPERIMENTS.md" in text  # where the tasks, conditions and severities are defined


def test_study_fronts_the_experiment_script() -> None:
    result = _run(["study", "--help"])
    assert result.exit_code == 0 and "experiments/assistance.py" in " ".join(result.stdout.split())
    if not (ROOT / "experiments" / "assistance.py").is_file():
        _assert_one_line_error(_run(["study"]), r"experiments/assistance.py not found")


@pytest.mark.slow
def test_record_drives_the_simulated_arm_and_writes_a_csv_learn_reads(tmp_path: Path) -> None:
    out = tmp_path / "rec" / "demos.csv"
    result = _run(["record", "--n-demos", "2", "--skill", "descend", "-o", out, "--seed", "3"])
    assert result.exit_code == 0, result.output
    out = tmp_path / "rec" / "demos_descend.csv"  # the skill's name added to the file name
    demos = DemonstrationSet.load(out)
    assert len(demos) == 2 and demos.names == ["descend_00", "descend_01"]
    for demo in demos:
        # the descend skill goes from the pre-grasp point down to the grasp point, in the bottle's frame
        from sctqp.tasks.pick import GRASP_OFFSET, PREGRASP_OFFSET

        np.testing.assert_allclose(demo.positions[0], PREGRASP_OFFSET, atol=0.02)
        np.testing.assert_allclose(demo.positions[-1], GRASP_OFFSET, atol=0.01)
    result = _run(["learn", out, "-o", tmp_path / "descend.npz"])
    assert result.exit_code == 0, result.output
    assert "in the bottle frame" in result.stdout  # the file's '# frame: bottle' line
