"""The whole-arm collision rows' share of a tick: the same closed-loop ticks with and without
:class:`~sctqp.control.ArmCollisionAvoidance`, the arm's links against 3 obstacles.

    python benchmarks/arm_collision.py [--arm panda] [--rounds 5] [--seconds 4]

A run of the pick's approach tube (a forward user at 0.8 of full speed) with the rows records the arm's
states and commands at 1 kHz; the obstacles stand around the postures of a free run (a box beside the
forearm, a box beside the wrist, a shelf above the elbow), close enough that rows are active on a share of
the ticks. Each round then replays the recorded ticks through a controller without the block and one with
it (alternating, so a busy machine slows both); reported: median and p99 of the per-tick time (us) over all
rounds, their difference, and how many pairs coal measured and how many rows were active per tick.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pinocchio as pin

from sctqp.control import (
    ArmCollisionAvoidance,
    CollisionSettings,
    ControllerConfig,
    LinearVelocityMapping,
    SharedController,
)
from sctqp.robot.collision_geometry import BoxObstacle, link_capsules
from sctqp.sim import users as scripted
from sctqp.sim.arms import arm_spec
from sctqp.sim.loop import ClosedLoop
from sctqp.tasks.pick import BOTTLE_NOMINAL_BASE, pick_skills
from sctqp.tasks.pick.obstacles import obstacle_clearance
from sctqp.templates import anchor_skill

#: Per arm: (elbow link, wrist link) whose free-run positions place the obstacles.
LINKS = {
    "panda": ("panda_link4", "panda_link6"),
    "jaco2": ("j2s6s200_link_3", "j2s6s200_link_5"),
    "ur5": ("forearm_link", "wrist_2_link"),
}


def _capsule_middle(robot, data, q: np.ndarray, frame: str) -> np.ndarray:
    capsule = next(c for c in link_capsules(robot) if c.frame == frame)
    pin.forwardKinematics(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)
    return data.oMf[robot.model.getFrameId(frame)].act(0.5 * (capsule.start + capsule.end))


def obstacles_around(arm_name: str, rollout_q: np.ndarray, clearance: float = 0.03) -> list[BoxObstacle]:
    """Three boxes near the free run's links, each moved away (1 cm steps) until the run's capsules clear it
    by ``clearance`` m (inside the influence distance, so its rows act): beside the elbow half-way, beside the
    wrist at the end, and a shelf above the elbow."""
    robot = arm_spec(arm_name).robot()
    data = robot.model.createData()
    elbow, wrist = LINKS[arm_name]
    middle = _capsule_middle(robot, data, rollout_q[len(rollout_q) // 2], elbow)
    end = _capsule_middle(robot, data, rollout_q[-1], wrist)
    highest = max(_capsule_middle(robot, data, q, elbow)[2] for q in rollout_q[::100])
    placed = []
    postures = rollout_q[::50]
    for name, center, half, away in (
        ("beside elbow", middle, [0.04, 0.04, 0.04], [0.0, 1.0, 0.0]),
        ("beside wrist", end, [0.04, 0.04, 0.04], [0.0, -1.0, 0.0]),
        ("shelf", np.array([0.35, 0.0, highest]), [0.25, 0.3, 0.01], [0.0, 0.0, 1.0]),
    ):
        for step in range(60):
            obstacle = BoxObstacle(name, center + 0.01 * step * np.array(away), np.array(half))
            if obstacle_clearance(arm_name, obstacle, postures) >= clearance:
                break
        placed.append(obstacle)
    return placed


def _approach():
    base = np.asarray(BOTTLE_NOMINAL_BASE, dtype=np.float64)
    return anchor_skill(pick_skills(0)["approach"], np.eye(3), base).cylinder


def record(arm_name: str, seconds: float) -> tuple[np.ndarray, np.ndarray, list[BoxObstacle], float]:
    """A closed-loop run with the rows: q (n, nq), commands (n, 3), the obstacles, the closest distance."""
    spec = arm_spec(arm_name)
    robot = spec.robot()
    cylinder = _approach()
    q0 = spec.start_configuration(robot, cylinder.centers[2])
    user = scripted.AlongDirectrixUser(speed=0.8)
    config = ControllerConfig(dt=1e-3)
    free = ClosedLoop(
        spec.make_arm(robot), SharedController(robot, cylinder, LinearVelocityMapping(), config)
    )
    obstacles = obstacles_around(arm_name, free.run(user, seconds, q0=q0).q)
    block = ArmCollisionAvoidance(robot, obstacles)
    controller = SharedController(robot, cylinder, LinearVelocityMapping(), config, extra_blocks=[block])
    rollout = ClosedLoop(spec.make_arm(robot), controller).run(user, seconds, q0=q0)
    return rollout.q, rollout.command, obstacles, block.closest_distance


def replay(controller: SharedController, q: np.ndarray, commands: np.ndarray, out: np.ndarray) -> None:
    """Time each recorded tick through ``controller`` into ``out`` (n,) us."""
    controller.reset()
    step = controller.step
    for i in range(q.shape[0]):
        t = i * 1e-3
        start = time.perf_counter_ns()
        step(q[i], commands[i], t, t)
        out[i] = (time.perf_counter_ns() - start) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arm", default="panda", choices=sorted(LINKS))
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=4.0)
    args = parser.parse_args()
    q, commands, obstacles, closest = record(args.arm, args.seconds)
    spec = arm_spec(args.arm)
    robot = spec.robot()
    cylinder = _approach()
    config = ControllerConfig(dt=1e-3)
    block = ArmCollisionAvoidance(robot, obstacles, settings=CollisionSettings())
    plain = SharedController(robot, cylinder, LinearVelocityMapping(), config)
    guarded = SharedController(robot, cylinder, LinearVelocityMapping(), config, extra_blocks=[block])
    n = q.shape[0]
    times = {"without": np.zeros((args.rounds, n)), "with": np.zeros((args.rounds, n))}
    measured = np.zeros(n)
    active = np.zeros(n)
    for r in range(args.rounds):
        replay(plain, q, commands, times["without"][r])
        guarded.reset()
        for i in range(n):
            t = i * 1e-3
            start = time.perf_counter_ns()
            guarded.step(q[i], commands[i], t, t)
            times["with"][r, i] = (time.perf_counter_ns() - start) / 1e3
            measured[i] = block._flags[:, 1].sum()
            active[i] = block.active_count
    print(f"{args.arm}: {n} ticks x {args.rounds} rounds, {len(block.pair_names)} pairs "
          f"({len(obstacles)} obstacles), closest {closest * 1000:.1f} mm in the recorded run")  # fmt: skip
    print(f"per tick: pairs measured by coal mean {measured.mean():.1f}, rows active mean "
          f"{active.mean():.2f}, ticks with a row {np.mean(active > 0) * 100:.0f} %")  # fmt: skip
    medians = {}
    for name, values in times.items():
        medians[name] = float(np.median(values))
        print(f"{name:7s} the block: median {medians[name]:.1f} us, p99 {np.percentile(values, 99):.1f} us")
    print(f"the block adds {medians['with'] - medians['without']:.1f} us to the median tick")


if __name__ == "__main__":
    main()
