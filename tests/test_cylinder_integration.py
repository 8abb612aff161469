"""Cylinders from the real DemonstrationSet and KMP (sctqp.demos, sctqp.learning)."""

from __future__ import annotations

import numpy as np
import pytest

from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import DemonstrationSet, make_approach_demonstrations
from sctqp.errors import InvalidDemonstrationError
from sctqp.learning import KMP


@pytest.fixture(scope="module")
def demos() -> DemonstrationSet:
    return make_approach_demonstrations(8, rng=np.random.default_rng(0))


@pytest.fixture(scope="module")
def kmp(demos) -> KMP:
    return KMP.fit(demos, n_phases=60, rng=np.random.default_rng(1))


def test_raw_data_cylinder_contains_the_demonstrations(demos):
    cyl = GeneralizedCylinder.from_demonstrations(demos, n_sections=200)
    _, positions = demos.resample(200)
    np.testing.assert_allclose(cyl.centers, positions.mean(axis=0))
    # 8 demos, a 95 % section: nearly every demonstrated point is inside
    assert cyl.contains(positions.reshape(-1, 3)).mean() > 0.95
    # the demos agree at the goal and vary mid-way: the section shrinks towards the end
    areas = cyl.section_areas()
    assert areas[-1] < 0.05 * areas[60]


def test_raw_data_cylinder_rejects_a_single_demonstration(demos):
    with pytest.raises(InvalidDemonstrationError):
        GeneralizedCylinder.from_demonstrations(demos[:1])


def test_kmp_cylinder_follows_the_kmp_and_holds_the_demonstrations(kmp, demos):
    cyl = GeneralizedCylinder.from_kmp(kmp, n_sections=200, sampling="phase", tangent_baseline=None)
    phases = np.linspace(0.0, 1.0, 200)
    np.testing.assert_allclose(cyl.centers, kmp.predict_mean(phases))
    derivative = kmp.predict_mean_derivative(phases)
    np.testing.assert_allclose(cyl.tangents, derivative / np.linalg.norm(derivative, axis=1, keepdims=True))
    _, positions = demos.resample(200)
    assert cyl.contains(positions.reshape(-1, 3)).mean() > 0.9
    assert cyl.section_areas()[-1] < 0.05 * cyl.section_areas().max()
    regular = GeneralizedCylinder.from_kmp(kmp, n_sections=200)  # the default, regular construction
    np.testing.assert_allclose(regular.centers, kmp.predict_mean(regular.phases))
    # its end planes are normal to the chord direction there, so demo samples at rest behind the mean's
    # start point lie beyond the start cap (measured 11.6 %); of the others nearly all are inside
    levels = regular.levels(positions.reshape(-1, 3))
    on_a_section = np.isfinite(levels)
    assert on_a_section.mean() > 0.85 and (levels[on_a_section] <= 1.0).mean() > 0.97
    assert regular.fold_levels().min() >= 1.0 > cyl.fold_levels().min()  # analytic tangents fold here


def test_walking_along_the_kmp_cylinder_with_hints_tracks_the_phase(kmp):
    cyl = GeneralizedCylinder.from_kmp(kmp, n_sections=200)
    phases = np.linspace(0.0, 1.0, 1000)
    path = kmp.predict_mean(phases) + 0.005 * np.array([0.0, 1.0, 0.0])
    hint = None
    found = []
    for p in path:
        q = cyl.locate(p, hint)
        assert abs((p - q.center) @ q.tangent) < 1e-9  # the section plane holds the point
        hint = q.phase
        found.append(q.phase)
    found = np.array(found)
    # the learned mean barely moves near s = 0 and s = 1 (the demos start and stop at rest) so planes
    # cross there; with hints the located phase still moves continuously and tracks the path mid-way
    assert np.max(np.abs(np.diff(found))) < 0.03
    middle = (phases > 0.3) & (phases < 0.8)
    assert np.max(np.abs(found - phases)[middle]) < 0.01
    assert found[-1] > 0.95


def test_kmp_correction_moves_the_cylinder_and_keeps_its_freedom(kmp):
    before = GeneralizedCylinder.from_kmp(kmp, n_sections=200, sampling="phase")
    kmp.clear_corrections()
    kmp.start_correction(0.4)
    try:
        for _ in range(100):
            kmp.apply_correction_command([0.0, 1.0, 0.0], 0.01)
        after = GeneralizedCylinder.from_kmp(kmp, n_sections=200, sampling="phase")
    finally:
        kmp.clear_corrections()
    moved = after.centers[80, 1] - before.centers[80, 1]
    assert moved > 0.005  # the directrix follows the command (+y) where it acted
    assert abs(after.centers[0, 1] - before.centers[0, 1]) < 0.01 * moved  # not at the start
    assert abs(after.centers[-1, 1] - before.centers[-1, 1]) < 0.01 * moved  # nor at the goal
    # NS-KMP keeps the covariance: the section areas change only through the tilt of the section planes
    change = np.abs(after.section_areas() / before.section_areas() - 1.0)
    assert np.median(change) < 0.02
