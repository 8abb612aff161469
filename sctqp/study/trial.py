"""One trial of the assistance study: a task, a condition and a user, in the MuJoCo scene, with its metrics.

:func:`run_trial` is the study's one entry point: any callable ``user(view: PersonView) -> UserOutput``
(:mod:`sctqp.study.view`) drives it. Conditions (:data:`CONDITIONS`):

- ``C0``: plain teleoperation: the same controller, mapping and joint limits inside a tube so wide that it
  never constrains (:func:`workspace_cylinder`); the user operates the gripper ("gripper" toggles it).
- ``C1``: the template's tubes; the user operates the gripper: closing it in ``descend`` starts the lift,
  opening it in ``lift`` or ``hold`` goes back to ``descend``; approach -> descend is automatic.
- ``C2``: the full template (automatic gripper and transitions; "gripper" in ``descend`` grasps at once).
- ``C3``: C2 plus the correction mode ("correct" toggles it; meanwhile the user's command deforms the active
  skill and the arm holds).
- ``auto``: the autonomous reference: the C2 template driven by the skills' means (the user is ignored).

In every template condition "back" steps the template back one state (:meth:`step_back`). A 2-axis
joystick's command [x, y, 0] is mapped by the joystick mode ("xy": [x, y, 0]; "z": [0, 0, y]), which "mode"
toggles. Nothing in the trial tells the user the tube.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from sctqp.control.constraints import OrientationCone
from sctqp.control.controller import ControllerConfig, SharedController
from sctqp.control.input_mapping import LinearVelocityMapping
from sctqp.control.settings import CapSettings, CylinderRowSettings
from sctqp.cylinder import GeneralizedCylinder
from sctqp.errors import InvalidParameterError
from sctqp.robot import RobotModel
from sctqp.sim.arms import ArmSpec, arm_spec
from sctqp.sim.scenarios import (
    GRASP_MIN_OPENING,
    PICK_SKILLS,
    build_pick_states,
    load_pick_demonstrations,
    pick_skills,
)
from sctqp.sim.scene import MujocoArm
from sctqp.skill import Skill
from sctqp.study.autonomous import reference_command
from sctqp.study.correction_by_driving import CORRECTION_PERIOD, steer_correction
from sctqp.study.impairments import clip_unit
from sctqp.study.tasks import (
    BOTTLE_HEIGHT,
    BOTTLE_NOMINAL_BASE,
    BOTTLE_RADIUS,
    BOX_HALF_SIZE,
    SUCCESS_LIFT,
    SUCCESS_TILT_DEG,
    TASKS,
    TaskSetup,
    bottle_base,
    bottle_tilt,
    place_bottle,
    place_box,
    sample_task,
)
from sctqp.study.view import PersonView, UserOutput
from sctqp.template import SharedControlTemplate, anchor_skill

__all__ = [
    "CONDITIONS",
    "DEADLOCK_TIME",
    "INTERFACES",
    "PICK_SKILLS",
    "TrialResult",
    "build_pick_states",
    "load_pick_demonstrations",
    "pick_skills",
    "run_trial",
    "study_config",
    "workspace_cylinder",
]

CONDITIONS = ("C0", "C1", "C2", "C3", "auto")
#: A trial is deadlocked when it stays in one template state longer than this (s).
DEADLOCK_TIME = 10.0
INTERFACES = ("3axis", "2axis")
#: The level from which the end effector counts as on the wall.
WALL_LEVEL = 0.98
#: The study's end-cap margin (m): the hand may come this close to a skill's goal plane (the default 2 mm
#: would keep a cooperative user about 2 mm short of the goal).
CAP_MARGIN = 0.0005
User = Callable[[PersonView], UserOutput]


def study_config(dt: float) -> ControllerConfig:
    """The trials' controller settings: the defaults with control period ``dt`` s and :data:`CAP_MARGIN`."""
    rows = CylinderRowSettings(caps=CapSettings(cap_margin=CAP_MARGIN))
    return dataclasses.replace(ControllerConfig(), dt=dt, rows=rows)


def workspace_cylinder() -> GeneralizedCylinder:
    """A vertical tube of radius about 3 m through the workspace: the controller without a tube's effect."""
    phases = np.linspace(0.0, 1.0, 11)
    centres = np.column_stack([np.full(11, 0.4), np.zeros(11), np.linspace(-2.0, 3.0, 11)])
    covariances = np.repeat((1.25**2 * np.eye(3))[None], 11, axis=0)
    return GeneralizedCylinder.from_trajectory(phases, centres, covariances)


@dataclass
class TrialResult:
    """One trial's metrics (SI units).

    success; time_s: completion time (the trial's length when it failed); effort: integral of |u| dt over
    the device command (s); mode_switches: "mode" presses; path_length: m of the hand; collisions: contact
    onsets between the arm and the table or box; touched_box; peak_bottle_force: N, largest normal contact
    force between the arm and the bottle; deadlock: some template state lasted > DEADLOCK_TIME s;
    longest_state_s; time_on_wall: s with level >= WALL_LEVEL; depth_beyond_wall: m, largest;
    lift: m the bottle's base rose; tilt_deg; final_state; states: the states entered, in order;
    simulated_s: simulated time; corrections: corrections started (C3).
    """

    task: str
    condition: str
    interface: str
    severity: str
    user_seed: int
    perception_error: float
    success: bool
    time_s: float
    effort: float
    mode_switches: int
    path_length: float
    collisions: int
    touched_box: bool
    peak_bottle_force: float
    deadlock: bool
    longest_state_s: float
    time_on_wall: float
    depth_beyond_wall: float
    lift: float
    tilt_deg: float
    final_state: str | None
    states: list[str] = field(default_factory=list)
    simulated_s: float = 0.0
    corrections: int = 0
    fallbacks: int = 0

    def row(self) -> dict[str, object]:
        """The scalar fields, for a CSV row."""
        return {k: v for k, v in self.__dict__.items() if k != "states"}


@functools.lru_cache(maxsize=64)
def _anchored_skills(
    skill_seed: int, base: tuple[float, float, float], with_orientation: bool = False
) -> dict[str, Skill]:
    """The pick skills anchored at a bottle base (3,) m, cached (T1 and repeated poses anchor once)."""
    return {
        name: anchor_skill(skill, np.eye(3), np.asarray(base))
        for name, skill in pick_skills(skill_seed, with_orientation=with_orientation).items()
    }


_SCENES = threading.local()


def _scene_arm(spec: ArmSpec, with_box: bool, robot: RobotModel) -> MujocoArm:
    """The arm's bundled scene as a MujocoArm, loaded once per thread, arm and scene (a trial resets it to a
    keyframe, which leaves MjData as a fresh one; docs/design.md, "Throughput")."""
    arms = _SCENES.__dict__.setdefault("arms", {})
    key = (spec.name, bool(with_box), id(robot))
    if key not in arms:
        arms[key] = spec.make_arm(robot, with_box=with_box)
    return arms[key]


def _single_threaded_blas(function: Callable[..., TrialResult]) -> Callable[..., TrialResult]:
    """``function`` run with one BLAS thread: the skills' learning and corrections round differently with
    more threads (docs/design.md, "Throughput"), so a trial's result does not depend on the process's
    thread settings. threadpoolctl comes with scikit-learn."""

    @functools.wraps(function)
    def wrapper(*args: object, **kwargs: object) -> TrialResult:
        from threadpoolctl import ThreadpoolController

        with ThreadpoolController().limit(limits=1, user_api="blas"):
            return function(*args, **kwargs)

    return wrapper


@_single_threaded_blas
def run_trial(
    task: str,
    condition: str,
    user: User,
    seed: int,
    *,
    interface: str = "3axis",
    severity: str = "none",
    max_time: float = 60.0,
    perception_error: float = 0.0,
    displacement: float | None = None,
    control_rate: float = 100.0,
    skill_seed: int = 0,
    stop_on_success: bool = True,
    arm: str = "panda",
    orientation: str = "hold",
) -> TrialResult:
    """Run one trial and measure it.

    Args:
        task: "T1", "T2" or "T3" (:mod:`sctqp.study.tasks`); condition: one of :data:`CONDITIONS`.
        user: ``user(PersonView) -> UserOutput``, called every control tick (anything but a UserOutput, or a
            None command, counts as no new sample: the controller goes stale and stops).
        seed: the trial's placement (T2's bottle, the perception error's direction); the user is seeded by
            whoever makes it.
        interface: "3axis" or "2axis" (a mode switch between "xy" and "z"); severity: a label stored in the
            result. max_time: s; perception_error: m, T2's error of the perceived bottle position;
            displacement: m, T2's bottle displacement (None: uniform in [0, 0.1]).
        control_rate: Hz, a divisor of the 1 kHz physics rate. skill_seed: seeds the skills' learning.
        stop_on_success: end the trial at success (else it runs to max_time; time_s stays the completion
            time). A trial always ends when the box is touched or the bottle has fallen (tilt > 60 degrees).
        arm: the bundled arm, "panda", "jaco2" or "ur5" (:mod:`sctqp.sim.arms`), started hand down.
        orientation: "hold" (each state keeps the orientation it enters with; the study's setting) or
            "track" (not C0: the template's states follow the skills' learned orientation inside their
            orientation cones, :func:`sctqp.sim.scenarios.build_pick_states`).

    Raises:
        InvalidParameterError: an unknown task, condition or interface, a user that is not callable, a time
            that is not > 0.
    """
    if task not in TASKS:
        raise InvalidParameterError(f"task must be one of {TASKS}, got {task!r}")
    if condition not in CONDITIONS:
        raise InvalidParameterError(f"condition must be one of {CONDITIONS}, got {condition!r}")
    if interface not in INTERFACES:
        raise InvalidParameterError(f"interface must be one of {INTERFACES}, got {interface!r}")
    if not callable(user):
        raise InvalidParameterError(f"user must be callable(PersonView) -> UserOutput, got {user!r}")
    if not (isinstance(max_time, (int, float)) and math.isfinite(max_time) and max_time > 0.0):
        raise InvalidParameterError(f"max_time must be a duration > 0 s, got {max_time!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidParameterError(f"seed must be an integer >= 0, got {seed!r}")
    if not (
        isinstance(control_rate, (int, float))
        and math.isfinite(control_rate)
        and 0.0 < control_rate <= 1000.0
        and abs(1000.0 / control_rate - round(1000.0 / control_rate)) < 1e-9
    ):
        raise InvalidParameterError(
            f"control_rate must divide the 1000 Hz physics rate (e.g. 100, 200, 500), got {control_rate!r}"
        )
    if orientation not in ("hold", "track"):
        raise InvalidParameterError(f"orientation must be 'hold' or 'track', got {orientation!r}")
    if orientation == "track" and condition == "C0":
        raise InvalidParameterError(
            "orientation='track' needs a template condition (C1, C2, C3, auto), got C0"
        )
    tracking = orientation == "track"
    spec = arm_spec(arm)
    rng = np.random.default_rng(seed)
    nominal = tuple(float(v) for v in BOTTLE_NOMINAL_BASE)
    box_path = _anchored_skills(skill_seed, nominal)["approach"].cylinder.centers if task == "T3" else None
    setup: TaskSetup = sample_task(
        task, rng, perception_error=perception_error, displacement=displacement, box_path=box_path
    )
    anchored = _anchored_skills(skill_seed, tuple(float(v) for v in setup.perceived_base), tracking)
    # fresh skills on copies of the cached KMPs: a correction (C3) changes only this trial's
    skills = {
        name: Skill(
            skill.kmp.copy(),
            n_sections=skill.n_sections,
            confidence=skill.confidence,
            name=name,
            orientation=skill.orientation_model,
        )
        for name, skill in anchored.items()
    }
    robot = spec.robot()
    arm = _scene_arm(spec, task == "T3", robot)
    dt = 1.0 / control_rate
    substeps = round(dt / arm.timestep)
    start = skills["approach"].kmp.predict_mean([0.02])[0]
    q_start = spec.start_configuration(robot, start)
    arm.reset(q_start)
    place_bottle(arm, setup.bottle_base)
    if setup.box is not None:
        place_box(arm, setup.box[0], setup.box[1])
    config = study_config(dt)
    mapping = LinearVelocityMapping("world")
    template: SharedControlTemplate | None = None
    if condition == "C0":
        controller = SharedController(robot, workspace_cylinder(), mapping, config)
    else:
        cones = [OrientationCone(None)] if tracking else []
        controller = SharedController(robot, skills["approach"].cylinder, mapping, config, extra_blocks=cones)
        template = build_pick_states(
            skills,
            user_gripper=condition == "C1",
            orientation="track" if tracking else "hold",
            alignment=spec.alignment(),
        )
        template.attach(controller)
    user_gripper = condition in ("C0", "C1")
    gripper = arm.gripper
    assert gripper is not None
    gripper.open()

    model, data = arm.model, arm.data
    arm_root = int(model.body_rootid[model.jnt_bodyid[model.joint(arm.joint_names[0]).id]])
    arm_geoms = model.body_rootid[model.geom_bodyid] == arm_root
    bottle_geom = model.geom("bottle").id
    box_geom = model.geom("box").id if setup.box is not None else -1
    sizes = {"bottle": np.array([2 * BOTTLE_RADIUS, 2 * BOTTLE_RADIUS, BOTTLE_HEIGHT])}
    if setup.box is not None:
        # what a person sees of the box: its part above the table (it stands sunk into the table)
        sizes["box"] = np.array([2.0 * BOX_HALF_SIZE[0], 2.0 * BOX_HALF_SIZE[1], setup.box[1]])
    start_base_z = float(bottle_base(arm)[2])
    bottle_body = model.body("bottle").id
    bottle_position, bottle_rotation = data.xpos[bottle_body], data.xmat[bottle_body]  # views, (3,), (9,)
    half_height = 0.5 * BOTTLE_HEIGHT
    box_objects = setup.objects["box"] if setup.box is not None else None
    qpos = data.qpos
    if spec.tip_sites is None:  # sliding pads: the finger joint positions add up to the gap
        finger_1, finger_2 = (model.joint(name).qposadr[0] for name in spec.finger_joints)

        def finger_gap() -> float:
            return float(qpos[finger_1] + qpos[finger_2])
    else:

        def finger_gap() -> float:
            return spec.finger_gap(arm)

    joystick_mode = "xy" if interface == "2axis" else "xyz"
    command = np.zeros(3)
    command_time = -math.inf
    effort = path_length = time_on_wall = depth = peak_force = 0.0
    mode_switches = collisions = corrections = 0
    touching = touched_box = success = False
    entered = [template.active.name] if template is not None else []
    state_since = 0.0
    longest_state = 0.0
    correcting_skill: Skill | None = None
    bottle_touched = False
    last_correction = -math.inf
    correction_phase = 0.0
    force = np.zeros(6)
    previous = arm.ee_position()
    n_ticks = round(max_time * control_rate)
    time_s = max_time
    k = 0
    for k in range(n_ticks):
        t = k * dt
        q = arm.q()
        position = arm.ee_position()
        step_vector = position - previous
        path_length += math.sqrt(float(step_vector.dot(step_vector)))  # = np.linalg.norm, bit for bit
        previous = position
        objects = {"bottle": bottle_position - half_height * bottle_rotation[2::3]}  # = bottle_base(arm)
        if box_objects is not None:
            objects["box"] = box_objects
        view = PersonView(
            time=t,
            ee_position=position,
            gripper_opening=finger_gap(),
            objects=objects,
            object_sizes=sizes,
            state=None if template is None else template.active.name,
            joystick_mode=joystick_mode,
            correcting=correcting_skill is not None,
        )
        output = user(view)
        buttons = output.buttons if isinstance(output, UserOutput) else frozenset()
        raw = output.command if isinstance(output, UserOutput) else None
        if "mode" in buttons:
            mode_switches += 1
            if interface == "2axis":
                joystick_mode = "z" if joystick_mode == "xy" else "xy"
        if "gripper" in buttons:
            if user_gripper or (template is not None and template.active.user_gripper):
                if gripper.target > 0.5 * (gripper.open_opening + gripper.closed_opening):
                    gripper.close()
                    if template is not None:
                        template.raise_event("gripper_closed")
                else:
                    gripper.open()
                    if template is not None:
                        template.raise_event("gripper_opened")
            elif template is not None:
                template.raise_event("gripper")
        if "back" in buttons and template is not None and correcting_skill is None:
            if template.step_back(t) is not None:
                entered.append(template.active.name)
                state_since = t
        if (
            "correct" in buttons
            and condition == "C3"
            and template is not None
            and not template.active.user_gripper
        ):
            if correcting_skill is None:
                correcting_skill = template.active.skill
                query = controller.last_query
                correction_phase = min(max(0.0 if query is None else float(query.phase), 0.0), 1.0)
                correcting_skill.begin_correction(correction_phase)
                last_correction = -math.inf
                corrections += 1
            else:
                controller.set_cylinder(correcting_skill.end_correction())
                correcting_skill = None
        if raw is not None:
            device = _device_command(raw, joystick_mode)
            command = device
            command_time = t
            if type(device) is np.ndarray and device.dtype == np.float64:  # the usual case, cheaper
                if np.isfinite(device).all():
                    clipped = clip_unit(device)
                    effort += min(1.0, math.sqrt(float(clipped.dot(clipped)))) * dt  # np.linalg.norm
            elif device is not None and np.all(np.isfinite(device)):
                effort += min(1.0, float(np.linalg.norm(np.clip(device, -1.0, 1.0)))) * dt
        if template is not None:
            query = controller.last_query
            phase = 0.0 if query is None else float(query.phase)
            margin = 1.0 if query is None else float(query.margin)
            change = template.update(
                t, phase, margin, position, holding=_holding(gripper, view, bottle_touched)
            )
            if change is not None:
                entered.append(change.target)
                state_since = t
                if correcting_skill is not None:  # a time-out while correcting: the correction stays applied
                    correcting_skill.end_correction()
                    correcting_skill = None
                    controller.set_cylinder(template.active.skill.cylinder)
            action = template.take_gripper_action()
            if action == "open":
                gripper.open()
            elif action == "close":
                gripper.close()
            longest_state = max(longest_state, t - state_since)
        sent: object = command
        sent_time = command_time
        if condition == "auto" and template is not None:
            sent, sent_time = reference_command(controller, position), t
        if correcting_skill is not None:
            # correction by driving: the user's command moves the arm, its part across the path bends the
            # path at the arm (the moving wall carries the arm along); docs/design.md, "Study: a pick
            # template that cannot deadlock"
            if t - last_correction >= CORRECTION_PERIOD - 1e-12:
                step = 0.0 if not math.isfinite(last_correction) else t - last_correction
                correction_phase = steer_correction(
                    correcting_skill, controller, command, step, correction_phase
                )
                last_correction = t
        elif template is not None and template.holding:
            sent, sent_time = np.zeros(3), t
        result = controller.step(q, sent, sent_time, t)
        arm.drive(result.velocity, substeps)  # = apply_joint_velocity(velocity, dt) then step(substeps)
        diag = result.diagnostics
        if condition != "C0" and math.isfinite(diag.level):
            if diag.level >= WALL_LEVEL:
                time_on_wall += dt
            query = controller.last_query
            if query is not None and query.level > 1.0:
                depth = max(depth, math.hypot(*query.local) * (1.0 - 1.0 / query.level))
        contact_now = bottle_touched = False
        if data.ncon:
            contact_geoms = data.contact.geom
            on_arm = arm_geoms[contact_geoms]  # (ncon, 2)
            for i in (on_arm[:, 0] != on_arm[:, 1]).nonzero()[0].tolist():
                other = int(contact_geoms[i, 1] if on_arm[i, 0] else contact_geoms[i, 0])
                if other == bottle_geom:
                    bottle_touched = True
                    mujoco.mj_contactForce(model, data, i, force)
                    peak_force = max(peak_force, abs(float(force[0])))
                else:
                    contact_now = True
                    if other == box_geom:
                        touched_box = True
        if contact_now and not touching:
            collisions += 1
        touching = contact_now
        # = bottle_base(arm)[2] and bottle_tilt(arm)
        lift = float(bottle_position[2] - half_height * bottle_rotation[8]) - start_base_z
        tilt = math.degrees(math.acos(min(1.0, max(-1.0, float(bottle_rotation[8])))))
        if touched_box or tilt > 60.0:
            if not success:
                time_s = (k + 1) * dt
            break
        if not success and lift >= SUCCESS_LIFT and tilt < SUCCESS_TILT_DEG:
            success = True
            time_s = (k + 1) * dt
            if stop_on_success:
                break
    simulated = (k + 1) * dt
    if template is not None:
        longest_state = max(longest_state, simulated - state_since)
    return TrialResult(
        task=task,
        condition=condition,
        interface=interface,
        severity=str(severity),
        user_seed=int(seed),
        perception_error=float(setup.perception_error),
        success=success,
        time_s=time_s,
        effort=effort,
        mode_switches=mode_switches,
        path_length=path_length,
        collisions=collisions,
        touched_box=touched_box,
        peak_bottle_force=peak_force,
        deadlock=longest_state > DEADLOCK_TIME,
        longest_state_s=longest_state,
        time_on_wall=time_on_wall,
        depth_beyond_wall=depth,
        lift=float(bottle_base(arm)[2]) - start_base_z,
        tilt_deg=bottle_tilt(arm),
        final_state=None if template is None else template.active.name,
        states=entered,
        simulated_s=simulated,
        corrections=corrections,
        fallbacks=entered.count("manual"),
    )


def _holding(gripper: object, view: PersonView, bottle_touched: bool) -> bool | None:
    """The grasp sensor: None while the gripper is commanded open, else whether the closed fingers stay at
    least GRASP_MIN_OPENING apart (something is between them). ``bottle_touched`` is not required: a
    contact that drops out for a tick while the bottle slips in the fingers is not a lost grasp."""
    if gripper.target > 0.5 * (gripper.open_opening + gripper.closed_opening):  # type: ignore[attr-defined]
        return None
    return view.gripper_opening >= GRASP_MIN_OPENING


def _device_command(raw: object, joystick_mode: str) -> object:
    """The device's axes as a (3,) command: a 2-axis joystick's [x, y, 0] mapped by its mode; anything
    that is not 3 real numbers is passed on unchanged (the controller reports it as invalid input)."""
    try:
        array = np.asarray(raw)
    except Exception:  # whatever a user object's __array__ raises: not a command
        return raw
    if array.shape != (3,) or array.dtype.kind not in "iuf":
        return raw
    array = array.astype(np.float64)
    if joystick_mode == "z":
        return np.array([0.0, 0.0, array[1]])
    if joystick_mode == "xy":
        return np.array([array[0], array[1], 0.0])
    return array
