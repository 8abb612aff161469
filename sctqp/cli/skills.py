"""``sctqp learn``, ``sctqp view``, ``sctqp record``: skill files from demonstrations, their meshcat page,
demonstrations recorded in the scene."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

import sctqp
from sctqp.cli._app import (
    FIGURE_SUFFIXES,
    MAX_RECORDED_DEMOS,
    MAX_SEED,
    RECORD_SKILLS,
    SKILL_SUFFIX,
    TEMPLATE_SUFFIX,
    _announce_compilation,
    _bad,
    _check_output_file,
    _check_seed,
    _fail,
    app,
)
from sctqp.demos.frames import FRAME_RULE, WORLD_FRAME, check_frame, read_csv_frame
from sctqp.errors import SctqpError


@app.command()
def learn(
    demonstrations: Annotated[
        Path,
        typer.Argument(
            help="recorded demonstrations: a CSV file (header demo,t,x,y,z) or an .npz from save_npz",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            "-o",
            help=f"the skill file to write ({SKILL_SUFFIX}); a figure suffix ({', '.join(FIGURE_SUFFIXES)}) "
            "writes the figure there instead (folders are created)",
        ),
    ] = Path("out/skill.npz"),
    figure: Annotated[
        Path | None,
        typer.Option(help=f"also write the skill's figure here ({', '.join(FIGURE_SUFFIXES)})"),
    ] = None,
    seed: Annotated[int, typer.Option(help=f"random seed, 0 to {MAX_SEED}")] = 0,
    frame: Annotated[
        str | None,
        typer.Option(
            help="the frame the demonstrations are in: world (the robot's base) or an object of the scene, "
            "e.g. bottle (origin at the bottle's base centre, world axes); default: what the CSV's "
            "'# frame: NAME' line says, else world",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Learn a skill from recorded demonstrations and write it as a skill file (and its figure).

    The CSV is UTF-8 text (Excel's "CSV UTF-8" works) with the header line demo,t,x,y,z and one row per
    sample: demo = demonstration name, t = time stamp in s (strictly increasing within a demonstration),
    x, y, z = end-effector position in m in the robot base frame, or in the frame a comment line
    "# frame: NAME" before the header says (sctqp record writes "# frame: bottle"); other lines starting with
    # are comments, extra columns are ignored. Suffixes are case-insensitive; another suffix is read as NPZ if
    the file is a zip.

    Writes: the skill file at --out (.npz, in the demonstrations' frame: sctqp view and sctqp teleop anchor a
    bottle-frame skill at the scene's bottle; or sctqp.skills.load_skill), or the figure at --out when it
    ends with .png, .pdf or .svg; the figure (KMP mean, covariance and cylinder) at --figure if given.
    Nothing else.
    """
    from sctqp.demos import DemonstrationSet

    _check_seed(seed)
    _check_output_file("--out", out, (SKILL_SUFFIX, *FIGURE_SUFFIXES))
    if figure is not None:
        _check_output_file("--figure", figure, FIGURE_SUFFIXES)
    if frame is not None and not _is_frame(frame):
        _bad("--frame", f"{frame!r} is not a frame name; give {FRAME_RULE}")
    demos = DemonstrationSet.load(demonstrations)
    skill_frame = _demonstration_frame(demonstrations, frame)
    _announce_compilation()
    from sctqp.skills import Skill, save_skill
    from sctqp.viz import plot_skill

    skill = Skill.learn(demos, rng=np.random.default_rng(seed), name=demonstrations.stem, frame=skill_frame)
    figures = [f for f in (figure, out if out.suffix.lower() in FIGURE_SUFFIXES else None) if f is not None]
    written = []
    if out.suffix.lower() == SKILL_SUFFIX:
        out.parent.mkdir(parents=True, exist_ok=True)
        written.append(f"skill {save_skill(skill, out)}")
    if figures:
        mean, covariance = skill.kmp.predict(skill.phases)
        for path in figures:
            plot_skill(path, demos, skill.phases, mean, covariance, skill.cylinder)
            written.append(f"figure {path}")
    typer.echo(f"learned from {len(demos)} demonstrations in the {skill_frame} frame; {'; '.join(written)}")


def _is_frame(name: str) -> bool:
    try:
        check_frame(name)
    except SctqpError:
        return False
    return True


def _demonstration_frame(path: Path, option: str | None) -> str:
    """The frame of the demonstrations at ``path``: the --frame ``option``, or what the file says, or world;
    an option that contradicts the file is refused."""
    said = read_csv_frame(path)
    if option is not None and said is not None and option != said:
        _bad("--frame", f"{option!r}, but {path} says '# frame: {said}'; give --frame {said} or leave it out")
    return option or said or WORLD_FRAME


def _check_source(path: Path) -> str:
    """``path`` names a skill (.npz) or template (.toml) file; returns "skill" or "template"."""
    suffix = path.suffix.lower()
    if suffix not in (SKILL_SUFFIX, TEMPLATE_SUFFIX):
        _bad(
            "SKILL_OR_TEMPLATE",
            f"{path} must end with {SKILL_SUFFIX} (a skill file from sctqp learn) or {TEMPLATE_SUFFIX} "
            "(a template file)",
        )
    return "skill" if suffix == SKILL_SUFFIX else "template"


def _load_source(path: Path) -> tuple[str, dict[str, Any]]:
    """The skills to show of a skill or template file, in the world: (kind, {state or skill name: Skill});
    a skill in an object's frame is anchored where the object stands in the bundled scene (task T1's)."""
    from sctqp.tasks import get_task

    kind = _check_source(path)
    task = get_task(VIEW_TASK)
    if kind == "skill":
        from sctqp.skills import load_skill

        skill = task.anchored(load_skill(path), str(path))
        return kind, {skill.name: skill}
    from sctqp.templates.files import load_template

    loaded = load_template(path)
    anchored: dict[str, Any] = {}  # by skill file: states sharing a file share the anchored skill
    for state in loaded.spec.states:
        if state.skill not in anchored:
            where = f"{path}: state {state.name!r} ({state.skill})"
            anchored[state.skill] = task.anchored(loaded.skills[state.name], where)
    return kind, {state.name: anchored[state.skill] for state in loaded.spec.states}


#: The task whose scene ``sctqp view`` draws (the table and the bottle at its nominal pose).
VIEW_TASK = "T1"
_TUBE_COLOURS = ("blue", "green", "red", "orange", "grey")


def build_view_scene(skills: dict[str, Any]) -> Any:
    """A :class:`~sctqp.viz.SkillScene` with the Panda (at the start of the first skill), the table and the
    bottle, each distinct skill's tube and directrix, and the camera framed on the robot and the tubes."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sctqp.robot import RobotModel
    from sctqp.robot.ik import solve_position_ik
    from sctqp.robot.resources import find_model_file
    from sctqp.sim import MujocoArm
    from sctqp.viz import SkillScene

    robot = RobotModel.panda()
    first = next(iter(skills.values()))
    q = solve_position_ik(robot, first.cylinder.centers[0], robot.q_home)
    arm = MujocoArm.panda(robot)
    arm.reset(q)
    scene = SkillScene()
    scene.add_environment(arm.environment_geoms())
    scene.add_robot(find_model_file("panda/panda.xml"), q)
    points = [np.zeros((1, 3)), arm.data.xpos[1:]]
    seen: set[int] = set()
    for name, skill in skills.items():
        if id(skill) in seen:
            continue
        seen.add(id(skill))
        colour = _TUBE_COLOURS[(len(seen) - 1) % len(_TUBE_COLOURS)]
        scene.add_cylinder(name, skill.cylinder, colour=colour, opacity=0.35)
        scene.add_trajectory(f"{name}_directrix", skill.cylinder.centers, colour=0x202020)
        points.append(skill.cylinder.section_boundaries(8).reshape(-1, 3))
    scene.visualizer["/Grid"].set_property(
        "visible", False
    )  # seen edge-on behind the table, it only clutters
    scene.frame(np.concatenate(points), direction=(1.0, -1.3, 0.6), margin=1.05)
    return scene


@app.command()
def view(
    source: Annotated[
        Path,
        typer.Argument(
            metavar="SKILL_OR_TEMPLATE",
            help=f"a skill file ({SKILL_SUFFIX}, from sctqp learn) or a template file ({TEMPLATE_SUFFIX})",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="the page to write (.html; folders are created)")
    ] = Path("out/view.html"),
) -> None:
    """Draw a skill or a template in the scene and write a self-contained meshcat page.

    A skill in the bottle's frame (sctqp record's demonstrations) is drawn where the scene's bottle stands;
    a skill in a frame the scene does not have is refused.

    Writes: the page at --out (.html, no network needed to open it): the Panda at the start of the
    (first) skill, the table and the bottle, each skill's tube and its directrix, framed to fill the
    view. Nothing else.
    """
    _check_source(source)
    _check_output_file("--out", out, (".html",))
    _, skills = _load_source(source)
    scene = build_view_scene(skills)
    path = scene.save_html(out)
    typer.echo(f"{len(skills)} skill(s) drawn; page {path}")


def _load_recorder() -> Any:
    """experiments/record_demonstrations.py as a module (it needs a source checkout of sctqp)."""
    import importlib.util

    script = Path(sctqp.__file__).resolve().parents[1] / "experiments" / "record_demonstrations.py"
    if not script.is_file():
        _fail(f"{script} not found: sctqp record needs a source checkout of sctqp (the scripted teacher)")
    spec = importlib.util.spec_from_file_location("record_demonstrations", script)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _recorded_paths(out: Path, skills: tuple[str, ...]) -> dict[str, Path]:
    """The file of each recorded skill: ``-o demos.csv`` -> demos_approach.csv, demos_descend.csv..."""
    return {name: out.with_name(f"{out.stem}_{name}{out.suffix}") for name in skills}


@app.command()
def record(
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            "-o",
            help="where to write (.csv; folders are created): one file per skill, the skill's name added "
            "to the file name (-o demos.csv writes demos_approach.csv, demos_descend.csv, demos_lift.csv)",
        ),
    ] = Path("out/demos.csv"),
    skill: Annotated[
        str,
        typer.Option(help=f"which pick skill to demonstrate: {', '.join(RECORD_SKILLS)} or all (each)"),
    ] = "all",
    n_demos: Annotated[
        int, typer.Option(help=f"demonstrations to record of each skill, 2 to {MAX_RECORDED_DEMOS}")
    ] = 8,
    seed: Annotated[int, typer.Option(help=f"random seed, 0 to {MAX_SEED}")] = 0,
) -> None:
    """Drive the simulated Panda with the scripted teacher and record demonstrations of the pick skills.

    The teacher (experiments/record_demonstrations.py) moves the hand by differential IK in MuJoCo along
    varied minimum-jerk paths relative to a bottle placed anew each time (up to 5 cm from its nominal pose):
    approach (from varied starts to the pre-grasp point 30 cm above the bottle's base), descend (pre-grasp to
    the grasp point) and lift (grasp point 20 cm up, the gripper closed).

    Writes: one CSV per skill (all: approach, descend, lift), named from --out with the skill's name added
    (header demo,t,x,y,z; t in s, x, y, z in m in the bottle's frame: origin at the bottle's base centre,
    world axes, which the first line "# frame: bottle" says), ready for sctqp learn. Nothing else.
    """
    if skill not in (*RECORD_SKILLS, "all"):
        _bad("--skill", f"{skill!r} is not one of {', '.join(RECORD_SKILLS)} or all")
    if not 2 <= n_demos <= MAX_RECORDED_DEMOS:
        _bad("--n-demos", f"{n_demos} is not allowed; give 2 to {MAX_RECORDED_DEMOS}")
    _check_seed(seed)
    _check_output_file("--out", out, (".csv",))
    paths = _recorded_paths(out, RECORD_SKILLS if skill == "all" else (skill,))
    for path in paths.values():
        _check_output_file("--out", path, (".csv",))
    os.environ.setdefault("MUJOCO_GL", "egl")
    recorder = _load_recorder()
    names = list(paths)
    listed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    typer.echo(f"recording {n_demos} demonstrations of {listed} in MuJoCo ...")
    recorded = recorder.record(seed=seed, n_demos=n_demos)
    out.parent.mkdir(parents=True, exist_ok=True)
    for name, path in paths.items():
        demos, _ = recorded[name]
        demos.save_csv(path, decimals=7, frame=recorder.FRAME)
        typer.echo(f"{path}: {len(demos)} demonstrations of {name}, in the {recorder.FRAME} frame")
