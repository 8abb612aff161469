"""Whether a T3 placement leaves the arm a free way: the autonomous reference, with the collision rows (and,
for a column on the hand's own path, that path corrected over it), picks the bottle without touching it
(:func:`free_way_exists`). experiments/t3_placements.py keeps only the placements that pass."""

from __future__ import annotations

import numpy as np

from sctqp.robot.collision_geometry import BoxObstacle
from sctqp.skills import Skill
from sctqp.tasks.pick import BOTTLE_NOMINAL_BASE
from sctqp.tasks.pick.obstacles import ObstaclePlacement
from sctqp.tasks.pick.skills import anchored_pick_skills, fresh_skills
from sctqp.trials.metrics import TrialResult
from sctqp.trials.settings import TrialSettings
from sctqp.trials.trial import Trial

__all__ = ["OVER_MARGIN", "free_way_exists", "path_over"]

#: How far (m) the corrected path passes above a column's top.
OVER_MARGIN = 0.08
_CORRECTION_SPEED_STEP = 0.02  # s per correction step (the correction mode's 0.1 m/s moves 2 mm a step)


def path_over(skill: Skill, box: BoxObstacle, margin: float = OVER_MARGIN) -> Skill:
    """``skill`` (world frame) corrected upward where its mean passes over ``box``, until the mean there is
    ``margin`` m above the box's top (the correction mode's null-space deformation, as a person's upward push
    in C3 would make it)."""
    corrected = fresh_skills({"skill": skill})["skill"]
    phases = corrected.phases
    means = corrected.kmp.predict_mean(phases)
    horizontal = np.linalg.norm(means[:, :2] - box.center[:2], axis=1)
    index = int(np.argmin(horizontal))
    top = float(box.center[2] + box.half_extents[2])
    corrected.begin_correction(float(phases[index]), width=0.3)
    for _ in range(400):
        if float(corrected.preview_position(float(phases[index]))[2]) >= top + margin:
            break
        corrected.correct(np.array([0.0, 0.0, 1.0]), _CORRECTION_SPEED_STEP)
    corrected.end_correction()
    return corrected


def free_way_exists(arm: str, placement: ObstaclePlacement, skill_seed: int = 0) -> tuple[bool, TrialResult]:
    """Run the autonomous reference on T3 with ``placement``'s box for ``arm`` (the collision rows on; an
    ``on_path`` column passed over by :func:`path_over`); True when it picks the bottle without touching the
    box. Returns the verdict and the trial's result."""
    skills = None
    if placement.kind == "on_path":
        approach = anchored_pick_skills(skill_seed, tuple(float(v) for v in BOTTLE_NOMINAL_BASE))["approach"]
        skills = {"approach": path_over(approach, placement.box)}
    settings = TrialSettings(
        task="T3",
        condition="auto",
        arm=arm,
        skill_seed=skill_seed,
        max_time=25.0,
        skills=skills,
        obstacles=(placement.box,),
    )
    trial = Trial(settings)
    while not trial.done:
        trial.tick(lambda view: None)
    result = trial.result()
    return bool(result.success and not result.touched_box), result
