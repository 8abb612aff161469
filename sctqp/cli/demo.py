"""``sctqp demo``: the scripted closed-loop demo (skill, scripted users, correction mode, the pick)."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from sctqp.cli._app import (
    MAX_DURATION_S,
    MAX_SEED,
    MIN_DURATION_S,
    _announce_compilation,
    _bad,
    _check_output_folder,
    _check_seed,
    app,
)
from sctqp.demos.fileio import open_for_writing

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
    _check_demo_options(out, duration, seed)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sctqp.sim.scenarios import build_panda_setup

    out.mkdir(parents=True, exist_ok=True)
    _announce_compilation()
    rng = np.random.default_rng(seed)
    learned = _learn_skill(out, rng)
    setup = build_panda_setup(rng=rng, skill=learned.skill)
    report: dict[str, Any] = {"kmp_covariance_error_max": float(learned.error.max()), "runs": {}}
    _run_scripted_users(out, setup, learned.skill, duration, report)
    correction_rollout, adapted = _run_correction_mode(out, setup, learned, report)
    pick_rollout, lift = _run_pick_template(out, setup, learned.skill, rng, report)
    if html:
        _write_scene(out, setup, learned.skill, adapted, lift, (pick_rollout, correction_rollout))
    typer.echo(f"Report: {write_report_json(out / 'report.json', report)}")


def write_report_json(path: Path, report: dict[str, Any]) -> Path:
    """Write ``report`` as indented JSON to ``path`` atomically (the old file or the new one); returns it."""
    text = json.dumps(report, indent=2)
    with open_for_writing(path, "JSON report", binary=False) as handle:
        handle.write(text)
    return path


def _check_demo_options(out: Path, duration: float, seed: int) -> None:
    """Exit 2 with one line for a duration outside [MIN_DURATION_S, MAX_DURATION_S] s, a bad seed or an
    output folder that cannot take the demo's files."""
    if not (math.isfinite(duration) and MIN_DURATION_S <= duration <= MAX_DURATION_S):
        _bad(
            "--duration",
            f"{duration:g} s is not allowed; give {MIN_DURATION_S:g} to {MAX_DURATION_S:g} s "
            f"(at least {round(MIN_DURATION_S * 1000)} control ticks at 1 kHz)",
        )
    _check_seed(seed)
    _check_output_folder("--out", out, list(DEMO_FILES))


@dataclass(frozen=True)
class _Learned:
    """The learned skill and what the figures reuse: demos, phases (Q,), KMP covariance (Q, 3, 3), and the
    covariance reproduction error (relative, per reference phase)."""

    demos: Any
    skill: Any
    phases: np.ndarray
    covariance: np.ndarray
    error: np.ndarray


def _learn_skill(out: Path, rng: np.random.Generator) -> _Learned:
    """Learn the "approach" skill from the bundled demonstrations; write skill.png and print its figures."""
    from sctqp.cylinder import GeneralizedCylinder
    from sctqp.demos import load_example_demonstrations
    from sctqp.skills import Skill
    from sctqp.viz import plot_skill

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
    return _Learned(demos, skill, phases, covariance, error)


def _run_scripted_users(out: Path, setup: Any, skill: Any, duration: float, report: dict[str, Any]) -> None:
    """Run each scripted user for ``duration`` s: report["runs"][name], a printed line, rollout_<name>.png."""
    from sctqp.viz import plot_rollout

    typer.echo(
        f"Closed loop at 1 kHz, {duration:g} s per scripted user (level: 0 on the directrix, 1 on the wall):"
    )
    for name, user in setup.users.items():
        rollout = setup.loop.run(user, duration, q0=setup.q_start)
        summary = rollout.summary()
        summary["max_depth_beyond_wall_m"] = rollout.depth_beyond_wall(skill.cylinder)
        report["runs"][name] = summary
        typer.echo(_format_summary(name, summary))
        plot_rollout(out / f"rollout_{name}.png", rollout, skill.cylinder, title=f"user: {name}")


def _run_correction_mode(out: Path, setup: Any, learned: _Learned, report: dict[str, Any]) -> tuple[Any, Any]:
    """The correction mode in closed loop: report["correction"], printed lines, correction.png and
    rollout_correction.png; returns the rollout and the adapted cylinder."""
    from sctqp.viz import plot_rollout, plot_skill

    skill, phases = learned.skill, learned.phases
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
    report["correction"]["section_area_ratio_range"] = [float(area_ratio.min()), float(area_ratio.max())]
    typer.echo(
        f"  corrected at s = {log.phase:.2f}: directrix moved by up to {1e3 * displacement.max():.1f} mm "
        f"(at the goal: {1e3 * displacement[-1]:.2f} mm); section areas "
        f"{100 * area_ratio.min():.0f}-{100 * area_ratio.max():.0f} % of the learned ones"
    )
    typer.echo(_format_summary("correction run", summary))
    plot_skill(
        out / "correction.png",
        learned.demos,
        phases,
        skill.kmp.predict_mean_without_corrections(phases),
        learned.covariance,
        adapted,
        reference_cylinder=skill.original_cylinder,
        adapted_mean=skill.kmp.predict_mean(phases),
        reference_label="learned (before the correction)",
        title="Skill adapted in correction mode: adapted mean (red), learned mean (blue)",
    )
    plot_rollout(out / "rollout_correction.png", correction_rollout, adapted, title="correction mode run")
    return correction_rollout, adapted


def _run_pick_template(
    out: Path, setup: Any, skill: Any, rng: np.random.Generator, report: dict[str, Any]
) -> tuple[Any, Any]:
    """The pick template in closed loop: report["template"], printed lines, rollout_template.png; returns the
    rollout and the lift skill."""
    from sctqp.viz import plot_rollout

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
    return pick_rollout, lift


def _write_scene(
    out: Path, setup: Any, skill: Any, adapted: Any, lift: Any, rollouts: tuple[Any, Any]
) -> None:
    """scene.html: the pick (rollouts[0]) animated, the learned, adapted and lift tubes, the pick's and the
    correction run's (rollouts[1]) paths, the table and the bottle, framed to fill the view."""
    from sctqp.robot.resources import find_model_file
    from sctqp.viz import SkillScene

    rollout, correction_rollout = rollouts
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
        *(c.section_boundaries(8).reshape(-1, 3) for c in (skill.original_cylinder, adapted, lift.cylinder)),
    ]
    scene.frame(np.concatenate(framed), direction=(1.0, -1.3, 0.6), margin=1.05)
    path = scene.save_html(out / "scene.html")
    typer.echo(f"  meshcat scene: {path}")


def _run_correction(setup: Any) -> tuple[Any, Any]:
    """Closed-loop correction: forward for 1.5 s, correction (push +z) for 0.6 s, forward again for 5.9 s."""
    from sctqp.sim.users import ConstantUser, ScheduledUser
    from sctqp.templates.supervisors import CorrectionSupervisor

    along = setup.users["along_directrix"]
    user = ScheduledUser([(0.0, along), (1.5, ConstantUser([0.0, 0.0, 1.0])), (2.1, along)])
    supervisor = CorrectionSupervisor(setup.skill, setup.controller, user, triggers=[1.5, 2.1])
    rollout = setup.loop.run(supervisor, 8.0, q0=setup.q_start)
    return rollout, supervisor.log[-1]


def _run_pick(setup: Any, approach: Any, rng: np.random.Generator) -> tuple[Any, list, Any, float]:
    """The pick template (approach, descend, grasp, lift, hold) on the arm and the scene's bottle."""
    from sctqp.skills import Skill
    from sctqp.study.users import PickIntent
    from sctqp.tasks.pick import build_pick_template
    from sctqp.templates.supervisors import TemplateSupervisor
    from sctqp.trials.view import PersonViewUser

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
