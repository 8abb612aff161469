"""The pick's skills: learned from the demonstrations recorded in the scene (object frame), the manual
fallback's wide tube, and the skills anchored at a perceived bottle.

The demonstrations ship as ``sctqp/tasks/pick/data/pick_{skill}.csv`` (positions, object frame) and
``pick_{skill}_orientations.csv`` (the hand's orientation); experiments/record_demonstrations.py regenerates
them.
"""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

import numpy as np

from sctqp.demos import DemonstrationSet, OrientationDemonstrationSet
from sctqp.errors import InvalidParameterError
from sctqp.learning import KMP, OrientationKMP, ReferenceDistribution
from sctqp.learning.threads import with_one_blas_thread
from sctqp.skills import Skill
from sctqp.templates import anchor_skill

__all__ = [
    "MANUAL_TUBE_SIGMA",
    "PICK_FRAME",
    "PICK_SKILLS",
    "anchored_pick_skills",
    "fresh_skills",
    "load_pick_demonstrations",
    "load_pick_orientations",
    "manual_skill",
    "pick_data_path",
    "pick_skills",
]

PICK_SKILLS = ("approach", "descend", "lift")
#: The frame of the pick's demonstrations and learned skills (origin at the bottle's base centre, world axes:
#: :func:`sctqp.tasks.pick.objects.nominal_object_frames`).
PICK_FRAME = "bottle"
#: Standard deviation (m) of the manual fallback's tube (its sections are metres wide).
MANUAL_TUBE_SIGMA = 2.5


def pick_data_path(name: str) -> Path:
    """The path of the shipped pick data file ``name`` (e.g. "pick_lift.csv")."""
    return Path(str(resources.files("sctqp.tasks.pick") / "data" / name))


def load_pick_demonstrations(skill: str) -> DemonstrationSet:
    """The recorded demonstrations of ``skill`` ("approach", "descend", "lift"), object frame, m."""
    if skill not in PICK_SKILLS:
        raise InvalidParameterError(f"skill must be one of {PICK_SKILLS}, got {skill!r}")
    return DemonstrationSet.load_csv(str(pick_data_path(f"pick_{skill}.csv")))


def load_pick_orientations(skill: str) -> OrientationDemonstrationSet:
    """The hand orientations of the recorded demonstrations of ``skill``, object frame (the recording's
    bottle stands at yaw 0, so world = object axes)."""
    if skill not in PICK_SKILLS:
        raise InvalidParameterError(f"skill must be one of {PICK_SKILLS}, got {skill!r}")
    return OrientationDemonstrationSet.load_csv(str(pick_data_path(f"pick_{skill}_orientations.csv")))


def learn_pick_skills(rng: np.random.Generator, names: tuple[str, ...] = PICK_SKILLS) -> dict[str, Skill]:
    """The pick skills ``names`` learned from the recorded demonstrations with ``rng`` (object frame: their
    :attr:`Skill.frame` is "bottle")."""
    return {
        name: Skill.learn(load_pick_demonstrations(name), rng=rng, name=name, frame=PICK_FRAME)
        for name in names
    }


@functools.lru_cache(maxsize=4)
@with_one_blas_thread
def pick_skills(seed: int = 0, *, with_orientation: bool = False) -> dict[str, Skill]:
    """The pick skills learned from the recorded demonstrations (seeded by ``seed``), in the object frame
    (origin at the bottle's base centre, world axes); cached per seed: anchor them, do not correct them.
    Learned with one BLAS thread, so the cache does not depend on who asked first.

    ``with_orientation``: the skills also carry the hand's orientation (an OrientationKMP per skill, learned
    with its own generator seeded by ``seed``, so the position parts equal those without it).
    """
    skills = learn_pick_skills(np.random.default_rng(seed))
    if not with_orientation:
        return skills
    rng = np.random.default_rng([seed, 1])
    return {
        name: Skill(
            skill.kmp,
            n_sections=skill.n_sections,
            confidence=skill.confidence,
            name=name,
            orientation=OrientationKMP.fit(load_pick_orientations(name), rng=rng),
            frame=skill.frame,
        )
        for name, skill in skills.items()
    }


@functools.lru_cache(maxsize=64)
@with_one_blas_thread
def anchored_pick_skills(
    skill_seed: int, base: tuple[float, float, float], with_orientation: bool = False
) -> dict[str, Skill]:
    """The pick skills anchored at a bottle base (3,) m, cached (T1 and repeated poses anchor once): share
    them read-only, or take :func:`fresh_skills` to correct them."""
    return {
        name: anchor_skill(skill, np.eye(3), np.asarray(base))
        for name, skill in pick_skills(skill_seed, with_orientation=with_orientation).items()
    }


@with_one_blas_thread
def fresh_skills(skills: dict[str, Skill]) -> dict[str, Skill]:
    """New skills on copies of the KMPs of ``skills``: a correction changes only the copies."""
    return {
        name: Skill(
            skill.kmp.copy(),
            n_sections=skill.n_sections,
            confidence=skill.confidence,
            name=name,
            orientation=skill.orientation_model,
            frame=skill.frame,
        )
        for name, skill in skills.items()
    }


def manual_skill() -> Skill:
    """The manual fallback's skill: a vertical tube about 5 m wide through the workspace (it never
    constrains the arm; the controller keeps its joint limits and speed bound)."""
    return _manual_skill()


@functools.lru_cache(maxsize=1)
def _manual_skill() -> Skill:
    phases = np.linspace(0.0, 1.0, 11)
    centres = np.column_stack([np.full(11, 0.4), np.zeros(11), np.linspace(-2.0, 3.0, 11)])
    covariances = np.repeat((MANUAL_TUBE_SIGMA**2 * np.eye(3))[None], 11, axis=0)
    kmp = KMP(ReferenceDistribution(phases, centres, covariances), covariance_scale=1.0)
    return Skill(kmp, n_sections=11, name="manual")
