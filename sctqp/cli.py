"""Command line, one verb per step: ``sctqp record`` (demonstrations in the simulated scene), ``sctqp learn``
(a skill file from demonstrations), ``sctqp view`` (a meshcat page of a skill or template), ``sctqp teleop``
(drive it live), ``sctqp demo`` (the scripted closed-loop demo), ``sctqp study`` (the assistance study).

Every bad file or argument gives one line ``error: ...`` on stderr and exit code 2, checked before any long
work starts; the output paths are checked (folder or file as expected, writable) before anything is written.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Annotated, Any, NoReturn

import numpy as np
import typer
from typer.core import TyperGroup

try:  # typer >= 0.2x vendors click
    from typer._click.exceptions import ClickException, NoArgsIsHelpError, UsageError
except ImportError:  # pragma: no cover - older typer on top of click
    from click.exceptions import ClickException, NoArgsIsHelpError, UsageError

import sctqp
from sctqp.errors import SctqpError

MIN_DURATION_S = 0.1
"""Shortest closed-loop run of ``sctqp demo`` (s): 100 control ticks at 1 kHz."""
MAX_DURATION_S = 600.0
"""Longest closed-loop run of ``sctqp demo`` (s); the rollout logs take about 0.2 kB per tick."""
MAX_SEED = 2**63 - 1
"""Largest random seed accepted."""
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
"""Figure formats ``sctqp learn --out`` writes (chosen by the suffix, case-insensitive)."""


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _fail(message: str) -> NoReturn:
    """Print ``error: message`` as one line on stderr and exit with code 2."""
    typer.echo(f"error: {_one_line(message)}", err=True)
    raise typer.Exit(code=2)


def _usage_message(error: ClickException) -> str:
    message = error.format_message()
    context = getattr(error, "ctx", None)
    if isinstance(error, UsageError) and context is not None:
        message = f"{_one_line(message)} (see '{context.command_path} --help')"
    return message


class _OneLineErrors(TyperGroup):
    """The command group: usage errors, SctqpError and OSError become one line on stderr and exit code 2."""

    def make_context(self, info_name: str | None, args: list[str], parent: Any = None, **extra: Any) -> Any:
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except NoArgsIsHelpError:
            raise
        except ClickException as error:
            _fail(_usage_message(error))

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except NoArgsIsHelpError:
            raise
        except ClickException as error:
            _fail(_usage_message(error))
        except BrokenPipeError:
            raise
        except (SctqpError, OSError) as error:
            _fail(str(error))


app = typer.Typer(
    cls=_OneLineErrors,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
    help="Shared control skills for assistive robot arms.",
)


def _show_version(value: bool) -> None:
    if value:
        typer.echo(f"sctqp {sctqp.__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option("--version", is_eager=True, callback=_show_version, help="print the version and exit"),
    ] = False,
) -> None:
    """Shared control skills for assistive robot arms."""


# --- argument checks (before any long work) -----------------------------------------------------------------


def _bad(option: str, message: str) -> NoReturn:
    raise typer.BadParameter(message, param_hint=f"'{option}'")


def _check_seed(seed: int) -> None:
    if not 0 <= seed <= MAX_SEED:
        _bad("--seed", f"{seed} is not allowed; give an integer from 0 to {MAX_SEED}")


def _nearest_existing(path: Path) -> Path:
    """The path itself or its closest existing ancestor."""
    current = path.absolute()
    while not current.exists() and current != current.parent:
        current = current.parent
    return current


def _check_can_write_in(option: str, folder: Path, target: Path) -> None:
    """``folder`` (the closest existing ancestor of ``target``) must be a folder we can create files in."""
    if not folder.is_dir():
        _bad(option, f"{target} cannot be created: {folder} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        _bad(option, f"{target} cannot be written: no permission to write in {folder} ({error.strerror})")


def _check_output_folder(option: str, folder: Path, files: list[str]) -> None:
    """``folder`` is (or can be made) a writable folder, and none of ``files`` in it is a directory."""
    if folder.exists() and not folder.is_dir():
        _bad(option, f"{folder} is a file; give a folder (the command writes several files into it)")
    _check_can_write_in(option, _nearest_existing(folder), folder)
    for name in files:
        if (folder / name).is_dir():
            _bad(option, f"{folder / name} is a directory; the command needs to write a file there")


def _check_output_file(option: str, path: Path, suffixes: tuple[str, ...]) -> None:
    """``path`` is a file path with one of ``suffixes`` (any case) that can be written (parents created)."""
    if path.is_dir():
        _bad(option, f"{path} is a directory; give a file name such as {path / ('skill' + suffixes[0])}")
    if path.suffix.lower() not in suffixes:
        _bad(option, f"{path} must end with {', '.join(suffixes)} (the suffix chooses the format)")
    if path.exists() and not os.access(path, os.W_OK):
        _bad(option, f"{path} exists and cannot be overwritten (no write permission)")
    _check_can_write_in(option, _nearest_existing(path.parent), path)


def _kernel_cache_is_cold() -> bool:
    """True when no numba cache index exists (the first run compiles the kernels, about 5 s)."""
    places = [Path(sctqp.__file__).parent, Path.home() / ".cache" / "numba"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        places.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    for place in places:
        try:
            if place.is_dir() and next(place.rglob("*.nbi"), None) is not None:
                return False
        except OSError:
            continue
    return True


def _announce_compilation() -> None:
    if _kernel_cache_is_cold():
        typer.echo("compiling kernels on first run (about 5 s; cached for the next runs)...")


DEMO_FILES = (
    "skill.png",
    "correction.png",
    "rollout_correction.png",
    "rollout_template.png",
    "report.json",
    "scene.html",
)
"""Files ``sctqp demo`` writes besides rollout_<user>.png for each scripted user."""


def _format_summary(name: str, summary: dict) -> str:
    counts = ", ".join(f"{k}={v}" for k, v in summary["status_counts"].items())
    return (
        f"  {name:<22} max level {summary['max_level']:.4f} "
        f"(beyond the wall {1e3 * summary.get('max_depth_beyond_wall_m', 0.0):.2f} mm)  "
        f"max EE speed {1e3 * summary['max_ee_speed']:6.1f} mm/s  joint-limit excess "
        f"{summary['max_joint_limit_violation']:.1e} rad  "
        f"real-time x{summary['real_time_factor']:.1f}  [{counts}]"
    )


@app.command()
def demo(
    out: Annotated[
        Path, typer.Option(help="output folder (created if missing) for the files listed above")
    ] = Path("out/demo"),
    duration: Annotated[
        float,
        typer.Option(help=f"simulated seconds per scripted user, {MIN_DURATION_S:g} to {MAX_DURATION_S:g}"),
    ] = 20.0,
    seed: Annotated[int, typer.Option(help=f"random seed, 0 to {MAX_SEED}")] = 0,
    html: Annotated[bool, typer.Option(help="also write scene.html (a self-contained meshcat page)")] = True,
) -> None:
    """Learn a skill from the bundled demonstrations, then run it in closed loop in MuJoCo.

    Writes into the --out folder: skill.png (KMP mean, covariance, cylinder); rollout_<user>.png for each
    scripted user (along_directrix, random, outward_push, oscillating, stuck_full_deflection, nan_injector,
    stale); correction.png (the skill adapted in correction mode) and rollout_correction.png;
    rollout_template.png (the pick template); report.json (the figures printed); scene.html (meshcat, unless
    --no-html: the robot's pick animated, the table and the bottle, the tubes, framed to fill the view).
    Existing files of these names are overwritten.
    """
    if not (math.isfinite(duration) and MIN_DURATION_S <= duration <= MAX_DURATION_S):
        _bad(
            "--duration",
            f"{duration:g} s is not allowed; give {MIN_DURATION_S:g} to {MAX_DURATION_S:g} s "
            f"(at least {round(MIN_DURATION_S * 1000)} control ticks at 1 kHz)",
        )
    _check_seed(seed)
    _check_output_folder("--out", out, list(DEMO_FILES))
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sctqp.cylinder import GeneralizedCylinder
    from sctqp.demos import load_example_demonstrations
    from sctqp.sim.scenarios import build_panda_setup
    from sctqp.skill import Skill
    from sctqp.viz import plot_rollout, plot_skill

    out.mkdir(parents=True, exist_ok=True)
    _announce_compilation()
    rng = np.random.default_rng(seed)
    demos = load_example_demonstrations()
    typer.echo(f"Learning a skill from {len(demos)} bundled demonstrations ...")
    skill = Skill.learn(demos, rng=rng, name="approach")
    phases = skill.phases
    mean, covariance = skill.kmp.predict(phases)
    baseline = GeneralizedCylinder.from_demonstrations(demos)
    error = skill.kmp.covariance_reproduction_error()
    plot_skill(
        out / "skill.png", demos, phases, mean, covariance, skill.cylinder, reference_cylinder=baseline
    )
    typer.echo(
        f"  KMP: N = {skill.kmp.n_points} reference points; covariance at the reference phases within "
        f"{100 * np.median(error):.1f} % (median) / {100 * error.max():.1f} % (max) of the GMR's"
    )
    typer.echo(f"  cylinder: {skill.cylinder.n_sections} sections; figure {out / 'skill.png'}")

    setup = build_panda_setup(rng=rng, skill=skill)
    report: dict[str, object] = {"kmp_covariance_error_max": float(error.max()), "runs": {}}
    typer.echo(
        f"Closed loop at 1 kHz, {duration:g} s per scripted user (level: 0 on the directrix, 1 on the wall):"
    )
    for name, user in setup.users.items():
        rollout = setup.loop.run(user, duration, q0=setup.q_start)
        summary = rollout.summary()
        summary["max_depth_beyond_wall_m"] = rollout.depth_beyond_wall(skill.cylinder)
        report["runs"][name] = summary  # type: ignore[index]
        typer.echo(_format_summary(name, summary))
        plot_rollout(out / f"rollout_{name}.png", rollout, skill.cylinder, title=f"user: {name}")

    typer.echo("Correction mode in closed loop: drive, trigger, push +z for 0.6 s, trigger, drive on.")
    correction_rollout, log = _run_correction(setup)
    displacement = np.linalg.norm(skill.directrix_displacement(), axis=1)
    adapted = skill.cylinder
    summary = correction_rollout.summary()
    resumed = slice(round(log.end_time / correction_rollout.control_period), None)
    summary["max_depth_beyond_wall_m"] = correction_rollout.depth_beyond_wall(adapted, resumed)
    report["correction"] = {
        "phase": log.phase,
        "updates": log.updates,
        "max_directrix_displacement_m": float(displacement.max()),
        "directrix_displacement_at_goal_m": float(displacement[-1]),
        "run": summary,
    }
    grid = np.linspace(0.0, 1.0, 401)
    area_ratio = np.interp(grid, adapted.phases, adapted.section_areas()) / np.interp(
        grid, skill.original_cylinder.phases, skill.original_cylinder.section_areas()
    )
    report["correction"]["section_area_ratio_range"] = [float(area_ratio.min()), float(area_ratio.max())]  # type: ignore[index]
    typer.echo(
        f"  corrected at s = {log.phase:.2f}: directrix moved by up to {1e3 * displacement.max():.1f} mm "
        f"(at the goal: {1e3 * displacement[-1]:.2f} mm); section areas "
        f"{100 * area_ratio.min():.0f}-{100 * area_ratio.max():.0f} % of the learned ones"
    )
    typer.echo(_format_summary("correction run", summary))
    plot_skill(
        out / "correction.png",
        demos,
        phases,
        skill.kmp.predict_mean_without_corrections(phases),
        covariance,
        adapted,
        reference_cylinder=skill.original_cylinder,
        adapted_mean=skill.kmp.predict_mean(phases),
        reference_label="learned (before the correction)",
        title="Skill adapted in correction mode: adapted mean (red), learned mean (blue)",
    )
    plot_rollout(out / "rollout_correction.png", correction_rollout, adapted, title="correction mode run")

    typer.echo("Shared Control Template: approach -> descend -> grasp (close the gripper) -> lift -> hold.")
    pick_rollout, changes, lift, lifted = _run_pick(setup, skill, rng)
    summary = pick_rollout.summary()
    lifting = (
        slice(round(changes[-1].time / pick_rollout.control_period) + 500, None) if changes else slice(0)
    )
    summary["max_depth_beyond_wall_m"] = pick_rollout.depth_beyond_wall(lift.cylinder, lifting)
    report["template"] = {
        "changes": [{"time_s": c.time, "from": c.source, "to": c.target} for c in changes],
        "bottle_lifted_m": lifted,
        "run": summary,
    }
    for change in changes:
        typer.echo(f"  t = {change.time:.2f} s: {change.source} -> {change.target} ({change.reason})")
    typer.echo(_format_summary("pick template", summary))
    typer.echo(f"  the bottle was lifted by {100 * lifted:.1f} cm")
    typer.echo(
        "  (a state's tube may start narrower than the previous one ends: right after a switch the arm may "
        "be outside it and comes back at the bounded recovery speed; 'beyond the wall' is in the lift state, "
        "from 0.5 s after its start)"
    )
    plot_rollout(
        out / "rollout_template.png", pick_rollout, lift.cylinder, title="SCT pick (lift tube shown)"
    )
    rollout = pick_rollout

    if html:
        from sctqp.robot.resources import find_model_file
        from sctqp.viz import SkillScene

        scene = SkillScene()
        scene.add_robot(find_model_file("panda/panda.xml"), rollout.q[-1])
        scene.add_cylinder("learned", skill.original_cylinder, colour="blue", opacity=0.2)
        scene.add_cylinder("adapted", adapted, colour="red", opacity=0.2)
        scene.add_cylinder("lift", lift.cylinder, colour="green", opacity=0.25)
        scene.add_trajectory("pick_end_effector", rollout.ee_position, colour="orange")
        scene.add_trajectory("correction_end_effector", correction_rollout.ee_position, colour="grey")
        scene.animate_robot(rollout.q, duration=rollout.n_ticks * rollout.control_period)
        scene.add_environment(setup.arm.environment_geoms())
        scene.visualizer["/Grid"].set_property("visible", False)
        framed = [
            np.zeros((1, 3)),
            setup.arm.data.xpos[1:],
            rollout.ee_position,
            *(
                c.section_boundaries(8).reshape(-1, 3)
                for c in (skill.original_cylinder, adapted, lift.cylinder)
            ),
        ]
        scene.frame(np.concatenate(framed), direction=(1.0, -1.3, 0.6), margin=1.05)
        path = scene.save_html(out / "scene.html")
        typer.echo(f"  meshcat scene: {path}")

    (out / "report.json").write_text(json.dumps(report, indent=2))
    typer.echo(f"Report: {out / 'report.json'}")


def _run_correction(setup: Any) -> tuple[Any, Any]:
    """Closed-loop correction: forward for 1.5 s, correction (push +z) for 0.6 s, forward again for 5.9 s."""
    from sctqp.sim.users import ConstantUser, ScheduledUser
    from sctqp.supervisors import CorrectionSupervisor

    along = setup.users["along_directrix"]
    user = ScheduledUser([(0.0, along), (1.5, ConstantUser([0.0, 0.0, 1.0])), (2.1, along)])
    supervisor = CorrectionSupervisor(setup.skill, setup.controller, user, triggers=[1.5, 2.1])
    rollout = setup.loop.run(supervisor, 8.0, q0=setup.q_start)
    return rollout, supervisor.log[-1]


def _run_pick(setup: Any, approach: Any, rng: np.random.Generator) -> tuple[Any, list, Any, float]:
    """The pick template (approach, descend, grasp, lift, hold) on the arm and the scene's bottle."""
    from sctqp.sim.scenarios import build_pick_template
    from sctqp.sim.users import PersonViewUser
    from sctqp.skill import Skill
    from sctqp.study.users import PickIntent
    from sctqp.supervisors import TemplateSupervisor

    approach = Skill(approach.kmp.copy(), name="approach")
    approach.reset_corrections()
    template, skills = build_pick_template(approach, rng=rng)
    template.attach(setup.controller)
    # a goal-directed person who sees the hand, the gripper and the bottle (never the tube) and knows the
    # system closes the gripper (the study's unimpaired user) and wants the bottle 20 cm up
    person = PersonViewUser(PickIntent(automatic_gripper=True, lift_height=0.2), setup.arm, template)
    supervisor = TemplateSupervisor(template, person, gripper=setup.arm.gripper)
    bottle = setup.arm.data.body("bottle")
    start_height = float(bottle.xpos[2])
    rollout = setup.loop.run(supervisor, 10.0, q0=setup.q_start)
    return rollout, supervisor.changes, skills["lift"], float(bottle.xpos[2]) - start_height


SKILL_SUFFIX = ".npz"
"""Suffix of skill files (``sctqp learn --out``)."""
TEMPLATE_SUFFIX = ".toml"
"""Suffix of template files."""
RECORD_SKILLS = ("approach", "descend", "lift")
"""The pick skills ``sctqp record`` can demonstrate."""
MAX_RECORDED_DEMOS = 100
"""Most demonstrations ``sctqp record`` records in one run."""
INPUT_DEVICES = ("keyboard", "gamepad")
"""Input devices of ``sctqp teleop``."""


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
) -> None:
    """Learn a skill from recorded demonstrations and write it as a skill file (and its figure).

    The CSV is UTF-8 text (Excel's "CSV UTF-8" works) with the header line demo,t,x,y,z and one row per
    sample: demo = demonstration name, t = time stamp in s (strictly increasing within a demonstration),
    x, y, z = end-effector position in m in the robot base frame; lines starting with # are comments, extra
    columns are ignored. Suffixes are case-insensitive; another suffix is read as NPZ if the file is a zip.

    Writes: the skill file at --out (.npz: open it with sctqp view or sctqp teleop, or Skill.load), or the
    figure at --out when it ends with .png, .pdf or .svg; the figure (KMP mean, covariance and cylinder) at
    --figure if given. Nothing else.
    """
    from sctqp.demos import DemonstrationSet

    _check_seed(seed)
    _check_output_file("--out", out, (SKILL_SUFFIX, *FIGURE_SUFFIXES))
    if figure is not None:
        _check_output_file("--figure", figure, FIGURE_SUFFIXES)
    demos = DemonstrationSet.load(demonstrations)
    _announce_compilation()
    from sctqp.skill import Skill
    from sctqp.viz import plot_skill

    skill = Skill.learn(demos, rng=np.random.default_rng(seed), name=demonstrations.stem)
    figures = [f for f in (figure, out if out.suffix.lower() in FIGURE_SUFFIXES else None) if f is not None]
    written = []
    if out.suffix.lower() == SKILL_SUFFIX:
        out.parent.mkdir(parents=True, exist_ok=True)
        written.append(f"skill {skill.save(out)}")
    if figures:
        mean, covariance = skill.kmp.predict(skill.phases)
        for path in figures:
            plot_skill(path, demos, skill.phases, mean, covariance, skill.cylinder)
            written.append(f"figure {path}")
    typer.echo(f"learned from {len(demos)} demonstrations; {'; '.join(written)}")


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
    """The skills to show of a skill or template file: (kind, {state or skill name: Skill})."""
    kind = _check_source(path)
    if kind == "skill":
        from sctqp.skill import Skill

        skill = Skill.load(path)
        return kind, {skill.name: skill}
    from sctqp.template_io import load_template

    loaded = load_template(path)
    return kind, loaded.skills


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


@app.command()
def record(
    out: Annotated[
        Path, typer.Option("--out", "-o", help="the demonstrations file to write (.csv; folders are created)")
    ] = Path("out/demos.csv"),
    skill: Annotated[
        str, typer.Option(help=f"which pick skill to demonstrate: {', '.join(RECORD_SKILLS)}")
    ] = ("approach"),
    n_demos: Annotated[int, typer.Option(help=f"demonstrations to record, 2 to {MAX_RECORDED_DEMOS}")] = 8,
    seed: Annotated[int, typer.Option(help=f"random seed, 0 to {MAX_SEED}")] = 0,
) -> None:
    """Drive the simulated Panda with the scripted teacher and record demonstrations of a pick skill.

    The teacher (experiments/record_demonstrations.py) moves the hand by differential IK in MuJoCo along
    varied minimum-jerk paths relative to a bottle placed anew each time (up to 5 cm from its nominal pose).

    Writes: the CSV at --out (header demo,t,x,y,z; t in s, x, y, z in m in the bottle's frame: origin at the
    bottle's base centre, world axes), ready for sctqp learn. Nothing else.
    """
    if skill not in RECORD_SKILLS:
        _bad("--skill", f"{skill!r} is not one of {', '.join(RECORD_SKILLS)}")
    if not 2 <= n_demos <= MAX_RECORDED_DEMOS:
        _bad("--n-demos", f"{n_demos} is not allowed; give 2 to {MAX_RECORDED_DEMOS}")
    _check_seed(seed)
    _check_output_file("--out", out, (".csv",))
    os.environ.setdefault("MUJOCO_GL", "egl")
    recorder = _load_recorder()
    typer.echo(f"recording {n_demos} demonstrations of each pick skill in MuJoCo ...")
    demos, _ = recorder.record(seed=seed, n_demos=n_demos)[skill]
    out.parent.mkdir(parents=True, exist_ok=True)
    demos.save_csv(out, decimals=7)
    typer.echo(f"{len(demos)} demonstrations of {skill}; file {out}")


@app.command()
def teleop(
    source: Annotated[
        Path,
        typer.Argument(
            metavar="SKILL_OR_TEMPLATE",
            help=f"a skill file ({SKILL_SUFFIX}) or a template file ({TEMPLATE_SUFFIX}) to drive",
            show_default=False,
        ),
    ],
    input_device: Annotated[
        str, typer.Option("--input", help=f"input device: {' or '.join(INPUT_DEVICES)}")
    ] = "keyboard",
    rate: Annotated[float, typer.Option(help="control rate in Hz, 100 to 2000")] = 1000.0,
    live_view: Annotated[bool, typer.Option("--view/--no-view", help="serve the live meshcat view")] = True,
    duration: Annotated[
        float | None, typer.Option(help="stop after this many seconds (default: until you quit)")
    ] = None,
) -> None:
    """Drive the simulated arm live under shared control, from the keyboard or a gamepad.

    The MuJoCo loop runs paced to the wall clock; a status line in the terminal shows the state, phase,
    level, status, real-time factor and missed deadlines; --view serves a live meshcat view (robot, table,
    bottle, tube, directrix, command arrow).

    Writes: nothing (the terminal status line and the live view only).
    """
    _check_source(source)
    if input_device not in INPUT_DEVICES:
        _bad("--input", f"{input_device!r} is not one of {', '.join(INPUT_DEVICES)}")
    if not (math.isfinite(rate) and 100.0 <= rate <= 2000.0):
        _bad("--rate", f"{rate:g} Hz is not allowed; give 100 to 2000 Hz")
    if duration is not None and not (math.isfinite(duration) and 0.0 < duration <= 86400.0):
        _bad("--duration", f"{duration:g} s is not allowed; give more than 0 and at most 86400 s")
    if not source.is_file():
        _fail(f"{source}: no such file")
    try:
        from sctqp.teleop.session import run_teleop
    except ImportError as error:
        _fail(f"live teleoperation is not available in this installation ({error})")
    code = run_teleop(source, input_device=input_device, control_rate=rate, view=live_view, duration=duration)
    raise typer.Exit(code=int(code))


@app.command()
def study(
    out: Annotated[
        Path, typer.Option(help="output folder: trials.csv, the summary and throughput tables, figures")
    ] = Path("out/study"),
    quick: Annotated[bool, typer.Option(help="T1, C0 and C2, moderate and severe, both joysticks")] = False,
    users: Annotated[int, typer.Option(help="simulated users per cell (default 50; with --quick 3)")] = 0,
    engine: Annotated[str, typer.Option(help="local (processes) or ray")] = "local",
    address: Annotated[str, typer.Option(help="a Ray cluster's address (with --engine ray)")] = "",
    workers: Annotated[int, typer.Option(help="processes or Ray CPUs (0: every CPU)")] = 0,
) -> None:
    """Run the assistance study (as experiments/assistance.py does) and write its summary and figures.

    Writes: OUT/trials.csv (every finished trial appended; a rerun skips the trials already there), the
    summary and throughput tables and the figures in OUT.
    """
    from sctqp.study.runner import ENGINES

    if engine not in ENGINES:
        _bad("--engine", f"{engine!r} is not an engine; give one of {', '.join(ENGINES)}")
    if users < 0:
        _bad("--users", f"{users} is not allowed; give an integer >= 1 (or 0 for the default)")
    if workers < 0:
        _bad("--workers", f"{workers} is not allowed; give an integer >= 1 (or 0 for every CPU)")
    from sctqp.study.analysis import SUMMARY_FILE, THROUGHPUT_FILE

    _check_output_folder("--out", out, ["trials.csv", SUMMARY_FILE, THROUGHPUT_FILE])
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")
    from sctqp.study.analysis import write_report
    from sctqp.study.runner import quick_grid, run_grid, study_grid

    specs = quick_grid(users or 3) if quick else study_grid(users or 50)
    counts = run_grid(specs, out, engine=engine, workers=workers or None, address=address or None)
    typer.echo(f"{counts['ran']} trials run, {counts['skipped']} already done, of {counts['total']}")
    typer.echo(write_report(out))


if __name__ == "__main__":
    app()
