"""Paper section 3.1: active constraints derived from a KMP, compared with a cylinder built from raw data.

Measured on the bundled demonstrations:

- motion freedom follows the demonstrations' variance: the section area mid-way vs at the goal (grasp);
- the share of demonstration samples inside each cylinder (between its end caps);
- regularity: how much the section area jumps between neighbouring sections (total variation relative to the
  mean area), and the fraction of sections where the tube folds (neighbouring section planes cross inside it);
- the KMP covariance reproduces the reference distribution (relative Frobenius error at the reference phases).

Run: ``python experiments/constraints.py``; writes out/experiments/constraints.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import load_example_demonstrations
from sctqp.skills import Skill


def describe(cylinder: GeneralizedCylinder, points: np.ndarray) -> dict[str, float]:
    """Containment of ``points`` (P, 3), area profile and regularity of ``cylinder``."""
    areas = cylinder.section_areas()
    phases = cylinder.phases
    mid = (phases >= 0.3) & (phases <= 0.6)
    goal = phases >= 0.97
    queries = [cylinder.locate(p) for p in points]
    within_span = np.array([q.region == "inside_span" for q in queries])
    inside = np.array([q.inside for q in queries])
    return {
        "mid_area_cm2": float(1e4 * areas[mid].mean()),
        "goal_area_cm2": float(1e4 * areas[goal].mean()),
        "mid_over_goal_area": float(areas[mid].mean() / areas[goal].mean()),
        "demo_samples_inside": float(inside[within_span].mean()),
        "demo_samples_within_span": float(within_span.mean()),
        "area_total_variation_over_mean": float(np.abs(np.diff(areas)).sum() / areas.mean()),
        "folding_section_fraction": float((cylinder.fold_levels() < 1.0).mean()),
    }


def run(quick: bool = False) -> dict[str, object]:
    """Learn the skill, build both cylinders, and describe them."""
    demos = load_example_demonstrations()
    skill = Skill.learn(demos, rng=np.random.default_rng(0))
    raw = GeneralizedCylinder.from_demonstrations(demos)
    points = np.concatenate([demo.positions[:: 4 if quick else 1] for demo in demos])
    error = skill.kmp.covariance_reproduction_error()
    return {
        "n_demonstrations": len(demos),
        "n_samples_checked": len(points),
        "kmp_cylinder": describe(skill.cylinder, points),
        "raw_data_cylinder": describe(raw, points),
        "kmp_covariance_relative_error": {"median": float(np.median(error)), "max": float(error.max())},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="check every 4th demonstration sample")
    parser.add_argument("--out", type=Path, default=Path("out/experiments"))
    args = parser.parse_args()
    result = run(args.quick)
    print(json.dumps(result, indent=2))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "constraints.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
