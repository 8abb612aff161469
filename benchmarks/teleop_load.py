"""The live loop under CPU load: ``sctqp teleop`` driven by a key script, beside 0 and 2 busy processes.

Run: ``MUJOCO_GL=egl python benchmarks/teleop_load.py [--duration 25] [--rate 1000] [--loads 0,2] [--no-view]
[--out F]``.

For each case (``--loads``: no load, two ``python -c "while True: pass"`` beside it) it runs
``python -m sctqp.cli teleop`` on the bundled approach skill with ``--input script:FILE`` (forward along the
approach, sideways, down and up, back: the QP and the tube at work) for ``--duration`` s of wall time, and
reads from its output the rate the rate check chose, the missed deadlines (share), the worst lateness and the
real-time factor. The busy processes start before the session (the rate check sees them) and are ended, by
their ids, however the run ends. Exit code 1 when a case misses 5 % of its deadlines or more.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The key script: moves along, across, down and up the approach's tube (session time, s).
DRIVE = """# TIME KEY [HOLD]
0.5 w 3.0
4.0 a 2.0
6.5 d 2.0
9.0 f 2.0
11.5 r 2.0
14.0 s 3.0
17.5 w 3.0
21.0 d 2.0
24.0 a 2.0
"""
LIMIT = 0.05  # the share of missed deadlines a case may have
_CHOSEN = re.compile(r"sctqp teleop: (?:(\d+) Hz kept here|cannot keep \d+ Hz here: running at (\d+) Hz)")
_SUMMARY = re.compile(
    r"teleop: ([\d.]+) s, (\d+) ticks at (\d+) Hz, missed (\d+) deadlines \(([\d.]+) %\), worst ([\d.]+) ms "
    r"late, schedule dropped ([\d.]+) s, real-time factor ([\d.]+)"
)


def run_case(skill: Path, script: Path, *, load: int, duration: float, rate: float, view: bool) -> dict:
    """One session beside ``load`` busy processes; its figures as a dict (and the rate check's line)."""
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(load)]
    try:
        time.sleep(0.5 if busy else 0.0)
        command = [sys.executable, "-m", "sctqp.cli", "teleop", str(skill), "--input", f"script:{script}"]
        command += ["--duration", str(duration), "--rate", str(rate)] + ([] if view else ["--no-view"])
        done = subprocess.run(
            command,
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=duration + 180,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
        )
    finally:
        for process in busy:
            process.kill()
            process.wait(timeout=10)
    output = done.stdout.replace("\r", "\n")
    summary, chosen = _SUMMARY.search(output), _CHOSEN.search(output)
    if done.returncode != 0 or summary is None or chosen is None:
        raise RuntimeError(
            f"sctqp teleop failed (exit {done.returncode}): {output[-600:]}{done.stderr[-600:]}"
        )
    line = next(text for text in output.splitlines() if _CHOSEN.search(text))
    wall, ticks, at, missed, share, worst, dropped, rtf = summary.groups()
    return {
        "load": load,
        "view": view,
        "requested_hz": rate,
        "rate_hz": int(at),
        "rate_line": line.removeprefix("sctqp teleop: "),
        "wall_s": float(wall),
        "ticks": int(ticks),
        "missed": int(missed),
        "missed_share": float(share) / 100.0,
        "worst_late_ms": float(worst),
        "dropped_s": float(dropped),
        "real_time_factor": float(rtf),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=25.0, help="s of wall time per case")
    parser.add_argument("--rate", type=float, default=1000.0, help="the requested control rate (Hz)")
    parser.add_argument("--no-view", action="store_true", help="without the live meshcat view")
    parser.add_argument("--loads", default="0,2", help="busy processes beside each case, comma-separated")
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = parser.parse_args()
    from sctqp.skills import save_skill
    from sctqp.teleop.sources import BUNDLED, load_source

    with tempfile.TemporaryDirectory() as folder:
        skill = save_skill(load_source(BUNDLED), Path(folder) / "approach.npz")
        script = Path(folder) / "drive.keys"
        script.write_text(DRIVE)
        cases = [
            run_case(skill, script, load=load, duration=args.duration, rate=args.rate, view=not args.no_view)
            for load in (int(text) for text in args.loads.split(","))
        ]
    print(f"{'load':>4} {'view':>4} {'rate':>9} {'ticks':>6} {'missed':>14} {'worst':>9} {'rtf':>5}")
    for case in cases:
        print(
            f"{case['load']:>4} {'yes' if case['view'] else 'no':>4} {case['rate_hz']:>5} Hz "
            f"{case['ticks']:>6} "
            f"{case['missed']:>6} ({100 * case['missed_share']:4.1f} %) {case['worst_late_ms']:>6.1f} ms "
            f"{case['real_time_factor']:>5.2f}"
        )
        print(f"          {case['rate_line']}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"cases": cases, "cpus": os.cpu_count()}, indent=2) + "\n")
    return 0 if all(case["missed_share"] < LIMIT for case in cases) else 1


if __name__ == "__main__":
    sys.exit(main())
