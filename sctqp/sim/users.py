"""Scripted users for closed-loop runs: callables ``user(t, observation) -> command (3,) or None``.

Commands are in the input mapping's frame (the controller's mapping decides what they mean); users that need
a direction in a particular frame take a ``frame`` argument ("world" or "cylinder"). Returning None means "no
new command" (the controller then sees the last command age and goes stale).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from sctqp import moved_attributes
from sctqp.errors import InvalidParameterError
from sctqp.sim.loop import Observation, User

Frame = Literal["world", "cylinder"]


def _check_frame(frame: str) -> None:
    if frame not in ("world", "cylinder"):
        raise InvalidParameterError(f"frame must be 'world' or 'cylinder', got {frame!r}")


def _vector(name: str, value: ArrayLike) -> np.ndarray:
    """``value`` as a float64 (3,) array, or InvalidParameterError naming ``name``."""
    try:
        vector = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be 3 numbers, got {value!r}") from None
    if vector.shape != (3,):
        raise InvalidParameterError(f"{name} must have shape (3,), got {vector.shape}")
    return vector


class ConstantUser:
    """Always the same command (3,) (NaN entries allowed: a user that sends an invalid command)."""

    def __init__(self, command: ArrayLike) -> None:
        self.command = _vector("command", command)

    def __call__(self, t: float, observation: Observation) -> np.ndarray:
        return self.command


class StuckUser(ConstantUser):
    """A joystick stuck at full deflection: every axis at +-1 (signs given by ``direction``)."""

    def __init__(self, direction: ArrayLike = (1.0, 1.0, 1.0)) -> None:
        signs = np.sign(_vector("direction", direction))
        signs[signs == 0.0] = 1.0
        super().__init__(signs)


class RandomUser:
    """Piecewise-constant random commands, uniform in [-1, 1]^3, a new one every ``hold_time`` s (seeded)."""

    def __init__(self, rng: np.random.Generator, *, hold_time: float = 0.3, amplitude: float = 1.0) -> None:
        if not (math.isfinite(hold_time) and hold_time > 0.0):
            raise InvalidParameterError(f"hold_time must be > 0 s, got {hold_time}")
        self.rng = rng
        self.hold_time = float(hold_time)
        self.amplitude = float(amplitude)
        self._next_change = -math.inf
        self._command = np.zeros(3)

    def __call__(self, t: float, observation: Observation) -> np.ndarray:
        if t >= self._next_change:
            self._command = self.amplitude * self.rng.uniform(-1.0, 1.0, size=3)
            self._next_change = t + self.hold_time
        return self._command


class OutwardPushUser:
    """Full deflection away from the directrix (in the section plane), plus ``forward`` along the tangent."""

    def __init__(self, *, frame: Frame = "world", strength: float = 1.0, forward: float = 0.0) -> None:
        _check_frame(frame)
        self.frame = frame
        self.strength = float(strength)
        self.forward = float(forward)

    def __call__(self, t: float, observation: Observation) -> np.ndarray:
        offset = observation.ee_position - observation.center
        local = observation.basis.T @ offset
        norm = float(np.linalg.norm(local))
        direction2 = local / norm if norm > 1e-9 else np.array([1.0, 0.0])
        if self.frame == "cylinder":
            return np.array([self.forward, self.strength * direction2[0], self.strength * direction2[1]])
        world = self.strength * (observation.basis @ direction2) + self.forward * observation.tangent
        return world


class OscillatingUser:
    """Sinusoidal command amplitude * sin(2 pi f t + phase) along ``axis`` (3,), optionally plus an offset."""

    def __init__(
        self,
        *,
        axis: ArrayLike = (0.0, 1.0, 0.0),
        amplitude: float = 1.0,
        frequency: float = 2.0,
        offset: ArrayLike = (0, 0, 0),
    ) -> None:
        self.axis = _vector("axis", axis)
        self.amplitude = float(amplitude)
        self.frequency = float(frequency)
        self.offset = _vector("offset", offset)

    def __call__(self, t: float, observation: Observation) -> np.ndarray:
        return self.offset + self.amplitude * math.sin(2.0 * math.pi * self.frequency * t) * self.axis


class AlongDirectrixUser:
    """Forward along the directrix at ``speed`` (fraction of full deflection); backward if negative."""

    def __init__(self, *, frame: Frame = "world", speed: float = 1.0) -> None:
        _check_frame(frame)
        self.frame = frame
        self.speed = float(speed)

    def __call__(self, t: float, observation: Observation) -> np.ndarray:
        if self.frame == "cylinder":
            return np.array([self.speed, 0.0, 0.0])
        return self.speed * np.asarray(observation.tangent, dtype=np.float64)


class NaNInjectorUser:
    """Wraps a user; every ``period`` s, for ``burst`` s, replaces the command with NaN (or a wrong shape)."""

    def __init__(
        self, base: User, *, period: float = 0.5, burst: float = 0.02, wrong_shape: bool = False
    ) -> None:
        if not (period > 0.0 and 0.0 < burst < period):
            raise InvalidParameterError(f"need 0 < burst < period, got burst={burst}, period={period}")
        self.base = base
        self.period = float(period)
        self.burst = float(burst)
        self.wrong_shape = bool(wrong_shape)

    def __call__(self, t: float, observation: Observation) -> object:
        command = self.base(t, observation)
        if math.fmod(t, self.period) < self.burst:
            return np.full(2, 0.5) if self.wrong_shape else np.full(3, np.nan)
        return command


class StaleUser:
    """Wraps a user and stops sending (returns None) from ``stop_after`` s on."""

    def __init__(self, base: User, *, stop_after: float = 1.0) -> None:
        self.base = base
        self.stop_after = float(stop_after)
        self._t0: float | None = None

    def __call__(self, t: float, observation: Observation) -> object:
        if self._t0 is None:
            self._t0 = t
        if t - self._t0 >= self.stop_after:
            return None
        return self.base(t, observation)


class ScheduledUser:
    """Hands over between users at given times: ``plan`` is [(t_from s, user), ...], the first at once."""

    def __init__(self, plan: Sequence[tuple[float, User]]) -> None:
        self.plan = sorted(((float(start), user) for start, user in plan), key=lambda item: item[0])
        if not self.plan:
            raise InvalidParameterError("a schedule needs at least one (start time, user) pair")

    def __call__(self, t: float, observation: Observation) -> object:
        current = self.plan[0][1]
        for start, user in self.plan:
            if t >= start:
                current = user
        return current(t, observation)


__getattr__ = moved_attributes(__name__, "sctqp.trials.view", ("PersonViewUser",))
