"""Figures, the meshcat scene, the command line (demo and learn) and the experiment scripts' claims."""

from __future__ import annotations

import base64
import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from sctqp.cli import app
from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import load_example_demonstrations
from sctqp.errors import InvalidParameterError
from sctqp.robot.resources import find_model_file
from sctqp.skills import Skill
from sctqp.viz import SkillScene, plot_skill

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def _load_experiment(name: str):
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def skill() -> Skill:
    return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), n_sections=100)


def test_skill_figure_is_written(tmp_path: Path, skill: Skill) -> None:
    demos = load_example_demonstrations()
    mean, covariance = skill.kmp.predict(skill.phases)
    path = plot_skill(
        tmp_path / "skill.png",
        demos,
        skill.phases,
        mean,
        covariance,
        skill.cylinder,
        reference_cylinder=GeneralizedCylinder.from_demonstrations(demos),
    )
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 50_000  # a real multi-panel figure, not an empty canvas


def test_meshcat_scene_is_a_self_contained_page_with_robot_and_cylinder(tmp_path: Path, skill: Skill) -> None:
    scene = SkillScene()
    scene.add_robot(find_model_file("panda/panda.xml"), np.zeros(7))
    scene.add_cylinder("learned", skill.cylinder)
    scene.add_trajectory("mean", skill.cylinder.centers)
    scene.set_camera((1.2, -1.0, 0.8))
    html = scene.save_html(tmp_path / "scene.html").read_text()
    assert "<script" in html
    # the scene commands are embedded as base64 msgpack blobs: decode them and look for the objects' paths
    blobs = re.findall(r'base64,([A-Za-z0-9+/=]+)"', html)
    commands = b"".join(base64.b64decode(blob) for blob in blobs)
    for path in (b"/meshcat/cylinders/learned/surface", b"/meshcat/trajectories/mean", b"/meshcat/robot"):
        assert path in commands
    with pytest.raises(InvalidParameterError, match="points must have shape"):
        scene.add_trajectory("bad", np.zeros((1, 3)))


def test_meshcat_robot_animation_is_embedded(tmp_path: Path) -> None:
    scene = SkillScene()
    with pytest.raises(InvalidParameterError, match="add_robot first"):
        scene.animate_robot(np.zeros((10, 7)), duration=1.0)
    scene.add_robot(find_model_file("panda/panda.xml"), np.zeros(7))
    path = np.linspace(np.zeros(7), np.full(7, 0.5), 200)
    assert scene.animate_robot(path, duration=2.0, fps=10.0) == 20
    html = scene.save_html(tmp_path / "anim.html").read_text()
    blobs = re.findall(r'base64,([A-Za-z0-9+/=]+)"', html)
    commands = b"".join(base64.b64decode(blob) for blob in blobs)
    assert b"set_animation" in commands


@pytest.mark.slow
def test_demo_command_runs_the_closed_loop_and_reports(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["demo", "--out", str(tmp_path), "--duration", "1.0", "--no-html"])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "report.json").read_text())
    assert set(report["runs"]) >= {"random", "outward_push", "stuck_full_deflection", "nan_injector", "stale"}
    for summary in report["runs"].values():
        assert summary["max_level"] <= 1.02
        assert summary["max_joint_limit_violation"] == 0.0
    assert report["runs"]["nan_injector"]["status_counts"]["INVALID_INPUT"] > 0
    assert report["correction"]["max_directrix_displacement_m"] > 0.005
    assert [change["to"] for change in report["template"]["changes"]] == ["descend", "grasp", "lift", "hold"]
    assert report["template"]["bottle_lifted_m"] > 0.15
    for name in ("skill.png", "correction.png", "rollout_random.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    # every file written is named in --help, and --no-html writes no scene
    help_text = " ".join(CliRunner().invoke(app, ["demo", "--help"]).stdout.replace("│", " ").split())
    written = sorted(p.name for p in tmp_path.iterdir())
    assert "scene.html" not in written
    assert {f"rollout_{name}.png" for name in report["runs"]} <= set(written)
    for name in written:
        user = re.fullmatch(r"rollout_(\w+)\.png", name)
        assert name in help_text or (user is not None and user.group(1) in help_text), name


@pytest.mark.slow
def test_learn_command_reads_a_recorded_csv_and_rejects_bad_input(tmp_path: Path) -> None:
    csv = tmp_path / "demos.csv"
    load_example_demonstrations().save_csv(csv)
    result = CliRunner().invoke(app, ["learn", str(csv), "--out", str(tmp_path / "fig.png")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "fig.png").exists()
    broken = tmp_path / "broken.csv"
    broken.write_text("demo,t,x,y,z\na,0.0,0.1,0.2,nan\na,0.1,0.1,0.2,0.3\n")
    result = CliRunner().invoke(app, ["learn", str(broken), "--out", str(tmp_path / "broken.png")])
    assert result.exit_code == 2  # a clear message, not a traceback
    assert "error:" in result.output and ("NaN" in result.output or "finite" in result.output)
    assert len(result.stderr.splitlines()) == 1 and "Traceback" not in result.output
    result = CliRunner().invoke(app, ["learn", str(tmp_path / "missing.csv")])
    assert result.exit_code == 2 and "error:" in result.output and "no such file" in result.stderr


@pytest.mark.slow
def test_adaptation_experiment_reproduces_the_papers_claims() -> None:
    result = _load_experiment("adaptation").run(quick=True)
    freedom = result["motion_freedom"]
    # both methods move the directrix by about the requested 2 cm at s_hat
    for method in ("ns_kmp", "via_point"):
        assert freedom[method]["displacement_m"] == pytest.approx(0.02, rel=0.2)
    # NS-KMP keeps the motion freedom; the via-point shrinks the cylinder there
    assert freedom["ns_kmp"]["min_area_ratio_within_0.05"] > 0.9
    assert freedom["via_point"]["area_ratio_at_phase"] < 0.5
    # costs are reported, not asserted (speed lives in the benchmarks; tests/test_corrections.py checks that a
    # correction reuses the cached factor instead of refactorising)
    assert {row["N"] for row in result["cost"]["rows"]} == {50, 100, 200}
