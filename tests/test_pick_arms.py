"""The pick template on the three bundled arms (Panda, JACO2, UR5), closed loop in MuJoCo, same skill files.

Each trial is the study's (``run_trial`` T1, condition C2: automatic gripper and transitions) driven by a
goal-directed simulated user of sctqp.study (it sees the hand and the bottle, never the tube), at severity
"none" and "moderate", at the controller's 1 kHz (test_closed_loop.py's rate). Checked per tick on MuJoCo's
own state (the trial's arm, recorded through a spy on ``ArmSpec.make_arm``), the grasp frame measured by the
active state's tube itself:

- inside the tube: from the first tick of a state at which the hand is inside its tube (level <= 1) to the
  state's end, level <= LEVEL_TOLERANCE (test_closed_loop.py's stated tolerance: the servo's tracking lag);
  a transition hands the hand over where the previous tube left it, outside the next tube's narrow start
  (measured: level up to 1.16, or behind its start cap) and the controller brings it inside within
  ENTRY_TIME s (measured: at most 67 ms);
- the bounded joints inside their position limits; every joint's MuJoCo speed within its limit (measured:
  at most 86 % of it, the JACO2's).

Per trial: the bottle lifted >= 10 cm and tilted < 20 degrees (the study's success test), no contact onset
between the arm and the table, no MuJoCo warning.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from sctqp.errors import InvalidParameterError
from sctqp.sim import arms
from sctqp.sim.arms import ARM_NAMES, ArmSpec, arm_spec
from sctqp.sim.scene import MujocoArm
from sctqp.study.trial import run_trial
from sctqp.study.users import make_user
from sctqp.tasks.pick import (
    BOTTLE_NOMINAL_BASE,
    SUCCESS_LIFT,
    SUCCESS_TILT_DEG,
    build_pick_states,
    pick_skills,
)
from sctqp.templates import anchor_skill
from sctqp.trials import world
from sctqp.trials.view import PersonView, UserOutput

LEVEL_TOLERANCE = 1.02
ENTRY_TIME = 0.1  # s
CONTROL_RATE = 1000.0
#: (severity, seed): the unimpaired user is deterministic, so one seed of it.
USERS = (("none", 0), ("moderate", 0), ("moderate", 1))
#: The template state -> the skill whose tube holds the hand in it (build_pick_states).
STATE_SKILL = {
    "approach": "approach",
    "descend": "descend",
    "grasp": "descend",
    "lift": "lift",
    "hold": "lift",
}


class _Recorder:
    """A user wrapper that logs, each tick, the displayed state and the arm's MuJoCo state."""

    def __init__(self, user, arm_box: list[MujocoArm]) -> None:
        self.user, self.arm_box = user, arm_box
        self.states: list[str] = []
        self.positions, self.q, self.qd = [], [], []

    def __call__(self, view: PersonView) -> UserOutput:
        arm = self.arm_box[-1]
        self.states.append(view.state)
        self.positions.append(arm.ee_position())
        self.q.append(arm.q())
        self.qd.append(arm.qd())
        return self.user(view)


@pytest.fixture
def arm_box(monkeypatch) -> list[MujocoArm]:
    """The MujocoArms the trials build, in order (a spy on ArmSpec.make_arm)."""
    built: list[MujocoArm] = []
    make_arm = ArmSpec.make_arm

    def spy(self, robot=None, *, with_box=False):
        arm = make_arm(self, robot, with_box=with_box)
        built.append(arm)
        return arm

    monkeypatch.setattr(arms.ArmSpec, "make_arm", spy)
    monkeypatch.setattr(world, "_SCENES", threading.local())  # trials keep a scene per thread: start empty
    return built


def _tubes() -> dict[str, object]:
    base = np.asarray(BOTTLE_NOMINAL_BASE, dtype=np.float64)
    return {name: anchor_skill(skill, np.eye(3), base).cylinder for name, skill in pick_skills(0).items()}


@pytest.mark.slow
@pytest.mark.parametrize("arm_name", ARM_NAMES)
def test_pick_on_every_arm_with_simulated_users(arm_name: str, arm_box) -> None:
    """Three simulated users per arm: picked, inside the tubes and the limits, nothing knocked over."""
    tubes = _tubes()
    robot = arm_spec(arm_name).robot()
    bounded = np.isfinite(robot.q_min)
    for severity, seed in USERS:
        user = make_user(severity, "3-axis", np.random.default_rng(seed), automatic_gripper=True)
        recorder = _Recorder(user, arm_box)
        result = run_trial(
            "T1", "C2", recorder, seed, severity=severity, arm=arm_name, control_rate=CONTROL_RATE
        )
        label = f"{arm_name} {severity} seed {seed}"
        assert result.success, f"{label}: {result}"
        assert result.lift >= SUCCESS_LIFT and result.tilt_deg < SUCCESS_TILT_DEG, label
        assert result.collisions == 0 and not result.touched_box, label
        assert result.states[:4] == ["approach", "descend", "grasp", "lift"], label
        assert arm_box[-1].warnings() == {}, label
        levels = np.array(
            [
                tubes[STATE_SKILL[state]].levels(position[None])[0]
                for state, position in zip(recorder.states, recorder.positions, strict=True)
            ]
        )
        for state, visit in _visits(recorder.states):
            inside = np.nonzero(levels[visit] <= 1.0)[0]
            assert inside.size, f"{label}: never inside the {state} tube"
            assert inside[0] / CONTROL_RATE <= ENTRY_TIME, f"{label}: {state} entered after {inside[0]} ticks"
            worst = levels[visit][inside[0] :].max()
            assert worst <= LEVEL_TOLERANCE, f"{label}: {state} level {worst:.4f}"
        q, qd = np.array(recorder.q), np.array(recorder.qd)
        assert np.all(q[:, bounded] >= robot.q_min[bounded]), label
        assert np.all(q[:, bounded] <= robot.q_max[bounded]), label
        assert np.all(np.abs(qd) <= robot.v_max), f"{label}: {np.abs(qd).max(0)}"


def _visits(states: list[str]) -> list[tuple[str, slice]]:
    """The runs of equal consecutive states: (state, its ticks)."""
    visits, start = [], 0
    for k in range(1, len(states) + 1):
        if k == len(states) or states[k] != states[start]:
            visits.append((states[start], slice(start, k)))
            start = k
    return visits


@pytest.mark.slow
@pytest.mark.parametrize("arm_name", ARM_NAMES)
def test_the_grasp_holds_the_bottle_after_the_lift(arm_name: str) -> None:
    """The trial run on to 15 s (10 s after the lift): the bottle still up and upright in the fingers
    (measured: tilt <= 2.1 degrees on the JACO2, whose straight-fingered grasp tilted it to 11)."""
    user = make_user("moderate", "3-axis", np.random.default_rng(2), automatic_gripper=True)
    result = run_trial("T1", "C2", user, 2, arm=arm_name, max_time=15.0, stop_on_success=False)
    assert result.success and result.time_s < 8.0, result
    assert result.lift >= 0.13, result.lift  # the user lifts 15 cm and holds
    assert result.tilt_deg < 5.0, result.tilt_deg
    assert result.collisions == 0


@pytest.mark.parametrize("arm_name", ARM_NAMES)
def test_the_grasp_frame_sits_between_the_fingers(arm_name: str) -> None:
    """pinocchio and MuJoCo agree on the grasp frame; it lies on the hand's axis between the finger tips."""
    spec = arm_spec(arm_name)
    robot = spec.robot()
    arm = spec.make_arm(robot)
    q = spec.start_configuration(robot, np.array([0.6, 0.0, 0.3]))
    arm.reset(q)
    position, rotation, _ = robot.kinematics(q)
    np.testing.assert_allclose(arm.ee_position(), position, atol=1e-9)
    np.testing.assert_allclose(position, [0.6, 0.0, 0.3], atol=1e-6)
    assert spec.finger_gap(arm) > 0.075  # open: wider than the 7 cm bottle
    arm.gripper.close()
    arm.step(1500)
    assert spec.finger_gap(arm) < 0.03  # closed on nothing
    if arm_name != "panda":  # the Panda starts as the study always did (position IK from home)
        approach = rotation[:, 0] if arm_name == "jaco2" else rotation[:, 2]
        np.testing.assert_allclose(approach, [0.0, 0.0, -1.0], atol=1e-3)  # home is rounded to 1e-4 rad


def test_unknown_arm_is_refused() -> None:
    with pytest.raises(InvalidParameterError, match="arm must be one of"):
        arm_spec("kuka")
    with pytest.raises(InvalidParameterError, match="arm must be one of"):
        run_trial("T1", "C2", lambda view: UserOutput(np.zeros(3)), 0, arm="kuka")


@pytest.mark.parametrize("arm_name", ARM_NAMES)
def test_hand_alignment_maps_the_hand_down_start_onto_the_demonstrations_hand_frame(arm_name) -> None:
    """Each arm's hand-down pose (its home orientation) turned by its hand_alignment points the approach axis
    the way the pick demonstrations end their descend (the recording Panda's ee_site pointing down), and the
    JACO2's and UR5's are that frame, diag(1, -1, -1), to 1e-4."""
    from importlib import resources

    from scipy.spatial.transform import Rotation

    from sctqp.demos import OrientationDemonstrationSet

    path = resources.files("sctqp.tasks.pick") / "data" / "pick_descend_orientations.csv"
    demos = OrientationDemonstrationSet.load_csv(str(path))
    spec = arm_spec(arm_name)
    robot = spec.robot()
    start = arms.hand_down_configuration(robot, np.add(BOTTLE_NOMINAL_BASE, [0.0, 0.0, 0.3]))
    hand = robot.kinematics(start)[1] @ spec.alignment()
    for demo in demos:
        w, x, y, z = demo.quaternions[-1]
        end = Rotation.from_quat([x, y, z, w]).as_matrix()
        assert np.degrees(np.arccos(np.clip(end[:, 2] @ hand[:, 2], -1.0, 1.0))) < 1.0  # the approach axis
    if arm_name != "panda":
        np.testing.assert_allclose(hand, np.diag([1.0, -1.0, -1.0]), atol=1e-4)


ORIENTATION_EXCESS_DEG = 1.0  # issue 10: at most 1 degree beyond the cone
ORIENTATION_ENTRY_TIME = 0.3  # s: a new state's cone may start narrower than where the last one left the hand


@pytest.mark.slow
@pytest.mark.parametrize("arm_name", ARM_NAMES)
def test_pick_tracks_the_learned_orientation_inside_its_cone(arm_name: str, arm_box) -> None:
    """orientation="track": every arm follows the skills' learned hand orientation (carried to its grasp
    frame by hand_alignment) and keeps the tool axis within 1 degree of each state's cone (measured on
    MuJoCo's joint positions, the phase located in the state's tube), after at most 0.3 s in a new state."""
    spec = arm_spec(arm_name)
    robot = spec.robot()
    base = np.asarray(BOTTLE_NOMINAL_BASE, dtype=np.float64)
    skills = {
        name: anchor_skill(skill, np.eye(3), base)
        for name, skill in pick_skills(0, with_orientation=True).items()
    }
    tracks = {name: skill.orientation.for_end_effector(spec.alignment()) for name, skill in skills.items()}
    rotation = np.empty((3, 3))
    for severity, seed in (("none", 0), ("severe", 2)):
        user = make_user(severity, "3-axis", np.random.default_rng(seed), automatic_gripper=True)
        recorder = _Recorder(user, arm_box)
        result = run_trial("T1", "C2", recorder, seed, severity=severity, arm=arm_name, orientation="track")
        label = f"{arm_name} {severity} seed {seed}"
        assert result.success and result.states == ["approach", "descend", "grasp", "lift"], (
            f"{label}: {result}"
        )
        excess = []
        for state, q, position in zip(recorder.states, recorder.q, recorder.positions, strict=True):
            name = STATE_SKILL[state]
            track = tracks[name]
            half_angle = track.orientation_at(skills[name].cylinder.locate(position).phase, rotation)
            tool = robot.kinematics(q)[1] @ track.tool_axis
            angle = math.acos(min(1.0, max(-1.0, float(tool @ (rotation @ track.tool_axis)))))
            excess.append(math.degrees(angle - half_angle))
        excess = np.array(excess)
        for state, visit in _visits(recorder.states):
            inside = np.flatnonzero(excess[visit] <= 0.0)
            assert inside.size and inside[0] / 100.0 <= ORIENTATION_ENTRY_TIME, f"{label}: {state} entry"
            worst = excess[visit][inside[0] :].max()
            assert worst <= ORIENTATION_EXCESS_DEG, f"{label}: {state} {worst:.3f} degrees beyond the cone"


def test_orientation_tracking_needs_skills_with_orientation_and_a_template() -> None:
    base = np.asarray(BOTTLE_NOMINAL_BASE, dtype=np.float64)
    plain = {name: anchor_skill(skill, np.eye(3), base) for name, skill in pick_skills(0).items()}
    with pytest.raises(InvalidParameterError, match="needs skills with an orientation"):
        build_pick_states(plain, user_gripper=False, orientation="track")
    with pytest.raises(InvalidParameterError, match="orientation must be"):
        build_pick_states(plain, user_gripper=False, orientation="free")
    user = make_user("none", "3-axis", np.random.default_rng(0), automatic_gripper=True)
    with pytest.raises(InvalidParameterError, match="needs a template condition"):
        run_trial("T1", "C0", user, 0, orientation="track")
    with pytest.raises(InvalidParameterError, match="orientation must be"):
        run_trial("T1", "C2", user, 0, orientation="tool")
