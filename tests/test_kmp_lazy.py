"""KMP construction builds only the mean; the covariance and the correction gain are built on first use and
return the same bits whatever the order of the calls (construction, copies, via-points, queries)."""

from __future__ import annotations

import numpy as np
import pytest

from sctqp.demos import load_example_demonstrations
from sctqp.learning import KMP, ReferenceDistribution, fit_reference_distribution
from sctqp.learning import covariance as covariance_module
from sctqp.learning.system import FactoredSystem

GRID = np.linspace(0.0, 1.0, 77)
OPTIONS = [
    {},
    {"covariance_scale": 0.8},
    {"length_scale": 0.08, "covariance_length_scale": 0.08},  # one factor for the mean and the covariance
]


@pytest.fixture(scope="module")
def reference() -> ReferenceDistribution:
    demos = load_example_demonstrations()
    return fit_reference_distribution(demos, n_phases=60, rng=np.random.default_rng(0))


def _values(kmp: KMP) -> list[np.ndarray]:
    """Everything the KMP returns, in a fixed order."""
    mean, covariance = kmp.predict(GRID)
    return [
        kmp.predict_mean(GRID),
        kmp.predict_mean_derivative(GRID),
        kmp.predict_covariance(kmp.reference.phases),
        mean,
        covariance,
        kmp.covariance_reproduction_error(),
        np.array([kmp.covariance_scale, kmp.correction_gain, kmp.projector_norm_max]),
        kmp.correction_projector(GRID, 0.3),
        kmp.factor,
    ]


def _via_points(kmp: KMP) -> None:
    kmp.add_via_point(0.35, kmp.predict_mean(0.35)[0] + 0.01, 1e-5 * np.eye(3), tolerance=0.0)
    kmp.add_via_point(0.6, kmp.predict_mean(0.6)[0], 2e-5 * np.eye(3))  # replaces the nearest point
    kmp.add_via_point(0.8, kmp.predict_mean(0.8)[0], 1e-5 * np.eye(3), method="full", tolerance=0.0)


def _assert_same_bits(a: list[np.ndarray], b: list[np.ndarray]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.shape == y.shape and x.tobytes() == y.tobytes()


def test_construction_and_mean_build_only_the_mean_system(reference, monkeypatch):
    builds = []
    build = FactoredSystem.build.__func__

    def counting(cls, *args, **kwargs):
        builds.append(kwargs.get("dimension_major", False))
        return build(cls, *args, **kwargs)

    def no_inverse(self):
        raise AssertionError("the covariance's inverse factor was built")

    inverse = covariance_module.CovarianceOperator._build
    monkeypatch.setattr(FactoredSystem, "build", classmethod(counting))
    monkeypatch.setattr(covariance_module.CovarianceOperator, "_build", no_inverse)
    kmp = KMP(reference)
    kmp.predict_mean(GRID)
    kmp.predict_mean_derivative(GRID)
    kmp.start_correction(0.4, method="arc_bump")
    kmp.apply_correction_command(np.array([1.0, 0.0, 0.0]), 0.1)  # the bump's gain is correction_speed
    kmp.add_via_point(0.5, kmp.predict_mean(0.5)[0], 1e-5 * np.eye(3))
    assert builds == [False]  # the mean's factor, once; the via-point updated it
    monkeypatch.setattr(covariance_module.CovarianceOperator, "_build", inverse)
    assert np.all(np.isfinite(kmp.predict_covariance(GRID)))  # built now: two factorisations (+ leverage)
    assert builds == [False, True, False]


@pytest.mark.parametrize("options", OPTIONS)
def test_values_do_not_depend_on_when_the_covariance_is_built(reference, options):
    eager = KMP(reference, **options)
    eager.predict_covariance(GRID)
    assert eager.correction_gain > 0.0
    lazy = KMP(reference, **options)
    _assert_same_bits(_values(lazy), _values(eager))

    eager = KMP(reference, **options)
    eager.predict_covariance(GRID)
    assert eager.correction_gain > 0.0
    _via_points(eager)
    lazy = KMP(reference, **options)
    _via_points(lazy)  # the covariance's updates wait for its first use
    _assert_same_bits(_values(lazy), _values(eager))


@pytest.mark.parametrize("options", OPTIONS)
def test_copies_share_what_is_built_and_keep_their_own_cache(reference, options):
    first = KMP(reference, **options)
    fresh = first.copy()  # before anything is built
    _assert_same_bits(_values(first), _values(KMP(reference, **options)))
    late = first.copy()  # after
    _assert_same_bits(_values(fresh), _values(KMP(reference, **options)))
    _assert_same_bits(_values(late), _values(first))
    moved = KMP(reference, **options).copy()
    _via_points(moved)
    expected = KMP(reference, **options)
    expected.predict(GRID)
    _via_points(expected)
    _assert_same_bits(_values(moved), _values(expected))


def test_saved_cache_seed_is_the_construction_covariance(reference):
    """The first covariance query on the reference phases returns C(s_n) of the calibration itself."""
    kmp = KMP(reference)
    _, at_points = covariance_module.build_covariance(
        kmp._phases,
        kmp._covariances,
        None,
        length_scale=kmp.covariance_length_scale,
        regularization=kmp.covariance_regularization,
        scale=None,
    )
    np.testing.assert_array_equal(kmp.predict_covariance(reference.phases), at_points)
