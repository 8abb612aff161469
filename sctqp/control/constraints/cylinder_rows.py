"""Generalized-cylinder rows on the end-effector velocity: the section rows and the cap rows (two blocks).

Every row is written in velocity units (m/s) on the end-effector linear velocity pdot = J_p v:

    G_k . pdot - slack <= r_k,   G_k unit (3,), slack >= 0 (m/s, shared by all cylinder rows)

Polytope mode (the n-gon inscribed in the section ellipse, conservative), with z = L (p - m), L = W B^T and
a_k = (cos 2 pi k / n, sin 2 pi k / n) the polygon normals (row k is a_k . z <= chi cos(pi / n)):

    G_k = a_k L / |a_k L|,
    r_k = max(gain * (chi cos(pi / n) - a_k . z) / |a_k L|, floor_k) + G_k . c_dot

Barrier mode (vector-field inequality, Marinho et al. 2019) on h = chi^2 - |z|^2 >= 0:

    grad_h . (pdot - c_dot) >= -gain * h   ->   G = -grad_h / |grad_h|,
    r = max(gain * h / |grad_h|, floor) + G . c_dot

``gain`` (1/s): the rate at which the end effector may close its distance to the wall (1/dt: the discrete
"p + J_p v dt stays inside"). ``c_dot`` (3,) m/s: the section's velocity (a moving cylinder), zero by default.
Floors. Inside the cylinder (level <= 1, within the span) floor_k = 0: a point in a margin band (the cap
margin, ``wall_margin``, or between the inscribed n-gon and the ellipse) is held there, never pushed, so a
zero command does not move the end effector. Outside (level > 1, or beyond a cap plane) one recovery
velocity w, |w| = ``recovery_speed``, points inward (the steepest level decrease in the section, plus the
inward normals of the caps the point is beyond) and floor_k = G_k . w for every row (section and caps):
pdot = w meets all the rows, so the return is never faster than ``recovery_speed`` whatever the number of
violated rows (a floor of -recovery_speed per row added up to 3-4x that speed at the n-gon's vertices). The
slack keeps the QP feasible when the joint limits prevent even that.

Cap rows (:class:`CapRows`, same form): the end plane t(1) . p <= t(1) . m(1) - cap_margin, active once the
phase is past ``end_cap_phase``, or the section is within ``cap_distance`` m of the end along the directrix,
or the point is after the end; the start plane likewise. The distance gate keeps a cap from switching on and
off where the directrix barely moves over its last phases (docs/decisions/0016-cap-gates-by-distance.md).

Moving sections. With ``tangent_step`` set, the section rows get their tangential slope dz/dt, so they bound
the level as a function of p (first order) instead of with the section held fixed
(docs/decisions/0017-tangential-slope-for-moving-sections.md). ``SlopeMethod.ANALYTIC``: implicit
differentiation of (p - m(s)) . t~(s) = 0 on the located segment [i, i + 1] (m, t~ and L linear in the
interpolation weight u; dm, dt~, dL differences of the two sections' table rows):

    du/dt = |t~| / (|t~| (dm . t) - (p - m) . dt~),   dz/dt = (dL (p - m) - L dm) du/dt

``SlopeMethod.DIFFERENCE``: one extra location at p + tangent_step t and a forward difference. The slope is
dropped where du/dt <= 0 or the phase would move more than ``max_phase_jump`` per ``tangent_step`` (a fold:
no linearisation is reliable there), and outside the span. ``wall_margin`` pulls the wall in to level
1 - wall_margin. Inactive rows are padded (G = 0, r = PAD_UPPER), so the row count is fixed.

The numba kernels are in :mod:`sctqp.control.constraints._row_kernels` (and the modules it names).
"""

from __future__ import annotations

import math

import numpy as np

from sctqp.control.constraints._row_kernels import (
    C_END_ON,
    C_END_PHASE,
    C_END_PLANE,
    C_GAIN,
    C_MARGIN,
    C_RECOVERY,
    C_START_ON,
    C_START_PHASE,
    C_START_PLANE,
    CAP_PARAMS_SIZE,
    MODE_BARRIER,
    MODE_POLYTOPE,
    P_CHI,
    P_COS_HALF,
    P_END_TOLERANCE,
    P_GAIN,
    P_MAX_JUMP,
    P_MODE,
    P_N_SIDES,
    P_NORMALS,
    P_RECOVERY,
    P_REUSE_SQ,
    P_SLOPE,
    P_TANGENT_STEP,
    P_UNIFORM_STEP,
    P_WALL_SCALE,
    P_WINDOW,
    S_CACHED,
    SLOPE_ANALYTIC,
    SLOPE_DIFFERENCE,
    STATE_SIZE,
    cap_block_into,
    cap_rows_finished_into,
    cylinder_block_into,
    section_block_into,
    section_rows_finished_into,
    tangent_slope_into,
)
from sctqp.control.constraints.block import PAD_UPPER, BlockViews, TickContext
from sctqp.control.protocols import CylinderLike
from sctqp.control.settings import CapSettings, CylinderRowSettings, RowMode, SlopeMethod
from sctqp.cylinder.section_query import (
    LOCATE_SIZE,
    PHASE,
    REGION,
    REGION_INSIDE_SPAN,
    SectionQuery,
    query_to_buffer,
)
from sctqp.errors import InvalidParameterError

__all__ = ["PAD_UPPER", "CapRows", "CylinderConstraint", "CylinderRows"]


class _SoftRowsBlock:
    """Shared part of the two cylinder blocks: own directions (n_rows, 3) and bounds until bound to a QP."""

    def __init__(self, n_rows: int) -> None:
        self.n_rows = n_rows
        self.directions = np.zeros((n_rows, 3))
        self.upper = np.full(n_rows, PAD_UPPER)
        self._matrix_rows = np.zeros((n_rows, 1))  # replaced by the QP's rows in bind
        self._no_velocity = np.zeros(3)
        self._cylinder: CylinderLike | None = None  # the cylinder whose settings are in the parameters
        self.recovering = False  # the last rows were written for a point outside (level > 1, beyond a cap)
        self._velocity_source: np.ndarray | None = None  # the section velocity copied into the workspace

    def bind(self, views: BlockViews) -> None:
        """Write into the QP's rows and bounds from now on; the rows are soft (shared slack)."""
        self.upper = views.upper
        self._matrix_rows = views.rows
        views.slack.fill(-1.0)
        self.upper.fill(PAD_UPPER)

    def forget(self) -> None:
        """Drop the per-cylinder settings (call when the cylinder is deformed in place; a new cylinder object
        is detected by identity anyway)."""
        self._cylinder = None


class CylinderRows(_SoftRowsBlock):
    """The section rows (polytope: n_sides rows; barrier: one row), a :class:`ConstraintBlock`.

    After :meth:`compute` (or a tick), ``directions`` (n_rows, 3) and ``upper`` (n_rows,) hold G and r above.
    """

    def __init__(self, settings: CylinderRowSettings | None = None) -> None:
        settings = settings if settings is not None else CylinderRowSettings()
        if not isinstance(settings, CylinderRowSettings):
            raise_type("settings", "CylinderRowSettings", settings)
        self.settings = settings
        super().__init__(settings.n_rows)
        n_sides = settings.n_sides
        angles = 2.0 * math.pi * np.arange(n_sides) / n_sides
        params = np.zeros(P_NORMALS + 2 * n_sides)
        params[P_NORMALS::2] = np.cos(angles)  # unit polygon normals a_k
        params[P_NORMALS + 1 :: 2] = np.sin(angles)
        params[P_MODE] = MODE_POLYTOPE if settings.mode is RowMode.POLYTOPE else MODE_BARRIER
        params[P_N_SIDES] = n_sides
        params[P_GAIN] = settings.gain
        params[P_RECOVERY] = settings.recovery_speed
        params[P_WALL_SCALE] = 1.0 - settings.wall_margin
        params[P_COS_HALF] = math.cos(math.pi / n_sides)
        params[P_TANGENT_STEP] = math.nan if settings.tangent_step is None else settings.tangent_step
        params[P_SLOPE] = SLOPE_ANALYTIC if settings.slope is SlopeMethod.ANALYTIC else SLOPE_DIFFERENCE
        params[P_MAX_JUMP] = settings.max_phase_jump
        params[P_REUSE_SQ] = settings.slope_reuse_distance**2
        # one vector for the tick's kernel: [params | slope state | section velocity (3,)]
        self._workspace = np.concatenate([params, np.zeros(STATE_SIZE), np.zeros(3)])
        self._params = self._workspace[: params.size]
        self._state = self._workspace[params.size : params.size + STATE_SIZE]
        self._velocity = self._workspace[params.size + STATE_SIZE :]
        self._query_buffer = np.zeros(LOCATE_SIZE)

    @property
    def mode(self) -> RowMode:
        return self.settings.mode

    def update(self, tick: TickContext) -> None:
        """Write the section rows of this tick into the QP (see :class:`ConstraintBlock`)."""
        cylinder = tick.cylinder
        if cylinder is not self._cylinder:
            self._use_cylinder(cylinder)
        if tick.section_velocity is not self._velocity_source:
            self._velocity_source = tick.section_velocity
            self._velocity[:] = tick.section_velocity
        self.recovering = section_block_into(
            cylinder.section_table, tick.query, tick.position, tick.jacobian, self._workspace,
            self.directions, self.upper, self._matrix_rows,
        )  # fmt: skip

    def compute(
        self,
        cylinder: CylinderLike,
        query: SectionQuery,
        position: np.ndarray,
        section_velocity: np.ndarray | None = None,
    ) -> None:
        """Fill ``directions`` and ``upper`` for the end effector at ``position`` (3,) m, located as ``query``
        on ``cylinder``; ``section_velocity`` (3,) m/s or None (a static cylinder). Not for the hot path."""
        if cylinder is not self._cylinder:
            self._use_cylinder(cylinder)
        query_to_buffer(query, self._query_buffer)
        px, py, pz = (float(v) for v in position)
        has_velocity = section_velocity is not None
        velocity = np.asarray(section_velocity, dtype=np.float64) if has_velocity else self._no_velocity
        self.recovering = section_rows_finished_into(
            cylinder.section_table, self._query_buffer, px, py, pz, velocity, has_velocity, self._params,
            self._state, self.directions, self.upper,
        )  # fmt: skip

    def tangent_slope(
        self, cylinder: CylinderLike, query: SectionQuery, position: np.ndarray
    ) -> tuple[float, float] | None:
        """dz/dt (2,) 1/m: the whitened section coordinates' change per metre of motion along the tangent at
        ``position`` (3,) m located as ``query``; None outside the span, at a fold or without tangent_step."""
        if cylinder is not self._cylinder:
            self._use_cylinder(cylinder)
        query_to_buffer(query, self._query_buffer)
        px, py, pz = (float(v) for v in position)
        ok, d0, d1 = tangent_slope_into(
            cylinder.section_table, self._query_buffer, px, py, pz, self._params, self._state
        )
        return (d0, d1) if ok else None

    def forget(self) -> None:
        self._state[S_CACHED] = 0.0
        super().forget()

    def _use_cylinder(self, cylinder: CylinderLike) -> None:
        """Load the cylinder's chi and search settings into the kernel parameters; drop the cached slope."""
        params = self._params
        params[P_CHI] = float(cylinder.chi)
        params[P_WINDOW] = float(cylinder.search_window)
        params[P_UNIFORM_STEP] = float(cylinder.uniform_step)
        params[P_END_TOLERANCE] = float(cylinder.end_tolerance)
        self._state[S_CACHED] = 0.0
        self._cylinder = cylinder


class CapRows(_SoftRowsBlock):
    """The cap rows (end, then start; one row per enabled cap), a :class:`ConstraintBlock`.

    ``gain`` and ``recovery_speed`` are the section rows' (the same approach law).
    """

    def __init__(self, settings: CylinderRowSettings | None = None) -> None:
        settings = settings if settings is not None else CylinderRowSettings()
        if not isinstance(settings, CylinderRowSettings):
            raise_type("settings", "CylinderRowSettings", settings)
        caps: CapSettings = settings.caps
        self.settings = caps
        super().__init__(caps.n_rows)
        params = np.zeros(CAP_PARAMS_SIZE)
        params[C_GAIN] = settings.gain
        params[C_RECOVERY] = settings.recovery_speed
        params[C_MARGIN] = caps.cap_margin
        params[C_END_ON] = float(caps.end_cap)
        params[C_START_ON] = float(caps.start_cap)
        params[C_END_PHASE] = caps.end_cap_phase
        params[C_START_PHASE] = caps.start_cap_phase
        self._workspace = np.concatenate([params, np.zeros(3)])  # [params | section velocity (3,)]
        self._params = self._workspace[:CAP_PARAMS_SIZE]
        self._velocity = self._workspace[CAP_PARAMS_SIZE:]
        self._query_buffer = np.zeros(LOCATE_SIZE)
        # phase gates as floats for the tick's idle test (+-inf for a disabled cap), set per cylinder
        self._end_gate = math.inf
        self._start_gate = -math.inf
        self._idle = False  # every cap row is padded in the QP (rows zero, bounds PAD_UPPER)

    def update(self, tick: TickContext) -> None:
        """Write the cap rows of this tick into the QP (see :class:`ConstraintBlock`).

        Mid-span (no cap active) with every row already padded there is nothing to write: the kernel is
        skipped (one dispatch less on most ticks).
        """
        cylinder = tick.cylinder
        if cylinder is not self._cylinder:
            self._use_cylinder(cylinder)
        query = tick.query
        if (
            self._idle
            and query[REGION] == REGION_INSIDE_SPAN
            and self._start_gate < query[PHASE] < self._end_gate
        ):
            self.recovering = False
            return
        if tick.section_velocity is not self._velocity_source:
            self._velocity_source = tick.section_velocity
            self._velocity[:] = tick.section_velocity
        active_rows, self.recovering = cap_block_into(
            query, tick.position, tick.jacobian, self._workspace, self.directions, self.upper,
            self._matrix_rows,
        )  # fmt: skip
        self._idle = active_rows == 0

    def bind(self, views: BlockViews) -> None:
        super().bind(views)
        self._idle = False

    def forget(self) -> None:
        self._idle = False
        super().forget()

    def compute(
        self,
        cylinder: CylinderLike,
        query: SectionQuery,
        position: np.ndarray,
        section_velocity: np.ndarray | None = None,
    ) -> None:
        """Fill ``directions`` and ``upper`` for ``position`` (3,) m located as ``query`` (not hot path)."""
        if cylinder is not self._cylinder:
            self._use_cylinder(cylinder)
        query_to_buffer(query, self._query_buffer)
        px, py, pz = (float(v) for v in position)
        has_velocity = section_velocity is not None
        velocity = np.asarray(section_velocity, dtype=np.float64) if has_velocity else self._no_velocity
        _, self.recovering = cap_rows_finished_into(
            self._query_buffer, px, py, pz, velocity, has_velocity, self._params, self.directions, self.upper
        )

    def active_planes(self) -> tuple[tuple[np.ndarray, float], ...]:
        """The caps active in the last tick as half-spaces (a (3,) unit, b): a . p <= b, margin included."""
        planes = []
        k = 0
        for on, plane in ((C_END_ON, C_END_PLANE), (C_START_ON, C_START_PLANE)):
            if self._params[on] == 0.0:
                continue
            if self.upper[k] < PAD_UPPER:
                a = self._params[plane : plane + 3].copy()
                planes.append((a, float(self._params[plane + 3]) - self.settings.cap_margin))
            k += 1
        return tuple(planes)

    def _use_cylinder(self, cylinder: CylinderLike) -> None:
        """Load the cylinder's end planes and the gates widened to the phases within cap_distance of the
        ends (arc length along the directrix)."""
        params = self._params
        caps = self.settings
        for plane, (a, b) in (
            (C_END_PLANE, cylinder.end_cap_row()),
            (C_START_PLANE, cylinder.start_cap_row()),
        ):
            a = np.asarray(a, dtype=np.float64)
            norm = float(np.linalg.norm(a))
            if norm < 1e-12 or not math.isfinite(norm):
                params[plane : plane + 3] = 0.0
                params[plane + 3] = math.nan  # a degenerate plane: the row stays padded
            else:
                params[plane : plane + 3] = a / norm
                params[plane + 3] = float(b) / norm
        centers = cylinder.centers
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centers, axis=0), axis=1))])
        phases = cylinder.phases
        params[C_END_PHASE] = min(
            caps.end_cap_phase, float(np.interp(arc[-1] - caps.cap_distance, arc, phases))
        )
        params[C_START_PHASE] = max(caps.start_cap_phase, float(np.interp(caps.cap_distance, arc, phases)))
        self._end_gate = float(params[C_END_PHASE]) if caps.end_cap else math.inf
        self._start_gate = float(params[C_START_PHASE]) if caps.start_cap else -math.inf
        self._idle = False
        self._cylinder = cylinder


class CylinderConstraint:
    """The cylinder's section rows then its cap rows as one :class:`ConstraintBlock` (the controller's):
    the same rows as :class:`CylinderRows` and :class:`CapRows` bound one after the other, written by one
    kernel call per tick (one numba dispatch instead of two). ``rows`` and ``caps`` are the two parts
    (their ``directions`` and ``upper`` are views of this block's)."""

    def __init__(self, settings: CylinderRowSettings | None = None) -> None:
        self.rows = CylinderRows(settings)
        self.caps = CapRows(self.rows.settings)
        n_section = self.rows.n_rows
        self.n_rows = n_section + self.caps.n_rows
        self.directions = np.zeros((self.n_rows, 3))
        self.rows.directions = self.directions[:n_section]
        self.caps.directions = self.directions[n_section:]
        self.upper = np.full(self.n_rows, PAD_UPPER)
        self._matrix_rows = np.zeros((self.n_rows, 1))
        self.recovering = False  # the last tick's point was outside (level > 1 or beyond a cap)

    def bind(self, views: BlockViews) -> None:
        """Bind the two parts to consecutive rows of the QP; the rows are soft (shared slack)."""
        n = self.rows.n_rows
        for part, rows in ((self.rows, slice(0, n)), (self.caps, slice(n, self.n_rows))):
            part.bind(
                BlockViews(views.rows[rows], views.slack[rows], views.upper[rows], views.velocity_lower,
                           views.velocity_upper)
            )  # fmt: skip
        self.upper = views.upper
        self._matrix_rows = views.rows

    def update(self, tick: TickContext) -> None:
        """Write the section and cap rows of this tick into the QP (see :class:`ConstraintBlock`)."""
        cylinder = tick.cylinder
        rows, caps = self.rows, self.caps
        if cylinder is not rows._cylinder:
            rows._use_cylinder(cylinder)
            caps._use_cylinder(cylinder)
        if tick.section_velocity is not rows._velocity_source:
            for part in (rows, caps):
                part._velocity_source = tick.section_velocity
                part._velocity[:] = tick.section_velocity
        self.recovering = cylinder_block_into(
            cylinder.section_table, tick.query, tick.position, tick.jacobian, rows._workspace,
            caps._workspace, self.directions, self.upper, self._matrix_rows,
        )  # fmt: skip

    def forget(self) -> None:
        """Drop the per-cylinder settings and the cached slope of both parts."""
        self.rows.forget()
        self.caps.forget()


def raise_type(name: str, expected: str, value: object) -> None:
    """Raise InvalidParameterError for an argument of the wrong type."""
    raise InvalidParameterError(f"{name} must be a {expected}, got {value!r}")
