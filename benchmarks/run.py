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
from collections.abc import Callable
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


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
    from sctqp.cylinder import GeneralizedCylinder
    from sctqp.demos import make_approach_demonstrations
    from sctqp.learning import KMP

    rng = np.random.default_rng(0)
    demos = make_approach_demonstrations(8, rng=rng)
    phases = np.linspace(0.0, 1.0, 200)
    sizes = (100, 200, 500) if quick else (100, 200, 500, 1000)
    rows: dict[str, object] = {}
    for n_ref in sizes:
        kmp = KMP.fit(demos, n_phases=n_ref, rng=np.random.default_rng(1))
        repeats = 30 if n_ref >= 500 else 100
        predict = measure(lambda kmp=kmp: kmp.predict(phases), repeats=repeats)
        hats = iter(np.random.default_rng(2).uniform(0.05, 0.95, size=100000))

        def correction_update(kmp: KMP = kmp) -> None:
            kmp.clear_corrections()
            kmp.start_correction(float(next(hats)))
            kmp.apply_correction_command(np.array([1.0, 0.0, 0.0]), 0.01)
            mean = kmp.predict_mean(phases)
            GeneralizedCylinder.from_trajectory(phases, mean, covariance)

        covariance = kmp.predict_covariance(phases)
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
    """Point localisation and constraint rows on a learned cylinder."""
    from sctqp.cylinder import GeneralizedCylinder
    from sctqp.demos import load_example_demonstrations
    from sctqp.learning import KMP

    kmp = KMP.fit(load_example_demonstrations(), rng=np.random.default_rng(0))
    cylinder = GeneralizedCylinder.from_kmp(kmp, n_sections=200)
    rng = np.random.default_rng(4)
    s_values = rng.uniform(0.0, 1.0, 2000)
    points = cylinder.centers[(s_values * (len(cylinder.phases) - 1)).astype(int)] + rng.normal(0, 0.01, (2000, 3))
    a_rows = np.zeros((8, 3))
    b_rows = np.zeros(8)
    index = iter(range(10**9))

    def locate_and_rows() -> None:
        i = next(index) % 2000
        query = cylinder.locate(points[i], phase_hint=float(s_values[i]))
        cylinder.polytope_rows_into(query, a_rows, b_rows)

    def locate_only() -> None:
        i = next(index) % 2000
        cylinder.locate(points[i], phase_hint=float(s_values[i]))

    build = measure(
        lambda: GeneralizedCylinder.from_kmp(kmp, n_sections=200), repeats=20 if quick else 50
    )
    return {
        "locate_and_polytope_rows": measure(locate_and_rows, repeats=5000),
        "locate_only": measure(locate_only, repeats=5000),
        "build_from_kmp_200_sections": build,
    }


def bench_controller(quick: bool) -> dict[str, object]:
    """One controller step on the Panda, next to mink's solve_ik on the same arm."""
    from sctqp.experiments_support import build_panda_setup  # type: ignore[import-not-found]

    setup = build_panda_setup(rng=np.random.default_rng(0))
    controller, q0 = setup.controller, setup.q_start
    rng = np.random.default_rng(5)
    commands = rng.uniform(-1, 1, (4096, 3))
    counter = iter(range(10**9))
    q = q0.copy()

    def step() -> None:
        i = next(counter)
        controller.step(q, commands[i % 4096], command_time=i * 1e-3, now=i * 1e-3)

    result: dict[str, object] = {"sctqp_step": measure(step, repeats=5000 if not quick else 2000)}
    try:
        result["mink_solve_ik"] = _bench_mink(quick)
        result["sctqp_over_mink"] = result["sctqp_step"]["median_us"] / result["mink_solve_ik"]["median_us"]  # type: ignore[index]
    except ImportError as error:  # mink is an optional benchmark dependency
        result["mink_solve_ik"] = f"skipped: {error}"
    return result


def _bench_mink(quick: bool) -> dict[str, float]:
    """mink.solve_ik on the same Panda MJCF: a frame task, configuration and velocity limits, daqp."""
    import mink
    import mujoco

    from sctqp.robot import panda_model_path  # type: ignore[attr-defined]

    model = mujoco.MjModel.from_xml_path(str(panda_model_path()))
    configuration = mink.Configuration(model)
    configuration.update_from_keyframe("home")
    task = mink.FrameTask("ee_site", "site", position_cost=1.0, orientation_cost=0.1)
    target = configuration.get_transform_frame_to_world("ee_site", "site")
    task.set_target(target)
    velocity_limits = {model.joint(i).name: 2.0 for i in range(7)}
    limits = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, velocity_limits)]
    solver = "daqp"

    def solve() -> None:
        mink.solve_ik(configuration, [task], 1e-3, solver, damping=1e-6, limits=limits)

    return measure(solve, repeats=2000 if quick else 5000)


def bench_closed_loop(quick: bool) -> dict[str, object]:
    """Closed loop at 1 kHz in MuJoCo with a scripted user: real-time factor."""
    from sctqp.experiments_support import build_panda_setup  # type: ignore[import-not-found]

    setup = build_panda_setup(rng=np.random.default_rng(0))
    duration = 5.0 if quick else 20.0
    start = time.perf_counter()
    rollout = setup.loop.run(setup.users["random"], duration, q0=setup.q_start)
    wall = time.perf_counter() - start
    return {"simulated_s": duration, "wall_s": wall, "real_time_factor": duration / wall,
            "summary": rollout.summary()}


BENCHMARKS = {
    "kmp": bench_kmp,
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
    results: dict[str, object] = {"machine": platform.processor() or platform.machine(), "cores": os.cpu_count()}
    for name in args.only or BENCHMARKS:
        print(f"== {name}", flush=True)
        results[name] = BENCHMARKS[name](args.quick)
        print(json.dumps(results[name], indent=2, default=str), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2, default=str))
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
