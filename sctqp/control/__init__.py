"""Shared control: input mappings, settings, constraint blocks, the persistent QP, SharedController."""

from sctqp.control.constraints import (
    PAD_UPPER,
    ArmCollisionAvoidance,
    BlockViews,
    BoxKeepOut,
    CapRows,
    CollisionSettings,
    ConstraintBlock,
    CylinderConstraint,
    CylinderRows,
    JointVelocityBox,
    OrientationCone,
    TickContext,
)
from sctqp.control.controller import SharedController
from sctqp.control.input_mapping import AngularVelocityMapping, InputMapping, LinearVelocityMapping
from sctqp.control.orientation import FixedOrientation, TabulatedOrientation
from sctqp.control.protocols import CylinderLike, KinematicModel, OrientationReference
from sctqp.control.qp import QPOutcome, QPSettings, TickQP
from sctqp.control.settings import (
    CapSettings,
    ControllerConfig,
    CylinderRowSettings,
    JointLimitSettings,
    ObjectiveSettings,
    RowMode,
    SlopeMethod,
)
from sctqp.control.status import ControlStatus, InputStatus, StepDiagnostics, StepResult

__all__ = [
    "PAD_UPPER",
    "AngularVelocityMapping",
    "ArmCollisionAvoidance",
    "BlockViews",
    "BoxKeepOut",
    "CapRows",
    "CapSettings",
    "CollisionSettings",
    "ConstraintBlock",
    "ControlStatus",
    "ControllerConfig",
    "CylinderConstraint",
    "CylinderLike",
    "CylinderRowSettings",
    "CylinderRows",
    "FixedOrientation",
    "InputMapping",
    "InputStatus",
    "JointLimitSettings",
    "JointVelocityBox",
    "KinematicModel",
    "LinearVelocityMapping",
    "ObjectiveSettings",
    "OrientationCone",
    "OrientationReference",
    "QPOutcome",
    "QPSettings",
    "RowMode",
    "SharedController",
    "SlopeMethod",
    "StepDiagnostics",
    "StepResult",
    "TabulatedOrientation",
    "TickContext",
    "TickQP",
]
