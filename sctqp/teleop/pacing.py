"""Pace a control loop to the wall clock and count the deadlines it misses (never silently)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from sctqp.errors import InvalidParameterError

__all__ = ["Pacer"]


class Pacer:
    """Paces ticks of ``1 / rate`` s to a monotonic clock; counts every tick that finished after its deadline.

    Tick k's deadline is ``start + (k + 1) / rate``. :meth:`wait` is called when a tick's work is done: it
    sleeps until ``lead`` s before the deadline, or, when the deadline has passed, counts a missed deadline
    and returns at once (the next ticks catch up). With a ``lead`` the loop runs up to ``lead`` s ahead of
    the wall clock, a cushion that absorbs the scheduler taking the CPU away for less than that (simulated
    time never lags the clock; it leads it by at most ``lead``). When the loop falls more than ``max_lag`` s
    behind, the schedule is moved to now instead of bursting to catch up: simulated time then runs slower
    than the wall clock (the real-time factor shows it) and the lost time is counted in
    :attr:`dropped_time`.

    Args:
        rate: ticks per second (Hz), > 0. max_lag: s, >= 0. lead: s, >= 0 (default 0: sleep to each
        deadline). clock: returns s (default time.perf_counter); sleep: sleeps s (default time.sleep); both
        injectable so the logic is testable without timing.

    Attributes:
        ticks: ticks waited for; missed: ticks that finished after their deadline; dropped_time: s of wall
        time the schedule gave up; worst_lateness: s, the latest a tick finished after its deadline; busy: s
        of wall time between :meth:`wait` calls (the ticks' work, including any time the CPU was taken away).
    """

    def __init__(
        self,
        rate: float,
        *,
        max_lag: float = 0.05,
        lead: float = 0.0,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        number = isinstance(rate, (int, float)) and not isinstance(rate, bool)
        if not (number and math.isfinite(rate) and rate > 0.0):
            raise InvalidParameterError(f"rate must be a number of ticks per second > 0 (Hz), got {rate!r}")
        if isinstance(max_lag, bool) or not isinstance(max_lag, (int, float)) or not (max_lag >= 0.0):
            raise InvalidParameterError(f"max_lag must be a duration >= 0 s, got {max_lag!r}")
        if isinstance(lead, bool) or not isinstance(lead, (int, float)) or not (0.0 <= lead < math.inf):
            raise InvalidParameterError(f"lead must be a duration >= 0 s, got {lead!r}")
        self.rate = float(rate)
        self.period = 1.0 / self.rate
        self.max_lag = float(max_lag)
        self.lead = float(lead)
        self._clock = clock
        self._sleep = sleep
        self.ticks = 0
        self.missed = 0
        self.dropped_time = 0.0
        self.worst_lateness = 0.0
        self.busy = 0.0
        self._start = self._resumed = clock()
        self._deadline = self._start + self.period

    def start(self) -> None:
        """Restart the schedule and the counters now."""
        self.ticks = self.missed = 0
        self.dropped_time = self.worst_lateness = self.busy = 0.0
        self._start = self._resumed = self._clock()
        self._deadline = self._start + self.period

    def wait(self) -> bool:
        """End the current tick: sleep until its deadline. Returns True when the deadline was missed."""
        now = self._clock()
        self.ticks += 1
        self.busy += now - self._resumed
        lateness = now - self._deadline
        missed = lateness > 0.0
        if missed:
            self.missed += 1
            self.worst_lateness = max(self.worst_lateness, lateness)
            if lateness > self.max_lag:
                self.dropped_time += lateness
                self._deadline = now
        elif -lateness > self.lead:
            self._sleep(-lateness - self.lead)
        self._deadline += self.period
        self._resumed = self._clock()
        return missed

    @property
    def elapsed(self) -> float:
        """Wall time since :meth:`start` (s)."""
        return self._clock() - self._start

    def real_time_factor(self) -> float:
        """Simulated time of the ticks so far over the wall time they took (1.0 when on schedule)."""
        elapsed = self.elapsed
        return self.ticks * self.period / elapsed if elapsed > 0.0 else 1.0

    def capacity(self) -> float:
        """Ticks per second this loop could run without sleeping: ticks over :attr:`busy` (inf before any)."""
        return self.ticks / self.busy if self.busy > 0.0 else math.inf
