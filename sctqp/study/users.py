"""Simulated users of the assistance study: a goal-directed pick intent, impairments and joystick interfaces.

A user is any callable ``user(view: PersonView) -> UserOutput`` (:mod:`sctqp.trials.view`). The users here see
only the view (the hand, the gripper, the objects, the displayed state, the joystick mode), never the tube
or a state's goal. :class:`PickIntent` alone is an unimpaired 3-axis user; :class:`SimulatedUser` composes an
intent with a perception filter, an interface, motor impairments and a reaction delay; :func:`make_user`
builds one from a severity (:data:`~sctqp.study.impairments.SEVERITY_TABLE`) and an interface name. The
intents live in :mod:`sctqp.study.intent` (re-exported here).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.study.impairments import (
    SEVERITIES,
    SEVERITY_TABLE,
    Fatigue,
    IntermittentRelease,
    LowPassNoise,
    PerceptionBias,
    ReactionDelay,
    Tremor,
    WrongAxisBursts,
    as_float,
    check_rng,
    clip_unit,
)
from sctqp.study.intent import DEFAULT_STATE_PHASES, PHASES, ObstacleAwarePickIntent, PickIntent
from sctqp.study.interfaces import DeviceOutput, KeyboardInterface, ThreeAxisJoystick, TwoAxisJoystick
from sctqp.trials.view import PersonView, UserOutput

__all__ = [
    "DEFAULT_STATE_PHASES",
    "INTERFACES",
    "PHASES",
    "SEVERITIES",
    "TASK_KINDS",
    "Interface",
    "MotorFilter",
    "ObstacleAwarePickIntent",
    "PickIntent",
    "SampledUser",
    "SimulatedUser",
    "User",
    "make_user",
]

#: A user: what a person sees -> what the person does.
User = Callable[[PersonView], UserOutput]

INTERFACES = ("3-axis", "2-axis", "keyboard")
TASK_KINDS = ("pick", "pick_obstacle")


class Interface(Protocol):
    """An input device: ``interface(view, wanted) -> DeviceOutput`` (see :mod:`sctqp.study.interfaces`)."""

    n_axes: int
    mode_switches: int

    def __call__(self, view: PersonView, wanted: UserOutput) -> DeviceOutput: ...


class MotorFilter(Protocol):
    """A motor impairment on the device axes: ``filter(t, dt, axes (3,), intensity) -> axes (3,)``."""

    def __call__(self, t: float, dt: float, axes: np.ndarray, intensity: float = 1.0) -> np.ndarray: ...


class SimulatedUser:
    """A composed user: ``perception`` (view -> view) -> ``intent`` (view -> wanted direction and buttons)
    -> ``interface`` (-> device axes) -> ``motor`` filters in order (while the hand is on the stick, with the
    fatigue factor as intensity) -> ``delay``. An interface with ``motor_on_intent`` (a keyboard: its axes are
    0 or +-1) takes the motor filters on the wanted direction instead, before it turns it into keys.
    Components are public; any may be replaced by outside models.
    """

    def __init__(
        self,
        intent: User,
        interface: Interface | None = None,
        *,
        perception: Callable[[PersonView], PersonView] | None = None,
        motor: Sequence[MotorFilter] = (),
        delay: ReactionDelay | None = None,
        fatigue: Fatigue | None = None,
    ) -> None:
        if not callable(intent):
            raise InvalidParameterError(f"intent must be a callable PersonView -> UserOutput, got {intent!r}")
        self.intent = intent
        self.interface: Interface = interface if interface is not None else ThreeAxisJoystick()
        self.perception = perception
        self.motor = list(motor)
        self.delay = delay
        self.fatigue = fatigue
        self._last_time: float | None = None

    @property
    def mode_switches(self) -> int:
        """Mode switches made so far (0 for a device without modes)."""
        return int(getattr(self.interface, "mode_switches", 0))

    def __call__(self, view: PersonView) -> UserOutput:
        t = as_float(view.time)
        dt = 0.0
        if self._last_time is not None and math.isfinite(t) and t > self._last_time:
            dt = t - self._last_time
        if math.isfinite(t):
            self._last_time = t if self._last_time is None else max(self._last_time, t)
        seen = self.perception(view) if self.perception is not None else view
        wanted = self.intent(seen)
        on_intent = getattr(self.interface, "motor_on_intent", False)
        if on_intent and wanted.command is not None:
            moved = self._move(t, dt, wanted.command)
            wanted = UserOutput(moved, wanted.buttons)
        device = self.interface(seen, wanted)
        axes = device.axes
        if axes is not None and not on_intent:
            moved = self._move(t, dt, axes)
            axes = moved if device.held else np.asarray(axes, dtype=np.float64)
        output = UserOutput(axes, device.buttons)
        return self.delay(t, output) if self.delay is not None else output

    def _move(self, t: float, dt: float, axes: object) -> np.ndarray:
        """``axes`` (3,) through the motor filters (every filter steps every call, so their clocks stay in
        step), clipped to [-1, 1]."""
        intensity = self.fatigue.factor(t) if self.fatigue is not None else 1.0
        moved = np.asarray(axes, dtype=np.float64)
        for motor_filter in self.motor:
            moved = motor_filter(t, dt, moved, intensity)
        return clip_unit(moved)


class SampledUser:
    """Samples ``user`` at most every ``1 / rate_hz`` s (a joystick's sample rate, Hz) and repeats its last
    axes at the ticks in between (button presses are not repeated), so a fast control loop need not run the
    person model at every tick."""

    def __init__(self, user: User, rate_hz: float = 100.0) -> None:
        if not callable(user):
            raise InvalidParameterError(f"user must be a callable PersonView -> UserOutput, got {user!r}")
        rate_hz = float(rate_hz)
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise InvalidParameterError(f"rate_hz must be a finite value > 0, got {rate_hz}")
        self.user = user
        self.period = 1.0 / rate_hz
        self._next_sample = -math.inf
        self._last: np.ndarray | None = np.zeros(3)

    @property
    def mode_switches(self) -> int:
        """The sampled user's mode switches (0 if it does not count them)."""
        return int(getattr(self.user, "mode_switches", 0))

    def __call__(self, view: PersonView) -> UserOutput:
        t = as_float(view.time)
        if math.isfinite(t) and t < self._next_sample - 1e-9:
            return UserOutput(None if self._last is None else self._last.copy())
        output = self.user(view)
        self._last = None if output.command is None else np.array(output.command, dtype=np.float64)
        if math.isfinite(t):  # keep to the sample grid unless a sample was missed
            on_grid = self._next_sample + self.period
            self._next_sample = on_grid if on_grid > t else t + self.period
        return output


def make_user(
    severity: str,
    interface: str,
    rng: np.random.Generator,
    task_kind: str = "pick",
    *,
    automatic_gripper: bool = False,
) -> SimulatedUser:
    """A seeded simulated user: ``severity`` in :data:`SEVERITIES` (parameters from
    :data:`~sctqp.study.impairments.SEVERITY_TABLE`), ``interface`` in :data:`INTERFACES`, ``task_kind`` in
    :data:`TASK_KINDS` ("pick_obstacle": the intent routes over a seen "box" and uses the correction mode
    when a template is shown). Each component draws from its own stream spawned from ``rng``, so the same
    generator state gives the same user. ``automatic_gripper``: see :class:`PickIntent` (the condition closes
    the gripper by itself and the person knows it; it draws nothing, so the user is otherwise the same)."""
    if severity not in SEVERITY_TABLE:
        raise InvalidParameterError(f"severity must be one of {SEVERITIES}, got {severity!r}")
    if interface not in INTERFACES:
        raise InvalidParameterError(f"interface must be one of {INTERFACES}, got {interface!r}")
    if task_kind not in TASK_KINDS:
        raise InvalidParameterError(f"task_kind must be one of {TASK_KINDS}, got {task_kind!r}")
    check_rng(rng)
    level = SEVERITY_TABLE[severity]
    try:
        streams = rng.spawn(6)
    except (TypeError, ValueError):  # a generator built without a SeedSequence
        streams = [np.random.default_rng(int(seed)) for seed in rng.integers(0, 2**63, size=6)]
    fatigue = Fatigue(level.fatigue_per_minute)
    intent = (
        ObstacleAwarePickIntent(fatigue=fatigue, use_correction=True, automatic_gripper=automatic_gripper)
        if task_kind == "pick_obstacle"
        else PickIntent(fatigue=fatigue, automatic_gripper=automatic_gripper)
    )
    device: Interface = (
        TwoAxisJoystick(streams[0])
        if interface == "2-axis"
        else KeyboardInterface(streams[0])
        if interface == "keyboard"
        else ThreeAxisJoystick()
    )
    n_axes = device.n_axes
    return SimulatedUser(
        intent,
        device,
        perception=PerceptionBias(
            streams[1], sigma_xy=level.perception_sigma_xy, sigma_z=level.perception_sigma_z
        ),
        motor=[
            LowPassNoise(streams[2], level.noise_sigma, level.noise_cutoff_hz, n_axes),
            Tremor(streams[3], level.tremor_amplitude, level.tremor_frequency_hz, n_axes),
            WrongAxisBursts(streams[4], level.burst_rate_hz, level.burst_duration_s, n_axes),
            IntermittentRelease(streams[5], level.release_rate_hz, level.release_duration_s),
        ],
        delay=ReactionDelay(level.delay_s),
        fatigue=fatigue,
    )
