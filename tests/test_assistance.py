"""The assistance study's runner and statistics: trials.csv, resuming, local and Ray engines, the grid,
Wilson intervals, paired comparisons, targets and figures."""

from __future__ import annotations

import csv
import importlib.util
import math

import pytest

from sctqp.errors import InvalidParameterError, SctqpError
from sctqp.study.analysis import (
    MIN_USERS_FOR_TARGETS,
    balanced,
    cells,
    figures,
    mcnemar_exact,
    paired,
    summary_markdown,
    targets,
    wilson,
)
from sctqp.study.runner import (
    COLUMNS,
    SEVERITIES,
    STUDY_INTERFACES,
    TASK_CONDITIONS,
    TrialSpec,
    quick_grid,
    read_trials,
    run_grid,
    run_spec,
    study_grid,
)
from sctqp.study.trials_file import COLUMNS as FILE_COLUMNS
from sctqp.study.trials_file import load_trials
from sctqp.tasks.pick import PERCEPTION_ERRORS

#: A tiny grid: the full template and teleoperation with the same unimpaired user, and a mild 2-axis user.
TINY = [
    TrialSpec("T1", "C2", "3axis", "none", 0, max_time=12.0),
    TrialSpec("T1", "C0", "3axis", "none", 0, max_time=12.0),
    TrialSpec("T2", "C2", "2axis", "mild", 1, perception_error=0.01, max_time=12.0),
]
#: Columns that must agree exactly between two runs of the same trial; the others are continuous.
DISCRETE = (
    "task", "condition", "interface", "severity", "user_seed", "perception_error", "success", "mode_switches",
    "collisions", "deadlock", "touched_box", "final_state", "states", "corrections", "max_time",
)  # fmt: skip
CONTINUOUS = ("time_s", "effort", "path_length", "peak_bottle_force", "time_on_wall", "depth_beyond_wall",
              "longest_state_s", "lift", "tilt_deg", "simulated_s")  # fmt: skip


def assert_same_trial(a: dict[str, str], b: dict[str, str]) -> None:
    """Two runs of one trial agree: the discrete outcomes exactly, the continuous metrics to 2 % (or 1 mm,
    0.1 N, 2 ticks). Runs are reproducible to about 1e-5 relative but not bit for bit: the same trial run
    twice in one process differs in the last digits, amplified by the contact dynamics."""
    for column in DISCRETE:
        assert a[column] == b[column], column
    for column in CONTINUOUS:
        assert float(a[column]) == pytest.approx(float(b[column]), rel=0.02, abs=0.02), column


def _rows_by_key(rows):
    return {
        (r["task"], r["condition"], r["interface"], r["severity"], r["user_seed"], r["perception_error"]): r
        for r in rows
    }


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    counts = run_grid(TINY, out, engine="local", workers=2, progress=False)
    return out, counts


@pytest.mark.slow
def test_local_engine_writes_every_trial_with_the_columns(local_run):
    out, counts = local_run
    assert counts == {"total": 3, "skipped": 0, "ran": 3}
    with (out / "trials.csv").open(newline="") as handle:
        header = next(csv.reader(handle))
    assert tuple(header) == COLUMNS
    for column in (
        "task", "condition", "interface", "severity", "user_seed", "success", "time_s", "effort",
        "mode_switches", "collisions", "deadlock", "path_length", "peak_bottle_force", "time_on_wall",
        "depth_beyond_wall", "perception_error",
    ):  # fmt: skip
        assert column in header
    rows = _rows_by_key(read_trials(out / "trials.csv"))
    assert len(rows) == 3
    template = rows[("T1", "C2", "3axis", "none", "0", "0.0")]
    teleoperation = rows[("T1", "C0", "3axis", "none", "0", "0.0")]
    # the unimpaired user picks the bottle in both; the template closes the gripper, the user in C0 does
    assert template["success"] == "1" and teleoperation["success"] == "1"
    assert 1.0 < float(template["time_s"]) < 12.0 and float(template["path_length"]) > 0.1
    assert template["states"].startswith("approach>descend>grasp>lift")
    assert teleoperation["final_state"] == "" and teleoperation["states"] == ""
    assert float(rows[("T2", "C2", "2axis", "mild", "1", "0.01")]["perception_error"]) == 0.01
    assert int(rows[("T2", "C2", "2axis", "mild", "1", "0.01")]["mode_switches"]) >= 1
    for row in rows.values():
        assert float(row["simulated_s"]) > 0 and float(row["wall_s"]) > 0
        assert row["deadlock"] in ("0", "1") and math.isfinite(float(row["effort"]))


@pytest.mark.slow
def test_a_rerun_skips_finished_trials_and_redoes_a_truncated_one(local_run, tmp_path):
    out, _ = local_run
    text = (out / "trials.csv").read_text()
    assert run_grid(TINY, out, engine="local", workers=1, progress=False) == {
        "total": 3,
        "skipped": 3,
        "ran": 0,
    }
    assert (out / "trials.csv").read_text() == text
    # a run killed while writing the last row: that row is dropped and run again, the others are kept
    lines = text.splitlines(keepends=True)
    (tmp_path / "trials.csv").write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 3])
    assert run_grid(TINY, tmp_path, engine="local", workers=1, progress=False) == {
        "total": 3,
        "skipped": 2,
        "ran": 1,
    }
    assert (
        _rows_by_key(read_trials(tmp_path / "trials.csv")).keys()
        == _rows_by_key(read_trials(out / "trials.csv")).keys()
    )
    resumed = (tmp_path / "trials.csv").read_text().splitlines()
    assert resumed.count(resumed[0]) == 1 and len(resumed) == 4  # one header, each trial once
    # a row spoiled by hand (a word in a numeric column) is not a finished trial: run again, appended after
    # it, the spoiled line kept; a further rerun runs nothing (exactly once)
    spoiled = lines[1].replace(",", ",oops,", 1).split(",")
    del spoiled[2]
    (tmp_path / "trials.csv").write_text(lines[0] + ",".join(spoiled) + "".join(lines[2:]))
    assert run_grid(TINY, tmp_path, engine="local", workers=1, progress=False)["ran"] == 1
    assert run_grid(TINY, tmp_path, engine="local", workers=1, progress=False)["ran"] == 0
    checked = load_trials(tmp_path / "trials.csv")
    assert len(checked.rows) == 3 and [n for n, _ in checked.problems] == [2]
    assert "condition 'oops'" in checked.problems[0][1]


@pytest.mark.slow
def test_run_spec_is_deterministic_in_one_process(local_run):
    out, _ = local_run
    again = run_spec(TINY[2])
    before = _rows_by_key(read_trials(out / "trials.csv"))[("T2", "C2", "2axis", "mild", "1", "0.01")]
    assert_same_trial(again, before)


@pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason="ray is not installed (pip install 'sctqp[study]')"
)
@pytest.mark.slow
def test_ray_engine_gives_the_local_engines_results(local_run, tmp_path):
    import ray

    out, _ = local_run
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        counts = run_grid(TINY, tmp_path, engine="ray", workers=2, progress=False)
    finally:
        ray.shutdown()
    assert counts == {"total": 3, "skipped": 0, "ran": 3}
    local = _rows_by_key(read_trials(out / "trials.csv"))
    remote = _rows_by_key(read_trials(tmp_path / "trials.csv"))
    assert remote.keys() == local.keys()
    for key, row in local.items():
        assert_same_trial(remote[key], row)


def test_study_grid_is_the_issues_grid_with_the_same_users_in_every_cell():
    grid = study_grid(3)
    per_task_cells = {
        "T1": len(TASK_CONDITIONS["T1"]) * 3 * 4,
        "T2": len(TASK_CONDITIONS["T2"]) * 3 * 4 * len(PERCEPTION_ERRORS),
        "T3": len(TASK_CONDITIONS["T3"]) * 3 * 4,
    }
    assert len(grid) == 3 * sum(per_task_cells.values()) == 3 * 300
    assert len({s.key() for s in grid}) == len(grid)
    seeds_per_cell: dict[tuple, set[int]] = {}
    for spec in grid:
        cell = (spec.task, spec.condition, spec.interface, spec.severity, spec.perception_error)
        seeds_per_cell.setdefault(cell, set()).add(spec.user_seed)
    assert all(seeds == {0, 1, 2} for seeds in seeds_per_cell.values())
    assert {s.condition for s in grid if s.task == "T3"} == {"C0", "C2", "C3", "C3b", "auto"}
    assert {s.condition for s in grid if s.task == "T1"} == {"C0", "C1", "C2", "auto"}
    assert {s.perception_error for s in grid if s.task == "T2"} == set(PERCEPTION_ERRORS)
    assert {s.interface for s in grid} == set(STUDY_INTERFACES) and {s.severity for s in grid} == set(
        SEVERITIES
    )
    # users outermost: stopping after any prefix leaves every cell within one user of the others
    assert [s.user_seed for s in grid] == sorted(s.user_seed for s in grid)
    quick = quick_grid(2)
    assert {(s.task, s.condition, s.severity, s.interface) for s in quick} == {
        ("T1", c, v, i)
        for c in ("C0", "C2")
        for v in ("moderate", "severe")
        for i in ("3axis", "2axis", "keyboard")
    }
    assert len(quick) == 24


@pytest.mark.parametrize(
    ("call", "word"),
    [
        (lambda: study_grid(0), "users"),
        (lambda: study_grid(2, tasks=("T4",)), "tasks"),
        (lambda: study_grid(2, severities=("extreme",)), "severities"),
        (lambda: study_grid(2, conditions=("C9",)), "conditions"),
        (lambda: study_grid(2, max_time=-1.0), "max_time"),
        (lambda: run_grid(TINY, "/tmp/never", engine="dask"), "engine"),
        (lambda: run_grid(TINY, "/tmp/never", workers=0), "workers"),
        (lambda: wilson(5, 3), "successes"),
    ],
)
def test_bad_arguments_raise_naming_the_argument(call, word):
    with pytest.raises(InvalidParameterError, match=word):
        call()


def test_mcnemar_exact_matches_the_binomial_test():
    from scipy.stats import binomtest

    for a, b in ((3, 0), (10, 2), (7, 7), (0, 5), (12, 30)):
        assert mcnemar_exact(a, b) == pytest.approx(binomtest(a, a + b, 0.5).pvalue, rel=1e-9)
    assert mcnemar_exact(0, 0) == 1.0


def test_wilson_interval_matches_known_values():
    assert wilson(0, 10) == pytest.approx((0.0, 0.27753), abs=1e-4)
    assert wilson(10, 10) == pytest.approx((0.72247, 1.0), abs=1e-4)
    assert wilson(5, 10) == pytest.approx((0.23659, 0.76341), abs=1e-4)
    assert wilson(45, 50) == pytest.approx((0.78642, 0.95652), abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)


def _synthetic_rows(n_users: int = 6) -> list[dict[str, str]]:
    """C0 fails for odd seeds at severe, C2 always succeeds; C2 switches 1, C0 switches 4 (2-axis)."""
    rows = []
    for seed in range(n_users):
        for severity in ("moderate", "severe"):
            for condition in ("C0", "C2"):
                ok = condition == "C2" or severity == "moderate" or seed % 2 == 0
                rows.append(
                    {
                        "task": "T1", "condition": condition, "interface": "2axis", "severity": severity,
                        "user_seed": str(seed), "perception_error": "0.0", "success": "1" if ok else "0",
                        "time_s": str(5.0 + seed if ok else 60.0) if condition == "C2" else str(9.0 + seed),
                        "effort": str(3.0 + seed), "mode_switches": "1" if condition == "C2" else "4",
                        "collisions": "0", "deadlock": "0", "touched_box": "0", "peak_bottle_force": "9.0",
                        "time_on_wall": "0.5", "depth_beyond_wall": "0.0", "simulated_s": "10", "wall_s": "1",
                    }
                )  # fmt: skip
    return rows


def test_cells_paired_and_targets_on_known_rows():
    rows = _synthetic_rows()
    table = cells(rows)
    severe_c0 = table[("T1", 0.0, "2axis", "severe", "C0")]
    assert (severe_c0.n, severe_c0.successes) == (6, 3)
    assert severe_c0.success_ci == pytest.approx(wilson(3, 6))
    assert table[("T1", 0.0, "2axis", "severe", "C2")].time_q[1] == pytest.approx(7.5)
    pairs = {p.key[3]: p for p in paired(rows)}
    assert (pairs["severe"].n, pairs["severe"].c2_only, pairs["severe"].c0_only) == (6, 3, 0)
    assert pairs["severe"].difference == pytest.approx(0.5)
    assert pairs["severe"].mcnemar_p == pytest.approx(0.25) and pairs["moderate"].mcnemar_p == 1.0
    assert pairs["severe"].difference_ci[0] <= 0.5 <= pairs["severe"].difference_ci[1]
    assert pairs["moderate"].difference == 0.0 and pairs["moderate"].time_difference_median == pytest.approx(
        -4.0
    )
    assert (pairs["severe"].switches_c2, pairs["severe"].switches_c0) == (6, 24)
    verdicts = {
        statement.split(":")[0]: reached for statement, reached, _ in targets(table, list(pairs.values()))
    }
    assert verdicts["moderate/severe"] is False  # moderate: +0 points
    assert verdicts["C2 success >= 95 % on T1 at every severity"] is True
    assert verdicts["2-axis"] is True  # 75 % fewer
    assert verdicts["no trial deadlocks (a state lasting > 10 s)"] is True
    assert "| T1 | 2axis | severe | C0 | 3/6 |" in summary_markdown(rows, 6)


def test_the_keyboard_target_wants_c2_to_take_at_most_0_8_of_c0s_median_time():
    rows = [dict(r, interface="keyboard") for r in _synthetic_rows()]
    judged = {s.split(":")[0]: (ok, m) for s, ok, m in targets(cells(rows), paired(rows))}
    # C2's median 7.5 s in both severities, C0's 11.5 s: ratio 0.65
    assert judged["keyboard, T1"] == (True, "2/2 severities; largest ratio 0.65 (moderate)")
    for row in rows:
        if row["condition"] == "C0" and row["severity"] == "severe":
            row["time_s"] = "8.0"  # C2 7.5 s against 8.0 s: 0.94, not time enough saved
    judged = {s.split(":")[0]: (ok, m) for s, ok, m in targets(cells(rows), paired(rows))}
    assert judged["keyboard, T1"] == (False, "1/2 severities; largest ratio 0.94 (severe)")
    joysticks = targets(cells(_synthetic_rows()), paired(_synthetic_rows()))
    assert not any(s.startswith("keyboard") for s, _, _ in joysticks)  # judged only with keyboard cells


def test_balanced_keeps_only_users_who_finished_every_cell():
    rows = _synthetic_rows(4)
    rows = [
        r
        for r in rows
        if not (r["user_seed"] == "3" and r["condition"] == "C2" and r["severity"] == "severe")
    ]
    kept, users = balanced(rows)
    assert users == 3 and {r["user_seed"] for r in kept} == {"0", "1", "2"}


def test_figures_are_written(tmp_path):
    paths = figures(_synthetic_rows(), tmp_path)
    assert {p.name for p in paths} == {"success_vs_severity.png", "distributions_T1.png"}
    for path in paths:
        assert path.stat().st_size > 10_000
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["--engine", "dask"], "--engine"),
        (["--users", "-1"], "--users"),
        (["--users", "0"], "--users"),
        (["--workers", "-2"], "--workers"),
        (["--max-time", "0"], "--max-time"),
        (["--max-time", "nan"], "--max-time"),
    ],
)
def test_cli_study_refuses_bad_options_before_running(args, word, tmp_path):
    from typer.testing import CliRunner

    from sctqp.cli import app

    result = CliRunner().invoke(app, ["study", "--out", str(tmp_path / "study"), *args])
    assert result.exit_code == 2
    assert word in result.output and not (tmp_path / "study").exists()


def test_write_report_writes_the_summary_and_figures(local_run, tmp_path):
    from sctqp.study.analysis import write_report

    out, _ = local_run
    lines = (out / "trials.csv").read_text().splitlines(keepends=True)
    # seed 1 ran only one cell: the report keeps the seeds that finished every cell (seed 0)
    (tmp_path / "trials.csv").write_text("".join(lines))
    with pytest.raises(SctqpError, match="no user seed has finished every cell"):
        write_report(tmp_path)
    (tmp_path / "trials.csv").write_text("".join(line for line in lines if not line.startswith("T2,")))
    summary = write_report(tmp_path)
    assert "| T1 | 3axis | none | C2 | 1/1 |" in summary
    for name in ("summary.md", "throughput.md", "success_vs_severity.png"):
        assert (tmp_path / name).stat().st_size > 0
    with pytest.raises(SctqpError, match="no finished trial"):
        write_report(tmp_path / "empty")


def _write_full_rows(path, specs) -> None:
    """A trials.csv with a whole row (every column) per spec: C2 succeeds in 6 s; C0 succeeds in 9 s for even
    user seeds and fails at max_time for odd ones; the 2-axis C0 switches modes 4 times, C2 once."""
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=FILE_COLUMNS, lineterminator="\n")
        writer.writeheader()
        for spec in specs:
            ok = spec.condition != "C0" or spec.user_seed % 2 == 0
            time_s = (6.0 if spec.condition == "C2" else 9.0) if ok else spec.max_time
            switches = 0 if spec.interface == "3axis" else (1 if spec.condition == "C2" else 4)
            writer.writerow(
                {
                    "task": spec.task, "condition": spec.condition, "interface": spec.interface,
                    "severity": spec.severity, "user_seed": spec.user_seed,
                    "perception_error": repr(spec.perception_error), "success": int(ok), "time_s": time_s,
                    "effort": 3.0, "mode_switches": switches, "collisions": 0, "deadlock": 0,
                    "path_length": 0.8, "peak_bottle_force": 9.0, "time_on_wall": 0.5,
                    "depth_beyond_wall": 0.0, "touched_box": 0, "longest_state_s": 4.0,
                    "lift": 0.15 if ok else 0.0, "tilt_deg": 2.0, "final_state": "hold" if ok else "approach",
                    "states": "approach>descend>grasp>lift>hold" if ok else "approach", "corrections": 0,
                    "fallbacks": 0, "simulated_s": time_s, "wall_s": time_s / 25.0, "max_time": spec.max_time,
                }
            )  # fmt: skip


def test_a_run_too_small_to_judge_says_so_instead_of_judging(tmp_path):
    from sctqp.study.analysis import write_report

    _write_full_rows(tmp_path / "trials.csv", quick_grid(3))
    summary = write_report(tmp_path)
    assert load_trials(tmp_path / "trials.csv").problems == []  # the rows are whole trial rows
    assert summary.startswith("36 trials, 3 simulated users per cell")
    assert "| T1 | 3axis | severe | C2 | 3/3 |" in summary  # the cells are still reported
    assert "Targets not judged: 3 simulated users per cell is too few to judge them" in summary
    assert "| target | reached |" not in summary and "| yes |" not in summary and "| no |" not in summary
    assert (tmp_path / "summary.md").read_text(encoding="utf-8") == summary
    # one user short of the threshold: still not judged; at the threshold: judged, the targets unchanged
    rows = load_trials(tmp_path / "trials.csv").rows
    assert "Targets not judged: 1 simulated user per cell" in summary_markdown(rows, 1)
    _write_full_rows(tmp_path / "trials.csv", quick_grid(MIN_USERS_FOR_TARGETS - 1))
    rows = load_trials(tmp_path / "trials.csv").rows
    assert f"Targets not judged: {MIN_USERS_FOR_TARGETS - 1} simulated" in summary_markdown(rows, 19)
    _write_full_rows(tmp_path / "trials.csv", quick_grid(MIN_USERS_FOR_TARGETS))
    rows = load_trials(tmp_path / "trials.csv").rows
    judged = summary_markdown(rows, MIN_USERS_FOR_TARGETS)
    assert "Targets not judged" not in judged and "| target | reached | measured |" in judged
    assert "| C2 success >= 95 % on T1 at every severity | yes | 6/6 cells" in judged
    assert "| moderate/severe: C2 success >= C0 + 25 points (T1, T2 <= 2 cm, T3) | yes |" in judged


def test_cli_study_quick_prints_that_it_is_too_small_to_judge(tmp_path):
    """``sctqp study --quick`` end to end on a folder whose trials are all done (none is run again)."""
    from typer.testing import CliRunner

    from sctqp.cli import app

    out = tmp_path / "quick"
    out.mkdir()
    _write_full_rows(out / "trials.csv", quick_grid(3))
    result = CliRunner().invoke(app, ["study", "--quick", "--out", str(out), "--workers", "1"])
    assert result.exit_code == 0, result.output
    assert "0 trials run, 36 already done, of 36" in result.stdout
    assert "Targets not judged: 3 simulated users per cell is too few to judge them" in result.stdout
    assert "| yes |" not in result.stdout and "targets reached" not in result.stdout
    assert "Targets not judged" in (out / "summary.md").read_text(encoding="utf-8")
