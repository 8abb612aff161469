"""Closed-loop throughput: where a tick's time goes, the rate options, and two trees interleaved.

    python benchmarks/loop_profile.py profile             # per-tick breakdown, 1 kHz control, 1 kHz physics
    python benchmarks/loop_profile.py options             # real-time factor and max level per rate option
    python benchmarks/loop_profile.py compare BASE NEW    # real-time factor of two source trees, interleaved
    python benchmarks/loop_profile.py study [BASE] NEW    # the study's trials: real-time factor per condition
    python benchmarks/loop_profile.py study-profile [ROOT] --runs 5   # one study trial's per-tick breakdown
                                                          # (BASE given: interleaved, and the rows compared)

Every run is ``build_panda_setup(rng=np.random.default_rng(0))`` then ``setup.loop.run(random user, 20 s,
q0=setup.q_start)`` unless said otherwise; the real-time factor is simulated time / wall time of ``run``.
``options`` also runs the adversarial users of tests/test_closed_loop.py (4 users x 2 row modes x 5 s, on the
learned and the analytic cylinder) at each option and reports the end-effector's max level (MuJoCo's site).
Run with OPENBLAS_NUM_THREADS=1 (set here for the workers).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

#: (name, control rate Hz, physics step s)
OPTIONS: tuple[tuple[str, float, float], ...] = (
    ("control 1 kHz, physics 1 ms (default)", 1000.0, 0.001),
    ("control 500 Hz, physics 1 ms", 500.0, 0.001),
    ("control 500 Hz, physics 2 ms", 500.0, 0.002),
    ("control 250 Hz, physics 1 ms", 250.0, 0.001),
)


def _import_tree(root: Path) -> None:
    """Put ``root`` first on sys.path and check that sctqp is imported from it."""
    sys.path.insert(0, str(root))
    import sctqp

    if not Path(sctqp.__file__).resolve().is_relative_to(root.resolve()):
        raise SystemExit(f"sctqp imported from {sctqp.__file__}, not from {root}")


def _real_time_factors(seconds: float, runs: int, control_rate: float) -> list[float]:
    """Real-time factors of ``runs`` random-user runs of ``seconds`` s (after a 1 s warm-up run)."""
    import numpy as np

    from sctqp.sim.scenarios import build_panda_setup

    setup = build_panda_setup(rng=np.random.default_rng(0), control_rate=control_rate)
    setup.loop.run(setup.users["random"], 1.0, q0=setup.q_start)
    factors = []
    for _ in range(runs):
        rollout = setup.loop.run(setup.users["random"], seconds, q0=setup.q_start)
        factors.append(float(rollout.summary()["real_time_factor"]))
    return factors


def _timed(function: Callable, totals: dict[str, int], key: str) -> Callable:
    """``function`` wrapped to add its wall time (ns) to ``totals[key]``."""
    clock = time.perf_counter_ns

    def wrapper(*args: object, **kwargs: object) -> object:
        start = clock()
        result = function(*args, **kwargs)
        totals[key] += clock() - start
        return result

    return wrapper


def profile(seconds: float) -> dict[str, object]:
    """Mean per-tick cost (us) of the user, the controller step, MujocoArm.drive (of which mj_step), the
    site read and the rest (observation, logging, the loop), from wrappers; and the unwrapped factor."""
    import mujoco
    import numpy as np

    import sctqp.sim.scene as scene
    from sctqp.sim.scenarios import build_panda_setup

    setup = build_panda_setup(rng=np.random.default_rng(0))
    loop, arm, controller = setup.loop, setup.arm, setup.controller
    user = setup.users["random"]
    loop.run(user, 1.0, q0=setup.q_start)
    unwrapped = loop.run(user, seconds, q0=setup.q_start).summary()["real_time_factor"]
    totals = dict.fromkeys(("user", "controller step", "drive", "mj_step", "ee_position + q"), 0)
    raw_step = mujoco.mj_step
    timed_user = _timed(user, totals, "user")
    controller.step = _timed(controller.step, totals, "controller step")  # instance attributes: the loop
    arm.drive = _timed(arm.drive, totals, "drive")  # binds them at the start of run()
    position, joints = arm.ee_position, arm.q
    arm.ee_position = _timed(position, totals, "ee_position + q")
    arm.q = _timed(joints, totals, "ee_position + q")

    class _TimedMujoco:
        def __getattr__(self, name: str) -> object:
            return getattr(mujoco, name)

        mj_step = staticmethod(_timed(raw_step, totals, "mj_step"))

    scene.mujoco = _TimedMujoco()  # type: ignore[assignment]
    try:
        rollout = loop.run(timed_user, seconds, q0=setup.q_start)
    finally:
        scene.mujoco = mujoco
        for name in ("step",):
            delattr(controller, name)
        for name in ("drive", "ee_position", "q"):
            delattr(arm, name)
    n = rollout.n_ticks
    per_tick = {key: value / n / 1e3 for key, value in totals.items()}
    wall_us = rollout.wall_time_s / n * 1e6
    per_tick["drive without mj_step"] = per_tick["drive"] - per_tick["mj_step"]
    accounted = (
        per_tick["user"] + per_tick["controller step"] + per_tick["drive"] + per_tick["ee_position + q"]
    )
    per_tick["rest (observation, logging, loop, wrappers)"] = wall_us - accounted
    return {
        "ticks": n,
        "wall_per_tick_us (wrapped)": wall_us,
        "mean_per_tick_us": per_tick,
        "real_time_factor (unwrapped)": unwrapped,
        "median_solve_time_s": rollout.summary()["median_solve_time_s"],
    }


def _adversarial_max_level(control_rate: float, timestep: float) -> dict[str, float]:
    """Max MuJoCo-site level per user over the adversarial users of tests/test_closed_loop.py."""
    import numpy as np

    from sctqp.control import ControllerConfig, CylinderRowSettings, LinearVelocityMapping, SharedController
    from sctqp.cylinder import GeneralizedCylinder
    from sctqp.cylinder.examples import analytic_approach_cylinder
    from sctqp.demos import load_example_demonstrations
    from sctqp.learning import KMP
    from sctqp.robot import RobotModel
    from sctqp.robot.ik import solve_position_ik
    from sctqp.sim import MujocoArm
    from sctqp.sim import users as scripted
    from sctqp.sim.loop import ClosedLoop

    users = {
        "random": lambda: scripted.RandomUser(np.random.default_rng(1), hold_time=0.25),
        "outward_push": lambda: scripted.OutwardPushUser(forward=0.3),
        "oscillating": lambda: scripted.OscillatingUser(
            axis=(0.0, 1.0, 1.0), frequency=3.0, offset=(0.3, 0.0, 0.0)
        ),
        "stuck": lambda: scripted.StuckUser((1.0, -1.0, 1.0)),
    }
    robot = RobotModel.panda()
    arm = MujocoArm.panda(robot, timestep=timestep)
    learned = GeneralizedCylinder.from_kmp(
        KMP.fit(load_example_demonstrations(), rng=np.random.default_rng(0))
    )
    worst: dict[str, float] = {}
    for cylinder_name, cylinder in (("learned", learned), ("analytic", analytic_approach_cylinder())):
        q0 = solve_position_ik(robot, cylinder.centers[10], robot.q_home)
        for mode in ("polytope", "barrier"):
            config = ControllerConfig(rows=CylinderRowSettings(mode=mode), dt=1.0 / control_rate)
            controller = SharedController(robot, cylinder, LinearVelocityMapping("world"), config)
            loop = ClosedLoop(arm, controller, control_rate=control_rate)
            for name, make_user in users.items():
                rollout = loop.run(make_user(), 5.0, q0=q0)
                levels = cylinder.levels(rollout.ee_position)
                level = float(levels.max()) if np.all(np.isfinite(levels)) else float("inf")
                key = f"{cylinder_name}/{mode}/{name}"
                worst[key] = level
                if arm.warnings():
                    worst[key + " MUJOCO WARNINGS"] = 1.0
    return worst


def options(seconds: float, runs: int) -> dict[str, object]:
    """Real-time factor (median, min, max of ``runs``) and max level over the adversarial users per option."""
    import numpy as np

    from sctqp.sim import MujocoArm
    from sctqp.sim.loop import ClosedLoop
    from sctqp.sim.scenarios import build_panda_setup

    results: dict[str, object] = {}
    setups = {}
    for name, rate, timestep in OPTIONS:
        setup = build_panda_setup(rng=np.random.default_rng(0), control_rate=rate)
        if timestep != setup.arm.timestep:
            setup.arm = MujocoArm.panda(setup.robot, timestep=timestep)
            setup.loop = ClosedLoop(setup.arm, setup.controller, control_rate=rate)
        setup.loop.run(setup.users["random"], 1.0, q0=setup.q_start)
        setups[name] = setup
    factors: dict[str, list[float]] = {name: [] for name, _, _ in OPTIONS}
    for _ in range(runs):  # interleaved: one run of each option per round
        for name, _, _ in OPTIONS:
            setup = setups[name]
            rollout = setup.loop.run(setup.users["random"], seconds, q0=setup.q_start)
            factors[name].append(float(rollout.summary()["real_time_factor"]))
    for name, rate, timestep in OPTIONS:
        levels = _adversarial_max_level(rate, timestep)
        values = factors[name]
        results[name] = {
            "real_time_factor": {
                "median": float(np.median(values)),
                "min": min(values),
                "max": max(values),
            },
            "max_level": max(v for k, v in levels.items() if "WARNINGS" not in k),
            "mujoco_warnings": [k for k in levels if "WARNINGS" in k],
            "max_level_per_run": levels,
        }
        print(name, json.dumps(results[name]["real_time_factor"]), results[name]["max_level"], flush=True)
    return results


def compare(
    base: Path, new: Path, rounds: int, seconds: float, runs: int, control_rate: float
) -> dict[str, object]:
    """Worker subprocesses alternating between the trees (BASE, NEW, then NEW, BASE, ...)."""
    import numpy as np

    script = str(Path(__file__).resolve())
    samples: dict[str, list[float]] = {"base": [], "new": []}
    round_ratios = []
    for round_index in range(rounds):
        for name in ("base", "new") if round_index % 2 == 0 else ("new", "base"):
            root = base if name == "base" else new
            out = subprocess.run(
                [
                    *(sys.executable, script, "worker", str(root)),
                    *("--seconds", str(seconds), "--runs", str(runs), "--control-rate", str(control_rate)),
                ],
                check=True,
                capture_output=True,
                text=True,
                cwd=root,
            )
            factors = json.loads(out.stdout.strip().splitlines()[-1])
            samples[name].extend(factors)
            print(f"round {round_index} {name}: {', '.join(f'{f:.2f}' for f in factors)}", flush=True)
        last = slice(-runs, None)
        round_ratios.append(float(np.median(samples["new"][last]) / np.median(samples["base"][last])))
    summary: dict[str, object] = {}
    for name, values in samples.items():
        summary[name] = {
            "median": float(np.median(values)),
            "p10": float(np.percentile(values, 10)),
            "p90": float(np.percentile(values, 90)),
            "min": min(values),
            "max": max(values),
            "n": len(values),
        }
    summary["ratio_new_over_base"] = summary["new"]["median"] / summary["base"]["median"]  # type: ignore[index]
    summary["ratio_within_rounds"] = {  # each round's new / base: the neighbours share the machine's load
        "median": float(np.median(round_ratios)),
        "min": min(round_ratios),
        "max": max(round_ratios),
    }
    return summary


#: The study trials timed by ``study``: (task, condition, interface, severity) cells, each at STUDY_SEEDS.
STUDY_CELLS: tuple[tuple[str, str, str, str], ...] = (
    ("T1", "C0", "3axis", "moderate"),
    ("T1", "C1", "3axis", "moderate"),
    ("T1", "C2", "2axis", "severe"),
    ("T2", "auto", "3axis", "mild"),
    ("T3", "C3", "3axis", "moderate"),
)
STUDY_SEEDS = (0, 1, 2)


def _study_rows(seeds: tuple[int, ...]) -> list[dict[str, str]]:
    """The rows of :func:`sctqp.study.runner.run_spec` over STUDY_CELLS x ``seeds`` (after one warm-up trial
    that fills the per-process caches, as a study worker has them after its first trial)."""
    from sctqp.study.runner import TrialSpec, run_spec

    run_spec(TrialSpec("T1", "C2", "3axis", "none", 99, max_time=2.0))
    perception = {"T2": 0.02}
    rows = []
    for seed in seeds:
        for task, condition, interface, severity in STUDY_CELLS:
            start = time.process_time()
            row = run_spec(TrialSpec(task, condition, interface, severity, seed, perception.get(task, 0.0)))
            row["cpu_s"] = repr(time.process_time() - start)
            rows.append(row)
    return rows


def _study_worker(root: Path, seeds: tuple[int, ...]) -> list[dict[str, str]]:
    out = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "study-worker", str(root), "--seeds"]
        + [str(seed) for seed in seeds],
        check=True,
        capture_output=True,
        text=True,
        cwd=root,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _factor_summary(rows: list[dict[str, str]], clock: str = "wall_s") -> dict[str, dict[str, float]]:
    """Per condition and over all: median, p10 and min of the trials' simulated_s / ``clock`` ("wall_s" or
    "cpu_s", the process's CPU time: less disturbed by other processes on the machine), pooled (total
    simulated / total clock) and the simulated seconds."""
    import numpy as np

    groups: dict[str, list[tuple[float, float]]] = {}
    for row in rows:
        pair = (float(row["simulated_s"]), float(row[clock]))
        groups.setdefault(f"{row['task']}/{row['condition']}", []).append(pair)
        groups.setdefault("all", []).append(pair)
    summary = {}
    for name, pairs in groups.items():
        factors = [s / w for s, w in pairs]
        summary[name] = {
            "median": float(np.median(factors)),
            "p10": float(np.percentile(factors, 10)),
            "min": min(factors),
            "n": len(factors),
            "pooled": sum(s for s, _ in pairs) / sum(w for _, w in pairs),
            "simulated_s": sum(s for s, _ in pairs),
        }
    return summary


def _row_differences(base: list[dict[str, str]], new: list[dict[str, str]]) -> list[str]:
    """Every metric of the rows that differs (wall_s aside): exact for the discrete ones, relative for the
    continuous ones (reported with its size)."""
    differences = []
    for a, b in zip(base, new, strict=True):
        trial = f"{a['task']}/{a['condition']}/{a['user_seed']}"
        for column, value in a.items():
            if column in ("wall_s", "cpu_s") or value == b[column]:
                continue
            try:
                x, y = float(value), float(b[column])
            except ValueError:
                differences.append(f"{trial} {column}: {value} vs {b[column]}")
                continue
            size = abs(x - y) / max(abs(x), abs(y), 1e-12)
            differences.append(f"{trial} {column}: {x!r} vs {y!r} ({size:.1e})")
    return differences


def study_profile(repeats: int) -> dict[str, object]:
    """Per-tick cost (us) of the study trial of docs/decisions/0065-faster-trial-loop.md (T1, C2, a moderate
    3-axis user seed 4, 20 s without stopping at success): mj_step, the controller step, the user, the rest of
    the trial's loop; medians over ``repeats`` trials (after one warm-up), and the unwrapped real-time
    factor."""
    import mujoco
    import numpy as np

    import sctqp.sim.scene as scene
    from sctqp.control.controller import SharedController
    from sctqp.study.trial import run_trial
    from sctqp.study.users import make_user

    def trial(wrap: Callable[[Callable], Callable] | None = None) -> tuple[float, float, float, int]:
        user = make_user("moderate", "3-axis", np.random.default_rng(4), automatic_gripper=True)
        start, cpu_start = time.perf_counter(), time.process_time()
        result = run_trial("T1", "C2", wrap(user) if wrap else user, 4, stop_on_success=False, max_time=20.0)
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
        return result.simulated_s, wall, cpu, round(result.simulated_s * 100)

    trial()
    factors, cpu_factors = [], []
    for _ in range(repeats):
        simulated, wall, cpu, _ = trial()
        factors.append(simulated / wall)
        cpu_factors.append(simulated / cpu)
    rows: dict[str, list[float]] = {}
    raw_step, raw_controller_step = mujoco.mj_step, SharedController.step
    for _ in range(repeats):
        totals = dict.fromkeys(("mj_step", "controller step", "user"), 0)

        class _TimedMujoco:
            def __getattr__(self, name: str) -> object:
                return getattr(mujoco, name)

            mj_step = staticmethod(_timed(raw_step, totals, "mj_step"))

        scene.mujoco = _TimedMujoco()  # type: ignore[assignment]
        SharedController.step = _timed(raw_controller_step, totals, "controller step")  # type: ignore[method-assign]
        try:
            _, wall, _, ticks = trial(functools.partial(_timed, totals=totals, key="user"))
        finally:
            scene.mujoco = mujoco
            SharedController.step = raw_controller_step  # type: ignore[method-assign]
        per_tick = {key: value / ticks / 1e3 for key, value in totals.items()}
        per_tick["rest (trial loop, setup, wrappers)"] = wall / ticks * 1e6 - sum(per_tick.values())
        for key, value in per_tick.items():
            rows.setdefault(key, []).append(value)
    return {
        "real_time_factor (unwrapped)": {"median": float(np.median(factors)), "all": factors},
        "real_time_factor on CPU time (unwrapped)": {
            "median": float(np.median(cpu_factors)),
            "all": cpu_factors,
        },
        "median_per_tick_us": {key: float(np.median(values)) for key, values in rows.items()},
    }


def study(trees: list[Path], rounds: int, seeds: tuple[int, ...]) -> dict[str, object]:
    """Each tree's study trials in worker subprocesses (alternating between the trees when there are two):
    per-condition real-time factors, and (two trees) the metrics that differ between them."""
    names = ["base", "new"] if len(trees) == 2 else ["new"]
    roots = dict(zip(names, trees, strict=True))
    rows: dict[str, list[dict[str, str]]] = {name: [] for name in names}
    first: dict[str, list[dict[str, str]]] = {}
    for round_index in range(rounds):
        for name in names if round_index % 2 == 0 else names[::-1]:
            result = _study_worker(roots[name], seeds)
            first.setdefault(name, result)
            rows[name].extend(result)
            factors = [_factor_summary(result, clock)["all"]["median"] for clock in ("wall_s", "cpu_s")]
            print(f"round {round_index} {name}: {factors[0]:.1f}x wall, {factors[1]:.1f}x CPU", flush=True)
    summary: dict[str, object] = {
        f"{name} ({clock})": _factor_summary(values, clock)
        for name, values in rows.items()
        for clock in ("wall_s", "cpu_s")
    }
    summary["differences_between_rounds"] = {  # each later round's rows against the first round's
        name: [
            difference
            for i in range(1, rounds)
            for difference in _row_differences(
                first[name], rows[name][i * len(first[name]) : (i + 1) * len(first[name])]
            )
        ]
        for name in names
    }
    if len(trees) == 2:
        summary["differences_base_new"] = _row_differences(first["base"], first["new"])
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "what", choices=["profile", "options", "compare", "worker", "study", "study-worker", "study-profile"]
    )
    parser.add_argument("trees", nargs="*", type=Path, help="compare: BASE NEW roots; worker: ROOT")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(STUDY_SEEDS), help="study: user seeds")
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated time per run, s")
    parser.add_argument("--runs", type=int, default=2, help="runs per worker (compare) or per option")
    parser.add_argument("--rounds", type=int, default=6, help="compare: workers per tree, alternating")
    parser.add_argument("--control-rate", type=float, default=1000.0, help="compare: control rate, Hz")
    args = parser.parse_args()
    if args.what == "worker":
        _import_tree(args.trees[0])
        print(json.dumps(_real_time_factors(args.seconds, args.runs, args.control_rate)))
        return
    if args.what == "study-worker":
        _import_tree(args.trees[0])
        print(json.dumps(_study_rows(tuple(args.seeds))))
        return
    if args.what == "study-profile":
        _import_tree(args.trees[0] if args.trees else Path(__file__).resolve().parents[1])
        print(json.dumps(study_profile(args.runs), indent=2))
        return
    if args.what == "study":
        if len(args.trees) not in (1, 2):
            parser.error("study needs NEW, or BASE and NEW tree roots")
        result = study(args.trees, args.rounds, tuple(args.seeds))
        print(json.dumps(result, indent=2))
        return
    if args.what == "compare":
        if len(args.trees) != 2:
            parser.error("compare needs BASE and NEW tree roots")
        result = compare(*args.trees, args.rounds, args.seconds, args.runs, args.control_rate)
    elif args.what == "profile":
        _import_tree(Path(__file__).resolve().parents[1])
        result = profile(args.seconds)
    else:
        _import_tree(Path(__file__).resolve().parents[1])
        result = options(args.seconds, args.runs)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
