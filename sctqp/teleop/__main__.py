"""``python -m sctqp.teleop [SOURCE] [--input keyboard|gamepad|none|script:FILE] [--duration S]
[--condition C] [--task T] [--host ADDRESS]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sctqp.teleop.gamepad import GAMEPAD_HELP
from sctqp.teleop.keyboard import KEY_HELP

INPUT_HELP = (
    "keyboard (this terminal, which must be in the foreground: under timeout use 'timeout --foreground'), "
    "gamepad (evdev), none (no device: the arm holds; for a look at the live view, tests and demos) or "
    "script:FILE (timed keys, one 'TIME KEY [HOLD]' a line: at TIME s of session time press KEY, a key "
    "of the key map or 'space'; a move key is held HOLD s; e.g. '0.5 w 2.0' then '3.0 q'); none and "
    "scripts never touch the terminal"
)
HOST_HELP = (
    "the address the live view's page listens on (default 127.0.0.1: this machine only; 0.0.0.0 serves "
    "the scene to the whole network)"
)


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments and run :func:`sctqp.teleop.run.run_teleop`; returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="python -m sctqp.teleop",
        description=(
            "Drive the simulated Panda live: the pick template (approach, descend, lift, hold) on the "
            "bundled bottle, its tubes enforced at 1 kHz, paced to the wall clock. Writes nothing; prints a "
            "status line (state, phase, level, status, real-time factor, missed deadlines) and serves a "
            "live meshcat view on 127.0.0.1 (its server ends with the session, however it ends)."
        ),
        epilog=KEY_HELP + "\n" + GAMEPAD_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "source",
        nargs="?",
        default="bundled",
        help="what to drive: a skill file (.npz: the approach skill), a template file (.toml: run instead of "
        "the task's template) or 'bundled' (the approach learned from the bundled demonstrations)",
    )
    parser.add_argument("--input", default="keyboard", help=INPUT_HELP)
    parser.add_argument("--duration", type=float, default=None, help="end after this many seconds")
    parser.add_argument(
        "--condition",
        choices=("C0", "C1", "C2", "C3"),
        default="C2",
        help="the study's condition (default C2, the full template; C0 no assistance, C1 your gripper key, "
        "C3 C2 with correction by driving)",
    )
    from sctqp.tasks import task_names

    parser.add_argument(
        "--task", choices=task_names(), default="T1", help="the study's task (default T1, the pick)"
    )
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate in Hz (divides 1000)")
    parser.add_argument("--no-view", action="store_true", help="do not serve the live meshcat view")
    parser.add_argument("--host", default="127.0.0.1", help=HOST_HELP)
    args = parser.parse_args(argv)
    from sctqp.teleop.run import run_teleop

    return run_teleop(
        Path(args.source),
        input_device=args.input,
        control_rate=args.rate,
        view=not args.no_view,
        duration=args.duration,
        condition=args.condition,
        host=args.host,
        task=args.task,
    )


if __name__ == "__main__":
    sys.exit(main())
