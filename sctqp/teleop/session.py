"""A live teleoperation session: the study's trial pipeline driven by a person.

:class:`TeleopSession` is the live front end of :class:`~sctqp.trials.trial.Trial` (the study's is
:func:`sctqp.study.trial.run_trial`): it runs one control tick at a time from the person's
:class:`~sctqp.teleop.keyboard.Intent` (no I/O, no clock: testable). :func:`sctqp.teleop.run.run_teleop`
paces it to the wall clock with a device and the screens.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from sctqp import moved_attributes
from sctqp.errors import SimulationError
from sctqp.skills import Skill
from sctqp.teleop.guidance import BLOCKED_AFTER, Situation, guidance, situation, state_events
from sctqp.teleop.inputs import INPUT_DEVICES, SCRIPT_PREFIX
from sctqp.teleop.keyboard import Intent
from sctqp.teleop.pacing import Pacer
from sctqp.teleop.sources import BUNDLED, check_source, load_source, load_template_source
from sctqp.teleop.status_line import Snapshot
from sctqp.trials.corrections import PlacedCorrection
from sctqp.trials.settings import TrialSettings
from sctqp.trials.trial import Trial
from sctqp.trials.view import UserOutput

if TYPE_CHECKING:
    from sctqp.templates import SharedControlTemplate
    from sctqp.templates.files import LoadedTemplate

__all__ = [
    "BUNDLED",
    "INPUT_DEVICES",
    "SCRIPT_PREFIX",
    "TeleopSession",
    "check_source",
    "load_source",
    "load_template_source",
]


#: Actions that are the trial's buttons (the pipeline handles them as a simulated user's presses).
_BUTTONS = {"gripper": "gripper", "correct": "correct", "previous_state": "back"}
#: s, the longest live session (the trial's time limit).
SESSION_LIMIT = 24 * 3600.0


def _file_template(
    loaded: LoadedTemplate, task: str, condition: str, approach: Skill | None
) -> tuple[dict[str, Skill], Callable[..., SharedControlTemplate]]:
    """The trial settings' ``skills`` (the task's start skill: the template's initial state's) and
    ``template`` (a fresh template of the file on its own skills at each call) for a template file; a skill
    in an object's frame is anchored where the object stands in the task's scene (:meth:`Task.anchored`)."""
    from sctqp.errors import InvalidParameterError
    from sctqp.tasks import get_task
    from sctqp.templates.files import build_template

    if condition == "C0":
        raise InvalidParameterError(f"{loaded.path}: condition C0 runs no template; give C1, C2 or C3")
    if approach is not None:
        raise InvalidParameterError("give an approach skill or a template, not both")
    spec = loaded.spec
    declared = get_task(task)
    files: dict[str, Skill] = {}
    for state in spec.states:
        if state.skill not in files:
            where = f"{loaded.path}: state {state.name!r} ({state.skill})"
            files[state.skill] = declared.anchored(loaded.skills[state.name], where)
    start = files[next(s.skill for s in spec.states if s.name == spec.initial)]
    return {declared.start_skill: start}, lambda skills, options: build_template(spec, files)


#: A push: an axis beyond the mappings' deadzone; the hand is at the tube's wall from this level on.
PUSH_THRESHOLD = 0.05
WALL_LEVEL = 0.95


class TeleopSession:
    """The live front end of the trial pipeline: task ``task`` in condition ``condition`` on the MuJoCo Panda,
    one control tick per :meth:`tick` from the person's :class:`~sctqp.teleop.keyboard.Intent`.

    The trial (:class:`~sctqp.trials.trial.Trial`) is the study's: the same task, template, skills, guards
    and outcome test; the person's keys are its buttons ("gripper", "back", "correct": the placed correction
    mode, :class:`~sctqp.trials.corrections.PlacedCorrection`), plus the live session's own actions (next
    state, reset, correction width, quit).

    Args:
        approach: an approach skill replacing the task's (e.g. from a skill file), or None; one in an
            object's frame ("bottle") is anchored where the object stands in the task's scene.
        control_rate: Hz, a divisor of the 1 kHz physics rate. task: a declared task (default "T1").
        condition: "C2" (default: the full template, which grasps by itself), "C1" (the person's gripper key
            closes the gripper; closing it in descend lifts), "C0" (no assistance) or "C3" (C2 with the
            driving correction instead of the placed one).
        template: a template file read by :func:`~sctqp.templates.files.load_template`, run instead of the
            task's template (its skills as saved; the arm starts at its initial state's skill), or None.

    Raises:
        InvalidParameterError: a control rate that does not divide the physics rate, an unknown task or
            condition, a template with C0 (which runs none) or with an approach skill, a skill in a frame the
            task's scene does not have.
    """

    def __init__(
        self,
        approach: Skill | None = None,
        *,
        control_rate: float = 1000.0,
        task: str = "T1",
        condition: str = "C2",
        template: LoadedTemplate | None = None,
    ) -> None:
        skills = None
        if approach is not None:
            from sctqp.tasks import get_task

            where = f"the approach skill {getattr(approach, 'name', '')!r:.60}"
            skills = {"approach": get_task(task).anchored(approach, where)}
        make_template = None
        if template is not None:
            skills, make_template = _file_template(template, task, condition, approach)
        settings = TrialSettings(
            task=task,
            condition=condition,
            control_rate=control_rate,
            max_time=SESSION_LIMIT,
            stop_on_success=False,
            skills=skills,
            template=make_template,
        )
        self._events = {} if template is None else state_events(template.spec)
        self.correction_mode = PlacedCorrection(settings.dt)
        correction = None if condition == "C3" else self.correction_mode
        self.trial = Trial(settings, correction=correction)
        self.arm = self.trial.arm
        self.controller = self.trial.controller
        self.template = self.trial.template
        self.gripper = self.trial.gripper
        self.period = settings.dt
        self.requested_rate = float(control_rate)  # Hz asked for (the rate check may run a lower one)
        self.q_start = self.trial.world.q_start
        self.command = np.zeros(3)
        self.status = "-"
        self.level = math.nan
        #: s the person has pushed with the hand at the tube's wall (level >= WALL_LEVEL), 0 when not.
        self.against_wall_s = 0.0
        self.phase = 0.0
        self.message = ""
        self.quit = False
        self.cylinder_version = 0  # bumped whenever the enforced tube changes (the view redraws it)
        self._buttons: set[str] = set()
        self._announced_success = False
        self._warnings = self.arm.data.warning.number

    @property
    def time(self) -> float:
        """s of session time."""
        return self.trial.time

    @property
    def ticks(self) -> int:
        return self.trial.ticks

    @property
    def correction(self) -> str:
        """The placed correction's mode: "off", "placing" or "correcting"."""
        return self.correction_mode.mode

    @property
    def preview_phase(self) -> float:
        return self.correction_mode.preview_phase

    @property
    def width(self) -> float:
        return self.correction_mode.width

    @property
    def original_directrix(self) -> np.ndarray | None:
        return self.correction_mode.original_directrix

    # -------------------------------------------------------------- actions
    def act(self, action: str) -> None:
        """Apply one action (names from :data:`sctqp.teleop.keyboard.ACTION_KEYS` / the gamepad's)."""
        correcting = self.correction_mode.engaged
        if action == "quit":
            self.quit = True
        elif action in ("previous_state", "next_state", "reset") and correcting:
            self.message = "end the correction first (c)"
        elif action in _BUTTONS:
            self._buttons.add(_BUTTONS[action])
        elif action in ("narrower", "wider"):
            self.correction_mode.widen(action == "wider")
            self.message = self.correction_mode.message
        elif action == "next_state":
            self._next_state()
        elif action == "reset":
            self.trial.restart()
            self.message = "reset: back to the start"
        elif action == "stop":
            self.message = "stop"

    def _next_state(self) -> None:
        template = self.template
        if template is None or not template.active.transitions:
            self.message = "there is no next state"
            return
        target = template.active.transitions[0].target
        template.go_to(self.time, target, "the user asked for the next state")
        self.trial.metrics.record_state(target, self.time)
        self.message = f"next: {target}"

    # -------------------------------------------------------------- one tick
    def tick(self, intent: Intent) -> None:
        """One control tick with the person's ``intent``: actions, then the trial's tick.

        Raises:
            SimulationError: MuJoCo raised a warning (NaN state, buffer overflow...).
        """
        for action in intent.actions:
            self.act(action)
        axes = np.clip(np.asarray(intent.axes, dtype=np.float64), -1.0, 1.0)
        self.command = axes
        self.correction_mode.preview = float(intent.preview)
        output = UserOutput(axes, frozenset(self._buttons))
        self._buttons.clear()
        before = self._observed()
        self.trial.tick(lambda view: output)
        self._report(before)
        if self._warnings.any():
            self.arm.check_warnings()
            raise SimulationError("MuJoCo warning counters are nonzero")
        result = self.trial.last_step
        if result is not None:
            self.status = result.status.name
            diag = result.diagnostics
            if math.isfinite(diag.phase):
                self.phase = float(diag.phase)
            self.level = float(diag.level)
        pushing = float(np.abs(axes).max()) > PUSH_THRESHOLD
        against = pushing and math.isfinite(self.level) and self.level >= WALL_LEVEL
        self.against_wall_s = self.against_wall_s + self.period if against else 0.0

    def _observed(self) -> tuple[object, ...]:
        template = self.template
        history = 0 if template is None else len(template.history)
        return (id(self.controller.cylinder), history, self.gripper.target, self.correction_mode.message)

    def _report(self, before: tuple[object, ...]) -> None:
        """The session's message after a tick: a state change, the gripper, the correction, the outcome."""
        cylinder, history, gripper, correction = before
        if id(self.controller.cylinder) != cylinder or self.correction_mode.engaged:
            self.cylinder_version += 1
        if self.gripper.target != gripper:
            self.message = "gripper closing" if self.gripper.target < gripper else "gripper opening"
        if self.correction_mode.message != correction:
            self.message = self.correction_mode.message
        template = self.template
        if template is not None and len(template.history) > history:
            change = template.history[-1]
            self.message = f"{change.source} -> {change.target}: {change.reason}"
        if self.trial.success and not self._announced_success:
            self._announced_success = True
            self.message = f"done: the task succeeded in {self.trial.time_s:.1f} s"

    def situation(self) -> Situation:
        """What :func:`~sctqp.teleop.guidance.guidance` reads now."""
        return situation(
            self.trial, self.gripper_state, self._events, blocked=self.against_wall_s >= BLOCKED_AFTER
        )

    @property
    def gripper_state(self) -> str:
        """ "open" or "closed": where the gripper is commanded."""
        midpoint = 0.5 * (self.gripper.open_opening + self.gripper.closed_opening)
        return "open" if self.gripper.target > midpoint else "closed"

    def outcome(self) -> str:
        """One line on the trial's outcome (success, time, state changes)."""
        result = self.trial.result()
        verdict = f"succeeded in {result.time_s:.1f} s" if result.success else "not completed"
        return (
            f"{result.task} ({result.condition}): {verdict}; {len(result.states) - 1} state changes, "
            f"{result.fallbacks} hand-overs to manual"
        )

    def snapshot(self, pacer: Pacer | None = None) -> Snapshot:
        """What the status line and the view show now."""
        return Snapshot(
            time=self.time,
            state="-" if self.template is None else self.template.active.name,
            phase=self.phase,
            level=self.level,
            status=self.status,
            position=self.arm.ee_position(),
            command=self.command.copy(),
            gripper=self.gripper_state,
            correction=self.correction,
            width=self.width,
            preview_phase=self.preview_phase,
            real_time_factor=pacer.real_time_factor() if pacer is not None else math.nan,
            missed=pacer.missed if pacer is not None else 0,
            ticks=pacer.ticks if pacer is not None else self.ticks,
            message=self.message,
            guidance=guidance(self.situation()),
            rate=1.0 / self.period,
            requested_rate=self.requested_rate,
        )


__getattr__ = moved_attributes(__name__, "sctqp.teleop.run", ("run_teleop",))
