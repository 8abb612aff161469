"""Closed loop: a scripted user, the SharedController and a MuJoCo arm, ticked at a fixed control rate.

Each tick: observe (MuJoCo joint positions, site position, the controller's last section query), ask the user
for a command, run one controller step, send the joint velocity to the arm for one control period and step
the physics ``round(1 / (control_rate * timestep))`` times (``MujocoArm.drive``: one mj_step call). Every
tick is logged into preallocated arrays. Any MuJoCo warning (NaN/Inf state, which MuJoCo resets silently,
buffer overflows...) fails the run loudly: ``SimulationError`` (the counters are read every tick;
``MujocoArm.check_warnings`` raises). Throughput figures:
docs/decisions/0061-closed-loop-drive-kernel-and-lazy-observation.md.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sctqp.control.controller import SharedController
from sctqp.control.status import ControlStatus
from sctqp.cylinder import GeneralizedCylinder, SectionQuery
from sctqp.errors import InvalidParameterError, SimulationError
from sctqp.sim.scene import MujocoArm

STATUS_ORDER: tuple[ControlStatus, ...] = tuple(ControlStatus)
_STATUS_CODE = {status: code for code, status in enumerate(STATUS_ORDER)}


@dataclass(slots=True)
class Observation:
    """What a scripted user sees at a tick (SI units, world frame).

    time: s; q: (nv,) rad (MuJoCo); ee_position: (3,) m (MuJoCo site); phase, level, margin: of the last
    section query; center (3,), tangent (3,), basis (3, 2): that section's frame; status: last ControlStatus.
    """

    time: float
    q: np.ndarray
    ee_position: np.ndarray
    phase: float
    level: float
    margin: float
    center: np.ndarray
    tangent: np.ndarray
    basis: np.ndarray
    status: ControlStatus | None


@dataclass(slots=True)
class _GivenSection:
    """The section fields of an observation built by its constructor."""

    phase: float
    level: float
    margin: float
    center: np.ndarray
    tangent: np.ndarray
    basis: np.ndarray


class _TickObservation(Observation):
    """The closed loop's Observation: the section fields come from the controller's last query, built on
    first access (a user that reads none of them costs no SectionQuery). ``ClosedLoop.run`` resolves it before
    the controller's step whenever the user kept a reference, so a kept observation never changes."""

    __slots__ = ("_controller", "_fallback", "_query")

    def __init__(
        self,
        time: float,
        q: np.ndarray,
        ee_position: np.ndarray,
        phase: float,
        level: float,
        margin: float,
        center: np.ndarray,
        tangent: np.ndarray,
        basis: np.ndarray,
        status: ControlStatus | None,
    ) -> None:
        """Observation's constructor (for ``dataclasses.replace``; the loop builds these without it)."""
        self.time, self.q, self.ee_position, self.status = time, q, ee_position, status
        self._controller = None
        self._fallback = None
        self._query = _GivenSection(phase, level, margin, center, tangent, basis)

    def _section(self) -> SectionQuery | _GivenSection:
        query = self._query
        if query is None:
            query = self._controller.last_query
            if query is None:  # no successful tick yet: the loop's query of the start position
                query = self._fallback
            self._query = query
        return query

    @property
    def phase(self) -> float:  # type: ignore[override]
        return float(self._section().phase)

    @property
    def level(self) -> float:  # type: ignore[override]
        return float(self._section().level)

    @property
    def margin(self) -> float:  # type: ignore[override]
        return float(self._section().margin)

    @property
    def center(self) -> np.ndarray:  # type: ignore[override]
        return self._section().center

    @property
    def tangent(self) -> np.ndarray:  # type: ignore[override]
        return self._section().tangent

    @property
    def basis(self) -> np.ndarray:  # type: ignore[override]
        return self._section().basis


_new_object = object.__new__
_reference_count = sys.getrefcount


#: ``user(t, observation) -> command``: a (3,) array in [-1, 1], None ("no new command") or anything else
#: (the controller reports it as invalid input).
User = Callable[[float, Observation], object]


@dataclass
class Rollout:
    """Per-tick log of a closed-loop run (n ticks).

    time (n,) s; q (n, nv) rad (before the tick's command); velocity (n, nv) rad/s commanded;
    ee_position (n, 3) m (MuJoCo site, before the command); command (n, 3) as received (NaN kept);
    phase, level, margin, slack (n,); status (n,) int codes into ``STATUS_ORDER``; solve_time_s (n,);
    wall_time_s: wall-clock duration of the run; control_period: s; q_min, q_max (nv,): the robot's limits.
    """

    time: np.ndarray
    q: np.ndarray
    velocity: np.ndarray
    ee_position: np.ndarray
    command: np.ndarray
    phase: np.ndarray
    level: np.ndarray
    margin: np.ndarray
    slack: np.ndarray
    status: np.ndarray
    solve_time_s: np.ndarray
    wall_time_s: float
    control_period: float
    q_min: np.ndarray
    q_max: np.ndarray

    @property
    def n_ticks(self) -> int:
        return int(self.time.shape[0])

    def statuses(self) -> list[ControlStatus]:
        """The status of every tick as ControlStatus values."""
        return [STATUS_ORDER[int(code)] for code in self.status]

    def joint_limit_violation(self) -> float:
        """Largest excursion (rad, >= 0) of any joint beyond [q_min, q_max] over the run."""
        if self.n_ticks == 0:
            return 0.0
        over = np.maximum(self.q - self.q_max[None, :], self.q_min[None, :] - self.q)
        return float(max(0.0, over.max()))

    def ee_speed(self) -> np.ndarray:
        """(n - 1,) m/s end-effector speed by finite differences of the logged positions."""
        if self.n_ticks < 2:
            return np.zeros(0)
        return np.linalg.norm(np.diff(self.ee_position, axis=0), axis=1) / self.control_period

    def depth_beyond_wall(self, cylinder: GeneralizedCylinder, ticks: slice = slice(None)) -> float:
        """Largest distance (m, >= 0) of the logged end-effector beyond ``cylinder``'s wall over ``ticks``.

        Measured in each point's section along the ray from the section centre: |y| (1 - 1 / level) where
        level > 1. Points behind the start or beyond the end cap are measured in the first or last section.
        """
        depth = 0.0
        for position in self.ee_position[ticks]:
            query = cylinder.locate(position)
            if query.level > 1.0:
                depth = max(depth, math.hypot(*query.local) * (1.0 - 1.0 / query.level))
        return depth

    def summary(self) -> dict[str, float | int | dict[str, int]]:
        """max_level, min_margin, max_ee_speed (m/s), status_counts {name: count}, max_joint_limit_violation
        (rad), max_slack (m/s), median/p99 solve time (s), simulated_time_s, wall_time_s, real_time_factor."""
        counts = np.bincount(self.status.astype(np.int64), minlength=len(STATUS_ORDER))
        speeds = self.ee_speed()
        simulated = self.n_ticks * self.control_period
        return {
            "n_ticks": self.n_ticks,
            "max_level": float(np.nanmax(self.level)) if self.n_ticks else float("nan"),
            "min_margin": float(np.nanmin(self.margin)) if self.n_ticks else float("nan"),
            "max_ee_speed": float(speeds.max()) if speeds.size else 0.0,
            "status_counts": {s.name: int(c) for s, c in zip(STATUS_ORDER, counts, strict=True) if c},
            "max_joint_limit_violation": self.joint_limit_violation(),
            "max_slack": float(self.slack.max()) if self.n_ticks else 0.0,
            "median_solve_time_s": float(np.median(self.solve_time_s)) if self.n_ticks else float("nan"),
            "p99_solve_time_s": float(np.percentile(self.solve_time_s, 99)) if self.n_ticks else float("nan"),
            "simulated_time_s": simulated,
            "wall_time_s": self.wall_time_s,
            "real_time_factor": simulated / self.wall_time_s if self.wall_time_s > 0 else float("inf"),
        }


class ClosedLoop:
    """Run a SharedController on a MujocoArm with a scripted user.

    control_rate: Hz; must be an integer divisor of the physics rate 1 / arm.timestep (within 1e-9).
    The controller's ``config.dt`` should equal 1 / control_rate (checked).
    """

    def __init__(self, arm: MujocoArm, controller: SharedController, *, control_rate: float = 1000.0) -> None:
        if not (math.isfinite(control_rate) and control_rate > 0.0):
            raise InvalidParameterError(f"control_rate must be > 0 Hz, got {control_rate}")
        ratio = 1.0 / (control_rate * arm.timestep)
        n_sub = round(ratio)
        if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * max(1.0, ratio):
            raise InvalidParameterError(
                f"control_rate {control_rate} Hz must divide the physics rate {1.0 / arm.timestep} Hz"
            )
        period = 1.0 / control_rate
        if abs(controller.config.dt - period) > 1e-12:
            raise InvalidParameterError(
                f"controller.config.dt ({controller.config.dt} s) must equal 1 / control_rate ({period} s)"
            )
        if controller.nv != len(arm.joint_names):
            raise InvalidParameterError(
                f"controller has {controller.nv} joints, the arm {len(arm.joint_names)}"
            )
        self.arm = arm
        self.controller = controller
        self.control_rate = float(control_rate)
        self.control_period = period
        self.substeps = n_sub

    def run(self, user: User, duration: float, *, q0: np.ndarray | None = None) -> Rollout:
        """Run for ``duration`` s of simulated time from q0 (nv,) (None: the arm's current state).

        user(t, observation) returns the command (3,) for this tick, or None for "no new command" (the last
        one and its timestamp are kept, so it goes stale). Raises SimulationError on any MuJoCo warning.
        """
        if not (math.isfinite(duration) and duration > 0.0):
            raise InvalidParameterError(f"duration must be > 0 s, got {duration}")
        arm = self.arm
        controller = self.controller
        if q0 is not None:
            arm.reset(q0)
        controller.reset()
        n = round(duration * self.control_rate)
        nv = controller.nv
        log_time = np.zeros(n)
        log_q = np.zeros((n, nv))
        log_v = np.zeros((n, nv))
        log_p = np.zeros((n, 3))
        log_u = np.zeros((n, 3))
        log_phase = np.zeros(n)
        log_level = np.zeros(n)
        log_margin = np.zeros(n)
        log_slack = np.zeros(n)
        log_status = np.zeros(n, dtype=np.int8)
        log_solve = np.zeros(n)

        period = self.control_period
        substeps = self.substeps
        command: object = np.zeros(3)
        command_time = -math.inf
        p0 = arm.ee_position()
        start_query = controller.cylinder.locate(p0, None)
        status: ControlStatus | None = None
        t_start = arm.time
        warning_counts = arm.data.warning.number  # a live view of MuJoCo's warning counters
        no_warnings = np.zeros_like(warning_counts).tobytes()  # comparing bytes is the cheapest check
        status_code = _STATUS_CODE
        get_q = arm.q
        get_position = arm.ee_position
        drive = arm.drive
        step = controller.step
        wall_start = time.perf_counter()
        for k in range(n):
            t = t_start + k * period
            q = get_q()
            p = get_position()
            observation = _new_object(_TickObservation)
            observation.time = t
            observation.q = q
            observation.ee_position = p
            observation.status = status
            observation._controller = controller
            observation._fallback = start_query
            observation._query = None
            new_command = user(t, observation)
            if observation._query is None and _reference_count(observation) > 2:
                observation._section()  # the user kept it: fix its section before this tick's step
            if new_command is not None:
                command = new_command
                command_time = t
            result = step(q, command, command_time, t)
            velocity = result.velocity
            drive(velocity, substeps)
            if warning_counts.tobytes() != no_warnings:
                arm.check_warnings()
                raise SimulationError("MuJoCo warning counters are nonzero")  # check_warnings raised already
            status = result.status
            diag = result.diagnostics
            log_time[k] = t
            log_q[k] = q
            log_v[k] = velocity
            log_p[k] = p
            try:
                log_u[k] = command
            except Exception:  # not a (3,) numeric command, whatever its conversion raises: logged as NaN
                log_u[k] = np.nan
            log_phase[k] = diag.phase
            log_level[k] = diag.level
            log_margin[k] = diag.margin
            log_slack[k] = diag.slack
            log_status[k] = status_code[status]
            log_solve[k] = diag.solve_time_s
        wall = time.perf_counter() - wall_start
        robot = controller.robot
        return Rollout(
            time=log_time,
            q=log_q,
            velocity=log_v,
            ee_position=log_p,
            command=log_u,
            phase=log_phase,
            level=log_level,
            margin=log_margin,
            slack=log_slack,
            status=log_status,
            solve_time_s=log_solve,
            wall_time_s=wall,
            control_period=period,
            q_min=np.asarray(robot.q_min, dtype=np.float64).copy(),
            q_max=np.asarray(robot.q_max, dtype=np.float64).copy(),
        )
