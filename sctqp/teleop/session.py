"""A live teleoperation session: the study's trial pipeline driven by a person, paced to the wall clock.

:class:`TeleopSession` is the live front end of :class:`~sctqp.trials.trial.Trial` (the study's is
:func:`sctqp.study.trial.run_trial`): it runs one control tick at a time from the person's
:class:`~sctqp.teleop.keyboard.Intent` (no I/O, no clock: testable).
:func:`run_teleop` wires it to the terminal or a gamepad, a :class:`~sctqp.teleop.pacing.Pacer`, the status
line and the live meshcat view.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType

import numpy as np

from sctqp.errors import InvalidFileError, SctqpError, SimulationError
from sctqp.skills import Skill
from sctqp.teleop.gamepad import GAMEPAD_HELP, GamepadInput, GamepadUnavailableError, open_gamepad
from sctqp.teleop.keyboard import KEY_HELP, Intent, KeyboardInput, RawTerminal, parse_keys
from sctqp.teleop.pacing import Pacer
from sctqp.teleop.status_line import Snapshot, format_status
from sctqp.trials.corrections import PlacedCorrection
from sctqp.trials.settings import TrialSettings
from sctqp.trials.trial import Trial
from sctqp.trials.view import UserOutput

__all__ = ["BUNDLED", "INPUT_DEVICES", "TeleopSession", "check_source", "load_source", "run_teleop"]

#: The special source meaning "the skill learned from the bundled example demonstrations (seed 0)".
BUNDLED = Path("bundled")
INPUT_DEVICES = ("keyboard", "gamepad")
STATUS_PERIOD = 0.1  # s of wall time between status lines
INPUT_PERIOD = 0.005  # s between input polls
VIEW_SWITCH_INTERVAL = 0.0002  # s, the interpreter's thread switch interval while the view runs
VIEW_PERIOD = 1.0 / 30.0  # s between snapshots handed to the live view (it draws >= 20 Hz)


def check_source(source: Path) -> None:
    """Cheap checks of ``source`` before anything is loaded.

    Raises:
        InvalidFileError: a template (not supported yet) or a file that does not exist (the message names it).
    """
    if source == BUNDLED:
        return
    if source.suffix.lower() == ".toml":
        raise InvalidFileError(
            f"{source}: template files are not supported by teleop yet; give a skill (.npz)"
        )
    if not source.is_file():
        raise InvalidFileError(f"{source}: no such file (give a skill .npz, or 'bundled')")


def load_source(source: Path) -> Skill:
    """The approach skill of ``source``: :data:`BUNDLED`, or a skill file (``Skill.load``).

    Raises:
        SctqpError: a missing or unreadable file, an unsupported kind (the message names the file).
    """
    check_source(source)
    if source == BUNDLED:
        from sctqp.demos import load_example_demonstrations

        return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), name="approach")
    loader = getattr(Skill, "load", None)
    if loader is None:
        raise InvalidFileError(f"{source}: this version of sctqp cannot load skill files yet; use 'bundled'")
    skill = loader(source)
    if not isinstance(skill, Skill):
        raise InvalidFileError(f"{source}: not a skill file")
    return skill


#: Actions that are the trial's buttons (the pipeline handles them as a simulated user's presses).
_BUTTONS = {"gripper": "gripper", "correct": "correct", "previous_state": "back"}
#: s, the longest live session (the trial's time limit).
SESSION_LIMIT = 24 * 3600.0


class TeleopSession:
    """The live front end of the trial pipeline: task ``task`` in condition ``condition`` on the MuJoCo Panda,
    one control tick per :meth:`tick` from the person's :class:`~sctqp.teleop.keyboard.Intent`.

    The trial (:class:`~sctqp.trials.trial.Trial`) is the study's: the same task, template, skills, guards
    and outcome test; the person's keys are its buttons ("gripper", "back", "correct": the placed correction
    mode, :class:`~sctqp.trials.corrections.PlacedCorrection`), plus the live session's own actions (next
    state, reset, correction width, quit).

    Args:
        approach: a world-frame approach skill replacing the task's (e.g. from a skill file), or None.
        control_rate: Hz, a divisor of the 1 kHz physics rate. task: a declared task (default "T1").
        condition: "C1" (default: the person's gripper key closes the gripper; closing it in descend lifts),
            "C0", "C2" or "C3" (C3: the driving correction instead of the placed one).

    Raises:
        InvalidParameterError: a control rate that does not divide the physics rate, an unknown task or
            condition.
    """

    def __init__(
        self,
        approach: Skill | None = None,
        *,
        control_rate: float = 1000.0,
        task: str = "T1",
        condition: str = "C1",
    ) -> None:
        settings = TrialSettings(
            task=task,
            condition=condition,
            control_rate=control_rate,
            max_time=SESSION_LIMIT,
            stop_on_success=False,
            skills=None if approach is None else {"approach": approach},
        )
        self.correction_mode = PlacedCorrection(settings.dt)
        correction = None if condition == "C3" else self.correction_mode
        self.trial = Trial(settings, correction=correction)
        self.arm = self.trial.arm
        self.controller = self.trial.controller
        self.template = self.trial.template
        self.gripper = self.trial.gripper
        self.period = settings.dt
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
        opening = self.gripper.target
        midpoint = 0.5 * (self.gripper.open_opening + self.gripper.closed_opening)
        return Snapshot(
            time=self.time,
            state="-" if self.template is None else self.template.active.name,
            phase=self.phase,
            level=self.level,
            status=self.status,
            position=self.arm.ee_position(),
            command=self.command.copy(),
            gripper="open" if opening > midpoint else "closed",
            correction=self.correction,
            width=self.width,
            preview_phase=self.preview_phase,
            real_time_factor=pacer.real_time_factor() if pacer is not None else math.nan,
            missed=pacer.missed if pacer is not None else 0,
            ticks=pacer.ticks if pacer is not None else self.ticks,
            message=self.message,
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


def _argument_problem(input_device: str, control_rate: float, duration: float | None) -> str | None:
    """What is wrong with run_teleop's arguments, in one line (None: nothing)."""
    if input_device not in INPUT_DEVICES:
        return f"--input must be one of {', '.join(INPUT_DEVICES)}, got {input_device!r}"
    if duration is not None and (
        isinstance(duration, bool)
        or not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0)
    ):
        return f"--duration must be a number of seconds > 0, got {duration!r}"
    if isinstance(control_rate, bool) or not (
        isinstance(control_rate, (int, float)) and math.isfinite(control_rate) and 0 < control_rate <= 1000
    ):
        return f"control rate must be in (0, 1000] Hz and divide 1000 Hz, got {control_rate!r}"
    if abs(1000.0 / control_rate - round(1000.0 / control_rate)) > 1e-9:
        return f"control rate must divide the 1000 Hz physics rate (1000, 500, 250...), got {control_rate!r}"
    return None


def _open_view(session: TeleopSession) -> object | None:
    """The live meshcat view of ``session``, or None (said in one line: no view is no reason not to drive)."""
    from sctqp.teleop.live_view import LiveView

    try:
        live = LiveView(session)
    except Exception as error:
        print(f"live view unavailable ({type(error).__name__}: {error}); the terminal shows everything")
        return None
    print(f"live view: {live.url} (served on 127.0.0.1 only; state, level and status shown there)")
    return live


def _drive(
    session: TeleopSession,
    gamepad: GamepadInput | None,
    live: object | None,
    duration: float | None,
    stdin_is_terminal: bool,
) -> int:
    """The terminal in raw mode around the paced loop; restores it and closes the view however it ends."""
    print(KEY_HELP if gamepad is None else GAMEPAD_HELP + "\n" + KEY_HELP)
    print("status: t | state | phase level status | rtf | missed deadlines | hand | cmd | grip | correction")
    terminal = RawTerminal() if stdin_is_terminal else None
    try:
        if terminal is not None:
            terminal.__enter__()
        started = time.monotonic()
        switch_interval = sys.getswitchinterval()
        if live is not None:  # the view's thread must not hold the GIL for a whole 5 ms default slice
            sys.setswitchinterval(VIEW_SWITCH_INTERVAL)
        try:
            code = _loop(session, terminal, gamepad, live, duration)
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
) -> int:
    """Drive the simulated arm live; returns the exit code (0 done, 1 simulation failure, 2 bad input or no
    device, 130 interrupted before the loop).

    Args:
        source: a skill file (.npz) or :data:`BUNDLED` (the skill learned from the bundled demonstrations).
        input_device: "keyboard" (this terminal, raw mode) or "gamepad" (evdev; the terminal's keys still
            work when it is one). control_rate: Hz, a divisor of 1000. view: serve the live meshcat view
            (127.0.0.1 only). duration: s of wall time after which the session ends (None: until quit).
        condition: the trial's condition (:class:`TeleopSession`).
    """
    problem = _argument_problem(input_device, control_rate, duration)
    if problem is not None:
        return _fail(problem)
    try:
        check_source(Path(source))
    except SctqpError as error:
        return _fail(str(error))
    gamepad: GamepadInput | None = None
    if input_device == "gamepad":
        try:
            gamepad = open_gamepad()
        except GamepadUnavailableError as error:
            return _fail(str(error))
    stdin_is_terminal = sys.stdin.isatty()
    if input_device == "keyboard" and not stdin_is_terminal:
        if gamepad is not None:
            gamepad.close()
        return _fail("keyboard input needs a terminal: stdin is not a TTY (run it in a terminal)")
    previous_handlers = {}
    if threading.current_thread() is threading.main_thread():  # only the main thread may set handlers
        previous_handlers = {
            signum: signal.signal(signum, _raise_terminated) for signum in (signal.SIGTERM, signal.SIGHUP)
        }
    try:
        print("sctqp teleop: learning the skills and loading the Panda (the first run compiles for ~5 s)...")
        try:
            session = TeleopSession(load_source(Path(source)), control_rate=control_rate, condition=condition)
        except SctqpError as error:
            return _fail(str(error))
        live = _open_view(session) if view else None
        return _drive(session, gamepad, live, duration, stdin_is_terminal)
    except (KeyboardInterrupt, _Terminated) as reason:
        print(f"sctqp teleop: interrupted ({reason or 'Ctrl-C'})", file=sys.stderr)
        return 130
    finally:
        for signum, handler in previous_handlers.items():
            signal.signal(signum, handler)
        if gamepad is not None:
            gamepad.close()


def _loop(
    session: TeleopSession,
    terminal: RawTerminal | None,
    gamepad: GamepadInput | None,
    live: object | None,
    duration: float | None,
) -> int:
    """The paced loop; returns the exit code. The terminal is in raw mode: lines end with \\r\\n."""
    keyboard = KeyboardInput()
    pacer = Pacer(1.0 / session.period)
    intent = Intent(axes=np.zeros(3))
    poll_every = max(1, round(INPUT_PERIOD / session.period))
    next_status = next_view = 0.0
    out = sys.stdout
    start = time.monotonic()
    pacer.start()
    try:
        while not session.quit:
            now = time.monotonic() - start
            if duration is not None and now >= duration:
                break
            if session.ticks % poll_every == 0:
                keys = parse_keys(terminal.read()) if terminal is not None else []
                intent = keyboard.intent(keys, now)
                if gamepad is not None:  # held keys win over the stick; both devices' actions count
                    pad = gamepad.poll()
                    axes = intent.axes if intent.axes.any() else pad.axes
                    preview = intent.preview if intent.preview else pad.preview
                    intent = Intent(axes, preview, intent.actions + pad.actions)
            else:
                intent = Intent(intent.axes, intent.preview)
            session.tick(intent)
            if now >= next_status:
                next_status = now + STATUS_PERIOD
                out.write("\r" + format_status(session.snapshot(pacer)) + "\x1b[K")
                out.flush()
            if live is not None and now >= next_view:
                next_view = now + VIEW_PERIOD
                live.update(session.snapshot(pacer))  # type: ignore[attr-defined]
            pacer.wait()
    except SimulationError as error:
        out.write(f"\r\nsctqp teleop: the simulation failed: {error}\r\n")
        return 1
    out.write("\r" + format_status(session.snapshot(pacer)) + "\x1b[K\r\n")
    share = 100.0 * pacer.missed / pacer.ticks if pacer.ticks else 0.0
    out.write(
        f"teleop: {pacer.elapsed:.1f} s, {pacer.ticks} ticks, "
        f"missed {pacer.missed} deadlines ({share:.1f} %), "
        f"worst {1e3 * pacer.worst_lateness:.1f} ms late, schedule dropped {pacer.dropped_time:.2f} s, "
        f"real-time factor {pacer.real_time_factor():.2f}\r\n"
    )
    out.write(f"outcome: {session.outcome()}\r\n")
    out.flush()
    return 0
