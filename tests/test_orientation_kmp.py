"""Orientation KMP (log map to a reference's tangent space, KMP, exp map back), its covariance and cone
half-angle, the OrientationTrack table the tick reads, and orientation demonstrations."""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from sctqp.control.protocols import OrientationReference
from sctqp.demos import DemonstrationSet, OrientationDemonstration, OrientationDemonstrationSet
from sctqp.errors import InvalidDemonstrationError, InvalidFileError, InvalidParameterError
from sctqp.learning.orientation import (
    DEFAULT_MIN_HALF_ANGLE,
    OrientationKMP,
    OrientationTrack,
    markley_mean,
    quaternion_exp,
    quaternion_log,
    right_jacobians,
    sign_aligned,
)

PICK_SKILLS = ("approach", "descend", "lift")
GRID = np.linspace(0.0, 1.0, 101)
CHI2_95 = -2.0 * math.log(0.05)  # chi-square quantile, 2 degrees of freedom


def _rotations(quaternions: np.ndarray) -> Rotation:
    return Rotation.from_quat(quaternions, scalar_first=True)


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles (deg) between quaternion arrays (..., 4) a and b (w, x, y, z)."""
    return np.degrees((_rotations(a.reshape(-1, 4)).inv() * _rotations(b.reshape(-1, 4))).magnitude())


def _at_phases(demo: OrientationDemonstration, phases: np.ndarray) -> np.ndarray:
    """(Q, 4) the demonstration's orientation at phases (slerp between its samples)."""
    return Slerp(demo.phases, _rotations(demo.quaternions))(phases).as_quat(scalar_first=True)


def _pick_orientations(skill: str) -> OrientationDemonstrationSet:
    path = resources.files("sctqp.tasks.pick") / "data" / f"pick_{skill}_orientations.csv"
    return OrientationDemonstrationSet.load_csv(str(path))


@pytest.fixture(scope="module")
def pick_models() -> dict[str, tuple[OrientationDemonstrationSet, OrientationKMP]]:
    out = {}
    for skill in PICK_SKILLS:
        demos = _pick_orientations(skill)
        out[skill] = (demos, OrientationKMP.fit(demos, rng=np.random.default_rng(0)))
    return out


# a known rotation path: 60 deg about y and 20 deg about z (world frame) from a hand pointing down
START = Rotation.from_euler("xyz", [170.0, 10.0, -30.0], degrees=True)
TURN = np.radians([0.0, 60.0, 20.0])


def _path(phases: np.ndarray) -> Rotation:
    return Rotation.from_rotvec(np.outer(phases, TURN)) * START


def _synthetic(
    amplitudes_deg: np.ndarray,
    axis: tuple[float, float, float],
    *,
    ramp: bool = False,
    noise_deg: float = 0.05,
    seed: int = 1,
) -> OrientationDemonstrationSet:
    """One demonstration per amplitude: the path turned in the end-effector frame by amplitude (deg) about
    ``axis`` (times the phase when ``ramp``), plus a little white noise; durations 2 .. 4 s, 150 samples."""
    rng = np.random.default_rng(seed)
    quaternions, times = [], []
    for i, amplitude in enumerate(amplitudes_deg):
        t = np.linspace(0.0, 2.0 + 2.0 * i / max(len(amplitudes_deg) - 1, 1), 150)
        s = t / t[-1]
        angle = np.radians(amplitude) * (s if ramp else np.ones_like(s))
        delta = np.outer(angle, axis) + np.radians(noise_deg) * rng.normal(size=(s.size, 3))
        quaternions.append((_path(s) * Rotation.from_rotvec(delta)).as_quat(scalar_first=True))
        times.append(t)
    return OrientationDemonstrationSet.from_arrays(quaternions, times)


SYMMETRIC = np.array([-4.0, -2.0, -1.0, 0.0, 0.0, 1.0, 2.0, 4.0])


# ---------------------------------------------------------------- log / exp / mean
def test_log_and_exp_known_values_and_round_trip() -> None:
    np.testing.assert_array_equal(quaternion_log([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    half = math.radians(50.0)
    axis = np.array([2.0, -1.0, 2.0]) / 3.0
    q = np.concatenate([[math.cos(half)], math.sin(half) * axis])
    np.testing.assert_allclose(quaternion_log(q), math.radians(100.0) * axis, atol=1e-14)
    np.testing.assert_allclose(quaternion_log(-q), math.radians(100.0) * axis, atol=1e-14)  # double cover
    np.testing.assert_allclose(
        quaternion_exp([0.0, 0.0, math.pi / 2]), [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    )
    rng = np.random.default_rng(4)
    vectors = rng.normal(size=(500, 3))
    vectors *= (rng.uniform(0.0, 3.1, 500) / np.linalg.norm(vectors, axis=1))[:, None]
    np.testing.assert_allclose(quaternion_log(quaternion_exp(vectors)), vectors, atol=1e-12)
    quats = quaternion_exp(vectors.reshape(50, 10, 3))
    assert quats.shape == (50, 10, 4) and np.all(quats[..., 0] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-15)
    # a slightly non-unit quaternion (rounding in a file) is normalised
    np.testing.assert_allclose(quaternion_log(1.05 * q), quaternion_log(q), atol=1e-14)


def test_right_jacobian_transports_a_perturbation() -> None:
    rng = np.random.default_rng(2)
    v = rng.normal(size=(20, 3))
    dv = 1e-6 * rng.normal(size=(20, 3))
    body = (Rotation.from_rotvec(v).inv() * Rotation.from_rotvec(v + dv)).as_rotvec()
    np.testing.assert_allclose(np.einsum("nij,nj->ni", right_jacobians(v), dv), body, atol=1e-11)
    np.testing.assert_allclose(right_jacobians(np.zeros((1, 3)))[0], np.eye(3), atol=1e-15)


def test_markley_mean_and_sign_alignment_ignore_the_double_cover() -> None:
    centre = START.as_quat(scalar_first=True)
    offsets = Rotation.from_rotvec(
        np.radians([[5, 0, 0], [-5, 0, 0], [0, 7, 0], [0, -7, 0], [0, 0, 3], [0, 0, -3]])
    )
    quats = (START * offsets).as_quat(scalar_first=True)
    quats[[0, 2]] *= -1.0
    mean = markley_mean(quats)
    assert _angles_deg(mean, centre)[0] < 1e-6  # balanced offsets
    np.testing.assert_allclose(markley_mean(-quats), mean, atol=1e-14)
    aligned = sign_aligned(quats, mean)
    assert np.all(aligned @ mean > 0.0)
    np.testing.assert_array_equal(np.abs(aligned), np.abs(quats))


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: quaternion_log([0.0, 0.0, 0.0, 0.0]), "quaternions"),
        (lambda: quaternion_log([1.0, np.nan, 0.0, 0.0]), "quaternions"),
        (lambda: quaternion_log([1.0, 0.0, 0.0]), "quaternions"),
        (lambda: quaternion_log([[2.0, 0.0, 0.0, 0.0]]), "quaternions"),
        (lambda: quaternion_log(["1", "0", "0", "0"]), "quaternions"),
        (lambda: quaternion_exp([1.0, 2.0]), "rotation vectors"),
        (lambda: quaternion_exp([1.0, np.inf, 0.0]), "rotation vectors"),
        (lambda: markley_mean(np.zeros((3, 4))), "quaternions"),
        (lambda: sign_aligned([1.0, 0.0, 0.0, 0.0], [[1.0, 0.0, 0.0, 0.0]] * 2), "reference quaternion"),
    ],
)
def test_bad_quaternion_inputs_raise_naming_the_argument(call, argument: str) -> None:
    with pytest.raises(InvalidParameterError, match=argument):
        call()


# ---------------------------------------------------------------- learning
def test_flipping_the_demos_signs_changes_nothing(
    pick_models: dict[str, tuple[OrientationDemonstrationSet, OrientationKMP]],
) -> None:
    demos, model = pick_models["approach"]
    rng = np.random.default_rng(5)
    flipped = OrientationDemonstrationSet(
        OrientationDemonstration(d.times, d.quaternions * rng.choice([-1.0, 1.0], (d.n_samples, 1)), d.name)
        for d in demos
    )
    other = OrientationKMP.fit(flipped, rng=np.random.default_rng(0))
    np.testing.assert_allclose(other.reference_quaternion, model.reference_quaternion, atol=1e-13)
    mean_a, cov_a = model.predict(GRID)
    mean_b, cov_b = other.predict(GRID)
    assert _angles_deg(mean_a, mean_b).max() < 1e-9
    np.testing.assert_allclose(cov_b, cov_a, rtol=1e-8, atol=1e-16)
    # a reference on the other side of the double cover gives the same model too
    negated = OrientationKMP.fit(
        demos, rng=np.random.default_rng(0), reference_quaternion=-model.reference_quaternion
    )
    assert _angles_deg(negated.predict_mean(GRID), mean_a).max() < 1e-9


#: Largest angle (deg) between the learned mean and a demonstration at the same phase, per pick skill
#: (measured 20.5, 6.1, 8.0: the hand starts tilted by up to 20 deg in the approach demos).
PICK_MEAN_BOUND = {"approach": 21.0, "descend": 6.5, "lift": 8.5}
#: ... and the root mean square of that angle over the demonstrations and phases (measured 3.9, 1.1, 1.5).
PICK_RMS_BOUND = {"approach": 4.2, "descend": 1.25, "lift": 1.65}


@pytest.mark.parametrize("skill", PICK_SKILLS)
def test_learned_mean_lies_within_the_pick_demos_spread(
    skill: str, pick_models: dict[str, tuple[OrientationDemonstrationSet, OrientationKMP]]
) -> None:
    demos, model = pick_models[skill]
    mean = model.predict_mean(GRID)
    at = np.stack([_at_phases(d, GRID) for d in demos])  # (n_demos, Q, 4)
    to_mean = np.stack([_angles_deg(mean, a) for a in at])  # (n_demos, Q)
    farthest_other = np.max(
        [[_angles_deg(at[j], at[i]) for j in range(len(demos))] for i in range(len(demos))], axis=1
    )
    # the mean is nearer to every demonstration than the farthest other demonstration is (within 0.1 deg)
    assert np.all(to_mean <= farthest_other + 0.1)
    assert to_mean.max() <= PICK_MEAN_BOUND[skill]
    assert math.sqrt(float(np.mean(to_mean**2))) <= PICK_RMS_BOUND[skill]


def test_reproduces_a_known_rotation_path() -> None:
    demos = _synthetic(SYMMETRIC, (1.0, 0.0, 0.0))
    model = OrientationKMP.fit(demos, rng=np.random.default_rng(0))
    truth = _path(GRID).as_quat(scalar_first=True)
    error = _angles_deg(model.predict_mean(GRID), truth)
    assert error.max() < 0.1  # the path turns by 63 deg; the demos are +-4 deg about it


def test_covariance_is_symmetric_psd_and_follows_the_spread() -> None:
    demos = _synthetic(SYMMETRIC * 1.5, (1.0, 0.0, 0.0), ramp=True)  # spread grows from 0 to 6 deg
    model = OrientationKMP.fit(demos, rng=np.random.default_rng(0))
    _, tangent = model.predict(GRID)
    body = model.body_covariance(GRID)
    for cov in (tangent, body):
        np.testing.assert_array_equal(cov, np.swapaxes(cov, 1, 2))
        assert np.linalg.eigvalsh(cov)[:, 0].min() > 0.0
    spread = np.degrees(np.sqrt(body[:, 0, 0]))  # the spread is about the end-effector x axis
    empirical = np.std(np.radians(SYMMETRIC * 1.5), ddof=1) * np.degrees(1.0) * GRID
    assert np.all(np.diff(spread[10:100:20]) > 0.0)  # grows with the phase
    assert spread[90] > 5.0 * spread[10]
    np.testing.assert_allclose(spread[20:-10], empirical[20:-10], rtol=0.25)


@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
def test_half_angle_grows_with_the_spread_perpendicular_to_the_tool_axis(axis: tuple[float, ...]) -> None:
    halves = []
    for scale in (0.5, 1.0, 2.0):
        demos = _synthetic(SYMMETRIC * scale, axis)
        model = OrientationKMP.fit(demos, rng=np.random.default_rng(0), min_half_angle=math.radians(0.01))
        halves.append(np.degrees(model.half_angles(GRID, 0.95)))
        sigma = np.std(SYMMETRIC * scale, ddof=1)
        np.testing.assert_allclose(halves[-1][5:-5], math.sqrt(CHI2_95) * sigma, rtol=0.2)
    assert np.all(halves[0] < halves[1]) and np.all(halves[1] < halves[2])


def test_half_angle_ignores_the_spread_about_the_tool_axis() -> None:
    for scale in (1.0, 4.0):  # up to 16 deg about the tool axis
        demos = _synthetic(SYMMETRIC * scale, (0.0, 0.0, 1.0))
        model = OrientationKMP.fit(demos, rng=np.random.default_rng(0), min_half_angle=math.radians(0.01))
        assert np.degrees(model.half_angles(GRID, 0.95)).max() < 0.5  # the noise alone: 0.05 deg, all axes
        clipped = OrientationKMP.fit(demos, rng=np.random.default_rng(0))
        np.testing.assert_array_equal(clipped.half_angles(GRID, 0.95), DEFAULT_MIN_HALF_ANGLE)


@pytest.mark.parametrize("skill", PICK_SKILLS)
def test_pick_cone_holds_the_demos_tool_axes(
    skill: str, pick_models: dict[str, tuple[OrientationDemonstrationSet, OrientationKMP]]
) -> None:
    demos, model = pick_models[skill]
    axis = model.tool_axis.copy()
    mean_axis = _rotations(model.predict_mean(GRID)).apply(axis)
    half = np.degrees(model.half_angles(GRID, 0.95))
    excess = []
    for d in demos:
        demo_axis = _rotations(_at_phases(d, GRID)).apply(axis)
        deviation = np.degrees(np.arccos(np.clip(np.sum(demo_axis * mean_axis, axis=1), -1.0, 1.0)))
        excess.append(deviation - half)
    # the 95 % cone holds 99.9 % of the demos' tool axes (one sample out at s = 0.01, by up to 0.85 deg)
    assert np.mean(np.array(excess) <= 0.0) >= 0.995
    assert np.max(excess) <= 1.0


# ---------------------------------------------------------------- the table
def test_track_implements_the_protocol_and_interpolates_the_prediction(
    pick_models: dict[str, tuple[OrientationDemonstrationSet, OrientationKMP]],
) -> None:
    _, model = pick_models["approach"]
    track = model.track(0.95)
    assert isinstance(track, OrientationReference)
    assert track.tool_axis.shape == (3,)
    out = np.full((3, 3), np.nan)
    mid = (np.arange(track.n_samples - 1) + 0.5) / (track.n_samples - 1)
    rotations, halves = [], []
    for s in np.concatenate([track.phases, mid]):
        halves.append(track.orientation_at(float(s), out))
        rotations.append(out.copy())
    rotations = np.array(rotations)
    np.testing.assert_allclose(
        rotations @ np.swapaxes(rotations, 1, 2), np.broadcast_to(np.eye(3), rotations.shape), atol=1e-14
    )
    exact = np.concatenate([model.predict_mean(track.phases), model.predict_mean(mid)])
    error = _angles_deg(Rotation.from_matrix(rotations).as_quat(scalar_first=True), exact)
    assert error[: track.n_samples].max() < 1e-6  # on the samples
    assert error.max() < 0.01  # between them (measured 0.0014 deg)
    np.testing.assert_allclose(halves[: track.n_samples], track.half_angles, rtol=1e-14)
    np.testing.assert_allclose(
        halves[track.n_samples :], 0.5 * (track.half_angles[1:] + track.half_angles[:-1]), rtol=1e-12
    )
    # the phase is clamped; NaN reads as 0
    reference = np.empty((3, 3))
    for phase, clamped in (
        (-3.0, 0.0),
        (7.0, 1.0),
        (math.nan, 0.0),
        (1.0, 1.0),
        (math.inf, 1.0),
        (-math.inf, 0.0),
    ):
        h = track.orientation_at(phase, out)
        assert h == track.orientation_at(clamped, reference)
        np.testing.assert_array_equal(out, reference)


def test_track_and_model_transform_to_another_frame(
    pick_models: dict[str, tuple[OrientationDemonstrationSet, OrientationKMP]],
) -> None:
    _, model = pick_models["lift"]
    rotation = Rotation.from_euler("z", 35.0, degrees=True).as_matrix()
    track = model.track(0.9)
    moved = track.transformed(rotation)
    moved_model = model.transformed(rotation).track(0.9)
    a, b, c = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for s in np.linspace(0.0, 1.0, 37):
        h = track.orientation_at(s, a)
        assert moved.orientation_at(s, b) == h
        np.testing.assert_allclose(moved_model.orientation_at(s, c), h, rtol=1e-9)
        np.testing.assert_allclose(b, rotation @ a, atol=1e-13)
        np.testing.assert_allclose(c, rotation @ a, atol=1e-12)
    np.testing.assert_array_equal(moved.tool_axis, track.tool_axis)


def test_track_for_another_end_effector_frame_keeps_the_world_tool_axis(
    pick_models: dict[str, tuple[OrientationDemonstrationSet, OrientationKMP]],
) -> None:
    """An arm whose end-effector frame is the hand frame turned by ``alignment`` (R_hand = R_arm alignment):
    its reference rotations are R_ref alignment^T, and its tool axis points where the hand's did."""
    _, model = pick_models["descend"]
    track = model.track(0.95)
    alignment = Rotation.from_euler("xyz", [10.0, -90.0, 25.0], degrees=True).as_matrix()
    arm = track.for_end_effector(alignment)
    np.testing.assert_allclose(arm.tool_axis, alignment @ track.tool_axis, atol=1e-15)
    hand, mine = np.empty((3, 3)), np.empty((3, 3))
    for s in np.linspace(0.0, 1.0, 23):
        assert arm.orientation_at(s, mine) == track.orientation_at(s, hand)
        np.testing.assert_allclose(mine @ alignment, hand, atol=1e-12)
        np.testing.assert_allclose(mine @ arm.tool_axis, hand @ track.tool_axis, atol=1e-12)
    with pytest.raises(InvalidParameterError, match="alignment"):
        track.for_end_effector(np.diag([1.0, 1.0, -1.0]))


def test_track_and_model_reject_bad_arguments(
    pick_models: dict[str, tuple[OrientationDemonstrationSet, OrientationKMP]],
) -> None:
    demos, model = pick_models["descend"]
    quats = model.predict_mean(np.linspace(0.0, 1.0, 5))
    cases = [
        (lambda: OrientationTrack(quats[:1], [0.1]), "quaternions"),
        (lambda: OrientationTrack(quats, [0.1] * 4), "half_angles"),
        (lambda: OrientationTrack(quats, [0.0] * 5), "half_angles"),
        (lambda: OrientationTrack(quats, [0.1] * 5, tool_axis=[0.0, 0.0, 0.0]), "tool_axis"),
        (lambda: OrientationTrack(quats, [0.1] * 5).transformed(2.0 * np.eye(3)), "rotation"),
        (lambda: model.transformed(np.diag([1.0, 1.0, -1.0])), "rotation"),
        (lambda: model.half_angles(GRID, 1.0), "confidence"),
        (lambda: model.track(0.0), "confidence"),
        (lambda: OrientationKMP(model.kmp, [0.0, 0.0, 0.0, 0.0]), "reference_quaternion"),
        (
            lambda: OrientationKMP(model.kmp, quats[0], min_half_angle=0.3, max_half_angle=0.2),
            "min_half_angle",
        ),
        (lambda: OrientationKMP(model.kmp, quats[0], max_half_angle=2.0), "max_half_angle"),
        (lambda: OrientationKMP(model.kmp, quats[0], n_track_samples=1), "n_track_samples"),
        (lambda: OrientationKMP("kmp", quats[0]), "kmp"),  # type: ignore[arg-type]
        (lambda: OrientationKMP.fit(list(demos), rng=np.random.default_rng(0)), "demos"),
        (lambda: OrientationKMP.fit(demos, rng=np.random.default_rng(0), n_phases=1), "n_phases"),
        (
            lambda: OrientationKMP.fit(demos, rng=np.random.default_rng(0), reference_quaternion=[1, 0, 0]),
            "reference_quaternion",
        ),
        (lambda: OrientationKMP.fit(demos, rng=np.random.default_rng(0), bogus=1), "bogus"),
    ]
    for call, argument in cases:
        with pytest.raises(InvalidParameterError, match=argument):
            call()


def test_demos_too_far_from_the_reference_are_refused() -> None:
    t = np.linspace(0.0, 1.0, 20)
    turning = Rotation.from_rotvec(np.outer(t, [0.0, 0.0, math.radians(170.0)])).as_quat(scalar_first=True)
    demos = OrientationDemonstrationSet.from_arrays([turning, turning], [t, t])
    with pytest.raises(
        InvalidDemonstrationError, match=r"170\.0 deg from the reference orientation; at most 150"
    ):
        OrientationKMP.fit(demos, rng=np.random.default_rng(0), reference_quaternion=[1.0, 0.0, 0.0, 0.0])


# ---------------------------------------------------------------- demonstrations and files
def test_orientation_csv_round_trip_and_shipped_files(tmp_path: Path) -> None:
    for skill in PICK_SKILLS:
        demos = _pick_orientations(skill)
        assert len(demos) == 8
        np.testing.assert_allclose(np.linalg.norm(demos[0].quaternions, axis=1), 1.0, atol=1e-15)
    demos = _pick_orientations("lift")
    again = OrientationDemonstrationSet.load_csv(demos.save_csv(tmp_path / "o.csv"))
    assert again.names == demos.names
    for a, b in zip(demos, again, strict=True):
        np.testing.assert_array_equal(a.times, b.times)
        np.testing.assert_array_equal(a.quaternions, b.quaternions)
    positions = DemonstrationSet.load_csv(str(resources.files("sctqp.tasks.pick") / "data" / "pick_lift.csv"))
    demos.check_matches(positions)
    with pytest.raises(InvalidDemonstrationError, match="same clock"):
        demos.check_matches(
            DemonstrationSet.load_csv(str(resources.files("sctqp.tasks.pick") / "data" / "pick_descend.csv"))
        )
    with pytest.raises(InvalidDemonstrationError, match="7 position demonstration"):
        demos.check_matches(positions[:7])


BAD_ORIENTATION_ROWS = {
    "zero": (
        "d,0.0,1,0,0,0\nd,0.1,0,0,0,0\n",
        InvalidDemonstrationError,
        r"row 1 has norm 0;? ?.*zero quaternions are refused",
    ),
    "far": ("d,0.0,1,0,0,0\nd,0.1,0.5,0,0,0\n", InvalidDemonstrationError, r"row 1 has norm 0\.5 "),
    "nan": (
        "d,0.0,1,0,0,0\nd,0.1,nan,0,0,0\n",
        InvalidDemonstrationError,
        r"contain NaN or inf \(first at row 1\)",
    ),
    "times": ("d,0.0,1,0,0,0\nd,0.0,1,0,0,0\n", InvalidDemonstrationError, r"strictly increasing"),
    "short": ("d,0.0,1,0,0,0\n", InvalidDemonstrationError, r"at least 2 are needed"),
    "text": ("d,0.0,1,0,zero,0\n", InvalidFileError, r"non-numeric value"),
    "columns": ("d,0.0,1,0,0\n", InvalidFileError, r"need 6 \(demo,t,qw,qx,qy,qz\)"),
}


@pytest.mark.parametrize("kind", list(BAD_ORIENTATION_ROWS))
def test_bad_orientation_csv_raises_naming_the_file(kind: str, tmp_path: Path) -> None:
    rows, error, pattern = BAD_ORIENTATION_ROWS[kind]
    path = tmp_path / f"{kind}.csv"
    path.write_text("demo,t,qw,qx,qy,qz\n" + rows)
    with pytest.raises(error, match=pattern) as caught:
        OrientationDemonstrationSet.load_csv(path)
    assert str(caught.value).startswith(str(path))
    wrong_header = tmp_path / "header.csv"
    wrong_header.write_text("demo,t,x,y,z\nd,0,1,0,0\n")
    with pytest.raises(InvalidFileError, match="header"):
        OrientationDemonstrationSet.load_csv(wrong_header)


def test_slightly_non_unit_quaternions_are_normalised() -> None:
    q = np.array([[1.02, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.97]])
    demo = OrientationDemonstration([0.0, 1.0], q)
    np.testing.assert_array_equal(demo.quaternions, [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    with pytest.raises(InvalidParameterError, match="names"):
        OrientationDemonstrationSet.from_arrays([q], [[0.0, 1.0]], names=["a", "b"])
    with pytest.raises(InvalidDemonstrationError, match="1 time arrays for 2 quaternion arrays"):
        OrientationDemonstrationSet.from_arrays([q, q], [[0.0, 1.0]])


def test_learning_in_another_frame_equals_transforming_the_model(
    pick_models: dict[str, tuple[OrientationDemonstrationSet, OrientationKMP]],
) -> None:
    demos, model = pick_models["descend"]
    rotation = Rotation.from_euler("zx", [80.0, 10.0], degrees=True).as_matrix()
    learned = OrientationKMP.fit(demos.transformed(rotation), rng=np.random.default_rng(0))
    moved = model.transformed(rotation)
    assert _angles_deg(learned.predict_mean(GRID), moved.predict_mean(GRID)).max() < 1e-8
    np.testing.assert_allclose(
        learned.body_covariance(GRID), moved.body_covariance(GRID), rtol=1e-6, atol=1e-14
    )
    # back to the first frame: the demos come back
    back = demos.transformed(rotation).transformed(rotation.T)
    for a, b in zip(demos, back, strict=True):
        assert _angles_deg(a.quaternions, b.quaternions).max() < 1e-9
    with pytest.raises(InvalidParameterError, match="rotation"):
        demos.transformed(np.eye(4))
