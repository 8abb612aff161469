"""The study's tasks and trials in closed loop (real MuJoCo, pinocchio and proxsuite), driven by a tiny
scripted goal-directed user of this file (the study's impaired users live in sctqp.study.users)."""

from __future__ import annotations

import numpy as np
import pytest

from sctqp.control.controller import SharedController
from sctqp.control.input_mapping import LinearVelocityMapping
from sctqp.demos import Demonstration, DemonstrationSet
from sctqp.errors import InvalidParameterError
from sctqp.robot import RobotModel
from sctqp.robot.ik import solve_position_ik
from sctqp.sim.loop import ClosedLoop
from sctqp.sim.scene import MujocoArm
from sctqp.skills import Skill
from sctqp.study.trial import DEADLOCK_TIME, run_trial, study_config
from sctqp.tasks.pick import (
    BOTTLE_NOMINAL_BASE,
    GRASP_OFFSET,
    PREGRASP_OFFSET,
    STATE_TIMEOUT,
    load_pick_demonstrations,
    pick_skills,
    sample_task,
)
from sctqp.tasks.pick.obstacles import t3_placement
from sctqp.templates import anchor_skill
from sctqp.trials.trial import device_command
from sctqp.trials.view import PersonView, UserOutput


class GoalUser:
    """Aims at waypoints relative to the bottle it sees (pre-grasp, grasp, 20 cm up), full speed from
    ``reach`` m away; with ``operates_gripper`` it presses the gripper button at the grasp. It reads the
    template state shown on the display (or keeps its own stage without one); it is never told the tube."""

    def __init__(self, operates_gripper: bool, *, reach: float = 0.01) -> None:
        self.operates_gripper = operates_gripper
        self.reach = reach
        self.stage = "approach"
        self.up: np.ndarray | None = None
        self.closed_at: float | None = None
        self.views: list[PersonView] = []

    def _towards(self, target: np.ndarray, position: np.ndarray) -> np.ndarray:
        command = (target - position) / self.reach
        norm = float(np.linalg.norm(command))
        return command / norm if norm > 1.0 else command

    def __call__(self, view: PersonView) -> UserOutput:
        self.views.append(view)
        base = np.asarray(view.objects["bottle"])
        position = view.ee_position
        pregrasp, grasp = base + PREGRASP_OFFSET, base + GRASP_OFFSET
        stage = view.state if view.state is not None else self.stage
        buttons: set[str] = set()
        target = position
        if stage == "approach":
            target = pregrasp
            if view.state is None and np.linalg.norm(position - pregrasp) < 0.005:
                self.stage = "descend"
        elif stage == "descend":
            target = grasp
            near = np.linalg.norm(position - grasp) < 0.005
            if self.operates_gripper and near and self.closed_at is None:
                buttons.add("gripper")
                self.closed_at = view.time
                if view.state is None:
                    self.stage = "grasp"
        elif stage == "grasp":
            if view.state is None and self.closed_at is not None and view.time - self.closed_at > 1.0:
                self.stage = "lift"
        else:  # lift, hold
            if self.up is None:
                self.up = position + np.array([0.0, 0.0, 0.2])
            target = self.up
        return UserOutput(self._towards(target, position), frozenset(buttons))


@pytest.mark.parametrize("condition", ["C2", "C0", "C1", "auto"])
def test_t1_succeeds_in_closed_loop(condition: str) -> None:
    result = run_trial("T1", condition, GoalUser(condition in ("C0", "C1")), seed=1, max_time=20.0)
    assert result.success, result
    assert result.lift >= 0.1 and result.tilt_deg < 20.0
    assert result.time_s < 10.0
    assert not result.deadlock and result.collisions == 0
    assert result.path_length > 0.3 and result.effort > 1.0
    expected = {
        "C0": [],
        "C1": ["approach", "descend", "grasp", "lift"],
        "C2": ["approach", "descend", "grasp", "lift"],
        "auto": ["approach", "descend", "grasp", "lift"],
    }
    assert result.states == expected[condition]


@pytest.mark.slow
def test_anchored_template_follows_a_moved_bottle() -> None:
    """T2: the bottle 5 cm from its nominal pose, perceived where it is: the template grasps it there."""
    setup = sample_task("T2", np.random.default_rng(4), displacement=0.05)
    assert np.linalg.norm(setup.bottle_base - BOTTLE_NOMINAL_BASE) == pytest.approx(0.05)
    descend = anchor_skill(pick_skills()["descend"], np.eye(3), setup.bottle_base)
    assert np.linalg.norm(descend.cylinder.centers[-1] - (setup.bottle_base + GRASP_OFFSET)) < 0.001
    user = GoalUser(False)
    result = run_trial("T2", "C2", user, seed=4, displacement=0.05, max_time=20.0)
    assert result.success, result
    assert np.linalg.norm(user.views[0].objects["bottle"] - setup.bottle_base) < 1e-6


def test_perception_error_displaces_the_template_not_the_bottle() -> None:
    setup = sample_task("T2", np.random.default_rng(2), displacement=0.03, perception_error=0.02)
    assert np.linalg.norm(setup.perceived_base - setup.bottle_base) == pytest.approx(0.02)
    assert setup.perceived_base[2] == setup.bottle_base[2] == 0.0


@pytest.mark.parametrize("command", [np.zeros(3), None])
def test_a_user_that_does_nothing_is_waited_for(command: np.ndarray | None) -> None:
    """Idle time is not failure: a person who reads, rests or pauses keeps the template (no hand-over)."""
    result = run_trial("T1", "C2", lambda view: UserOutput(command), seed=0, max_time=12.0)
    assert not result.success
    assert result.simulated_s == pytest.approx(12.0)
    assert result.states == ["approach"] and result.fallbacks == 0 and result.final_state == "approach"
    assert result.path_length < 0.001


def test_a_user_that_pushes_without_progress_is_handed_the_arm_by_the_time_out() -> None:
    """Pushing across the path (against the tube's wall) moves the approach's phase nowhere: after
    STATE_TIMEOUT s of that the user gets the arm (manual), no state lasting DEADLOCK_TIME."""
    sideways = np.array([0.0, 1.0, 0.0])
    result = run_trial("T1", "C2", lambda view: UserOutput(sideways), seed=0, max_time=12.0)
    assert result.states == ["approach", "manual"] and result.fallbacks == 1
    assert not result.deadlock and result.longest_state_s == pytest.approx(STATE_TIMEOUT, abs=0.05)
    assert result.final_state == "manual"


def test_pauses_do_not_feed_the_time_out() -> None:
    """Pushing sideways 1 s, pausing 2 s, again and again: the 9 s of stalled pushing take at least 25 s
    (more when a push first moves the phase); with a plain time-out they would take 9 s."""
    sideways = np.array([0.0, 1.0, 0.0])

    def pauses(view: PersonView) -> UserOutput:
        return UserOutput(sideways if view.time % 3.0 < 1.0 else np.zeros(3))

    result = run_trial("T1", "C2", pauses, seed=0, max_time=30.0)
    assert result.states == ["approach", "manual"]
    assert 3.0 * STATE_TIMEOUT - 2.0 <= result.longest_state_s < 30.0


def test_after_the_last_state_the_arm_holds_whatever_the_user_pushes() -> None:
    class PushesSideways(GoalUser):
        def __call__(self, view: PersonView) -> UserOutput:
            output = super().__call__(view)
            return UserOutput(np.array([1.0, 1.0, 1.0]), output.buttons) if view.state == "hold" else output

    user = PushesSideways(False)
    result = run_trial("T1", "C2", user, seed=0, max_time=12.0, stop_on_success=False)
    assert result.success and not result.deadlock
    assert result.final_state == "hold"
    holding = [view.ee_position for view in user.views if view.state == "hold"][50:]  # 0.5 s to settle
    assert len(holding) > 100
    path = np.array(holding)
    assert np.linalg.norm(path[100:] - path[:-100], axis=1).max() <= 0.0001  # <= 0.1 mm in any second
    assert np.linalg.norm(path - path[0], axis=1).max() <= 0.0005  # the bottle's weight sags it a little


def test_gripper_button_toggles_the_gripper_where_the_user_operates_it() -> None:
    openings: dict[str, list[float]] = {"C0": [], "C2": []}

    def presser(condition: str):
        def user(view: PersonView) -> UserOutput:
            openings[condition].append(view.gripper_opening)
            pressed = round(view.time * 100) in (10, 100)  # at 0.1 s and 1.0 s
            return UserOutput(np.zeros(3), frozenset({"gripper"}) if pressed else frozenset())

        return user

    for condition in openings:
        run_trial("T1", condition, presser(condition), seed=0, max_time=1.8)
    c0 = openings["C0"]
    assert c0[5] > 0.07 and c0[95] < 0.01 and c0[-1] > 0.07  # open, closed after the 1st press, open again
    assert min(openings["C2"]) > 0.07  # the template's gripper: the approach keeps it open


def test_back_button_steps_back_a_state_and_the_trial_still_succeeds() -> None:
    class BackOnce(GoalUser):
        pressed = False

        def __call__(self, view: PersonView) -> UserOutput:
            output = super().__call__(view)
            if view.state == "descend" and not self.pressed:
                self.pressed = True
                return UserOutput(output.command, frozenset({"back"}))
            return output

    result = run_trial("T1", "C2", BackOnce(False), seed=1, max_time=25.0)
    assert result.states[:3] == ["approach", "descend", "approach"]
    assert result.success and not result.deadlock


def test_two_axis_joystick_maps_by_mode_and_counts_switches() -> None:
    assert device_command([0.3, -0.5, 0.0], "xy").tolist() == [0.3, -0.5, 0.0]
    assert device_command([0.3, -0.5, 0.0], "z").tolist() == [0.0, 0.0, -0.5]
    assert device_command([0.3, -0.5, 0.9], "xyz").tolist() == [0.3, -0.5, 0.9]
    assert device_command("up", "xy") == "up"  # not a command: the controller reports it invalid
    seen: list[PersonView] = []

    def user(view: PersonView) -> UserOutput:
        seen.append(view)
        return UserOutput(np.array([0.0, 1.0, 0.0]), frozenset({"mode"}) if view.time == 0.0 else frozenset())

    result = run_trial("T1", "C0", user, seed=0, interface="2axis", max_time=1.0)
    assert result.mode_switches == 1
    assert seen[0].joystick_mode == "xy" and seen[-1].joystick_mode == "z"
    moved = seen[-1].ee_position - seen[1].ee_position
    assert moved[2] > 0.05 and np.linalg.norm(moved[:2]) < 0.005


@pytest.mark.slow
def test_cooperative_user_reaches_every_skill_goal_within_2_mm_and_the_arm_holds() -> None:
    """Without a template guard in the way: each anchored skill's tube, a user aiming at its goal."""
    robot = RobotModel.panda()
    arm = MujocoArm.panda(robot)
    for name, skill in pick_skills().items():
        anchored = anchor_skill(skill, np.eye(3), np.asarray(BOTTLE_NOMINAL_BASE))
        goal = anchored.cylinder.centers[-1]
        controller = SharedController(
            robot, anchored.cylinder, LinearVelocityMapping("world"), study_config(0.01)
        )
        loop = ClosedLoop(arm, controller, control_rate=100.0)
        q0 = solve_position_ik(robot, anchored.kmp.predict_mean([0.02])[0], robot.q_home)

        def user(t: float, observation: object, goal: np.ndarray = goal) -> np.ndarray:
            command = (goal - observation.ee_position) / 0.01
            return command / max(1.0, float(np.linalg.norm(command)))

        rollout = loop.run(user, 6.0, q0=q0)
        distance = np.linalg.norm(rollout.ee_position - goal, axis=1)
        assert distance.min() <= 0.002, (name, distance.min())
        last_second = rollout.ee_position[-100:]
        assert np.linalg.norm(last_second[-1] - last_second[0]) <= 0.0005, name


def test_recorded_demonstrations_are_object_relative() -> None:
    for name, start, end in (
        ("approach", None, PREGRASP_OFFSET),
        ("descend", PREGRASP_OFFSET, GRASP_OFFSET),
        ("lift", GRASP_OFFSET, None),
    ):
        demos = load_pick_demonstrations(name)
        assert len(demos) >= 6
        for demo in demos:
            if start is not None:
                assert np.linalg.norm(demo.positions[0] - start) < 0.02
            if end is not None:
                assert np.linalg.norm(demo.positions[-1] - end) < 0.002
        durations = [demo.duration for demo in demos]
        assert max(durations) - min(durations) > 0.5  # varied speeds


@pytest.mark.slow
def test_anchored_skill_equals_learning_from_transformed_demonstrations() -> None:
    demos = load_pick_demonstrations("approach")
    skill = Skill.learn(demos, rng=np.random.default_rng(3), name="approach")
    yaw = 0.4
    rotation = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    translation = np.array([0.62, 0.05, 0.01])
    anchored = anchor_skill(skill, rotation, translation)
    moved = DemonstrationSet(
        [Demonstration(d.times, d.positions @ rotation.T + translation, d.name) for d in demos]
    )
    learned = Skill.learn(moved, rng=np.random.default_rng(3), name="approach")
    phases = np.linspace(0.0, 1.0, 21)
    assert np.abs(anchored.kmp.predict_mean(phases) - learned.kmp.predict_mean(phases)).max() < 1e-9
    c_anchored, c_learned = anchored.kmp.predict_covariance(phases), learned.kmp.predict_covariance(phases)
    assert np.abs(c_anchored - c_learned).max() <= 1e-8 * np.abs(c_learned).max()
    assert np.abs(anchored.cylinder.centers - learned.cylinder.centers).max() < 1e-9
    # and it is the object-frame skill moved rigidly
    mean = skill.kmp.predict_mean(phases) @ rotation.T + translation
    assert np.abs(anchored.kmp.predict_mean(phases) - mean).max() < 1e-3


def test_run_trial_refuses_bad_arguments() -> None:
    user = GoalUser(False)
    with pytest.raises(InvalidParameterError, match="task"):
        run_trial("T9", "C2", user, 0)
    with pytest.raises(InvalidParameterError, match="condition"):
        run_trial("T1", "C7", user, 0)
    with pytest.raises(InvalidParameterError, match="interface"):
        run_trial("T1", "C2", user, 0, interface="4axis")
    with pytest.raises(InvalidParameterError, match="user"):
        run_trial("T1", "C2", None, 0)
    with pytest.raises(InvalidParameterError, match="max_time"):
        run_trial("T1", "C2", user, 0, max_time=0.0)
    with pytest.raises(InvalidParameterError, match="seed"):
        run_trial("T1", "C2", user, -1)
    with pytest.raises(InvalidParameterError, match="control_rate"):
        run_trial("T1", "C2", user, 0, control_rate=300.0)
    with pytest.raises(InvalidParameterError, match="perception_error"):
        run_trial("T2", "C2", user, 0, perception_error=-0.01)
    with pytest.raises(InvalidParameterError, match="no validated T3 placements for the arm 'kuka'"):
        sample_task("T3", np.random.default_rng(0), arm="kuka")
    with pytest.raises(InvalidParameterError, match="displacement"):
        sample_task("T2", np.random.default_rng(0), displacement=float("nan"))


#: T3 seeds whose drawn placement (the Panda's) is a column on the approach path.
ON_PATH_SEEDS = (11, 14, 21, 23)


def test_touching_the_box_of_t3_ends_the_trial_as_a_failure() -> None:
    """The column stands on the approach path; a user heading straight for the bottle in C0 hits it."""
    placement = t3_placement(np.random.default_rng(ON_PATH_SEEDS[0]), "panda")
    assert placement.kind == "on_path"
    user = GoalUser(True)
    result = run_trial("T3", "C0", user, seed=ON_PATH_SEEDS[0], max_time=10.0)
    assert result.touched_box and result.collisions >= 1 and not result.success
    assert result.time_s < 5.0
    # the user sees the column from the table up: its bottom centre and its full extents
    box = placement.box
    np.testing.assert_allclose(user.views[0].objects["box"], box.center - [0.0, 0.0, box.half_extents[2]])
    np.testing.assert_allclose(user.views[0].object_sizes["box"], 2.0 * box.half_extents)
    path = pick_skills(0)["approach"].cylinder.centers + np.asarray(BOTTLE_NOMINAL_BASE)
    assert float(path[:, 2].min()) < 2.0 * box.half_extents[2]  # its top is above a part of the path


def test_correct_button_bends_the_path_and_the_arm_follows() -> None:
    """C3 on T3: "correct" toggles the correction mode; meanwhile the command across the path bends the
    path at the arm and the arm moves with it (correction by driving)."""

    class CorrectsUpwards(GoalUser):
        def __call__(self, view: PersonView) -> UserOutput:
            output = super().__call__(view)
            tick = round(view.time * 100)
            up = np.array([0.0, 0.0, 1.0])
            if tick in (20, 120):  # on at 0.2 s, off at 1.2 s
                return UserOutput(up, frozenset({"correct"}))
            return UserOutput(up) if 20 < tick < 120 else output

    user = CorrectsUpwards(False)
    result = run_trial("T3", "C3", user, seed=ON_PATH_SEEDS[1], max_time=3.0)
    assert result.corrections == 1
    correcting = [view for view in user.views if view.correcting]
    assert 95 <= len(correcting) <= 101
    rise = correcting[-1].ee_position[2] - correcting[0].ee_position[2]
    assert rise > 0.04  # about the correction speed (0.1 m/s) for 1 s, less the tube's slack
    assert not user.views[-1].correcting
    # the bent path is kept: after the correction the hand stays above where the learned tube allows
    plain = CorrectsUpwards(False)
    run_trial("T3", "C2", plain, seed=ON_PATH_SEEDS[1], max_time=3.0)
    assert not any(view.correcting for view in plain.views)
    assert correcting[-1].ee_position[2] - plain.views[len(correcting) + 20].ee_position[2] > 0.02


def _study_user(seed: int, task_kind: str = "pick"):
    from sctqp.study.users import SampledUser, make_user

    user = make_user("none", "3-axis", np.random.default_rng(seed), task_kind, automatic_gripper=True)
    return SampledUser(user)


@pytest.mark.parametrize("seed", [0, 4])
def test_t2_at_5_cm_retries_the_missed_grasp_then_the_user_finishes_it_by_hand(seed: int) -> None:
    """The template anchored 5 cm off misses the bottle: the grasp check (or the bump in descend) releases,
    retries once, then hands the arm over (manual); nothing deadlocks and the user lifts the bottle."""
    result = run_trial("T2", "C2", _study_user(seed), seed, perception_error=0.05)
    assert not result.deadlock and result.longest_state_s < DEADLOCK_TIME
    assert result.states.count("release") == 2 and result.states[-1] == "manual"
    assert result.fallbacks == 1
    assert result.success and result.lift >= 0.1 and result.tilt_deg < 20.0


def test_t2_at_5_cm_never_deadlocks() -> None:
    """Seeds 1-3 at 5 cm: whatever happens to the bottle (knocked over by a finger landing on its rim, or
    the grasp missed), no state lasts DEADLOCK_TIME and no run ends in hold without the bottle."""
    for seed in (1, 2, 3):
        result = run_trial("T2", "C2", _study_user(seed), seed, perception_error=0.05)
        assert not result.deadlock, (seed, result.states)
        assert result.final_state != "hold" or result.success


def test_t3_in_c3_a_cooperative_user_bends_the_path_over_the_box() -> None:
    """C3 on T3 (severity none, three columns on the path): with the correction mode the hand gets past the
    box's far face, above its top, in approach, without touching it."""
    for seed in ON_PATH_SEEDS[:3]:
        views: list[PersonView] = []
        inner = _study_user(seed, "pick_obstacle")

        def user(view: PersonView, inner=inner, views=views) -> UserOutput:
            views.append(view)
            return inner(view)

        result = run_trial("T3", "C3", user, seed, max_time=9.0)
        box = views[0].objects["box"]
        far_face = box[0] + 0.5 * views[0].object_sizes["box"][0]
        top = float(box[2] + views[0].object_sizes["box"][2])  # the part above the table
        past = [v for v in views if v.state == "approach" and v.ee_position[0] > far_face]
        assert past, (seed, result)
        assert min(v.ee_position[2] for v in past) > top
        assert result.corrections >= 1 and not result.touched_box
