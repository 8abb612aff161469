"""Benchmarks behind BENCHMARKS.md: run with ``python benchmarks/run.py [--quick] [--only NAME ...]``.

Every figure is a median and a 99th percentile over repeated calls, measured with ``time.perf_counter_ns``
in this process. Machines here are shared and noisy: compare ratios measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

# single-threaded BLAS before numpy is imported: threading tiny matrices only adds noise here
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")  # the LC-NS-KMP peer's OpenMP, one thread as our BLAS

import numpy as np


def measure(function: Callable[[], object], *, repeats: int, warmup: int = 5) -> dict[str, float]:
    """Time ``function`` ``repeats`` times; return median and p99 in microseconds."""
    for _ in range(warmup):
        function()
    samples = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter_ns()
        function()
        samples[i] = time.perf_counter_ns() - start
    samples /= 1e3
    return {"median_us": float(np.median(samples)), "p99_us": float(np.percentile(samples, 99))}


def bench_kmp(quick: bool) -> dict[str, object]:
    """KMP prediction, correction update and via-point costs across N."""
    from sctqp.demos import make_approach_demonstrations
    from sctqp.learning import KMP
    from sctqp.skills import Skill

    rng = np.random.default_rng(0)
    demos = make_approach_demonstrations(8, rng=rng)
    phases = np.linspace(0.0, 1.0, 200)
    sizes = (100, 200, 500) if quick else (100, 200, 500, 1000)
    rows: dict[str, object] = {}
    for n_ref in sizes:
        kmp = KMP.fit(demos, n_phases=n_ref, rng=np.random.default_rng(1))
        repeats = 30 if n_ref >= 500 else 100
        # a new phase grid every call: predict_covariance caches its last answer per grid
        grids = iter([phases * (1.0 - 1e-12 * i) for i in range(repeats + 10)])
        predict = measure(lambda kmp=kmp, grids=grids: kmp.predict(next(grids)), repeats=repeats)
        hats = iter(np.random.default_rng(2).uniform(0.05, 0.95, size=100000))
        skill = Skill(kmp.copy(), n_sections=200)

        def correction_update(skill: Skill = skill, hats: Iterator[float] = hats) -> None:
            # the path the correction mode runs: new s_hat, deformed mean, cylinder regenerated (from_kmp)
            skill.reset_corrections()
            skill.begin_correction(float(next(hats)))
            skill.correct(np.array([1.0, 0.0, 0.0]), 0.01)

        correction = measure(correction_update, repeats=repeats)
        kmp.clear_corrections()
        via_full = _via_point_cost(kmp, "full", repeats=max(5, repeats // 10))
        via_incremental = _via_point_cost(kmp, "incremental", repeats=max(5, repeats // 10))
        rows[f"N={n_ref}"] = {
            "predict_mean_cov_200": predict,
            "correction_update": correction,
            "via_point_full": via_full,
            "via_point_incremental": via_incremental,
            "via_full_over_correction": via_full["median_us"] / correction["median_us"],
        }
    return rows


def bench_kmp_fit(quick: bool) -> dict[str, object]:
    """KMP fit: ``KMP(ReferenceDistribution(...))`` + ``predict_mean`` on N phases, N = 100, 200, 500, and the
    LC-NS-KMP peer on the same references when ``lc_ns_kmp`` imports; ``KMP.fit`` with its GMM/GMR at N = 200.
    Against other source trees (subprocesses, alternating): benchmarks/kmp_fit.py."""
    import kmp_fit

    from sctqp.demos import make_approach_demonstrations
    from sctqp.learning import KMP

    sizes = (100, 200, 500)
    data = kmp_fit.reference_data(sizes)
    kinds = ["sctqp"] + (["lc_ns_kmp"] if kmp_fit.peer_available() else [])
    samples: dict[str, dict[str, list[float]]] = {kind: {str(n): [] for n in sizes} for kind in kinds}
    rounds = 2 if quick else 4
    for index in range(rounds):  # alternating, so both see the same machine load
        for kind in kinds if index % 2 == 0 else kinds[::-1]:
            fit = kmp_fit.fit_and_mean("peer" if kind == "lc_ns_kmp" else "sctqp")
            for n, run in kmp_fit.time_fits(fit, data, sizes, repeats=10 if quick else 20).items():
                samples[kind][n].extend(run["samples_ms"])  # type: ignore[arg-type]
    result: dict[str, object] = {}
    for kind, runs in samples.items():
        result[kind] = {f"N={n}": kmp_fit.summary(values) for n, values in runs.items()}
    if "lc_ns_kmp" not in kinds:
        result["lc_ns_kmp"] = "not installed (pip install lc-ns-kmp): no peer figures"
    demos = make_approach_demonstrations(8, rng=np.random.default_rng(0))
    phases = np.linspace(0.0, 1.0, 200)
    fit_200 = measure(
        lambda: KMP.fit(demos, n_phases=200, rng=np.random.default_rng(1)).predict_mean(phases),
        repeats=5 if quick else 20,
        warmup=1,
    )
    result["KMP.fit_with_gmr_N=200"] = {
        "median_ms": fit_200["median_us"] / 1e3,
        "p99_ms": fit_200["p99_us"] / 1e3,
    }
    return result


def _via_point_cost(kmp: object, method: str, *, repeats: int) -> dict[str, float]:
    """Cost of inserting one via-point (refactorisation or incremental update) on a fresh copy."""
    rng = np.random.default_rng(3)
    samples = []
    for _ in range(repeats):
        model = kmp.copy()  # type: ignore[attr-defined]
        phase = float(rng.uniform(0.1, 0.9))
        mean = model.predict_mean([phase])[0] + 0.01
        start = time.perf_counter_ns()
        model.add_via_point(phase, mean, 1e-6 * np.eye(3), method=method, tolerance=0.0)
        samples.append((time.perf_counter_ns() - start) / 1e3)
    return {"median_us": float(np.median(samples)), "p99_us": float(np.percentile(samples, 99))}


def bench_cylinder(quick: bool) -> dict[str, object]:
    """Point localisation and constraint rows (8 polytope rows with their slope) on a learned cylinder."""
    from sctqp.control import CylinderRows, CylinderRowSettings
    from sctqp.cylinder import GeneralizedCylinder
    from sctqp.demos import load_example_demonstrations
    from sctqp.learning import KMP

    kmp = KMP.fit(load_example_demonstrations(), rng=np.random.default_rng(0))
    cylinder = GeneralizedCylinder.from_kmp(kmp, n_sections=200)
    rng = np.random.default_rng(4)
    s_values = rng.uniform(0.0, 1.0, 2000)
    points = cylinder.centers[(s_values * (len(cylinder.phases) - 1)).astype(int)] + rng.normal(
        0, 0.01, (2000, 3)
    )
    rows = CylinderRows(CylinderRowSettings(n_sides=8))
    index = iter(range(10**9))

    def locate_and_rows() -> None:
        i = next(index) % 2000
        query = cylinder.locate(points[i], phase_hint=float(s_values[i]))
        rows.compute(cylinder, query, points[i])

    def locate_only() -> None:
        i = next(index) % 2000
        cylinder.locate(points[i], phase_hint=float(s_values[i]))

    build = measure(lambda: GeneralizedCylinder.from_kmp(kmp, n_sections=200), repeats=20 if quick else 50)
    return {
        "locate_and_polytope_rows": measure(locate_and_rows, repeats=5000),
        "locate_only": measure(locate_only, repeats=5000),
        "build_from_kmp_200_sections": build,
    }


def _panda_setup() -> object:
    from sctqp.sim.scenarios import build_panda_setup

    return build_panda_setup(rng=np.random.default_rng(0))


def _recorded_run(setup: object, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (n, 7) and commands (n, 3) of a closed-loop run with the random user."""
    rollout = setup.loop.run(setup.users["random"], seconds, q0=setup.q_start)  # type: ignore[attr-defined]
    return rollout.q.copy(), rollout.command.copy()


def bench_controller(quick: bool) -> dict[str, object]:
    """One controller step on the Panda, next to mink's solve_ik on the same arm, interleaved tick by tick.

    The configurations and commands are those of a recorded closed-loop run (random user), replayed in
    order, so the warm start and the phase hint see a realistic sequence. For each tick the sctqp step and
    then mink (configuration update + solve_ik) are timed back to back, so both see the same machine load;
    ``mink_over_sctqp`` is the ratio of medians (target >= 1 / 0.7). ``passes`` replays are run and the
    figures of every pass are reported with the median over passes.
    """
    setup = _panda_setup()
    controller = setup.controller  # type: ignore[attr-defined]
    q_log, command_log = _recorded_run(setup, 2.0 if quick else 5.0)
    mink_solver = _MinkSolver(setup)
    n = q_log.shape[0]
    passes = 3 if quick else 5
    per_pass = []
    for _ in range(passes):
        controller.reset()
        for k in range(20):  # warm-up (also the first-call costs of proxsuite and daqp)
            controller.step(q_log[k], command_log[k], k * 1e-3, k * 1e-3)
            mink_solver.solve(q_log[k])
        controller.reset()
        ours = np.empty(n)
        theirs = np.empty(n)
        theirs_ik_only = np.empty(n)
        clock = time.perf_counter_ns
        for k in range(n):
            q = q_log[k]
            command = command_log[k]
            t = k * 1e-3
            start = clock()
            controller.step(q, command, t, t)
            middle = clock()
            mink_solver.update(q)
            after_update = clock()
            mink_solver.solve_only()
            end = clock()
            ours[k] = middle - start
            theirs[k] = end - middle
            theirs_ik_only[k] = end - after_update
        per_pass.append(
            {
                "sctqp_step": _stats(ours),
                "mink_update_and_solve_ik": _stats(theirs),
                "mink_solve_ik_only": _stats(theirs_ik_only),
            }
        )
    summary: dict[str, object] = {}
    for key in ("sctqp_step", "mink_update_and_solve_ik", "mink_solve_ik_only"):
        summary[key] = {
            stat: float(np.median([p[key][stat] for p in per_pass])) for stat in ("median_us", "p99_us")
        }
    ratios = [p["mink_update_and_solve_ik"]["median_us"] / p["sctqp_step"]["median_us"] for p in per_pass]
    ratios_ik = [p["mink_solve_ik_only"]["median_us"] / p["sctqp_step"]["median_us"] for p in per_pass]
    summary["mink_over_sctqp"] = float(np.median(ratios))
    summary["mink_solve_ik_only_over_sctqp"] = float(np.median(ratios_ik))
    summary["mink_solver"] = mink_solver.solver
    summary["mink_solver_medians_us"] = mink_solver.solver_medians
    summary["fixed_q_step"] = _fixed_q_step(controller, setup.q_start, quick)  # type: ignore[attr-defined]
    summary["passes"] = per_pass
    summary["ticks_per_pass"] = n
    return summary


def _stats(samples_ns: np.ndarray) -> dict[str, float]:
    samples = samples_ns / 1e3
    return {"median_us": float(np.median(samples)), "p99_us": float(np.percentile(samples, 99))}


def _fixed_q_step(controller: object, q0: np.ndarray, quick: bool) -> dict[str, float]:
    """The step at a fixed configuration with random commands (the benchmark's earlier form)."""
    rng = np.random.default_rng(5)
    commands = rng.uniform(-1, 1, (4096, 3))
    counter = iter(range(10**9))
    q = q0.copy()
    controller.reset()  # type: ignore[attr-defined]

    def step() -> None:
        i = next(counter)
        controller.step(q, commands[i % 4096], command_time=i * 1e-3, now=i * 1e-3)  # type: ignore[attr-defined]

    return measure(step, repeats=2000 if quick else 5000)


class _MinkSolver:
    """mink.solve_ik on the same Panda MJCF: a FrameTask (position cost 1, orientation cost 0.1, as our
    weights), ConfigurationLimit + VelocityLimit (the robot's limits), dt = 1 ms, with the fastest of the
    QP solvers qpsolvers offers here (chosen by a short timing at construction)."""

    def __init__(self, setup: object) -> None:
        import mink
        import mujoco
        import qpsolvers

        from sctqp.robot.resources import find_model_file

        self._mink = mink
        robot = setup.robot  # type: ignore[attr-defined]
        model = mujoco.MjModel.from_xml_path(str(find_model_file("panda/panda.xml")))
        self.configuration = mink.Configuration(model)
        self.configuration.update_from_keyframe("home")
        self._qpos = self.configuration.q.copy()
        self._qpos_indices = np.array([model.joint(name).qposadr[0] for name in robot.joint_names])
        self.task = mink.FrameTask("ee_site", "site", position_cost=1.0, orientation_cost=0.1)
        q_start = setup.q_start  # type: ignore[attr-defined]
        self.update(q_start)
        target = self.configuration.get_transform_frame_to_world("ee_site", "site")
        # a target 5 cm away, so the task is active (the step is not a trivial zero)
        offset = mink.SE3.from_translation(np.array([0.05, 0.0, 0.0]))
        self.task.set_target(offset @ target)
        velocities = {name: float(v) for name, v in zip(robot.joint_names, robot.v_max, strict=True)}
        self.limits = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, velocities)]
        self.solver_medians: dict[str, float] = {}
        for solver in qpsolvers.available_solvers:
            if solver not in ("daqp", "proxqp", "clarabel", "quadprog", "osqp", "highs", "piqp"):
                continue
            self.solver = solver
            with warnings.catch_warnings():  # qpsolvers warns that clarabel wants sparse matrices
                warnings.simplefilter("ignore")
                try:
                    self.solve_only()
                except Exception:  # a solver that cannot take this problem is skipped
                    continue
                self.solver_medians[solver] = measure(self.solve_only, repeats=300)["median_us"]
        self.solver = min(self.solver_medians, key=self.solver_medians.__getitem__)

    def update(self, q: np.ndarray) -> None:
        self._qpos[self._qpos_indices] = q
        self.configuration.update(self._qpos)

    def solve_only(self) -> np.ndarray:
        return self._mink.solve_ik(
            self.configuration, [self.task], 1e-3, self.solver, damping=1e-6, limits=self.limits
        )

    def solve(self, q: np.ndarray) -> np.ndarray:
        self.update(q)
        return self.solve_only()


def bench_closed_loop(quick: bool) -> dict[str, object]:
    """Closed loop in MuJoCo (1 ms physics) with the random scripted user: real-time factor (median, min, max
    of interleaved runs) at the default 1 kHz control and at the 500 Hz option. Breakdown and the other
    options: benchmarks/loop_profile.py."""
    from sctqp.sim.scenarios import build_panda_setup

    duration = 5.0 if quick else 20.0
    setups = {
        "1000_hz": _panda_setup(),
        "500_hz": build_panda_setup(rng=np.random.default_rng(0), control_rate=500.0),
    }
    for setup in setups.values():  # warm-up
        setup.loop.run(setup.users["random"], 1.0, q0=setup.q_start)  # type: ignore[attr-defined]
    factors: dict[str, list[float]] = {name: [] for name in setups}
    first: dict[str, object] = {}
    for _ in range(3):
        for name, setup in setups.items():
            rollout = setup.loop.run(setup.users["random"], duration, q0=setup.q_start)  # type: ignore[attr-defined]
            summary = rollout.summary()
            first.setdefault(name, summary)
            factors[name].append(float(summary["real_time_factor"]))
    result: dict[str, object] = {"simulated_s": duration}
    for name, values in factors.items():
        result[f"real_time_factor_{name}"] = float(np.median(values))
        result[f"real_time_factors_{name}"] = values
    result["real_time_factor"] = result["real_time_factor_1000_hz"]
    result["summary"] = first["1000_hz"]
    return result


BENCHMARKS = {
    "kmp": bench_kmp,
    "kmp_fit": bench_kmp_fit,
    "cylinder": bench_cylinder,
    "controller": bench_controller,
    "closed_loop": bench_closed_loop,
}


def main() -> None:
    """Run the selected benchmarks and print/write their figures as JSON."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats and sizes")
    parser.add_argument("--only", nargs="*", choices=sorted(BENCHMARKS), help="run only these")
    parser.add_argument("--out", type=Path, default=Path("out/benchmarks.json"))
    args = parser.parse_args()
    results: dict[str, object] = {
        "machine": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
    }
    for name in args.only or BENCHMARKS:
        print(f"== {name}", flush=True)
        results[name] = BENCHMARKS[name](args.quick)
        print(json.dumps(results[name], indent=2, default=str), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2, default=str))
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
