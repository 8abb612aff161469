"""Shared Control Templates: switching swaps the controller's cylinder and mapping; guards; validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sctqp.control.controller import SharedController
from sctqp.control.input_mapping import LinearVelocityMapping
from sctqp.demos import load_example_demonstrations
from sctqp.demos.lift import make_lift_demonstrations
from sctqp.errors import InvalidParameterError
from sctqp.learning import ReferenceDistribution
from sctqp.robot import RobotModel
from sctqp.skills import Skill
from sctqp.templates import (
    SharedControlTemplate,
    TemplateState,
    Transition,
    all_of,
    anchor_skill,
    any_of,
    event,
    near_end,
    phase_reached,
    time_in_state,
    transform_reference,
)


@pytest.fixture(scope="module")
def skills() -> tuple[Skill, Skill]:
    approach = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), n_sections=80)
    goal = approach.cylinder.centers[-1]
    lift = Skill.learn(
        make_lift_demonstrations(rng=np.random.default_rng(1), start=goal),
        rng=np.random.default_rng(2),
        n_components=4,
        n_sections=80,
    )
    return approach, lift


def pick_template(approach: Skill, lift: Skill) -> SharedControlTemplate:
    return SharedControlTemplate(
        [
            TemplateState(
                "approach",
                approach,
                LinearVelocityMapping("world"),
                [
                    Transition(
                        "lift", all_of(phase_reached(0.95), near_end(approach, 0.01)), "at the grasp pose"
                    )
                ],
                gripper="open",
            ),
            TemplateState(
                "lift",
                lift,
                LinearVelocityMapping("cylinder"),
                [Transition("approach", all_of(event("release"), time_in_state(0.5)), "released")],
                gripper="close",
            ),
        ],
        initial="approach",
    )


def test_lift_demonstrations_start_at_the_grasp_and_go_up() -> None:
    demos = make_lift_demonstrations(rng=np.random.default_rng(3), start=(0.6, 0.0, 0.3), height=0.15)
    for demo in demos:
        assert np.linalg.norm(demo.positions[0] - [0.6, 0.0, 0.3]) < 0.01
        assert 0.12 < demo.positions[-1, 2] - demo.positions[0, 2] < 0.18


@pytest.mark.slow
def test_transition_swaps_cylinder_and_mapping_and_requests_the_gripper(skills) -> None:
    approach, lift = skills
    template = pick_template(approach, lift)
    controller = SharedController(RobotModel.panda(), approach.cylinder)
    template.attach(controller)
    assert controller.cylinder is approach.cylinder
    assert template.take_gripper_action() == "open"
    assert template.take_gripper_action() is None  # once
    # far from the goal: no transition
    assert template.update(0.1, 0.5, 0.5, approach.cylinder.centers[40]) is None
    # at the goal but phase too low: still none (all_of)
    assert template.update(0.2, 0.5, 0.5, approach.cylinder.centers[-1]) is None
    change = template.update(0.3, 0.99, 0.5, approach.cylinder.centers[-1] + [0.0, 0.0, 0.004])
    assert change is not None and (change.source, change.target) == ("approach", "lift")
    assert template.active.name == "lift"
    assert controller.cylinder is lift.cylinder
    assert controller.mapping is template.active.mapping
    assert controller.phase_hint is None  # located afresh in the new cylinder
    assert template.take_gripper_action() == "close"
    # back only after the event and 0.5 s in state
    template.raise_event("release")
    assert template.update(0.5, 0.2, 0.5, lift.cylinder.centers[10]) is None
    assert template.update(0.81, 0.2, 0.5, lift.cylinder.centers[10]) is not None
    assert [c.target for c in template.history] == ["lift", "approach"]


def test_a_closed_loop_step_after_the_switch_is_located_in_the_new_cylinder(skills) -> None:
    approach, lift = skills
    robot = RobotModel.panda()
    template = pick_template(approach, lift)
    controller = SharedController(robot, approach.cylinder)
    template.attach(controller)
    template.update(0.0, 1.0, 0.5, approach.cylinder.centers[-1])
    from sctqp.robot.ik import solve_position_ik

    q = solve_position_ik(robot, lift.kmp.predict_mean([0.05])[0], robot.q_home)
    result = controller.step(q, np.array([1.0, 0.0, 0.0]), command_time=0.0, now=0.0)
    assert result.status.name == "OK"
    assert result.diagnostics.phase < 0.2
    # cylinder-frame mapping: forward command moves the end-effector up the lift directrix
    _, _, jacobian = robot.kinematics(q)
    ee_velocity = jacobian[:3] @ result.velocity
    assert ee_velocity[2] > 0.05


def test_invalid_templates_are_rejected(skills) -> None:
    approach, _ = skills
    state = TemplateState(
        "approach", approach, LinearVelocityMapping(), [Transition("nowhere", phase_reached(1.0))]
    )
    with pytest.raises(InvalidParameterError, match="unknown state 'nowhere'"):
        SharedControlTemplate([state], initial="approach")
    plain = TemplateState("approach", approach, LinearVelocityMapping())
    with pytest.raises(InvalidParameterError, match="initial state"):
        SharedControlTemplate([plain], initial="lift")
    with pytest.raises(InvalidParameterError, match="unique"):
        SharedControlTemplate([plain, plain], initial="approach")
    with pytest.raises(InvalidParameterError, match=r"\[0, 1\]"):
        phase_reached(1.5)


def test_template_construction_is_validated_once_with_clear_errors(skills) -> None:
    approach, lift = skills
    mapping = LinearVelocityMapping()
    with pytest.raises(InvalidParameterError, match="at least one state"):
        SharedControlTemplate([], initial="approach")
    with pytest.raises(InvalidParameterError, match="must be TemplateState objects"):
        SharedControlTemplate(["approach"], initial="approach")
    with pytest.raises(InvalidParameterError, match="sequence of TemplateState"):
        SharedControlTemplate("approach", initial="approach")
    first = TemplateState("approach", approach, mapping, [Transition("lift", phase_reached(0.9))])
    with pytest.raises(InvalidParameterError, match=r"repeated: \['approach'\]"):
        SharedControlTemplate([first, TemplateState("approach", lift, mapping)], initial="approach")
    with pytest.raises(InvalidParameterError, match=r"unknown state 'lift'; states are \['approach'\]"):
        SharedControlTemplate([first], initial="approach")
    # states and transitions check their own fields
    with pytest.raises(InvalidParameterError, match="name must be a non-empty string"):
        TemplateState("", approach, mapping)
    with pytest.raises(InvalidParameterError, match="skill must be a Skill"):
        TemplateState("approach", approach.cylinder, mapping)
    with pytest.raises(InvalidParameterError, match="mapping must be"):
        TemplateState("approach", approach, "world")
    with pytest.raises(InvalidParameterError, match="gripper must be 'open', 'close' or None"):
        TemplateState("approach", approach, mapping, gripper="half")
    with pytest.raises(InvalidParameterError, match="must be Transition objects"):
        TemplateState("approach", approach, mapping, ["lift"])
    with pytest.raises(InvalidParameterError, match="must be callable"):
        Transition("lift", 0.9)
    with pytest.raises(InvalidParameterError, match="target must be a non-empty string"):
        Transition("", phase_reached(0.9))
    with pytest.raises(InvalidParameterError, match="phase must be a number"):
        phase_reached("0.9")
    with pytest.raises(InvalidParameterError, match="seconds must be finite"):
        time_in_state(float("nan"))
    with pytest.raises(InvalidParameterError, match="event name"):
        event("")
    with pytest.raises(InvalidParameterError, match="takes guards"):
        all_of(phase_reached(0.5), True)
    # a valid template holds immutable copies: editing the list it was built from changes nothing
    states = [first, TemplateState("lift", lift, mapping)]
    template = SharedControlTemplate(states, initial="approach")
    states.clear()
    assert template.state_names == ["approach", "lift"] and isinstance(template.states, tuple)
    assert isinstance(template.states[0].transitions, tuple)
    with pytest.raises(InvalidParameterError, match="event name"):
        template.raise_event(None)


class _Recorder:
    """A TemplateController that records what the template sets."""

    def __init__(self) -> None:
        self.cylinders: list[object] = []

    def set_cylinder(self, cylinder, section_velocity=None) -> None:
        self.cylinders.append(cylinder)

    def set_mapping(self, mapping) -> None:
        pass

    def reset(self) -> None:
        pass


def test_step_back_returns_to_the_back_state_and_takes_its_gripper_action(skills) -> None:
    approach, lift = skills
    mapping = LinearVelocityMapping()
    template = SharedControlTemplate(
        [
            TemplateState("approach", approach, mapping, [Transition("lift", event("go"))], gripper="open"),
            TemplateState("lift", lift, mapping, gripper="close", back="approach", holds=True),
        ],
        initial="approach",
    )
    controller = _Recorder()
    template.attach(controller)
    assert template.take_gripper_action() == "open"
    assert template.step_back(0.5) is None  # approach has no way back
    template.raise_event("go")
    template.update(1.0, 0.0, 1.0, np.zeros(3))
    assert template.active.name == "lift" and template.holding
    assert template.take_gripper_action() == "close"
    change = template.step_back(2.0)
    assert change is not None and (change.source, change.target, change.reason) == (
        "lift",
        "approach",
        "back",
    )
    assert template.active.name == "approach" and not template.holding
    assert template.entered_at == 2.0 and template.take_gripper_action() == "open"
    assert controller.cylinders[-1] is approach.cylinder
    assert [c.target for c in template.history] == ["lift", "approach"]


def test_back_and_holds_are_validated(skills) -> None:
    approach, _ = skills
    mapping = LinearVelocityMapping()
    with pytest.raises(InvalidParameterError, match="steps back to unknown state 'nowhere'"):
        SharedControlTemplate([TemplateState("a", approach, mapping, back="nowhere")], initial="a")
    with pytest.raises(InvalidParameterError, match="back must be a non-empty string"):
        TemplateState("a", approach, mapping, back="")
    with pytest.raises(InvalidParameterError, match="holds must be a bool"):
        TemplateState("a", approach, mapping, holds=1)
    with pytest.raises(InvalidParameterError, match="any_of needs at least one guard"):
        any_of()
    with pytest.raises(InvalidParameterError, match="takes guards"):
        any_of(phase_reached(0.5), "late")


def test_any_of_is_a_time_out_fallback(skills) -> None:
    approach, _ = skills
    guard = any_of(near_end(approach, 0.001), time_in_state(5.0))
    far = approach.cylinder.centers[0]
    template = SharedControlTemplate(
        [
            TemplateState("a", approach, LinearVelocityMapping(), [Transition("b", guard)]),
            TemplateState("b", approach, LinearVelocityMapping()),
        ],
        initial="a",
    )
    assert template.update(4.9, 0.0, 1.0, far) is None
    assert template.update(5.0, 0.0, 1.0, far).target == "b"
    template.reset()
    assert template.update(0.1, 0.0, 1.0, approach.cylinder.centers[-1]).target == "b"


def test_transform_reference_moves_means_and_rotates_covariances(skills) -> None:
    approach, _ = skills
    reference = approach.kmp.original_reference
    angle = 0.7
    rotation = np.array(
        [[1.0, 0.0, 0.0], [0.0, np.cos(angle), -np.sin(angle)], [0.0, np.sin(angle), np.cos(angle)]]
    )
    translation = np.array([0.1, -0.2, 0.3])
    moved = transform_reference(reference, rotation, translation)
    assert np.array_equal(moved.phases, reference.phases)
    assert np.allclose(moved.means, reference.means @ rotation.T + translation, atol=1e-15)
    expected = rotation @ reference.covariances @ rotation.T
    assert np.allclose(moved.covariances, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
    back = transform_reference(moved, rotation.T, -rotation.T @ translation)
    assert np.allclose(back.means, reference.means, atol=1e-14)


@pytest.mark.slow
def test_anchoring_at_the_identity_gives_the_same_skill(skills) -> None:
    approach, _ = skills
    same = anchor_skill(approach, np.eye(3), np.zeros(3), name="copy")
    phases = np.linspace(0.0, 1.0, 11)
    assert same.name == "copy" and same.n_sections == approach.n_sections
    assert np.allclose(same.kmp.predict_mean(phases), approach.kmp.predict_mean(phases), rtol=0, atol=1e-12)
    assert np.allclose(same.cylinder.centers, approach.cylinder.centers, rtol=0, atol=1e-12)


def test_anchor_skill_rejects_bad_transforms(skills) -> None:
    approach, _ = skills
    with pytest.raises(InvalidParameterError, match="proper rotation"):
        anchor_skill(approach, np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(InvalidParameterError, match="proper rotation"):
        anchor_skill(approach, 2.0 * np.eye(3), np.zeros(3))
    with pytest.raises(InvalidParameterError, match=r"finite \(3, 3\) array"):
        anchor_skill(approach, np.eye(2), np.zeros(3))
    with pytest.raises(InvalidParameterError, match="translation must be a finite"):
        anchor_skill(approach, np.eye(3), [0.0, np.nan, 0.0])
    with pytest.raises(InvalidParameterError, match="skill must be a Skill"):
        anchor_skill(approach.kmp, np.eye(3), np.zeros(3))
    flat = ReferenceDistribution(np.array([0.0, 1.0]), np.zeros((2, 2)), np.repeat(np.eye(2)[None], 2, 0))
    with pytest.raises(InvalidParameterError, match="3-D ReferenceDistribution"):
        transform_reference(flat, np.eye(3), np.zeros(3))


def test_orientation_cone_follows_the_active_state(skills) -> None:
    """A state's orientation_cone becomes the controller's OrientationCone reference on entry; a state without
    one turns the cone off; templates with cones need such a block (one set per state, not captured)."""
    from sctqp.control import FixedOrientation, OrientationCone

    approach, lift = skills
    held = FixedOrientation(np.diag([1.0, -1.0, -1.0]), math.radians(10.0))
    states = pick_template(approach, lift).states
    template = SharedControlTemplate(
        [states[0], dataclasses.replace(states[1], orientation_cone=held)], initial="approach"
    )
    cone = OrientationCone(None)
    controller = SharedController(RobotModel.panda(), approach.cylinder, extra_blocks=[cone])
    template.attach(controller)
    assert cone.reference is None
    template.update(0.3, 0.99, 0.5, approach.cylinder.centers[-1])
    assert template.active.name == "lift" and cone.reference is held
    template.raise_event("release")
    template.update(1.0, 0.2, 0.5, lift.cylinder.centers[10])
    assert template.active.name == "approach" and cone.reference is None
    with pytest.raises(InvalidParameterError, match="no OrientationCone block"):
        SharedControlTemplate(
            [states[0], dataclasses.replace(states[1], orientation_cone=held)], initial="approach"
        ).attach(SharedController(RobotModel.panda(), approach.cylinder))
    capturing = OrientationCone(FixedOrientation(np.eye(3), 0.2), capture_first_tick=True)
    with pytest.raises(InvalidParameterError, match="captures its first tick"):
        template.attach(SharedController(RobotModel.panda(), approach.cylinder, extra_blocks=[capturing]))
    with pytest.raises(InvalidParameterError, match="orientation_cone must be an OrientationReference"):
        dataclasses.replace(states[1], orientation_cone=np.eye(3))


def test_grasp_holds_and_visits_at_least_read_the_context() -> None:
    from sctqp.templates import TemplateContext, grasp_holds, visits_at_least

    def context(holding: bool | None, visits: dict[str, int]) -> TemplateContext:
        return TemplateContext(0.0, 0.0, 0.0, 1.0, np.zeros(3), holding=holding, visits=visits)

    assert grasp_holds()(context(True, {})) and not grasp_holds()(context(None, {}))
    assert grasp_holds(False)(context(False, {})) and not grasp_holds(False)(context(None, {}))
    assert visits_at_least("release", 2)(context(None, {"release": 2}))
    assert not visits_at_least("release", 2)(context(None, {"release": 1}))
    for bad in (0, -1, 1.5, True):
        with pytest.raises(InvalidParameterError, match="count"):
            visits_at_least("release", bad)
    with pytest.raises(InvalidParameterError, match="expected"):
        grasp_holds(1)  # type: ignore[arg-type]


def test_pick_template_verifies_the_grasp_retries_then_falls_back() -> None:
    from sctqp.tasks.pick import GRASP_ATTEMPTS, OPEN_TIME, build_pick_states, pick_skills

    template = build_pick_states(dict(pick_skills(0)), user_gripper=False)
    goal = template.active.skill.cylinder.centers[-1]
    t = 0.0

    def tick(holding: bool | None = None, position: np.ndarray | None = None) -> str:
        nonlocal t
        t += 0.01
        template.update(t, 1.0, 1.0, goal if position is None else position, holding=holding)
        return template.active.name

    for attempt in range(1, GRASP_ATTEMPTS + 1):
        assert tick() == "descend"
        goal = template.active.skill.cylinder.centers[-1]
        assert tick() == "grasp" and template.take_gripper_action() == "close"
        while template.active.name == "grasp":
            tick(holding=False)  # the fingers closed on nothing
        assert template.active.name == "release" and template.take_gripper_action() == "open"
        assert template.visits["release"] == attempt
        t += OPEN_TIME
        name = tick(holding=None)
        goal = template.active.skill.cylinder.centers[-1]
        assert name == ("manual" if attempt == GRASP_ATTEMPTS else "approach")
    assert template.active.user_gripper and not template.holding
    # a grasp that holds lifts; losing the object in lift releases it instead of holding air
    template.reset()
    goal = template.active.skill.cylinder.centers[-1]
    tick()
    goal = template.active.skill.cylinder.centers[-1]
    tick()
    while template.active.name == "grasp":
        tick(holding=True)
    assert template.active.name == "lift"
    assert tick(holding=False) == "release"


def test_stalled_time_counts_pushing_without_progress_only() -> None:
    from sctqp.templates import stalled_for
    from sctqp.templates.template import PROGRESS_PHASE

    skill = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))
    world = LinearVelocityMapping("world")
    states = [
        TemplateState("a", skill, world, [Transition("b", stalled_for(1.0), "stalled")]),
        TemplateState("b", skill, world),
    ]
    here = np.zeros(3)
    idle = SharedControlTemplate(states, "a")
    for k in range(1, 500):  # 5 s without pushing: waited for
        assert idle.update(0.01 * k, 0.1, 1.0, here, pushing=False) is None
    moving = SharedControlTemplate(states, "a")
    for k in range(1, 500):  # 5 s pushing with progress (the phase rises 2 x PROGRESS_PHASE a tick)
        assert moving.update(0.01 * k, 2 * PROGRESS_PHASE * k, 1.0, here, pushing=True) is None
    stuck = SharedControlTemplate(states, "a")
    changes = [stuck.update(0.01 * k, 0.1, 1.0, here, pushing=True) for k in range(1, 200)]
    fired = [k for k, change in enumerate(changes, start=1) if change is not None]
    assert fired and 0.01 * fired[0] == pytest.approx(1.0 + 0.01, abs=0.011)  # 1 s after the first update
    unknown = SharedControlTemplate(states, "a")  # a caller that cannot tell: every second counts
    changes = [unknown.update(0.01 * k, 0.1, 1.0, here) for k in range(1, 200)]
    assert any(change is not None for change in changes)
    with pytest.raises(InvalidParameterError, match="seconds"):
        stalled_for(-1.0)
