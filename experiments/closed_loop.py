"""The learned skill as an active constraint in closed loop: adversarial users, both row modes, several seeds.

For every row mode (inscribed polytope, barrier) and scripted user, a 20 s run at 1 kHz control on the MuJoCo
Panda; reported: the largest level (1 = wall) and the depth beyond the wall in mm, the largest end-effector
speed, the largest joint-limit excess, statuses, and the real-time factor.

Run: ``python experiments/closed_loop.py [--quick]``; writes out/experiments/closed_loop.json.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from sctqp.control import ControllerConfig, CylinderRowSettings
from sctqp.demos import load_example_demonstrations
from sctqp.sim.scenarios import build_panda_setup
from sctqp.skills import Skill

USERS = ("along_directrix", "random", "outward_push", "oscillating", "stuck_full_deflection", "nan_injector")


def run(quick: bool = False) -> dict[str, object]:
    """All runs; ``quick``: 5 s runs, one seed."""
    duration = 5.0 if quick else 20.0
    seeds = (0,) if quick else (0, 1, 2)
    skill = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))
    results: dict[str, object] = {}
    for mode in ("polytope", "barrier"):
        for seed in seeds:
            setup = build_panda_setup(
                rng=np.random.default_rng(seed),
                skill=skill,
                config=ControllerConfig(rows=CylinderRowSettings(mode=mode)),
            )
            for name in USERS:
                rollout = setup.loop.run(setup.users[name], duration, q0=setup.q_start)
                summary = rollout.summary()
                summary["max_depth_beyond_wall_mm"] = 1e3 * rollout.depth_beyond_wall(
                    skill.cylinder, slice(None, None, 10)
                )
                results[f"{mode}/{name}/seed{seed}"] = summary
    return {"duration_s": duration, "runs": results}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("out/experiments"))
    args = parser.parse_args()
    result = run(args.quick)
    print(
        f"{'run':<45} {'max level':>9} {'beyond [mm]':>11} {'max speed':>9} {'joint excess':>12} {'RTF':>5}"
    )
    for name, s in result["runs"].items():
        print(
            f"{name:<45} {s['max_level']:>9.4f} {s['max_depth_beyond_wall_mm']:>11.2f} "
            f"{1e3 * s['max_ee_speed']:>7.1f}mm/s {s['max_joint_limit_violation']:>12.1e} "
            f"{s['real_time_factor']:>5.1f}"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "closed_loop.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
