"""Shared control: input mappings, constraint rows, the persistent proxsuite QP, SharedController."""

from sctqp.control.constraints import CylinderRows, JointVelocityBox, RowMode
from sctqp.control.controller import ControllerConfig, SharedController
from sctqp.control.input_mapping import AngularVelocityMapping, InputMapping, LinearVelocityMapping
from sctqp.control.qp import QPOutcome, QPSettings, TickQP
from sctqp.control.status import ControlStatus, InputStatus, StepDiagnostics, StepResult

__all__ = [
    "AngularVelocityMapping",
    "ControlStatus",
    "ControllerConfig",
    "CylinderRows",
    "InputMapping",
    "InputStatus",
    "JointVelocityBox",
    "LinearVelocityMapping",
    "QPOutcome",
    "QPSettings",
    "RowMode",
    "SharedController",
    "StepDiagnostics",
    "StepResult",
    "TickQP",
]
