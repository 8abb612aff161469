"""The assistance study's figures (matplotlib, Agg) from trials.csv rows; :func:`figures` is re-exported by
:mod:`sctqp.study.analysis`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sctqp.demos.fileio import save_figure
from sctqp.study.cell_stats import (
    CONDITION_COLOR,
    CONDITION_LABEL,
    CONDITION_ORDER,
    Cell,
    cell_key,
    cells,
    variant,
)
from sctqp.study.runner import SEVERITIES, STUDY_INTERFACES

__all__ = ["figures"]


def figures(rows: list[dict[str, str]], out: Path) -> list[Path]:
    """Write success_vs_severity.png (every task variant and interface) and distributions_<variant>.png
    (time and effort per condition and severity) into ``out``; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = cells(rows)
    variants = sorted({(k[0], k[1]) for k in table})
    interfaces = [i for i in STUDY_INTERFACES if any(k[2] == i for k in table)]
    severities = [s for s in SEVERITIES if any(k[3] == s for k in table)]
    written = [_success_figure(plt, table, variants, interfaces, severities, out)]
    for task, error in variants:
        written.append(_distributions_figure(plt, rows, table, (task, error), interfaces, severities, out))
    return written


_INTERFACE_NAMES = {"3axis": "3-axis", "2axis": "2-axis", "keyboard": "keyboard"}


def _panel_title(task: str, error: float, interface: str) -> str:
    return f"{variant(task, error)}, {_INTERFACE_NAMES.get(interface, interface)}"


def _success_figure(
    plt: Any,
    table: dict[tuple, Cell],
    variants: list[tuple[str, float]],
    interfaces: list[str],
    severities: list[str],
    out: Path,
) -> Path:
    """success_vs_severity.png: one panel per (interface, task variant), success (%) against severity."""
    fig, axes = plt.subplots(
        len(interfaces),
        len(variants),
        figsize=(2.9 * len(variants) + 1, 2.9 * len(interfaces) + 0.6),
        sharey=True,
        squeeze=False,
    )
    for i, interface in enumerate(interfaces):
        for j, (task, error) in enumerate(variants):
            ax = axes[i][j]
            _success_panel(ax, table, (task, error, interface), severities)
            ax.set_title(_panel_title(task, error, interface), fontsize=9)
            if j == 0:
                ax.set_ylabel("success (%), Wilson 95 %")
    handles, labels = [], []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    order = sorted(range(len(labels)), key=lambda i: list(CONDITION_LABEL.values()).index(labels[i]))
    fig.legend(
        [handles[i] for i in order],
        [labels[i] for i in order],
        loc="lower center",
        ncol=len(labels),
        fontsize=8,
        frameon=False,
    )
    n = min(c.n for c in table.values())
    fig.suptitle(f"Success against impairment severity ({n} simulated users per cell)", fontsize=11)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    path = out / "success_vs_severity.png"
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _success_panel(
    ax: Any, table: dict[tuple, Cell], group: tuple[str, float, str], severities: list[str]
) -> None:
    """One panel: each condition's success rate with its Wilson interval per severity, shifted apart."""
    x = np.arange(len(severities))
    conditions = [c for c in CONDITION_ORDER if (*group, severities[0], c) in table]
    for m, condition in enumerate(conditions):
        chosen = [table.get((*group, s, condition)) for s in severities]
        rate = np.array([c.rate if c else np.nan for c in chosen])
        low = np.array([c.success_ci[0] if c else np.nan for c in chosen])
        high = np.array([c.success_ci[1] if c else np.nan for c in chosen])
        shift = (m - (len(conditions) - 1) / 2) * 0.07
        ax.errorbar(
            x + shift,
            100 * rate,
            yerr=[100 * np.maximum(rate - low, 0.0), 100 * np.maximum(high - rate, 0.0)],
            marker="o",
            ms=4,
            capsize=2,
            lw=1.3,
            color=CONDITION_COLOR[condition],
            label=CONDITION_LABEL[condition],
        )
    ax.set_xticks(x, severities, fontsize=8)
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)


def _distributions_figure(
    plt: Any,
    rows: list[dict[str, str]],
    table: dict[tuple, Cell],
    task_variant: tuple[str, float],
    interfaces: list[str],
    severities: list[str],
    out: Path,
) -> Path:
    """distributions_<variant>.png: box plots of completion time and effort per interface, severity and
    condition."""
    task, error = task_variant
    fig, axes = plt.subplots(2, len(interfaces), figsize=(5.5 * len(interfaces), 6.5), squeeze=False)
    conditions = [c for c in CONDITION_ORDER if any(k[:2] == (task, error) and k[4] == c for k in table)]
    for j, interface in enumerate(interfaces):
        for r, (metric, label) in enumerate((("time_s", "completion time (s)"), ("effort", "effort (s)"))):
            ax = axes[r][j]
            _box_panel(ax, rows, (task, error, interface), conditions, severities, metric)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3, axis="y")
            ax.set_title(_panel_title(task, error, interface))
    handles = [plt.Rectangle((0, 0), 1, 1, color=CONDITION_COLOR[c], alpha=0.6) for c in conditions]
    fig.legend(
        handles,
        [CONDITION_LABEL[c] for c in conditions],
        loc="lower center",
        ncol=len(conditions),
        fontsize=8,
        frameon=False,
    )
    fig.suptitle(
        f"{variant(task, error)}: time (a failure counts at max_time) and effort (integral of |u| dt)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    path = out / f"distributions_{variant(task, error).replace(' ', '_')}.png"
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


def _box_panel(
    ax: Any,
    rows: list[dict[str, str]],
    group: tuple[str, float, str],
    conditions: list[str],
    severities: list[str],
    metric: str,
) -> None:
    """One panel: a box per condition and severity of the rows' ``metric`` column, side by side."""
    x = np.arange(len(severities))
    width = 0.8 / len(conditions)
    for m, condition in enumerate(conditions):
        data = [
            [float(row[metric]) for row in rows if cell_key(row) == (*group, s, condition)]
            for s in severities
        ]
        positions = x + (m - (len(conditions) - 1) / 2) * width
        parts = ax.boxplot(
            data,
            positions=positions,
            widths=width * 0.85,
            patch_artist=True,
            showfliers=True,
            flierprops={"markersize": 2, "alpha": 0.5},
            medianprops={"color": "black"},
        )
        for patch in parts["boxes"]:
            patch.set_facecolor(CONDITION_COLOR[condition])
            patch.set_alpha(0.6)
    ax.set_xticks(x, severities)
