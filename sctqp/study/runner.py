"""The assistance study's runner: a grid of independent, seeded trials on local processes or a Ray cluster.

A trial is a :class:`TrialSpec` (task, condition, interface, severity, user seed, perception error);
:func:`run_spec` runs it in any process and returns its CSV row. The simulated user is drawn from the user
seed alone, so the same person (and, in T2, the same bottle placement) runs every condition, severity grade
and interface: the comparisons are paired. :func:`run_grid` appends every finished trial to ``trials.csv``
(one writer: the calling process) and skips trials already there, so an interrupted run resumes.

The grid (:func:`study_grid`) is ordered users-outermost: a run stopped early leaves every cell with the
same number of users, give or take one.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.skills import Skill
from sctqp.study.lock import study_lock
from sctqp.study.trials_file import COLUMNS, KEY_COLUMNS, TrialsLog, load_trials, read_trials, row_key
from sctqp.study.workers import limit_threads, worker_init
from sctqp.tasks.pick import PERCEPTION_ERRORS
from sctqp.tasks.pick import PICK_TASKS as TASKS

__all__ = [
    "COLUMNS",
    "ENGINES",
    "KEY_COLUMNS",
    "QUICK_CONDITIONS",
    "QUICK_SEVERITIES",
    "SEVERITIES",
    "STUDY_INTERFACES",
    "TASK_CONDITIONS",
    "TrialSpec",
    "quick_grid",
    "read_trials",
    "run_grid",
    "run_spec",
    "study_grid",
]

#: Conditions run per task (T3 replaces C1 by C3, the correction mode, and C3b, its second trial in the
#: same room on the skills the first one corrected).
TASK_CONDITIONS: dict[str, tuple[str, ...]] = {
    "T1": ("C0", "C1", "C2", "auto"),
    "T2": ("C0", "C1", "C2", "auto"),
    "T3": ("C0", "C2", "C3", "C3b", "auto"),
}
SEVERITIES = ("none", "mild", "moderate", "severe")
#: The trial's interface names (``run_trial``); the user model spells them "3-axis" / "2-axis" / "keyboard".
STUDY_INTERFACES = ("3axis", "2axis", "keyboard")
_USER_INTERFACE = {"3axis": "3-axis", "2axis": "2-axis", "keyboard": "keyboard"}
QUICK_CONDITIONS = ("C0", "C2")
QUICK_SEVERITIES = ("moderate", "severe")
ENGINES = ("local", "ray")
#: Conditions in which the system closes the gripper (the simulated participant is told so).
_AUTOMATIC_GRIPPER = frozenset({"C2", "C3", "C3b", "auto"})


@dataclass(frozen=True)
class TrialSpec:
    """One trial of the grid: task ("T1"-"T3"), condition, interface ("3axis"/"2axis"/"keyboard"), severity,
    user_seed (seeds the user and the task placement), perception_error (m, T2), max_time (s)."""

    task: str
    condition: str
    interface: str
    severity: str
    user_seed: int
    perception_error: float = 0.0
    max_time: float = 60.0

    def key(self) -> tuple[str, str, str, str, int, float]:
        """The identity of the trial in trials.csv (perception error rounded to 0.1 mm)."""
        return (
            self.task,
            self.condition,
            self.interface,
            self.severity,
            int(self.user_seed),
            round(float(self.perception_error), 4),
        )


def _check_users(users: int) -> int:
    if isinstance(users, bool) or not isinstance(users, (int, np.integer)) or users < 1:
        raise InvalidParameterError(
            f"users must be an integer >= 1 (simulated users per cell), got {users!r}"
        )
    return int(users)


def study_grid(
    users: int,
    *,
    tasks: Sequence[str] = TASKS,
    severities: Sequence[str] = SEVERITIES,
    interfaces: Sequence[str] = STUDY_INTERFACES,
    conditions: Sequence[str] | None = None,
    first_seed: int = 0,
    max_time: float = 60.0,
) -> list[TrialSpec]:
    """The full study: per task its :data:`TASK_CONDITIONS` (or those of ``conditions`` it has), T2 at every
    perception error of :data:`~sctqp.tasks.pick.PERCEPTION_ERRORS`, every severity and interface;
    ``users`` user seeds from ``first_seed``, users outermost.

    Raises:
        InvalidParameterError: users < 1, or an unknown task, severity, interface or condition.
    """
    users = _check_users(users)
    for name, values, allowed in (
        ("tasks", tasks, TASKS),
        ("severities", severities, SEVERITIES),
        ("interfaces", interfaces, STUDY_INTERFACES),
        ("conditions", conditions or (), ("C0", "C1", "C2", "C3", "C3b", "auto")),
    ):
        unknown = [v for v in values if v not in allowed]
        if unknown:
            raise InvalidParameterError(f"{name} must be drawn from {allowed}, got {unknown}")
    if not (isinstance(max_time, (int, float)) and math.isfinite(max_time) and max_time > 0):
        raise InvalidParameterError(f"max_time must be a duration > 0 s, got {max_time!r}")
    cells: list[tuple[str, str, str, str, float]] = []
    for task in tasks:
        errors = PERCEPTION_ERRORS if task == "T2" else (0.0,)
        task_conditions = [c for c in TASK_CONDITIONS[task] if conditions is None or c in conditions]
        for error in errors:
            for interface in interfaces:
                for severity in severities:
                    for condition in task_conditions:
                        cells.append((task, condition, interface, severity, float(error)))
    return [
        TrialSpec(task, condition, interface, severity, seed, error, float(max_time))
        for seed in range(first_seed, first_seed + users)
        for task, condition, interface, severity, error in cells
    ]


def quick_grid(users: int = 3, max_time: float = 60.0) -> list[TrialSpec]:
    """The smoke grid: T1, teleoperation (C0) and the full template (C2), moderate and severe impairment,
    every interface, ``users`` users per cell."""
    return study_grid(
        users, tasks=("T1",), severities=QUICK_SEVERITIES, conditions=QUICK_CONDITIONS, max_time=max_time
    )


def _format(value: object) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value)
    if value is None:
        return ""
    return str(value)


def _study_user(spec: TrialSpec) -> object:
    """The spec's simulated participant, seeded by its user seed (a fresh one gives the same person)."""
    from sctqp.study.users import SampledUser, make_user

    rng = np.random.default_rng(spec.user_seed)
    user = make_user(
        spec.severity,
        _USER_INTERFACE[spec.interface],
        rng,
        "pick_obstacle" if spec.task == "T3" else "pick",
        automatic_gripper=spec.condition in _AUTOMATIC_GRIPPER,
    )
    return SampledUser(user, rate_hz=100.0)


def kept_from_first_trial(spec: TrialSpec) -> dict[str, Skill] | None:
    """C3b's first trial: the same person in the same room under C3; the skills it corrected, kept as files
    and read back (:mod:`sctqp.trials.kept_corrections`), or None when it corrected nothing."""
    from sctqp.trials.kept_corrections import keep_corrections, load_kept_corrections
    from sctqp.trials.settings import TrialSettings
    from sctqp.trials.trial import Trial

    settings = TrialSettings(spec.task, "C3", spec.user_seed, spec.interface, spec.severity, spec.max_time,
                             spec.perception_error)  # fmt: skip
    trial = Trial(settings)
    user = _study_user(spec)
    while not trial.done:
        trial.tick(user)  # type: ignore[arg-type]
    if trial.correction is None or not trial.correction.started:
        return None
    with tempfile.TemporaryDirectory(prefix="sctqp-kept-") as folder:
        keep_corrections(trial, folder)
        return load_kept_corrections(folder, (settings.task, int(settings.seed), settings.arm))


def run_spec(spec: TrialSpec) -> dict[str, str]:
    """Run one trial (in whatever process calls it) and return its CSV row (:data:`COLUMNS`, as strings).

    C3b runs C3's trial first (:func:`kept_from_first_trial`) and measures the second, on its kept skills."""
    from sctqp.study.trial import run_trial

    started = time.perf_counter()
    kept = kept_from_first_trial(spec) if spec.condition == "C3b" else None
    result = run_trial(
        spec.task,
        spec.condition,
        _study_user(spec),  # type: ignore[arg-type]
        spec.user_seed,
        interface=spec.interface,
        severity=spec.severity,
        max_time=spec.max_time,
        perception_error=spec.perception_error,
        skills=kept,
    )
    wall = time.perf_counter() - started
    row = result.row()
    row["perception_error"] = spec.perception_error
    row["states"] = ">".join(result.states)
    row["wall_s"] = wall
    row["max_time"] = spec.max_time
    return {column: _format(row.get(column)) for column in COLUMNS}


_limit_threads = limit_threads  # the old private name


def _result_or_report(get: Callable[[], dict[str, str]], spec: TrialSpec) -> dict[str, str] | None:
    """A finished trial's row, or None after printing why it failed (the grid goes on; a rerun retries it)."""
    try:
        return get()
    except Exception as error:  # a failed trial must not lose the others' results
        print(f"trial {spec} failed: {type(error).__name__}: {error}", file=sys.stderr)
        return None


def _local_results(specs: list[TrialSpec], workers: int) -> Iterator[dict[str, str]]:
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = "1"  # inherited by the spawned workers before they import numpy
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=worker_init,  # one BLAS thread; the worker ends when this process does
        initargs=(os.getpid(),),
    )
    try:
        pending: set[Future] = set()
        futures_spec: dict[Future, TrialSpec] = {}

        def submit(spec: TrialSpec) -> None:
            future = pool.submit(run_spec, spec)
            futures_spec[future] = spec
            pending.add(future)

        queue = iter(specs)
        # keep a bounded number of trials in flight, so the results come back in grid order, roughly
        for spec in queue:
            submit(spec)
            if len(pending) >= 4 * workers:
                break
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                row = _result_or_report(future.result, futures_spec.pop(future))
                if row is not None:
                    yield row
                spec = next(queue, None)
                if spec is not None:
                    submit(spec)
    finally:  # stopped early (an error, ^C, the caller stopped reading): run no queued trial
        pool.shutdown(wait=True, cancel_futures=True)


def _ray_results(specs: list[TrialSpec], workers: int, address: str | None) -> Iterator[dict[str, str]]:
    try:
        import ray
    except ImportError as error:
        raise InvalidParameterError(
            "engine 'ray' needs the ray package (pip install 'sctqp[study]'), which is not importable"
        ) from error
    env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, runtime_env={"env_vars": env})
        else:
            ray.init(num_cpus=workers, include_dashboard=False, runtime_env={"env_vars": env})
    try:
        remote = ray.remote(num_cpus=1)(run_spec)
        in_flight = 4 * max(1, int(ray.available_resources().get("CPU", workers)))
        queue = iter(specs)
        refs_spec = {}
        pending = []

        def submit(spec: TrialSpec) -> None:
            ref = remote.remote(spec)
            refs_spec[ref] = spec
            pending.append(ref)

        for spec in itertools.islice(queue, in_flight):
            submit(spec)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                row = _result_or_report(lambda ref=ref: ray.get(ref), refs_spec.pop(ref))
                if row is not None:
                    yield row
                spec = next(queue, None)
                if spec is not None:
                    submit(spec)
    finally:
        if started_here:
            ray.shutdown()


def _progress_bar(engine: str, workers: int, total: int, progress: bool):  # a tqdm or None
    if not (progress and total):
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is in the study extra
        return None
    return tqdm(total=total, unit="trial", desc=f"{engine} x{workers}", smoothing=0.05)


def _append_results(
    results: Iterator[dict[str, str]],
    log: TrialsLog,
    bar: Any,  # a tqdm or None
    on_row: Callable[[dict[str, str]], None] | None,
) -> int:
    """Append every row of ``results`` to ``log`` as it comes; returns how many."""
    ran = 0
    try:
        for row in results:
            log.append(row)
            ran += 1
            if on_row is not None:
                on_row(row)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{row['task']} {row['condition']} {row['severity']}", refresh=False)
    finally:
        close = getattr(results, "close", None)
        if close is not None:
            close()  # a generator stopped early shuts its workers down now, not at garbage collection
        if bar is not None:
            bar.close()
    return ran


def run_grid(
    specs: Iterable[TrialSpec],
    out: Path,
    *,
    engine: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    on_row: Callable[[dict[str, str]], None] | None = None,
) -> dict[str, int]:
    """Run the trials of ``specs`` not yet in ``out/trials.csv`` and append each as it finishes.

    The run holds the folder's lock (:func:`sctqp.study.lock.study_lock`, re-entrant: a caller may hold it
    already) from reading trials.csv to its last row: a second run into the folder is refused. A trial counts
    as done when trials.csv has a good row of it (:func:`sctqp.study.trials_file.load_trials`); each new row
    is appended whole and fsync'd (:class:`~sctqp.study.trials_file.TrialsLog`).

    Args:
        specs: the grid (:func:`study_grid`, :func:`quick_grid`); out: the output folder (created).
        engine: "local" (a pool of spawned processes, one BLAS thread each) or "ray" (a local Ray instance of
            ``workers`` CPUs, or the cluster at ``address``). workers: processes (default: the CPU count).
        progress: show a progress bar (tqdm, if installed). on_row: called with every new row.

    Returns:
        {"total": trials in the grid, "skipped": already in trials.csv, "ran": run now}.

    Raises:
        InvalidParameterError: an unknown engine, workers < 1, or ray asked for but not installed.
        StudyLockedError: another run holds the folder. InvalidFileError: trials.csv has another header.
    """
    if engine not in ENGINES:
        raise InvalidParameterError(f"engine must be one of {ENGINES}, got {engine!r}")
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise InvalidParameterError(f"workers must be an integer >= 1, got {workers!r}")
    specs = list(specs)
    out = Path(out)
    path = out / "trials.csv"
    with study_lock(out):
        done = {row_key(row) for row in load_trials(path).rows}
        todo = [spec for spec in specs if spec.key() not in done]
        with TrialsLog(path) as log:
            if log.dropped:
                print(
                    f"{path}: cut an unfinished last line ({log.dropped} bytes, from a run stopped while "
                    "writing it); its trial runs again",
                    file=sys.stderr,
                )
            results = (
                _local_results(todo, int(workers))
                if engine == "local"
                else _ray_results(todo, int(workers), address)
            )
            bar = _progress_bar(engine, int(workers), len(todo), progress)
            ran = _append_results(results, log, bar, on_row)
    return {"total": len(specs), "skipped": len(specs) - len(todo), "ran": ran}
