"""The input mapping's share of a tick: ``desired_twist`` in the "world" and the "path" frame.

    python benchmarks/input_mapping.py [--calls 2000] [--rounds 30]

Each round times ``calls`` calls of each frame in turn (``time.perf_counter_ns``), the command 37 degrees
from the tangent (the path frame's full-progress cone); reported: median and p99 over the rounds of the
per-call time (us), and the ratio of the medians (the frames alternate, so a busy machine slows both).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sctqp.control.input_mapping import LinearVelocityMapping


def per_call_us(frame: str, calls: int) -> float:
    """One round: the mean time of ``calls`` calls of ``desired_twist`` (us)."""
    mapping = LinearVelocityMapping(frame, orientation="free")
    command, tangent, rotation = np.array([1.0, 0.0, 0.0]), np.array([0.8, 0.0, -0.6]), np.eye(3)
    linear, angular = np.zeros(3), np.zeros(3)
    twist = mapping.desired_twist
    start = time.perf_counter_ns()
    for _ in range(calls):
        twist(command, 0.0, 0.0, rotation, tangent, None, linear, angular)
    return (time.perf_counter_ns() - start) / calls / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=30)
    args = parser.parse_args()
    samples: dict[str, list[float]] = {"world": [], "path": []}
    for _ in range(args.rounds):
        for frame in samples:
            samples[frame].append(per_call_us(frame, args.calls))
    medians = {}
    for frame, values in samples.items():
        medians[frame] = float(np.median(values))
        print(f"{frame:5s}: median {medians[frame]:.2f} us, p99 {np.percentile(values, 99):.2f} us per call")
    print(f"path / world: {medians['path'] / medians['world']:.2f}")


if __name__ == "__main__":
    main()
