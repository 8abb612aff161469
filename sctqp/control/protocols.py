"""What the controller needs from a robot model and from a cylinder (structural types)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from sctqp.cylinder.section_query import SectionQuery

__all__ = ["CylinderLike", "KinematicModel", "OrientationReference"]


@runtime_checkable
class KinematicModel(Protocol):
    """A robot arm as the controller sees it (:class:`sctqp.robot.RobotModel` is one).

    nv: joints; q_min, q_max (nv,) rad; v_max (nv,) rad/s; q_home (nq,) rad. Optional (for continuous joints,
    whose configuration takes (cos, sin)): nq, continuous (nv,) bool, q_index (nv,) int (see RobotModel).
    """

    nv: int
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    q_home: np.ndarray

    def kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """End-effector position p (3,) m, rotation R (3, 3) and world Jacobian [J_p; J_w] (6, nv), as new
        arrays, for the configuration q (nv,) rad."""
        ...


@runtime_checkable
class CylinderLike(Protocol):
    """A cylinder as the controller and its rows see it (:class:`sctqp.cylinder.GeneralizedCylinder` is one).

    section_table (M, SECTION_TABLE_COLUMNS): the compiled path's per-section table (columns named in
    :mod:`sctqp.cylinder.section_query`); phases (M,), centers (M, 3) m; chi; search_window (sections);
    uniform_step (phase step of a uniform grid, 0 if not); end_tolerance (m).
    """

    section_table: np.ndarray
    phases: np.ndarray
    centers: np.ndarray
    chi: float
    search_window: int

    @property
    def uniform_step(self) -> float: ...

    @property
    def end_tolerance(self) -> float: ...

    def locate_into(self, px: float, py: float, pz: float, phase_hint: float, out: np.ndarray) -> None:
        """Locate p = (px, py, pz) m (phase_hint NaN for none) into the locate buffer out (LOCATE_SIZE,)."""
        ...

    def end_cap_row(self, query: SectionQuery | None = None) -> tuple[np.ndarray, float]: ...

    def start_cap_row(self, query: SectionQuery | None = None) -> tuple[np.ndarray, float]: ...


@runtime_checkable
class OrientationReference(Protocol):
    """A learned orientation over the phase, as the tick sees it (orientation tracking, the orientation cone).

    tool_axis (3,): the unit tool axis in the end-effector frame whose direction the cone bounds.
    """

    tool_axis: np.ndarray

    def orientation_at(self, phase: float, rotation_out: np.ndarray) -> float:
        """Write the reference rotation (3, 3) (world <- end effector) at ``phase`` in [0, 1] (clamped) into
        ``rotation_out`` and return the cone half-angle (rad, > 0) of the tool axis there; no allocation."""
        ...
