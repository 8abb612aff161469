"""The assistance study (issue 7): simulated impaired users, with and without the shared-control template.

Grid: T1 and T2 (perception errors 0, 1, 2, 5 cm) under C0, C1, C2 and the autonomous reference; T3 under
C0, C2, C3 and the reference; 3-axis and 2-axis joysticks; severities none, mild, moderate, severe;
``--users`` simulated users per cell (user seeds 0..N-1, the same in every cell: paired comparisons).
Every finished trial is appended to DIR/trials.csv; a rerun skips the trials already there. Then DIR
gets summary.md (cells, paired C2 - C0, targets), throughput.md and the figures.

Run: ``python experiments/assistance.py [--quick] --out DIR [--engine local|ray] [--address ADDR]
[--workers N] [--users N]``; ``--analyse-only`` redoes the summary and figures from DIR/trials.csv.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from sctqp.errors import SctqpError  # noqa: E402 (after the thread settings)
from sctqp.study.analysis import write_report  # noqa: E402
from sctqp.study.runner import ENGINES, quick_grid, run_grid, study_grid  # noqa: E402
from sctqp.tasks.pick import PICK_TASKS as TASKS  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="T1, C0 and C2, moderate and severe, 3 users")
    parser.add_argument(
        "--out", type=Path, required=True, help="output folder (trials.csv, summary, figures)"
    )
    parser.add_argument("--engine", choices=ENGINES, default="local")
    parser.add_argument("--address", default=None, help="a Ray cluster's address (engine ray)")
    parser.add_argument("--workers", type=int, default=None, help="processes / Ray CPUs (default: all CPUs)")
    parser.add_argument(
        "--users", type=int, default=None, help="simulated users per cell (default 50; quick 3)"
    )
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma-separated subset of T1,T2,T3")
    parser.add_argument("--max-time", type=float, default=60.0, help="a trial's time limit (s)")
    parser.add_argument("--analyse-only", action="store_true", help="only the summary and figures")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        if not args.analyse_only:
            if args.quick:
                specs = quick_grid(args.users or 3, max_time=args.max_time)
            else:
                tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
                specs = study_grid(args.users or 50, tasks=tasks, max_time=args.max_time)
            started = time.perf_counter()
            counts = run_grid(
                specs,
                args.out,
                engine=args.engine,
                workers=args.workers,
                address=args.address,
                progress=not args.no_progress,
            )
            elapsed = time.perf_counter() - started
            print(
                f"{counts['ran']} trials run, {counts['skipped']} already done, of {counts['total']}, "
                f"in {elapsed:.0f} s"
            )
        print(write_report(args.out))
    except SctqpError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
