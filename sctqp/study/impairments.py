"""Graded impairments of simulated users, as composable seeded filters, and their severity table.

Three kinds of filter (all seeded by an explicit ``numpy.random.Generator``):

* a view filter, :class:`PerceptionBias`: ``bias(view) -> view`` with the objects where the person believes
  they are;
* motor filters on the device's axes, ``filter(t, dt, axes, intensity) -> axes`` (t, dt in s; axes (3,) in
  [-1, 1], only the first ``n_axes`` are touched; ``intensity`` >= 1 scales amplitudes, see :class:`Fatigue`):
  :class:`LowPassNoise`, :class:`Tremor`, :class:`WrongAxisBursts`, :class:`IntermittentRelease`;
* :class:`ReactionDelay` on the whole output (axes and button presses).

:data:`SEVERITY_TABLE` holds every severity's parameters; where each number comes from is in
docs/decisions/0053-severity-table.md (most are stated assumptions, none was tuned to a study result).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sctqp.errors import InvalidParameterError
from sctqp.trials.view import PersonView, UserOutput

__all__ = [
    "SEVERITIES",
    "SEVERITY_TABLE",
    "Fatigue",
    "IntermittentRelease",
    "LowPassNoise",
    "PerceptionBias",
    "ReactionDelay",
    "Severity",
    "Tremor",
    "WrongAxisBursts",
]


@dataclass(frozen=True)
class Severity:
    """One impairment level's parameters (SI units; deflections are fractions of the joystick's full range).

    perception_sigma_xy, perception_sigma_z: m, std of the per-trial bias of each perceived object position
    (horizontal axes, vertical axis); noise_sigma: stationary std of low-pass noise per axis, noise_cutoff_hz:
    its first-order cutoff (Hz); tremor_amplitude: per-axis peak deflection, tremor_frequency_hz: (low, high)
    range the user's tremor frequency is drawn from; delay_s: reaction delay (s); burst_rate_hz,
    release_rate_hz: mean rate of wrong-axis bursts and of releases of the stick (events/s), burst_duration_s,
    release_duration_s: (low, high) of their durations (s); fatigue_per_minute: relative growth per minute of
    the noise and tremor amplitudes and of the settle time.
    """

    perception_sigma_xy: float
    perception_sigma_z: float
    noise_sigma: float
    noise_cutoff_hz: float
    tremor_amplitude: float
    tremor_frequency_hz: tuple[float, float]
    delay_s: float
    burst_rate_hz: float
    burst_duration_s: tuple[float, float]
    release_rate_hz: float
    release_duration_s: tuple[float, float]
    fatigue_per_minute: float


SEVERITIES = ("none", "mild", "moderate", "severe")

#: The severity levels (sources and assumptions for each number: docs/decisions/0053-severity-table.md).
SEVERITY_TABLE: dict[str, Severity] = {
    "none": Severity(0.0, 0.0, 0.0, 1.0, 0.0, (4.0, 8.0), 0.0, 0.0, (0.2, 0.5), 0.0, (0.3, 1.0), 0.0),
    "mild": Severity(
        0.005, 0.0025, 0.05, 1.0, 0.05, (4.0, 8.0), 0.1, 0.02, (0.2, 0.5), 0.02, (0.3, 1.0), 0.1
    ),
    "moderate": Severity(
        0.01, 0.005, 0.1, 1.0, 0.15, (4.0, 8.0), 0.2, 0.05, (0.2, 0.5), 0.05, (0.3, 1.0), 0.2
    ),
    "severe": Severity(0.02, 0.01, 0.2, 1.0, 0.3, (4.0, 8.0), 0.3, 0.1, (0.2, 0.5), 0.1, (0.3, 1.0), 0.4),
}


def as_float(value: object) -> float:
    """``value`` as a float, NaN if it is not a real number (view fields read inside a tick never raise)."""
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return math.nan


def finite_vector(vector: np.ndarray) -> bool:
    """Whether every entry of the 1-D float array is finite (np.all(np.isfinite(v)) without its overhead)."""
    return all(map(math.isfinite, vector.tolist()))


def clip_unit(vector: np.ndarray) -> np.ndarray:
    """np.clip(vector, -1, 1) (same values, NaN kept) for a float array, without np.clip's overhead."""
    return np.minimum(np.maximum(vector, -1.0), 1.0)


def _with_objects(view: PersonView, objects: dict[str, np.ndarray]) -> PersonView:
    """dataclasses.replace(view, objects=objects) for the frozen PersonView, without its overhead."""
    seen = object.__new__(type(view))
    seen.__dict__.update(view.__dict__)
    seen.__dict__["objects"] = objects
    return seen


def check_rng(rng: object) -> np.random.Generator:
    """``rng`` if it is a numpy Generator, else InvalidParameterError."""
    if not isinstance(rng, np.random.Generator):
        raise InvalidParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def _nonnegative(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise InvalidParameterError(f"{name} must be a finite value >= 0, got {value}")
    return value


def _interval(name: str, value: tuple[float, float]) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be a pair (low, high), got {value!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and 0.0 <= low <= high):
        raise InvalidParameterError(f"{name} must be (low, high) with 0 <= low <= high, got {value!r}")
    return low, high


def _n_axes(n_axes: int) -> int:
    if n_axes not in (1, 2, 3):
        raise InvalidParameterError(f"n_axes must be 1, 2 or 3, got {n_axes!r}")
    return int(n_axes)


class PerceptionBias:
    """Each object is seen displaced by a fixed per-trial bias (m), drawn on first sight (names in sorted
    order) from N(0, diag(sigma_xy, sigma_xy, sigma_z)^2), or taken from ``offsets`` {name: (3,)}."""

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        sigma_xy: float = 0.0,
        sigma_z: float = 0.0,
        offsets: Mapping[str, ArrayLike] | None = None,
    ) -> None:
        self.rng = check_rng(rng)
        self.sigma = np.array([_nonnegative("sigma_xy", sigma_xy)] * 2 + [_nonnegative("sigma_z", sigma_z)])
        self.offsets: dict[str, np.ndarray] = {}
        for name, offset in (offsets or {}).items():
            vector = np.asarray(offset, dtype=np.float64)
            if vector.shape != (3,) or not np.all(np.isfinite(vector)):
                raise InvalidParameterError(f"offsets[{name!r}] must be 3 finite numbers (m), got {offset!r}")
            self.offsets[str(name)] = vector

    def __call__(self, view: PersonView) -> PersonView:
        seen = {}
        for name in sorted(view.objects):
            if name not in self.offsets:
                self.offsets[name] = self.rng.normal(0.0, 1.0, 3) * self.sigma
            try:
                seen[name] = np.asarray(view.objects[name], dtype=np.float64) + self.offsets[name]
            except (TypeError, ValueError):  # not a position: the person does not see that object
                continue
        return _with_objects(view, seen)


class Fatigue:
    """Impairment intensity growing linearly with time: ``factor(t) = 1 + per_minute * t / 60`` (t in s)."""

    def __init__(self, per_minute: float = 0.0) -> None:
        self.per_minute = _nonnegative("per_minute", per_minute)

    def factor(self, t: float) -> float:
        """The multiplier (>= 1) at time ``t`` (s); 1 for t <= 0 or a non-finite t."""
        if not (math.isfinite(t) and t > 0.0):
            return 1.0
        return 1.0 + self.per_minute * t / 60.0


class LowPassNoise:
    """Additive first-order low-pass (Ornstein-Uhlenbeck) noise per axis, stationary std ``sigma``, cutoff
    ``cutoff_hz``; the exact discretisation for the tick's dt, so the statistics do not depend on the rate."""

    def __init__(
        self, rng: np.random.Generator, sigma: float, cutoff_hz: float = 1.0, n_axes: int = 3
    ) -> None:
        self.rng = check_rng(rng)
        self.sigma = _nonnegative("sigma", sigma)
        self.cutoff_hz = _nonnegative("cutoff_hz", cutoff_hz)
        if self.cutoff_hz == 0.0:
            raise InvalidParameterError("cutoff_hz must be > 0")
        self.n_axes = _n_axes(n_axes)
        self.state = self.rng.normal(0.0, 1.0, self.n_axes)  # unit-variance stationary state

    def __call__(self, t: float, dt: float, axes: np.ndarray, intensity: float = 1.0) -> np.ndarray:
        if dt > 0.0:
            decay = math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
            self.state = decay * self.state + math.sqrt(1.0 - decay * decay) * self.rng.normal(
                0.0, 1.0, self.n_axes
            )
        out = axes.copy()
        out[: self.n_axes] += intensity * self.sigma * self.state
        return out


class Tremor:
    """A sinusoidal tremor added to the axes: one frequency (Hz, drawn uniformly in ``frequency_hz``) and, per
    axis, a random phase and a weight from a random unit direction, times ``amplitude`` (peak deflection)."""

    def __init__(
        self,
        rng: np.random.Generator,
        amplitude: float,
        frequency_hz: tuple[float, float] = (4.0, 8.0),
        n_axes: int = 3,
    ) -> None:
        self.rng = check_rng(rng)
        self.amplitude = _nonnegative("amplitude", amplitude)
        low, high = _interval("frequency_hz", frequency_hz)
        self.n_axes = _n_axes(n_axes)
        self.frequency_hz = float(self.rng.uniform(low, high))
        self.phases = self.rng.uniform(0.0, 2.0 * math.pi, self.n_axes)
        direction = self.rng.normal(0.0, 1.0, self.n_axes)
        self.weights = np.abs(direction) / max(float(np.linalg.norm(direction)), 1e-12)

    def __call__(self, t: float, dt: float, axes: np.ndarray, intensity: float = 1.0) -> np.ndarray:
        out = axes.copy()
        wave = np.sin(2.0 * math.pi * self.frequency_hz * t + self.phases)
        out[: self.n_axes] += intensity * self.amplitude * self.weights * wave
        return out


class _Episodes:
    """Poisson-started episodes (mean rate ``rate_hz``), each lasting a duration drawn in ``duration_s``."""

    def __init__(self, rng: np.random.Generator, rate_hz: float, duration_s: tuple[float, float]) -> None:
        self.rng = check_rng(rng)
        self.rate_hz = _nonnegative("rate_hz", rate_hz)
        self.duration_s = _interval("duration_s", duration_s)
        self.until = -math.inf
        self.count = 0

    def active(self, t: float, dt: float) -> bool:
        """Whether an episode covers time ``t`` (starting a new one with probability 1 - exp(-rate dt))."""
        if t < self.until:
            return True
        if self.rate_hz > 0.0 and dt > 0.0 and self.rng.random() < -math.expm1(-self.rate_hz * dt):
            self.until = t + float(self.rng.uniform(*self.duration_s))
            self.count += 1
            return True
        return False


class WrongAxisBursts:
    """Bursts during which the axes go the wrong way: two axes swapped or one axis's sign flipped (chosen at
    random per burst among the first ``n_axes``); ``count`` is the number of bursts so far."""

    def __init__(
        self,
        rng: np.random.Generator,
        rate_hz: float,
        duration_s: tuple[float, float] = (0.2, 0.5),
        n_axes: int = 3,
    ) -> None:
        self.episodes = _Episodes(rng, rate_hz, duration_s)
        self.rng = self.episodes.rng
        self.n_axes = _n_axes(n_axes)
        self.mixing = np.eye(3)
        self._burst = 0

    @property
    def count(self) -> int:
        return self.episodes.count

    def __call__(self, t: float, dt: float, axes: np.ndarray, intensity: float = 1.0) -> np.ndarray:
        if not self.episodes.active(t, dt):
            return axes
        if self.episodes.count != self._burst:
            self._burst = self.episodes.count
            self.mixing = np.eye(3)
            if self.n_axes >= 2 and self.rng.random() < 0.5:
                i, j = self.rng.choice(self.n_axes, size=2, replace=False)
                self.mixing[[i, j]] = self.mixing[[j, i]]
            else:
                k = int(self.rng.integers(self.n_axes))
                self.mixing[k, k] = -1.0
        return self.mixing @ axes


class IntermittentRelease:
    """Episodes during which the hand slips off the stick: the axes return to rest (zero)."""

    def __init__(
        self, rng: np.random.Generator, rate_hz: float, duration_s: tuple[float, float] = (0.3, 1.0)
    ):
        self.episodes = _Episodes(rng, rate_hz, duration_s)

    @property
    def count(self) -> int:
        return self.episodes.count

    def __call__(self, t: float, dt: float, axes: np.ndarray, intensity: float = 1.0) -> np.ndarray:
        return np.zeros_like(axes) if self.episodes.active(t, dt) else axes


class ReactionDelay:
    """The output (axes and button presses) appears ``delay_s`` later; before the first delayed sample the
    stick rests at zero. Samples falling due in the same tick are merged (latest axes, every button kept)."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s = _nonnegative("delay_s", delay_s)
        self._queue: deque[tuple[float, UserOutput]] = deque()
        self._last: np.ndarray | None = np.zeros(3)

    def __call__(self, t: float, output: UserOutput) -> UserOutput:
        if self.delay_s == 0.0:
            return output
        if math.isfinite(t):
            self._queue.append((t + self.delay_s, output))
        buttons: frozenset[str] = frozenset()
        while self._queue and self._queue[0][0] <= t + 1e-9:
            _, sample = self._queue.popleft()
            self._last = sample.command
            buttons = buttons | sample.buttons
        command = None if self._last is None else np.array(self._last, dtype=np.float64)
        return UserOutput(command, buttons)
