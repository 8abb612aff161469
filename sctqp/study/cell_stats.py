"""The assistance study's per-cell statistics from trials.csv rows (:func:`sctqp.study.runner.read_trials`).

A cell is (task, perception error m, interface, severity, condition): successes with a Wilson 95 % interval,
quartiles of completion time, effort, mode switches and peak force (:class:`Cell`); :func:`paired` compares
two conditions on the same user seeds (:class:`Pair`); :func:`balanced` keeps the seeds that finished every
cell. Re-exported by :mod:`sctqp.study.analysis`.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.study.runner import SEVERITIES, STUDY_INTERFACES

__all__ = [
    "CONDITION_COLOR",
    "CONDITION_LABEL",
    "CONDITION_ORDER",
    "Cell",
    "Pair",
    "balanced",
    "cell_key",
    "cells",
    "mcnemar_exact",
    "paired",
    "quartiles",
    "sort_key",
    "variant",
    "wilson",
]

#: The conditions in table and figure order; their labels and colours in the report.
CONDITION_ORDER = ("C0", "C1", "C2", "C3", "C3b", "auto")
CONDITION_LABEL = {
    "C0": "C0 teleoperation",
    "C1": "C1 tubes, user gripper",
    "C2": "C2 full template",
    "C3": "C3 template + correction",
    "C3b": "C3, second trial (kept correction)",
    "auto": "autonomous reference",
}
CONDITION_COLOR = {
    "C0": "tab:red",
    "C1": "tab:orange",
    "C2": "tab:blue",
    "C3": "tab:purple",
    "C3b": "tab:pink",
    "auto": "tab:gray",
}


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval (low, high) of a binomial proportion (95 % by default); (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise InvalidParameterError(f"successes must be in [0, n={n}], got {successes}")
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """The exact two-sided McNemar p-value for ``only_a`` and ``only_b`` discordant pairs (1 without any)."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(only_a, only_b) + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def quartiles(values: Sequence[float]) -> tuple[float, float, float]:
    """(q1, median, q3) of the values (NaN for none)."""
    if len(values) == 0:
        return math.nan, math.nan, math.nan
    q1, q2, q3 = np.percentile(np.asarray(values, dtype=float), [25, 50, 75])
    return float(q1), float(q2), float(q3)


def _limit(row: dict[str, str]) -> float:
    """The row's time limit (s): its max_time, or its own length for rows written without one."""
    try:
        return float(row.get("max_time") or row["time_s"])
    except ValueError:
        return float(row["time_s"])


def _flag(text: str) -> bool:
    return text.strip() in ("1", "True", "true")


@dataclass(frozen=True)
class Cell:
    """One cell's statistics. key: (task, perception error m, interface, severity, condition); time_q: the
    quartiles of the completion time, s (a failure counts at the trial's time limit, even one that ended
    early); time_success_q: those of the successful trials' times."""

    key: tuple[str, float, str, str, str]
    n: int
    successes: int
    success_ci: tuple[float, float]
    time_q: tuple[float, float, float]
    time_success_q: tuple[float, float, float]
    effort_q: tuple[float, float, float]
    mode_switches_q: tuple[float, float, float]
    mode_switches_mean: float
    deadlocks: int
    collisions: int
    touched_box: int
    peak_force_q: tuple[float, float, float]
    time_on_wall_median: float
    depth_max: float

    @property
    def rate(self) -> float:
        return self.successes / self.n if self.n else math.nan


def cell_key(row: dict[str, str]) -> tuple[str, float, str, str, str]:
    """A row's cell: (task, perception error m rounded to 0.1 mm, interface, severity, condition)."""
    return (
        row["task"],
        round(float(row["perception_error"]), 4),
        row["interface"],
        row["severity"],
        row["condition"],
    )


def balanced(rows: Iterable[dict[str, str]]) -> tuple[list[dict[str, str]], int]:
    """The rows of the user seeds that finished every cell present (so every cell has the same users), and
    the number of such seeds."""
    rows = list(rows)
    all_cells = {cell_key(r) for r in rows}
    per_seed: dict[int, set] = defaultdict(set)
    for row in rows:
        per_seed[int(row["user_seed"])].add(cell_key(row))
    complete = {seed for seed, seen in per_seed.items() if seen == all_cells}
    return [r for r in rows if int(r["user_seed"]) in complete], len(complete)


def cells(rows: Iterable[dict[str, str]]) -> dict[tuple[str, float, str, str, str], Cell]:
    """Per-cell statistics of the rows."""
    grouped: dict[tuple, list[dict[str, str]]] = defaultdict(list)
    for row in rows:
        grouped[cell_key(row)].append(row)
    result = {}
    for key, group in grouped.items():
        success = [_flag(r["success"]) for r in group]
        times = [float(r["time_s"]) for r in group]
        # completion time: a failure never completes, so it counts at the trial's limit even when it ended
        # early (a touched obstacle, a fallen bottle)
        completion = [t if s else max(t, _limit(r)) for t, s, r in zip(times, success, group, strict=True)]
        n, k = len(group), int(sum(success))
        result[key] = Cell(
            key=key,
            n=n,
            successes=k,
            success_ci=wilson(k, n),
            time_q=quartiles(completion),
            time_success_q=quartiles([t for t, s in zip(times, success, strict=True) if s]),
            effort_q=quartiles([float(r["effort"]) for r in group]),
            mode_switches_q=quartiles([float(r["mode_switches"]) for r in group]),
            mode_switches_mean=float(np.mean([float(r["mode_switches"]) for r in group])),
            deadlocks=sum(_flag(r["deadlock"]) for r in group),
            collisions=sum(int(r["collisions"]) > 0 for r in group),
            touched_box=sum(_flag(r["touched_box"]) for r in group),
            peak_force_q=quartiles([float(r["peak_bottle_force"]) for r in group]),
            time_on_wall_median=float(np.median([float(r["time_on_wall"]) for r in group])),
            depth_max=float(max(float(r["depth_beyond_wall"]) for r in group)),
        )
    return result


@dataclass(frozen=True)
class Pair:
    """C2 against C0 on the same user seeds of one (task, perception error, interface, severity).

    n: paired users; c2_only / c0_only: users only C2 / only C0 succeeded with (the discordant pairs);
    difference: success rate C2 - C0 with a bootstrap 95 % interval over users (degenerate when every
    discordant pair goes one way); mcnemar_p: the exact two-sided McNemar test's p-value on the discordant
    pairs; time_difference_median: s,
    median of C2 - C0 over users who succeeded in both (None if none); switches_c2 / switches_c0: total mode
    switches.
    """

    key: tuple[str, float, str, str]
    n: int
    c2_only: int
    c0_only: int
    difference: float
    difference_ci: tuple[float, float]
    mcnemar_p: float
    time_difference_median: float | None
    switches_c2: int
    switches_c0: int


def paired(
    rows: Iterable[dict[str, str]], a: str = "C2", b: str = "C0", *, resamples: int = 2000
) -> list[Pair]:
    """Paired comparison of condition ``a`` with ``b`` per (task, perception error, interface, severity)."""
    by: dict[tuple, dict[str, dict[int, dict[str, str]]]] = defaultdict(lambda: defaultdict(dict))
    for row in rows:
        task, error, interface, severity, condition = cell_key(row)
        by[(task, error, interface, severity)][condition][int(row["user_seed"])] = row
    pairs = []
    rng = np.random.default_rng(0)
    for key in sorted(by, key=sort_key):
        group = by[key]
        seeds = sorted(set(group.get(a, {})) & set(group.get(b, {})))
        if not seeds:
            continue
        sa = np.array([_flag(group[a][s]["success"]) for s in seeds], dtype=float)
        sb = np.array([_flag(group[b][s]["success"]) for s in seeds], dtype=float)
        diff = sa - sb
        boot = diff[rng.integers(0, len(seeds), size=(resamples, len(seeds)))].mean(axis=1)
        both = [s for s in seeds if _flag(group[a][s]["success"]) and _flag(group[b][s]["success"])]
        times = [float(group[a][s]["time_s"]) - float(group[b][s]["time_s"]) for s in both]
        pairs.append(
            Pair(
                key=key,
                n=len(seeds),
                c2_only=int(((sa == 1) & (sb == 0)).sum()),
                c0_only=int(((sa == 0) & (sb == 1)).sum()),
                difference=float(diff.mean()),
                difference_ci=(float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))),
                mcnemar_p=mcnemar_exact(
                    int(((sa == 1) & (sb == 0)).sum()), int(((sa == 0) & (sb == 1)).sum())
                ),
                time_difference_median=float(np.median(times)) if times else None,
                switches_c2=int(sum(int(group[a][s]["mode_switches"]) for s in seeds)),
                switches_c0=int(sum(int(group[b][s]["mode_switches"]) for s in seeds)),
            )
        )
    return pairs


def sort_key(key: tuple) -> tuple:
    """Report order of a cell key (or of its first four entries): interfaces, severities and conditions in
    their study order."""
    task, error, interface, severity = key[:4]
    rest = (CONDITION_ORDER.index(key[4]),) if len(key) > 4 else ()
    return (task, error, STUDY_INTERFACES.index(interface), SEVERITIES.index(severity), *rest)


def variant(task: str, error: float) -> str:
    """A task variant's label: the task, with T2's perception error in cm."""
    return f"T2 {error * 100:g} cm" if task == "T2" else task
