"""MujocoArm: a MuJoCo scene holding an arm driven by joint-velocity commands.

Actuation (see models/panda/README.md): each controlled joint has a position servo whose target q_ref is an
activation that MuJoCo integrates from ctrl = v (dyntype integrator, actearly), force kp (q_ref - q), and
optionally a velocity actuator fed v (kv + damping) / kv, force kv (ctrl - qdot): a PD servo with velocity
feed-forward. A scene with plain ``<velocity>`` actuators only (force kv (ctrl - qdot)) also works.

``MUJOCO_GL`` defaults to ``egl`` (headless rendering) unless it is already set when this module is imported.
"""

from __future__ import annotations

import math
import os
import weakref
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco

from sctqp.errors import InvalidParameterError, ModelLoadError, SimulationError
from sctqp.robot.model import RobotModel
from sctqp.robot.resources import find_model_file
from sctqp.sim.drive_kernels import (
    COMMAND,
    COMMAND_MAX,
    COMMAND_MIN,
    EFFECTIVE,
    FEEDFORWARD,
    RANGE_MAX,
    RANGE_MIN,
    as_slice,
    drive_kernel,
    limit_kernel,
)
from sctqp.sim.scene_parts import GeomKind, MujocoGripper, SceneGeom, close_renderers, environment_geoms

__all__ = ["GeomKind", "MujocoArm", "MujocoGripper", "SceneGeom"]


class MujocoArm:
    """A MuJoCo scene and the mapping between a RobotModel's joint order and MuJoCo's arrays.

    Attributes:
        model, data: mujoco.MjModel and mujoco.MjData.
        robot: the RobotModel whose joint order q(), qd() and apply_joint_velocity() use.
        joint_names: that order; qpos_indices, dof_indices: (nv,) indices into data.qpos / data.qvel.
        timestep: s, the physics step.
        ee_site: name of the end-effector site read by ee_position().
        gripper: the gripper actuator (MujocoGripper), or None when built without one.
    """

    def __init__(
        self,
        scene_path: str | Path,
        robot: RobotModel,
        *,
        ee_site: str = "ee_site",
        gripper_actuator: str | None = "gripper",
        keyframe: str | None = "home",
        timestep: float | None = None,
    ):
        """Load ``scene_path`` and map ``robot.joint_names`` to its joints and actuators.

        timestep: physics step in s replacing the scene's (None: keep the scene's, 1 ms for the bundled
        Panda); a longer step is faster and less faithful
        (docs/decisions/0063-control-rate-options.md).

        Raises:
            ModelLoadError: the scene cannot be loaded, or lacks a joint, actuator, site or keyframe (the
                message lists the valid names).
            InvalidParameterError: timestep not a positive finite number of seconds.
        """
        if timestep is not None and (
            isinstance(timestep, bool)
            or not isinstance(timestep, (int, float))
            or not (math.isfinite(timestep) and timestep > 0.0)
        ):
            raise InvalidParameterError(f"timestep must be a positive finite duration in s, got {timestep!r}")
        path = Path(scene_path)
        try:
            self.model = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as error:
            raise ModelLoadError(f"MuJoCo could not load {path}: {error}") from error
        if timestep is not None:
            self.model.opt.timestep = float(timestep)
        self.data = mujoco.MjData(self.model)
        if robot.nq != robot.nv:
            raise ModelLoadError(
                f"MujocoArm needs a robot whose configuration is one position per joint (nq = nv), got nq="
                f"{robot.nq}, nv={robot.nv}: load the arm from the scene's MJCF (RobotModel.from_mjcf), "
                "where "
                "a continuous joint is a hinge without range"
            )
        self.robot = robot
        self.scene_path = path
        self.joint_names = list(robot.joint_names)
        self.timestep = float(self.model.opt.timestep)
        model = self.model

        joint_names = [model.joint(i).name for i in range(model.njnt)]
        missing = [name for name in self.joint_names if name not in joint_names]
        if missing:
            raise ModelLoadError(f"scene {path.name} lacks joints {missing}; its joints are {joint_names}")
        joint_ids = [model.joint(name).id for name in self.joint_names]
        for name, joint_id in zip(self.joint_names, joint_ids, strict=True):
            if int(model.jnt_type[joint_id]) not in (
                int(mujoco.mjtJoint.mjJNT_HINGE),
                int(mujoco.mjtJoint.mjJNT_SLIDE),
            ):
                raise ModelLoadError(
                    f"joint {name!r} must be a hinge or slide joint to be velocity-controlled"
                )
        self.qpos_indices = np.array([model.jnt_qposadr[j] for j in joint_ids], dtype=np.intp)
        self.dof_indices = np.array([model.jnt_dofadr[j] for j in joint_ids], dtype=np.intp)

        site_names = [model.site(i).name for i in range(model.nsite)]
        if ee_site not in site_names:
            raise ModelLoadError(f"scene {path.name} has no site {ee_site!r}; its sites are {site_names}")
        self.ee_site = ee_site
        self._site_id = model.site(ee_site).id

        self._map_actuators(joint_ids)
        actuator_names = [model.actuator(i).name for i in range(model.nu)]
        if gripper_actuator is not None and gripper_actuator not in actuator_names:
            raise ModelLoadError(
                f"scene {path.name} has no actuator {gripper_actuator!r}; its actuators are {actuator_names}"
            )
        self.gripper = (
            None
            if gripper_actuator is None
            else MujocoGripper(model, self.data, model.actuator(gripper_actuator).id)
        )

        key_names = [model.key(i).name for i in range(model.nkey)]
        if keyframe is not None and keyframe not in key_names:
            raise ModelLoadError(
                f"scene {path.name} has no keyframe {keyframe!r}; its keyframes are {key_names}"
            )
        self.keyframe = keyframe
        self._command_steps_left: int | None = 0
        self._kinematics_stale = True
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        # closes the renderers when the arm is collected or, at the latest, at interpreter exit (before the
        # modules are torn down: a __del__ running then fails and prints "Exception ignored in")
        self._finalizer = weakref.finalize(self, close_renderers, self._renderers)
        self.reset()

    @classmethod
    def panda(cls, robot: RobotModel | None = None, *, timestep: float | None = None) -> MujocoArm:
        """models/panda/scene.xml (table, bottle) with ``RobotModel.panda()`` (or the given robot).

        timestep: physics step in s (None: the scene's 1 ms).
        """
        return cls(
            find_model_file("panda/scene.xml"),
            robot if robot is not None else RobotModel.panda(),
            timestep=timestep,
        )

    @classmethod
    def jaco2(cls, robot: RobotModel | None = None) -> MujocoArm:
        """models/jaco2/scene.xml (the Panda's table and bottle) with ``RobotModel.jaco2()`` or ``robot``."""
        return cls(find_model_file("jaco2/scene.xml"), robot if robot is not None else RobotModel.jaco2())

    @classmethod
    def ur5(cls, robot: RobotModel | None = None) -> MujocoArm:
        """models/ur5/scene.xml (the Panda's table and bottle, our parallel-jaw gripper) with
        ``RobotModel.ur5()`` or ``robot``."""
        return cls(find_model_file("ur5/scene.xml"), robot if robot is not None else RobotModel.ur5())

    def _map_actuators(self, joint_ids: list[int]) -> None:
        """Find each joint's servo (integrator) and damper (velocity) actuators and the feed-forward gains."""
        model = self.model
        servo, damper = [], []
        for name, joint_id in zip(self.joint_names, joint_ids, strict=True):
            on_joint = [
                i
                for i in range(model.nu)
                if int(model.actuator_trntype[i]) == int(mujoco.mjtTrn.mjTRN_JOINT)
                and model.actuator_trnid[i, 0] == joint_id
            ]
            servos = [
                i for i in on_joint if int(model.actuator_dyntype[i]) == int(mujoco.mjtDyn.mjDYN_INTEGRATOR)
            ]
            dampers = [
                i
                for i in on_joint
                if int(model.actuator_dyntype[i]) == int(mujoco.mjtDyn.mjDYN_NONE)
                and model.actuator_biasprm[i, 1] == 0.0
                and model.actuator_biasprm[i, 2] < 0.0
                and math.isclose(model.actuator_gainprm[i, 0], -model.actuator_biasprm[i, 2])
            ]
            if len(servos) > 1 or len(dampers) > 1 or not (servos or dampers):
                names = [model.actuator(i).name for i in on_joint]
                raise ModelLoadError(
                    f"joint {name!r} needs one integrating position servo (dyntype integrator) and/or one "
                    f"velocity actuator; it has actuators {names}"
                )
            servo.append(servos[0] if servos else -1)
            damper.append(dampers[0] if dampers else -1)
        if len({s >= 0 for s in servo}) > 1 or len({d >= 0 for d in damper}) > 1:
            raise ModelLoadError("every controlled joint must have the same kind of actuators")
        self._servo_ids = np.array(servo, dtype=np.intp) if servo[0] >= 0 else None
        self._damper_ids = np.array(damper, dtype=np.intp) if damper[0] >= 0 else None
        if self._servo_ids is not None:
            self._servo_act = np.array([model.actuator_actadr[i] for i in self._servo_ids], dtype=np.intp)
        if self._damper_ids is not None:
            kv = model.actuator_gainprm[self._damper_ids, 0]
            self._feedforward = (kv + model.dof_damping[self.dof_indices]) / kv
        # Commands are clipped to the servo's ctrlrange when limited, else to the robot's velocity limits.
        low, high = -self.robot.v_max.copy(), self.robot.v_max.copy()
        if self._servo_ids is not None:
            limited = model.actuator_ctrllimited[self._servo_ids].astype(bool)
            low[limited] = model.actuator_ctrlrange[self._servo_ids[limited], 0]
            high[limited] = model.actuator_ctrlrange[self._servo_ids[limited], 1]
        self.command_min, self.command_max = low, high
        self._servo_ctrl = None if self._servo_ids is None else as_slice(self._servo_ids)
        self._damper_ctrl = None if self._damper_ids is None else as_slice(self._damper_ids)
        self._damper_buffer = np.zeros(len(self.joint_names))
        # Position range of the servo target (actrange) or, without servos, of the joints; commands are cut
        # so that neither the target nor the velocity feed-forward pushes past it.
        self._range_min, self._range_max = self.robot.q_min.copy(), self.robot.q_max.copy()
        if self._servo_ids is not None:
            limited = model.actuator_actlimited[self._servo_ids].astype(bool)
            self._range_min[limited] = model.actuator_actrange[self._servo_ids[limited], 0]
            self._range_max[limited] = model.actuator_actrange[self._servo_ids[limited], 1]
        # The drive kernel's inputs, packed (fewer arguments: numba's dispatch costs ~0.25 us per argument):
        # float rows command_min, command_max, range_min, range_max, feed-forward, command, effective command;
        # int rows: where the target position is read, the servo and the damper ctrl index (-1: none).
        nv = len(self.joint_names)
        table = np.zeros((7, nv))
        table[COMMAND_MIN], table[COMMAND_MAX] = low, high
        table[RANGE_MIN], table[RANGE_MAX] = self._range_min, self._range_max
        if self._damper_ids is not None:
            table[FEEDFORWARD] = self._feedforward
        self._drive_table = table
        self.command_min, self.command_max = table[COMMAND_MIN], table[COMMAND_MAX]
        self._command, self._effective = table[COMMAND], table[EFFECTIVE]
        indices = np.full((3, nv), -1, dtype=np.intp)
        indices[0] = self._servo_act if self._servo_ids is not None else self.qpos_indices
        if self._servo_ids is not None:
            indices[1] = self._servo_ids
        if self._damper_ids is not None:
            indices[2] = self._damper_ids
        self._drive_indices = indices
        self._position_source = self.data.act if self._servo_ids is not None else self.data.qpos
        self._ctrl = self.data.ctrl  # a view of MuJoCo's buffer, valid for the life of self.data

    # ---------------------------------------------------------------- state

    def reset(self, q: np.ndarray | None = None, *, keyframe: str | None = None) -> None:
        """Reset to a keyframe (default the one given at construction), then optionally set the arm to q.

        The servo targets are set to the arm's position, velocities to zero and the command to zero.

        Raises:
            InvalidParameterError: q of the wrong shape or not finite. ModelLoadError: unknown keyframe.
        """
        key = self.keyframe if keyframe is None else keyframe
        if key is None:
            mujoco.mj_resetData(self.model, self.data)
        else:
            key_names = [self.model.key(i).name for i in range(self.model.nkey)]
            if key not in key_names:
                raise ModelLoadError(f"unknown keyframe {key!r}; the scene's keyframes are {key_names}")
            mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key(key).id)
        if q is not None:
            q = self.robot.check_configuration(q)
            self.data.qpos[self.qpos_indices] = q
            self.data.qvel[self.dof_indices] = 0.0
        if self._servo_ids is not None:
            self.data.act[self._servo_act] = self.data.qpos[self.qpos_indices]
        self._set_arm_ctrl(np.zeros(len(self.joint_names)))
        self._command_steps_left = 0
        mujoco.mj_forward(self.model, self.data)
        self._kinematics_stale = False

    def q(self) -> np.ndarray:
        """(nq,) joint positions in the robot's order (a copy)."""
        return self.data.qpos[self.qpos_indices]

    def qd(self) -> np.ndarray:
        """(nv,) joint velocities in the robot's order (a copy)."""
        return self.data.qvel[self.dof_indices]

    def servo_target(self) -> np.ndarray:
        """(nv,) the servo targets q_ref integrated from the commands (NaN without integrating servos)."""
        if self._servo_ids is None:
            return np.full(len(self.joint_names), np.nan)
        return self.data.act[self._servo_act]

    def ee_position(self) -> np.ndarray:
        """(3,) world position (m) of the end-effector site at the current q() (a copy)."""
        self._update_kinematics()
        return self.data.site_xpos[self._site_id].copy()

    def ee_rotation(self) -> np.ndarray:
        """(3, 3) rotation of the end-effector site at the current q() (a copy)."""
        self._update_kinematics()
        return self.data.site_xmat[self._site_id].reshape(3, 3).copy()

    def _update_kinematics(self) -> None:
        """After mj_step, positions of bodies and sites are those before the last integration: recompute."""
        if self._kinematics_stale:
            mujoco.mj_kinematics(self.model, self.data)
            self._kinematics_stale = False

    @property
    def time(self) -> float:
        """Simulated time, s."""
        return float(self.data.time)

    # ---------------------------------------------------------------- commands

    def apply_joint_velocity(self, v: np.ndarray, dt: float | None = None) -> None:
        """Command joint velocity v (nv,) rad/s for the next ``dt`` s of simulated time (None: until changed).

        This does not step: the following step() calls integrate the servo target q_ref += v h each physics
        step h, so that after dt seconds it has moved by v dt; after dt the command drops to zero and the arm
        holds. Near a joint limit, each step(n) call scales the joint's speed down so that the target reaches
        the limit at most (and the velocity feed-forward stops pushing there).
        v is clipped to the actuators' control range (the robot's velocity limits). A non-finite v is replaced
        by zero (the arm holds) so that a bad command never reaches MuJoCo.

        Raises:
            InvalidParameterError: v of the wrong shape, or dt not positive.
        """
        v = np.asarray(v, dtype=np.float64)
        if v.shape != self._command.shape:
            raise InvalidParameterError(f"v must have shape {self._command.shape}, got {v.shape}")
        if dt is None:
            self._command_steps_left = None
        else:
            if not (math.isfinite(dt) and dt > 0.0):
                raise InvalidParameterError(f"dt must be a positive finite duration in s, got {dt}")
            self._command_steps_left = max(1, round(dt / self.timestep))
        if math.isfinite(float(v @ v)):  # NaN or inf anywhere (or an absurd magnitude) makes this non-finite
            command = self._command
            np.minimum(v, self.command_max, out=command)  # a clip, without np.clip's wrapper cost
            np.maximum(command, self.command_min, out=command)
        else:
            self._command[:] = 0.0
        self._set_arm_ctrl(self._command)

    def _set_arm_ctrl(self, v: np.ndarray) -> None:
        if self._servo_ids is not None:
            self.data.ctrl[self._servo_ctrl] = v
        if self._damper_ids is not None:
            np.multiply(v, self._feedforward, out=self._damper_buffer)
            self.data.ctrl[self._damper_ctrl] = self._damper_buffer

    def set_gripper(self, opening: float) -> None:
        """Gripper target: finger opening in m per finger, clipped to the actuator's range (see ``gripper``).

        Raises:
            InvalidParameterError: no gripper actuator, or opening not a finite number.
        """
        if self.gripper is None:
            raise InvalidParameterError("this MujocoArm was built without a gripper actuator")
        self.gripper.set_opening(opening)

    def step(self, n_steps: int = 1) -> None:
        """Advance the physics n_steps steps of ``timestep`` s; the velocity command ends when it expires."""
        if n_steps < 0:
            raise InvalidParameterError(f"n_steps must be >= 0, got {n_steps}")
        left = self._command_steps_left
        if left is None or left >= n_steps:
            self._advance(n_steps)
            if left is not None:
                self._command_steps_left = left - n_steps
            return
        self._advance(left)
        self._command[:] = 0.0
        self._command_steps_left = 0
        self._advance(n_steps - left)

    def drive(self, v: np.ndarray, n_steps: int) -> None:
        """Command joint velocity v (nv,) rad/s for exactly ``n_steps`` physics steps and step them.

        The same as ``apply_joint_velocity(v, n_steps * timestep)`` then ``step(n_steps)`` (same clipping,
        joint-range cut and resulting state), in one call: the closed loop's per-tick path.

        Raises:
            InvalidParameterError: v of the wrong shape, or n_steps < 1.
        """
        v = np.asarray(v, dtype=np.float64)
        if v.shape != self._command.shape:
            raise InvalidParameterError(f"v must have shape {self._command.shape}, got {v.shape}")
        if n_steps < 1:
            raise InvalidParameterError(f"n_steps must be >= 1, got {n_steps}")
        drive_kernel(
            v,
            1.0 / (n_steps * self.timestep),
            self._drive_table,
            self._drive_indices,
            self._position_source,
            self._ctrl,
        )
        self._command_steps_left = 0
        mujoco.mj_step(self.model, self.data, nstep=n_steps)
        self._kinematics_stale = True

    def _advance(self, n_steps: int) -> None:
        """mj_step n_steps times with the command limited so that the target stays in its range meanwhile."""
        if n_steps <= 0:
            return
        limit_kernel(
            1.0 / (n_steps * self.timestep),
            self._drive_table,
            self._drive_indices,
            self._position_source,
            self._ctrl,
        )
        mujoco.mj_step(self.model, self.data, nstep=n_steps)
        self._kinematics_stale = True

    def environment_geoms(self) -> list[SceneGeom]:
        """The geoms not carried by the arm (table, objects...) at their current poses (see
        :func:`~sctqp.sim.scene_parts.environment_geoms`)."""
        geoms = environment_geoms(self.model, self.data, self.joint_names)
        self._kinematics_stale = False
        return geoms

    # ---------------------------------------------------------------- health

    def warnings(self) -> dict[str, int]:
        """The nonzero MuJoCo warning counters since the last reset, by name (e.g. {"BADQACC": 3})."""
        counts = {}
        for index, warning in enumerate(self.data.warning):
            if warning.number:
                counts[mujoco.mjtWarning(index).name.removeprefix("mjWARN_")] = int(warning.number)
        return counts

    def check_warnings(self) -> None:
        """Raise SimulationError if MuJoCo warned since the last reset (it resets NaN states silently)."""
        counts = self.warnings()
        if counts:
            raise SimulationError(f"MuJoCo warnings at t = {self.time:.4f} s: {counts}")

    # ---------------------------------------------------------------- rendering

    def render(self, width: int = 640, height: int = 480, camera: str | int = "workspace") -> np.ndarray:
        """RGB image (height, width, 3) uint8 of the current state from a named camera (or -1: free camera).

        Raises:
            InvalidParameterError: unknown camera (lists the valid names), a size beyond the offscreen buffer.
        """
        cameras = [self.model.camera(i).name for i in range(self.model.ncam)]
        if isinstance(camera, str) and camera not in cameras:
            raise InvalidParameterError(f"unknown camera {camera!r}; the scene's cameras are {cameras}")
        max_w, max_h = int(self.model.vis.global_.offwidth), int(self.model.vis.global_.offheight)
        if not (0 < width <= max_w and 0 < height <= max_h):
            raise InvalidParameterError(
                f"image size must be within 1..{max_w} x 1..{max_h}, got {width} x {height}"
            )
        key = (width, height)
        if key not in self._renderers:
            self._renderers[key] = mujoco.Renderer(self.model, height=height, width=width)
        renderer = self._renderers[key]
        self._update_kinematics()
        renderer.update_scene(self.data, camera=camera)
        return renderer.render()

    def close(self) -> None:
        """Release the offscreen renderers (rendering again creates new ones)."""
        close_renderers(self._renderers)
