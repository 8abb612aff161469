"""A study trial gives the same result bit for bit: twice in one process, and in a fresh process.

The cause of the run-to-run differences found before (docs/decisions/0064-reproducible-trials.md): proxsuite's
AVX-2/512 builds answer the same problem with the same warm start 1e-16 apart depending on where their buffers
lie in memory, and the arm's contacts with the bottle amplify that to percent-level metric differences.
sctqp.control.qp loads proxsuite's portable build instead.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from processes import run_python

from sctqp.control import qp as qp_module
from sctqp.control.qp import TickQP
from sctqp.study.runner import TrialSpec, run_spec

ROOT = Path(__file__).resolve().parents[1]
#: T1 in plain teleoperation: the first tick whose answer differed with the AVX-512 build was at about 1 s.
SPEC = TrialSpec("T1", "C0", "3axis", "moderate", 0, max_time=3.0)


def _metrics(row: dict[str, str]) -> dict[str, str]:
    """The row without its wall-clock time (every other column is a result of the trial)."""
    return {key: value for key, value in row.items() if key != "wall_s"}


def _printed_json(code: str, *args: str, **env: str | None) -> object:
    """What ``python -c code ARGS`` prints last, as JSON, in a fresh process (``env``: variables set, or
    removed with None); the process must succeed."""
    done = run_python("-c", code, *args, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def _portable_build_loaded() -> bool:
    return "avx" not in qp_module.proxsuite.proxqp.dense.QP.__module__


def test_sctqp_loads_the_portable_proxsuite_build_in_a_fresh_process() -> None:
    code = "import sctqp.study.runner, proxsuite; print(proxsuite.proxqp.dense.QP.__module__)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT, timeout=120
    )
    module = out.stdout.strip().splitlines()[-1]
    assert module.startswith("proxsuite.proxsuite_pywrap.")  # not proxsuite_pywrap_avx2 / _avx512


def test_tick_qp_answers_do_not_depend_on_the_heap(monkeypatch: pytest.MonkeyPatch) -> None:
    """The QP sequence of a real trial, replayed on fresh TickQPs at different heap states: the same bits."""
    if not _portable_build_loaded():
        pytest.skip("proxsuite was imported before sctqp in this process (its SIMD build is loaded)")
    problems: list[tuple[np.ndarray, bool]] = []
    shapes: list[tuple[int, int]] = []
    solve = TickQP.solve

    def recording_solve(self: TickQP) -> object:
        problems.append((self._buffer.copy(), self._cold_next))
        shapes.append((self.n, self.n_in))
        return solve(self)

    monkeypatch.setattr(TickQP, "solve", recording_solve)
    run_spec(TrialSpec("T1", "C0", "3axis", "moderate", 0, max_time=1.2))
    monkeypatch.setattr(TickQP, "solve", solve)
    assert len(problems) == 120 and len(set(shapes)) == 1

    def replay() -> np.ndarray:
        qp = TickQP(*shapes[0])
        answers = []
        for buffer, cold in problems:
            qp._buffer[:] = buffer
            if cold:
                qp.reset()
            qp.solve()
            answers.append(np.array(qp.raw_solution))
        return np.array(answers)

    reference = replay()
    rng = np.random.default_rng(0)
    kept = []
    for _ in range(12):  # the AVX-512 build differed in about 1 replay of 4
        kept.append(np.zeros(int(rng.integers(1, 400))))  # moves where the next allocations land
        kept.append(bytearray(int(rng.integers(1, 5000))))
        np.testing.assert_array_equal(replay(), reference)


def test_a_trial_repeats_bit_for_bit_in_one_process_and_in_a_fresh_one() -> None:
    first = _metrics(run_spec(SPEC))
    second = _metrics(run_spec(SPEC))
    assert second == first
    code = (
        "import json, sys; from sctqp.study.runner import TrialSpec, run_spec; "
        f"print(json.dumps(run_spec(TrialSpec(*{json.dumps(list(SPEC.__dict__.values()))}))))"
    )
    fresh = _metrics(_printed_json(code, OPENBLAS_NUM_THREADS="1"))
    assert fresh == first
    assert float(first["path_length"]) > 0.1 and float(first["effort"]) > 0.5  # the arm moved: a real check


def _recorded_rows() -> list[dict[str, str]]:
    path = Path(__file__).parent / "data" / "study_rows.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@pytest.mark.slow
@pytest.mark.parametrize(
    "recorded",
    _recorded_rows(),
    ids=lambda r: f"{r['task']}-{r['condition']}-{r['interface']}-{r['severity']}",
)
def test_study_rows_are_the_recorded_ones(recorded: dict[str, str]) -> None:
    """Sixteen trials, every condition, task and interface, recorded once (tests/data/study_rows.jsonl):
    the trial pipeline reproduces them to the last digit (wall time aside). The restructuring into skills/,
    templates/, tasks/ and trials/ kept the rows of 8269c1a to the last digit; the velocity quantum
    (docs/decisions/0106-velocity-quantum.md) changed them in the last bits (13 of 14 outcomes unchanged, one
    completion time 30 ms later); the time-outs that count only stalled pushing
    (docs/decisions/0111-idle-time-is-not-failure.md) changed three T3 rows; the path mapping of the pick's
    moving states (docs/decisions/0112-path-mapping.md) changed every template row (C1, C2, C3, auto; the C0
    rows stayed), and two keyboard trials joined; T3's validated obstacle placements and the collision rows
    (docs/decisions/0114-whole-arm-collision-rows.md, 0115-t3-obstacle-kinds.md) changed the five T3 rows
    (T1 and T2 stayed); these are the rows since."""
    spec = TrialSpec(
        recorded["task"],
        recorded["condition"],
        recorded["interface"],
        recorded["severity"],
        int(recorded["user_seed"]),
        float(recorded["perception_error"]),
        float(recorded["max_time"]),
    )
    row = run_spec(spec)
    row.pop("wall_s")
    assert row == recorded


def test_a_trial_does_not_depend_on_who_learned_the_shared_skills_first() -> None:
    """The live session (no BLAS limit of its own) learns and anchors the pick's cached skills first, with
    two BLAS threads; a study trial afterwards still gives its recorded row."""
    recorded = _recorded_rows()[2]
    code = (
        "import json; from threadpoolctl import threadpool_limits; "
        "from sctqp.study.runner import TrialSpec, run_spec; "
        "from sctqp.teleop.session import TeleopSession\n"
        "with threadpool_limits(limits=2, user_api='blas'):\n"
        "    TeleopSession(control_rate=100.0)\n"
        f"row = run_spec(TrialSpec({recorded['task']!r}, {recorded['condition']!r}, "
        f"{recorded['interface']!r}, {recorded['severity']!r}, {recorded['user_seed']}, "
        f"{recorded['perception_error']}, {recorded['max_time']})); row.pop('wall_s'); print(json.dumps(row))"
    )
    assert _printed_json(code, OPENBLAS_NUM_THREADS=None) == recorded


@pytest.mark.slow
def test_a_trial_gives_the_same_row_whichever_proxsuite_build_is_loaded() -> None:
    """proxsuite imported first loads its AVX build (sctqp cannot choose any more); sctqp imported first
    loads the portable one. Both give the same trial, bit for bit (the velocity quantum)."""
    code = (
        "import json, sys\n"
        "if sys.argv[1] == 'proxsuite-first':\n"
        "    import proxsuite\n"
        "from sctqp.study.runner import TrialSpec, run_spec\n"
        "from sctqp.control import qp\n"
        "row = run_spec(TrialSpec('T1', 'C0', '3axis', 'moderate', 0, max_time=20.0)); row.pop('wall_s')\n"
        "print(json.dumps([qp.proxsuite.proxqp.dense.QP.__module__, row]))"
    )
    answers = {
        order: _printed_json(code, order, OPENBLAS_NUM_THREADS="1")
        for order in ("sctqp-first", "proxsuite-first")
    }
    builds = {order: answer[0] for order, answer in answers.items()}
    assert "avx" not in builds["sctqp-first"], builds
    if "avx" not in builds["proxsuite-first"]:
        pytest.skip(f"this processor has no AVX build of proxsuite to compare with ({builds})")
    assert answers["sctqp-first"][1] == answers["proxsuite-first"][1]
    assert float(answers["sctqp-first"][1]["path_length"]) > 0.1  # the arm moved
