"""A scripted person at the keyboard of ``sctqp teleop``, in tmux: does a newcomer finish the pick?

The person reads the screen as a person does (``tmux capture-pane``): the guidance line ("> ...") and the line
of numbers (state, gripper, phase, and the hand's position, which a 160-column pane shows: it stands in for
the person looking at the live view, which tmux cannot), and looks at the scene for where the bottle stands
(with a few millimetres of error). They first read for ``--read`` s (15), then make one move at a time with
only the keys the screen suggests (the move keys, g, q), holding a move key as a terminal does
(``tmux send-keys`` at the keyboard's repeat rate, after its repeat delay) while watching the numbers, and
rest 2-5 s between moves.
Where the screen says the path guides them, they push towards where they want the hand (largest error
first); in C0 (and in a manual hand-over) they drive by themselves: above the bottle, down to the grasp, g,
then up. They never see the tube.

    MUJOCO_GL=egl python experiments/keyboard_person.py --condition C2 --rate 1000 --runs 10

Prints one line per run (success, time from the first screen, moves) and a summary; ``--json`` writes them.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NUMBERS = re.compile(
    r"^t +(?P<t>[\d.]+)s \| (?P<state>[\w-]+) \| grip (?P<grip>\w+) .*?phase (?P<phase>[\d.na]+).*"
    r"hand x (?P<x>[-+]\d\.\d{3}) y (?P<y>[-+]\d\.\d{3}) z (?P<z>[-+]\d\.\d{3})"
)
OUTCOME = re.compile(r"outcome: \w+ \(\w+\): (?P<verdict>[^;\n]+)")
#: The bottle as a person sees it in the scene (its base centre, m) and its height.
BOTTLE = np.array([0.6, 0.0, 0.0])
BOTTLE_HEIGHT = 0.2


@dataclass
class Run:
    """One session: success, seconds from the first screen to the outcome, moves made, the rate asked."""

    condition: str
    rate: float
    seed: int
    success: bool
    time_s: float
    moves: int
    outcome: str


class Pane:
    """A tmux session running one command, read and typed into as a person does."""

    def __init__(self, command: str, columns: int = 160, rows: int = 30) -> None:
        self.name = f"sctqp-person-{uuid.uuid4().hex[:8]}"
        start = ["tmux", "new-session", "-d", "-s", self.name, "-x", str(columns), "-y", str(rows), command]
        for attempt in range(5):  # the last session's server may still be exiting
            if subprocess.run(start, capture_output=True).returncode == 0:
                return
            time.sleep(0.5 * (attempt + 1))
        subprocess.run(start, check=True)

    def lines(self) -> list[str]:
        capture = ["tmux", "capture-pane", "-p", "-J", "-S", "-200", "-t", self.name]
        done = subprocess.run(capture, capture_output=True, text=True)
        return [line.rstrip() for line in done.stdout.splitlines()]

    def key(self, key: str) -> None:
        subprocess.run(["tmux", "send-keys", "-t", self.name, key], capture_output=True)

    def close(self) -> None:
        subprocess.run(["tmux", "kill-session", "-t", self.name], capture_output=True)


def read_screen(lines: list[str]) -> tuple[str, dict[str, str] | None, str | None]:
    """The guidance line, the last line of numbers (parsed) and the outcome verdict, if shown."""
    guidance = next((line[2:] for line in reversed(lines) if line.startswith("> ")), "")
    numbers = next((m.groupdict() for line in reversed(lines) if (m := NUMBERS.match(line))), None)
    outcome = next((m["verdict"] for line in lines if (m := OUTCOME.search(line))), None)
    return guidance, numbers, outcome


class Person:
    """Where the hand should go next, from the screen's words and the scene (never the tube)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.seen_bottle = BOTTLE + rng.normal(0.0, 0.003, 3) * np.array([1.0, 1.0, 0.0])
        top = self.seen_bottle[2] + BOTTLE_HEIGHT
        self.above = self.seen_bottle + np.array([0.0, 0.0, BOTTLE_HEIGHT + 0.10])
        self.grasp = self.seen_bottle + np.array([0.0, 0.0, top - 0.03])
        self.own_step = "above"  # driving by themselves: above -> down -> grip -> lift

    def next_move(self, guidance: str, hand: np.ndarray) -> str | tuple[str, np.ndarray]:
        """A key to tap ("g", "q", "" to wait) or (key to hold, target position m) for one move."""
        if "press q" in guidance:
            return "q"
        if "closing" in guidance or "the arm holds" in guidance or "opening the gripper" in guidance:
            return ""
        if "push down (f)" in guidance and "press g" not in guidance:
            return ("f", self.grasp)
        if "lift" in guidance and ("(r)" in guidance and "go to the bottle" not in guidance):
            if "holding" in guidance or "next: lift" in guidance:
                return ("r", self.grasp + np.array([0.0, 0.0, 0.15]))
        if "press g to close" in guidance and self.own_step != "lift":
            self.own_step = "grip"
        return self._own(hand)

    def _own(self, hand: np.ndarray) -> str | tuple[str, np.ndarray]:
        """Driving by themselves (C0, a manual hand-over, C1, or a path that guides): waypoint by waypoint."""
        if self.own_step == "above":
            error = self.above - hand
            if np.abs(error[:2]).max() < 0.012 and abs(error[2]) < 0.03:
                self.own_step = "down"
            else:
                return (_key(error), self.above)
        if self.own_step == "down":
            error = self.grasp - hand
            if np.abs(error).max() < 0.012:
                self.own_step = "grip"
            else:
                return (_key(error), self.grasp)
        if self.own_step == "grip":
            self.own_step = "lift"
            return "g"
        return ("r", self.grasp + np.array([0.0, 0.0, 0.15]))


def _key(error: np.ndarray) -> str:
    axis = int(np.argmax(np.abs(error)))
    from sctqp.trials.keys import MOVE_KEY

    return MOVE_KEY[(axis, 1 if error[axis] > 0 else -1)]


def hold(pane: Pane, key: str, target: np.ndarray, rng: np.random.Generator, limit: float) -> None:
    """Hold ``key`` as a terminal sends it (a press, the repeat delay, repeats) until the hand's error along
    the key's axis is below 1 cm, the hand stops moving for 1 s, or ``limit`` s pass."""
    from sctqp.trials.keys import AXIS_KEYS

    axis, sign = AXIS_KEYS[key]
    delay, period = rng.uniform(0.25, 0.66), 1.0 / rng.uniform(25.0, 33.0)
    start = time.monotonic()
    pane.key(key)
    next_key = start + delay
    last_seen, last_moved = None, start
    while (now := time.monotonic()) - start < limit:
        if now >= next_key:
            pane.key(key)
            next_key += period
        _, numbers, outcome = read_screen(pane.lines())
        if outcome is not None or numbers is None:
            return
        hand = np.array([float(numbers[c]) for c in "xyz"])
        if abs(target[axis] - hand[axis]) < 0.01 or np.sign(target[axis] - hand[axis]) != sign:
            return
        if last_seen is None or np.abs(hand - last_seen).max() > 0.002:
            last_seen, last_moved = hand, now
        elif now - last_moved > 1.0:
            return
        time.sleep(0.02)


def one_run(condition: str, rate: float, seed: int, read: float, limit: float) -> Run:
    rng = np.random.default_rng(seed)
    person = Person(rng)
    command = (
        f"cd {ROOT} && MUJOCO_GL=egl {sys.executable} -m sctqp.teleop bundled --condition {condition} "
        f"--rate {rate:g} --no-view; sleep 30"
    )
    pane = Pane(command)
    moves = 0
    try:
        deadline = time.monotonic() + 120.0
        while read_screen(pane.lines())[1] is None:  # the first screen (learning and loading first)
            if time.monotonic() > deadline:
                return Run(condition, rate, seed, False, float("nan"), 0, "no screen")
            time.sleep(0.2)
        shown = time.monotonic()
        time.sleep(read)
        outcome = None
        while time.monotonic() - shown < limit:
            guidance, numbers, outcome = read_screen(pane.lines())
            if outcome is not None or numbers is None:
                break
            hand = np.array([float(numbers[c]) for c in "xyz"])
            move = person.next_move(guidance, hand)
            if isinstance(move, tuple):
                hold(pane, move[0], move[1], rng, limit=min(6.0, limit - (time.monotonic() - shown)))
                moves += 1
            elif move:
                pane.key(move)
                moves += 1
                if move == "q":
                    break
            else:
                time.sleep(0.5)
                continue
            time.sleep(float(rng.uniform(2.0, 5.0)))  # rest and look between moves
        for _ in range(50):
            outcome = read_screen(pane.lines())[2]
            if outcome is not None:
                break
            time.sleep(0.2)
        elapsed = time.monotonic() - shown
        verdict = outcome or "no outcome (time limit)"
        if outcome is None:
            pane.key("q")
        return Run(condition, rate, seed, verdict.startswith("succeeded"), elapsed, moves, verdict)
    finally:
        pane.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--condition", default="C2", choices=("C0", "C1", "C2", "C3"))
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="the first run's seed (pauses, keyboard, sight)")
    parser.add_argument("--read", type=float, default=15.0, help="s of reading before the first key")
    parser.add_argument("--limit", type=float, default=90.0, help="s from the first screen")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    runs = []
    for seed in range(args.seed, args.seed + args.runs):
        run = one_run(args.condition, args.rate, seed, args.read, args.limit)
        runs.append(run)
        print(
            f"{run.condition} {run.rate:g} Hz seed {seed}: {'success' if run.success else 'FAIL'} "
            f"{run.time_s:.1f} s, {run.moves} moves ({run.outcome})",
            flush=True,
        )
    done = [r for r in runs if r.success and r.time_s <= args.limit]
    times = sorted(r.time_s for r in done)
    median = times[len(times) // 2] if times else float("nan")
    print(f"{len(done)}/{len(runs)} picks within {args.limit:g} s; median {median:.1f} s")
    if args.json is not None:
        args.json.write_text(json.dumps([asdict(r) for r in runs], indent=1))


if __name__ == "__main__":
    main()
