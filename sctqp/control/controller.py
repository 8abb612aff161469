"""SharedController: one control tick = kinematics, cylinder location, constraint blocks, warm-started solve.

Tick problem on x = [v (nv,) rad/s, slack (1,) m/s]: the objective of :mod:`sctqp.control.objective`, subject
to the constraint blocks (:mod:`sctqp.control.constraints.block`): the joint velocity box (hard: a velocity
damper on [q_min + margin, q_max - margin] and |v| <= v_max), the cylinder's section rows and cap rows (soft
through the shared slack, 0 <= slack <= slack_max) and any extra blocks, in that order of rows.

Recovery: outside the cylinder the rows ask for motion back inside at ``recovery_speed`` (m/s) at most,
whatever the number of violated rows, and the status is RECOVERING; if the hard joint box prevents it, the
slack takes the difference (SLACK_ACTIVE), so the QP stays feasible and v = 0 is feasible when
``slack_max >= recovery_speed + |section velocity|``.

Readings: q is pinocchio's configuration (nq,): a continuous joint takes (cos, sin). It is refused
(INVALID_STATE, before the QP) unless it is a real (nq,) array whose bounded joints are within
``joint_limits.reading_tolerance`` of the limits and whose (cos, sin) pairs lie on the unit circle (1e-6);
the joint box and the posture term read the joint positions (nv,) (a continuous joint's angle, taken the
short way round from q_home's); any layout is copied into the C-contiguous, writeable
float64 layout the kernels were compiled for, so no tick compiles. Timestamps must be real numbers.

Hot path: the location (``GeneralizedCylinder.locate_into``), each block's update, the objective and the QP's
checks are numba kernels writing into preallocated buffers, compiled (or loaded from numba's cache) when the
controller is built. ``last_query`` is built from the tick's locate buffer only when read.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np

from sctqp.control.constraints.block import BlockViews, ConstraintBlock, TickContext
from sctqp.control.constraints.cylinder_rows import CylinderConstraint
from sctqp.control.constraints.joint_limits import JointVelocityBox
from sctqp.control.input_mapping import InputMapping, LinearVelocityMapping
from sctqp.control.objective import assemble_objective, objective_workspace, read_answer, twist_view
from sctqp.control.oracles import TickProblem
from sctqp.control.protocols import CylinderLike, KinematicModel
from sctqp.control.qp import QPOutcome, TickQP
from sctqp.control.settings import ControllerConfig
from sctqp.control.status import ControlStatus, InputStatus, StepDiagnostics, StepResult, tick_diagnostics
from sctqp.cylinder.section_query import LEVEL, LOCATE_SIZE, PHASE, SectionQuery, query_from_buffer
from sctqp.errors import InvalidParameterError

__all__ = ["SharedController"]

_REAL_KINDS = frozenset("iuf")  # numpy dtype kinds of real numbers (bool, complex, object, text refused)


_CIRCLE_TOLERANCE = 1e-6  # how far a continuous joint's (cos, sin) may be off the unit circle


@numba.njit(cache=True)
def _reading_accepted(q: np.ndarray, low: np.ndarray, high: np.ndarray, cos_index: np.ndarray) -> bool:
    """True when every q[i] (nq,) is within [low[i], high[i]] (False for NaN) and each continuous joint's
    (q[c], q[c + 1]) for c in cos_index lies on the unit circle within _CIRCLE_TOLERANCE."""
    for i in range(q.shape[0]):
        if not (low[i] <= q[i] <= high[i]):
            return False
    for k in range(cos_index.shape[0]):
        c = q[cos_index[k]]
        s = q[cos_index[k] + 1]
        if not abs(c * c + s * s - 1.0) <= _CIRCLE_TOLERANCE:
            return False
    return True


@numba.njit(cache=True)
def _joint_positions_into(
    q: np.ndarray, q_index: np.ndarray, continuous: np.ndarray, reference: np.ndarray, out: np.ndarray
) -> None:
    """out (nv,): q[q_index[j]] for a bounded joint; for a continuous joint its angle atan2(sin, cos) taken
    within pi of reference[j] (so that reference - out is the short way round)."""
    for j in range(out.shape[0]):
        i = q_index[j]
        if continuous[j]:
            delta = math.atan2(q[i + 1], q[i]) - reference[j]
            delta -= 2.0 * math.pi * math.floor((delta + math.pi) / (2.0 * math.pi))
            out[j] = reference[j] + delta
        else:
            out[j] = q[i]


def _reading(q: Any) -> np.ndarray | None:
    """q as a fresh C-contiguous float64 array, or None unless it holds real numbers only."""
    try:
        array = np.asarray(q)
    except Exception:  # an object numpy cannot read
        return None
    if array.dtype.kind not in _REAL_KINDS:
        return None
    return np.array(array, dtype=np.float64, order="C")


def _compiled_layout(flags: Any) -> bool:
    """The array layout the kernels are compiled for: C-contiguous and writeable."""
    return flags.c_contiguous and flags.writeable


def _timestamp(value: Any) -> float:
    """A real timestamp (s) as float; NaN (stale) for anything else (bool, text, complex...)."""
    if type(value) is float:
        return value
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_)):
        try:
            return float(value)
        except OverflowError:
            return math.nan
    return math.nan


def _check_cylinder(cylinder: object) -> CylinderLike:
    if not isinstance(cylinder, CylinderLike):
        raise InvalidParameterError(
            f"cylinder must be a GeneralizedCylinder (or provide the CylinderLike interface: section_table, "
            f"locate_into, ...), got {type(cylinder).__name__}"
        )
    return cylinder


class SharedController:
    """Shared controller for one robot and one generalized cylinder.

    robot: a KinematicModel (e.g. RobotModel); cylinder: a CylinderLike (e.g. GeneralizedCylinder); mapping:
    LinearVelocityMapping or AngularVelocityMapping; config: ControllerConfig; extra_blocks: more
    ConstraintBlocks whose rows are appended after the cylinder's (e.g. keep-out half-spaces, the orientation
    cone); an extra block with a ``reset()`` method is reset after the warm-up and by :meth:`reset`.
    """

    def __init__(
        self,
        robot: KinematicModel,
        cylinder: CylinderLike,
        mapping: InputMapping | None = None,
        config: ControllerConfig | None = None,
        *,
        extra_blocks: Sequence[ConstraintBlock] = (),
    ) -> None:
        if not isinstance(robot, KinematicModel):
            raise InvalidParameterError(
                f"robot must be a RobotModel (or provide nv, q_min, q_max, v_max, q_home and kinematics(q)), "
                f"got {type(robot).__name__}"
            )
        nv = int(robot.nv)
        nq = int(getattr(robot, "nq", nv))
        continuous = np.asarray(getattr(robot, "continuous", np.zeros(nv, dtype=bool)), dtype=bool)
        q_index = np.asarray(getattr(robot, "q_index", np.arange(nv)), dtype=np.intp)
        if continuous.shape != (nv,) or q_index.shape != (nv,) or nq != nv + int(continuous.sum()):
            raise InvalidParameterError(
                f"robot with nq={nq}, nv={nv} must give continuous (nv,) bool and q_index (nv,) int "
                f"such that nq = nv + number of continuous joints, got {continuous!r}, {q_index!r}"
            )
        config = config if config is not None else ControllerConfig()
        if not isinstance(config, ControllerConfig):
            raise InvalidParameterError(f"config must be a ControllerConfig, got {config!r}")
        extra = list(extra_blocks)
        for k, block in enumerate(extra):
            n_rows = getattr(block, "n_rows", None)
            if not isinstance(block, ConstraintBlock) or not isinstance(n_rows, int) or n_rows < 0:
                raise InvalidParameterError(
                    f"extra_blocks[{k}] must be a ConstraintBlock (n_rows >= 0, bind, update), got {block!r}"
                )
        self.robot = robot
        self.config = config
        self.mapping: InputMapping = mapping if mapping is not None else LinearVelocityMapping()
        self.nv = nv
        self.nq = nq
        self.joint_box = JointVelocityBox(robot.q_min, robot.q_max, robot.v_max, config.joint_limits)
        self.cylinder_block = CylinderConstraint(config.rows)
        self.rows = self.cylinder_block.rows  # the section rows
        self.caps = self.cylinder_block.caps  # the cap rows
        row_blocks: list[ConstraintBlock] = [self.cylinder_block, *extra]
        self.extra_blocks = tuple(extra)
        n_in = sum(block.n_rows for block in row_blocks)
        self.qp = TickQP(nv + 1, n_in, config.qp)
        qp = self.qp
        velocity_lower, velocity_upper = qp.l_box[:nv], qp.u_box[:nv]
        self.joint_box.bind(BlockViews(qp.C[:0, :nv], qp.C[:0, nv], qp.u[:0], velocity_lower, velocity_upper))
        start = 0
        for block in row_blocks:
            stop = start + block.n_rows
            views = BlockViews(qp.C[start:stop, :nv], qp.C[start:stop, nv], qp.u[start:stop], velocity_lower,
                               velocity_upper)  # fmt: skip
            views.slack.fill(0.0)  # hard unless the block softens its rows
            block.bind(views)
            start = stop
        self.blocks: tuple[ConstraintBlock, ...] = (self.joint_box, *row_blocks)
        objective = config.objective
        self.q_home = np.array(robot.q_home, dtype=np.float64).reshape(nq)
        self._q_shape = (nq,)
        tolerance = config.joint_limits.reading_tolerance
        # acceptance box on q (nq,): the bounded joints' limits, open on the (cos, sin) entries
        self._q_accept_low = np.full(nq, -np.inf)
        self._q_accept_high = np.full(nq, np.inf)
        bounded = ~continuous
        self._q_accept_low[q_index[bounded]] = np.asarray(robot.q_min, dtype=np.float64)[bounded] - tolerance
        self._q_accept_high[q_index[bounded]] = np.asarray(robot.q_max, dtype=np.float64)[bounded] + tolerance
        self._cos_index = np.ascontiguousarray(q_index[continuous])
        self._has_continuous = bool(continuous.any())
        self._q_index = q_index
        self._continuous = continuous
        self._positions = np.zeros(nv)  # joint positions (nv,) of the tick (continuous joints only)
        home_positions = self.q_home[q_index].copy()
        if self._has_continuous:
            home_positions[continuous] = np.arctan2(
                self.q_home[self._cos_index + 1], self.q_home[self._cos_index]
            )
        self._home_positions = home_positions
        self._objective = objective_workspace(objective, home_positions)
        self._twist = twist_view(self._objective)  # written by the input mapping
        self._linear_des = self._twist[:3]
        self._angular_des = self._twist[3:]
        qp.H[nv, nv] = objective.slack_weight
        qp.g[nv] = objective.slack_linear_weight
        qp.l_box[nv] = 0.0
        qp.u_box[nv] = objective.slack_max
        # the tick's location lives in a flat buffer; last_query builds the SectionQuery from it on access
        self._query_buffer = np.zeros(LOCATE_SIZE)
        self._tangent_view = self._query_buffer[3:6]
        self._basis_view = self._query_buffer[6:12].reshape(3, 2)
        self._query_fresh = False  # the buffer holds the last tick's query
        self._query_object: SectionQuery | None = None
        self._tick = TickContext(nv, self._query_buffer, config.dt)
        self.phase_hint: float | None = None
        self.cylinder = _check_cylinder(cylinder)
        self.section_velocity: np.ndarray | None = None
        self._tick.cylinder = self.cylinder
        self._last_kinematics: tuple[np.ndarray, np.ndarray] | None = None
        self._warm_up()

    @property
    def last_query(self) -> SectionQuery | None:
        """SectionQuery of the last tick's end-effector position (None before the first tick, after reset)."""
        if self._query_fresh:
            self._query_object = query_from_buffer(self._query_buffer)
            self._query_fresh = False
        return self._query_object

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the tick's kernels for this robot's array types, so that the
        first tick is not slow. Every buffer written here is rewritten by each tick."""
        q = self.q_home
        _reading_accepted(q, self._q_accept_low, self._q_accept_high, self._cos_index)
        _joint_positions_into(q, self._q_index, self._continuous, self._home_positions, self._positions)
        p, rotation, jacobian = self.robot.kinematics(q)
        px, py, pz = (float(v) for v in p)
        self.cylinder.locate_into(px, py, pz, math.nan, self._query_buffer)
        tick = self._tick
        positions = self._positions if self._has_continuous else q
        tick.q, tick.configuration = positions, q
        tick.position = p
        tick.rotation = rotation
        tick.jacobian = jacobian
        for block in self.blocks:
            block.update(tick)
        qp = self.qp
        assemble_objective(jacobian, positions, self._objective, False, qp.H, qp.g)
        read_answer(qp.x, jacobian, qp.row_excess, np.empty(self.nv), np.empty(3))
        qp.warm_up()
        self.cylinder_block.forget()
        self._reset_extra_blocks()
        self._query_buffer.fill(0.0)

    def _reset_extra_blocks(self) -> None:
        """Call ``reset()`` on the extra blocks that have one (they forget the state of past ticks)."""
        for block in self.extra_blocks:
            reset = getattr(block, "reset", None)
            if callable(reset):
                reset()

    # ------------------------------------------------------------------ public API
    def set_cylinder(self, cylinder: CylinderLike, section_velocity: np.ndarray | None = None) -> None:
        """Swap in a (deformed) cylinder; optionally the section velocity (3,) m/s to feed forward.

        The phase hint is kept (a deformed cylinder keeps its phase parametrisation).
        """
        cylinder = _check_cylinder(cylinder)
        if section_velocity is not None:
            velocity = _reading(section_velocity)
            limit = self.config.objective.slack_max - self.config.rows.recovery_speed
            if velocity is None or velocity.shape != (3,) or not np.all(np.isfinite(velocity)):
                raise InvalidParameterError(
                    f"section_velocity must be a finite real (3,) array in m/s, got {section_velocity!r}"
                )
            if float(np.linalg.norm(velocity)) > limit:
                raise InvalidParameterError(
                    f"section_velocity must be at most slack_max - recovery_speed = {limit:g} m/s (so that "
                    f"v = 0 stays feasible), got {np.linalg.norm(velocity):g} m/s"
                )
            section_velocity = velocity
        self.cylinder = cylinder
        self.section_velocity = section_velocity
        self._tick.cylinder = cylinder
        self._tick.section_velocity = section_velocity if section_velocity is not None else np.zeros(3)
        self.cylinder_block.forget()

    def set_mapping(self, mapping: InputMapping) -> None:
        """Swap the input mapping (e.g. on an SCT state change)."""
        self.mapping = mapping

    def reset(self) -> None:
        """Forget the phase hint, held orientation, last command and the extra blocks' past ticks."""
        self.phase_hint = None
        self._query_fresh = False
        self._query_object = None
        self.cylinder_block.forget()
        self._reset_extra_blocks()
        self.mapping.reset()
        self.qp.reset()

    def tick_problem(self) -> TickProblem:
        """A copy of the last tick's QP and geometry as an ``oracles.TickProblem`` (for cross-checks).

        Call it right after :meth:`step` (the kinematics buffers are read). Not for the hot path.
        """
        query = self.last_query
        if query is None or self._last_kinematics is None:
            raise InvalidParameterError("tick_problem needs a previous successful step")
        p, jacobian = self._last_kinematics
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
            query=query,
            chi=float(self.cylinder.chi),
            horizon=1.0 / self.config.rows.gain,
            caps=self.caps.active_planes(),
        )

    def step(self, q: Any, command: Any, command_time: float, now: float) -> StepResult:
        """One control tick; never raises.

        q: (nq,) pinocchio configuration (rad; (cos, sin) for a continuous joint); command: (3,) in
        [-1, 1] (anything else -> INVALID_INPUT); command_time, now: s (same clock).
        Returns joint velocity (nv,) rad/s, a ControlStatus and diagnostics.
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
        nq = self.nq
        if type(q) is not np.ndarray or q.dtype != np.float64 or not _compiled_layout(q.flags):
            reading = _reading(q)
            if reading is None:
                return self._stop(ControlStatus.INVALID_STATE, f"q must hold real numbers, got {q!r}")
            q = reading
        if q.shape != self._q_shape:
            return self._stop(ControlStatus.INVALID_STATE, f"q must be a finite ({nq},) array, got {q!r}")
        if not _reading_accepted(q, self._q_accept_low, self._q_accept_high, self._cos_index):
            if not np.all(np.isfinite(q)):
                return self._stop(ControlStatus.INVALID_STATE, f"q must be a finite ({nq},) array, got {q!r}")
            if self._has_continuous and not np.allclose(
                np.hypot(q[self._cos_index], q[self._cos_index + 1]), 1.0, rtol=0.0, atol=_CIRCLE_TOLERANCE
            ):
                return self._stop(
                    ControlStatus.INVALID_STATE,
                    f"q: a continuous joint's (cos, sin) is off the unit circle by more than "
                    f"{_CIRCLE_TOLERANCE}: {q!r}",
                )
            return self._stop(
                ControlStatus.INVALID_STATE,
                f"q is beyond the joint limits by more than "
                f"{self.config.joint_limits.reading_tolerance} rad: {q!r}",
            )
        p, rotation, jacobian = self.robot.kinematics(q)
        px, py, pz = p.tolist()
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            return self._stop(ControlStatus.INVALID_STATE, f"kinematics returned a non-finite position {p!r}")
        query = self._query_buffer
        hint = self.phase_hint
        self.cylinder.locate_into(px, py, pz, math.nan if hint is None else hint, query)
        level = float(query[LEVEL])
        phase = float(query[PHASE])
        self._query_fresh = False
        self._query_object = None
        if not (math.isfinite(level) and math.isfinite(phase)):
            return self._stop(ControlStatus.INVALID_STATE, "cylinder query returned non-finite values")
        self.phase_hint = phase
        self._query_fresh = True  # last_query is built from the buffer on access
        self._last_kinematics = (p, jacobian)

        # desired twist
        if type(command_time) is not float or type(now) is not float:
            command_time = _timestamp(command_time)  # anything but a real number counts as stale
            now = _timestamp(now)
        mapping = self.mapping
        input_status = mapping.desired_twist(
            command,
            command_time,
            now,
            rotation,
            self._tangent_view,
            self._basis_view,
            self._linear_des,
            self._angular_des,
            phase,
        )

        # constraint blocks (rows and bounds into the QP), objective
        tick = self._tick
        if self._has_continuous:
            positions = self._positions
            _joint_positions_into(q, self._q_index, self._continuous, self._home_positions, positions)
        else:
            positions = q
        tick.q, tick.configuration = positions, q
        tick.position = p
        tick.rotation = rotation
        tick.jacobian = jacobian
        for block in self.blocks:
            block.update(tick)
        qp = self.qp
        manipulability, rho = assemble_objective(
            jacobian, positions, self._objective, mapping.tracks_orientation, qp.H, qp.g
        )
        margin = 1.0 - level

        outcome = qp.solve()
        if outcome is not QPOutcome.SOLVED:
            diag = self._diagnostics(margin, phase, level, p, manipulability, rho)
            if outcome is QPOutcome.NON_FINITE_INPUT:
                if not (math.isfinite(float(jacobian.sum())) and math.isfinite(float(p.sum()))):
                    return self._stop(
                        ControlStatus.INVALID_STATE, "kinematics returned non-finite values", diag
                    )
            return self._stop(ControlStatus.QP_FAILED, f"QP {outcome.value} ({qp.solver_status})", diag)
        velocity = np.empty(self.nv)
        predicted = np.empty(3)
        slack, active = read_answer(qp.x, jacobian, qp.row_excess, velocity, predicted)
        if input_status is InputStatus.OK:
            if slack > 1e-7:
                status = ControlStatus.SLACK_ACTIVE
            elif self.cylinder_block.recovering:
                status = ControlStatus.RECOVERING
            else:
                status = ControlStatus.OK
        elif input_status is InputStatus.INVALID:
            status = ControlStatus.INVALID_INPUT
        elif input_status is InputStatus.CLOCK_FAULT:
            status = ControlStatus.CLOCK_FAULT
        else:
            status = ControlStatus.STALE_INPUT
        twist = self._twist.copy()
        diag = tick_diagnostics(
            phase=phase,
            margin=margin,
            level=level,
            slack=slack,
            active_rows=active,
            iterations=qp.iterations,
            solve_time_s=qp.solve_time_s,
            desired_linear_velocity=twist[:3],
            desired_angular_velocity=twist[3:],
            predicted_linear_velocity=predicted,
            ee_position=p,  # kinematics returns fresh arrays (KinematicModel.kinematics), safe to hand out
            manipulability=manipulability,
            damping=rho,
            qp_status=qp.solver_status,
        )
        return StepResult(velocity, status, diag)

    def _diagnostics(
        self, margin: float, phase: float, level: float, p: np.ndarray, manipulability: float, rho: float
    ) -> StepDiagnostics:
        """Diagnostics of a tick whose QP answer is not used (no slack, velocity or active rows)."""
        qp = self.qp
        return StepDiagnostics(
            phase=phase,
            margin=margin,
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
