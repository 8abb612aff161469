"""The trial pipeline: a task, a condition and a user, in the MuJoCo scene, one control tick at a time.

:class:`Trial` sets up the task and the arm (:func:`~sctqp.trials.world.build_world`), builds the condition's
controller and template (:mod:`sctqp.trials.conditions`) and runs one tick per :meth:`Trial.tick`:
view -> user -> interface -> template -> controller -> arm -> logs -> judge. Its two front ends: the study's
simulated users in simulated time (:func:`sctqp.study.trial.run_trial`) and a person at a device paced to the
wall clock (:class:`sctqp.teleop.session.TeleopSession`). In every template condition "back" steps the
template back one state; a 2-axis joystick's command [x, y, 0] is mapped by the joystick mode ("xy":
[x, y, 0]; "z": [0, 0, y]), which "mode" toggles. Nothing in the trial tells the user the tube.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np

from sctqp.control.constraints import ArmCollisionAvoidance
from sctqp.control.status import StepResult
from sctqp.robot import RobotModel
from sctqp.robot.collision_geometry import HeldObject
from sctqp.sim.scene import MujocoArm, MujocoGripper
from sctqp.trials.conditions import make_condition
from sctqp.trials.corrections import Correction, DrivingCorrection
from sctqp.trials.metrics import DEADLOCK_TIME, TrialMetrics, TrialResult
from sctqp.trials.settings import TrialSettings
from sctqp.trials.view import PersonView, UserOutput
from sctqp.trials.world import build_world

__all__ = ["PUSH_FRESH", "PUSH_MINIMUM", "Trial", "User", "device_command"]

User = Callable[[PersonView], UserOutput]
#: The user pushes when its last sample is at most PUSH_FRESH s old (the mappings' staleness time-out) and
#: longer than PUSH_MINIMUM (their deadzone, of a unit command).
PUSH_FRESH = 0.1
PUSH_MINIMUM = 0.05


class Trial:
    """One trial, tick by tick (see the module docstring).

    Args:
        settings: what to run. correction: the correction mode the user's "correct" toggles (default: C3's
            correction by driving in condition C3, none otherwise).

    Attributes:
        world, condition, controller, template (None in C0), correction, metrics; ticks: ticks run;
        success, ended; time_s: the completion time (the trial's length until it succeeds or ends);
        last_step: the controller's last StepResult.
    """

    def __init__(self, settings: TrialSettings, *, correction: Correction | None = None) -> None:
        self.settings = settings
        self.dt = settings.dt
        self.world = build_world(settings)
        self.condition = make_condition(settings.condition)
        self.controller, self.template = self.condition.build(self.world)
        self.world.place()
        self.arm = self.world.arm
        gripper = self.arm.gripper
        assert gripper is not None  # every bundled scene has one
        self.gripper: MujocoGripper = gripper
        if correction is None and self.condition.corrects:
            correction = DrivingCorrection()
        self.correction = correction
        monitor = self.monitor
        self.metrics = TrialMetrics(
            self.world.arm_geoms, monitor.target_geom, monitor.obstacle_geoms, self.arm.ee_position()
        )
        if self.template is not None:
            self.metrics.states.append(self.template.active.name)
        self.joystick_mode = "xy" if settings.interface == "2axis" else "xyz"
        self.command: object = np.zeros(3)
        self.command_time = -math.inf
        self.n_ticks = round(settings.duration * settings.control_rate)
        self.ticks = 0
        self.success = self.ended = False
        self.time_s = settings.duration
        self.last_step: StepResult | None = None
        collision = [b for b in self.controller.extra_blocks if isinstance(b, ArmCollisionAvoidance)]
        self._collision = collision[0] if collision else None
        self._held = False

    @property
    def monitor(self):
        """The task's view of the scene (made when the objects were placed)."""
        assert self.world.monitor is not None
        return self.world.monitor

    @property
    def time(self) -> float:
        """s of simulated (or paced) trial time."""
        return self.ticks * self.dt

    @property
    def done(self) -> bool:
        """The trial ended (success with stop_on_success, a forbidden contact, a fall) or ran out of time."""
        return self.ended or self.ticks >= self.n_ticks

    # ------------------------------------------------------------------ one tick
    def tick(self, user: User) -> bool:
        """One control tick with ``user``'s answer to what it sees; True when the trial has ended."""
        t = self.ticks * self.dt
        q = self.arm.q()
        position = self.arm.ee_position()
        self.metrics.record_motion(position)
        view = self.view(t, position)
        output = user(view)
        if isinstance(output, UserOutput):
            self._press(output.buttons, t)
            self._take_command(output.command, t)
        self._run_template(t, position, view)
        if self._collision is not None:
            self._follow_grasp(q, view.gripper_opening)
        sent, sent_time = self._command_to_send(position, t)
        result = self.controller.step(q, sent, sent_time, t)
        self.arm.drive(result.velocity, self.world.substeps)  # = apply_joint_velocity(v, dt), step(substeps)
        self._measure(result)
        return self._judge()

    def view(self, t: float, position: np.ndarray) -> PersonView:
        """What a person sees at ``t`` s with the hand at ``position`` (3,) m."""
        template = self.template
        return PersonView(
            time=t,
            ee_position=position,
            gripper_opening=self.world.finger_gap(),
            objects=self.monitor.objects(),
            object_sizes=self.monitor.sizes,
            state=None if template is None else template.active.name,
            joystick_mode=self.joystick_mode,
            correcting=self.correction is not None and self.correction.engaged,
        )

    def _press(self, buttons: frozenset[str], t: float) -> None:
        """The buttons pressed this tick: mode, gripper, back, correct."""
        template = self.template
        if "mode" in buttons:
            self.metrics.mode_switches += 1
            if self.settings.interface == "2axis":
                self.joystick_mode = "z" if self.joystick_mode == "xy" else "xy"
        if "gripper" in buttons:
            self.press_gripper()
        correcting = self.correction is not None and self.correction.engaged
        if "back" in buttons and template is not None and not correcting:
            if template.step_back(t) is not None:
                self.metrics.record_state(template.active.name, t)
        if (
            "correct" in buttons
            and self.correction is not None
            and template is not None
            and not template.active.user_gripper
        ):
            self.correction.toggle(template, self.controller)

    def press_gripper(self) -> None:
        """The user's gripper button: toggles the gripper where the user operates it (C0, C1, a manual
        state), else asks the template to grasp ("gripper" event)."""
        template, gripper = self.template, self.gripper
        if self.condition.user_gripper or (template is not None and template.active.user_gripper):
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

    def _take_command(self, raw: object, t: float) -> None:
        """A new device sample (None: no new sample, the controller goes stale)."""
        if raw is None:
            return
        device = device_command(raw, self.joystick_mode)
        self.command = device
        self.command_time = t
        self.metrics.record_effort(device, self.dt)

    def _run_template(self, t: float, position: np.ndarray, view: PersonView) -> None:
        """Check the template's guards; on a state change the correction ends; take its gripper action."""
        template = self.template
        if template is None:
            return
        query = self.controller.last_query
        phase = 0.0 if query is None else float(query.phase)
        margin = 1.0 if query is None else float(query.margin)
        holding = _holding(self.gripper, view.gripper_opening, self.monitor.grasp_opening)
        change = template.update(t, phase, margin, position, holding=holding, pushing=self.pushing(t))
        if change is not None:
            self.metrics.record_state(change.target, t)
            if self.correction is not None:  # a time-out while correcting: the correction stays applied
                self.correction.interrupt(template, self.controller)
        action = template.take_gripper_action()
        if action == "open":
            self.gripper.open()
        elif action == "close":
            self.gripper.close()
        self.metrics.record_state_time(t)

    def _follow_grasp(self, q: np.ndarray, opening: float) -> None:
        """The collision rows check the grasped object once the fingers hold it, and stop when they let go
        (its pose in the hand is read from the scene at the grasp, as a wrist camera would see it)."""
        assert self._collision is not None
        holding = _holding(self.gripper, opening, self.monitor.grasp_opening) is True
        if holding == self._held:
            return
        self._held = holding
        self._collision.hold(
            held_object(self.world.robot, q, self.arm, self.monitor.target_geom) if holding else None
        )

    def pushing(self, t: float) -> bool:
        """The user commands motion at ``t`` s: a sample of the last :data:`PUSH_FRESH` s with a norm above
        the mappings' deadzone (:data:`PUSH_MINIMUM`). Idle time (no push) never feeds a time-out."""
        command = self.command
        if t - self.command_time > PUSH_FRESH or type(command) is not np.ndarray or command.shape != (3,):
            return False
        norm = math.sqrt(float(command.dot(command)))
        return math.isfinite(norm) and norm > PUSH_MINIMUM

    def _command_to_send(self, position: np.ndarray, t: float) -> tuple[object, float]:
        """The condition's command, unless the correction takes it or the template holds the arm."""
        sent, sent_time = self.condition.command(
            self.controller, position, self.command, self.command_time, t
        )
        if self.correction is not None and self.correction.engaged:
            override = self.correction.step(self.controller, self.command, t)
            if override is not None:
                sent, sent_time = override, t
        elif self.template is not None and self.template.holding:
            sent, sent_time = np.zeros(3), t
        return sent, sent_time

    def _measure(self, result: StepResult) -> None:
        """Log the controller's tick and the arm's contacts."""
        self.last_step = result
        if self.condition.template_based:
            self.metrics.record_constraint(result.diagnostics, self.controller.last_query, self.dt)
        self.metrics.record_contacts(self.arm.model, self.arm.data)

    def _judge(self) -> bool:
        """The task's success and failure tests after the tick; True when the trial has ended."""
        monitor = self.monitor
        monitor.update()
        self.ticks += 1
        if self.metrics.touched_obstacle or monitor.failed:
            if not self.success:
                self.time_s = self.ticks * self.dt
            self.ended = True
        elif not self.success and monitor.succeeded:
            self.success = True
            self.time_s = self.ticks * self.dt
            self.ended = self.settings.stop_on_success
        return self.ended

    # ------------------------------------------------------------------ outside the tick
    def restart(self) -> None:
        """Back to the start (a person's reset): the arm, the objects, the gripper, the template; a
        correction ends (its deformation stays in the skill)."""
        if self.correction is not None:
            if self.template is not None:
                self.correction.interrupt(self.template, self.controller)
        self.world.place()
        if self._collision is not None and self._held:
            self._collision.hold(None)
            self._held = False
        if self.template is not None:
            self.template.reset(self.time)
            self.metrics.record_state(self.template.active.name, self.time)

    def result(self) -> TrialResult:
        """The trial's metrics so far (the end's when it is done)."""
        settings, metrics = self.settings, self.metrics
        simulated = self.ticks * self.dt
        if self.template is not None:
            metrics.record_state_time(simulated)
        lift, tilt = self.monitor.final()
        return TrialResult(
            task=settings.task,
            condition=settings.condition,
            interface=settings.interface,
            severity=str(settings.severity),
            user_seed=int(settings.seed),
            perception_error=float(self.world.setup.perception_error),
            success=self.success,
            time_s=self.time_s,
            effort=metrics.effort,
            mode_switches=metrics.mode_switches,
            path_length=metrics.path_length,
            collisions=metrics.collisions,
            touched_box=metrics.touched_obstacle,
            peak_bottle_force=metrics.peak_force,
            deadlock=metrics.longest_state > DEADLOCK_TIME,
            longest_state_s=metrics.longest_state,
            time_on_wall=metrics.time_on_wall,
            depth_beyond_wall=metrics.depth,
            lift=lift,
            tilt_deg=tilt,
            final_state=None if self.template is None else self.template.active.name,
            states=list(metrics.states),
            simulated_s=simulated,
            corrections=0 if self.correction is None else self.correction.started,
            fallbacks=metrics.states.count("manual"),
        )


def held_object(robot: RobotModel, q: np.ndarray, arm: MujocoArm, geom: int) -> HeldObject:
    """The MuJoCo geom ``geom`` (a cylinder; any other shape as the cylinder around its bounding sphere) as
    a :class:`HeldObject` in the end-effector frame of ``robot`` at q (nq,)."""
    position, rotation, _ = robot.kinematics(q)
    model, data = arm.model, arm.data
    centre = data.geom_xpos[geom]
    axis = data.geom_xmat[geom].reshape(3, 3)[:, 2]
    if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_CYLINDER:
        radius, height = float(model.geom_size[geom][0]), 2.0 * float(model.geom_size[geom][1])
    else:
        radius = height = float(model.geom_rbound[geom])
        height *= 2.0
    return HeldObject(radius, height, rotation.T @ (centre - position), rotation.T @ axis)


def _holding(gripper: MujocoGripper, opening: float, minimum: float) -> bool | None:
    """The grasp sensor: None while the gripper is commanded open, else whether the closed fingers stay at
    least ``minimum`` m apart (something is between them). A contact that drops out for a tick while the
    bottle slips in the fingers is not a lost grasp."""
    if gripper.target > 0.5 * (gripper.open_opening + gripper.closed_opening):
        return None
    return opening >= minimum


def device_command(raw: object, joystick_mode: str) -> object:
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
