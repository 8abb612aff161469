"""Reference distribution: validation, GMR conditioning maths, GMM/GMR fit on demonstrations."""

from __future__ import annotations

import numpy as np
import pytest

from sctqp.demos import DemonstrationSet, load_example_demonstrations
from sctqp.errors import InvalidDemonstrationError, InvalidParameterError
from sctqp.learning import (
    GaussianMixtureRegression,
    ReferenceDistribution,
    fit_gmm,
    fit_reference_distribution,
)
from sctqp.learning.reference import empirical_reference_distribution, select_phase_components


def _random_spd(rng: np.random.Generator, d: int) -> np.ndarray:
    a = rng.normal(size=(d, d))
    return a @ a.T + d * np.eye(d)


def test_single_component_gmr_is_gaussian_conditioning():
    rng = np.random.default_rng(0)
    cov = _random_spd(rng, 4)
    mean = rng.normal(size=4)
    gmr = GaussianMixtureRegression(np.array([1.0]), mean[None], cov[None])
    s = np.array([-1.0, 0.3, 2.0])
    m, c = gmr.condition(s)
    expected_c = cov[1:, 1:] - np.outer(cov[1:, 0], cov[0, 1:]) / cov[0, 0]
    for i, si in enumerate(s):
        np.testing.assert_allclose(m[i], mean[1:] + cov[1:, 0] / cov[0, 0] * (si - mean[0]), rtol=1e-12)
        np.testing.assert_allclose(c[i], expected_c, rtol=1e-12)


def test_vectorised_gmr_matches_mixture_moments_by_loop():
    rng = np.random.default_rng(1)
    k, d = 4, 3
    weights = rng.dirichlet(np.ones(k))
    means = rng.normal(size=(k, 1 + d))
    covs = np.array([_random_spd(rng, 1 + d) for _ in range(k)])
    gmr = GaussianMixtureRegression(weights, means, covs)
    s = np.linspace(-2.0, 2.0, 7)
    m, c = gmr.condition(s)
    for q, sq in enumerate(s):
        lik = weights * np.exp(-0.5 * (sq - means[:, 0]) ** 2 / covs[:, 0, 0]) / np.sqrt(covs[:, 0, 0])
        h = lik / lik.sum()
        mk = [means[j, 1:] + covs[j, 1:, 0] / covs[j, 0, 0] * (sq - means[j, 0]) for j in range(k)]
        ck = [covs[j, 1:, 1:] - np.outer(covs[j, 1:, 0], covs[j, 0, 1:]) / covs[j, 0, 0] for j in range(k)]
        mean = sum(h[j] * mk[j] for j in range(k))
        second = sum(h[j] * (ck[j] + np.outer(mk[j], mk[j])) for j in range(k))
        np.testing.assert_allclose(m[q], mean, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(c[q], second - np.outer(mean, mean), rtol=1e-9, atol=1e-12)


def _shrinking_demonstrations(n_demos: int) -> DemonstrationSet:
    """A known mean path plus per-demo offsets whose spread shrinks linearly to zero at the goal."""
    rng = np.random.default_rng(2)
    t = np.linspace(0.0, 4.0, 201)
    c = t / t[-1]
    base = np.stack([0.3 + 0.3 * c, 0.1 * np.sin(np.pi * c), 0.55 - 0.25 * c], axis=1)
    offsets = rng.normal(size=(n_demos, 3)) * np.array([0.05, 0.03, 0.02])
    return DemonstrationSet.from_arrays([base + (1.0 - c)[:, None] * o for o in offsets], times=[t] * n_demos)


def _sqrt_trace_ratio(ref: ReferenceDistribution, truth: ReferenceDistribution) -> np.ndarray:
    return np.sqrt(
        np.trace(ref.covariances, axis1=1, axis2=2) / np.trace(truth.covariances, axis1=1, axis2=2)
    )


def test_fit_recovers_mean_and_spread_of_known_demonstrations():
    demos = _shrinking_demonstrations(40)
    ref = fit_reference_distribution(demos, n_phases=21, rng=np.random.default_rng(0))
    assert ref.phases.shape == (21,) and ref.means.shape == (21, 3) and ref.covariances.shape == (21, 3, 3)
    np.testing.assert_allclose(ref.phases, np.linspace(0, 1, 21))
    _, resampled = demos.resample(21)
    # measured 0.04 mm (EM + BIC: 4 mm)
    np.testing.assert_allclose(ref.means, resampled.mean(axis=0), atol=5e-4)
    sd = np.sqrt(np.diagonal(ref.covariances, axis1=1, axis2=2))
    empirical = resampled.std(axis=0)
    # the spread is found wherever it is well above the 1 mm regularisation, and it vanishes at the goal
    # (sd there is the regularisation: 0.03-0.06 x the start's, EM + BIC gave 0.05-0.11 x)
    np.testing.assert_allclose(sd[:17], empirical[:17], rtol=0.15)
    assert np.all(sd[-1] < 0.08 * sd[0])


def test_phase_windowed_gmm_components_cover_consecutive_phase_windows():
    demos = load_example_demonstrations()
    k = 12
    gmr = fit_gmm(demos, n_components=k, rng=np.random.default_rng(0))
    assert gmr.weights.shape == (k,) and gmr.means.shape == (k, 4) and gmr.covariances.shape == (k, 4, 4)
    np.testing.assert_allclose(gmr.weights.sum(), 1.0)
    np.testing.assert_allclose(gmr.weights, 1.0 / k, rtol=0.2)  # equal-width windows on a uniform grid
    centres = (np.arange(k) + 0.5) / k
    # each component's phase mean sits in its own window, and its phase spread is a fraction of one window
    assert np.all(np.abs(gmr.means[:, 0] - centres) < 0.5 / k)
    assert np.all(np.sqrt(gmr.covariances[:, 0, 0]) < 1.0 / k)
    assert np.all(np.linalg.eigvalsh(gmr.covariances) > 0.0)
    # deterministic: the generator is not used by the phase segmentation
    again = fit_gmm(demos, n_components=k, rng=np.random.default_rng(123))
    np.testing.assert_array_equal(gmr.means, again.means)


@pytest.mark.slow
def test_reference_follows_the_per_phase_sample_covariance_of_the_bundled_demos():
    """Ratio of sqrt(trace) GMR / per-phase sample covariance (ddof 1) of the phase-resampled demos.

    Measured with the defaults: 0.92-1.38 over all phases, 1.07 at the goal, 0.92-0.96 on [0.3, 0.7]; the
    former scikit-learn EM + BIC reference gave 0.81-4.5 (4.5 at the goal, where the tube was 4x too wide).
    """
    demos = load_example_demonstrations()
    truth = empirical_reference_distribution(demos, n_phases=100)
    ref = fit_reference_distribution(demos, n_phases=100, rng=np.random.default_rng(0))
    np.testing.assert_allclose(ref.phases, truth.phases)
    ratio = _sqrt_trace_ratio(ref, truth)
    assert np.all((ratio > 1.0 / 1.5) & (ratio < 1.5)), ratio
    assert 0.85 < ratio[-1] < 1.25
    mid = (ref.phases >= 0.3) & (ref.phases <= 0.7)
    assert np.all((ratio[mid] > 0.85) & (ratio[mid] < 1.15))
    # the mean is the per-phase sample mean (measured 0.52 mm at most; EM + BIC: 8.0 mm)
    assert np.linalg.norm(ref.means - truth.means, axis=1).max() < 1.5e-3
    # the spread at the goal is millimetres while mid-way it is centimetres
    tr = np.trace(ref.covariances, axis1=1, axis2=2)
    assert np.sqrt(tr[-1]) < 6e-3 and tr[50] > 50.0 * tr[-1]
    # EM with a single component stretching over the fast approach overestimates the goal spread
    em = fit_reference_distribution(
        demos, n_phases=100, n_components=10, rng=np.random.default_rng(0), init="kmeans"
    )
    assert _sqrt_trace_ratio(em, truth)[-1] > 1.5 * ratio[-1]


@pytest.mark.slow
def test_component_count_by_leave_one_demo_out_is_not_fooled_by_sampling_density():
    # BIC on densely resampled demos prefers ever more components as the density grows; the held-out
    # demonstration score depends on the demonstrations, not on how finely each one is sampled
    demos = load_example_demonstrations()
    candidates = list(range(2, 31))
    chosen = {}
    for n_samples in (100, 200, 400):
        k, scores = select_phase_components(demos, candidates, n_samples=n_samples)
        assert scores.shape == (len(candidates),) and k == candidates[int(np.argmax(scores))]
        chosen[n_samples] = k
    # an interior optimum (measured 18, 19, 19): neither the fewest nor the most windows offered
    assert all(4 <= k <= 26 for k in chosen.values()), chosen
    assert max(chosen.values()) - min(chosen.values()) <= 4, chosen
    # coarse windows are clearly worse than the chosen ones
    _, scores = select_phase_components(demos, candidates)
    assert scores[0] < scores.max() - 100.0
    gmr = fit_gmm(demos, rng=np.random.default_rng(0))
    assert gmr.weights.size == chosen[100]


@pytest.mark.slow
def test_fit_on_example_with_capped_or_bic_components_yields_spd():
    demos = load_example_demonstrations()
    gmr = fit_gmm(demos, rng=np.random.default_rng(0), max_components=6)
    assert gmr.weights.size == 6  # the leave-one-out score still rises at 6 (optimum 18)
    bic = fit_gmm(demos, rng=np.random.default_rng(0), max_components=4, init="kmeans")
    assert 2 <= bic.weights.size <= 4
    np.testing.assert_allclose(bic.weights.sum(), 1.0)
    for init in ("phase", "kmeans"):
        ref = fit_reference_distribution(
            demos, n_phases=50, n_components=5, rng=np.random.default_rng(0), init=init
        )
        assert np.all(np.linalg.eigvalsh(ref.covariances) > 0.0)
        tr = np.trace(ref.covariances, axis1=1, axis2=2)
        assert tr[25] > 5.0 * tr[-1]  # wide in the middle, narrow at the goal


def test_few_demonstrations_use_a_fixed_number_of_windows():
    demos = DemonstrationSet(list(load_example_demonstrations())[:3])
    gmr = fit_gmm(demos, rng=np.random.default_rng(0))
    assert gmr.weights.size == 10
    ref = fit_reference_distribution(demos, rng=np.random.default_rng(0))
    assert np.all(np.linalg.eigvalsh(ref.covariances) > 0.0)
    with pytest.raises(InvalidParameterError, match="at least 4 demonstrations"):
        select_phase_components(demos, [2, 3])
    with pytest.raises(InvalidParameterError, match="candidates"):
        select_phase_components(load_example_demonstrations(), [])
    with pytest.raises(InvalidParameterError, match=r"candidates .* \[1, 33\]"):
        select_phase_components(load_example_demonstrations(), [2, 34])


def test_empirical_reference_is_the_per_phase_sample_moments():
    demos = load_example_demonstrations()
    truth = empirical_reference_distribution(demos, n_phases=30)
    grid, positions = demos.resample(30)
    np.testing.assert_allclose(truth.phases, grid)
    for q in (0, 11, 29):
        np.testing.assert_allclose(truth.means[q], positions[:, q].mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(truth.covariances[q], np.cov(positions[:, q].T), rtol=1e-10)


def test_fit_rejects_single_demonstration_and_bad_parameters():
    one = DemonstrationSet.from_arrays(
        [np.outer(np.linspace(0, 1, 10), [1, 1, 1])], rate=10.0, names=["solo"]
    )
    with pytest.raises(InvalidDemonstrationError, match="at least 2"):
        fit_reference_distribution(one, rng=np.random.default_rng(0))
    demos = load_example_demonstrations()
    with pytest.raises(InvalidParameterError, match="n_phases"):
        fit_reference_distribution(demos, n_phases=1, rng=np.random.default_rng(0))
    with pytest.raises(InvalidParameterError, match="n_components"):
        fit_reference_distribution(demos, n_components=0, rng=np.random.default_rng(0))
    with pytest.raises(InvalidParameterError, match=r"n_components must be an integer in \[1, 33\]"):
        fit_reference_distribution(demos, n_components=34, rng=np.random.default_rng(0))
    with pytest.raises(InvalidParameterError, match="init must be"):
        fit_reference_distribution(demos, rng=np.random.default_rng(0), init="random")  # type: ignore[arg-type]
    with pytest.raises(InvalidParameterError, match="max_components"):
        fit_gmm(demos, rng=np.random.default_rng(0), max_components=0)


@pytest.mark.parametrize(
    ("phases", "means", "covs", "needle"),
    [
        (np.zeros((2, 1)), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), r"shape \(N,\)"),
        (np.zeros(2), np.zeros((3, 3)), np.tile(np.eye(3), (2, 1, 1)), "means must have shape"),
        (np.zeros(2), np.zeros((2, 3)), np.tile(np.eye(2), (2, 1, 1)), "covariances must have shape"),
        (np.array([0.0, np.nan]), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), "phases must be finite"),
        (np.array([0.0, 1.5]), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), r"in \[0, 1\]"),
        (np.array([-1e300, 0.5]), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), r"in \[0, 1\]"),
        (np.array([0.6, 0.5]), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), "strictly increasing"),
        (np.array([0.5, 0.5]), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), "no duplicates"),
        (np.array(["0", "1"]), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), "real numbers"),
        (np.array([0.0, 1.0]), [[0, 0, 0], [0, 0]], np.tile(np.eye(3), (2, 1, 1)), "real numbers"),
        (np.array([0.0, 1.0]), np.zeros((2, 3)), np.zeros((2, 3, 3)), "positive definite"),
        (np.array([0.0, 1.0]), np.full((2, 3), 1e300), np.tile(np.eye(3), (2, 1, 1)), "magnitude"),
        (
            np.array([0.0, 1.0]),
            np.zeros((2, 3)),
            np.array([np.eye(3), np.diag([1.0, 1e-14, 1.0])]),
            "positive definite",
        ),
        (
            np.array([0.0, 1.0]),
            np.zeros((2, 3)),
            np.array([np.eye(3), [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]]),
            "symmetric",
        ),
        (
            np.array([0.0, 1.0]),
            np.zeros((2, 3)),
            np.array([np.eye(3), np.diag([1.0, 0.0, 1.0])]),
            "positive definite",
        ),
    ],
)
def test_reference_distribution_validation(phases, means, covs, needle):
    with pytest.raises(InvalidParameterError, match=needle):
        ReferenceDistribution(phases, means, covs)


@pytest.mark.slow
def test_default_skill_tube_holds_the_demonstrations_and_is_tight_at_the_goal():
    """Default Skill: >= 94 % of the raw demo samples between the end caps lie inside the 95 % tube.

    Measured 96.0 % (EM + BIC reference: 92.8 %); the tube's sqrt(trace) of the KMP covariance at the goal is
    4.0 mm (EM + BIC: 16.5 mm) against the demos' 3.7 mm.
    """
    from sctqp.skills import Skill

    demos = load_example_demonstrations()
    skill = Skill.learn(demos, rng=np.random.default_rng(0))
    points = np.concatenate([d.positions for d in demos])
    levels = skill.cylinder.levels(points)
    between_caps = np.isfinite(levels)
    assert between_caps.mean() > 0.8
    inside = skill.cylinder.contains(points[between_caps])
    assert inside.mean() >= 0.94, inside.mean()
    goal_spread = np.sqrt(np.trace(skill.kmp.predict_covariance([1.0])[0]))
    truth = empirical_reference_distribution(demos)
    assert goal_spread < 1.5 * np.sqrt(np.trace(truth.covariances[-1]))
