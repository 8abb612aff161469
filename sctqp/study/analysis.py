"""The assistance study's statistics and figures from a trials.csv (:mod:`sctqp.study.runner`).

Per cell (task, perception error, interface, severity, condition): success with a Wilson 95 % interval,
median and quartiles of completion time (a failed trial counts with its full length, i.e. censored at
max_time) and of effort, mode switches, deadlocks; the paired comparison of the full template (C2) with
teleoperation (C0) on the same user seeds; the issue's targets as reached or missed. The statistics live in
:mod:`sctqp.study.cell_stats`, the figures in :mod:`sctqp.study.plots` (both re-exported here); this module
holds the targets and the Markdown report.
"""

from __future__ import annotations

import math
import sys
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

from sctqp.demos.fileio import open_for_writing
from sctqp.errors import InvalidFileError
from sctqp.study.cell_stats import CONDITION_COLOR as CONDITION_COLOR
from sctqp.study.cell_stats import CONDITION_LABEL as CONDITION_LABEL
from sctqp.study.cell_stats import (
    CONDITION_ORDER,
    Cell,
    Pair,
    balanced,
    cells,
    mcnemar_exact,
    paired,
    quartiles,
    sort_key,
    variant,
    wilson,
)
from sctqp.study.plots import figures
from sctqp.study.trials_file import load_trials

__all__ = [
    "MIN_USERS_FOR_TARGETS",
    "SUMMARY_FILE",
    "THROUGHPUT_FILE",
    "Cell",
    "Pair",
    "balanced",
    "cells",
    "figures",
    "mcnemar_exact",
    "paired",
    "success_table_markdown",
    "summary_markdown",
    "targets",
    "throughput_markdown",
    "wilson",
    "write_report",
]

#: The report's Markdown files in the output folder (outputs, not files of the repository).
SUMMARY_FILE = "summary" + ".md"
THROUGHPUT_FILE = "throughput" + ".md"
#: The fewest simulated users per cell from which the report judges the targets (a smaller run, such as
#: ``--quick`` with 3, reports its cells but says it is too small to judge them; why 20:
#: docs/decisions/0108-small-runs-judge-no-targets.md).
MIN_USERS_FOR_TARGETS = 20


def targets(table: dict[tuple, Cell], pairs: list[Pair]) -> list[tuple[str, bool, str]]:
    """The issue's targets, each (statement, reached, measured), from the cells and the C2-C0 pairs."""
    out: list[tuple[str, bool, str]] = []
    out += _success_gap_target(pairs)
    out += _success_rate_targets(table)
    out += _completion_time_target(table)
    out += _keyboard_time_target(table)
    out += _obstacle_targets(table)
    out += _never_worse_target(table)
    out += _mode_switch_target(pairs)
    out += _deadlock_target(table)
    return out


def _success_gap_target(pairs: list[Pair]) -> list[tuple[str, bool, str]]:
    """C2 at least 25 points above C0 at moderate and severe impairment (T2 up to 2 cm); [] without pairs."""
    gaps = [
        (p, p.difference)
        for p in pairs
        if p.key[3] in ("moderate", "severe") and (p.key[0] != "T2" or p.key[1] <= 0.02 + 1e-9)
    ]
    if not gaps:
        return []
    worst = min(gaps, key=lambda g: g[1])
    missed = [g for g in gaps if g[1] < 0.25]
    return [
        (
            "moderate/severe: C2 success >= C0 + 25 points (T1, T2 <= 2 cm, T3)",
            not missed,
            f"{len(gaps) - len(missed)}/{len(gaps)} cells; smallest gap {worst[1] * 100:+.0f} points "
            f"({variant(*worst[0].key[:2])}, {worst[0].key[2]}, {worst[0].key[3]})",
        )
    ]


def _success_rate_targets(table: dict[tuple, Cell]) -> list[tuple[str, bool, str]]:
    """C2 at least 95 % successful on T1, and on T2 up to 2 cm perception error (each if such cells exist)."""
    out: list[tuple[str, bool, str]] = []
    for label, keep in (
        ("C2 success >= 95 % on T1 at every severity", lambda k: k[0] == "T1"),
        (
            "C2 success >= 95 % on T2 up to 2 cm perception error",
            lambda k: k[0] == "T2" and k[1] <= 0.02 + 1e-9,
        ),
    ):
        chosen = [c for k, c in table.items() if k[4] == "C2" and keep(k)]
        if chosen:
            worst = min(chosen, key=lambda c: c.rate)
            missed = [c for c in chosen if c.rate < 0.95]
            out.append(
                (
                    label,
                    not missed,
                    f"{len(chosen) - len(missed)}/{len(chosen)} cells; lowest {worst.successes}/{worst.n} "
                    f"({variant(*worst.key[:2])}, {worst.key[2]}, {worst.key[3]})",
                )
            )
    return out


def _obstacle_targets(table: dict[tuple, Cell]) -> list[tuple[str, bool, str]]:
    """T3 (issue 16): C3 >= 90 % in every cell, C3 >= C0 + 25 points at severe impairment, and no trial of a
    template condition touching the obstacle ([] without T3 cells)."""
    c3 = [c for k, c in table.items() if k[0] == "T3" and k[4] == "C3"]
    if not c3:
        return []
    worst = min(c3, key=lambda c: c.rate)
    gaps = [
        (c.key, c.rate - other.rate)
        for c in c3
        if c.key[3] == "severe" and (other := table.get((*c.key[:4], "C0"))) is not None
    ]
    touching = [c for k, c in table.items() if k[0] == "T3" and k[4] in ("C2", "C3", "C3b") and c.touched_box]
    out = [
        (
            "T3: C3 success >= 90 % at every severity and interface",
            all(c.rate >= 0.9 for c in c3),
            f"{sum(c.rate >= 0.9 for c in c3)}/{len(c3)} cells; lowest {worst.successes}/{worst.n} "
            f"({worst.key[2]}, {worst.key[3]})",
        ),
        (
            "T3: no C2, C3 or C3b trial touches the obstacle",
            not touching,
            f"{sum(c.touched_box for c in touching)} trials in {len(touching)} cells",
        ),
    ]
    if gaps:
        low = min(gaps, key=lambda g: g[1])
        out.insert(1, (
            "T3 severe: C3 success >= C0 + 25 points",
            all(g[1] >= 0.25 for g in gaps),
            f"{sum(g[1] >= 0.25 for g in gaps)}/{len(gaps)} cells; smallest gap {low[1] * 100:+.0f} points "
            f"({low[0][2]})",
        ))  # fmt: skip
    return out


def _never_worse_target(table: dict[tuple, Cell]) -> list[tuple[str, bool, str]]:
    """Never worse than no assistance: in no cell is C2 (in T3 also C3) more than 5 points below C0's success,
    nor its median completion time (failures counted at max_time) longer than C0's."""
    compared = [
        (key, cell, other)
        for key, cell in table.items()
        if key[4] == "C2" or (key[0] == "T3" and key[4] == "C3")
        if (other := table.get((*key[:4], "C0"))) is not None
    ]
    if not compared:
        return []
    worse = [(k, c, o) for k, c, o in compared if c.rate < o.rate - 0.05 or c.time_q[1] > o.time_q[1] + 1e-9]
    detail = "; ".join(
        f"{variant(*k[:2])} {k[2]} {k[3]} {k[4]}: {c.successes}/{c.n} vs {o.successes}/{o.n}, "
        f"{c.time_q[1]:.1f} vs {o.time_q[1]:.1f} s"
        for k, c, o in worse[:6]
    )
    return [
        (
            "never worse than no assistance: C2 (and C3 in T3) within 5 points of C0 and no slower (median)",
            not worse,
            f"{len(compared) - len(worse)}/{len(compared)} cells" + (f"; worse: {detail}" if worse else ""),
        )
    ]


def _keyboard_time_target(table: dict[tuple, Cell]) -> list[tuple[str, bool, str]]:
    """With the keyboard on T1, C2's median completion time at most 0.8x C0's in every severity (none without
    such cells): the assistance must save a keyboard user time."""
    ratios = [
        (key, cell.time_q[1] / other.time_q[1])
        for key, cell in table.items()
        if key[0] == "T1" and key[2] == "keyboard" and key[4] == "C2"
        if (other := table.get((*key[:4], "C0"))) is not None and other.time_q[1] > 0.0
    ]
    if not ratios:
        return []
    missed = [r for r in ratios if r[1] > 0.8 + 1e-9]
    worst = max(ratios, key=lambda r: r[1])
    return [
        (
            "keyboard, T1: C2 median completion time <= 0.8x C0's (failures counted at max_time)",
            not missed,
            f"{len(ratios) - len(missed)}/{len(ratios)} severities; largest ratio {worst[1]:.2f} "
            f"({worst[0][3]})",
        )
    ]


def _completion_time_target(table: dict[tuple, Cell]) -> list[tuple[str, bool, str]]:
    """C2's median completion time at most C0's in every cell that has both (none without such cells)."""
    comparisons = []
    for key, cell in table.items():
        if key[4] != "C2":
            continue
        other = table.get((*key[:4], "C0"))
        if other is not None:
            comparisons.append((key, cell.time_q[1], other.time_q[1]))
    if not comparisons:
        return []
    slower = [c for c in comparisons if c[1] > c[2] + 1e-9]
    worst = max(comparisons, key=lambda c: c[1] - c[2])
    return [
        (
            "C2 median completion time <= C0's (failures counted at max_time)",
            not slower,
            f"{len(comparisons) - len(slower)}/{len(comparisons)} cells; worst C2 {worst[1]:.1f} s vs C0 "
            f"{worst[2]:.1f} s ({variant(*worst[0][:2])}, {worst[0][2]}, {worst[0][3]})",
        )
    ]


def _mode_switch_target(pairs: list[Pair]) -> list[tuple[str, bool, str]]:
    """With the 2-axis joystick, C2 at least 50 % fewer mode switches than C0 in every pair where C0 switched
    (none without such pairs)."""
    two_axis = [p for p in pairs if p.key[2] == "2axis" and p.switches_c0 > 0]
    if not two_axis:
        return []
    c2 = sum(p.switches_c2 for p in two_axis)
    c0 = sum(p.switches_c0 for p in two_axis)
    per_cell = [1 - p.switches_c2 / p.switches_c0 for p in two_axis]
    return [
        (
            "2-axis: C2 needs >= 50 % fewer mode switches than C0",
            all(r >= 0.5 for r in per_cell),
            f"overall {100 * (1 - c2 / c0):.0f} % fewer ({c2} vs {c0}); per cell "
            f"{100 * min(per_cell):.0f}-{100 * max(per_cell):.0f} % fewer; "
            f"{sum(r >= 0.5 for r in per_cell)}/{len(per_cell)} cells reach 50 %",
        )
    ]


def _deadlock_target(table: dict[tuple, Cell]) -> list[tuple[str, bool, str]]:
    """No deadlocked trial, with the counts by condition (always one entry)."""
    deadlocks = sum(c.deadlocks for c in table.values())
    trials = sum(c.n for c in table.values())
    by_condition: dict[str, int] = defaultdict(int)
    for key, cell in table.items():
        by_condition[key[4]] += cell.deadlocks
    return [
        (
            "no trial deadlocks (a state lasting > 10 s)",
            deadlocks == 0,
            f"{deadlocks}/{trials} trials; by condition "
            + ", ".join(f"{c} {by_condition[c]}" for c in CONDITION_ORDER if c in by_condition),
        )
    ]


def _q(values: tuple[float, float, float], digits: int = 1) -> str:
    if any(math.isnan(v) for v in values):
        return "-"
    return f"{values[1]:.{digits}f} [{values[0]:.{digits}f}, {values[2]:.{digits}f}]"


def success_table_markdown(rows: list[dict[str, str]]) -> str:
    """One line per (task variant, interface, severity): each condition's successes k/n, the medians of
    completion time (failures at their length) of C0 and C2 (and C3 in T3), and the paired C2 - C0
    success difference in points."""
    table = cells(rows)
    pairs = {p.key: p for p in paired(rows)}
    groups = sorted({k[:4] for k in table}, key=sort_key)
    conditions = [c for c in CONDITION_ORDER if any(k[4] == c for k in table)]
    lines = [
        "| task | interface | severity | "
        + " | ".join(conditions)
        + " | median time C0 / C2 (s) | C2 - C0 (points, 95 % CI) |",
        "|---|---|---|" + "---|" * len(conditions) + "---|---|",
    ]
    for group in groups:
        entries = []
        for condition in conditions:
            cell = table.get((*group, condition))
            entries.append("" if cell is None else f"{cell.successes}/{cell.n}")
        c0, c2 = table.get((*group, "C0")), table.get((*group, "C2"))
        times = "-" if c0 is None or c2 is None else f"{c0.time_q[1]:.1f} / {c2.time_q[1]:.1f}"
        pair = pairs.get(group)
        gap = (
            "-"
            if pair is None
            else f"{100 * pair.difference:+.0f} ({100 * pair.difference_ci[0]:+.0f} to "
            f"{100 * pair.difference_ci[1]:+.0f})"
        )
        lines.append(
            f"| {variant(group[0], group[1])} | {group[2]} | {group[3]} | "
            + " | ".join(entries)
            + f" | {times} | {gap} |"
        )
    return "\n".join(lines) + "\n"


def summary_markdown(rows: list[dict[str, str]], users: int) -> str:
    """The results as Markdown: the cell table, the paired C2-C0 table, the targets (judged only with at least
    :data:`MIN_USERS_FOR_TARGETS` ``users`` per cell)."""
    table = cells(rows)
    pairs = paired(rows)
    lines = [
        f"{len(rows)} trials, {users} simulated users per cell (the same user seeds in every cell).",
        "",
        "Successes per condition (the autonomous reference ignores the user):",
        "",
        success_table_markdown(rows),
        "Time: median [quartiles] over all trials, a failure counted at max_time; time (success): over the "
        "successful trials only.",
        "",
        "| task | interface | severity | condition | success | 95 % CI | time (s) | time, success (s) | "
        "effort (s) | mode switches | deadlocks | collided | peak bottle force (N) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key in sorted(table, key=sort_key):
        c = table[key]
        lines.append(
            f"| {variant(key[0], key[1])} | {key[2]} | {key[3]} | {key[4]} | {c.successes}/{c.n} | "
            f"{100 * c.success_ci[0]:.0f}-{100 * c.success_ci[1]:.0f} % | {_q(c.time_q)} | "
            f"{_q(c.time_success_q)} | {_q(c.effort_q)} | {_q(c.mode_switches_q, 0)} | {c.deadlocks} | "
            f"{c.collisions} | {_q(c.peak_force_q, 0)} |"
        )
    lines += [
        "",
        "Paired C2 - C0 (same user seeds): success difference with a bootstrap 95 % interval over users; "
        "discordant pairs; median time difference over users who succeeded in both; total mode switches.",
        "",
        "| task | interface | severity | n | C2 - C0 success | 95 % CI | only C2 | only C0 | McNemar p | "
        "time C2 - C0 (s) | switches C2 / C0 |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in pairs:
        dt = "-" if p.time_difference_median is None else f"{p.time_difference_median:+.1f}"
        lines.append(
            f"| {variant(p.key[0], p.key[1])} | {p.key[2]} | {p.key[3]} | {p.n} | "
            f"{100 * p.difference:+.0f} | "
            f"{100 * p.difference_ci[0]:+.0f} to {100 * p.difference_ci[1]:+.0f} | "
            f"{p.c2_only} | {p.c0_only} | {p.mcnemar_p:.2g} | {dt} | {p.switches_c2} / {p.switches_c0} |"
        )
    lines += ["", *_targets_markdown(table, pairs, users)]
    return "\n".join(lines) + "\n"


def _targets_markdown(table: dict[tuple, Cell], pairs: list[Pair], users: int) -> list[str]:
    """The targets table, or with fewer than :data:`MIN_USERS_FOR_TARGETS` users per cell one line saying
    the run is too small to judge them."""
    if users < MIN_USERS_FOR_TARGETS:
        return [
            f"Targets not judged: {users} simulated user{'s' if users != 1 else ''} per cell is too few "
            f"to judge them (at least {MIN_USERS_FOR_TARGETS} per cell; the full study runs 50). The cells "
            "above show that the grid runs, not whether the targets are reached."
        ]
    lines = ["| target | reached | measured |", "|---|---|---|"]
    for statement, reached, measured in targets(table, pairs):
        lines.append(f"| {statement} | {'yes' if reached else 'no'} | {measured} |")
    return lines


def throughput_markdown(rows: list[dict[str, str]]) -> str:
    """Real-time factor (simulated s / wall s per trial, in its worker process) per task and condition."""
    grouped: dict[tuple[str, str], list[tuple[float, float]]] = defaultdict(list)
    for row in rows:
        grouped[(row["task"], row["condition"])].append((float(row["simulated_s"]), float(row["wall_s"])))
    lines = [
        "| task | condition | trials | simulated s | wall s | real-time factor (sum) "
        "| per trial median [q1, q3] |",
        "|---|---|---|---|---|---|---|",
    ]
    everything = []
    for key in sorted(grouped, key=lambda k: (k[0], CONDITION_ORDER.index(k[1]))):
        values = grouped[key]
        everything += values
        sim = sum(v[0] for v in values)
        wall = sum(v[1] for v in values)
        rtf = [v[0] / v[1] for v in values if v[1] > 0]
        lines.append(
            f"| {key[0]} | {key[1]} | {len(values)} | {sim:.0f} | {wall:.0f} | {sim / wall:.1f} | "
            f"{_q(quartiles(rtf))} |"
        )
    if everything:
        sim = sum(v[0] for v in everything)
        wall = sum(v[1] for v in everything)
        lines.append(f"| all | all | {len(everything)} | {sim:.0f} | {wall:.0f} | {sim / wall:.1f} | |")
    return "\n".join(lines) + "\n"


def _line_numbers(problems: list[tuple[int, str]], shown: int = 20) -> str:
    """The line numbers of the problems, the first ``shown`` of them."""
    numbers = [str(number) for number, _ in problems]
    return ", ".join(numbers[:shown]) + (f" and {len(numbers) - shown} more" if len(numbers) > shown else "")


def _to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def write_report(out: Path, report: Callable[[str], None] = _to_stderr) -> str:
    """Write :data:`SUMMARY_FILE`, :data:`THROUGHPUT_FILE` and the figures into ``out`` from out/trials.csv,
    using only its good rows (:func:`~sctqp.study.trials_file.load_trials`) of the user seeds that finished
    every cell; returns the summary. Each skipped line of trials.csv is passed to ``report`` (one line each,
    the first ten and a count of the rest; stderr by default) and counted in the summary.

    Raises:
        InvalidFileError: out/trials.csv cannot be read or has no header, has no good trial row, or no user
            seed finished every cell.
    """
    out = Path(out)
    checked = load_trials(out / "trials.csv")
    for line in checked.problem_lines():
        report(line)
    rows = checked.rows
    if not rows:
        raise InvalidFileError(f"{out / 'trials.csv'} has no finished trial; run the grid first")
    rows, users = balanced(rows)
    if not rows:
        raise InvalidFileError(f"in {out / 'trials.csv'} no user seed has finished every cell yet")
    summary = summary_markdown(rows, users)
    if checked.problems:
        summary += (
            f"\n{len(checked.problems)} lines of trials.csv were skipped (not whole, well-formed trial rows, "
            f"or a trial seen before): lines {_line_numbers(checked.problems)}.\n"
        )
    for name, text in ((SUMMARY_FILE, summary), (THROUGHPUT_FILE, throughput_markdown(rows))):
        with open_for_writing(out / name, "Markdown report", binary=False) as handle:
            handle.write(text)
    figures(rows, out)
    return summary
