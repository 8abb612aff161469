"""The first USERS user seeds of every cell of the study grid, into OUT, with whichever sctqp is imported.

Run it with a tree first on the path to compare trees on the same seeds (e.g. before and after a change to
the controller, the template or the users), then compare the two folders' trials.csv with
``experiments/compare_trials.py``:

    PYTHONPATH=/path/to/old/tree MUJOCO_GL=egl python experiments/study_subset.py 3 /tmp/sub-old
    PYTHONPATH=. MUJOCO_GL=egl python experiments/study_subset.py 3 /tmp/sub-new
    python experiments/compare_trials.py /tmp/sub-old/trials.csv /tmp/sub-new/trials.csv
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main() -> None:
    from sctqp.study.runner import run_grid, study_grid

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("users", type=int, help="user seeds per cell, from 0")
    parser.add_argument("out", type=Path, help="output folder (trials.csv; resumable)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    print(run_grid(study_grid(args.users), args.out, workers=args.workers, progress=False))


if __name__ == "__main__":
    main()
