"""``sctqp teleop`` (drive it live) and ``sctqp study`` (the assistance study)."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Annotated

import typer

from sctqp.cli._app import (
    INPUT_DEVICES,
    SKILL_SUFFIX,
    TEMPLATE_SUFFIX,
    _bad,
    _check_output_folder,
    _fail,
    app,
)
from sctqp.cli.skills import _check_source

#: The conditions a person can drive live (the autonomous reference ignores its user).
LIVE_CONDITIONS = ("C0", "C1", "C2", "C3")
#: ``--input script:FILE``: a key script (:mod:`sctqp.teleop.script`).
SCRIPT_PREFIX = "script:"
#: ``sctqp study``'s simulated users per cell without ``--users``: the full study, and ``--quick``.
STUDY_USERS = 50
QUICK_USERS = 3
#: The fewest users per cell whose summary judges the targets (``sctqp.study.analysis.MIN_USERS_FOR_TARGETS``,
#: repeated here so that the help does not import the analysis).
TARGET_USERS = 20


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
        str,
        typer.Option(
            "--input",
            help="keyboard (this terminal, in the foreground: under timeout use 'timeout --foreground'), "
            "gamepad (evdev), none (no device: the arm holds; for a look at the live view, tests, demos) or "
            "script:FILE (timed keys, one 'TIME KEY [HOLD]' a line: at TIME s of session time press KEY, a "
            "key of the key map or 'space'; a move key is held HOLD s; e.g. '0.5 w 2.0' then '3.0 q'); none "
            "and scripts never touch the terminal",
        ),
    ] = "keyboard",
    rate: Annotated[
        float,
        typer.Option(
            help="control rate in Hz, a divisor of the 1000 Hz physics rate (1000, 500, 250, 200, 125, 100); "
            "on a loaded machine the session lowers it by itself"
        ),
    ] = 1000.0,
    live_view: Annotated[bool, typer.Option("--view/--no-view", help="serve the live meshcat view")] = True,
    duration: Annotated[
        float | None, typer.Option(help="stop after this many seconds (default: until you quit)")
    ] = None,
    condition: Annotated[
        str,
        typer.Option(
            help="the study's condition: C2 (the full template: it grasps by itself), C0 (no assistance, "
            "your gripper key), C1 (the template, your gripper key), C3 (C2 with correction by driving)"
        ),
    ] = "C2",
    task: Annotated[
        str,
        typer.Option(
            help="the study's task: T1 (pick the bottle), T2 (the bottle perceived off where it stands), T3 "
            "(a box near the approach path)"
        ),
    ] = "T1",
    host: Annotated[
        str,
        typer.Option(
            help="the address the live view's page listens on (127.0.0.1: this machine only; 0.0.0.0 serves "
            "the scene to the whole network)"
        ),
    ] = "127.0.0.1",
) -> None:
    """Drive the simulated arm live under shared control, from the keyboard, a gamepad or a key script.

    A skill file drives the task's template with it as the approach; a template file (sctqp.templates.files)
    runs instead of the task's template, on its own skill files; a skill in the bottle's frame (sctqp record,
    sctqp learn) is anchored where the scene's bottle stands. The MuJoCo loop runs paced to the wall
    clock; a status line in the terminal shows the state, phase, level, status, real-time factor and missed
    deadlines; --view serves a live meshcat view (robot, table, bottle, tube, directrix, command arrow) from a
    server that ends with the session, however it ends.

    Writes: nothing (the terminal status line and the live view only).
    """
    from sctqp.teleop.local_meshcat_server import host_problem
    from sctqp.teleop.sources import source_problem

    problem = source_problem(source)
    if problem is not None and os.path.lexists(source):  # a directory, a FIFO...: say what it is
        _fail(problem)
    _check_source(source)
    if problem is not None:
        _fail(problem)
    script = input_device.startswith(SCRIPT_PREFIX)
    if input_device not in INPUT_DEVICES and not script:
        _bad("--input", f"{input_device!r} is not one of {', '.join(INPUT_DEVICES)} or {SCRIPT_PREFIX}FILE")
    if not (
        math.isfinite(rate) and 100.0 <= rate <= 1000.0 and abs(1000.0 / rate - round(1000.0 / rate)) < 1e-9
    ):
        _bad(
            "--rate",
            f"{rate:g} Hz is not allowed; give a divisor of 1000 Hz from 100 to 1000 (1000, 500, 250...)",
        )
    if duration is not None and not (math.isfinite(duration) and 0.0 < duration <= 86400.0):
        _bad("--duration", f"{duration:g} s is not allowed; give more than 0 and at most 86400 s")
    if condition not in LIVE_CONDITIONS:
        _bad("--condition", f"{condition!r} is not one of {', '.join(LIVE_CONDITIONS)}")
    from sctqp.tasks import task_names

    if task not in task_names():
        _bad("--task", f"{task!r} is not one of {', '.join(task_names())}")
    problem = host_problem(host)
    if problem is not None:
        _bad("--host", problem.removeprefix("--host "))
    if script:
        from sctqp.teleop.script import read_key_script

        read_key_script(Path(input_device[len(SCRIPT_PREFIX) :]))  # a bad script: one line, exit 2
    try:
        from sctqp.teleop.run import run_teleop
    except ImportError as error:
        _fail(f"live teleoperation is not available in this installation ({error})")
    code = run_teleop(
        source,
        input_device=input_device,
        control_rate=rate,
        view=live_view,
        duration=duration,
        condition=condition,
        host=host,
        task=task,
    )
    raise typer.Exit(code=int(code))


@app.command()
def study(
    out: Annotated[
        Path, typer.Option(help="output folder: trials.csv, the summary and throughput tables, figures")
    ] = Path("out/study"),
    quick: Annotated[
        bool,
        typer.Option(
            help="a smoke run: T1, C0 and C2, moderate and severe, every interface (12 cells), "
            f"{QUICK_USERS} users a cell unless --users says otherwise: too few to judge the targets"
        ),
    ] = False,
    users: Annotated[
        int | None,
        typer.Option(
            help="simulated users per cell (user seeds 0 to N-1, the same people in every cell); fewer than "
            f"{TARGET_USERS} is too few to judge the study's targets",
            show_default=f"{STUDY_USERS}; {QUICK_USERS} with --quick",
        ),
    ] = None,
    engine: Annotated[str, typer.Option(help="local (processes) or ray")] = "local",
    address: Annotated[str, typer.Option(help="a Ray cluster's address (with --engine ray)")] = "",
    workers: Annotated[int, typer.Option(help="processes or Ray CPUs (0: every CPU)")] = 0,
    max_time: Annotated[
        float, typer.Option(help="a trial's time limit in simulated seconds, more than 0 and at most 3600")
    ] = 60.0,
) -> None:
    """Run the assistance study (as experiments/assistance.py does) and write its summary and figures.

    The tasks (T1-T3), conditions (C0-C3, auto), joysticks and severities are defined at the top of
    EXPERIMENTS.md. The full grid is 192 cells of 50 users (9,600 trials, about an hour on 2 cores).

    One run per folder: the run holds OUT/.study.lock until it ends; a second run into OUT is refused (exit
    2, naming the owner's PID, host and start), and the lock of a killed run is taken over. Lines of
    trials.csv that are not whole trial rows are skipped by the report, each named by its line number.

    Writes: OUT/trials.csv (every finished trial appended; a rerun skips the trials already there), the
    summary and throughput tables and the figures in OUT.
    """
    from sctqp.study.runner import ENGINES

    if engine not in ENGINES:
        _bad("--engine", f"{engine!r} is not an engine; give one of {', '.join(ENGINES)}")
    if users is not None and users < 1:
        _bad(
            "--users",
            f"{users} is not allowed; give an integer >= 1 (without --users: {STUDY_USERS}, or {QUICK_USERS} "
            "with --quick)",
        )
    if workers < 0:
        _bad("--workers", f"{workers} is not allowed; give an integer >= 1 (or 0 for every CPU)")
    if not (math.isfinite(max_time) and 0.0 < max_time <= 3600.0):
        _bad("--max-time", f"{max_time:g} s is not allowed; give more than 0 and at most 3600 s")
    from sctqp.study.analysis import SUMMARY_FILE, THROUGHPUT_FILE

    _check_output_folder("--out", out, ["trials.csv", SUMMARY_FILE, THROUGHPUT_FILE])
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")
    from sctqp.study.analysis import write_report
    from sctqp.study.lock import study_lock
    from sctqp.study.runner import quick_grid, run_grid, study_grid

    if users is None:
        users = QUICK_USERS if quick else STUDY_USERS
    specs = quick_grid(users, max_time) if quick else study_grid(users, max_time=max_time)
    with study_lock(out):  # the whole run, the report included; refused here if another run holds OUT
        counts = run_grid(specs, out, engine=engine, workers=workers or None, address=address or None)
        typer.echo(f"{counts['ran']} trials run, {counts['skipped']} already done, of {counts['total']}")
        typer.echo(write_report(out))
