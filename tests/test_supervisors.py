"""SCT and correction mode in the MuJoCo closed loop (real controller, real proxsuite, real physics)."""

from __future__ import annotations

import numpy as np
import pytest

from sctqp.control.input_mapping import LinearVelocityMapping
from sctqp.demos import load_example_demonstrations
from sctqp.demos.lift import make_lift_demonstrations
from sctqp.errors import InvalidParameterError
from sctqp.sim.scenarios import build_panda_setup
from sctqp.sim.users import AlongDirectrixUser, ConstantUser, ScheduledUser
from sctqp.skills import Skill
from sctqp.templates import SharedControlTemplate, TemplateState, Transition, all_of, near_end, phase_reached
from sctqp.templates.supervisors import CorrectionSupervisor, TemplateSupervisor, correction_command

LEVEL_TOLERANCE = 1.02  # the closed-loop tolerance stated in tests/test_closed_loop.py
DEPTH_TOLERANCE = 0.5e-3  # m beyond the wall: near the goal the tube is ~4 mm wide, 2 % of it is 0.08 mm


@pytest.fixture(scope="module")
def approach_skill() -> Skill:
    return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), name="approach")


@pytest.mark.slow
def test_pick_template_switches_to_lift_at_the_goal_and_lifts(approach_skill: Skill) -> None:
    approach = Skill(approach_skill.kmp.copy(), name="approach")
    goal = approach.cylinder.centers[-1]
    lift = Skill.learn(
        make_lift_demonstrations(rng=np.random.default_rng(1), start=goal),
        rng=np.random.default_rng(2),
        n_components=4,
        name="lift",
    )
    setup = build_panda_setup(rng=np.random.default_rng(3), skill=approach)
    template = SharedControlTemplate(
        [
            TemplateState(
                "approach",
                approach,
                LinearVelocityMapping("world"),
                [
                    Transition(
                        "lift", all_of(phase_reached(0.9), near_end(approach, 0.01)), "at the grasp pose"
                    )
                ],
                gripper="open",
            ),
            TemplateState("lift", lift, LinearVelocityMapping("world"), gripper="close"),
        ],
        initial="approach",
    )
    template.attach(setup.controller)
    supervisor = TemplateSupervisor(template, AlongDirectrixUser(frame="world"), gripper=setup.arm.gripper)
    rollout = setup.loop.run(supervisor, 8.0, q0=setup.q_start)
    assert [(c.source, c.target) for c in supervisor.changes] == [("approach", "lift")]
    switch = round(supervisor.changes[0].time / rollout.control_period)
    assert np.linalg.norm(rollout.ee_position[switch] - goal) < 0.0101
    # inside the approach cylinder until the switch
    assert np.nanmax(rollout.level[:switch]) <= LEVEL_TOLERANCE
    # the lift cylinder starts narrower than the approach one ends: a point inside the approach tube may be
    # outside the lift tube; the controller then recovers at the bounded recovery speed, within 0.5 s
    recovered = switch + int(0.5 / rollout.control_period)
    assert np.nanmax(rollout.level[recovered:]) <= LEVEL_TOLERANCE
    assert rollout.ee_speed()[switch:].max() < 0.25  # ISO 10218 reduced speed, recovery included
    # after the switch the arm goes up the lift skill and ends near its top
    assert rollout.ee_position[-1, 2] > goal[2] + 0.1
    # the gripper was closed on entering "lift", to the closed end of its actuator's range
    assert setup.arm.data.actuator("gripper").ctrl[0] == setup.arm.gripper.closed_opening == 0.0
    assert not setup.arm.data.warning.number.any()


@pytest.mark.slow
def test_correction_mode_deforms_the_skill_holds_the_arm_and_resumes_on_the_adapted_cylinder(
    approach_skill: Skill,
) -> None:
    skill = Skill(approach_skill.kmp.copy(), name="approach")
    setup = build_panda_setup(rng=np.random.default_rng(4), skill=skill)
    along = AlongDirectrixUser(frame="world")
    user = ScheduledUser([(0.0, along), (1.0, ConstantUser([0.0, 0.0, 1.0])), (3.0, along)])
    supervisor = CorrectionSupervisor(skill, setup.controller, user, triggers=[1.0, 3.0], method="paper_eq2")
    rollout = setup.loop.run(supervisor, 6.0, q0=setup.q_start)
    (log,) = supervisor.log
    assert log.end_time == pytest.approx(3.0) and log.updates >= 95  # 50 Hz over 2 s
    # the directrix moved up at s_hat by eq. (2): P(s_hat, s_hat) alpha integral(u)
    kmp = skill.kmp
    projector = kmp.correction_projector([log.phase], log.phase)[0]
    # a step that would fold the tube is cut short: log.applied_time s of command were integrated
    assert 0.2 < log.applied_time <= (log.updates - 1) / supervisor.update_rate + 1e-12
    assert skill.cylinder.fold_levels().min() >= 1.0
    integral = np.array([0.0, 0.0, 1.0]) * log.applied_time
    expected = projector @ (kmp.correction_gain * integral)
    moved = kmp.predict_mean([log.phase])[0] - kmp.predict_mean_without_corrections([log.phase])[0]
    np.testing.assert_allclose(moved, expected, rtol=1e-6, atol=1e-9)
    assert moved[2] > 1e-3
    # the arm holds during the correction (commands go to the skill), then moves again
    during = slice(int(1.2 / rollout.control_period), int(2.9 / rollout.control_period))
    speeds = np.linalg.norm(np.diff(rollout.ee_position[during], axis=0), axis=1) / rollout.control_period
    assert speeds.max() < 0.02
    after = rollout.ee_position[-1] - rollout.ee_position[int(3.0 / rollout.control_period)]
    assert np.linalg.norm(after) > 0.05
    # the controller now enforces the adapted cylinder, and the arm stayed inside whatever was active
    assert setup.controller.cylinder is skill.cylinder
    assert not np.allclose(skill.cylinder.centers, skill.original_cylinder.centers)
    resumed = int(3.0 / rollout.control_period)
    assert np.nanmax(rollout.level[:resumed]) <= LEVEL_TOLERANCE
    assert rollout.depth_beyond_wall(skill.cylinder, slice(resumed, None, 5)) <= DEPTH_TOLERANCE


def test_correction_triggers_must_increase(approach_skill: Skill) -> None:
    with pytest.raises(InvalidParameterError, match="strictly increasing"):
        CorrectionSupervisor(approach_skill, None, ConstantUser([0, 0, 0]), triggers=[2.0, 1.0])


@pytest.mark.slow
def test_pick_template_grasps_and_lifts_the_bottle(approach_skill: Skill) -> None:
    """Fig. 1 of the paper in simulation: approach, descend, grasp, lift, driven by a user pushing forward."""
    from sctqp.tasks.pick import build_pick_template

    rng = np.random.default_rng(6)
    approach = Skill(approach_skill.kmp.copy(), name="approach")
    setup = build_panda_setup(rng=rng, skill=approach)
    template, skills = build_pick_template(approach, rng=rng)
    template.attach(setup.controller)
    supervisor = TemplateSupervisor(template, AlongDirectrixUser(frame="world"), gripper=setup.arm.gripper)
    bottle = setup.arm.data.body("bottle")
    start_height = float(bottle.xpos[2])
    rollout = setup.loop.run(supervisor, 10.0, q0=setup.q_start)
    assert [c.target for c in supervisor.changes] == ["descend", "grasp", "lift", "hold"]
    assert float(bottle.xpos[2]) - start_height > 0.15  # carried up with the hand
    period = rollout.control_period
    lifting = slice(
        round(supervisor.changes[2].time / period) + 500, round(supervisor.changes[3].time / period)
    )
    assert rollout.depth_beyond_wall(skills["lift"].cylinder, lifting) <= DEPTH_TOLERANCE
    # after the last state the arm holds, although the user keeps pushing along the directrix
    held = rollout.ee_position[round(supervisor.changes[3].time / period) + 500 :]
    assert held.shape[0] > 1000
    assert np.linalg.norm(held[1000:] - held[:-1000], axis=1).max() <= 0.0001  # <= 0.1 mm in any second
    assert rollout.joint_limit_violation() == 0.0
    assert not setup.arm.data.warning.number.any()


@pytest.mark.slow
def test_pick_template_has_a_way_back_and_a_fallback_in_every_state(approach_skill: Skill) -> None:
    from sctqp.tasks.pick import build_pick_template

    template, _ = build_pick_template(
        Skill(approach_skill.kmp.copy(), name="approach"), rng=np.random.default_rng(6)
    )
    by_name = {state.name: state for state in template.states}
    for state in template.states:
        if state.name != "approach":
            assert state.back is not None, state.name
        # every state moves on, holds the arm, or is the manual fallback the user is in charge of
        assert state.holds or state.transitions or state.user_gripper, state.name
    assert by_name["hold"].holds
    assert by_name["manual"].user_gripper and not by_name["manual"].holds
    # time alone leaves every state within 10 s, but the final one holding the bottle and the fallback
    assert set(template.untimed_states(10.0)) == {"hold", "manual"}
    assert by_name["manual"].skill.cylinder.levels(np.array([[0.6, 0.0, 0.05], [0.2, -0.5, 0.8]])).max() < 0.5


class _ArrayRaises:
    """A user object whose conversion to an array fails with an unusual error."""

    def __array__(self, dtype=None, copy=None):
        raise RuntimeError("broken joystick driver")


#: Commands that are not a finite real (3,) array, each as a user might return it.
GARBAGE_COMMANDS = [
    "abc",
    {"x": 1},
    np.full(3, np.nan),
    np.array([np.inf, 0.0, 0.0]),
    np.full(2, 0.5),
    np.zeros((3, 1)),
    ["1", "0", "0"],
    [True, False, True],
    np.array([1j, 0, 0]),
    [0.1, None, 0.2],
    [[0.1], [0.2, 0.3]],
    object(),
    _ArrayRaises(),
    None,
]


def test_correction_commands_are_validated_like_the_tick_validates_them() -> None:
    for garbage in GARBAGE_COMMANDS:
        assert correction_command(garbage) is None, garbage
    np.testing.assert_array_equal(correction_command([0.5, -3, 2]), [0.5, -1.0, 1.0])  # clipped
    np.testing.assert_array_equal(correction_command(np.array([0, 1, 0], dtype=np.int32)), [0, 1, 0])


def test_a_user_sending_garbage_in_correction_mode_never_breaks_the_loop(approach_skill: Skill) -> None:
    """Garbage during a correction deforms nothing (zero correction) and raises nothing; the arm holds."""
    skill = Skill(approach_skill.kmp.copy(), name="approach")
    setup = build_panda_setup(rng=np.random.default_rng(7), skill=skill)
    along = AlongDirectrixUser(frame="world")

    def garbage(t: float, observation) -> object:
        return GARBAGE_COMMANDS[int(t * 1000) % len(GARBAGE_COMMANDS)]

    user = ScheduledUser([(0.0, along), (0.5, garbage), (1.5, along)])
    supervisor = CorrectionSupervisor(skill, setup.controller, user, triggers=[0.5, 1.5])
    rollout = setup.loop.run(supervisor, 2.5, q0=setup.q_start)
    (log,) = supervisor.log
    assert log.end_time == pytest.approx(1.5) and log.updates >= 48  # 50 Hz over 1 s, each one a zero step
    assert log.invalid_commands == log.updates and log.failed_updates == 0
    assert np.abs(skill.directrix_displacement()).max() == 0.0  # the skill did not move
    during = slice(int(0.7 / rollout.control_period), int(1.4 / rollout.control_period))
    speeds = np.linalg.norm(np.diff(rollout.ee_position[during], axis=0), axis=1) / rollout.control_period
    assert speeds.max() < 0.02  # the arm holds
    after = rollout.ee_position[-1] - rollout.ee_position[int(1.5 / rollout.control_period)]
    assert np.linalg.norm(after) > 0.03  # and moves again on the (unchanged) skill afterwards
    assert np.nanmax(rollout.level) <= LEVEL_TOLERANCE
    assert not setup.arm.data.warning.number.any()


def test_garbage_outside_correction_mode_is_invalid_input_for_the_tick(approach_skill: Skill) -> None:
    """The same kind of garbage outside correction mode reaches the tick, which reports INVALID_INPUT."""
    from sctqp.control.status import ControlStatus

    setup = build_panda_setup(rng=np.random.default_rng(8), skill=Skill(approach_skill.kmp.copy()))
    # (the tick reports INVALID_STATE, not INVALID_INPUT, for an object whose __array__ raises RuntimeError)
    unambiguous = ["abc", {"x": 1}, np.full(3, np.nan), np.full(2, 0.5), object()]

    def garbage(t: float, observation) -> object:
        return unambiguous[int(t * 1000) % len(unambiguous)]

    supervisor = CorrectionSupervisor(setup.skill, setup.controller, garbage, triggers=[])
    rollout = setup.loop.run(supervisor, 0.1, q0=setup.q_start)
    assert set(rollout.statuses()) == {ControlStatus.INVALID_INPUT}
    for command in unambiguous:
        assert correction_command(command) is None


def test_supervisor_arguments_are_checked(approach_skill: Skill) -> None:
    setup = build_panda_setup(rng=np.random.default_rng(9), skill=Skill(approach_skill.kmp.copy()))
    template = SharedControlTemplate(
        [TemplateState("only", setup.skill, LinearVelocityMapping(), gripper="open")], initial="only"
    )
    user = ConstantUser([0, 0, 0])
    with pytest.raises(InvalidParameterError, match=r"open\(\) and close\(\)"):
        TemplateSupervisor(template, user, gripper=setup.arm.set_gripper)  # a setter is not a gripper
    with pytest.raises(InvalidParameterError, match="SharedControlTemplate"):
        TemplateSupervisor("template", user)
    with pytest.raises(InvalidParameterError, match="user must be callable"):
        TemplateSupervisor(template, [0, 0, 0])
    with pytest.raises(InvalidParameterError, match="events must be"):
        TemplateSupervisor(template, user, events=[(float("nan"), "press")])
    with pytest.raises(InvalidParameterError, match="events must be"):
        TemplateSupervisor(template, user, events=["press"])
    with pytest.raises(InvalidParameterError, match="triggers must be"):
        CorrectionSupervisor(setup.skill, setup.controller, user, triggers=["soon"])
    with pytest.raises(InvalidParameterError, match="finite"):
        CorrectionSupervisor(setup.skill, setup.controller, user, triggers=[1.0, float("inf")])
    with pytest.raises(InvalidParameterError, match="update_rate"):
        CorrectionSupervisor(setup.skill, setup.controller, user, triggers=[], update_rate=0.0)
    with pytest.raises(InvalidParameterError, match="skill must be a Skill"):
        CorrectionSupervisor(setup.skill.cylinder, setup.controller, user, triggers=[])
    # the gripper opens to the open end of its actuator's range when the state is entered
    template.attach(setup.controller)
    setup.arm.gripper.close()
    supervisor = TemplateSupervisor(template, user, gripper=setup.arm.gripper)
    setup.loop.run(supervisor, 0.01, q0=setup.q_start)
    assert setup.arm.gripper.target == setup.arm.gripper.open_opening == 0.04


def test_a_correction_step_the_skill_refuses_is_logged_and_the_arm_holds(approach_skill: Skill) -> None:
    """Fault injection: a skill whose correct() fails; the loop goes on with the skill's cylinder, still."""

    class RefusingSkill(Skill):
        def correct(self, command, dt: float):
            raise InvalidParameterError("this skill refuses every correction step")

    skill = RefusingSkill(approach_skill.kmp.copy(), name="approach")
    setup = build_panda_setup(rng=np.random.default_rng(10), skill=skill)
    user = ConstantUser([0.0, 0.0, 1.0])
    supervisor = CorrectionSupervisor(skill, setup.controller, user, triggers=[0.2, 0.8])
    rollout = setup.loop.run(supervisor, 1.0, q0=setup.q_start)
    (log,) = supervisor.log
    assert log.updates == 0 and log.failed_updates >= 29  # 50 Hz over 0.6 s
    assert log.last_error == "InvalidParameterError: this skill refuses every correction step"
    assert setup.controller.cylinder is skill.cylinder and setup.controller.section_velocity is None
    during = slice(int(0.3 / rollout.control_period), int(0.8 / rollout.control_period))
    speeds = np.linalg.norm(np.diff(rollout.ee_position[during], axis=0), axis=1) / rollout.control_period
    assert speeds.max() < 0.02
