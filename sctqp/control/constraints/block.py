"""The one way to add constraints to the tick: a :class:`ConstraintBlock` writes its part of the QP in place.

The tick's QP (:class:`~sctqp.control.qp.TickQP`) is fixed-size and preallocated, on x = [v (nv,) rad/s, slack
(1,) m/s]: rows C x <= u and the box l_box <= x <= u_box. At construction the controller gives each block a
:class:`BlockViews` of its own rows (``n_rows`` of them, stacked in the order of the blocks) and of the
joint-velocity box; every tick it calls ``update(tick)`` with the tick's :class:`TickContext`, and the block
overwrites its rows and bounds in those views (rows it does not need this tick: zero row, upper
``PAD_UPPER``). A block never raises in ``update`` and never allocates there; non-finite values it writes are
caught by the QP's input check. Compared with mink's ``Limit.compute_qp_inequalities -> Constraint(G, h)``,
the block writes G and h into views instead of returning new arrays, so the warm-started solver keeps its
matrices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from sctqp.control.protocols import CylinderLike
from sctqp.errors import InvalidParameterError

__all__ = ["PAD_UPPER", "BlockViews", "ConstraintBlock", "TickContext", "check_number", "pad_rows"]

PAD_UPPER = 1.0e20  # upper bound of an inactive row (never binding)


class TickContext:
    """What a block may read in one tick; one preallocated object, its fields overwritten every tick.

    q (nv,) rad, the joint positions; configuration (nq,), pinocchio's configuration (the same array as q
    unless the robot has continuous joints, which take (cos, sin) there); position (3,) m; rotation (3, 3);
    jacobian (6, nv) [J_p; J_w] in the world frame; cylinder and query: the cylinder and its locate buffer
    (LOCATE_SIZE,) of the end effector (slots named in :mod:`sctqp.cylinder.section_query`);
    section_velocity: (3,) m/s, zeros for a static cylinder; dt: the control period, s. Read-only for blocks.
    """

    __slots__ = ("configuration", "cylinder", "dt", "jacobian", "position", "q", "query", "rotation",
                 "section_velocity")  # fmt: skip

    def __init__(self, nv: int, query: np.ndarray, dt: float) -> None:
        self.q = np.zeros(nv)
        self.configuration = self.q
        self.position = np.zeros(3)
        self.rotation = np.eye(3)
        self.jacobian = np.zeros((6, nv))
        self.cylinder: CylinderLike | None = None
        self.query = query
        self.section_velocity = np.zeros(3)
        self.dt = float(dt)


@dataclass(frozen=True)
class BlockViews:
    """Views into the QP's preallocated buffers given to one block.

    rows (n_rows, nv): its rows of C on v; slack (n_rows,): their slack column (-1: the row is softened by the
    shared slack, 0: hard); upper (n_rows,): their bounds u; velocity_lower / velocity_upper (nv,): the joint
    velocity box (only a box block writes these).
    """

    rows: np.ndarray
    slack: np.ndarray
    upper: np.ndarray
    velocity_lower: np.ndarray
    velocity_upper: np.ndarray


@runtime_checkable
class ConstraintBlock(Protocol):
    """A block of constraints of the tick QP (see the module docstring)."""

    @property
    def n_rows(self) -> int:
        """Rows this block adds to C x <= u (fixed at construction; 0 for a box-only block)."""
        ...

    def bind(self, views: BlockViews) -> None:
        """Take the views of the block's part of the QP (called once, before the first tick)."""
        ...

    def update(self, tick: TickContext) -> None:
        """Write the block's rows and bounds for this tick into its views; never raises."""
        ...


def check_number(value: object, name: str, unit: str, *, allow_zero: bool = False) -> float:
    """``value`` as a float; InvalidParameterError naming ``name``, its ``unit`` and the range unless it is a
    finite real > 0 (>= 0 with ``allow_zero``)."""
    allowed = ">= 0" if allow_zero else "> 0"
    message = f"{name} must be a finite number {allowed} ({unit}), got {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidParameterError(message)
    out = float(value)
    if not (math.isfinite(out) and (out >= 0.0 if allow_zero else out > 0.0)):
        raise InvalidParameterError(message)
    return out


def pad_rows(views: BlockViews) -> None:
    """Make every row of ``views`` inactive and hard (zero row, PAD_UPPER, no slack): a block's state before
    its first tick."""
    views.slack[:] = 0.0
    views.rows[:] = 0.0
    views.upper[:] = PAD_UPPER
