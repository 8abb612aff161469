"""A live teleoperation session: the pick template on the MuJoCo Panda, driven by a person, paced to the wall.

:class:`TeleopSession` holds the arm, the controller, the template and the correction mode and runs one
control tick at a time from the person's :class:`~sctqp.teleop.keyboard.Intent` (no I/O, no clock: testable).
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
from sctqp.skills import DEFAULT_CORRECTION_WIDTH, Skill
from sctqp.teleop.gamepad import GAMEPAD_HELP, GamepadInput, GamepadUnavailableError, open_gamepad
from sctqp.teleop.keyboard import KEY_HELP, Intent, KeyboardInput, RawTerminal, parse_keys
from sctqp.teleop.pacing import Pacer
from sctqp.teleop.status_line import Snapshot, format_status

__all__ = ["BUNDLED", "INPUT_DEVICES", "TeleopSession", "check_source", "load_source", "run_teleop"]

#: The special source meaning "the skill learned from the bundled example demonstrations (seed 0)".
BUNDLED = Path("bundled")
INPUT_DEVICES = ("keyboard", "gamepad")
#: The correction's deformation is updated at this rate (Hz): one update takes most of a 1 ms tick.
CORRECTION_UPDATE_RATE = 50.0
#: Phase per second the preview point moves while its key is held.
PREVIEW_RATE = 0.2
#: Correction widths (m of path) the [ and ] keys step through by this factor, within these bounds.
WIDTH_FACTOR = 1.25
WIDTH_RANGE = (0.02, 2.0)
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


class TeleopSession:
    """The pick template (approach from ``approach``, then descend, lift, hold at the bundled bottle) on the
    MuJoCo Panda, one control tick at a time; the person operates the gripper (closing it in descend lifts).

    Args:
        approach: the approach skill (world frame, ending above the bottle like the bundled one).
        control_rate: Hz, a divisor of the 1 kHz physics rate.

    Raises:
        InvalidParameterError: a control rate that does not divide the physics rate.
    """

    def __init__(self, approach: Skill, *, control_rate: float = 1000.0) -> None:
        from sctqp.sim.scenarios import build_panda_setup
        from sctqp.tasks.pick import build_pick_template

        rng = np.random.default_rng(0)
        setup = build_panda_setup(rng=rng, skill=approach, control_rate=control_rate)
        template, _ = build_pick_template(approach, rng=rng, user_gripper=True)
        self.setup = setup
        self.arm = setup.arm
        self.controller = setup.controller
        self.template = template
        self.period = setup.loop.control_period
        self.substeps = setup.loop.substeps
        self.q_start = setup.q_start
        gripper = self.arm.gripper
        assert gripper is not None  # the bundled scene has one
        self.gripper = gripper
        template.attach(self.controller)
        self.arm.reset(self.q_start)
        self.gripper.open()
        self.time = 0.0
        self.ticks = 0
        self.command = np.zeros(3)
        self.status = "-"
        self.level = math.nan
        self.phase = 0.0
        self.width = float(DEFAULT_CORRECTION_WIDTH)
        self.correction = "off"
        self.preview_phase = math.nan
        self.corrected_skill: Skill | None = None
        self.original_directrix: np.ndarray | None = None
        self.message = ""
        self.quit = False
        self.cylinder_version = 0  # bumped whenever the enforced tube changes (the view redraws it)
        self._last_correction_update = -math.inf
        self._warnings = self.arm.data.warning.number

    # -------------------------------------------------------------- actions
    def act(self, action: str) -> None:
        """Apply one action (names from :data:`sctqp.teleop.keyboard.ACTION_KEYS` / the gamepad's)."""
        t = self.time
        if action == "quit":
            self.quit = True
        elif action == "gripper":
            midpoint = 0.5 * (self.gripper.open_opening + self.gripper.closed_opening)
            if self.gripper.target > midpoint:
                self.gripper.close()
                self.template.raise_event("gripper_closed")
                self.message = "gripper closing"
            else:
                self.gripper.open()
                self.template.raise_event("gripper_opened")
                self.message = "gripper opening"
        elif action == "correct":
            self._cycle_correction()
        elif action in ("narrower", "wider"):
            factor = WIDTH_FACTOR if action == "wider" else 1.0 / WIDTH_FACTOR
            self.width = min(max(self.width * factor, WIDTH_RANGE[0]), WIDTH_RANGE[1])
            self.message = f"correction width {self.width:.2f} m" + (
                " (applies to the next correction)" if self.correction == "correcting" else ""
            )
        elif action in ("previous_state", "next_state", "reset") and self.correction != "off":
            self.message = "end the correction first (c)"
        elif action == "previous_state":
            change = self.template.step_back(t)
            self.message = (
                f"back to {change.target}" if change else f"{self.template.active.name} has no way back"
            )
            self._tube_changed()
        elif action == "next_state":
            self._next_state()
        elif action == "reset":
            self.arm.reset(self.q_start)
            self.gripper.open()
            self.template.reset(t)
            self._tube_changed()
            self.message = "reset: back to the start"
        elif action == "stop":
            self.message = "stop"

    def _next_state(self) -> None:
        transitions = self.template.active.transitions
        if not transitions:
            self.message = f"{self.template.active.name} is the last state"
            return
        target = transitions[0].target
        # the template has no public "go to"; _enter is its own transition step (logged in its history)
        self.template._enter(self.time, target, "the user asked for the next state")
        self._apply_gripper_action()
        self._tube_changed()
        self.message = f"next: {target}"

    def _tube_changed(self) -> None:
        self.cylinder_version += 1

    def _cycle_correction(self) -> None:
        skill = self.template.active.skill
        if self.correction == "off":
            self.correction = "placing"
            self.preview_phase = min(max(self.phase, 0.0), 1.0)
            self.message = "placing: hold , . to move the preview point, c to start correcting"
        elif self.correction == "placing":
            try:
                skill.begin_correction(self.preview_phase, width=self.width)
            except SctqpError as error:
                self.correction = "off"
                self.message = f"correction refused: {error}"
                return
            self.corrected_skill = skill
            self.original_directrix = skill.cylinder.centers.copy()
            self.correction = "correcting"
            self._last_correction_update = -math.inf
            self.message = "correcting: move keys deform the skill, c to finish"
        else:
            assert self.corrected_skill is not None
            self.controller.set_cylinder(self.corrected_skill.end_correction())
            self.corrected_skill = None
            self.original_directrix = None
            self.correction = "off"
            self.preview_phase = math.nan
            self._tube_changed()
            self.message = "correction done: the adapted skill runs"

    def _apply_gripper_action(self) -> None:
        action = self.template.take_gripper_action()
        if action == "open":
            self.gripper.open()
        elif action == "close":
            self.gripper.close()

    # -------------------------------------------------------------- one tick
    def tick(self, intent: Intent) -> None:
        """One control tick with the person's ``intent``: actions, template, correction, controller, physics.

        Raises:
            SimulationError: MuJoCo raised a warning (NaN state, buffer overflow...).
        """
        for action in intent.actions:
            self.act(action)
        t = self.time
        axes = np.clip(np.asarray(intent.axes, dtype=np.float64), -1.0, 1.0)
        self.command = axes
        sent = axes
        if self.correction == "placing":
            self.preview_phase = min(
                max(self.preview_phase + intent.preview * PREVIEW_RATE * self.period, 0.0), 1.0
            )
            sent = np.zeros(3)
        elif self.correction == "correcting":
            sent = np.zeros(3)
            self._correct(axes, t)
        else:
            query = self.controller.last_query
            margin = 1.0 if query is None else float(query.margin)
            change = self.template.update(t, self.phase, margin, self.arm.ee_position())
            if change is not None:
                self.message = f"{change.source} -> {change.target}: {change.reason}"
                self._tube_changed()
            self._apply_gripper_action()
            if self.template.holding:
                sent = np.zeros(3)
        result = self.controller.step(self.arm.q(), sent, t, t)
        self.arm.apply_joint_velocity(result.velocity, self.period)
        self.arm.step(self.substeps)
        if self._warnings.any():
            self.arm.check_warnings()
            raise SimulationError("MuJoCo warning counters are nonzero")
        self.status = result.status.name
        diag = result.diagnostics
        if math.isfinite(diag.phase):
            self.phase = float(diag.phase)
        self.level = float(diag.level)
        self.ticks += 1
        self.time = self.ticks * self.period

    def _correct(self, axes: np.ndarray, t: float) -> None:
        skill = self.corrected_skill
        assert skill is not None
        period = 1.0 / CORRECTION_UPDATE_RATE
        if t - self._last_correction_update < period - 1e-12:
            return
        step = 0.0 if not math.isfinite(self._last_correction_update) else t - self._last_correction_update
        self._last_correction_update = t
        try:
            cylinder = skill.correct(axes, step)
            velocity = skill.section_velocity(min(max(self.phase, 0.0), 1.0), step) if step > 0 else None
            self.controller.set_cylinder(cylinder, section_velocity=velocity)
        except Exception as error:  # a refused step keeps the current tube, still (as CorrectionSupervisor)
            self.controller.set_cylinder(skill.cylinder)
            self.message = f"correction step refused: {type(error).__name__}"
        self._tube_changed()

    def snapshot(self, pacer: Pacer | None = None) -> Snapshot:
        """What the status line and the view show now."""
        opening = self.gripper.target
        midpoint = 0.5 * (self.gripper.open_opening + self.gripper.closed_opening)
        return Snapshot(
            time=self.time,
            state=self.template.active.name,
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


def run_teleop(
    source: Path,
    *,
    input_device: str = "keyboard",
    control_rate: float = 1000.0,
    view: bool = True,
    duration: float | None = None,
) -> int:
    """Drive the simulated arm live; returns the exit code (0 done, 1 simulation failure, 2 bad input or no
    device, 130 interrupted before the loop).

    Args:
        source: a skill file (.npz) or :data:`BUNDLED` (the skill learned from the bundled demonstrations).
        input_device: "keyboard" (this terminal, raw mode) or "gamepad" (evdev; the terminal's keys still
            work when it is one). control_rate: Hz, a divisor of 1000. view: serve the live meshcat view
            (127.0.0.1 only). duration: s of wall time after which the session ends (None: until quit).
    """
    if input_device not in INPUT_DEVICES:
        return _fail(f"--input must be one of {', '.join(INPUT_DEVICES)}, got {input_device!r}")
    if duration is not None and (
        isinstance(duration, bool)
        or not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0)
    ):
        return _fail(f"--duration must be a number of seconds > 0, got {duration!r}")
    if isinstance(control_rate, bool) or not (
        isinstance(control_rate, (int, float)) and math.isfinite(control_rate) and 0 < control_rate <= 1000
    ):
        return _fail(f"control rate must be in (0, 1000] Hz and divide 1000 Hz, got {control_rate!r}")
    if abs(1000.0 / control_rate - round(1000.0 / control_rate)) > 1e-9:
        return _fail(
            f"control rate must divide the 1000 Hz physics rate (1000, 500, 250...), got {control_rate!r}"
        )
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
            session = TeleopSession(load_source(Path(source)), control_rate=control_rate)
        except SctqpError as error:
            return _fail(str(error))
        live = None
        if view:
            from sctqp.teleop.live_view import LiveView

            try:
                live = LiveView(session)
            except Exception as error:  # no view is no reason to refuse driving: say so, go on without
                print(
                    f"live view unavailable ({type(error).__name__}: {error}); the terminal shows everything"
                )
            else:
                print(
                    f"live view: {live.url} (served on 127.0.0.1 only; state, level and status shown there)"
                )
        print(KEY_HELP if gamepad is None else GAMEPAD_HELP + "\n" + KEY_HELP)
        print(
            "status: t | state | phase level status | rtf | missed deadlines | hand | cmd | grip | correction"
        )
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
                rate = live.frames_sent / seconds if seconds > 0 else 0.0
                problem = f"; stopped: {live.error}" if live.error else ""
                print(f"live view: {live.frames_sent} frames ({rate:.1f} per s){problem}", end="\r\n")
        finally:
            if terminal is not None:
                terminal.restore()
            if live is not None:
                live.close()
        return code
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
    out.flush()
    return 0
