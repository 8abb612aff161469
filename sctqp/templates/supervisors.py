"""Supervisors: wrap a scripted user so that an SCT or the correction mode runs in a closed loop.

A closed loop asks its user for a command every tick (``user(t, observation) -> u``), just before the
controller step. A supervisor is such a user: it first updates the task layer (the template's guards, or the
correction mode's deformation and the controller's cylinder), then returns the command the controller should
see. Both work with any loop that calls users this way (:class:`sctqp.sim.loop.ClosedLoop`, a real robot's).
Neither raises inside the loop, whatever the wrapped user returns.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sctqp.cylinder import GeneralizedCylinder
from sctqp.errors import InvalidParameterError
from sctqp.skills import CORRECTION_METHODS, DEFAULT_CORRECTION_METHOD, DEFAULT_CORRECTION_WIDTH, Skill
from sctqp.templates.template import SharedControlTemplate, StateChange

__all__ = [
    "CorrectionController",
    "CorrectionLog",
    "CorrectionSupervisor",
    "Gripper",
    "SupervisedObservation",
    "TemplateSupervisor",
    "User",
    "correction_command",
]


class SupervisedObservation(Protocol):
    """What a supervisor reads from the loop's observation (:class:`sctqp.sim.loop.Observation` has it).

    phase, margin: of the end-effector's section in the active cylinder; ee_position: (3,) m, world frame.
    """

    @property
    def phase(self) -> float: ...

    @property
    def margin(self) -> float: ...

    @property
    def ee_position(self) -> np.ndarray: ...


#: ``user(t, observation) -> command``: whatever the user returns (a (3,) array in [-1, 1], None, garbage).
User = Callable[[float, SupervisedObservation], object]


class Gripper(Protocol):
    """A gripper the template's actions drive; its open and closed openings are its own
    (e.g. :class:`sctqp.sim.MujocoGripper` reads them from its actuator's range)."""

    def open(self) -> None: ...

    def close(self) -> None: ...


class CorrectionController(Protocol):
    """What the correction mode needs from a controller: swapping the enforced cylinder (SharedController)."""

    def set_cylinder(
        self, cylinder: GeneralizedCylinder, section_velocity: np.ndarray | None = None
    ) -> None: ...


def correction_command(command: object) -> np.ndarray | None:
    """``command`` as a finite real (3,) float64 array clipped to [-1, 1], or None when it is not one.

    None, strings, booleans, complex numbers, mappings, wrong shapes and NaN/inf are all "not one": the same
    commands the controller's tick reports as invalid input (and answers with zero motion).
    """
    if command is None:
        return None
    try:
        array = np.asarray(command)
    except Exception:  # whatever a user object's __array__ raises means "not a command"
        return None
    if array.shape != (3,) or array.dtype.kind not in "iuf":
        return None
    array = array.astype(np.float64)
    if not np.all(np.isfinite(array)):
        return None
    return np.clip(array, -1.0, 1.0)


class TemplateSupervisor:
    """Runs a :class:`SharedControlTemplate` in a loop: checks its guards every tick, applies gripper actions.

    Args:
        template: the template, already attached to the loop's controller (``template.attach``).
        user: the user whose commands are passed through unchanged, ``user(t, observation) -> u``.
        gripper: opened or closed when a state with a gripper action is entered (e.g. ``MujocoArm.gripper``);
            None to ignore gripper actions.
        events: (time s, name) pairs raised into the template when their time comes (scripted button presses).
        correction_triggers: times (s) at which the user toggles the correction mode of the active state's
            skill (strictly increasing; see :class:`CorrectionSupervisor`, whose other options are passed in
            ``correction_options``); while it is on the guards are not checked (the arm holds), and the
            deformed cylinder is the one the state's controller enforces, then and whenever the state is
            entered again (the template applies ``state.skill.cylinder``).
        controller: the controller the template is attached to (needed with ``correction_triggers``).

    In a state that holds (``TemplateState.holds``) the controller is sent a zero command: the arm holds.

    Raises:
        InvalidParameterError: a template or user of the wrong type, a gripper without open()/close(), an
            event that is not a (finite time, non-empty name) pair.
    """

    def __init__(
        self,
        template: SharedControlTemplate,
        user: User,
        *,
        gripper: Gripper | None = None,
        events: Sequence[tuple[float, str]] = (),
        correction_triggers: Sequence[float] = (),
        controller: CorrectionController | None = None,
        correction_options: dict[str, object] | None = None,
    ) -> None:
        if not isinstance(template, SharedControlTemplate):
            raise InvalidParameterError(f"template must be a SharedControlTemplate, got {template!r}")
        if not callable(user):
            raise InvalidParameterError(f"user must be callable(t, observation) -> command, got {user!r}")
        if gripper is not None and not (callable(getattr(gripper, "open", None)) and callable(gripper.close)):
            raise InvalidParameterError(
                f"gripper must have open() and close() methods (e.g. MujocoArm.gripper), got {gripper!r}"
            )
        checked: list[tuple[float, str]] = []
        for item in events:
            try:
                time, name = item
                time = float(time)
            except (TypeError, ValueError):
                raise InvalidParameterError(f"events must be (time s, name) pairs, got {item!r}") from None
            if not (math.isfinite(time) and isinstance(name, str) and name):
                raise InvalidParameterError(
                    f"events must be (finite time s, non-empty name) pairs, got {item!r}"
                )
            checked.append((time, name))
        self.template = template
        self.user = user
        self.gripper = gripper
        self._events = sorted(checked)
        self.changes: list[StateChange] = []
        self._zero = np.zeros(3)
        self.correction: CorrectionSupervisor | None = None
        if len(correction_triggers) or correction_options:
            if controller is None or not callable(getattr(controller, "set_cylinder", None)):
                raise InvalidParameterError(
                    f"controller must be the template's controller (set_cylinder) when correction_triggers "
                    f"are given, got {controller!r}"
                )
            self.correction = CorrectionSupervisor(
                template.active.skill,
                controller,
                user,
                correction_triggers,
                skill_source=lambda: template.active.skill,
                **dict(correction_options or {}),  # type: ignore[arg-type]
            )

    def __call__(self, t: float, observation: SupervisedObservation) -> object:
        if self.correction is not None:
            command = self.correction(t, observation)
            if self.correction.mode != "off":
                return command  # the arm holds; the guards wait until the correction ends
        while self._events and self._events[0][0] <= t:
            self.template.raise_event(self._events.pop(0)[1])
        change = self.template.update(t, observation.phase, observation.margin, observation.ee_position)
        if change is not None:
            self.changes.append(change)
        action = self.template.take_gripper_action()
        if self.gripper is not None:
            if action == "open":
                self.gripper.open()
            elif action == "close":
                self.gripper.close()
        if self.correction is None:
            command = self.user(t, observation)
        return self._zero if self.template.holding else command


@dataclass
class CorrectionLog:
    """What a correction did: start and end time (s), phase s_hat, the skill's name, the number of
    deformation updates, how many of those got an invalid command (integrated as zero), failed in the skill
    or were limited (the full step would have folded the tube: :class:`sctqp.skills.CorrectionStep`), the
    command time applied (s: the applied fractions times the update period), the smallest fold level left,
    the last failure."""

    start_time: float
    phase: float
    skill: str = ""
    end_time: float = math.nan
    updates: int = 0
    invalid_commands: int = 0
    failed_updates: int = 0
    limited_updates: int = 0
    applied_time: float = 0.0
    min_fold_level: float = math.inf
    last_error: str = ""


class CorrectionSupervisor:
    """Correction mode in a loop: between two triggers, joystick commands deform the skill, not the arm.

    At each time in ``triggers`` the mode advances: off -> correcting -> off, or with ``placement`` off ->
    placing -> correcting -> off. While placing, the arm holds and the command's ``place_axis`` component
    moves a preview point (:attr:`preview_phase`, starting at the end-effector's phase) along the skill at up
    to ``place_rate`` phase/s; the next trigger starts the correction there. Without placement the
    correction starts at the end-effector's current phase. While it lasts, the user's command is integrated
    into the skill at ``update_rate`` Hz
    (one deformation and cylinder regeneration takes most of a 1 ms tick:
    docs/decisions/0043-correction-update-rate-and-invalid-commands.md), the controller's
    cylinder is replaced by the deformed one, with the section's velocity fed forward so the wall does not
    sweep over the arm, and the controller is sent a zero command (the arm holds). Leaving it resumes
    execution on the adapted skill. A command that is not a finite (3,) real array (see
    :func:`correction_command`) counts as zero, as the tick treats it; nothing raises inside the loop.

    Args:
        skill: the skill to adapt (its cylinder is the controller's).
        controller: the loop's controller (``set_cylinder``).
        user: ``user(t, observation) -> u`` (3,) in [-1, 1].
        triggers: times (s) at which the user toggles the mode, strictly increasing.
        update_rate: Hz, how often the deformation is updated during a correction (and the preview moved).
        method, width: of the corrections (:meth:`Skill.begin_correction`; width in m of path).
        placement: True for the "placing" sub-mode; place_axis: 0, 1 or 2; place_rate: phase/s > 0.
        skill_source: returns the skill to correct when a correction starts (default: ``skill``); the
            template supervisor passes its active state's skill.

    Attributes:
        log: one :class:`CorrectionLog` per correction started.

    Raises:
        InvalidParameterError: a skill of the wrong type, a user that is not callable, triggers that are not
            strictly increasing finite times, an update rate that is not a finite number > 0.
    """

    def __init__(
        self,
        skill: Skill,
        controller: CorrectionController,
        user: User,
        triggers: Sequence[float],
        update_rate: float = 50.0,
        *,
        method: str = DEFAULT_CORRECTION_METHOD,
        width: float = DEFAULT_CORRECTION_WIDTH,
        placement: bool = False,
        place_axis: int = 0,
        place_rate: float = 0.2,
        skill_source: Callable[[], Skill] | None = None,
    ) -> None:
        if not isinstance(skill, Skill):
            raise InvalidParameterError(f"skill must be a Skill, got {skill!r}")
        if not callable(user):
            raise InvalidParameterError(f"user must be callable(t, observation) -> command, got {user!r}")
        try:
            times = [float(t) for t in triggers]
        except (TypeError, ValueError):
            raise InvalidParameterError(f"triggers must be times in s, got {triggers!r}") from None
        if not all(math.isfinite(t) for t in times) or any(b <= a for a, b in itertools.pairwise(times)):
            raise InvalidParameterError(f"triggers must be strictly increasing finite times (s), got {times}")
        if isinstance(update_rate, bool) or not isinstance(
            update_rate, (int, float, np.integer, np.floating)
        ):
            raise InvalidParameterError(f"update_rate must be a number > 0 (Hz), got {update_rate!r}")
        if not (math.isfinite(update_rate) and update_rate >= 1.0):
            # a correction step integrates at most MAX_CORRECTION_DT = 1 s of command
            raise InvalidParameterError(f"update_rate must be >= 1 Hz, got {update_rate!r}")
        if method not in CORRECTION_METHODS:
            raise InvalidParameterError(f"method must be one of {CORRECTION_METHODS}, got {method!r}")
        if isinstance(width, bool) or not isinstance(width, (int, float, np.integer, np.floating)):
            raise InvalidParameterError(f"width must be a number in (0, 10] (m of path), got {width!r}")
        if not (math.isfinite(width) and 0.0 < width <= 10.0):
            raise InvalidParameterError(f"width must be a number in (0, 10] (m of path), got {width!r}")
        if not isinstance(placement, bool):
            raise InvalidParameterError(f"placement must be True or False, got {placement!r}")
        if place_axis not in (0, 1, 2) or isinstance(place_axis, bool):
            raise InvalidParameterError(f"place_axis must be 0, 1 or 2, got {place_axis!r}")
        if isinstance(place_rate, bool) or not isinstance(place_rate, (int, float, np.integer, np.floating)):
            raise InvalidParameterError(f"place_rate must be a number > 0 (phase/s), got {place_rate!r}")
        if not (math.isfinite(place_rate) and place_rate > 0.0):
            raise InvalidParameterError(f"place_rate must be a number > 0 (phase/s), got {place_rate!r}")
        if skill_source is not None and not callable(skill_source):
            raise InvalidParameterError(f"skill_source must be callable() -> Skill, got {skill_source!r}")
        self.skill = skill
        self.controller = controller
        self.method = method
        self.width = float(width)
        self.placement = placement
        self.place_axis = int(place_axis)
        self.place_rate = float(place_rate)
        self._skill_source = skill_source
        self.preview_phase: float | None = None
        self._placing = False
        self.user = user
        self.triggers: tuple[float, ...] = tuple(times)
        self.update_rate = float(update_rate)
        self.log: list[CorrectionLog] = []
        self._pending = list(times)
        self._period = 1.0 / self.update_rate
        self._last_update = -math.inf
        self._last_phase = 0.0
        self._zero = np.zeros(3)

    @property
    def correcting(self) -> bool:
        """True while a correction deforms the skill."""
        return self.skill.correcting

    @property
    def mode(self) -> str:
        """ "off", "placing" (the preview point moves, the arm holds) or "correcting"."""
        if self.skill.correcting:
            return "correcting"
        return "placing" if self._placing else "off"

    def preview_position(self) -> np.ndarray | None:
        """(3,) m: the preview point on the skill's mean while placing or correcting, else None."""
        if self.preview_phase is None or self.mode == "off":
            return None
        return self.skill.preview_position(self.preview_phase)

    def __call__(self, t: float, observation: SupervisedObservation) -> object:
        if self._pending and self._pending[0] <= t:
            self._pending.pop(0)
            self._toggle(t, observation)
        command = self.user(t, observation)
        if self._placing:
            if t - self._last_update >= self._period - 1e-12:
                self._move_preview(command)
                self._last_update = t
            return self._zero
        if not self.skill.correcting:
            return command
        if t - self._last_update >= self._period - 1e-12:
            self._update(command, observation)
            self._last_update = t
        return self._zero

    def _update(self, command: object, observation: SupervisedObservation) -> None:
        """One deformation step with ``command`` (zero when invalid); the controller gets the new cylinder."""
        log = self.log[-1]
        u = correction_command(command)
        if u is None:
            u = self._zero
            log.invalid_commands += 1
        dt = self._period if math.isfinite(self._last_update) else 0.0
        try:
            cylinder = self.skill.correct(u, dt)
            report = self.skill.last_step_report
            if report is not None:
                log.applied_time += report.fraction * dt
                log.limited_updates += int(report.limited)
                log.min_fold_level = min(log.min_fold_level, report.min_fold_level)
            velocity = self.skill.section_velocity(self._phase(observation), self._period) if dt > 0 else None
        except Exception as error:  # inside the loop nothing raises: like the tick, report and hold
            # the skill refused this step: keep enforcing its current cylinder, with a still wall
            log.failed_updates += 1
            log.last_error = f"{type(error).__name__}: {error}"
            self.controller.set_cylinder(self.skill.cylinder, section_velocity=None)
            return
        self.controller.set_cylinder(cylinder, section_velocity=velocity)
        log.updates += 1

    def _phase(self, observation: SupervisedObservation) -> float:
        """The observation's phase clamped to [0, 1]; the last finite one when it is not a finite number."""
        try:
            phase = float(observation.phase)
        except (TypeError, ValueError):
            phase = math.nan
        if math.isfinite(phase):
            self._last_phase = min(max(phase, 0.0), 1.0)
        return self._last_phase

    def _move_preview(self, command: object) -> None:
        u = correction_command(command)
        step = 0.0 if u is None else float(u[self.place_axis]) * self.place_rate * self._period
        self.preview_phase = min(max((self.preview_phase or 0.0) + step, 0.0), 1.0)

    def _toggle(self, t: float, observation: SupervisedObservation) -> None:
        if self.skill.correcting:
            cylinder = self.skill.end_correction()
            self.controller.set_cylinder(cylinder, section_velocity=None)
            self.log[-1].end_time = t
            self.preview_phase = None
            return
        if self._skill_source is not None:
            try:
                skill = self._skill_source()
            except Exception:  # nothing raises inside the loop: keep the current skill
                skill = self.skill
            if isinstance(skill, Skill):
                self.skill = skill
        if self.placement and not self._placing:
            self._placing = True
            self.preview_phase = self._phase(observation)
            self._last_update = -math.inf
            return
        phase = (
            self.preview_phase
            if self._placing and self.preview_phase is not None
            else self._phase(observation)
        )
        self._placing = False
        self.preview_phase = phase
        self.skill.begin_correction(phase, method=self.method, width=self.width)
        self._last_update = -math.inf
        self.log.append(CorrectionLog(start_time=t, phase=phase, skill=self.skill.name))
