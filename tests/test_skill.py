"""Skill: KMP + cylinder, the correction mode that deforms the cylinder through the null-space term, and the
optional orientation (learned from the demos' quaternions, moved by anchoring).

Also pins the regularity of the learned tube on the bundled demos (no folds, smoothly turning section
frames, demonstrations inside) so that it cannot silently regress.
"""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sctqp.control.protocols import OrientationReference
from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import DemonstrationSet, OrientationDemonstrationSet, load_example_demonstrations
from sctqp.errors import InvalidDemonstrationError, InvalidParameterError
from sctqp.learning.orientation import OrientationKMP, OrientationTrack
from sctqp.skills import Skill
from sctqp.templates import anchor_skill


@pytest.fixture(scope="module")
def learned_skill() -> Skill:
    return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), n_sections=120)


@pytest.fixture(scope="module")
def bundled_skill() -> Skill:
    """The configuration the brief measures: default 200 sections on the bundled demos."""
    return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))


def _frame_turn_degrees(cylinder: GeneralizedCylinder) -> np.ndarray:
    """(M - 1,) rotation angle between neighbouring section frames [t, e1, e2], degrees."""
    frames = np.concatenate([cylinder.tangents[:, :, None], cylinder.bases], axis=2)  # (M, 3, 3)
    relative = np.einsum("nji,njk->nik", frames[:-1], frames[1:])  # R_i^T R_{i+1}
    cosine = 0.5 * (np.trace(relative, axis1=1, axis2=2) - 1.0)
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


def test_cylinder_follows_the_kmp_mean(learned_skill: Skill) -> None:
    mean = learned_skill.kmp.predict_mean(learned_skill.phases)
    np.testing.assert_allclose(learned_skill.cylinder.centers, mean, atol=1e-12)
    phases = learned_skill.phases
    assert phases[0] == 0.0 and phases[-1] == 1.0 and np.all(np.diff(phases) > 0.0)


def test_skill_builds_the_from_kmp_cylinder(learned_skill: Skill) -> None:
    """One code path: the skill's cylinder is GeneralizedCylinder.from_kmp of its KMP."""
    direct = GeneralizedCylinder.from_kmp(learned_skill.kmp, n_sections=120)
    for name in ("phases", "centers", "tangents", "bases", "whitenings"):
        np.testing.assert_array_equal(getattr(learned_skill.cylinder, name), getattr(direct, name))


def test_sections_are_spaced_in_axial_arc_length_so_slow_ends_get_few(bundled_skill: Skill) -> None:
    cylinder = bundled_skill.cylinder
    # axial spacing: how far each section plane is ahead of the previous one along their mean normal
    axis = cylinder.tangents[:-1] + cylinder.tangents[1:]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    spacing = np.einsum("ij,ij->i", np.diff(cylinder.centers, axis=0), axis)
    # 98 % of the measure is axial arc length: the planes advance evenly (measured 1.38 .. 1.90 mm, the
    # shortest at the ends, relative spread 0.03) ...
    assert spacing.min() > 0.6 * spacing.mean() and spacing.std() < 0.06 * spacing.mean()
    assert np.ptp(spacing[1:-1]) < 0.2 * spacing.mean()
    # ... while the phase steps are far from uniform: the near-stationary start gets wide phase steps
    steps = np.diff(cylinder.phases)
    assert steps[0] > 2.0 / (cylinder.n_sections - 1) and steps.max() > 5.0 * steps.min()


def test_bundled_tube_does_not_fold_and_its_frames_turn_smoothly(bundled_skill: Skill) -> None:
    cylinder = bundled_skill.cylinder
    assert cylinder.fold_levels().min() >= 1.0
    assert _frame_turn_degrees(cylinder).max() <= 15.0


def test_bundled_tube_holds_the_demonstrations(bundled_skill: Skill) -> None:
    demos = load_example_demonstrations()
    points = np.concatenate([d.positions for d in demos])
    levels = bundled_skill.cylinder.levels(points)
    on_a_section = np.isfinite(levels)  # excludes samples behind the start cap or beyond the end cap
    # the tube spans the demonstrations' mean start to mean end; samples of demos that start behind the mean
    # start plane (their starts spread ~4 cm) are outside the span (measured 0.939)
    assert on_a_section.mean() > 0.92
    # a 95 % section ellipse: most samples inside (measured 0.960 with the phase-window GMR)
    assert (levels[on_a_section] <= 1.0).mean() > 0.94
    assert np.median(levels[on_a_section]) < 0.6


def test_covariance_reproduction_on_the_bundled_demos(bundled_skill: Skill) -> None:
    error = bundled_skill.kmp.covariance_reproduction_error()
    assert np.median(error) < 0.076 and error.max() < 0.46  # the figures before the regular-tube rework


def test_tube_stays_regular_after_a_correction(bundled_skill: Skill) -> None:
    skill = Skill(bundled_skill.kmp.copy())
    skill.begin_correction(0.5)
    for _ in range(35):  # 0.35 s of full deflection sideways: the directrix moves about 2 cm
        skill.correct(np.array([0.0, 1.0, 0.0]), 0.01)
    skill.end_correction()
    assert np.abs(skill.directrix_displacement()).max() > 0.015
    assert skill.cylinder.fold_levels().min() >= 1.0
    assert _frame_turn_degrees(skill.cylinder).max() <= 15.0


@pytest.mark.slow
def test_correction_moves_the_directrix_in_the_commanded_direction_and_keeps_the_covariance() -> None:
    skill = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), n_sections=120)
    grid = np.linspace(0.0, 1.0, 120)
    covariance_before = skill.kmp.predict_covariance(grid)
    s_hat = 0.4
    skill.begin_correction(s_hat, method="paper_eq2")
    assert skill.correcting
    applied = 0.0  # s of command applied (a step that would fold the tube is cut: last_step_report)
    for _ in range(100):  # 1 s of full deflection along +z at 100 Hz
        skill.correct(np.array([0.0, 0.0, 1.0]), 0.01)
        applied += skill.last_step_report.fraction * 0.01
        assert skill.cylinder.fold_levels().min() >= 1.0
    skill.end_correction()
    assert not skill.correcting
    assert applied > 0.2
    # eq. (2): the displacement at s_hat is P(s_hat, s_hat) alpha integral(u)
    at_hat = skill.kmp.predict_mean([s_hat])[0] - skill.kmp.predict_mean_without_corrections([s_hat])[0]
    projector = skill.kmp.correction_projector([s_hat], s_hat)[0]
    expected = projector @ (skill.kmp.correction_gain * applied * np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(at_hat, expected, rtol=1e-6, atol=1e-9)
    assert at_hat[2] > 1e-3  # at least a millimetre up after 1 s
    assert abs(at_hat[2]) > 3 * max(abs(at_hat[0]), abs(at_hat[1]))
    # the cylinder follows the deformed mean; its displacement is measured at its own section phases
    displacement = skill.directrix_displacement()
    np.testing.assert_allclose(
        skill.cylinder.centers - displacement, skill.kmp.predict_mean_without_corrections(skill.phases)
    )
    # local: far from s_hat and at the goal (where the demonstrations agree) the directrix barely moves
    norms = np.linalg.norm(displacement, axis=1)
    assert norms[-1] < 0.05 * norms.max()
    np.testing.assert_allclose(skill.kmp.predict_covariance(grid), covariance_before, atol=1e-15)


def test_section_velocity_is_the_mean_motion_of_the_last_step(learned_skill: Skill) -> None:
    skill = learned_skill
    skill.reset_corrections()
    np.testing.assert_array_equal(skill.section_velocity(0.3, 0.02), np.zeros(3))
    skill.begin_correction(0.3, method="paper_eq2")
    probe = np.array([0.25, 0.3, 0.6])
    before = skill.kmp.predict_mean(probe)
    skill.correct(np.array([1.0, 0.0, 0.0]), 0.02)
    expected = (skill.kmp.predict_mean(probe) - before) / 0.02
    for k, s in enumerate(probe):
        np.testing.assert_allclose(skill.section_velocity(float(s), 0.02), expected[k], rtol=1e-9, atol=1e-12)
    assert np.linalg.norm(expected[1]) > 0.1 * skill.kmp.correction_speed  # a real motion, not ~0
    skill.end_correction()
    restored = skill.reset_corrections()
    np.testing.assert_allclose(restored.centers, skill.original_cylinder.centers)
    np.testing.assert_array_equal(skill.section_velocity(0.3, 0.02), np.zeros(3))


def test_bad_correction_inputs_raise(learned_skill: Skill) -> None:
    with pytest.raises(InvalidParameterError, match=r"\[0, 1\]"):
        learned_skill.begin_correction(1.5)
    with pytest.raises(InvalidParameterError, match="n_sections"):
        Skill(learned_skill.kmp, n_sections=1)
    with pytest.raises(InvalidParameterError, match="dt"):
        learned_skill.section_velocity(0.5, 0.0)


def test_skill_correct_clips_and_rejects_without_changing_the_skill(learned_skill: Skill) -> None:
    skill = Skill(learned_skill.kmp.copy(), n_sections=120)
    skill.begin_correction(0.4)
    skill.correct([0.0, 1.0, 0.0], 0.05)
    grid = np.linspace(0.0, 1.0, 57)
    before, cylinder = skill.kmp.predict_mean(grid), skill.cylinder
    for command, dt in [
        ("abc", 0.01),
        ({"x": 1}, 0.01),
        (["1", "0", "0"], 0.01),
        ([True, False, False], 0.01),
        ([1.0 + 2j, 0.0, 0.0], 0.01),
        ([np.nan, 0.0, 0.0], 0.01),
        ([1.0, 0.0], 0.01),
        ([1.0, 0.0, 0.0], 1e300),
        ([1.0, 0.0, 0.0], np.inf),
        ([1.0, 0.0, 0.0], -1.0),
    ]:
        with pytest.raises(InvalidParameterError):
            skill.correct(command, dt)
        np.testing.assert_array_equal(skill.kmp.predict_mean(grid), before)
        assert skill.cylinder is cylinder
    # a huge command is clipped: the same as a full deflection
    clipped = Skill(skill.kmp.copy(), n_sections=120)
    skill.correct([1e300, 0.0, 0.0], 1.0)
    clipped.correct([1.0, 0.0, 0.0], 1.0)
    np.testing.assert_array_equal(skill.kmp.predict_mean(grid), clipped.kmp.predict_mean(grid))
    assert np.all(np.isfinite(skill.cylinder.centers))
    assert np.abs(skill.kmp.predict_mean(grid) - before).max() < 2.0 * skill.kmp.correction_speed


def test_skill_boundaries(learned_skill: Skill) -> None:
    with pytest.raises(InvalidParameterError, match="n_phases"):
        Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), n_phases=3000)
    with pytest.raises(InvalidParameterError, match="confidence"):
        Skill(learned_skill.kmp, confidence=1.5)
    with pytest.raises(InvalidParameterError, match="n_sections"):
        Skill(learned_skill.kmp, n_sections=10**9)
    with pytest.raises(InvalidParameterError, match="KMP"):
        Skill("kmp")  # type: ignore[arg-type]
    with pytest.raises(InvalidParameterError, match="correction phase"):
        learned_skill.begin_correction("abc")  # type: ignore[arg-type]
    with pytest.raises(InvalidParameterError, match="phase"):
        learned_skill.section_velocity("abc", 0.01)  # type: ignore[arg-type]
    assert not learned_skill.correcting


# ---------------------------------------------------------------- orientation
def _pick(skill: str) -> tuple[DemonstrationSet, OrientationDemonstrationSet]:
    data = resources.files("sctqp.tasks.pick") / "data"
    return (
        DemonstrationSet.load_csv(str(data / f"pick_{skill}.csv")),
        OrientationDemonstrationSet.load_csv(str(data / f"pick_{skill}_orientations.csv")),
    )


@pytest.fixture(scope="module")
def oriented_skill() -> Skill:
    positions, orientations = _pick("lift")
    return Skill.learn(positions, orientations=orientations, rng=np.random.default_rng(0), name="lift")


def test_learned_skill_carries_the_orientation(oriented_skill: Skill) -> None:
    _, orientations = _pick("lift")
    model = OrientationKMP.fit(orientations, rng=np.random.default_rng(0))
    track = oriented_skill.orientation
    assert isinstance(track, OrientationTrack) and isinstance(track, OrientationReference)
    assert isinstance(oriented_skill.orientation_model, OrientationKMP)
    np.testing.assert_array_equal(
        oriented_skill.orientation_model.predict_mean(track.phases), track.quaternions
    )
    np.testing.assert_array_equal(model.predict_mean(track.phases), track.quaternions)
    np.testing.assert_array_equal(
        track.half_angles, model.half_angles(track.phases, oriented_skill.confidence)
    )
    assert "with orientation" in repr(oriented_skill)
    # a lower confidence gives a narrower cone where it is not clipped
    narrow = Skill(
        oriented_skill.kmp, confidence=0.5, orientation=oriented_skill.orientation_model
    ).orientation
    assert narrow is not None and np.all(narrow.half_angles <= track.half_angles)
    assert np.any(narrow.half_angles < track.half_angles)
    plain = Skill(oriented_skill.kmp)
    assert plain.orientation is None and plain.orientation_model is None


def test_anchoring_moves_the_orientation(oriented_skill: Skill) -> None:
    rotation = Rotation.from_euler("z", -50.0, degrees=True).as_matrix()
    anchored = anchor_skill(oriented_skill, rotation, np.array([0.4, 0.1, 0.0]))
    assert oriented_skill.orientation is not None and anchored.orientation is not None
    a, b = np.empty((3, 3)), np.empty((3, 3))
    for phase in np.linspace(0.0, 1.0, 23):
        half = oriented_skill.orientation.orientation_at(phase, a)
        np.testing.assert_allclose(anchored.orientation.orientation_at(phase, b), half, rtol=1e-9)
        np.testing.assert_allclose(b, rotation @ a, atol=1e-12)
    assert anchor_skill(Skill(oriented_skill.kmp), rotation, np.zeros(3)).orientation is None


def test_orientation_demos_must_match_the_position_demos() -> None:
    positions, orientations = _pick("lift")
    _, other = _pick("descend")
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidDemonstrationError, match="orientations: 7 orientation demonstration"):
        Skill.learn(positions, orientations=orientations[:7], rng=rng)
    with pytest.raises(InvalidDemonstrationError, match="same clock"):
        Skill.learn(positions, orientations=other, rng=rng)
    with pytest.raises(InvalidParameterError, match="orientations must be an OrientationDemonstrationSet"):
        Skill.learn(positions, orientations=list(orientations), rng=rng)  # type: ignore[arg-type]
    with pytest.raises(InvalidParameterError, match="demos must be a DemonstrationSet"):
        Skill.learn(list(positions), orientations=orientations, rng=rng)  # type: ignore[arg-type]
    with pytest.raises(InvalidParameterError, match="orientation must be an OrientationKMP"):
        Skill(Skill.learn(positions, rng=rng).kmp, orientation=orientations)  # type: ignore[arg-type]
