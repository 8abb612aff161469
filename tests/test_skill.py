"""Skill: KMP + cylinder, and the correction mode that deforms the cylinder through the null-space term."""

from __future__ import annotations

import numpy as np
import pytest

from sctqp.demos import load_example_demonstrations
from sctqp.errors import InvalidParameterError
from sctqp.skill import Skill


@pytest.fixture(scope="module")
def learned_skill() -> Skill:
    return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), n_sections=120)


def test_cylinder_follows_the_kmp_mean(learned_skill: Skill) -> None:
    mean = learned_skill.kmp.predict_mean(learned_skill.phases)
    np.testing.assert_allclose(learned_skill.cylinder.centers, mean, atol=1e-12)


def test_correction_moves_the_directrix_in_the_commanded_direction_and_keeps_the_covariance() -> None:
    skill = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), n_sections=120)
    covariance_before = skill.kmp.predict_covariance(skill.phases)
    s_hat = float(skill.phases[48])  # a section phase, about 0.4
    skill.begin_correction(s_hat)
    assert skill.correcting
    for _ in range(100):  # 1 s of full deflection along +z at 100 Hz
        skill.correct(np.array([0.0, 0.0, 1.0]), 0.01)
    skill.end_correction()
    assert not skill.correcting
    displacement = skill.directrix_displacement()
    at_hat = displacement[48]
    # eq. (2): the displacement at s_hat is P(s_hat, s_hat) alpha integral(u)
    projector = skill.kmp.correction_projector([s_hat], s_hat)[0]
    expected = projector @ (skill.kmp.correction_gain * np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(at_hat, expected, rtol=1e-6, atol=1e-9)
    assert at_hat[2] > 1e-3  # at least a millimetre up after 1 s
    assert abs(at_hat[2]) > 3 * max(abs(at_hat[0]), abs(at_hat[1]))
    # local: far from s_hat and at the goal (where the demonstrations agree) the directrix barely moves
    norms = np.linalg.norm(displacement, axis=1)
    assert norms[-1] < 0.05 * norms.max()
    np.testing.assert_allclose(skill.kmp.predict_covariance(skill.phases), covariance_before, atol=1e-15)


def test_section_velocity_is_the_centre_motion_of_the_last_step(learned_skill: Skill) -> None:
    skill = learned_skill
    skill.reset_corrections()
    skill.begin_correction(0.3)
    before = skill.cylinder.centers.copy()
    skill.correct(np.array([1.0, 0.0, 0.0]), 0.02)
    index = int(round(0.3 * (len(skill.phases) - 1)))
    expected = (skill.cylinder.centers[index] - before[index]) / 0.02
    np.testing.assert_allclose(skill.section_velocity(skill.phases[index], 0.02), expected, rtol=1e-9)
    skill.end_correction()
    restored = skill.reset_corrections()
    np.testing.assert_allclose(restored.centers, skill.original_cylinder.centers)


def test_bad_correction_inputs_raise(learned_skill: Skill) -> None:
    with pytest.raises(InvalidParameterError, match=r"\[0, 1\]"):
        learned_skill.begin_correction(1.5)
    with pytest.raises(InvalidParameterError, match="n_sections"):
        Skill(learned_skill.kmp, n_sections=1)
    with pytest.raises(InvalidParameterError, match="dt"):
        learned_skill.section_velocity(0.5, 0.0)
