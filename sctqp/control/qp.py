"""The persistent per-tick QP: one ``proxsuite.proxqp.dense.QP`` reused every tick.

Decision variables x = [v (nv,) rad/s, slack (1,) m/s], n = nv + 1. Problem (proxsuite's form):

    min 1/2 x^T H x + g^T x   s.t.   l <= C x <= u,   l_box <= x <= u_box

All problem data live in preallocated arrays (``H``, ``g``, ``C``, ``l``, ``u``, ``l_box``, ``u_box``) that
are views into one flat buffer, so the caller writes them in place and one sum checks that all are finite.
The solver: eps_abs = 1e-8, capped iterations, warm start from the previous result, inputs checked finite
before solving (proxsuite silently ignores a NaN bound), and the answer accepted only if the status is
PROXQP_SOLVED, it is finite and the constraints hold within ``feasibility_tolerance``; otherwise ``solve``
reports failure and the caller falls back to a safe stop (why these settings:
docs/decisions/0018-tick-qp-settings.md).

Recovery: a solve that is not accepted poisons proxsuite's warm start (its iterate may diverge), so the next
solve starts cold (no initial guess) and warm starting resumes after an accepted solve; with
``QPSettings.cold_retry`` a failed warm solve is retried cold within the same call. :meth:`TickQP.reset`
makes the next solve cold (docs/decisions/0019-cold-solve-and-retry-after-failure.md,
0020-fresh-solver-after-failure.md).
"""

from __future__ import annotations

import enum
import math
import os
import sys
import time
import types
from dataclasses import dataclass

import numba
import numpy as np

from sctqp.errors import InvalidParameterError


def _import_proxsuite() -> types.ModuleType:
    """proxsuite, with its portable build (no AVX kernels) unless SCTQP_PROXSUITE_SIMD=1: the AVX-2/512
    builds' answers depend on where their buffers lie in memory (1e-16 apart, so a trial is not repeatable;
    docs/decisions/0064-reproducible-trials.md). If proxsuite was imported before, its loaded build is
    used."""
    if "proxsuite" in sys.modules or os.environ.get("SCTQP_PROXSUITE_SIMD") == "1":
        import proxsuite

        return proxsuite
    stand_in = types.ModuleType("proxsuite.instructionset")
    stand_in.has_AVX512F = stand_in.has_AVX2 = lambda: False  # type: ignore[attr-defined]
    sys.modules["proxsuite.instructionset"] = stand_in  # proxsuite picks its build from this module
    try:
        import proxsuite
    finally:
        del sys.modules["proxsuite.instructionset"]
    if getattr(proxsuite, "__dict__", {}).get("instructionset") is stand_in:
        del proxsuite.__dict__["instructionset"]  # the real one loads on its next import
    return proxsuite


proxsuite = _import_proxsuite()


@numba.njit(cache=True)
def _all_finite(values: np.ndarray) -> bool:
    """True when every entry of the 1-D array is finite."""
    total = 0.0
    for v in values:
        total += v * 0.0  # 0 for finite entries, NaN for NaN or inf (no overflow of the sum)
    return total == 0.0


@numba.njit(cache=True)
def _check_answer(
    raw_x: np.ndarray,
    all_rows: np.ndarray,
    all_upper: np.ndarray,
    l_box: np.ndarray,
    u_box: np.ndarray,
    tolerance: float,
    x: np.ndarray,
    values: np.ndarray,
    excess: np.ndarray,
) -> float:
    """Copy the solver's answer raw_x (n,) into x, write values = [C; I] x, excess = [values - [u; u_box];
    l_box - x] and return the largest violation (NaN if x is not finite); clip x into the box when the
    violation is within `tolerance`."""
    n = x.shape[0]
    n_all = all_rows.shape[0]
    finite = True
    for j in range(n):
        x[j] = raw_x[j]
        if not math.isfinite(raw_x[j]):
            finite = False
    violation = -math.inf
    for r in range(n_all):
        total = 0.0
        for j in range(n):
            total += all_rows[r, j] * x[j]
        values[r] = total
        e = total - all_upper[r]
        excess[r] = e
        if e > violation:
            violation = e
    for j in range(n):
        e = l_box[j] - x[j]
        excess[n_all + j] = e
        if e > violation:
            violation = e
    if not finite:
        return math.nan
    if 0.0 < violation <= tolerance:  # accepted: clip into the hard box
        for j in range(n):
            x[j] = max(min(x[j], u_box[j]), l_box[j])
    return violation


class QPOutcome(enum.Enum):
    """Result of :meth:`TickQP.solve`."""

    SOLVED = "solved"
    NON_FINITE_INPUT = "non_finite_input"
    NOT_SOLVED = "not_solved"  # proxsuite status other than PROXQP_SOLVED
    NON_FINITE_OUTPUT = "non_finite_output"
    CONSTRAINT_VIOLATION = "constraint_violation"


@dataclass(frozen=True)
class QPSettings:
    """Solver settings: eps_abs (absolute tolerance), max_iter / max_iter_in (caps),
    duality_gap_tolerance (absolute, on the objective; None disables the check), feasibility_tolerance
    (accepted constraint violation of the answer, in the rows' units), cold_retry (a warm-started solve that
    is not accepted is retried once without initial guess in the same call). The duality-gap check keeps
    answers at the optimum (docs/decisions/0018-tick-qp-settings.md).
    """

    eps_abs: float = 1e-8
    eps_rel: float = 0.0
    duality_gap_tolerance: float | None = 1e-9
    max_iter: int = 100
    max_iter_in: int = 50
    feasibility_tolerance: float = 1e-6
    cold_retry: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.eps_abs) and self.eps_abs > 0.0):
            raise InvalidParameterError(f"eps_abs must be > 0, got {self.eps_abs}")
        if not (math.isfinite(self.eps_rel) and self.eps_rel >= 0.0):
            raise InvalidParameterError(f"eps_rel must be >= 0, got {self.eps_rel}")
        gap = self.duality_gap_tolerance
        if gap is not None and not (math.isfinite(gap) and gap > 0.0):
            raise InvalidParameterError(f"duality_gap_tolerance must be > 0 or None, got {gap}")
        if self.max_iter < 1 or self.max_iter_in < 1:
            raise InvalidParameterError(
                f"max_iter and max_iter_in must be >= 1, got {self.max_iter}, {self.max_iter_in}"
            )
        if not (math.isfinite(self.feasibility_tolerance) and self.feasibility_tolerance > 0.0):
            raise InvalidParameterError(
                f"feasibility_tolerance must be > 0, got {self.feasibility_tolerance}"
            )
        if not isinstance(self.cold_retry, bool):
            raise InvalidParameterError(f"cold_retry must be True or False, got {self.cold_retry!r}")


class TickQP:
    """Persistent dense QP with n variables, n_in inequality rows and box constraints.

    Write the problem into the attributes, then call :meth:`solve`. ``x`` (n,) holds the accepted answer
    (clipped into the box); it is only meaningful when ``solve`` returned ``QPOutcome.SOLVED``.
    ``l`` (row lower bounds) is sent to proxsuite at the first solve only: keep it constant (-1e20 default).
    ``row_values`` (n_in + n,) holds [C x; x] of the last checked answer (before clipping), ``row_excess``
    (n_in,) its C x - u (>= -tol: the row is at its bound). ``retried``: the last solve retried cold;
    ``retry_count``: cold retries since construction.
    """

    def __init__(self, n: int, n_in: int, settings: QPSettings | None = None) -> None:
        if n < 1 or n_in < 0:
            raise InvalidParameterError(f"need n >= 1 and n_in >= 0, got n={n}, n_in={n_in}")
        self.n = int(n)
        self.n_in = int(n_in)
        self.settings = settings if settings is not None else QPSettings()
        # layout: H | g | C | I (n, n) | l | l_box | u | u_box, so that [C; I] and [l; l_box], [u; u_box]
        # are contiguous: one matmul and two subtractions check every constraint of an answer
        sizes = [n * n, n, n_in * n, n * n, n_in, n, n_in, n]
        self._buffer = np.zeros(sum(sizes))
        views = []
        start = 0
        for size in sizes:
            views.append(self._buffer[start : start + size])
            start += size
        self.H = views[0].reshape(n, n)
        self.g = views[1]
        self.C = views[2].reshape(n_in, n)
        views[3].reshape(n, n)[np.diag_indices(n)] = 1.0
        self._all_rows = self._buffer[n * n + n : n * n + n + (n_in + n) * n].reshape(n_in + n, n)
        self.l = views[4]
        self.l_box = views[5]
        self.u = views[6]
        self.u_box = views[7]
        self._all_lower = self._buffer[start - 2 * (n_in + n) : start - (n_in + n)]
        self._all_upper = self._buffer[start - (n_in + n) : start]
        self.H[np.diag_indices(n)] = 1.0
        self.l.fill(-1e20)
        self.u.fill(1e20)
        self.l_box.fill(-1.0)
        self.u_box.fill(1.0)
        self.row_values = np.zeros(n_in + n)  # [C x; x] of the last answer
        self._excess = np.zeros(n_in + 2 * n)
        self.row_excess = self._excess[:n_in]  # C x - u of the last checked answer (n_in,)
        self._tolerance = self.settings.feasibility_tolerance
        self.x = np.zeros(n)
        self._qp = self._new_solver()
        self._warm_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._no_guess = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
        self._cold_next = True  # nothing to warm start from yet
        self.retried = False  # the last solve retried cold after a failed warm attempt
        self.retry_count = 0  # cold retries since construction
        self._initialised = False
        self._solved_status = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        self.iterations = 0
        self.solve_time_s = 0.0
        self._status = proxsuite.proxqp.QPSolverOutput.PROXQP_NOT_RUN
        self._status_text: str | None = None
        self.max_violation = 0.0

    def _new_solver(self) -> proxsuite.proxqp.dense.QP:
        """A fresh proxsuite dense QP with this problem's sizes and settings (not initialised)."""
        qp = proxsuite.proxqp.dense.QP(self.n, 0, self.n_in, True)
        st = qp.settings
        st.eps_abs = self.settings.eps_abs
        st.eps_rel = self.settings.eps_rel
        st.max_iter = self.settings.max_iter
        st.max_iter_in = self.settings.max_iter_in
        st.verbose = False
        if self.settings.duality_gap_tolerance is not None:
            st.check_duality_gap = True
            st.eps_duality_gap_abs = self.settings.duality_gap_tolerance
            st.eps_duality_gap_rel = 0.0
        st.initial_guess = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
        self._guess = st.initial_guess
        return qp

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the checks' kernels; changes no state."""
        _all_finite(self._buffer)
        _check_answer(
            self.x.copy(),
            self._all_rows,
            self._all_upper,
            self.l_box,
            self.u_box,
            self._tolerance,
            self.x.copy(),
            self.row_values.copy(),
            self._excess.copy(),
        )

    def inputs_finite(self) -> bool:
        """True when every entry of H, g, C, l, u, l_box, u_box is finite (one pass over the buffer)."""
        return _all_finite(self._buffer)

    def reset(self) -> None:
        """Make the next solve start from a fresh solver (cold, no initial guess); the problem data are
        kept."""
        self._cold_next = True

    def solve(self) -> QPOutcome:
        """Solve the problem currently stored in the attributes; never raises.

        Warm-started from the previous accepted answer; after a solve that was not accepted (or after
        :meth:`reset`) from a fresh solver object, cold: proxsuite keeps more than its iterate between solves
        (a cold start on the same object still failed where a fresh one solved at once). A failed warm solve
        is retried so, once, when ``settings.cold_retry``. ``iterations`` and ``solve_time_s`` cover every
        attempt of the call; ``retried`` tells whether it retried.
        """
        start = time.perf_counter()
        self.iterations = 0
        self.max_violation = float("nan")
        self._status_text = None
        self.retried = False
        if not self.inputs_finite():
            self._status_text = "NOT_RUN_NON_FINITE_INPUT"
            self._cold_next = True
            self.solve_time_s = time.perf_counter() - start
            return QPOutcome.NON_FINITE_INPUT
        cold = self._cold_next
        outcome = self._attempt(cold)
        if outcome is not QPOutcome.SOLVED and not cold and self.settings.cold_retry:
            first = self.solver_status
            self.retried = True
            self.retry_count += 1
            self._status_text = None
            outcome = self._attempt(True)
            self._status_text = f"{self.solver_status} (cold retry after {first})"
        self._cold_next = outcome is not QPOutcome.SOLVED
        self.solve_time_s = time.perf_counter() - start
        return outcome

    def _attempt(self, cold: bool) -> QPOutcome:
        """Send the data to proxsuite, solve and check the answer (cold: on a fresh solver object, no
        initial guess)."""
        if cold:
            self._qp = self._new_solver()
            self._initialised = False
        qp = self._qp
        guess = self._no_guess if cold else self._warm_guess
        if guess is not self._guess:  # set before update(): proxsuite prepares its iterate there
            qp.settings.initial_guess = guess
            self._guess = guess
        try:
            if not self._initialised:
                qp.init(self.H, self.g, None, None, self.C, self.l, self.u, self.l_box, self.u_box)
                self._initialised = True
            else:
                # l (the rows' lower bounds) is constant: left out, it stays as it is (keywords: cheaper
                # than positional None placeholders)
                qp.update(H=self.H, g=self.g, C=self.C, u=self.u, l_box=self.l_box, u_box=self.u_box)
            qp.solve()
        except Exception as error:  # proxsuite raising is a solver failure, not a crash of the tick
            self._status_text = f"EXCEPTION: {type(error).__name__}: {error}"
            return QPOutcome.NOT_SOLVED
        results = qp.results
        info = results.info
        self.iterations += info.iter
        status = info.status
        self._status = status
        if status != self._solved_status:
            return QPOutcome.NOT_SOLVED
        # constraint check on the raw answer (NaN if it is not finite), then clip into the hard box
        violation = _check_answer(
            results.x,
            self._all_rows,
            self._all_upper,
            self.l_box,
            self.u_box,
            self._tolerance,
            self.x,
            self.row_values,
            self._excess,
        )
        self.max_violation = violation
        if not violation <= self._tolerance:
            if not math.isfinite(violation):
                return QPOutcome.NON_FINITE_OUTPUT
            return QPOutcome.CONSTRAINT_VIOLATION
        return QPOutcome.SOLVED

    @property
    def solver_status(self) -> str:
        """proxsuite's status name of the last solve (or why it did not run)."""
        if self._status_text is not None:
            return self._status_text
        return self._status.name

    @property
    def dual_inequality(self) -> np.ndarray:
        """Multipliers (n_in,) of the inequality rows from the last solve (copy)."""
        return np.array(self._qp.results.z[: self.n_in])

    @property
    def dual_box(self) -> np.ndarray:
        """Multipliers (n,) of the box constraints from the last solve (copy)."""
        return np.array(self._qp.results.z[self.n_in :])

    @property
    def raw_solution(self) -> np.ndarray:
        """proxsuite's x (n,) from the last solve, unchecked (copy)."""
        return np.array(self._qp.results.x)
