"""The correction mode inside a trial, two ways (one interface, :class:`Correction`):

- :class:`DrivingCorrection` (condition C3): while the correction mode is on, the user's command still moves
  the arm and its part across the path bends the path at the arm
  (docs/decisions/0070-correction-by-driving.md);
- :class:`PlacedCorrection` (the live session's keys): the user places a preview point on the skill, then the
  move keys deform the skill there while the arm holds (paper section 3.2), with a chosen width.

Either ends when the template changes state; the deformed skill stays applied.
"""

from __future__ import annotations

import abc
import math

import numpy as np

from sctqp.control.controller import SharedController
from sctqp.control.input_mapping import LinearVelocityMapping
from sctqp.errors import SctqpError
from sctqp.skills import DEFAULT_CORRECTION_WIDTH, Skill
from sctqp.templates import SharedControlTemplate

__all__ = [
    "CORRECTION_PERIOD",
    "CORRECTION_RECENTRE",
    "Correction",
    "DrivingCorrection",
    "PlacedCorrection",
    "steer_correction",
]

#: C3: a correction step every CORRECTION_PERIOD s; the bump restarts at the arm once the arm's mean point is
#: CORRECTION_RECENTRE m from the bump's centre.
CORRECTION_PERIOD = 0.02
CORRECTION_RECENTRE = 0.03
#: PlacedCorrection: the deformation is updated at this rate (Hz); the preview point moves at PREVIEW_RATE
#: phase per second of a held key; widths (m of path) step by WIDTH_FACTOR within WIDTH_RANGE.
CORRECTION_UPDATE_RATE = 50.0
PREVIEW_RATE = 0.2
WIDTH_FACTOR = 1.25
WIDTH_RANGE = (0.02, 2.0)


def steer_correction(
    skill: Skill, controller: SharedController, command: object, step: float, centre_phase: float
) -> float:
    """One step (``step`` s) of C3's correction by driving; returns the correction's centre phase.

    The command's part across the path's tangent at the arm deforms the skill's mean there (the active
    correction, restarted at the arm's phase when its centre has fallen CORRECTION_RECENTRE m behind), and
    the controller gets the deformed cylinder with its section velocity, so the wall carries the arm; the
    command itself still moves the arm (along the path). A refused step keeps the skill as it was."""
    device = command if isinstance(command, np.ndarray) else None
    if device is None or device.shape != (3,) or not np.all(np.isfinite(device)):
        return centre_phase
    u = np.clip(device, -1.0, 1.0)
    query = controller.last_query
    phase = centre_phase if query is None else min(max(float(query.phase), 0.0), 1.0)
    means = skill.kmp.predict_mean(np.array([max(phase - 0.01, 0.0), min(phase + 0.01, 1.0), centre_phase]))
    here = skill.kmp.predict_mean(np.array([phase]))[0]
    tangent = means[1] - means[0]
    length = float(np.linalg.norm(tangent))
    if length > 1e-9:
        tangent /= length
        u = u - float(u @ tangent) * tangent
    try:
        if float(np.linalg.norm(here - means[2])) > CORRECTION_RECENTRE:
            skill.end_correction()
            skill.begin_correction(phase)
            centre_phase = phase
        skill.correct(u, step)
        velocity = skill.section_velocity(phase, step) if step > 0.0 else None
        if velocity is not None:
            limit = 0.9 * (controller.config.objective.slack_max - controller.config.rows.recovery_speed)
            speed = float(np.linalg.norm(velocity))
            if not math.isfinite(speed):
                velocity = None
            elif speed > limit:
                velocity = velocity * (limit / speed)
        controller.set_cylinder(skill.cylinder, velocity)
    except SctqpError:  # a refused step keeps the skill as it was, like CorrectionSupervisor
        pass
    return centre_phase


def _arm_phase(controller: SharedController) -> float:
    """The arm's section phase in the active tube, in [0, 1] (0 before the first tick)."""
    query = controller.last_query
    return min(max(0.0 if query is None else float(query.phase), 0.0), 1.0)


class Correction(abc.ABC):
    """The correction mode of a trial: :meth:`toggle` on the user's "correct", :meth:`step` every tick while
    :attr:`engaged`, :meth:`interrupt` when the template changes state.

    Attributes:
        engaged: the user's commands go to the correction; skill: the skill being corrected (or None);
        started: corrections begun; message: what the last action did, for a display.
    """

    def __init__(self) -> None:
        self.skill: Skill | None = None
        self.started = 0
        self.message = ""

    @property
    def engaged(self) -> bool:
        return self.skill is not None

    def toggle(self, template: SharedControlTemplate, controller: SharedController) -> None:
        """Start a correction of the active state's skill at the arm, or end the current one."""
        if self.skill is None:
            self.skill = template.active.skill
            self._begin(self.skill, controller)
        else:
            controller.set_cylinder(self.skill.end_correction())
            self.skill = None
            self.message = "correction done: the adapted skill runs"

    @abc.abstractmethod
    def _begin(self, skill: Skill, controller: SharedController) -> None:
        """Start correcting ``skill`` (the active state's) where the arm is."""

    @abc.abstractmethod
    def step(self, controller: SharedController, command: object, t: float) -> np.ndarray | None:
        """One tick while engaged: returns the command to send instead of the user's (None: the user's)."""

    def interrupt(self, template: SharedControlTemplate, controller: SharedController) -> None:
        """The template changed state: the correction ends, its deformation stays applied, and the new
        state's tube is enforced."""
        if self.skill is not None:
            self.skill.end_correction()
            self.skill = None
            controller.set_cylinder(template.active.skill.cylinder)


class DrivingCorrection(Correction):
    """C3: the command moves the arm; its part across the path bends the path at the arm
    (:func:`steer_correction` every :data:`CORRECTION_PERIOD` s). While correcting, a state's "path" mapping
    drives in the world frame: the person drives where the path should go, so no push is turned onto the
    path being corrected."""

    def __init__(self) -> None:
        super().__init__()
        self._path_mapping: LinearVelocityMapping | None = None  # a path mapping driving in the world frame

    def _begin(self, skill: Skill, controller: SharedController) -> None:
        self.phase = _arm_phase(controller)
        skill.begin_correction(self.phase)
        self.last = -math.inf
        self.started += 1
        mapping = controller.mapping
        if isinstance(mapping, LinearVelocityMapping) and mapping.frame == "path":
            mapping.frame = "world"
            self._path_mapping = mapping

    def _restore_mapping(self) -> None:
        if self._path_mapping is not None:
            self._path_mapping.frame = "path"
            self._path_mapping = None

    def toggle(self, template: SharedControlTemplate, controller: SharedController) -> None:
        if self.skill is not None:
            self._restore_mapping()
        super().toggle(template, controller)

    def interrupt(self, template: SharedControlTemplate, controller: SharedController) -> None:
        self._restore_mapping()
        super().interrupt(template, controller)

    def step(self, controller: SharedController, command: object, t: float) -> np.ndarray | None:
        assert self.skill is not None
        if t - self.last >= CORRECTION_PERIOD - 1e-12:
            step = 0.0 if not math.isfinite(self.last) else t - self.last
            self.phase = steer_correction(self.skill, controller, command, step, self.phase)
            self.last = t
        return None


class PlacedCorrection(Correction):
    """The live session's correction: "correct" places a preview point (at the arm's phase; ``preview`` in
    [-1, 1] moves it along the skill), "correct" again starts deforming the skill there with the move keys
    (the arm holds), "correct" a third time ends it. ``width``: m of path the deformation spans.

    Attributes:
        mode: "off", "placing" or "correcting"; preview_phase: the preview point's phase (NaN when off);
        preview: the preview key's axis this tick; width: m; original_directrix: (n, 3) m, the tube's
        centres before the correction (None when off).
    """

    def __init__(self, period: float) -> None:
        super().__init__()
        self.period = period
        self.mode = "off"
        self.preview_phase = math.nan
        self.preview = 0.0
        self.width = float(DEFAULT_CORRECTION_WIDTH)
        self.original_directrix: np.ndarray | None = None
        self._last_update = -math.inf

    @property
    def engaged(self) -> bool:
        return self.mode != "off"

    def widen(self, wider: bool) -> None:
        """Step the width of the next correction up (``wider``) or down."""
        factor = WIDTH_FACTOR if wider else 1.0 / WIDTH_FACTOR
        self.width = min(max(self.width * factor, WIDTH_RANGE[0]), WIDTH_RANGE[1])
        later = " (applies to the next correction)" if self.mode == "correcting" else ""
        self.message = f"correction width {self.width:.2f} m{later}"

    def toggle(self, template: SharedControlTemplate, controller: SharedController) -> None:
        if self.mode == "off":
            self.mode = "placing"
            self.preview_phase = _arm_phase(controller)
            self.message = "placing: hold , . to move the preview point, c to start correcting"
            return
        if self.mode == "placing":
            self._begin(template.active.skill, controller)
            return
        super().toggle(template, controller)
        self._off()

    def _begin(self, skill: Skill, controller: SharedController) -> None:
        try:
            skill.begin_correction(self.preview_phase, width=self.width)
        except SctqpError as error:
            self._off()
            self.message = f"correction refused: {error}"
            return
        self.skill = skill
        self.original_directrix = skill.cylinder.centers.copy()
        self.mode = "correcting"
        self._last_update = -math.inf
        self.started += 1
        self.message = "correcting: move keys deform the skill, c to finish"

    def interrupt(self, template: SharedControlTemplate, controller: SharedController) -> None:
        super().interrupt(template, controller)
        self._off()

    def _off(self) -> None:
        self.mode = "off"
        self.skill = None
        self.preview_phase = math.nan
        self.original_directrix = None

    def step(self, controller: SharedController, command: object, t: float) -> np.ndarray | None:
        if self.mode == "placing":
            self.preview_phase = min(
                max(self.preview_phase + self.preview * PREVIEW_RATE * self.period, 0.0), 1.0
            )
        elif t - self._last_update >= 1.0 / CORRECTION_UPDATE_RATE - 1e-12:
            self._deform(controller, command, t)
        return np.zeros(3)

    def _deform(self, controller: SharedController, command: object, t: float) -> None:
        skill = self.skill
        assert skill is not None
        step = 0.0 if not math.isfinite(self._last_update) else t - self._last_update
        self._last_update = t
        axes = np.clip(np.asarray(command, dtype=np.float64), -1.0, 1.0)
        try:
            cylinder = skill.correct(axes, step)
            velocity = skill.section_velocity(_arm_phase(controller), step) if step > 0 else None
            controller.set_cylinder(cylinder, section_velocity=velocity)
        except Exception as error:  # a refused step keeps the current tube, still (as CorrectionSupervisor)
            controller.set_cylinder(skill.cylinder)
            self.message = f"correction step refused: {type(error).__name__}"
