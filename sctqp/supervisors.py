"""Supervisors: wrap a scripted user so that an SCT or the correction mode runs in a closed loop.

A closed loop asks its user for a command every tick (``user(t, observation) -> u``), just before the
controller step. A supervisor is such a user: it first updates the task layer (the template's guards, or the
correction mode's deformation and the controller's cylinder), then returns the command the controller should
see. Both work with any loop that calls users this way (:class:`sctqp.sim.loop.ClosedLoop`, a real robot's).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.skill import Skill
from sctqp.template import SharedControlTemplate, StateChange

__all__ = ["CorrectionSupervisor", "TemplateSupervisor"]

#: Finger opening (m per finger) the gripper actions map to on the bundled Panda.
GRIPPER_OPENINGS = {"open": 0.04, "close": 0.0}


class TemplateSupervisor:
    """Runs a :class:`SharedControlTemplate` in a loop: checks its guards every tick, applies gripper actions.

    Args:
        template: the template, already attached to the loop's controller (``template.attach``).
        user: the user whose commands are passed through, ``user(t, observation) -> u``.
        gripper: called with the finger opening (m) when a state with a gripper action is entered
            (e.g. ``MujocoArm.set_gripper``); None to ignore gripper actions.
        events: (time s, name) pairs raised into the template when their time comes (scripted button presses).
    """

    def __init__(
        self,
        template: SharedControlTemplate,
        user: Callable[[float, Any], Any],
        *,
        gripper: Callable[[float], None] | None = None,
        events: Sequence[tuple[float, str]] = (),
    ) -> None:
        self.template = template
        self.user = user
        self.gripper = gripper
        self._events = sorted(events)
        self.changes: list[StateChange] = []

    def __call__(self, t: float, observation: Any) -> Any:
        while self._events and self._events[0][0] <= t:
            self.template.raise_event(self._events.pop(0)[1])
        change = self.template.update(t, observation.phase, observation.margin, observation.ee_position)
        if change is not None:
            self.changes.append(change)
        action = self.template.take_gripper_action()
        if action is not None and self.gripper is not None:
            self.gripper(GRIPPER_OPENINGS[action])
        return self.user(t, observation)


@dataclass
class CorrectionLog:
    """What a correction did: start and end time (s), phase s_hat, and the number of deformation updates."""

    start_time: float
    phase: float
    end_time: float = math.nan
    updates: int = 0


@dataclass
class CorrectionSupervisor:
    """Correction mode in a loop: between two triggers, joystick commands deform the skill, not the arm.

    At each time in ``triggers`` the mode toggles. Entering it starts a correction at the end-effector's
    current phase; while it lasts, the user's command is integrated into the skill at ``update_rate`` Hz
    (the deformation and cylinder regeneration cost about a millisecond, too much for every 1 kHz tick), the
    controller's cylinder is replaced by the deformed one, with the section's velocity fed forward so the wall
    does not sweep over the arm, and the controller is sent a zero command (the arm holds). Leaving it
    resumes execution on the adapted skill.

    Args:
        skill: the skill to adapt (its cylinder is the controller's).
        controller: the loop's controller (``set_cylinder``).
        user: ``user(t, observation) -> u`` (3,) in [-1, 1].
        triggers: times (s) at which the user toggles the mode, increasing.
        update_rate: Hz, how often the deformation is updated during a correction.
    """

    skill: Skill
    controller: Any
    user: Callable[[float, Any], Any]
    triggers: Sequence[float]
    update_rate: float = 50.0
    log: list[CorrectionLog] = field(default_factory=list)

    def __post_init__(self) -> None:
        triggers = [float(t) for t in self.triggers]
        if any(b <= a for a, b in itertools.pairwise(triggers)):
            raise InvalidParameterError(f"triggers must be strictly increasing times (s), got {triggers}")
        if not (math.isfinite(self.update_rate) and self.update_rate > 0.0):
            raise InvalidParameterError(f"update_rate must be > 0 Hz, got {self.update_rate!r}")
        self._pending = triggers
        self._period = 1.0 / self.update_rate
        self._last_update = -math.inf
        self._zero = np.zeros(3)

    @property
    def correcting(self) -> bool:
        """True while the correction mode is on."""
        return self.skill.correcting

    def __call__(self, t: float, observation: Any) -> Any:
        if self._pending and self._pending[0] <= t:
            self._pending.pop(0)
            self._toggle(t, observation)
        command = self.user(t, observation)
        if not self.skill.correcting:
            return command
        if t - self._last_update >= self._period - 1e-12:
            u = np.asarray(command, dtype=np.float64) if command is not None else self._zero
            if u.shape == (3,) and np.all(np.isfinite(u)):
                dt = self._period if math.isfinite(self._last_update) else 0.0
                cylinder = self.skill.correct(np.clip(u, -1.0, 1.0), dt)
                velocity = self.skill.section_velocity(observation.phase, self._period) if dt > 0 else None
                self.controller.set_cylinder(cylinder, section_velocity=velocity)
                self.log[-1].updates += 1
            self._last_update = t
        return self._zero

    def _toggle(self, t: float, observation: Any) -> None:
        if self.skill.correcting:
            cylinder = self.skill.end_correction()
            self.controller.set_cylinder(cylinder, section_velocity=None)
            self.log[-1].end_time = t
            return
        phase = float(min(max(observation.phase, 0.0), 1.0))
        self.skill.begin_correction(phase)
        self._last_update = -math.inf
        self.log.append(CorrectionLog(start_time=t, phase=phase))
