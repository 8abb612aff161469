"""``sctqp teleop``'s loop: a :class:`~sctqp.teleop.session.TeleopSession` paced to the wall clock.

:func:`run_teleop` wires the session to the terminal, a gamepad, a key script or no device
(:mod:`sctqp.teleop.inputs`), a :class:`~sctqp.teleop.pacing.Pacer` at the rate this machine keeps
(:mod:`sctqp.teleop.rate`: checked before the person gets the arm, lowered in one line when the asked one is
not kept), the status line and the live meshcat view (its server a child that ends with this process);
SIGTERM and SIGHUP end it through its finally blocks.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType

import numpy as np

from sctqp.errors import SctqpError, SimulationError
from sctqp.teleop.gamepad import GAMEPAD_HELP, GamepadUnavailableError
from sctqp.teleop.inputs import Inputs, argument_problem, devices
from sctqp.teleop.keyboard import KEY_HELP, Intent, RawTerminal
from sctqp.teleop.local_meshcat_server import LOCALHOST, is_loopback
from sctqp.teleop.pacing import Pacer
from sctqp.teleop.rate import LEAD, settle_rate
from sctqp.teleop.session import TeleopSession
from sctqp.teleop.sources import check_source, is_template, load_source, load_template_source
from sctqp.teleop.status_line import StatusScreen

__all__ = ["run_teleop"]

STATUS_PERIOD = 0.1  # s of wall time between status lines
INPUT_PERIOD = 0.005  # s between input polls
VIEW_SWITCH_INTERVAL = 0.0002  # s, the interpreter's thread switch interval while the view runs
VIEW_PERIOD = 1.0 / 30.0  # s between snapshots handed to the live view (it draws >= 20 Hz)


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
    condition: str = "C2",
    host: str = LOCALHOST,
    task: str = "T1",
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
        condition: the trial's condition (:class:`TeleopSession`; default C2, the full template). host: the
            address the live view's page listens on (default 127.0.0.1: this machine only). task: the
            study's task to drive (default "T1").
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
            session = _make_session(Path(source), control_rate, condition, task)
        except SctqpError as error:
            return _fail(str(error))
        live = _open_view(session, host) if view else None
        try:
            session = settle_rate(
                session,
                live,
                lambda rate: _make_session(Path(source), rate, condition, task),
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


def _make_session(source: Path, control_rate: float, condition: str, task: str) -> TeleopSession:
    if is_template(source):
        return TeleopSession(
            control_rate=control_rate, condition=condition, task=task, template=load_template_source(source)
        )
    from sctqp.tasks import get_task

    skill = get_task(task).anchored(load_source(source), str(source))  # the session's task; names the file
    return TeleopSession(skill, control_rate=control_rate, condition=condition, task=task)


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
