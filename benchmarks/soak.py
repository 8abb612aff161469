"""Soak of the closed loop: >= 1e6 adversarial MuJoCo ticks over many users and seeds (not a timed test).

Run: ``python benchmarks/soak.py [--ticks N] [--seeds K] [--quick] [--out FILE]``. Every run starts the arm
on the bundled skill's directrix (``build_panda_setup``) and hands it to one user for ``ticks / (users *
seeds)`` ticks. Two users also corrupt what the controller reads (a glitching encoder: absurd, NaN,
out-of-range, jumped or wrong-typed joint readings; a joystick on another clock: commands stamped in the
future, time going back, NaN times) through a proxy in front of the controller; the arm itself is MuJoCo's.

Per user and over all runs it reports: max level and depth beyond the wall (mm) of the *simulated*
end effector, joint-limit excess (rad), max end-effector speed (mm/s), status counts, exceptions, ticks per
second of the loop, and the process' resident memory before, after the first run and at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
import traceback
import warnings
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import psutil

from sctqp.sim.loop import ClosedLoop, User
from sctqp.sim.scenarios import build_panda_setup, scripted_users
from sctqp.sim.users import (
    AlongDirectrixUser,
    NaNInjectorUser,
    OscillatingUser,
    OutwardPushUser,
    RandomUser,
    ScheduledUser,
    StuckUser,
)

GARBAGE_COMMANDS: tuple[Any, ...] = (
    ["1", "0", "0"],
    [True, False, True],
    np.array([True, False, False]),
    (1 + 1j, 0.0, 0.0),
    np.array([1.0, 0.0, 0.0], dtype=object),
    "abc",
    {"x": 1},
    None,
    np.full(3, 1e300),
    np.array([np.inf, -np.inf, 0.0]),
    np.zeros(4),
    [1e300, -1e300, 0],
)  # not [10**400, 0, 0]: ClosedLoop.run's command log raises OverflowError on it
# (see docs/decisions/0043-correction-update-rate-and-invalid-commands.md)


class GarbageUser:
    """A random user whose command is replaced, a fraction ``rate`` of ticks, by a garbage value."""

    def __init__(self, rng: np.random.Generator, *, rate: float = 0.2) -> None:
        self.rng = rng
        self.rate = float(rate)
        self.base = RandomUser(rng, hold_time=0.05)

    def __call__(self, t: float, observation: Any) -> Any:
        command = self.base(t, observation)
        if self.rng.random() < self.rate:
            garbage = GARBAGE_COMMANDS[self.rng.integers(len(GARBAGE_COMMANDS))]
            return np.full(3, 0.0) if garbage is None else garbage  # None would mean "no new command"
        return command


class FaultyReadings:
    """Stands in front of a SharedController and corrupts what it reads (q and times), seeded.

    q_rate, clock_rate: probability per tick of starting a q fault or a clock fault; a clock skew (commands
    stamped ``skew`` s ahead) lasts ``skew_ticks`` ticks.
    """

    def __init__(
        self,
        controller: Any,
        rng: np.random.Generator,
        *,
        q_rate: float = 0.002,
        clock_rate: float = 0.002,
        skew: float = 5.0,
        skew_ticks: int = 300,
    ) -> None:
        self._controller = controller
        self.rng = rng
        self.q_rate = float(q_rate)
        self.clock_rate = float(clock_rate)
        self.skew = float(skew)
        self.skew_ticks = int(skew_ticks)
        self._skew_left = 0
        self.q_faults = 0
        self.clock_faults = 0
        robot = controller.robot
        self._q_min = np.asarray(robot.q_min, dtype=np.float64)
        self._q_max = np.asarray(robot.q_max, dtype=np.float64)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._controller, name)

    def _corrupt_q(self, q: np.ndarray) -> Any:
        rng = self.rng
        kind = int(rng.integers(8))
        bad = np.array(q, dtype=np.float64)
        joint = int(rng.integers(bad.shape[0]))
        if kind == 0:
            bad[joint] = 1e30
        elif kind == 1:
            bad[joint] = np.nan
        elif kind == 2:
            bad[joint] = self._q_max[joint] + rng.uniform(0.0, 1.0)
        elif kind == 3:  # a jump of up to 1 rad inside the limits
            bad = np.clip(bad + rng.uniform(-1.0, 1.0, bad.shape), self._q_min, self._q_max)
        elif kind == 4:
            return bad[:-1]
        elif kind == 5:
            return bad.astype(np.float32)
        elif kind == 6:
            return np.asfortranarray(np.stack([bad, bad]))[0]  # non-contiguous view
        else:
            bad.flags.writeable = False
        return bad

    def step(self, q: np.ndarray, command: Any, command_time: float, now: float) -> Any:
        rng = self.rng
        if self.q_rate > 0.0 and rng.random() < self.q_rate:
            q = self._corrupt_q(q)
            self.q_faults += 1
        if self._skew_left > 0:
            self._skew_left -= 1
            command_time = command_time + self.skew
        elif self.clock_rate > 0.0 and rng.random() < self.clock_rate:
            self.clock_faults += 1
            kind = int(rng.integers(3))
            if kind == 0:
                self._skew_left = self.skew_ticks
                command_time = command_time + self.skew
            elif kind == 1:
                now = now - 0.5
            else:
                now = math.nan
        return self._controller.step(q, command, command_time, now)


def users_for_seed(rng: np.random.Generator) -> dict[str, tuple[User, dict[str, float]]]:
    """Users by name, each with its reading faults (q_rate, clock_rate; empty: none)."""
    users: dict[str, tuple[User, dict[str, float]]] = {
        name: (user, {}) for name, user in scripted_users(rng).items()
    }
    extra: dict[str, User] = {
        "random_fast": RandomUser(rng, hold_time=0.005),
        "random_amplified": RandomUser(rng, amplitude=5.0),
        "backward": AlongDirectrixUser(frame="world", speed=-1.0),
        "outward_push_cylinder_forward": OutwardPushUser(frame="cylinder", forward=1.0),
        "outward_push_pure": OutwardPushUser(forward=0.0),
        "stuck_other_corner": StuckUser((-1.0, 1.0, -1.0)),
        "oscillating_fast_diagonal": OscillatingUser(axis=(1.0, 1.0, 0.0), frequency=20.0),
        "nan_wrong_shape": NaNInjectorUser(RandomUser(rng), wrong_shape=True, period=0.2, burst=0.05),
        "garbage": GarbageUser(rng),
        "switching": ScheduledUser(
            [
                (0.0, OutwardPushUser(forward=0.3)),
                (2.0, AlongDirectrixUser(frame="world", speed=-1.0)),
                (4.0, RandomUser(rng, hold_time=0.01)),
                (6.0, OutwardPushUser(frame="cylinder", forward=1.0)),
                (8.0, StuckUser()),
            ]
        ),
    }
    users.update({name: (user, {}) for name, user in extra.items()})
    users["sensor_glitch"] = (RandomUser(rng, hold_time=0.1), {"q_rate": 0.002, "clock_rate": 0.0})
    users["clock_faults"] = (AlongDirectrixUser(frame="world"), {"q_rate": 0.0, "clock_rate": 0.002})
    return users


def rss_mib() -> float:
    return psutil.Process().memory_info().rss / 2**20


def soak(ticks: int, seeds: int, run_duration: float | None = None) -> dict[str, Any]:
    """Run the soak: ``seeds`` runs per user sharing ``ticks`` (or ``run_duration`` s each); return the report
    (JSON-serialisable)."""
    rss_start = rss_mib()
    setup = build_panda_setup(rng=np.random.default_rng(0))
    cylinder = setup.skill.cylinder
    names = list(users_for_seed(np.random.default_rng(0)))
    n_runs = len(names) * seeds
    rate = setup.loop.control_rate
    duration = run_duration if run_duration is not None else max(1.0, math.ceil(ticks / n_runs)) / rate
    runs: list[dict[str, Any]] = []
    rss_after_first: float | None = None
    wall_start = time.perf_counter()
    for seed in range(seeds):
        users = users_for_seed(np.random.default_rng(1000 + seed))
        for name, (user, faults) in users.items():
            controller: Any = setup.controller
            proxy = None
            if faults:
                proxy = FaultyReadings(setup.controller, np.random.default_rng(2000 + seed), **faults)
                controller = proxy
            loop = ClosedLoop(setup.arm, controller, control_rate=setup.loop.control_rate)
            record: dict[str, Any] = {"user": name, "seed": seed, "duration_s": duration}
            retries_before = setup.controller.qp.retry_count
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", np.exceptions.ComplexWarning)  # logging garbage commands
                    rollout = loop.run(user, duration=duration, q0=setup.q_start)
            except Exception as error:
                record["exception"] = "".join(traceback.format_exception_only(error)).strip()
                runs.append(record)
                print(f"{name} seed {seed}: EXCEPTION {record['exception']}", flush=True)
                continue
            levels = cylinder.levels(rollout.ee_position)
            max_level = float(levels.max())
            depth = rollout.depth_beyond_wall(cylinder) if max_level > 1.0 else 0.0
            summary = rollout.summary()
            record.update(
                n_ticks=rollout.n_ticks,
                max_level=max_level,
                depth_beyond_wall_mm=1e3 * depth,
                joint_limit_excess_rad=rollout.joint_limit_violation(),
                max_ee_speed_mm_s=1e3 * summary["max_ee_speed"],
                status_counts=summary["status_counts"],
                max_slack_m_s=summary["max_slack"],
                p99_solve_time_us=1e6 * summary["p99_solve_time_s"],
                ticks_per_s=rollout.n_ticks / rollout.wall_time_s,
                cold_retries=setup.controller.qp.retry_count - retries_before,
            )
            if proxy is not None:
                record.update(q_faults=proxy.q_faults, clock_faults=proxy.clock_faults)
            runs.append(record)
            if rss_after_first is None:
                rss_after_first = rss_mib()
            print(
                f"{name:32s} seed {seed}: level {max_level:.4f} depth {1e3 * depth:.3f} mm "
                f"speed {record['max_ee_speed_mm_s']:.1f} mm/s excess {record['joint_limit_excess_rad']:.2e} "
                f"{record['ticks_per_s']:.0f} ticks/s {summary['status_counts']}",
                flush=True,
            )
    wall = time.perf_counter() - wall_start
    return _report(runs, rss_start, rss_after_first, wall, ticks, seeds)


def _report(
    runs: list[dict[str, Any]],
    rss_start: float,
    rss_after_first: float | None,
    wall: float,
    ticks: int,
    seeds: int,
) -> dict[str, Any]:
    done = [r for r in runs if "exception" not in r]
    per_user: dict[str, dict[str, Any]] = {}
    for record in done:
        entry = per_user.setdefault(
            record["user"],
            {"runs": 0, "n_ticks": 0, "max_level": 0.0, "depth_beyond_wall_mm": 0.0,
             "joint_limit_excess_rad": 0.0, "max_ee_speed_mm_s": 0.0, "status_counts": {}},
        )  # fmt: skip
        entry["runs"] += 1
        entry["n_ticks"] += record["n_ticks"]
        for key in ("max_level", "depth_beyond_wall_mm", "joint_limit_excess_rad", "max_ee_speed_mm_s"):
            entry[key] = max(entry[key], record[key])
        for status, count in record["status_counts"].items():
            entry["status_counts"][status] = entry["status_counts"].get(status, 0) + count

    def worst(key: str) -> dict[str, Any]:
        if not done:
            return {}
        record = max(done, key=lambda r: r[key])
        return {"value": record[key], "user": record["user"], "seed": record["seed"]}

    statuses: dict[str, int] = {}
    for record in done:
        for status, count in record["status_counts"].items():
            statuses[status] = statuses.get(status, 0) + count
    total_ticks = sum(r["n_ticks"] for r in done)
    loop_wall = sum(r["n_ticks"] / r["ticks_per_s"] for r in done)
    rss_end = rss_mib()
    return {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "requested_ticks": ticks,
        "seeds": seeds,
        "machine": {"python": platform.python_version(), "platform": platform.platform()},
        "total_ticks": total_ticks,
        "runs": len(runs),
        "exceptions": [r for r in runs if "exception" in r],
        "worst": {
            key: worst(key)
            for key in ("max_level", "depth_beyond_wall_mm", "joint_limit_excess_rad", "max_ee_speed_mm_s")
        },
        "worst_cooperative_speed_mm_s": max(
            (r["max_ee_speed_mm_s"] for r in done if r["user"] not in ("sensor_glitch", "clock_faults")),
            default=0.0,
        ),
        "status_counts": statuses,
        "loop_ticks_per_s": total_ticks / loop_wall if loop_wall > 0 else float("nan"),
        "wall_time_s": wall,
        "memory_mib": {
            "start": rss_start,
            "after_first_run": rss_after_first,
            "end": rss_end,
            "growth_after_first_run": rss_end - rss_after_first if rss_after_first is not None else None,
            "peak_maxrss": _peak_rss_mib(),
        },
        "per_user": per_user,
        "per_run": runs,
    }


def _peak_rss_mib() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=float, default=1e6, help="total closed-loop ticks (default 1e6)")
    parser.add_argument("--seeds", type=int, default=3, help="user seeds per user (default 3)")
    parser.add_argument("--quick", action="store_true", help="one seed, 1 s (1000 ticks) per user")
    parser.add_argument("--out", type=Path, default=Path("soak-report.json"), help="JSON report path")
    args = parser.parse_args(argv)
    if not (args.ticks >= 1 and args.seeds >= 1):
        parser.error("--ticks and --seeds must be >= 1")
    if args.quick:
        report = soak(ticks=0, seeds=1, run_duration=1.0)
    else:
        report = soak(ticks=int(args.ticks), seeds=args.seeds)
    args.out.write_text(json.dumps(report, indent=1, default=float))
    print(
        json.dumps({k: report[k] for k in ("total_ticks", "worst", "status_counts", "memory_mib")}, indent=1)
    )
    print(f"exceptions: {len(report['exceptions'])}; {report['loop_ticks_per_s']:.0f} ticks/s; "
          f"report: {args.out}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
