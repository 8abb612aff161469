"""The study's conditions, one small class each behind one signature: :meth:`Condition.build` makes the
controller (and the template) for a :class:`~sctqp.trials.world.TrialWorld`, :meth:`Condition.command` says
what the controller is sent at a tick.

- ``C0`` (:class:`Teleoperation`): plain teleoperation: the same controller, mapping and joint limits inside a
  tube so wide that it never constrains (:func:`workspace_cylinder`); the user operates the gripper.
- ``C1`` (:class:`Template` with the user's gripper): the template's tubes; closing the gripper in descend
  starts the lift, opening it in lift or hold goes back to descend; approach -> descend is automatic.
- ``C2`` (:class:`Template`): the full template (automatic gripper and transitions; "gripper" in descend
  grasps at once).
- In every template condition (C1, C2, C3, auto) the controller keeps the arm's links, the hand and a held
  object away from the scene's obstacles (:class:`~sctqp.control.ArmCollisionAvoidance`); C0 does not.
- ``C3`` (:class:`CorrectingTemplate`): C2 plus the correction mode ("correct" toggles it; the user's
  command deforms the active skill where the arm is: :class:`~sctqp.trials.corrections.DrivingCorrection`).
- ``C3b`` (:class:`SecondCorrectingTrial`): C3 once more in the same room, on the skills as a first C3 trial
  there left them (the study runs the first trial, keeps its corrections and measures the second).
- ``auto`` (:class:`Autonomous`): the C2 template driven by the skills' means (the user is ignored).
"""

from __future__ import annotations

import numpy as np

from sctqp.control.constraints import ArmCollisionAvoidance, ConstraintBlock, OrientationCone
from sctqp.control.controller import SharedController
from sctqp.control.input_mapping import LinearVelocityMapping
from sctqp.cylinder import GeneralizedCylinder
from sctqp.errors import InvalidParameterError
from sctqp.tasks import TemplateOptions
from sctqp.templates import SharedControlTemplate
from sctqp.trials.reference import reference_command
from sctqp.trials.settings import CONDITIONS, study_config
from sctqp.trials.world import TrialWorld

__all__ = [
    "Autonomous",
    "Condition",
    "CorrectingTemplate",
    "Teleoperation",
    "Template",
    "make_condition",
    "workspace_cylinder",
]


def workspace_cylinder() -> GeneralizedCylinder:
    """A vertical tube of radius about 3 m through the workspace: the controller without a tube's effect."""
    phases = np.linspace(0.0, 1.0, 11)
    centres = np.column_stack([np.full(11, 0.4), np.zeros(11), np.linspace(-2.0, 3.0, 11)])
    covariances = np.repeat((1.25**2 * np.eye(3))[None], 11, axis=0)
    return GeneralizedCylinder.from_trajectory(phases, centres, covariances)


class Condition:
    """A condition: how the controller is built and what it is sent.

    Attributes:
        name: "C0" ... "auto"; user_gripper: the user's gripper button drives the gripper in every state;
        template_based: the condition runs the task's template; corrects: "correct" toggles the correction
        mode.
    """

    name = ""
    user_gripper = False
    template_based = True
    corrects = False

    def build(self, world: TrialWorld) -> tuple[SharedController, SharedControlTemplate | None]:
        """The controller for ``world`` and the template attached to it (None: no template)."""
        config = study_config(world.settings.dt)
        tracking = world.settings.orientation == "track"
        blocks: list[ConstraintBlock] = [OrientationCone(None)] if tracking else []
        if world.setup.obstacles:  # the template keeps every link, the hand and the bottle off them
            blocks.append(ArmCollisionAvoidance(world.robot, world.setup.obstacles))
        start = world.skills[world.task.start_skill].cylinder
        controller = SharedController(
            world.robot, start, LinearVelocityMapping("world"), config, extra_blocks=blocks
        )
        options = TemplateOptions(
            user_gripper=self.user_gripper,
            orientation="track" if tracking else "hold",
            alignment=world.spec.alignment(),
        )
        make = world.settings.template or world.task.template  # the settings' template replaces the task's
        template = make(world.skills, options)
        template.attach(controller)
        return controller, template

    def command(
        self,
        controller: SharedController,
        position: np.ndarray,
        command: object,
        command_time: float,
        t: float,
    ) -> tuple[object, float]:
        """What the controller is sent at ``t`` s: by default the user's latest ``command`` and its time."""
        return command, command_time


class Teleoperation(Condition):
    """C0: plain teleoperation inside a tube that never constrains; the user operates the gripper."""

    name = "C0"
    user_gripper = True
    template_based = False

    def build(self, world: TrialWorld) -> tuple[SharedController, SharedControlTemplate | None]:
        config = study_config(world.settings.dt)
        return SharedController(
            world.robot, workspace_cylinder(), LinearVelocityMapping("world"), config
        ), None


class Template(Condition):
    """C2, the full template (or C1 with ``user_gripper``: the user closes and opens the gripper)."""

    def __init__(self, *, user_gripper: bool = False) -> None:
        self.user_gripper = user_gripper
        self.name = "C1" if user_gripper else "C2"


class CorrectingTemplate(Template):
    """C3: the full template plus the correction mode."""

    name = "C3"
    corrects = True

    def __init__(self) -> None:
        super().__init__()
        self.name = type(self).name


class SecondCorrectingTrial(CorrectingTemplate):
    """C3b: C3 again in the same room, on the skills a first C3 trial there corrected (given as the trial's
    ``settings.skills``, :mod:`sctqp.trials.kept_corrections`): what a kept correction is worth."""

    name = "C3b"


class Autonomous(Template):
    """auto: the full template driven by the active tube's mean a little ahead of the arm."""

    def __init__(self) -> None:
        super().__init__()
        self.name = "auto"

    def command(
        self,
        controller: SharedController,
        position: np.ndarray,
        command: object,
        command_time: float,
        t: float,
    ) -> tuple[object, float]:
        return reference_command(controller, position), t


def make_condition(name: str) -> Condition:
    """The condition called ``name`` (one of :data:`~sctqp.trials.settings.CONDITIONS`).

    Raises:
        InvalidParameterError: an unknown condition.
    """
    makers = {
        "C0": Teleoperation,
        "C1": lambda: Template(user_gripper=True),
        "C2": Template,
        "C3": CorrectingTemplate,
        "C3b": SecondCorrectingTrial,
        "auto": Autonomous,
    }
    if name not in makers:
        raise InvalidParameterError(f"condition must be one of {CONDITIONS}, got {name!r}")
    return makers[name]()
