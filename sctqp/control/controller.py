"""SharedController: one control tick = kinematics, cylinder query, QP rows, warm-started proxsuite solve.

Tick problem on x = [v (nv,) rad/s, slack (1,) m/s] (see ``sctqp.control.qp`` and
``sctqp.control.constraints``):

    min  w_lin ||J_p v - v_des||^2 + w_rot ||J_w v - w_des||^2 + rho ||v||^2
         + w_post ||v - k_post (q_home - q)||^2 + w_slack slack^2 + c_slack slack          (times 1/2)
    s.t. joint velocity box (hard): velocity damper on [q_min + margin, q_max - margin] and |v| <= v_max
         cylinder rows (soft through the slack):  G_k J_p v - slack <= r_k,  0 <= slack <= slack_max

rho = damping + singular_damping (1 - w / w0)^2 when the position manipulability w = sqrt(det(J_p J_p^T))
falls below w0 (``manipulability_threshold``), so joint speeds stay bounded near singularities (and the box
bounds them by v_max in any case). The posture term (small weight) pulls toward q_home mostly in the task's
null space. The linear slack cost c_slack makes the penalty exact: as long as the rows can be met (their
multipliers stay below c_slack), the slack is exactly zero and the cylinder is hard.

Recovery: outside the cylinder every violated row asks for motion back at ``recovery_speed`` (m/s); if the
hard joint box prevents it, the slack (at most ``slack_max`` m/s) takes the difference, so the QP stays
feasible and v = 0 is always feasible when ``slack_max >= recovery_speed + |section velocity|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sctqp.control.constraints.cylinder_rows import PAD_UPPER, SLOPE_METHODS, CylinderRows, RowMode
from sctqp.control.constraints.joint_limits import JointVelocityBox
from sctqp.control.input_mapping import AngularVelocityMapping, LinearVelocityMapping
from sctqp.control.qp import QPOutcome, QPSettings, TickQP
from sctqp.control.status import ControlStatus, InputStatus, StepDiagnostics, StepResult
from sctqp.errors import InvalidParameterError


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of :class:`SharedController` (SI units). Validated at construction.

    dt: control period (s). row_mode: "polytope" (inscribed n-gon, ``n_sides`` rows) or "barrier" (one row).
    row_gain: rate (1/s) at which the distance to the wall may close (<= 1/dt). recovery_speed: m/s back
    inside when outside. end_cap / end_cap_phase, start_cap / start_cap_phase, cap_margin (m): the cap
    planes of the span (see ``constraints.cylinder_rows``). tangent_step (m or None): None disables the rows'
    dependence on the moving section; otherwise the scale of its fold test (and the forward-difference step of
    slope_method "difference"). slope_method: "analytic" (per-segment derivative, no extra cylinder query) or
    "difference" (one extra cylinder query per tick).
    wall_margin (level units in [0, 1)): the rows keep the level below 1 - wall_margin.
    slope_reuse_distance (m): reuse the tangential slope while p stays this close to its probe (0: never).
    linear_weight, angular_weight: task weights. damping, singular_damping, manipulability_threshold (m^3):
    regularisation rho. posture_weight, posture_gain (1/s): pull toward q_home. slack_weight,
    slack_linear_weight, slack_max (m/s): slack penalty and bound. joint_margin (rad), joint_gain (1/s):
    joint-limit damper. qp: solver settings.
    """

    dt: float = 0.001
    row_mode: str = "polytope"
    n_sides: int = 8
    row_gain: float = 50.0
    recovery_speed: float = 0.05
    end_cap: bool = True
    end_cap_phase: float = 0.9
    start_cap: bool = True
    start_cap_phase: float = 0.1
    cap_margin: float = 0.002
    tangent_step: float | None = 0.0002
    slope_method: str = "analytic"
    wall_margin: float = 0.0
    slope_reuse_distance: float = 0.0
    linear_weight: float = 1.0
    angular_weight: float = 0.1
    damping: float = 1e-5
    singular_damping: float = 1e-2
    manipulability_threshold: float = 0.01
    posture_weight: float = 1e-4
    posture_gain: float = 1.0
    slack_weight: float = 1e4
    slack_linear_weight: float = 10.0
    slack_max: float = 1.0
    joint_margin: float = 0.1
    joint_gain: float = 20.0
    qp: QPSettings = field(default_factory=QPSettings)

    def __post_init__(self) -> None:
        def positive(name: str, allow_zero: bool = False) -> None:
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and math.isfinite(value)
            ok = ok and (value >= 0.0 if allow_zero else value > 0.0)
            if not ok:
                bound = ">= 0" if allow_zero else "> 0"
                raise InvalidParameterError(
                    f"ControllerConfig.{name} must be finite and {bound}, got {value!r}"
                )

        for name in (
            "dt",
            "row_gain",
            "recovery_speed",
            "linear_weight",
            "slack_weight",
            "slack_max",
            "joint_gain",
            "manipulability_threshold",
            "posture_gain",
        ):
            positive(name)
        for name in (
            "angular_weight",
            "damping",
            "singular_damping",
            "posture_weight",
            "slack_linear_weight",
            "joint_margin",
        ):
            positive(name, allow_zero=True)
        if self.row_mode not in [m.value for m in RowMode]:
            raise InvalidParameterError(
                f"ControllerConfig.row_mode must be one of {[m.value for m in RowMode]}, "
                f"got {self.row_mode!r}"
            )
        if int(self.n_sides) != self.n_sides or self.n_sides < 3:
            raise InvalidParameterError(
                f"ControllerConfig.n_sides must be an integer >= 3, got {self.n_sides}"
            )
        if self.row_gain * self.dt > 1.0 + 1e-12:
            raise InvalidParameterError(
                f"ControllerConfig.row_gain * dt must be <= 1 (the wall may be reached in one tick at most), "
                f"got {self.row_gain} * {self.dt}"
            )
        if self.damping + self.posture_weight <= 0.0:
            raise InvalidParameterError("damping + posture_weight must be > 0 so the QP is strictly convex")
        if self.tangent_step is not None and not (math.isfinite(self.tangent_step) and self.tangent_step > 0):
            raise InvalidParameterError(
                f"ControllerConfig.tangent_step must be > 0 m or None, got {self.tangent_step}"
            )
        positive("slope_reuse_distance", allow_zero=True)
        if self.slope_method not in SLOPE_METHODS:
            raise InvalidParameterError(
                f"ControllerConfig.slope_method must be one of {list(SLOPE_METHODS)}, "
                f"got {self.slope_method!r}"
            )
        if not (math.isfinite(self.wall_margin) and 0.0 <= self.wall_margin < 1.0):
            raise InvalidParameterError(
                f"ControllerConfig.wall_margin must be in [0, 1), got {self.wall_margin}"
            )
        if not (math.isfinite(self.cap_margin) and self.cap_margin >= 0.0):
            raise InvalidParameterError(f"ControllerConfig.cap_margin must be >= 0 m, got {self.cap_margin}")
        if not 0.0 <= self.start_cap_phase <= 1.0:
            raise InvalidParameterError(
                f"ControllerConfig.start_cap_phase must be in [0, 1], got {self.start_cap_phase}"
            )
        if not 0.0 <= self.end_cap_phase <= 1.0:
            raise InvalidParameterError(
                f"ControllerConfig.end_cap_phase must be in [0, 1], got {self.end_cap_phase}"
            )
        if not isinstance(self.qp, QPSettings):
            raise InvalidParameterError("ControllerConfig.qp must be a QPSettings")


class SharedController:
    """Shared controller for one robot and one generalized cylinder.

    robot: RobotModel (``kinematics(q) -> (p (3,), R (3, 3), J (6, nv))``, ``q_min``, ``q_max``, ``v_max``,
    ``q_home``); cylinder: GeneralizedCylinder; mapping: LinearVelocityMapping or AngularVelocityMapping.
    """

    def __init__(
        self,
        robot: Any,
        cylinder: Any,
        mapping: LinearVelocityMapping | AngularVelocityMapping | None = None,
        config: ControllerConfig | None = None,
    ) -> None:
        self.robot = robot
        self.config = config if config is not None else ControllerConfig()
        self.mapping = mapping if mapping is not None else LinearVelocityMapping()
        cfg = self.config
        nv = int(robot.nv)
        self.nv = nv
        self.joint_box = JointVelocityBox(
            robot.q_min, robot.q_max, robot.v_max, margin=cfg.joint_margin, gain=cfg.joint_gain
        )
        self.rows = CylinderRows(
            cfg.row_mode,
            n_sides=cfg.n_sides,
            gain=cfg.row_gain,
            recovery_speed=cfg.recovery_speed,
            end_cap=cfg.end_cap,
            end_cap_phase=cfg.end_cap_phase,
            start_cap=cfg.start_cap,
            start_cap_phase=cfg.start_cap_phase,
            cap_margin=cfg.cap_margin,
            tangent_step=cfg.tangent_step,
            wall_margin=cfg.wall_margin,
            slope_reuse_distance=cfg.slope_reuse_distance,
            slope=cfg.slope_method,
        )
        self.qp = TickQP(nv + 1, self.rows.n_rows, cfg.qp)
        self.rows.upper = self.qp.u  # the rows write their bounds straight into the QP
        self.q_home = np.array(robot.q_home, dtype=np.float64).reshape(nv)
        # preallocated buffers
        self._weights_with_rotation = np.full((6, 1), cfg.linear_weight)
        self._weights_with_rotation[3:] = cfg.angular_weight
        self._weights_linear_only = np.full((6, 1), cfg.linear_weight)
        self._weights_linear_only[3:] = 0.0
        # gradient: g_v = -[W J; c I]^T [twist; q_home - q], c = posture_weight * posture_gain
        self._extended_weighted = np.zeros((6 + nv, nv))
        self._extended_weighted[6:][np.diag_indices(nv)] = cfg.posture_weight * cfg.posture_gain
        self._weighted_jacobian = self._extended_weighted[:6]
        self._extended_weighted_t = self._extended_weighted.T  # a view: follows the weighted Jacobian
        self._posture_weight = float(cfg.posture_weight)
        self._q_shape = (nv,)
        self._extended_target = np.zeros(6 + nv)
        self._twist = self._extended_target[:6]
        self._posture_error = self._extended_target[6:]
        self._jjt = np.zeros((3, 3))
        self._predicted = np.zeros(3)
        self._linear_des = self._twist[:3]
        self._angular_des = self._twist[3:]
        self._h_diagonal = self.qp.H.reshape(-1)[0 : nv * (nv + 2) : nv + 2]
        self._h_task = self.qp.H[:nv, :nv]
        self._c_task = self.qp.C[:, :nv]
        self._g_task = self.qp.g[:nv]
        self._l_box_v = self.qp.l_box[:nv]
        self._u_box_v = self.qp.u_box[:nv]
        self.qp.C[:, nv] = -1.0
        self.qp.H[nv, nv] = cfg.slack_weight
        self.qp.g[nv] = cfg.slack_linear_weight
        self.qp.l_box[nv] = 0.0
        self.qp.u_box[nv] = cfg.slack_max
        self.phase_hint: float | None = None
        self.cylinder = cylinder
        self.section_velocity: np.ndarray | None = None
        self.last_query: Any = None
        self._last_kinematics: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ public API
    def set_cylinder(self, cylinder: Any, section_velocity: np.ndarray | None = None) -> None:
        """Swap in a (deformed) cylinder; optionally the section velocity (3,) m/s to feed forward.

        The phase hint is kept (a deformed cylinder keeps its phase parametrisation).
        """
        if section_velocity is not None:
            section_velocity = np.array(section_velocity, dtype=np.float64).reshape(-1)
            if section_velocity.shape != (3,) or not np.all(np.isfinite(section_velocity)):
                raise InvalidParameterError(
                    f"section_velocity must be a finite (3,) array in m/s, got {section_velocity!r}"
                )
        self.cylinder = cylinder
        self.section_velocity = section_velocity
        self.rows.forget()

    def set_mapping(self, mapping: LinearVelocityMapping | AngularVelocityMapping) -> None:
        """Swap the input mapping (e.g. on an SCT state change)."""
        self.mapping = mapping

    def reset(self) -> None:
        """Forget the phase hint, held orientation and last command."""
        self.phase_hint = None
        self.last_query = None
        self.rows.forget()
        self.mapping.reset()

    def tick_problem(self) -> Any:
        """A copy of the last tick's QP and geometry as a ``reference.TickProblem`` (for cross-checks).

        Call it right after :meth:`step` (the kinematics buffers are read). Not for the hot path.
        """
        from sctqp.control.reference import TickProblem

        if self.last_query is None or self._last_kinematics is None:
            raise InvalidParameterError("tick_problem needs a previous successful step")
        p, jacobian = self._last_kinematics
        rows = self.rows
        caps = []
        k = rows.n_main
        for enabled, function in (
            (rows.end_cap, self.cylinder.end_cap_row),
            (rows.start_cap, self.cylinder.start_cap_row),
        ):
            if enabled:
                if rows.upper[k] < PAD_UPPER:
                    a, b = function(self.last_query)
                    a = np.array(a, dtype=np.float64)
                    caps.append((a, float(b) - rows.cap_margin * float(np.linalg.norm(a))))
                k += 1
        qp = self.qp
        return TickProblem(
            H=qp.H.copy(),
            g=qp.g.copy(),
            C=qp.C.copy(),
            l=qp.l.copy(),
            u=qp.u.copy(),
            l_box=qp.l_box.copy(),
            u_box=qp.u_box.copy(),
            nv=self.nv,
            position=np.array(p, dtype=np.float64),
            linear_jacobian=np.array(jacobian[:3], dtype=np.float64),
            query=self.last_query,
            chi=float(self.cylinder.chi),
            horizon=1.0 / self.config.row_gain,
            caps=tuple(caps),
        )

    def step(self, q: Any, command: Any, command_time: float, now: float) -> StepResult:
        """One control tick; never raises.

        q: (nv,) rad; command: (3,) in [-1, 1] (anything else -> INVALID_INPUT); command_time, now: s (same
        clock). Returns joint velocity (nv,) rad/s, a ControlStatus and diagnostics.
        """
        try:
            return self._step(q, command, command_time, now)
        except Exception as error:  # the tick must not raise: report and stop
            return self._stop(ControlStatus.INVALID_STATE, f"{type(error).__name__}: {error}")

    # ------------------------------------------------------------------ internals
    def _stop(
        self, status: ControlStatus, message: str, diagnostics: StepDiagnostics | None = None
    ) -> StepResult:
        diag = diagnostics if diagnostics is not None else StepDiagnostics()
        diag.message = message
        return StepResult(velocity=np.zeros(self.nv), status=status, diagnostics=diag)

    def _step(self, q: Any, command: Any, command_time: float, now: float) -> StepResult:
        nv = self.nv
        cfg = self.config
        if type(q) is not np.ndarray or q.dtype != np.float64:
            q = np.asarray(q, dtype=np.float64)
        if q.shape != self._q_shape or not math.isfinite(float(q.sum())):
            return self._stop(ControlStatus.INVALID_STATE, f"q must be a finite ({nv},) array, got {q!r}")
        p, rotation, jacobian = self.robot.kinematics(q)
        cylinder = self.cylinder
        query = cylinder.locate(p, self.phase_hint)
        level = float(query.level)
        phase = float(query.phase)
        if not (math.isfinite(level) and math.isfinite(phase)):
            return self._stop(ControlStatus.INVALID_STATE, "cylinder query returned non-finite values")
        self.phase_hint = phase
        self.last_query = query
        self._last_kinematics = (p, jacobian)

        # desired twist
        if type(command_time) is not float or type(now) is not float:
            try:
                command_time = float(command_time)
                now = float(now)
            except (TypeError, ValueError):
                command_time = now = math.nan  # an unreadable timestamp counts as stale
        mapping = self.mapping
        input_status = mapping.desired_twist(
            command,
            command_time,
            now,
            rotation,
            query.tangent,
            query.basis,
            self._linear_des,
            self._angular_des,
        )

        # objective: H_vv = J^T W J + (rho + w_post) I,  g_v = -[W J; c I]^T [twist; q_home - q]
        qp = self.qp
        jp = jacobian[:3]
        weights = self._weights_with_rotation if mapping.tracks_orientation else self._weights_linear_only
        jw = self._weighted_jacobian
        np.multiply(jacobian, weights, out=jw)
        np.matmul(jacobian.T, jw, out=self._h_task)
        jjt = self._jjt
        np.matmul(jp, jp.T, out=jjt)
        manipulability = math.sqrt(max(_det3(jjt), 0.0))
        rho = cfg.damping
        w0 = cfg.manipulability_threshold
        if manipulability < w0:
            ratio = 1.0 - manipulability / w0
            rho += cfg.singular_damping * ratio * ratio
        self._h_diagonal += rho + self._posture_weight
        np.subtract(self.q_home, q, out=self._posture_error)
        g_task = self._g_task
        np.matmul(self._extended_weighted_t, self._extended_target, out=g_task)
        np.negative(g_task, out=g_task)

        # constraints
        rows = self.rows
        rows.compute(cylinder, query, p, self.section_velocity)
        np.matmul(rows.directions, jp, out=self._c_task)
        self.joint_box.compute(q, self._l_box_v, self._u_box_v)

        outcome = qp.solve()
        if outcome is not QPOutcome.SOLVED:
            diag = self._diagnostics(query, phase, level, p, manipulability, rho)
            if outcome is QPOutcome.NON_FINITE_INPUT:
                if not (math.isfinite(float(jacobian.sum())) and math.isfinite(float(p.sum()))):
                    return self._stop(
                        ControlStatus.INVALID_STATE, "kinematics returned non-finite values", diag
                    )
            return self._stop(ControlStatus.QP_FAILED, f"QP {outcome.value} ({qp.solver_status})", diag)
        velocity = qp.x[:nv].copy()
        slack = float(qp.x[nv])
        predicted = np.empty(3)
        np.matmul(jp, velocity, out=predicted)
        # rows at their bound (padded rows have C x - u of about -1e20)
        active = 0
        for excess in qp.row_excess.tolist():
            if excess > -1e-6:
                active += 1
        if input_status is InputStatus.OK:
            status = ControlStatus.SLACK_ACTIVE if slack > 1e-7 else ControlStatus.OK
        elif input_status is InputStatus.INVALID:
            status = ControlStatus.INVALID_INPUT
        else:
            status = ControlStatus.STALE_INPUT
        twist = self._twist.copy()
        diag = StepDiagnostics(
            phase,
            float(query.margin),
            level,
            slack,
            active,
            qp.iterations,
            qp.solve_time_s,
            twist[:3],
            twist[3:],
            predicted,
            p,  # kinematics returns fresh arrays (RobotModel.kinematics), safe to hand out
            manipulability,
            rho,
            qp.solver_status,
        )
        return StepResult(velocity, status, diag)

    def _diagnostics(
        self, query: Any, phase: float, level: float, p: Any, manipulability: float, rho: float
    ) -> StepDiagnostics:
        """Diagnostics of a tick whose QP answer is not used (no slack, velocity or active rows)."""
        qp = self.qp
        return StepDiagnostics(
            phase=phase,
            margin=float(query.margin),
            level=level,
            iterations=qp.iterations,
            solve_time_s=qp.solve_time_s,
            desired_linear_velocity=self._linear_des.copy(),
            desired_angular_velocity=self._angular_des.copy(),
            ee_position=np.array(p, dtype=np.float64),
            manipulability=manipulability,
            damping=rho,
            qp_status=qp.solver_status,
        )


def _det3(m: np.ndarray) -> float:
    """Determinant of a (3, 3) array with Python floats."""
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
