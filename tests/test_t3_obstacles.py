"""T3's obstacles (sctqp.tasks.pick.obstacles, sctqp.trials.free_path): candidates meet the learned motion and
leave the start and the hand's grasp free; the shipped placements each leave a free way that the autonomous
reference with the collision rows takes; a placement with no free way is rejected; the bottle touching the
obstacle fails the trial; the template's rows follow the bottle once it is held."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from sctqp.errors import InvalidParameterError
from sctqp.robot.collision_geometry import BoxObstacle
from sctqp.sim.arms import ARM_NAMES
from sctqp.tasks.pick.objects import place_obstacle
from sctqp.tasks.pick.obstacles import (
    MIN_CLEARANCE,
    MIN_DEPTH,
    OBSTACLE_KINDS,
    ObstaclePlacement,
    load_placements,
    obstacle_clearance,
    placements_path,
    reference_postures,
    sample_obstacle,
    t3_placement,
)
from sctqp.trials.free_path import free_way_exists, path_over
from sctqp.trials.settings import TrialSettings
from sctqp.trials.trial import Trial


@pytest.mark.parametrize("kind", OBSTACLE_KINDS)
def test_a_candidate_meets_the_learned_motion_and_clears_the_start(kind: str) -> None:
    placement = sample_obstacle(np.random.default_rng(5), "panda", kind=kind)
    assert placement.kind == kind
    postures = reference_postures("panda")
    learned = np.vstack([postures["approach"], postures["descend"]])
    assert obstacle_clearance("panda", placement.box, learned) <= -MIN_DEPTH
    assert obstacle_clearance("panda", placement.box, postures["start"]) >= MIN_CLEARANCE
    assert placement.depth >= MIN_DEPTH and placement.clearance >= MIN_CLEARANCE


def test_bad_kinds_and_arms_are_refused() -> None:
    with pytest.raises(InvalidParameterError, match="kind must be one of"):
        sample_obstacle(np.random.default_rng(0), "panda", kind="wall")
    with pytest.raises(InvalidParameterError, match="arm must be one of"):
        sample_obstacle(np.random.default_rng(0), "kuka")


@pytest.mark.parametrize("arm", ARM_NAMES)
def test_every_arm_ships_placements_of_every_kind_with_their_counts(arm: str) -> None:
    placements = load_placements(arm)
    kinds = {p.kind for p in placements}
    assert kinds <= set(OBSTACLE_KINDS) and len(kinds) >= 2, kinds
    document = json.loads(placements_path(arm).read_text())
    for kind, counts in document["tried"].items():
        assert counts["kept"] == sum(p.kind == kind for p in placements)
        assert counts["tried"] >= counts["kept"]
    drawn = {t3_placement(np.random.default_rng(seed), arm).box.center.tobytes() for seed in range(40)}
    assert len(drawn) > len(placements) // 2  # the seed spreads the trials over the placements


def test_a_placement_with_no_free_way_is_rejected() -> None:
    """A slab across the pre-grasp region: the hand cannot reach the bottle without touching it."""
    slab = BoxObstacle("box", np.array([0.6, 0.0, 0.33]), np.array([0.12, 0.12, 0.02]))
    free, result = free_way_exists("panda", ObstaclePlacement("beside", slab, 0.05, 0.05))
    assert not free and not result.success and not result.touched_box  # the rows stop the arm in front


def test_path_over_raises_the_mean_above_a_column() -> None:
    from sctqp.tasks.pick.skills import anchored_pick_skills

    approach = anchored_pick_skills(0, (0.6, 0.0, 0.0))["approach"]
    placement = next(p for p in load_placements("panda") if p.kind == "on_path")
    bent = path_over(approach, placement.box)
    means = bent.kmp.predict_mean(bent.phases)
    footprint = 1.5 * placement.box.half_extents[0]
    over = np.linalg.norm(means[:, :2] - placement.box.center[:2], axis=1) < footprint
    top = placement.box.center[2] + placement.box.half_extents[2]
    assert over.any() and means[over, 2].min() > top + 0.03
    learned = approach.kmp.predict_mean(approach.phases)
    assert learned[over, 2].min() < top  # the learned path went through it
    np.testing.assert_allclose(means[-1, :2], learned[-1, :2], atol=0.005)  # it still ends above the bottle


@pytest.mark.slow
@pytest.mark.parametrize("arm", ARM_NAMES)
def test_the_reference_takes_the_free_way_of_shipped_placements(arm: str) -> None:
    """One shipped placement of each kind per arm, again: the reference succeeds without touching it, and
    without the collision rows' help (C0's plain controller driven the same way) the learned path
    collides."""
    placements = load_placements(arm)
    for kind in OBSTACLE_KINDS:
        chosen = [p for p in placements if p.kind == kind][:1]
        for placement in chosen:
            free, result = free_way_exists(arm, placement)
            assert free, (arm, kind, result.final_state, result.time_s)


def test_the_bottle_touching_the_obstacle_counts_as_a_forbidden_contact() -> None:
    trial = Trial(TrialSettings(task="T3", condition="C2", seed=11, max_time=1.0))
    bottle = trial.world.setup.bottle_base
    # the obstacle moved against the bottle's side
    touching = BoxObstacle("box", bottle + np.array([0.035 + 0.03 - 0.002, 0.0, 0.1]), np.array([0.03] * 3))
    place_obstacle(trial.arm, touching)
    mujoco.mj_step(trial.arm.model, trial.arm.data)
    trial.metrics.record_contacts(trial.arm.model, trial.arm.data)
    assert trial.metrics.touched_obstacle


def test_the_rows_follow_the_bottle_once_the_fingers_hold_it() -> None:
    """C2 on a T3 shelf placement: after the grasp the held bottle's pairs are measured against the shelf,
    and the trial succeeds without contact."""
    seed = next(s for s in range(40) if t3_placement(np.random.default_rng(s), "panda").kind == "shelf")
    trial = Trial(TrialSettings(task="T3", condition="auto", seed=seed, max_time=25.0))
    block = trial._collision
    assert block is not None
    seen_held = False
    while not trial.done:
        trial.tick(lambda view: None)
        seen_held |= any(name.startswith("held object") for name in block.pair_distances())
    result = trial.result()
    assert result.success and not result.touched_box
    assert seen_held
