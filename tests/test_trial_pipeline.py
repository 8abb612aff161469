"""The trial pipeline's stages, each on its own (real MuJoCo, pinocchio and proxsuite): the world, the
conditions, the view, the buttons, the metrics and the judge; and the study's front end as a loop over it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sctqp.errors import InvalidParameterError
from sctqp.study.trial import run_trial
from sctqp.tasks.pick import PREGRASP_OFFSET, bottle_base, place_bottle
from sctqp.trials import CONDITIONS, Trial, TrialSettings, UserOutput, build_world, make_condition
from sctqp.trials.conditions import Autonomous, Teleoperation, Template
from sctqp.trials.corrections import DrivingCorrection
from sctqp.trials.metrics import TrialMetrics
from sctqp.trials.view import PersonView


def idle(view: PersonView) -> UserOutput:
    return UserOutput(np.zeros(3))


def test_the_world_places_the_bottle_anchors_the_skills_at_its_perceived_pose_and_starts_the_hand_there() -> (
    None
):
    world = build_world(TrialSettings("T2", "C2", seed=3, perception_error=0.02))
    world.place()
    true, perceived = world.setup.bottle_base, world.setup.perceived_base
    assert 0.0 <= np.linalg.norm(true[:2] - (0.6, 0.0)) <= 0.1
    assert np.linalg.norm(perceived - true) == pytest.approx(0.02)
    np.testing.assert_allclose(bottle_base(world.arm), true, atol=1e-9)
    goal = world.skills["approach"].cylinder.centers[-1]
    assert np.linalg.norm(goal - (perceived + PREGRASP_OFFSET)) < 0.02  # the approach ends above the belief
    start = world.skills["approach"].kmp.predict_mean([0.02])[0]
    assert np.linalg.norm(world.arm.ee_position() - start) < 0.01


def test_a_skill_given_in_the_settings_replaces_the_tasks_own() -> None:
    other = build_world(TrialSettings("T1", "C2")).skills["lift"]
    world = build_world(TrialSettings("T1", "C2", skills={"approach": other}))
    assert world.skills["approach"] is other


@pytest.mark.parametrize(
    ("name", "kind", "template", "user_gripper"),
    [
        ("C0", Teleoperation, False, True),
        ("C1", Template, True, True),
        ("C2", Template, True, False),
        ("C3", Template, True, False),
        ("C3b", Template, True, False),
        ("auto", Autonomous, True, False),
    ],
)
def test_each_condition_builds_its_controller_and_template(
    name: str, kind: type, template: bool, user_gripper: bool
) -> None:
    condition = make_condition(name)
    assert isinstance(condition, kind) and condition.name == name
    assert condition.user_gripper is user_gripper
    world = build_world(TrialSettings("T1", name))
    controller, built = condition.build(world)
    assert (built is not None) is template
    if built is None:  # C0: the workspace tube never constrains
        assert controller.cylinder.section_areas().min() > 1.0
    else:
        assert built.active.name == "approach"
        assert controller.cylinder is world.skills["approach"].cylinder
        descend = next(s for s in built.states if s.name == "descend")
        assert any("closed the gripper" in t.description for t in descend.transitions) is user_gripper
    with pytest.raises(InvalidParameterError, match="condition must be one of"):
        make_condition("C9")
    assert set(CONDITIONS) == {"C0", "C1", "C2", "C3", "C3b", "auto"}
    assert make_condition(name).corrects is (name in ("C3", "C3b"))


def test_a_template_given_in_the_settings_replaces_the_tasks_own() -> None:
    from sctqp.tasks.pick.template import build_pick_states

    calls = []

    def only_approach_and_descend(skills, options):  # type: ignore[no-untyped-def]
        calls.append((sorted(skills), options.user_gripper))
        template = build_pick_states(skills, user_gripper=options.user_gripper)
        template.go_to(0.0, "descend", "the settings' template starts in descend")
        return template

    trial = Trial(TrialSettings("T1", "C2", template=only_approach_and_descend))
    assert calls == [(["approach", "descend", "lift"], False)]
    assert trial.template is not None and trial.template.active.name == "descend"
    assert Trial(TrialSettings("T1", "C0", template=only_approach_and_descend)).template is None  # none in C0
    assert len(calls) == 1
    with pytest.raises(InvalidParameterError, match="template must be a function"):
        TrialSettings("T1", "C2", template="pick.toml")  # type: ignore[arg-type]


def test_the_view_shows_the_scene_as_a_person_sees_it_and_nothing_of_the_tube() -> None:
    trial = Trial(TrialSettings("T3", "C3", seed=1, interface="2axis"))
    seen: list[PersonView] = []
    trial.tick(lambda view: seen.append(view) or UserOutput(np.zeros(3)))
    view = seen[0]
    np.testing.assert_allclose(view.objects["bottle"], trial.world.setup.bottle_base, atol=1e-9)
    assert set(view.objects) == {"bottle", "box"} and view.object_sizes["bottle"].tolist() == [
        0.07,
        0.07,
        0.2,
    ]
    assert view.state == "approach" and view.joystick_mode == "xy" and not view.correcting
    assert view.gripper_opening > 0.05  # open
    assert set(PersonView.__dataclass_fields__) == {
        "time",
        "ee_position",
        "gripper_opening",
        "objects",
        "object_sizes",
        "state",
        "joystick_mode",
        "correcting",
    }


def test_buttons_switch_the_joystick_mode_toggle_the_gripper_step_back_and_start_a_correction() -> None:
    trial = Trial(TrialSettings("T1", "C0", interface="2axis"))
    trial.tick(lambda view: UserOutput(np.zeros(3), frozenset({"mode", "gripper"})))
    assert trial.joystick_mode == "z" and trial.metrics.mode_switches == 1
    assert trial.gripper.target < 0.5 * (trial.gripper.open_opening + trial.gripper.closed_opening)
    # z mode: the 2-axis stick's y axis drives z
    trial.tick(lambda view: UserOutput(np.array([0.0, 1.0, 0.0])))
    assert trial.command.tolist() == [0.0, 0.0, 1.0]
    c2 = Trial(TrialSettings("T1", "C2"))
    c2.template.go_to(0.0, "descend", "test")
    c2.tick(lambda view: UserOutput(np.zeros(3), frozenset({"back"})))
    assert c2.template.active.name == "approach" and c2.metrics.states[-1] == "approach"
    c3 = Trial(TrialSettings("T1", "C3"))
    assert isinstance(c3.correction, DrivingCorrection)
    c3.tick(lambda view: UserOutput(np.zeros(3), frozenset({"correct"})))
    assert c3.correction.engaged and c3.correction.started == 1
    seen: list[PersonView] = []
    c3.tick(lambda view: seen.append(view) or UserOutput(np.zeros(3), frozenset({"correct"})))
    assert seen[0].correcting and not c3.correction.engaged


def test_the_autonomous_reference_ignores_its_user_and_moves_along_the_tube() -> None:
    trial = Trial(TrialSettings("T1", "auto"))
    start = trial.arm.ee_position().copy()
    for _ in range(50):
        trial.tick(lambda view: UserOutput(np.array([-1.0, -1.0, -1.0])))
    assert trial.last_step is not None
    assert np.linalg.norm(trial.arm.ee_position() - start) > 0.02
    assert trial.metrics.effort == pytest.approx(50 * 0.01)  # the user's device was still measured


def test_metrics_clip_the_effort_skip_non_finite_commands_and_sum_the_path() -> None:
    metrics = TrialMetrics(np.zeros(3, dtype=bool), 0, (), np.zeros(3))
    metrics.record_effort(np.array([2.0, 0.0, 0.0]), 0.01)
    metrics.record_effort(np.array([0.3, 0.4, 0.0]), 0.01)
    metrics.record_effort(np.array([math.nan, 0.0, 0.0]), 0.01)
    metrics.record_effort("up", 0.01)
    assert metrics.effort == pytest.approx(0.01 + 0.005)
    metrics.record_motion(np.array([0.3, 0.4, 0.0]))
    metrics.record_motion(np.array([0.3, 0.4, 1.0]))
    assert metrics.path_length == pytest.approx(1.5)


def test_the_judge_ends_a_trial_at_success_and_when_the_bottle_falls() -> None:
    trial = Trial(TrialSettings("T1", "C0"))
    base = trial.world.setup.bottle_base
    place_bottle(trial.arm, base + np.array([0.0, 0.0, 0.12]))  # as if lifted 12 cm
    assert trial._judge() and trial.success and trial.time_s == pytest.approx(0.01)
    fallen = Trial(TrialSettings("T1", "C0", stop_on_success=False))
    joint = fallen.arm.model.joint("bottle_free")
    address = int(joint.qposadr[0])
    fallen.arm.data.qpos[address + 3 : address + 7] = [math.cos(0.7), math.sin(0.7), 0.0, 0.0]  # 80 deg
    import mujoco

    mujoco.mj_forward(fallen.arm.model, fallen.arm.data)
    assert fallen._judge() and not fallen.success and fallen.monitor.failed


def test_run_trial_is_the_trial_loop_to_its_end() -> None:
    settings = TrialSettings("T1", "C2", seed=2, max_time=3.0)
    trial = Trial(settings)
    while not trial.done:
        trial.tick(idle)
    looped = trial.result()
    ran = run_trial("T1", "C2", idle, 2, max_time=3.0)
    assert ran.row() == looped.row() and ran.states == looped.states
    assert ran.simulated_s == pytest.approx(3.0) and not ran.success


def test_restart_puts_the_arm_the_objects_and_the_template_back() -> None:
    trial = Trial(TrialSettings("T1", "C2"))
    start = trial.arm.ee_position().copy()
    for _ in range(30):
        trial.tick(lambda view: UserOutput(np.array([1.0, 0.0, 0.0])))
    trial.template.go_to(trial.time, "lift", "test")
    trial.restart()
    assert trial.template.active.name == "approach"
    np.testing.assert_allclose(trial.arm.ee_position(), start, atol=1e-6)
    np.testing.assert_allclose(bottle_base(trial.arm), trial.world.setup.bottle_base, atol=1e-9)
