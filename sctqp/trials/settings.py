"""What a trial is asked to run (:class:`TrialSettings`, validated once) and the study's controller settings.

Conditions (:data:`CONDITIONS`, built by :mod:`sctqp.trials.conditions`): ``C0`` plain teleoperation, ``C1``
the template with the user's gripper, ``C2`` the full template, ``C3`` C2 plus the correction mode, ``auto``
the autonomous reference. Interfaces (:data:`INTERFACES`): a 3-axis joystick, a 2-axis one with a mode
switch between "xy" and "z", or the keyboard (each axis 0 or +-1).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sctqp.control.controller import ControllerConfig
from sctqp.control.settings import CapSettings, CylinderRowSettings
from sctqp.errors import InvalidParameterError
from sctqp.robot.collision_geometry import BoxObstacle
from sctqp.skills import Skill
from sctqp.tasks import TemplateOptions, get_task
from sctqp.templates import SharedControlTemplate

__all__ = ["CAP_MARGIN", "CONDITIONS", "INTERFACES", "PHYSICS_RATE", "TrialSettings", "study_config"]

CONDITIONS = ("C0", "C1", "C2", "C3", "C3b", "auto")
INTERFACES = ("3axis", "2axis", "keyboard")
#: Hz, the bundled scenes' physics rate (a control rate divides it).
PHYSICS_RATE = 1000.0
#: The study's end-cap margin (m): the hand may come this close to a skill's goal plane (the default 2 mm
#: would keep a cooperative user about 2 mm short of the goal).
CAP_MARGIN = 0.0005


def study_config(dt: float) -> ControllerConfig:
    """The trials' controller settings: the defaults with control period ``dt`` s and :data:`CAP_MARGIN`."""
    rows = CylinderRowSettings(caps=CapSettings(cap_margin=CAP_MARGIN))
    return dataclasses.replace(ControllerConfig(), dt=dt, rows=rows)


def _check_rate(control_rate: object) -> float:
    if isinstance(control_rate, bool) or not (
        isinstance(control_rate, (int, float))
        and math.isfinite(control_rate)
        and 0.0 < control_rate <= PHYSICS_RATE
        and abs(PHYSICS_RATE / control_rate - round(PHYSICS_RATE / control_rate)) < 1e-9
    ):
        raise InvalidParameterError(
            f"control_rate must divide the 1000 Hz physics rate (e.g. 100, 200, 500), got {control_rate!r}"
        )
    return float(control_rate)


@dataclass(frozen=True)
class TrialSettings:
    """One trial's settings (SI units), checked on construction.

    task: a declared task (:func:`sctqp.tasks.get_task`, e.g. "T1"); condition: one of :data:`CONDITIONS`;
    seed: the trial's placement (an integer >= 0); interface: one of :data:`INTERFACES`; severity: a label
    stored in the result; max_time: s (None: the task's time limit); perception_error: m; displacement: m
    (None: the task's own draw); control_rate: Hz, a divisor of :data:`PHYSICS_RATE`; skill_seed: seeds the
    skills' learning; stop_on_success: end at success (else run to max_time); arm: "panda", "jaco2" or "ur5";
    orientation: "hold" or "track" (not C0); skills: state skill name -> Skill replacing the task's anchored
    skills of that name (e.g. a world-frame approach skill from a file), or None; template: ``(skills,
    options) -> SharedControlTemplate`` replacing the task's own template maker (e.g. a template file's; the
    skills it is given are the world's), or None; obstacles: boxes (:class:`BoxObstacle`, world) replacing
    the task's placement of its obstacle (a task whose scene has one: T3), or None.

    Raises:
        InvalidParameterError: an unknown task, condition, interface or orientation, a bad seed, time or rate.
    """

    task: str
    condition: str
    seed: int = 0
    interface: str = "3axis"
    severity: str = "none"
    max_time: float | None = None
    perception_error: float = 0.0
    displacement: float | None = None
    control_rate: float = 100.0
    skill_seed: int = 0
    stop_on_success: bool = True
    arm: str = "panda"
    orientation: str = "hold"
    skills: dict[str, Skill] | None = None
    template: Callable[[dict[str, Skill], TemplateOptions], SharedControlTemplate] | None = None
    obstacles: tuple[BoxObstacle, ...] | None = None

    def __post_init__(self) -> None:
        get_task(self.task)
        if self.condition not in CONDITIONS:
            raise InvalidParameterError(f"condition must be one of {CONDITIONS}, got {self.condition!r}")
        if self.interface not in INTERFACES:
            raise InvalidParameterError(f"interface must be one of {INTERFACES}, got {self.interface!r}")
        time = self.max_time
        if time is not None and not (isinstance(time, (int, float)) and math.isfinite(time) and time > 0.0):
            raise InvalidParameterError(f"max_time must be a duration > 0 s, got {time!r}")
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InvalidParameterError(f"seed must be an integer >= 0, got {seed!r}")
        _check_rate(self.control_rate)
        if self.orientation not in ("hold", "track"):
            raise InvalidParameterError(f"orientation must be 'hold' or 'track', got {self.orientation!r}")
        if self.orientation == "track" and self.condition == "C0":
            raise InvalidParameterError(
                "orientation='track' needs a template condition (C1, C2, C3, auto), got C0"
            )
        for name, skill in (self.skills or {}).items():
            if not isinstance(skill, Skill):
                raise InvalidParameterError(f"skills[{name!r}] must be a Skill, got {type(skill).__name__}")
            if skill.frame != "world":  # the trial runs skills as they are: in the world
                raise InvalidParameterError(
                    f"skills[{name!r}] is in the {skill.frame!r} frame; anchor it first "
                    "(Task.anchored, sctqp.templates.anchor_skill)"
                )
        if self.obstacles is not None:
            if get_task(self.task).scene != "scene_box":
                raise InvalidParameterError(
                    f"obstacles need a task whose scene has an obstacle (T3), got {self.task}"
                )
            if len(self.obstacles) != 1 or not all(isinstance(o, BoxObstacle) for o in self.obstacles):
                raise InvalidParameterError(
                    f"obstacles must be one BoxObstacle (the scene's box), got {self.obstacles!r}"
                )
        if self.template is not None and not callable(self.template):
            raise InvalidParameterError(
                "template must be a function (skills, options) -> template, got "
                f"{type(self.template).__name__}"
            )

    @property
    def duration(self) -> float:
        """s, the trial's length: max_time, or the task's time limit."""
        return float(self.max_time) if self.max_time is not None else get_task(self.task).time_limit

    @property
    def dt(self) -> float:
        """s, the control period."""
        return 1.0 / self.control_rate
