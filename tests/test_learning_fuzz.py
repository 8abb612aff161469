"""Fuzz the learning API and Skill.correct with arbitrary (also hostile) inputs.

Every call either returns a valid result (finite, of the documented shape) or raises an SctqpError subclass;
never another exception, never a NaN in a prediction, and a rejected call changes nothing.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sctqp.errors import SctqpError
from sctqp.learning import KMP, ReferenceDistribution
from sctqp.skills import Skill

# numerical warnings (overflow, invalid value) count as failures too
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

GRID = np.linspace(0.0, 1.0, 23)
FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _reference(n: int = 12) -> ReferenceDistribution:
    s = np.linspace(0.0, 1.0, n)
    means = np.stack([0.35 + 0.25 * s, 0.1 * np.sin(np.pi * s), 0.55 - 0.25 * s**2], axis=-1)
    sd = np.stack([0.04 * (1.1 - s), 0.02 * (1.2 - s), 0.01 + 0.01 * np.sin(np.pi * s)], axis=-1)
    covariances = np.einsum("ni,ij->nij", sd**2, np.eye(3))
    return ReferenceDistribution(s, means, covariances)


REFERENCE = _reference()
BASE = KMP(REFERENCE, length_scale=0.15, covariance_length_scale=0.12)

real = st.floats(allow_nan=True, allow_infinity=True)
hostile_scalar = st.one_of(
    real,
    st.floats(-2.0, 2.0),
    st.integers(-(10**30), 10**30),
    st.booleans(),
    st.complex_numbers(max_magnitude=1e3),
    st.text(max_size=5),
    st.none(),
    st.just({"x": 1}),
    st.just(object()),
)
hostile_vector = st.one_of(
    hostile_scalar,
    st.lists(real, min_size=0, max_size=5),
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    st.lists(st.floats(-1e300, 1e300), min_size=3, max_size=3),
    st.lists(st.text(max_size=2), min_size=3, max_size=3),
    st.lists(st.booleans(), min_size=3, max_size=3),
    st.lists(st.lists(st.floats(-1.0, 1.0), max_size=3), max_size=3),
    st.lists(st.complex_numbers(max_magnitude=2.0), min_size=3, max_size=3),
)
hostile_matrix = st.one_of(
    hostile_vector,
    st.lists(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), min_size=3, max_size=3),
    st.floats(1e-20, 1e3).map(lambda v: v * np.eye(3)),
    st.floats(-1.0, 1.0).map(lambda v: np.diag([1e-4, v, 1e-4])),
)


def _state(kmp: KMP) -> tuple[np.ndarray, np.ndarray, list, int | None, np.ndarray]:
    return (
        kmp.predict_mean(GRID),
        kmp.predict_covariance(GRID),
        kmp.corrections,
        kmp.active_correction,
        kmp.reference.phases.copy(),
    )


def _assert_same_state(before, after) -> None:
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])
    assert len(before[2]) == len(after[2]) and before[3] == after[3]
    for (p0, a0), (p1, a1) in zip(before[2], after[2], strict=True):
        assert p0 == p1
        np.testing.assert_array_equal(a0, a1)
    np.testing.assert_array_equal(before[4], after[4])


def _assert_valid_predictions(kmp: KMP) -> None:
    mean, cov = kmp.predict(GRID)
    assert mean.shape == (GRID.size, kmp.dim) and cov.shape == (GRID.size, kmp.dim, kmp.dim)
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
    assert np.all(np.isfinite(kmp.predict_mean_derivative(GRID)))
    np.testing.assert_array_equal(cov, np.swapaxes(cov, 1, 2))


@FUZZ
@given(phases=hostile_matrix)
def test_predictions_take_any_phases(phases):
    kmp = BASE.copy()
    for predict in (kmp.predict_mean, kmp.predict_covariance, kmp.predict_mean_derivative, kmp.predict):
        try:
            out = predict(phases)
        except SctqpError:
            continue
        for array in out if isinstance(out, tuple) else (out,):
            assert np.all(np.isfinite(array))


@FUZZ
@given(
    length_scale=st.one_of(hostile_scalar, st.floats(0.01, 1.0)),
    covariance_length_scale=st.one_of(hostile_scalar, st.floats(0.01, 1.0)),
    regularization=st.one_of(hostile_scalar, st.floats(1e-6, 10.0)),
    covariance_scale=st.one_of(hostile_scalar, st.just("calibrated"), st.floats(1e-3, 10.0)),
    correction_speed=st.one_of(hostile_scalar, st.floats(1e-3, 1.0)),
)
def test_constructor_takes_any_parameters(
    length_scale, covariance_length_scale, regularization, covariance_scale, correction_speed
):
    try:
        kmp = KMP(
            REFERENCE,
            length_scale=length_scale,
            covariance_length_scale=covariance_length_scale,
            regularization=regularization,
            covariance_regularization=regularization,
            covariance_scale=covariance_scale,
            correction_speed=correction_speed,
        )
    except SctqpError:
        return
    assert np.isfinite(kmp.covariance_scale) and kmp.covariance_scale > 0.0
    assert np.isfinite(kmp.correction_gain) and kmp.correction_gain > 0.0
    _assert_valid_predictions(kmp)


@FUZZ
@given(
    phases=st.one_of(
        hostile_vector,
        st.lists(st.floats(-0.5, 1.5), min_size=1, max_size=6),
        st.lists(st.floats(0.0, 1.0), min_size=2, max_size=6, unique=True).map(sorted),
    ),
    variance=st.one_of(hostile_scalar, st.floats(1e-20, 1.0)),
)
def test_reference_and_kmp_take_any_points(phases, variance):
    try:
        n = len(phases)  # type: ignore[arg-type]
    except TypeError:
        n = 1
    means = np.linspace(0.0, 0.1, 3 * n).reshape(n, 3) if n else np.zeros((0, 3))
    try:
        covariances = np.multiply.outer(np.ones(n), np.eye(3) * variance)
    except Exception:  # a hostile variance that numpy cannot multiply: pass it on as it is
        covariances = variance
    try:
        reference = ReferenceDistribution(phases, means, covariances)
    except SctqpError:
        return
    assert np.all(np.diff(reference.phases) > 0.0)
    assert reference.phases.min() >= 0.0 and reference.phases.max() <= 1.0
    try:
        kmp = KMP(reference, length_scale=0.2, covariance_length_scale=0.2)
    except SctqpError:
        return
    _assert_valid_predictions(kmp)


@FUZZ
@given(
    phase=st.one_of(hostile_scalar, st.floats(0.0, 1.0)),
    mean=st.one_of(hostile_vector, st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3)),
    covariance=hostile_matrix,
    method=st.one_of(st.sampled_from(["incremental", "full"]), hostile_scalar),
    tolerance=st.one_of(st.none(), st.just(0.0), hostile_scalar),
)
def test_via_points_take_any_input(phase, mean, covariance, method, tolerance):
    kmp = BASE.copy()
    kmp.start_correction(0.4)
    kmp.apply_correction_command([0.0, 1.0, 0.0], 0.1)
    before = _state(kmp)
    try:
        index = kmp.add_via_point(phase, mean, covariance, method=method, tolerance=tolerance)
    except SctqpError:
        _assert_same_state(before, _state(kmp))
        return
    assert 0 <= index < kmp.n_points and np.all(np.diff(kmp.reference.phases) > 0.0)
    _assert_valid_predictions(kmp)


@FUZZ
@given(
    phase=st.one_of(hostile_scalar, st.floats(0.0, 1.0)),
    commands=st.lists(st.tuples(hostile_vector, st.one_of(hostile_scalar, st.floats(0.0, 1.0))), max_size=4),
)
def test_corrections_take_any_commands(phase, commands):
    kmp = BASE.copy()
    before = _state(kmp)
    try:
        kmp.start_correction(phase)
    except SctqpError:
        _assert_same_state(before, _state(kmp))
        return
    for command, dt in commands:
        before = _state(kmp)
        try:
            kmp.apply_correction_command(command, dt)
        except SctqpError:
            _assert_same_state(before, _state(kmp))
            continue
        _assert_valid_predictions(kmp)
        (_, amount), *_ = kmp.corrections
        # a command is clipped and norm-limited: one call moves w by at most gain * dt <= gain * 1 s
        assert np.linalg.norm(amount) <= kmp.correction_gain * (1.0 + 1e-12) * (1 + len(commands))


@pytest.fixture(scope="module")
def small_skill() -> Skill:
    return Skill(KMP(_reference(15), length_scale=0.15, covariance_length_scale=0.12), n_sections=30)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    command=st.one_of(
        hostile_vector,
        st.lists(st.floats(-1e300, 1e300), min_size=3, max_size=3),
        st.just([1e300, 0.0, 0.0]),
        st.just(["1", "0", "0"]),
        st.just([True, False, False]),
    ),
    dt=st.one_of(hostile_scalar, st.floats(0.0, 1.0), st.just(1e300)),
)
def test_skill_correct_takes_any_command(small_skill, command, dt):
    skill = small_skill
    skill.reset_corrections()
    skill.begin_correction(0.5, method="paper_eq2")  # the bound below is eq. (2)'s
    skill.correct([0.0, 0.5, 0.0], 0.05)
    before = _state(skill.kmp)
    cylinder = skill.cylinder
    try:
        out = skill.correct(command, dt)
    except SctqpError:
        _assert_same_state(before, _state(skill.kmp))
        assert skill.cylinder is cylinder
        return
    assert out is skill.cylinder
    assert np.all(np.isfinite(out.centers))
    _assert_valid_predictions(skill.kmp)
    # clipped and norm-limited, dt <= 1 s: the mean moves by at most max_s ||P(s, s_hat)||_2 * gain * 1 s
    moved = np.linalg.norm(skill.kmp.predict_mean(GRID) - before[0], axis=1)
    projector_norm = np.linalg.norm(skill.kmp.correction_projector(GRID, 0.5), ord=2, axis=(1, 2))
    assert np.all(moved <= projector_norm * skill.kmp.correction_gain * (1.0 + 1e-9) + 1e-15)


@FUZZ
@given(phase=hostile_scalar, dt=hostile_scalar)
def test_skill_section_velocity_and_begin_take_any_input(small_skill, phase, dt):
    skill = small_skill
    skill.reset_corrections()
    try:
        velocity = skill.section_velocity(phase, dt)
    except SctqpError:
        pass
    else:
        assert velocity.shape == (3,) and np.all(np.isfinite(velocity))
    try:
        skill.begin_correction(phase)
    except SctqpError:
        assert not skill.correcting
    else:
        assert skill.correcting
        skill.end_correction()


operation = st.one_of(
    st.tuples(st.just("start"), st.one_of(hostile_scalar, st.floats(0.0, 1.0))),
    st.tuples(st.just("command"), hostile_vector, st.one_of(hostile_scalar, st.floats(0.0, 1.0))),
    st.tuples(st.just("end")),
    st.tuples(st.just("clear")),
    st.tuples(st.just("via"), st.floats(0.0, 1.0), st.floats(-0.05, 0.05), st.floats(1e-9, 1e-2)),
    st.tuples(st.just("via"), hostile_scalar, hostile_scalar, hostile_scalar),
)


@settings(max_examples=40, deadline=None)
@given(operations=st.lists(operation, max_size=6))
def test_sequences_of_operations_keep_the_kmp_valid(operations):
    kmp = BASE.copy()
    for op, *args in operations:
        before = _state(kmp)
        try:
            if op == "start":
                kmp.start_correction(args[0])
            elif op == "command":
                kmp.apply_correction_command(args[0], args[1])
            elif op == "end":
                kmp.end_correction()
            elif op == "clear":
                kmp.clear_corrections()
            else:
                phase, offset, variance = args
                try:
                    target = kmp.predict_mean(phase)[0] + offset
                    covariance = variance * np.eye(3)
                except SctqpError:
                    target, covariance = offset, variance
                except Exception:  # a hostile offset numpy cannot add: pass the raw values on
                    target, covariance = offset, variance
                kmp.add_via_point(phase, target, covariance)
        except SctqpError:
            _assert_same_state(before, _state(kmp))
            continue
        _assert_valid_predictions(kmp)
    # the original is never touched by work on a copy
    np.testing.assert_array_equal(BASE.predict_mean(GRID), _BASE_MEAN)


_BASE_MEAN = BASE.predict_mean(GRID)


@settings(max_examples=25, deadline=None)
@given(
    n_phases=st.one_of(hostile_scalar, st.integers(2, 40)),
    n_components=st.one_of(st.none(), hostile_scalar, st.integers(1, 12)),
    n_samples=st.one_of(hostile_scalar, st.integers(3, 60)),
    init=st.one_of(st.just("phase"), hostile_scalar),
)
def test_reference_fit_takes_any_arguments(n_phases, n_components, n_samples, init):
    from sctqp.demos import load_example_demonstrations
    from sctqp.learning import fit_reference_distribution

    if n_components is None and isinstance(n_samples, int) and not isinstance(n_samples, bool):
        n_components = 4  # keep the leave-one-out search out of the fuzz loop (it is tested elsewhere)
    try:
        reference = fit_reference_distribution(
            load_example_demonstrations(),
            n_phases=n_phases,
            n_components=n_components,
            n_samples=n_samples,
            init=init,
            rng=np.random.default_rng(0),
        )
    except SctqpError:
        return
    assert reference.n_points == n_phases and reference.dim == 3
    assert np.all(np.isfinite(reference.means)) and np.all(np.linalg.eigvalsh(reference.covariances) > 0.0)
