"""Write an arm's validated T3 obstacle placements (sctqp/tasks/pick/data/t3_placements_<arm>.json).

    PYTHONPATH=. .venv/bin/python experiments/t3_placements.py --arm panda [--per-kind 12] [--seed 0]

For each obstacle kind in turn, candidates are drawn (:func:`sctqp.tasks.pick.obstacles.sample_obstacle`:
the learned motion goes into them, the start and the hand's grasp and lift clear them) and each is kept only
when the autonomous reference with the collision rows (and, on the hand's path, the path corrected over
it) picks the bottle without touching it (:func:`sctqp.trials.free_path.free_way_exists`). The file records
how many candidates of each kind were tried and kept (a kind whose candidates never meet the arm's motion
with the start and the hand clear has none).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.tasks.pick.obstacles import OBSTACLE_KINDS, placement_to_json, placements_path, sample_obstacle
from sctqp.trials.free_path import free_way_exists


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arm", default="panda", choices=("panda", "jaco2", "ur5"))
    parser.add_argument("--per-kind", type=int, default=12)
    parser.add_argument("--max-tries", type=int, default=80, help="candidates per kind at most")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng([args.seed, 3])
    kept, tried = [], {}
    start = time.perf_counter()
    for kind in OBSTACLE_KINDS:
        count = attempts = 0
        while count < args.per_kind and attempts < args.max_tries:
            attempts += 1
            try:
                candidate = sample_obstacle(rng, args.arm, kind=kind)
            except InvalidParameterError as error:  # the kind does not fit this arm's motion
                print(f"{kind:8s}: {error}", flush=True)
                break
            free, result = free_way_exists(args.arm, candidate)
            print(f"{kind:8s} try {attempts:3d}: {'kept' if free else 'rejected'} "
                  f"(success {result.success}, touched {result.touched_box}, final {result.final_state})",
                  flush=True)  # fmt: skip
            if free:
                kept.append(placement_to_json(candidate))
                count += 1
        tried[kind] = {"tried": attempts, "kept": count}
    path = placements_path(args.arm)
    document = {
        "arm": args.arm,
        "skill_seed": 0,
        "seed": args.seed,
        "tried": tried,
        "note": "written by experiments/t3_placements.py; each placement passed free_way_exists",
        "placements": kept,
    }
    path.write_text(json.dumps(document, indent=1) + "\n")
    print(f"{args.arm}: {len(kept)} placements in {time.perf_counter() - start:.0f} s -> {path}; {tried}")


if __name__ == "__main__":
    main()
