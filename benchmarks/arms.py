"""Per-arm figures (Panda, JACO2, UR5): ``python benchmarks/arms.py [--seconds 5] [--pick-seeds 5] [--json]``.

Adversarial part, per arm: the adversarial users of tests/test_closed_loop.py (``ADVERSARIAL_USERS``),
each ``--seconds`` s at 1 kHz in MuJoCo on the cylinder learned from the bundled example demonstrations (seed
0), started at its section 10 (as tests/test_closed_loop.py and tests/test_arms.py do), the arm's
``RobotModel.<arm>()`` (end effector ``ee_site``). Reported: the controller step's median and p99 (us,
``time.perf_counter_ns`` around ``SharedController.step`` only, over all users' ticks), the worst level of
MuJoCo's site in the cylinder, the worst joint-limit excess (rad, ``Rollout.joint_limit_violation``), and a
column for an extra constraint block's excess.

An extra block is passed in through :func:`measure_adversarial`'s ``block`` argument: a :class:`BlockProbe`
whose ``make(robot, cylinder)`` returns the blocks added to the controller (``SharedController(extra_blocks=
...)``) and whose ``excess(robot, rollout)`` measures one rollout (the column's unit is the probe's ``unit``);
with a probe's ``mapping``, every adversarial user also drives that mapping in a second pass (levels, joint
excess and the block's excess cover both passes). By default (``--cone-deg 10``) the block is the orientation
cone (:class:`~sctqp.control.OrientationCone`) holding the tool axis within 10 degrees of the orientation of
each run's first tick, the second pass's users driving the angular velocity (``AngularVelocityMapping``) at
full deflection: its excess is the worst angle of the tool axis beyond the cone (degrees; negative: the axis
never reached the wall), computed from the MuJoCo joint positions with pinocchio; ``--cone-deg 0``: no
cone.

Pick part, per arm: the study's trial (``run_trial`` T1, C2, 100 Hz) driven by ``make_user`` at severities
"none" and "moderate", ``--pick-seeds`` seeds each: successes, median and worst completion time (s).

Run with OPENBLAS_NUM_THREADS=1 (set here) on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from sctqp.control import (
    AngularVelocityMapping,
    ControllerConfig,
    FixedOrientation,
    InputMapping,
    LinearVelocityMapping,
    OrientationCone,
    SharedController,
)
from sctqp.control.constraints.block import ConstraintBlock
from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import load_example_demonstrations
from sctqp.learning import KMP
from sctqp.robot import RobotModel
from sctqp.robot.ik import solve_position_ik
from sctqp.sim import MujocoArm
from sctqp.sim.arms import ADVERSARIAL_USERS, ARM_NAMES
from sctqp.sim.loop import ClosedLoop, Rollout


@dataclass(frozen=True)
class BlockProbe:
    """An extra constraint block for the adversarial runs and how to measure its excess.

    make(robot, cylinder) -> blocks for ``SharedController(extra_blocks=...)``; excess(robot, rollout) ->
    the excess of one rollout (in ``unit``; negative: the wall was not reached); name: the column's title.
    """

    name: str
    unit: str
    make: Callable[[RobotModel, GeneralizedCylinder], Sequence[ConstraintBlock]]
    excess: Callable[[RobotModel, Rollout], float]
    mapping: Callable[[], InputMapping] | None = None


def orientation_cone_probe(half_angle_deg: float) -> BlockProbe:
    """The orientation cone holding each run's first orientation within ``half_angle_deg`` degrees; the
    second pass's users drive the angular velocity. Excess in degrees (see the module docstring)."""
    half_angle = math.radians(half_angle_deg)
    references: list[FixedOrientation] = []

    def make(robot: RobotModel, cylinder: GeneralizedCylinder) -> Sequence[ConstraintBlock]:
        reference = FixedOrientation(np.eye(3), half_angle)
        references.append(reference)
        return [OrientationCone(reference, capture_first_tick=True)]

    def excess(robot: RobotModel, rollout: Rollout) -> float:
        reference = references[-1]
        axis = reference.tool_axis
        wanted = reference.rotation @ axis
        worst = -math.inf
        for q in rollout.q:
            tool = robot.kinematics(q)[1] @ axis
            worst = max(worst, math.acos(min(1.0, max(-1.0, float(tool @ wanted)))) - half_angle)
        return math.degrees(worst)

    return BlockProbe("cone excess", "deg", make, excess, lambda: AngularVelocityMapping("world"))


@dataclass
class AdversarialFigures:
    """One arm's adversarial figures: tick_median_us, tick_p99_us (controller step), worst_level, worst
    joint-limit excess (rad), block_excess (None without a block), ticks (number timed)."""

    arm: str
    tick_median_us: float
    tick_p99_us: float
    worst_level: float
    worst_joint_limit_excess: float
    block_excess: float | None
    ticks: int


@dataclass
class PickFigures:
    """One arm's pick figures: successes of trials, median and worst completion time of the successes (s)."""

    arm: str
    successes: int
    trials: int
    median_time_s: float
    worst_time_s: float


def example_cylinder() -> GeneralizedCylinder:
    """The cylinder of the KMP learned from the bundled example demonstrations (seed 0), as in the tests."""
    return GeneralizedCylinder.from_kmp(KMP.fit(load_example_demonstrations(), rng=np.random.default_rng(0)))


def measure_adversarial(
    arm_name: str,
    cylinder: GeneralizedCylinder,
    *,
    seconds: float = 5.0,
    block: BlockProbe | None = None,
) -> AdversarialFigures:
    """Run every adversarial user for ``seconds`` s on arm ``arm_name`` and measure it (see the module)."""
    robot: RobotModel = getattr(RobotModel, arm_name)()
    arm: MujocoArm = getattr(MujocoArm, arm_name)(robot)
    extra = tuple(block.make(robot, cylinder)) if block is not None else ()
    controller = SharedController(
        robot, cylinder, LinearVelocityMapping("world"), ControllerConfig(), extra_blocks=extra
    )
    samples: list[int] = []
    step = controller.step

    def timed_step(*args: object, **kwargs: object) -> object:
        start = time.perf_counter_ns()
        result = step(*args, **kwargs)
        samples.append(time.perf_counter_ns() - start)
        return result

    controller.step = timed_step  # an instance attribute: the loop binds it when a run starts
    loop = ClosedLoop(arm, controller, control_rate=1000.0)
    q0 = solve_position_ik(robot, cylinder.centers[10], robot.q_home)
    loop.run(ADVERSARIAL_USERS["random"](), 0.5, q0=q0)  # warm-up (compiled kernels, caches)
    samples.clear()
    worst_level = worst_excess = 0.0
    block_excess: float | None = None if block is None else -math.inf
    mappings = [controller.mapping]
    if block is not None and block.mapping is not None:
        mappings.append(block.mapping())
    for mapping in mappings:
        controller.set_mapping(mapping)
        for make_user in ADVERSARIAL_USERS.values():
            rollout = loop.run(make_user(), seconds, q0=q0)
            levels = cylinder.levels(rollout.ee_position)
            worst_level = max(worst_level, float(np.max(levels)))  # inf: left the span
            worst_excess = max(worst_excess, rollout.joint_limit_violation())
            if block is not None:
                block_excess = max(block_excess, float(block.excess(robot, rollout)))
    ticks = np.asarray(samples, dtype=np.float64) / 1e3
    return AdversarialFigures(
        arm_name,
        float(np.median(ticks)),
        float(np.percentile(ticks, 99)),
        worst_level,
        worst_excess,
        block_excess,
        int(ticks.size),
    )


def measure_pick(arm_name: str, seeds: int) -> PickFigures:
    """The study's T1/C2 pick with simulated users at "none" and "moderate", ``seeds`` seeds each."""
    from sctqp.study.trial import run_trial
    from sctqp.study.users import make_user

    times, successes, trials = [], 0, 0
    for severity in ("none", "moderate"):
        for seed in range(seeds):
            user = make_user(severity, "3-axis", np.random.default_rng(seed), automatic_gripper=True)
            result = run_trial("T1", "C2", user, seed, severity=severity, arm=arm_name)
            trials += 1
            if result.success:
                successes += 1
                times.append(result.time_s)
    median = float(np.median(times)) if times else float("nan")
    worst = float(np.max(times)) if times else float("nan")
    return PickFigures(arm_name, successes, trials, median, worst)


def main(argv: Sequence[str] | None = None, *, block: BlockProbe | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="s per adversarial user (default 5)")
    parser.add_argument("--pick-seeds", type=int, default=5, help="seeds per severity (default 5; 0: none)")
    parser.add_argument("--arms", nargs="+", choices=ARM_NAMES, default=list(ARM_NAMES))
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument(
        "--cone-deg",
        type=float,
        default=10.0,
        help="orientation cone half-angle, deg (0: none)",
    )
    args = parser.parse_args(argv)
    if block is None and args.cone_deg > 0.0:
        block = orientation_cone_probe(args.cone_deg)
    if not args.seconds > 0.0 or args.pick_seeds < 0:
        parser.error("--seconds must be > 0 and --pick-seeds >= 0")
    cylinder = example_cylinder()
    adversarial = [
        measure_adversarial(name, cylinder, seconds=args.seconds, block=block) for name in args.arms
    ]
    picks = [measure_pick(name, args.pick_seeds) for name in args.arms] if args.pick_seeds else []
    if args.json:
        print(
            json.dumps({"adversarial": [asdict(a) for a in adversarial], "pick": [asdict(p) for p in picks]})
        )
        return 0
    column = f"{block.name} ({block.unit})" if block is not None else "cone excess"
    print(f"adversarial users x {args.seconds:g} s at 1 kHz (controller step only)")
    print(
        f"{'arm':<6} {'median us':>9} {'p99 us':>8} {'worst level':>11} {'joint excess rad':>16} {column:>14}"
    )
    for a in adversarial:
        excess = "-" if a.block_excess is None else f"{a.block_excess:.4g}"
        print(
            f"{a.arm:<6} {a.tick_median_us:9.1f} {a.tick_p99_us:8.1f} {a.worst_level:11.4f} "
            f"{a.worst_joint_limit_excess:16.2e} {excess:>14}"
        )
    if picks:
        print(f"pick T1/C2 at 100 Hz, users 'none' and 'moderate' x {args.pick_seeds} seeds")
        print(f"{'arm':<6} {'success':>9} {'median s':>9} {'worst s':>8}")
        for p in picks:
            print(f"{p.arm:<6} {f'{p.successes}/{p.trials}':>9} {p.median_time_s:9.2f} {p.worst_time_s:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
