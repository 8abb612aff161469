"""A live teleoperation session: the study's trial pipeline driven by a person, paced to the wall clock.

:class:`TeleopSession` is the live front end of :class:`~sctqp.trials.trial.Trial` (the study's is
:func:`sctqp.study.trial.run_trial`): it runs one control tick at a time from the person's
:class:`~sctqp.teleop.keyboard.Intent` (no I/O, no clock: testable).
:func:`run_teleop` wires it to the terminal, a gamepad, a key script or no device
(:mod:`sctqp.teleop.inputs`), a :class:`~sctqp.teleop.pacing.Pacer` at the rate this machine keeps
(:mod:`sctqp.teleop.rate`: checked before the person gets the arm, lowered in one line when the asked one is
not kept), the status line and the live meshcat view (its server a child that ends with this process);
SIGTERM and SIGHUP end it through its finally blocks.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import numpy as np

from sctqp.errors import SctqpError, SimulationError
from sctqp.skills import Skill
from sctqp.teleop.gamepad import GAMEPAD_HELP, GamepadUnavailableError
from sctqp.teleop.guidance import Situation, guidance, situation, state_events
from sctqp.teleop.inputs import INPUT_DEVICES, SCRIPT_PREFIX, Inputs, argument_problem, devices
from sctqp.teleop.keyboard import KEY_HELP, Intent, RawTerminal
from sctqp.teleop.local_meshcat_server import LOCALHOST, is_loopback
from sctqp.teleop.pacing import Pacer
from sctqp.teleop.rate import LEAD, settle_rate
from sctqp.teleop.sources import BUNDLED, check_source, is_template, load_source, load_template_source
from sctqp.teleop.status_line import Snapshot, StatusScreen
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
    "run_teleop",
]

STATUS_PERIOD = 0.1  # s of wall time between status lines
INPUT_PERIOD = 0.005  # s between input polls
VIEW_SWITCH_INTERVAL = 0.0002  # s, the interpreter's thread switch interval while the view runs
VIEW_PERIOD = 1.0 / 30.0  # s between snapshots handed to the live view (it draws >= 20 Hz)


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
        condition: "C1" (default: the person's gripper key closes the gripper; closing it in descend lifts),
            "C0", "C2" or "C3" (C3: the driving correction instead of the placed one).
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
        condition: str = "C1",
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
        return situation(self.trial, self.gripper_state, self._events)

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


class _Terminated(BaseException):
    """SIGTERM or SIGHUP arrived: leave the loop through the finally blocks (the terminal is restored).

    A BaseException like KeyboardInterrupt, so that no `except Exception` on the way (the tick never
    raises: it catches everything) swallows it."""


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise _Terminated(signal.Signals(signum).name)


def _fail(message: str) -> int:
    print(f"sctqp teleop: {message}", file=sys.stderr)
    return 2


def _open_view(session: TeleopSession, host: str) -> object | None:
    """The live meshcat view of ``session``, or None (said in one line: no view is no reason not to drive)."""
    from sctqp.teleop.live_view import LiveView

    try:
        live = LiveView(session, host=host)
    except Exception as error:
        print(f"live view unavailable ({type(error).__name__}: {error}); the terminal shows everything")
        return None
    where = (
        "served on this machine only"
        if is_loopback(host)
        else f"served on {host}: anyone who can reach this machine on the network can see it"
    )
    print(f"live view: {live.url} ({where}; state, level and status shown there)")
    return live


def _drive(
    session: TeleopSession, inputs: Inputs, live: object | None, duration: float | None, keys: bool
) -> int:
    """The terminal in raw mode (``keys``) around the paced loop; restores it and closes the view however it
    ends."""
    if keys:
        print(KEY_HELP if inputs.gamepad is None else GAMEPAD_HELP + "\n" + KEY_HELP)
    print("status: t | state | grip | cmd | phase level status | rtf, missed deadlines | correction | hand")
    terminal = RawTerminal() if keys else None
    try:
        if terminal is not None:
            terminal.__enter__()
            inputs.terminal = terminal
        started = time.monotonic()
        switch_interval = sys.getswitchinterval()
        if live is not None:  # the view's thread must not hold the GIL for a whole 5 ms default slice
            sys.setswitchinterval(VIEW_SWITCH_INTERVAL)
        try:
            code = _loop(session, inputs, live, duration)
        finally:
            sys.setswitchinterval(switch_interval)
        if live is not None:
            seconds = time.monotonic() - started
            frames = live.frames_sent  # type: ignore[attr-defined]
            rate = frames / seconds if seconds > 0 else 0.0
            problem = f"; stopped: {live.error}" if live.error else ""  # type: ignore[attr-defined]
            print(f"live view: {frames} frames ({rate:.1f} per s){problem}", end="\r\n")
        return code
    finally:
        if terminal is not None:
            terminal.restore()
        if live is not None:
            live.close()  # type: ignore[attr-defined]


def run_teleop(
    source: Path,
    *,
    input_device: str = "keyboard",
    control_rate: float = 1000.0,
    view: bool = True,
    duration: float | None = None,
    condition: str = "C1",
    host: str = LOCALHOST,
) -> int:
    """Drive the simulated arm live; returns the exit code (0 done, 1 simulation failure, 2 bad input or no
    device or terminal, 130 interrupted: Ctrl-C, SIGTERM or SIGHUP).

    Args:
        source: a skill file (.npz), a template file (.toml, run instead of the task's template) or
            :data:`BUNDLED` (the skill learned from the bundled demonstrations).
        input_device: "keyboard" (this terminal, raw mode: it must be the foreground of a terminal),
            "gamepad" (evdev; the terminal's keys still work when it is one), "none" (the arm holds) or
            "script:FILE" (timed keys, :mod:`sctqp.teleop.script`); none and scripts never touch the
            terminal. control_rate: Hz, a divisor of 1000. view: serve the live meshcat view.
            duration: s of wall time after which the session ends (None: until quit).
        condition: the trial's condition (:class:`TeleopSession`). host: the address the live view's page
            listens on (default 127.0.0.1: this machine only).
    """
    problem = argument_problem(input_device, control_rate, duration, host)
    if problem is not None:
        return _fail(problem)
    try:
        check_source(Path(source))
        gamepad, script, keys = devices(input_device)
    except (SctqpError, GamepadUnavailableError) as error:
        return _fail(str(error))
    inputs = Inputs(None, gamepad, script)
    previous_handlers = {}
    if threading.current_thread() is threading.main_thread():  # only the main thread may set handlers
        previous_handlers = {
            signum: signal.signal(signum, _raise_terminated) for signum in (signal.SIGTERM, signal.SIGHUP)
        }
        if not keys:  # in a terminal's background, writing the status line must not stop the process
            previous_handlers[signal.SIGTTOU] = signal.signal(signal.SIGTTOU, signal.SIG_IGN)
    try:
        print("sctqp teleop: learning the skills and loading the Panda (the first run compiles for ~5 s)...")
        try:
            session = _make_session(Path(source), control_rate, condition)
        except SctqpError as error:
            return _fail(str(error))
        live = _open_view(session, host) if view else None
        try:
            session = settle_rate(
                session,
                live,
                lambda rate: _make_session(Path(source), rate, condition),
                view_period=VIEW_PERIOD,
                switch_interval=VIEW_SWITCH_INTERVAL,
            )
        except SctqpError as error:
            if live is not None:
                live.close()  # type: ignore[attr-defined]
            return _fail(str(error))
        return _drive(session, inputs, live, duration, keys)
    except (KeyboardInterrupt, _Terminated) as reason:
        print(end="\r\n", flush=True)  # off the status line
        print(f"sctqp teleop: interrupted ({reason or 'Ctrl-C'})", file=sys.stderr)
        return 130
    finally:
        for signum, handler in previous_handlers.items():
            signal.signal(signum, handler)
        if gamepad is not None:
            gamepad.close()


def _make_session(source: Path, control_rate: float, condition: str) -> TeleopSession:
    if is_template(source):
        return TeleopSession(
            control_rate=control_rate, condition=condition, template=load_template_source(source)
        )
    from sctqp.tasks import get_task

    skill = get_task("T1").anchored(load_source(source), str(source))  # the session's task; names the file
    return TeleopSession(skill, control_rate=control_rate, condition=condition)


def _loop(session: TeleopSession, inputs: Inputs, live: object | None, duration: float | None) -> int:
    """The paced loop; returns the exit code. The terminal may be in raw mode: lines end with \\r\\n."""
    pacer = Pacer(1.0 / session.period, lead=LEAD)
    intent = Intent(axes=np.zeros(3))
    poll_every = max(1, round(INPUT_PERIOD / session.period))
    next_status = next_view = 0.0
    out = sys.stdout
    screen = StatusScreen(out)
    start = time.monotonic()
    pacer.start()
    try:
        while not session.quit:
            now = time.monotonic() - start
            if duration is not None and now >= duration:
                break
            if session.ticks % poll_every == 0:
                intent = inputs.read(now, session.time)
            else:
                intent = Intent(intent.axes, intent.preview)
            session.tick(intent)
            if now >= next_status:
                next_status = now + STATUS_PERIOD
                screen.draw(session.snapshot(pacer))
            if live is not None and now >= next_view:
                next_view = now + VIEW_PERIOD
                live.update(session.snapshot(pacer))  # type: ignore[attr-defined]
            pacer.wait()
    except SimulationError as error:
        out.write(f"\r\nsctqp teleop: the simulation failed: {error}\r\n")
        return 1
    screen.draw(session.snapshot(pacer), final=True)
    share = 100.0 * pacer.missed / pacer.ticks if pacer.ticks else 0.0
    out.write(
        f"teleop: {pacer.elapsed:.1f} s, {pacer.ticks} ticks at {pacer.rate:g} Hz, "
        f"missed {pacer.missed} deadlines ({share:.1f} %), "
        f"worst {1e3 * pacer.worst_lateness:.1f} ms late, schedule dropped {pacer.dropped_time:.2f} s, "
        f"real-time factor {pacer.real_time_factor():.2f}\r\n"
    )
    out.write(f"outcome: {session.outcome()}\r\n")
    out.flush()
    return 0
