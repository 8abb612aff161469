"""The correction mode a user steers (issue 8): where, how wide, the shape a user feels, a regular tube, and
correction inside a template. Real KMP, cylinder, controller and MuJoCo; no mocks."""

from __future__ import annotations

import numpy as np
import pytest

from sctqp.control import LinearVelocityMapping
from sctqp.demos import load_example_demonstrations
from sctqp.errors import InvalidParameterError
from sctqp.learning import KMP
from sctqp.skills import DEFAULT_CORRECTION_METHOD, Skill
from sctqp.templates import SharedControlTemplate, TemplateState, Transition, phase_reached
from sctqp.templates.supervisors import CorrectionSupervisor, TemplateSupervisor

GRID = np.linspace(0.0, 1.0, 1001)
DIRECTIONS = [np.array(v, dtype=float) for v in np.vstack([np.eye(3), -np.eye(3)])]


@pytest.fixture(scope="module")
def skill() -> Skill:
    return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))


def _push(kmp: KMP, s_hat: float, u: np.ndarray, method: str, seconds: float = 0.5) -> np.ndarray:
    """(G, 3) displacement of the mean after a full command ``u`` held ``seconds`` at 50 Hz."""
    model = kmp.copy()
    model.clear_corrections()
    before = model.predict_mean(GRID)
    model.start_correction(s_hat, method=method)
    for _ in range(round(seconds * 50)):
        model.apply_correction_command(u, 0.02)
    return model.predict_mean(GRID) - before


def test_the_default_is_the_arc_bump() -> None:
    assert DEFAULT_CORRECTION_METHOD == "arc_bump"


@pytest.mark.parametrize("s_hat", [0.1, 0.3, 0.5, 0.7, 0.9])
def test_the_arc_bump_meets_the_users_numbers(skill: Skill, s_hat: float) -> None:
    """No lobe beyond 5 % of the push, direction within 5 degrees wherever the path moves by more than 10 %
    of the peak, the same speed at every correction point (within 20 %: here exactly correction_speed)."""
    for u in DIRECTIONS:
        moved = _push(skill.kmp, s_hat, u, "arc_bump")
        along = moved @ u
        peak = along.max()
        assert peak == pytest.approx(0.5 * skill.kmp.correction_speed, rel=0.2)
        assert -along.min() <= 0.05 * peak
        norms = np.linalg.norm(moved, axis=1)
        big = norms > 0.1 * norms.max()
        cosine = np.clip(along[big] / norms[big], -1.0, 1.0)
        assert np.degrees(np.arccos(cosine)).max() <= 5.0


def test_eq2_is_what_the_issue_measured_and_fails_those_numbers(skill: Skill) -> None:
    """The paper's method is kept as is: its lobe and direction error are the issue's (so the comparison is
    against the real eq. 2, not a weakened one)."""
    moved = _push(skill.kmp, 0.5, np.array([0.0, 0.0, 1.0]), "paper_eq2", seconds=1.0)
    along = moved[:, 2]
    assert along.max() == pytest.approx(0.087, abs=0.003)  # +87 mm in 1 s
    assert 0.15 <= -along.min() / along.max() <= 0.25  # the 17-21 % lobe


def test_the_bump_width_is_in_metres_of_path(skill: Skill) -> None:
    kmp = skill.kmp.copy()
    mean = kmp.predict_mean(GRID)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(mean, axis=0), axis=1))])
    for width in (0.05, 0.1, 0.15):
        kmp.clear_corrections()
        kmp.start_correction(0.5, method="arc_bump", width=width)
        kmp.apply_correction_command([0.0, 1.0, 0.0], 0.2)
        shift = kmp.predict_mean(GRID)[:, 1] - mean[:, 1]
        half = arc[shift >= 0.5 * shift.max()]
        assert half.max() - half.min() == pytest.approx(width, rel=0.1)
    with pytest.raises(InvalidParameterError, match="width"):
        kmp.start_correction(0.5, method="arc_bump", width=0.0)
    with pytest.raises(InvalidParameterError, match="method"):
        kmp.start_correction(0.5, method="bump")


def test_the_bump_keeps_the_covariance_and_its_section_velocity_is_the_mean_motion(skill: Skill) -> None:
    model = Skill(skill.kmp.copy())
    covariance = model.kmp.predict_covariance(GRID)
    model.begin_correction(0.6, width=0.08)
    probe = np.array([0.5, 0.6, 0.7])
    before = model.kmp.predict_mean(probe)
    model.correct([0.3, -0.5, 0.8], 0.02)
    expected = (model.kmp.predict_mean(probe) - before) / 0.02
    for k, s in enumerate(probe):
        np.testing.assert_allclose(model.section_velocity(float(s), 0.02), expected[k], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(model.kmp.predict_covariance(GRID), covariance)


def test_a_correction_can_start_at_any_phase_and_the_preview_is_on_the_mean(skill: Skill) -> None:
    model = Skill(skill.kmp.copy())
    for phase in (0.0, 0.25, 0.8, 1.0):
        np.testing.assert_allclose(model.preview_position(phase), model.kmp.predict_mean([phase])[0])
    model.begin_correction(0.8)
    model.correct([0.0, 0.0, 1.0], 0.1)
    moved = model.kmp.predict_mean([0.8])[0] - model.kmp.predict_mean_without_corrections([0.8])[0]
    np.testing.assert_allclose(moved, [0.0, 0.0, 0.1 * model.kmp.correction_speed], atol=1e-9)
    with pytest.raises(InvalidParameterError, match="preview phase"):
        model.preview_position(1.5)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["arc_bump", "paper_eq2"])
def test_the_tube_never_folds_under_pushes_up_to_10_cm(skill: Skill, method: str) -> None:
    """10 cm of command in every direction at correction points across [0.1, 0.9]: every step leaves every
    fold level >= 1, and a step cut short is reported."""
    limited = 0
    for s_hat in (0.1, 0.3, 0.5, 0.7, 0.9):
        for u in DIRECTIONS:
            model = Skill(skill.kmp.copy())
            model.begin_correction(s_hat, method=method)
            for _ in range(10):  # 10 x 1 cm of command (the mean moves up to 1 cm per step)
                model.correct(u, 0.01 / model.kmp.correction_speed)
                report = model.last_step_report
                assert report is not None and report.min_fold_level >= 1.0
                assert model.cylinder.fold_levels().min() >= 1.0
                assert report.limited == (report.fraction < 1.0)
                limited += int(report.limited)
    assert limited > 0  # the limiter did act (folding starts below 10 cm)


def test_a_limited_step_is_the_largest_safe_fraction(skill: Skill) -> None:
    model = Skill(skill.kmp.copy())
    model.begin_correction(0.5)
    while True:
        model.correct([0.0, 0.0, 1.0], 0.1)
        if model.last_step_report.limited:
            break
    fraction = model.last_step_report.fraction
    assert 0.0 <= fraction < 1.0
    assert model.cylinder.fold_levels().min() >= 1.0
    probe = Skill(model.kmp.copy())
    probe.fold_floor = -np.inf
    probe.correct([0.0, 0.0, 1.0], 0.1 * min(1.0, 1.0 - fraction + 0.01))  # a bit more than allowed folds
    assert probe.cylinder.fold_levels().min() < 1.0 + 1e-2


def test_the_supervisor_places_the_preview_then_corrects_there(skill: Skill) -> None:
    """Closed loop on the Panda: placing moves the preview ahead along the skill with one input axis (the
    arm holds), the correction starts there, and the tube stays unfolded."""
    from sctqp.sim.scenarios import build_panda_setup
    from sctqp.sim.users import ConstantUser, ScheduledUser

    model = Skill(skill.kmp.copy())
    setup = build_panda_setup(rng=np.random.default_rng(4), skill=model)
    user = ScheduledUser([(0.0, ConstantUser([1.0, 0.0, 0.0])), (1.5, ConstantUser([0.0, 0.0, 1.0]))])
    supervisor = CorrectionSupervisor(
        model, setup.controller, user, triggers=[0.5, 1.5, 2.5], placement=True, place_rate=0.3
    )
    modes = []

    def recording(t, observation):
        out = supervisor(t, observation)
        modes.append(supervisor.mode)
        return out

    rollout = setup.loop.run(recording, 3.0, q0=setup.q_start)
    (log,) = supervisor.log
    start_phase = float(rollout.phase[int(0.5 / rollout.control_period)])
    assert log.phase == pytest.approx(start_phase + 0.3, abs=0.02)  # 1 s of full axis-0 at 0.3 phase/s
    assert "placing" in modes and "correcting" in modes and modes[-1] == "off"
    moved = (
        model.kmp.predict_mean([log.phase])[0] - model.kmp.predict_mean_without_corrections([log.phase])[0]
    )
    assert moved[2] == pytest.approx(model.kmp.correction_speed * log.applied_time, rel=1e-6)
    assert moved[2] > 0.05
    assert log.min_fold_level >= 1.0 and model.cylinder.fold_levels().min() >= 1.0
    during = slice(int(0.6 / rollout.control_period), int(2.4 / rollout.control_period))
    speeds = np.linalg.norm(np.diff(rollout.ee_position[during], axis=0), axis=1) / rollout.control_period
    assert speeds.max() < 0.02  # the arm held while placing and correcting


def test_any_template_state_enters_and_leaves_the_correction_mode(skill: Skill) -> None:
    """A correction toggled in the second state of a template deforms that state's skill, and the controller
    enforces the deformed tube (then and when the state is entered again)."""
    from sctqp.sim.scenarios import build_panda_setup
    from sctqp.sim.users import AlongDirectrixUser, ConstantUser, ScheduledUser

    first = Skill(skill.kmp.copy(), name="first")
    second = Skill(skill.kmp.copy(), name="second")
    template = SharedControlTemplate(
        [
            TemplateState(
                "first", first, LinearVelocityMapping("world"), [Transition("second", phase_reached(0.0))]
            ),
            TemplateState("second", second, LinearVelocityMapping("world")),
        ],
        initial="first",
    )
    setup = build_panda_setup(rng=np.random.default_rng(4), skill=first)
    template.attach(setup.controller)
    along = AlongDirectrixUser(frame="world")
    user = ScheduledUser([(0.0, along), (0.5, ConstantUser([0.0, 1.0, 0.0])), (1.5, along)])
    supervisor = TemplateSupervisor(
        template, user, correction_triggers=[0.5, 1.5], controller=setup.controller
    )
    setup.loop.run(supervisor, 2.0, q0=setup.q_start)
    assert [c.target for c in supervisor.changes] == ["second"]
    (log,) = supervisor.correction.log
    assert log.skill == "second" and log.end_time == pytest.approx(1.5)
    assert not first.kmp.corrections and len(second.kmp.corrections) == 1
    assert np.abs(second.directrix_displacement()).max() > 0.03
    assert setup.controller.cylinder is second.cylinder
    with pytest.raises(InvalidParameterError, match="controller"):
        TemplateSupervisor(template, user, correction_triggers=[1.0])


def test_supervisor_options_are_validated(skill: Skill) -> None:
    from sctqp.sim.users import ConstantUser

    user = ConstantUser([0.0, 0.0, 0.0])

    class Holder:
        def set_cylinder(self, cylinder, section_velocity=None) -> None:
            self.cylinder = cylinder

    for kwargs, name in [
        ({"method": "spline"}, "method"),
        ({"width": -0.1}, "width"),
        ({"width": True}, "width"),
        ({"placement": 1}, "placement"),
        ({"place_axis": 3}, "place_axis"),
        ({"place_rate": 0.0}, "place_rate"),
        ({"skill_source": 5}, "skill_source"),
    ]:
        with pytest.raises(InvalidParameterError, match=name):
            CorrectionSupervisor(skill, Holder(), user, [1.0], **kwargs)


def test_a_bump_correction_survives_a_via_point(skill: Skill) -> None:
    """After a via-point the corrections are re-projected: the bump keeps its amount and still moves the mean
    at s_hat by exactly that amount (the normalisation is recomputed on the new factor)."""
    kmp = skill.kmp.copy()
    kmp.start_correction(0.4, method="arc_bump", width=0.08)
    kmp.apply_correction_command([0.0, 1.0, 0.0], 0.3)
    amount = kmp.corrections[0][1]
    kmp.add_via_point(0.8, kmp.predict_mean([0.8])[0], 1e-6 * np.eye(3), tolerance=0.0)
    np.testing.assert_array_equal(kmp.corrections[0][1], amount)
    moved = kmp.predict_mean([0.4])[0] - kmp.predict_mean_without_corrections([0.4])[0]
    np.testing.assert_allclose(moved, amount, atol=1e-9)
    np.testing.assert_allclose(kmp.correction_response([0.4], 0)[0], np.eye(3), atol=1e-9)


def test_the_preview_and_profile_figures_are_written(skill: Skill, tmp_path) -> None:
    from sctqp.viz.figures import plot_correction_preview, plot_correction_profiles

    corrected = Skill(skill.kmp.copy())
    corrected.begin_correction(0.55)
    corrected.correct([0.0, 0.0, 1.0], 0.3)
    out = plot_correction_preview(tmp_path / "preview.png", skill, 0.3, 0.55, corrected=corrected)
    assert out.stat().st_size > 10_000
    grid = np.linspace(0.0, 1.0, 11)
    out = plot_correction_profiles(
        tmp_path / "profiles.png", grid, {"a": grid * 0.01}, 0.5, speeds={"a": (grid, grid * 0.1)}
    )
    assert out.stat().st_size > 10_000
