"""Compare two trials.csv of the same grid (the same trials run by two trees): ``python compare_trials.py
OLD NEW``. Prints how many trials keep their row, their outcome and their success, the successes per task
and condition, and the completion-time change of the trials that succeed in both."""

from __future__ import annotations

import argparse
import statistics
from collections import defaultdict
from pathlib import Path

OUTCOME = ("success", "time_s", "states", "mode_switches", "collisions")


def _rows(path: Path) -> dict[tuple[str, ...], dict[str, str]]:
    from sctqp.study.trials_file import load_trials

    rows = load_trials(path).rows
    keys = ("task", "condition", "interface", "severity", "user_seed", "perception_error")
    return {tuple(row[k] for k in keys): row for row in rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    args = parser.parse_args()
    old, new = _rows(args.old), _rows(args.new)
    keys = sorted(set(old) & set(new))
    same_row = sum(
        {c: v for c, v in old[k].items() if c != "wall_s"}
        == {c: v for c, v in new[k].items() if c != "wall_s"}
        for k in keys
    )
    same_outcome = sum(all(old[k][c] == new[k][c] for c in OUTCOME) for k in keys)
    print(f"trials in both: {len(keys)} (old {len(old)}, new {len(new)})")
    print(f"identical rows (wall time aside): {same_row}")
    print(f"same outcome ({', '.join(OUTCOME)}): {same_outcome}")
    print(f"same success: {sum(old[k]['success'] == new[k]['success'] for k in keys)}")
    for k in keys:
        if old[k]["success"] != new[k]["success"]:
            print(f"  success changed: {'/'.join(k)}: {old[k]['success']} -> {new[k]['success']}")
    cells: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0, 0])
    for k in keys:
        cell = cells[(k[0], k[1])]
        cell[0] += 1
        cell[1] += int(old[k]["success"])
        cell[2] += int(new[k]["success"])
    print("successes per task and condition (trials: old -> new):")
    for (task, condition), (n, a, b) in sorted(cells.items()):
        print(f"  {task} {condition}: {n}: {a} -> {b}")
    for column in ("fallbacks", "deadlock"):
        before = sum(int(float(old[k][column])) for k in keys)
        after = sum(int(float(new[k][column])) for k in keys)
        print(f"{column}, summed over the trials: {before} -> {after}")
    both = [k for k in keys if old[k]["success"] == new[k]["success"] == "1"]
    changes = [float(new[k]["time_s"]) - float(old[k]["time_s"]) for k in both]
    if changes:
        print(
            f"completion time, trials successful in both: median change {statistics.median(changes):+.3f} s, "
            f"largest {max(abs(c) for c in changes):.2f} s"
        )


if __name__ == "__main__":
    main()
