"""The control rate this machine keeps: a paced check at the asked rate, then lower divisors of the 1 kHz
physics until the loop keeps its deadlines; said on the terminal in one line, never silently.

The physics always steps 1 ms (the trial runs ``1000 / rate`` substeps a tick), so a lower rate keeps the
arm's dynamics those of the study's trials at that rate (``TrialSettings.control_rate``); only the
controller runs less often. The check runs the session's real tick (the arm holding, the live view
drawing) paced as the live loop paces it, before the person gets the arm.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from sctqp.teleop.keyboard import Intent
from sctqp.teleop.pacing import Pacer
from sctqp.trials.settings import PHYSICS_RATE

if TYPE_CHECKING:
    from sctqp.teleop.session import TeleopSession

__all__ = [
    "LADDER",
    "LEAD",
    "RateCheck",
    "RateChoice",
    "candidate_rates",
    "check_rate",
    "choose_rate",
    "settle_rate",
]

#: Hz, the rates tried below the asked one (divisors of the 1 kHz physics), highest first.
LADDER = tuple(PHYSICS_RATE / n for n in (1, 2, 4, 5, 10))
#: s the live loop may run ahead of the wall clock (the cushion against the CPU being taken away).
LEAD = 0.02
#: s run before a check's counting starts (first draws of the view, caches).
WARMUP = 0.2
#: s of counted ticks in one check.
CHECK_TIME = 1.0
#: the share of missed deadlines a rate may have in its check and still be kept.
MISS_LIMIT = 0.02
#: the share of the wall time the loop may be busy at the next rate tried (the rest absorbs load spikes).
HEADROOM = 0.6


def candidate_rates(requested: float) -> tuple[float, ...]:
    """``requested`` Hz, then the :data:`LADDER` rates below it, highest first."""
    return (float(requested), *(rate for rate in LADDER if rate < requested))


@dataclass(frozen=True)
class RateCheck:
    """One paced check: ``ticks`` at ``rate`` Hz, ``missed`` of them late, at worst ``worst_lateness`` s;
    ``busy`` s of the ticks' work (wall time, the CPU taken away included); ``dropped`` s the schedule gave
    up."""

    rate: float
    ticks: int
    missed: int
    worst_lateness: float
    busy: float
    dropped: float

    @property
    def share(self) -> float:
        """The share of deadlines missed (0..1)."""
        return self.missed / self.ticks if self.ticks else 1.0

    @property
    def tick_cost(self) -> float:
        """s of wall time one tick took on average."""
        return self.busy / self.ticks if self.ticks else math.inf

    @property
    def kept(self) -> bool:
        """The rate was kept: at most :data:`MISS_LIMIT` of the deadlines missed, no schedule given up."""
        return self.share <= MISS_LIMIT and self.dropped == 0.0

    def next_rate(self, requested: float) -> float | None:
        """The rate to try after this check failed: the highest candidate below this one at which the loop
        would be busy at most :data:`HEADROOM` of the time (the lowest below when none; None at the
        lowest)."""
        lower = [rate for rate in candidate_rates(requested) if rate < self.rate]
        if not lower:
            return None
        fitting = [rate for rate in lower if rate * self.tick_cost <= HEADROOM]
        return fitting[0] if fitting else lower[-1]


def check_rate(
    tick: Callable[[], None],
    rate: float,
    *,
    seconds: float = CHECK_TIME,
    warmup: float = WARMUP,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
) -> RateCheck:
    """Run ``tick`` paced at ``rate`` Hz (with :data:`LEAD`) for ``warmup`` s, then count ``seconds`` s."""
    pacer = Pacer(rate, lead=LEAD, clock=clock, sleep=sleep)
    for counting in (False, True):
        end = clock() + (seconds if counting else warmup)
        while clock() < end:
            tick()
            pacer.wait()
        if not counting:
            pacer.start()
    return RateCheck(rate, pacer.ticks, pacer.missed, pacer.worst_lateness, pacer.busy, pacer.dropped_time)


@dataclass
class RateChoice:
    """The rate chosen for ``requested`` Hz and the checks that chose it (the last one's rate)."""

    requested: float
    checks: list[RateCheck] = field(default_factory=list)

    @property
    def rate(self) -> float:
        return self.checks[-1].rate if self.checks else self.requested

    def line(self) -> str:
        """One line for the terminal on what was chosen and why."""
        first, last = self.checks[0], self.checks[-1]
        asked = f"{self.requested:g} Hz"
        if last.rate == self.requested:
            return (
                f"{asked} kept here: a tick takes {1e3 * last.tick_cost:.2f} ms of its "
                f"{1e3 / last.rate:.2f} ms, {100 * last.share:.1f} % of deadlines missed in a "
                f"{CHECK_TIME:g} s check"
            )
        why = (
            f"at {asked} a tick took {1e3 * first.tick_cost:.2f} ms of its {1e3 / first.rate:.2f} ms and "
            f"{100 * first.share:.0f} % of deadlines were missed"
        )
        if not last.kept:
            why += (
                f"; {last.rate:g} Hz still misses {100 * last.share:.0f} %: the arm may fall behind the clock"
            )
        return f"cannot keep {asked} here: running at {last.rate:g} Hz ({why})"


def choose_rate(
    make_tick: Callable[[float], Callable[[], None]],
    requested: float,
    *,
    seconds: float = CHECK_TIME,
    warmup: float = WARMUP,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
) -> RateChoice:
    """Check ``requested`` Hz and step down (:meth:`RateCheck.next_rate`) until a rate is kept or none is
    left; ``make_tick(rate)`` returns one tick of a session at ``rate`` Hz; the rest as :func:`check_rate`."""
    choice = RateChoice(float(requested))
    rate: float | None = float(requested)
    while rate is not None:
        result = check_rate(make_tick(rate), rate, seconds=seconds, warmup=warmup, clock=clock, sleep=sleep)
        choice.checks.append(result)
        rate = None if result.kept else result.next_rate(requested)
    return choice


def settle_rate(
    session: TeleopSession,
    live: object | None,
    make: Callable[[float], TeleopSession],
    *,
    view_period: float,
    switch_interval: float,
) -> TeleopSession:
    """Check that this machine keeps ``session``'s rate (the arm holding, the view drawing), step down to a
    rate it keeps (:func:`choose_rate`) and say which in one line; returns a fresh session (time 0, the arm
    at the start) at the chosen rate, the view showing it. ``view_period``: s between the view's snapshots;
    ``switch_interval``: the interpreter's thread switch interval while the view runs (as in the live
    loop)."""
    requested = session.requested_rate
    print(f"sctqp teleop: checking that this machine keeps {requested:g} Hz ({CHECK_TIME:g} s)", flush=True)
    sessions = {requested: session}
    hold = Intent(axes=np.zeros(3))

    def make_tick(rate: float) -> Callable[[], None]:
        current = sessions[rate] = sessions.get(rate) or make(rate)
        if live is not None:
            live.show(current)  # type: ignore[attr-defined]
        next_view = [0.0]

        def tick() -> None:  # the live loop's work: the tick, the view's snapshots
            current.tick(hold)
            now = time.monotonic()
            if live is not None and now >= next_view[0]:
                next_view[0] = now + view_period
                live.update(current.snapshot())  # type: ignore[attr-defined]

        return tick

    previous = sys.getswitchinterval()
    if live is not None:
        sys.setswitchinterval(switch_interval)
    try:
        choice = choose_rate(make_tick, requested)
    finally:
        sys.setswitchinterval(previous)
    print(f"sctqp teleop: {choice.line()}", flush=True)
    fresh = make(choice.rate)
    fresh.requested_rate = requested
    if live is not None:
        live.show(fresh)  # type: ignore[attr-defined]
    return fresh
