"""Generalized cylinder construction: section shapes, confidence radius, validation, mesh, builders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sctqp.cylinder import GeneralizedCylinder, chi_from_confidence
from sctqp.errors import InvalidDemonstrationError, InvalidParameterError


def helix_trajectory(n: int = 200):
    s = np.linspace(0.0, 1.0, n)
    w = 3.0 * s
    means = np.stack([0.3 * np.cos(w), 0.3 * np.sin(w), 0.2 * s], axis=1)
    derivative = np.stack([-0.9 * np.sin(w), 0.9 * np.cos(w), np.full_like(s, 0.2)], axis=1)
    return s, means, derivative


def random_spd(rng: np.random.Generator, n: int, scale: float = 0.03) -> np.ndarray:
    factor = rng.normal(size=(n, 3, 3)) * scale
    return factor @ factor.transpose(0, 2, 1) + (0.1 * scale) ** 2 * np.eye(3)


def schur_section(cov: np.ndarray, basis: np.ndarray, tangent: np.ndarray) -> np.ndarray:
    """Conditional covariance of the normal offset given zero tangential offset (independent of C^-1)."""
    rotation = np.column_stack([basis, tangent])
    local = rotation.T @ cov @ rotation
    return local[:2, :2] - np.outer(local[:2, 2], local[2, :2]) / local[2, 2]


def test_chi_is_the_two_dof_quantile_and_holds_the_confidence_of_the_section():
    assert chi_from_confidence(0.95) ** 2 == pytest.approx(5.991464547, rel=1e-9)
    rng = np.random.default_rng(1)
    s, means, _ = helix_trajectory(50)
    cyl = GeneralizedCylinder.from_trajectory(s, means, random_spd(rng, 50))
    assert cyl.confidence == pytest.approx(0.95)
    # samples of the conditional in-plane Gaussian N(0, S) fall inside the section 95 % of the time
    shape = cyl.shapes[20]
    samples = rng.multivariate_normal(np.zeros(2), shape, size=40000)
    levels = np.linalg.norm(samples @ cyl.whitenings[20].T, axis=1) / cyl.chi
    assert np.mean(levels <= 1.0) == pytest.approx(0.95, abs=0.005)


def test_chi_can_be_set_directly():
    s, means, _ = helix_trajectory(20)
    cov = np.tile(1e-4 * np.eye(3), (20, 1, 1))
    chi3 = math.sqrt(7.814727903)
    cyl = GeneralizedCylinder.from_trajectory(s, means, cov, chi=chi3)
    assert cyl.chi == chi3
    assert cyl.confidence == pytest.approx(1.0 - math.exp(-0.5 * chi3**2))
    wider = GeneralizedCylinder.from_trajectory(s, means, cov, confidence=0.99)
    assert wider.chi**2 == pytest.approx(9.210340372, rel=1e-9)


def test_isotropic_covariance_gives_circles_of_radius_chi_sigma():
    s, means, _ = helix_trajectory(100)
    sigma = 0.01 + 0.02 * s  # m
    cov = sigma[:, None, None] ** 2 * np.eye(3)
    cyl = GeneralizedCylinder.from_trajectory(s, means, cov)
    np.testing.assert_allclose(cyl.section_areas(), math.pi * cyl.chi**2 * sigma**2, rtol=1e-12)
    np.testing.assert_allclose(cyl.shapes, sigma[:, None, None] ** 2 * np.eye(2), atol=1e-15)
    rings = cyl.section_boundaries(24)
    radii = np.linalg.norm(rings - means[:, None, :], axis=2)
    np.testing.assert_allclose(radii, np.broadcast_to(cyl.chi * sigma[:, None], radii.shape), rtol=1e-12)
    # the rings lie in the normal planes
    offsets = np.einsum("nkj,nj->nk", rings - means[:, None, :], cyl.tangents)
    np.testing.assert_allclose(offsets, 0.0, atol=1e-14)


def test_correlated_covariance_section_is_the_slice_not_the_projection():
    rng = np.random.default_rng(4)
    s, means, derivative = helix_trajectory(60)
    cov = random_spd(rng, 60)
    cyl = GeneralizedCylinder.from_trajectory(s, means, cov, tangents=derivative)
    rings = cyl.section_boundaries(16)
    offsets = rings - means[:, None, :]
    mahalanobis = np.einsum("nki,nij,nkj->nk", offsets, np.linalg.inv(cov), offsets)
    np.testing.assert_allclose(mahalanobis, cyl.chi**2, rtol=1e-9)
    for i in (0, 17, 59):
        expected = schur_section(cov[i], cyl.bases[i], cyl.tangents[i])
        np.testing.assert_allclose(cyl.shapes[i], expected, rtol=1e-9, atol=1e-15)
    projection = np.einsum("nia,nij,njb->nab", cyl.bases, cov, cyl.bases)
    projection_area = math.pi * cyl.chi**2 * np.sqrt(np.linalg.det(projection))
    assert np.all(cyl.section_areas() <= projection_area * (1 + 1e-12))
    assert np.any(cyl.section_areas() < 0.95 * projection_area)  # the difference matters here


def test_whitening_squares_to_the_inverse_shape():
    rng = np.random.default_rng(5)
    s, means, _ = helix_trajectory(30)
    cyl = GeneralizedCylinder.from_trajectory(s, means, random_spd(rng, 30))
    w = cyl.whitenings
    np.testing.assert_allclose(
        w.transpose(0, 2, 1) @ w @ cyl.shapes, np.tile(np.eye(2), (30, 1, 1)), atol=1e-9
    )
    np.testing.assert_allclose(w[:, 1, 0], 0.0)


def test_straight_line_bases_do_not_flip():
    s = np.linspace(0.0, 1.0, 80)
    means = np.outer(s, [0.0, 0.0, -0.4]) + np.array([0.5, 0.0, 0.6])
    cov = np.tile(np.diag([1e-4, 4e-4, 1e-4]), (80, 1, 1))
    cyl = GeneralizedCylinder.from_trajectory(s, means, cov)
    np.testing.assert_allclose(cyl.tangents, np.tile([0.0, 0.0, -1.0], (80, 1)), atol=1e-12)
    np.testing.assert_allclose(cyl.bases, np.tile(cyl.bases[0], (80, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(cyl.shapes, np.tile(cyl.shapes[0], (80, 1, 1)), atol=1e-15)


def test_given_tangents_match_finite_differences_on_a_dense_grid():
    s, means, derivative = helix_trajectory(400)
    cov = np.tile(1e-4 * np.eye(3), (400, 1, 1))
    analytic = GeneralizedCylinder.from_trajectory(s, means, cov, tangents=derivative)
    numeric = GeneralizedCylinder.from_trajectory(s, means, cov)
    np.testing.assert_allclose(analytic.tangents, numeric.tangents, atol=1e-4)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda s, m, c: (s[:1], m[:1], c[:1]), "M >= 2"),
        (lambda s, m, c: (s, m[:, :2], c), "means must have shape"),
        (lambda s, m, c: (s, m, c[:, :2]), "covariances must have shape"),
        (lambda s, m, c: (s[::-1], m, c), "strictly increasing"),
        (lambda s, m, c: (np.where(np.arange(s.size) == 3, s[2], s), m, c), "strictly increasing"),
        (lambda s, m, c: (s, np.where(np.arange(s.size)[:, None] == 3, np.nan, m), c), "means must be"),
        (lambda s, m, c: (s, m, np.where((np.arange(s.size) == 4)[:, None, None], np.inf, c)), "finite"),
        (lambda s, m, c: (s, m, c - np.where(np.arange(s.size) == 5, 1.0, 0.0)[:, None, None] * np.eye(3)),
         "positive definite"),
        (lambda s, m, c: (s, m, c + np.where(np.arange(s.size) == 6, 1e-3, 0.0)[:, None, None]
                          * np.triu(np.ones((3, 3)), 1)), "symmetric"),
        (lambda s, m, c: (s, np.zeros_like(m), c), "does not move"),
    ],
)  # fmt: skip
def test_invalid_trajectories_raise_clear_errors(change, message):
    s, means, _ = helix_trajectory(10)
    cov = np.tile(1e-4 * np.eye(3), (10, 1, 1))
    with pytest.raises(InvalidParameterError, match=message):
        GeneralizedCylinder.from_trajectory(*change(s, means, cov))


@pytest.mark.parametrize(
    "kwargs", [{"confidence": 1.0}, {"confidence": 0.0}, {"chi": -1.0}, {"chi": math.nan}]
)
def test_invalid_radius_raises(kwargs):
    s, means, _ = helix_trajectory(10)
    cov = np.tile(1e-4 * np.eye(3), (10, 1, 1))
    with pytest.raises(InvalidParameterError):
        GeneralizedCylinder.from_trajectory(s, means, cov, **kwargs)


def test_wrong_tangent_shape_raises():
    s, means, derivative = helix_trajectory(10)
    cov = np.tile(1e-4 * np.eye(3), (10, 1, 1))
    with pytest.raises(InvalidParameterError, match="tangents must have shape"):
        GeneralizedCylinder.from_trajectory(s, means, cov, tangents=derivative[:5])


def test_fold_levels_of_a_circular_tube_are_radius_over_wall():
    """Neighbouring planes of a circle meet on its axis, at distance R from every centre."""
    n, radius = 100, 0.3
    angle = np.linspace(0.0, math.pi, n)
    means = np.stack([radius * np.cos(angle), radius * np.sin(angle), np.zeros(n)], axis=1)
    derivative = np.stack([-np.sin(angle), np.cos(angle), np.zeros(n)], axis=1)
    for sigma in (0.02, 0.2):
        cov = np.tile(sigma**2 * np.eye(3), (n, 1, 1))
        cyl = GeneralizedCylinder.from_trajectory(angle, means, cov, tangents=derivative)
        np.testing.assert_allclose(cyl.fold_levels(), radius / (cyl.chi * sigma), rtol=1e-9)
    straight = GeneralizedCylinder.from_trajectory(
        angle, np.outer(angle, [1.0, 0.0, 0.0]), np.tile(1e-4 * np.eye(3), (n, 1, 1))
    )
    assert np.all(np.isinf(straight.fold_levels()))


def test_tangent_baseline_smooths_short_wiggles():
    s = np.linspace(0.0, 1.0, 400)
    wiggle = 0.002 * np.sin(2 * math.pi * 20 * s)  # 2 mm ripples, 2.5 cm apart
    means = np.stack([0.5 * s, wiggle, np.zeros_like(s)], axis=1)
    cov = np.tile(1e-4 * np.eye(3), (400, 1, 1))
    raw = GeneralizedCylinder.from_trajectory(s, means, cov)
    period = np.linalg.norm(np.diff(means, axis=0), axis=1).sum() / 20  # arc length of one ripple
    smooth = GeneralizedCylinder.from_trajectory(s, means, cov, tangent_baseline=period)
    assert np.max(np.abs(raw.tangents[:, 1])) > 0.1  # the ripples tilt the planes by several degrees
    assert np.max(np.abs(smooth.tangents[20:-20, 1])) < 0.01  # one ripple period per chord: averaged out
    assert np.min(smooth.fold_levels()) > np.min(raw.fold_levels())
    with pytest.raises(InvalidParameterError, match="not both"):
        GeneralizedCylinder.from_trajectory(s, means, cov, tangents=means, tangent_baseline=0.01)
    with pytest.raises(InvalidParameterError, match="tangent_baseline"):
        GeneralizedCylinder.from_trajectory(s, means, cov, tangent_baseline=-1.0)


def mesh_signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def test_mesh_is_closed_outward_and_has_the_prism_volume():
    n, k, length, sigma = 30, 12, 0.5, 0.02
    s = np.linspace(0.0, 1.0, n)
    means = np.outer(s, [length, 0.0, 0.0])
    cyl = GeneralizedCylinder.from_trajectory(s, means, np.tile(sigma**2 * np.eye(3), (n, 1, 1)))
    vertices, faces = cyl.mesh(n_around=k)
    assert vertices.shape == (n * k + 2, 3)
    assert faces.shape == (2 * (n - 1) * k + 2 * k, 3)
    # every directed edge appears once and its reverse once: closed, consistently wound
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    directed = {tuple(e) for e in edges.tolist()}
    assert len(directed) == edges.shape[0]
    assert all((b, a) in directed for a, b in directed)
    radius = cyl.chi * sigma
    polygon_area = 0.5 * k * radius**2 * math.sin(2.0 * math.pi / k)
    assert mesh_signed_volume(vertices, faces) == pytest.approx(polygon_area * length, rel=1e-10)


def test_curved_mesh_volume_is_positive_and_close_to_area_times_length():
    s, means, _ = helix_trajectory(200)
    cyl = GeneralizedCylinder.from_trajectory(s, means, np.tile(1e-4 * np.eye(3), (200, 1, 1)))
    vertices, faces = cyl.mesh(64)
    arclength = np.linalg.norm(np.diff(means, axis=0), axis=1).sum()
    expected = math.pi * cyl.chi**2 * 1e-4 * arclength  # Pappus: exact for a tube of constant section
    assert mesh_signed_volume(vertices, faces) == pytest.approx(expected, rel=5e-3)


class ArrayDemos:
    """Duck-typed stand-in for DemonstrationSet: already phase-aligned demonstrations."""

    def __init__(self, curves):
        self.curves = curves  # callables phase -> (n, 3)

    def __len__(self) -> int:
        return len(self.curves)

    def resample(self, n_phases: int):
        phases = np.linspace(0.0, 1.0, n_phases)
        return phases, np.stack([curve(phases) for curve in self.curves])


def line_demo(offset):
    return lambda s: np.outer(s, [0.4, 0.0, 0.0]) + np.asarray(offset) * np.sin(math.pi * s)[:, None]


def test_from_demonstrations_uses_mean_and_sample_covariance_with_floor():
    offsets = [[0.0, 0.05, 0.0], [0.0, -0.05, 0.0], [0.0, 0.0, 0.03], [0.0, 0.0, -0.03]]
    demos = ArrayDemos([line_demo(o) for o in offsets])
    floor = 1e-6
    cyl = GeneralizedCylinder.from_demonstrations(demos, n_sections=101, variance_floor=floor)
    s = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(cyl.centers, np.outer(s, [0.4, 0.0, 0.0]), atol=1e-15)
    bump = np.sin(math.pi * s) ** 2
    var_y = 2 * 0.05**2 * bump / 3 + floor  # sample variance (ddof = 1) of +-0.05 sin, 0, 0
    var_z = 2 * 0.03**2 * bump / 3 + floor
    # the tangent is not exactly x where the demos bend, so compare areas on the flat middle
    expected_area = math.pi * cyl.chi**2 * np.sqrt(var_y * var_z)
    assert cyl.section_areas()[50] == pytest.approx(expected_area[50], rel=1e-9)
    assert cyl.section_areas()[0] == pytest.approx(math.pi * cyl.chi**2 * floor, rel=1e-6)


def test_from_demonstrations_needs_two_demos():
    with pytest.raises(InvalidDemonstrationError, match="at least 2"):
        GeneralizedCylinder.from_demonstrations(ArrayDemos([line_demo([0.0, 0.1, 0.0])]))
    with pytest.raises(InvalidParameterError, match="n_sections"):
        GeneralizedCylinder.from_demonstrations(ArrayDemos([line_demo([0, 0, 0])] * 2), n_sections=1)


class AnalyticKmp:
    """Duck-typed KMP contract: helix mean, correlated covariance, analytic derivative."""

    def predict(self, phases):
        s = np.asarray(phases)
        w = 3.0 * s
        mean = np.stack([0.3 * np.cos(w), 0.3 * np.sin(w), 0.2 * s], axis=1)
        base = np.array([[4.0, 1.0, 0.5], [1.0, 2.0, 0.3], [0.5, 0.3, 1.0]]) * 1e-4
        return mean, base[None] * (1.0 + s)[:, None, None]

    def predict_mean_derivative(self, phases):
        w = 3.0 * np.asarray(phases)
        return np.stack([-0.9 * np.sin(w), 0.9 * np.cos(w), np.full_like(w, 0.2)], axis=1)


def test_from_kmp_uses_the_analytic_derivative():
    kmp = AnalyticKmp()
    cyl = GeneralizedCylinder.from_kmp(kmp, n_sections=120, sampling="phase", tangent_baseline=None)
    phases = np.linspace(0.0, 1.0, 120)
    mean, cov = kmp.predict(phases)
    derivative = kmp.predict_mean_derivative(phases)
    np.testing.assert_allclose(cyl.tangents, derivative / np.linalg.norm(derivative, axis=1)[:, None])
    np.testing.assert_allclose(cyl.centers, mean)
    expected = schur_section(cov[60], cyl.bases[60], cyl.tangents[60])
    np.testing.assert_allclose(cyl.shapes[60], expected, rtol=1e-9)


def test_from_kmp_default_spaces_sections_in_arc_length_and_interpolates_the_covariance():
    kmp = AnalyticKmp()
    cyl = GeneralizedCylinder.from_kmp(kmp, n_sections=120)
    mean, cov = kmp.predict(cyl.phases)
    np.testing.assert_allclose(cyl.centers, mean, atol=1e-15)  # centres: the mean at their own phases
    assert cyl.phases[0] == 0.0 and cyl.phases[-1] == 1.0 and np.all(np.diff(cyl.phases) > 0.0)
    # the helix has constant speed, so arc-length spacing is (almost) uniform phase spacing
    np.testing.assert_allclose(cyl.phases, np.linspace(0.0, 1.0, 120), atol=1e-4)
    # chord tangents over a baseline much shorter than the helix radius: close to the analytic tangent
    derivative = kmp.predict_mean_derivative(cyl.phases)
    unit = derivative / np.linalg.norm(derivative, axis=1)[:, None]
    assert np.einsum("ij,ij->i", cyl.tangents, unit).min() > 0.99
    # sections: the Schur slice of the (here exactly linear in s) covariance
    expected = schur_section(cov[60], cyl.bases[60], cyl.tangents[60])
    np.testing.assert_allclose(cyl.shapes[60], expected, rtol=1e-9)
    with pytest.raises(InvalidParameterError, match="sampling"):
        GeneralizedCylinder.from_kmp(kmp, sampling="time")
    with pytest.raises(InvalidParameterError, match="tangent_baseline"):
        GeneralizedCylinder.from_kmp(kmp, tangent_baseline="wide")


class SlowEndsKmp:
    """Duck-typed KMP that starts and stops at rest (minimum-jerk progress) and wiggles by 3 mm.

    The straight 0.4 m directrix has wide sections (sigma 2 cm) and a sideways wiggle whose analytic tangent
    turns fastest exactly where the mean barely moves, like a GMR mean near recorded rest poses.
    """

    def predict(self, phases):
        return self.predict_mean(phases), self.predict_covariance(phases)

    def predict_mean(self, phases):
        s = np.asarray(phases, dtype=np.float64)
        progress = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
        wiggle = 0.003 * np.sin(40.0 * s)
        return np.stack([0.4 * progress, wiggle, 0.5 + 0.0 * s], axis=1)

    def predict_covariance(self, phases):
        s = np.asarray(phases, dtype=np.float64)
        return np.broadcast_to(np.eye(3) * 0.02**2, (s.size, 3, 3)).copy()

    def predict_mean_derivative(self, phases):
        s = np.asarray(phases, dtype=np.float64)
        dprogress = 30.0 * s**2 * (1.0 - s) ** 2
        return np.stack([0.4 * dprogress, 0.12 * np.cos(40.0 * s), 0.0 * s], axis=1)


def _turn_degrees(cyl: GeneralizedCylinder) -> np.ndarray:
    cosine = np.einsum("ij,ij->i", cyl.tangents[1:], cyl.tangents[:-1])
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


def test_from_kmp_keeps_a_slowly_starting_wiggling_directrix_regular():
    kmp = SlowEndsKmp()
    naive = GeneralizedCylinder.from_kmp(kmp, n_sections=200, sampling="phase", tangent_baseline=None)
    assert naive.fold_levels().min() < 0.1 and _turn_degrees(naive).max() > 30.0  # the failure it fixes
    regular = GeneralizedCylinder.from_kmp(kmp, n_sections=200)
    assert regular.fold_levels().min() >= 1.0
    assert _turn_degrees(regular).max() <= 15.0
    # few sections where the mean is (nearly) at rest: the first 1 % of the length takes > 5 % of the phase
    assert regular.phases[2] > 0.05
    # the tube still holds points along the line within a section radius
    line = np.stack([np.linspace(0.05, 0.35, 50), np.full(50, 0.02), np.full(50, 0.5)], axis=1)
    assert regular.contains(line).all()
