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


def test_fit_recovers_mean_and_spread_of_known_demonstrations():
    # demos: a known mean path plus per-demo offsets whose spread shrinks linearly to the goal
    rng = np.random.default_rng(2)
    n_demos, t = 40, np.linspace(0.0, 4.0, 201)
    c = t / t[-1]
    base = np.stack([0.3 + 0.3 * c, 0.1 * np.sin(np.pi * c), 0.55 - 0.25 * c], axis=1)
    sigma = np.array([0.05, 0.03, 0.02])
    offsets = rng.normal(size=(n_demos, 3)) * sigma
    positions = [base + (1.0 - c)[:, None] * o for o in offsets]
    demos = DemonstrationSet.from_arrays(positions, times=[t] * n_demos)
    ref = fit_reference_distribution(demos, n_phases=21, rng=np.random.default_rng(0))
    assert ref.phases.shape == (21,) and ref.means.shape == (21, 3) and ref.covariances.shape == (21, 3, 3)
    np.testing.assert_allclose(ref.phases, np.linspace(0, 1, 21))
    _, resampled = demos.resample(21)
    np.testing.assert_allclose(ref.means, resampled.mean(axis=0), atol=0.006)
    sd = np.sqrt(np.diagonal(ref.covariances, axis1=1, axis2=2))
    empirical = resampled.std(axis=0)
    # the spread at the start is found, and it shrinks towards the goal
    np.testing.assert_allclose(sd[0], empirical[0], rtol=0.3)
    assert np.all(sd[-1] < 0.3 * sd[0])


def test_fit_on_example_chooses_components_by_bic_and_yields_spd():
    demos = load_example_demonstrations()
    gmr = fit_gmm(demos, rng=np.random.default_rng(0), max_components=6)
    assert 2 <= gmr.weights.size <= 6
    np.testing.assert_allclose(gmr.weights.sum(), 1.0)
    ref = fit_reference_distribution(demos, n_phases=50, n_components=5, rng=np.random.default_rng(0))
    assert np.all(np.linalg.eigvalsh(ref.covariances) > 0.0)
    # wide in the middle, narrow at the goal
    tr = np.trace(ref.covariances, axis1=1, axis2=2)
    assert tr[25] > 20.0 * tr[-1]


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


@pytest.mark.parametrize(
    ("phases", "means", "covs", "needle"),
    [
        (np.zeros((2, 1)), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), r"shape \(N,\)"),
        (np.zeros(2), np.zeros((3, 3)), np.tile(np.eye(3), (2, 1, 1)), "means must have shape"),
        (np.zeros(2), np.zeros((2, 3)), np.tile(np.eye(2), (2, 1, 1)), "covariances must have shape"),
        (np.array([0.0, np.nan]), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), "phases contain NaN"),
        (
            np.zeros(2),
            np.zeros((2, 3)),
            np.array([np.eye(3), [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]]),
            "symmetric",
        ),
        (np.zeros(2), np.zeros((2, 3)), np.array([np.eye(3), np.diag([1.0, 0.0, 1.0])]), "positive definite"),
    ],
)
def test_reference_distribution_validation(phases, means, covs, needle):
    with pytest.raises(InvalidParameterError, match=needle):
        ReferenceDistribution(phases, means, covs)
