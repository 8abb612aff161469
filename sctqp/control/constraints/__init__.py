"""Constraint rows of the per-tick QP: joint limits (box) and cylinder rows (inequalities)."""

from sctqp.control.constraints.cylinder_rows import CylinderRows, RowMode
from sctqp.control.constraints.joint_limits import JointVelocityBox

__all__ = ["CylinderRows", "JointVelocityBox", "RowMode"]
