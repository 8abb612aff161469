"""Per-arm figures of the closed loop in MuJoCo under the adversarial users of tests/test_closed_loop.py.

Usage: ``MUJOCO_GL=egl python models/measure_arms.py [--duration 5]``. For each arm (Panda, JACO2, and the UR5
when models/ur5 exists) and each user: the tick's wall time (SharedController.step, median and p99), the worst
level of MuJoCo's end-effector site in the bundled learned cylinder, and the largest joint-limit excess.
benchmarks/arms.py gives the same figures per arm (all users pooled) and the pick's.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sctqp.control import LinearVelocityMapping, SharedController
from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import load_example_demonstrations
from sctqp.learning import KMP
from sctqp.robot import RobotModel
from sctqp.robot.ik import solve_position_ik
from sctqp.sim import MujocoArm
from sctqp.sim.arms import ADVERSARIAL_USERS
from sctqp.sim.loop import ClosedLoop

USERS = ADVERSARIAL_USERS


class TimedController(SharedController):
    """A SharedController that records the wall time of every step (s)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.tick_times: list[float] = []

    def step(self, q, command, command_time, now):  # type: ignore[override]
        start = time.perf_counter()
        result = super().step(q, command, command_time, now)
        self.tick_times.append(time.perf_counter() - start)
        return result


def arms() -> dict[str, tuple[RobotModel, MujocoArm]]:
    result = {}
    panda = RobotModel.panda()
    result["panda"] = (panda, MujocoArm.panda(panda))
    jaco = RobotModel.jaco2()
    result["jaco2"] = (jaco, MujocoArm.jaco2(jaco))
    if hasattr(RobotModel, "ur5") and hasattr(MujocoArm, "ur5"):
        ur5 = RobotModel.ur5()
        result["ur5"] = (ur5, MujocoArm.ur5(ur5))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=5.0, help="s of simulated time per user")
    args = parser.parse_args()
    cylinder = GeneralizedCylinder.from_kmp(
        KMP.fit(load_example_demonstrations(), rng=np.random.default_rng(0))
    )
    header = "| arm | user | tick median (us) | tick p99 (us) | worst level | joint-limit excess (rad) |"
    print(header + " statuses |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, (robot, arm) in arms().items():
        q0 = solve_position_ik(robot, cylinder.centers[10], robot.q_home)
        for user_name, make_user in USERS.items():
            controller = TimedController(robot, cylinder, LinearVelocityMapping("world"))
            loop = ClosedLoop(arm, controller, control_rate=1000.0)
            rollout = loop.run(make_user(), args.duration, q0=q0)
            ticks = np.array(controller.tick_times[1:]) * 1e6
            level = float(np.nanmax(cylinder.levels(rollout.ee_position)))
            counts = rollout.summary()["status_counts"]
            print(
                f"| {name} | {user_name} | {np.median(ticks):.1f} | {np.percentile(ticks, 99):.1f} "
                f"| {level:.4f} | {rollout.joint_limit_violation():.2g} | {counts} |"
            )


if __name__ == "__main__":
    main()
