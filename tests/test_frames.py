"""Rotation-minimising frames: orthonormality, no twist, no flips, agreement with the sequential algorithm."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sctqp.cylinder import (
    arc_length_phases,
    chord_tangents,
    estimate_tangents,
    rotation_minimising_frames,
    unit_tangents,
)
from sctqp.errors import InvalidParameterError


def sequential_double_reflection(points: np.ndarray, tangents: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """Wang et al. (2008) Algorithm 1, written as the textbook loop (independent reference)."""
    r = [np.asarray(r0, dtype=float)]
    for i in range(points.shape[0] - 1):
        v1 = points[i + 1] - points[i]
        c1 = v1 @ v1
        r_l = r[i] - (2.0 / c1) * (v1 @ r[i]) * v1
        t_l = tangents[i] - (2.0 / c1) * (v1 @ tangents[i]) * v1
        v2 = tangents[i + 1] - t_l
        c2 = v2 @ v2
        r.append(r_l - (2.0 / c2) * (v2 @ r_l) * v2)
    return np.array(r)


def helix(n: int, radius: float = 0.2, pitch: float = 0.05, turns: float = 1.5):
    """Helix x = (r cos w, r sin w, c w), w in [0, 2 pi turns]; returns phases, points, unit tangents, c."""
    w = np.linspace(0.0, 2.0 * math.pi * turns, n)
    c = pitch / (2.0 * math.pi)
    points = np.stack([radius * np.cos(w), radius * np.sin(w), c * w], axis=1)
    derivative = np.stack([-radius * np.sin(w), radius * np.cos(w), np.full_like(w, c)], axis=1)
    return w, points, derivative / np.linalg.norm(derivative, axis=1, keepdims=True), c


def assert_orthonormal_frames(e1: np.ndarray, e2: np.ndarray, t: np.ndarray) -> None:
    for u, v in ((e1, e1), (e2, e2)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", u, v), 1.0, atol=1e-12)
    for u, v in ((e1, e2), (e1, t), (e2, t)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", u, v), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(t, e1), e2, atol=1e-12)  # right-handed (e1, e2, t)


def test_straight_line_frames_are_constant():
    direction = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    s = np.linspace(0.0, 1.0, 50)
    points = 0.3 * s[:, None] * direction
    t = np.tile(direction, (50, 1))
    e1, e2 = rotation_minimising_frames(points, t)
    assert_orthonormal_frames(e1, e2, t)
    np.testing.assert_allclose(e1, np.tile(e1[0], (50, 1)), atol=1e-13)
    np.testing.assert_allclose(e2, np.tile(e2[0], (50, 1)), atol=1e-13)


def test_helix_frame_has_no_twist_and_matches_bishop_rotation():
    """RMF: the normal rotates relative to the Frenet normal at minus the torsion per arc length."""
    radius, pitch = 0.2, 0.05
    w, points, t, c = helix(2000, radius, pitch)
    e1, e2 = rotation_minimising_frames(points, t)
    assert_orthonormal_frames(e1, e2, t)
    speed = math.sqrt(radius**2 + c**2)  # d arclength / d w
    arclength = speed * w
    # twist rate about the tangent: (d e1 / d sigma) . e2 must vanish (central differences)
    de1 = (e1[2:] - e1[:-2]) / (arclength[2:] - arclength[:-2])[:, None]
    twist = np.einsum("ij,ij->i", de1, e2[1:-1])
    curvature = radius / speed**2
    assert np.max(np.abs(twist)) < 1e-5 * curvature
    # relative to the Frenet frame the angle changes linearly at -torsion (Bishop 1975)
    normal = np.stack([-np.cos(w), -np.sin(w), np.zeros_like(w)], axis=1)
    binormal = np.cross(t, normal)
    angle = np.unwrap(np.arctan2(np.einsum("ij,ij->i", e1, binormal), np.einsum("ij,ij->i", e1, normal)))
    torsion = c / speed**2
    slope, intercept = np.polyfit(arclength, angle, 1)
    assert slope == pytest.approx(-torsion, rel=1e-6)
    np.testing.assert_allclose(angle, slope * arclength + intercept, atol=1e-8)


def test_planar_s_curve_does_not_flip_at_inflection():
    """Frenet flips at an inflection; the RMF of a planar curve keeps its out-of-plane normal constant."""
    x = np.linspace(-1.0, 1.0, 300)
    points = np.stack([x, 0.2 * np.sin(math.pi * x), np.zeros_like(x)], axis=1)
    t = unit_tangents(estimate_tangents(x, points))
    e1, e2 = rotation_minimising_frames(points, t, initial_normal=np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(e1, np.tile([0.0, 0.0, 1.0], (300, 1)), atol=1e-12)
    np.testing.assert_allclose(e2[:, 2], 0.0, atol=1e-12)
    assert np.min(np.einsum("ij,ij->i", e2[1:], e2[:-1])) > 0.99  # continuous, no flip


def test_initial_normal_sets_the_first_frame():
    _, points, t, _ = helix(100)
    wanted = np.array([0.3, -1.0, 2.0])
    e1, _ = rotation_minimising_frames(points, t, initial_normal=wanted)
    projected = wanted - (wanted @ t[0]) * t[0]
    np.testing.assert_allclose(e1[0], projected / np.linalg.norm(projected), atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    radius=st.floats(0.05, 1.0),
    pitch=st.floats(-0.5, 0.5),
    turns=st.floats(0.1, 2.0),
    n=st.integers(3, 200),
    wobble=st.floats(0.0, 0.3),
)
def test_vectorised_frames_equal_the_sequential_algorithm(radius, pitch, turns, n, wobble):
    w = np.linspace(0.0, 2.0 * math.pi * turns, n)
    c = pitch / (2.0 * math.pi)
    points = np.stack(
        [radius * np.cos(w), radius * np.sin(w) * (1.0 + wobble * np.sin(3 * w)), c * w + wobble * w**2],
        axis=1,
    )
    t = unit_tangents(estimate_tangents(w, points))
    e1, e2 = rotation_minimising_frames(points, t)
    assert_orthonormal_frames(e1, e2, t)
    reference = sequential_double_reflection(points, t, e1[0])
    np.testing.assert_allclose(e1, reference, atol=1e-9)


def test_repeated_points_and_reversal_keep_frames_orthonormal():
    points = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0, 0], [0.2, 0.05, 0], [0.2, 0.05, 0]])
    t = np.array([[1.0, 0, 0], [1.0, 0, 0], [0.8, 0.6, 0], [0.8, 0.6, 0], [-0.8, -0.6, 0]])
    e1, e2 = rotation_minimising_frames(points, t)
    assert np.isfinite(e1).all() and np.isfinite(e2).all()
    assert_orthonormal_frames(e1, e2, t)
    # the zero-chord step is the minimal rotation: for this planar motion the z-normal is kept
    e1z, _ = rotation_minimising_frames(points[:4], t[:4], initial_normal=np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(e1z, np.tile([0.0, 0.0, 1.0], (4, 1)), atol=1e-12)


def test_unit_tangents_fill_zero_derivatives_from_neighbours():
    d = np.array([[0.0, 0, 0], [0.0, 2, 0], [0.0, 0, 0], [0.0, 0, 0], [3.0, 0, 0], [0.0, 0, 0]])
    t = unit_tangents(d)
    np.testing.assert_allclose(t, [[0, 1, 0], [0, 1, 0], [0, 1, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]])
    with pytest.raises(InvalidParameterError, match="does not move"):
        unit_tangents(np.zeros((4, 3)))


def test_estimate_tangents_is_exact_for_quadratic_curves_on_uneven_grid():
    s = np.array([0.0, 0.1, 0.35, 0.4, 0.8, 1.0])
    points = np.stack([s, s**2, 1.0 - 2.0 * s**2], axis=1)
    expected = np.stack([np.ones_like(s), 2.0 * s, -4.0 * s], axis=1)
    np.testing.assert_allclose(estimate_tangents(s, points), expected, atol=1e-12)


def test_chord_tangents_approach_the_derivative_for_short_baselines():
    _, points, t, _ = helix(800)
    chords = chord_tangents(points, baseline=0.004)
    unit = chords / np.linalg.norm(chords, axis=1, keepdims=True)
    np.testing.assert_allclose(unit[5:-5], t[5:-5], atol=1e-4)
    # a long baseline is one chord across the curve: on a straight segment it is exactly the direction
    line = np.outer(np.linspace(0, 1, 50) ** 2, [0.0, 3.0, 4.0])  # uneven spacing
    chords = chord_tangents(line, baseline=10.0)
    np.testing.assert_allclose(chords, np.tile([0.0, 3.0, 4.0], (50, 1)))


def test_arc_length_phases_space_samples_evenly_along_the_curve():
    phases = np.linspace(0.0, 1.0, 2001)
    # moves along x with speed ~ s^2: uniform phase would crowd the samples at the slow start
    points = np.stack([phases**3, np.zeros_like(phases), np.zeros_like(phases)], axis=1)
    out = arc_length_phases(phases, points, 11, phase_weight=1e-6)
    assert out[0] == 0.0 and out[-1] == 1.0 and np.all(np.diff(out) > 0.0)
    np.testing.assert_allclose(out**3, np.linspace(0.0, 1.0, 11), atol=1e-5)  # equal lengths 0.1


def test_arc_length_phases_axial_length_ignores_sideways_motion_and_rest():
    phases = np.linspace(0.0, 1.0, 401)
    x = np.clip(phases - 0.5, 0.0, None)  # at rest for s < 0.5, then along x
    y = np.where(phases < 0.5, 0.01 * np.sin(60.0 * phases), 0.0)  # wiggles sideways while "at rest"
    points = np.stack([x, y, np.zeros_like(x)], axis=1)
    axis = np.broadcast_to([1.0, 0.0, 0.0], points.shape)
    out = arc_length_phases(phases, points, 21, tangents=axis)
    assert np.all(np.diff(out) > 0.0)
    assert np.sum(out < 0.5) <= 2  # the 2 % share of phase puts at most a sample or two in the rest part
    plain = arc_length_phases(phases, points, 21)
    assert np.sum(plain < 0.5) > 5  # the plain arc length counts the wiggle as length


def _chords_by_interpolation(points: np.ndarray, baseline: np.ndarray) -> np.ndarray:
    """chord_tangents the plain way: each window end located on the arc-length polyline by np.interp."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    ends = []
    for sign in (-1.0, 1.0):
        target = np.clip(arc + sign * 0.5 * baseline, 0.0, arc[-1])
        ends.append(np.stack([np.interp(target, arc, points[:, k]) for k in range(3)], axis=1))
    return ends[1] - ends[0]


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(2, 120),
    seed=st.integers(0, 10_000),
    per_sample=st.booleans(),
    scale=st.floats(0.01, 20.0),
)
def test_compiled_chord_tangents_equal_the_interpolated_chords(n, seed, per_sample, scale):
    rng = np.random.default_rng(seed)
    points = np.cumsum(rng.normal(size=(n, 3)), axis=0)  # distinct consecutive points: np.interp well defined
    baseline = rng.uniform(0.0, scale, n) if per_sample else np.full(n, scale)
    chords = chord_tangents(points, baseline if per_sample else float(scale))
    np.testing.assert_allclose(
        chords, _chords_by_interpolation(points, baseline), rtol=0.0, atol=1e-10 * scale
    )


def test_chord_tangents_skip_repeated_points_and_accept_a_single_point():
    # a curve that rests (repeated samples) at both ends and in the middle
    x = np.concatenate(
        [np.zeros(5), np.linspace(0.0, 1.0, 20), np.ones(4), np.linspace(1.0, 2.0, 10), [2.0] * 3]
    )
    points = np.stack([x, 2.0 * x, np.zeros_like(x)], axis=1)
    chords = chord_tangents(points, 0.3)
    assert np.all(np.isfinite(chords))
    # on this straight line every chord points along (1, 2, 0), and spans the baseline away from the ends
    np.testing.assert_allclose(np.cross(chords, [1.0, 2.0, 0.0]), 0.0, atol=1e-12)
    inner = (x > 0.2) & (x < 1.8)
    np.testing.assert_allclose(np.linalg.norm(chords[inner], axis=1), 0.3, rtol=1e-12)
    np.testing.assert_array_equal(chord_tangents(np.ones((1, 3)), 0.3), np.zeros((1, 3)))
