"""Constraint blocks of the per-tick QP: joint limits (box), the cylinder's section rows and cap rows,
keep-out boxes, the orientation cone."""

from sctqp.control.constraints.arm_collision import ArmCollisionAvoidance, CollisionSettings
from sctqp.control.constraints.block import PAD_UPPER, BlockViews, ConstraintBlock, TickContext
from sctqp.control.constraints.cylinder_rows import CapRows, CylinderConstraint, CylinderRows
from sctqp.control.constraints.joint_limits import JointVelocityBox
from sctqp.control.constraints.keep_out import BoxKeepOut
from sctqp.control.constraints.orientation_cone import OrientationCone
from sctqp.control.settings import CapSettings, CylinderRowSettings, JointLimitSettings, RowMode, SlopeMethod

__all__ = [
    "PAD_UPPER",
    "ArmCollisionAvoidance",
    "BlockViews",
    "BoxKeepOut",
    "CapRows",
    "CapSettings",
    "CollisionSettings",
    "ConstraintBlock",
    "CylinderConstraint",
    "CylinderRowSettings",
    "CylinderRows",
    "JointLimitSettings",
    "JointVelocityBox",
    "OrientationCone",
    "RowMode",
    "SlopeMethod",
    "TickContext",
]
