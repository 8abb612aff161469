"""Record the pick task's demonstrations in the MuJoCo scene with a scripted teacher (seeded).

The teacher moves the Panda relative to the bottle by differential inverse kinematics on the pinocchio model,
executed in MuJoCo (joint velocities through :meth:`MujocoArm.apply_joint_velocity`, 100 Hz): the hand follows
a minimum-jerk path whose start, via-point and duration vary per demonstration, while the hand keeps pointing
down. The bottle is placed anew for every demonstration (up to 5 cm from its nominal pose) and the recorded
hand positions are expressed relative to the bottle's base (the object frame of
:mod:`sctqp.tasks.pick`). Skills: ``approach`` (from varied starts to the pre-grasp point above the
bottle), ``descend`` (pre-grasp -> grasp), ``lift`` (grasp, gripper closed -> 20 cm up).

Writes ``sctqp/tasks/pick/data/pick_{skill}.csv`` (DemonstrationSet CSV: demo,t,x,y,z, m in the object
frame, which its first line ``# frame: bottle`` says: :data:`FRAME`) and ``pick_{skill}_orientations.csv``
beside it (demo,t,qw,qx,qy,qz: the hand's orientation in the world).

Run: ``python experiments/record_demonstrations.py [--out DIR] [--seed N] [--n-demos N]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import mujoco
import numpy as np

from sctqp.control.input_mapping import rotation_log
from sctqp.demos import Demonstration, DemonstrationSet
from sctqp.robot import RobotModel
from sctqp.robot.ik import solve_position_ik
from sctqp.sim import MujocoArm
from sctqp.tasks.pick import BOTTLE_NOMINAL_BASE, GRASP_OFFSET, LIFT_HEIGHT, PREGRASP_OFFSET, place_bottle
from sctqp.tasks.pick.skills import PICK_FRAME, PICK_SKILLS

DATA_DIR = Path(__file__).resolve().parents[1] / "sctqp" / "tasks" / "pick" / "data"
SEED = 20261215
N_DEMOS = 8
RATE = 100.0  # Hz, teacher control and recording rate
#: The frame the recorded positions are in: the bottle's (origin at its base centre, world axes).
FRAME = PICK_FRAME
#: The skills recorded, in this order.
SKILLS = PICK_SKILLS


def minimum_jerk(fraction: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling 10 s^3 - 15 s^4 + 6 s^5 of fraction in [0, 1]."""
    s = np.clip(fraction, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def bezier_path(start: np.ndarray, via: np.ndarray, end: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) points of the quadratic Bezier curve start -> end pulled towards via, minimum-jerk timed."""
    s = minimum_jerk(np.linspace(0.0, 1.0, n))[:, None]
    return (1 - s) ** 2 * start + 2 * (1 - s) * s * via + s**2 * end


class Teacher:
    """Differential IK in MuJoCo: the hand tracks a path of world positions with the hand pointing down."""

    def __init__(self, arm: MujocoArm, robot: RobotModel) -> None:
        self.arm = arm
        self.robot = robot
        _, self.rotation, _ = robot.kinematics(robot.q_home)
        self.rotation = self.rotation.copy()

    def start_at(self, point: np.ndarray) -> None:
        """Reset the arm to a configuration with the hand at ``point`` (3,) m and settle for 0.2 s."""
        q = solve_position_ik(self.robot, point, self.robot.q_home)
        self.arm.reset(q)
        self.hold(0.2)

    def hold(self, duration: float) -> None:
        for _ in range(round(duration * RATE)):
            self.arm.apply_joint_velocity(np.zeros(len(self.arm.joint_names)), 1.0 / RATE)
            self.arm.step(round(1.0 / (RATE * self.arm.timestep)))

    def track(self, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Follow ``path`` (T, 3) m at RATE; returns the hand's positions (T, 3) and quaternions (T, 4)."""
        dt = 1.0 / RATE
        substeps = round(dt / self.arm.timestep)
        positions, quaternions = [], []
        velocities = np.gradient(path, dt, axis=0)
        for k in range(path.shape[0]):
            p, rotation, jacobian = self.robot.kinematics(self.arm.q())
            positions.append(self.arm.ee_position())
            quaternion = np.zeros(4)
            mujoco.mju_mat2Quat(quaternion, self.arm.ee_rotation().reshape(-1))
            quaternions.append(quaternion)
            angular = 2.0 * np.array(rotation_log(self.rotation @ rotation.T))
            twist = np.concatenate([velocities[k] + 10.0 * (path[k] - p), angular])
            damped = jacobian @ jacobian.T + 1e-4 * np.eye(6)
            qd = jacobian.T @ np.linalg.solve(damped, twist)
            self.arm.apply_joint_velocity(qd, dt)
            self.arm.step(substeps)
        return np.array(positions), np.array(quaternions)


def record(seed: int = SEED, n_demos: int = N_DEMOS) -> dict[str, tuple[DemonstrationSet, list[np.ndarray]]]:
    """Record ``n_demos`` demonstrations of each skill; returns skill -> (object-frame set, quaternions)."""
    rng = np.random.default_rng(seed)
    robot = RobotModel.panda()
    arm = MujocoArm.panda(robot)
    teacher = Teacher(arm, robot)
    grasp = np.asarray(GRASP_OFFSET)
    pregrasp = np.asarray(PREGRASP_OFFSET)
    recorded: dict[str, tuple[list[Demonstration], list[np.ndarray]]] = {
        "approach": ([], []),
        "descend": ([], []),
        "lift": ([], []),
    }
    for index in range(n_demos):
        for skill in ("approach", "descend", "lift"):
            offset = np.append(rng.uniform(-0.05, 0.05, 2), 0.0)
            base = np.asarray(BOTTLE_NOMINAL_BASE) + offset
            arm.reset()
            place_bottle(arm, base)
            duration = float(rng.uniform(2.5, 4.5) if skill == "approach" else rng.uniform(1.5, 3.0))
            n = round(duration * RATE)
            if skill == "approach":
                start = np.array(
                    [rng.uniform(-0.32, -0.18), rng.uniform(-0.22, 0.22), rng.uniform(0.36, 0.5)]
                )
                via = 0.5 * (start + pregrasp) + np.array(
                    [rng.uniform(-0.03, 0.03), rng.uniform(-0.05, 0.05), rng.uniform(0.0, 0.08)]
                )
                end = pregrasp
            elif skill == "descend":
                start = pregrasp + np.append(rng.normal(0.0, 0.004, 2), rng.normal(0.0, 0.004))
                end = grasp
                via = 0.5 * (start + end) + np.append(rng.normal(0.0, 0.004, 2), 0.0)
            else:
                start = grasp
                end = grasp + np.array([*rng.normal(0.0, 0.003, 2), LIFT_HEIGHT])
                via = 0.5 * (start + end) + np.append(rng.normal(0.0, 0.004, 2), 0.0)
            teacher.start_at(base + start)
            place_bottle(arm, base)
            if skill == "lift":
                arm.gripper.close()
                teacher.hold(1.0)
            path = base + bezier_path(start, via, end, n)
            path = np.vstack([path, np.repeat(path[-1:], round(0.3 * RATE), axis=0)])  # come to rest
            positions, quaternions = teacher.track(path)
            times = np.arange(positions.shape[0]) / RATE
            demos, orientations = recorded[skill]
            demos.append(Demonstration(times, positions - base, name=f"{skill}_{index:02d}"))
            orientations.append(np.column_stack([times, quaternions]))
    return {name: (DemonstrationSet(demos), quats) for name, (demos, quats) in recorded.items()}


def save(recorded: dict[str, tuple[DemonstrationSet, list[np.ndarray]]], out: Path) -> list[Path]:
    """Write the CSV files; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for skill, (demos, orientations) in recorded.items():
        written.append(demos.save_csv(out / f"pick_{skill}.csv", decimals=7, frame=FRAME))
        path = out / f"pick_{skill}_orientations.csv"
        with path.open("w", encoding="utf-8") as handle:
            handle.write("demo,t,qw,qx,qy,qz\n")
            for demo, rows in zip(demos, orientations, strict=True):
                for row in rows:
                    handle.write(demo.name + "," + ",".join(f"{v:.7f}" for v in row) + "\n")
        written.append(path)
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DATA_DIR)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--n-demos", type=int, default=N_DEMOS)
    args = parser.parse_args()
    for path in save(record(args.seed, args.n_demos), args.out):
        print(path)


if __name__ == "__main__":
    main()
