"""What a task is: :class:`Task` (its scene, objects, placement sampler, success test, time limit and
template) and what it hands a trial (:class:`TaskSetup`, :class:`TaskMonitor`).

A task is data and a few functions; it knows nothing of conditions, users or the study. The trial pipeline
(:mod:`sctqp.trials`) asks a task for a placement (:attr:`Task.sample`), puts it in the MuJoCo scene
(:attr:`Task.place`), anchors the task's skills where the objects are perceived (:attr:`Task.skills`), builds
its template (:attr:`Task.template`) and, every tick, asks its monitor whether the task is done
(:attr:`Task.monitor`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from sctqp.demos.frames import WORLD_FRAME
from sctqp.errors import InvalidParameterError
from sctqp.robot.collision_geometry import BoxObstacle
from sctqp.skills import Skill
from sctqp.templates import SharedControlTemplate, anchor_skill

__all__ = ["MujocoScene", "Task", "TaskMonitor", "TaskOutcome", "TaskSetup", "TemplateOptions"]


class MujocoScene(Protocol):
    """What a task reads and writes of a simulated scene: MuJoCo's ``model`` and ``data`` (e.g. a
    :class:`~sctqp.sim.scene.MujocoArm`)."""

    model: Any
    data: Any


@dataclass(frozen=True)
class TaskSetup:
    """One trial's placement: where the objects really are and where the template believes they are.

    task: the task's name; bottle_base: (3,) m, the grasped object's true base centre; perceived_base: (3,) m,
    where the template is anchored; perception_error: m; box: None or ((2,) m footprint centre, top height m)
    (a column of :data:`~sctqp.tasks.pick.objects.BOX_HALF_SIZE`'s width standing on the table);
    objects: object name -> (3,) m, the positions a person sees (base centres on the table, an obstacle's
    bottom centre); obstacles: the scene's obstacle boxes (world), which the template's collision rows keep
    the arm away from; obstacle_kind: how they were placed (T3: one of
    :data:`~sctqp.tasks.pick.obstacles.OBSTACLE_KINDS`), or "".
    """

    task: str
    bottle_base: np.ndarray
    perceived_base: np.ndarray
    perception_error: float = 0.0
    box: tuple[np.ndarray, float] | None = None
    objects: dict[str, np.ndarray] = field(default_factory=dict)
    obstacles: tuple[BoxObstacle, ...] = ()
    obstacle_kind: str = ""


@dataclass(frozen=True)
class TaskOutcome:
    """The success test's verdict: success and its parts (lift m, tilt degrees, a forbidden contact)."""

    success: bool
    lift: float
    tilt_deg: float
    touched_box: bool


@dataclass(frozen=True)
class TemplateOptions:
    """How a condition wants the task's template: ``user_gripper`` (the user's button closes the gripper,
    condition C1), ``orientation`` ("hold" or "track"), ``alignment`` (3, 3) the arm's grasp frame to the
    demonstrations' hand frame, or None."""

    user_gripper: bool = False
    orientation: str = "hold"
    alignment: np.ndarray | None = None


class TaskMonitor(Protocol):
    """A task's per-tick view of the scene, made once per trial by :attr:`Task.monitor`.

    ``objects()``: object name -> (3,) m, what a person sees now; ``update()``: reads the scene once per tick
    and sets ``lift`` (m), ``tilt_deg``, ``succeeded`` (the success test holds now) and ``failed`` (the task
    can no longer succeed, e.g. the object fell); ``final()``: the lift (m) and tilt (degrees) at the end;
    ``sizes``: object name -> (3,) m extents a person sees;
    ``target_geom``: the MuJoCo geom id of the object to grasp; ``obstacle_geoms``: ids the arm must not
    touch; ``grasp_opening``: m, the closed fingers hold the object when they stay at least this far apart.
    """

    sizes: Mapping[str, np.ndarray]
    grasp_opening: float
    target_geom: int
    obstacle_geoms: tuple[int, ...]
    lift: float
    tilt_deg: float
    succeeded: bool
    failed: bool

    def objects(self) -> dict[str, np.ndarray]: ...

    def update(self) -> None: ...

    def final(self) -> tuple[float, float]: ...


@dataclass(frozen=True)
class Task:
    """A task: a name and what a trial needs of it.

    Attributes:
        name: unique, e.g. "T1"; description: one line for people.
        scene: the arm's scene variant the task runs in ("scene", or "scene_box" with an obstacle box).
        time_limit: s, the default trial length.
        sample: ``sample(rng, *, perception_error, displacement, skill_seed, arm, obstacles) -> TaskSetup``
            (``arm``: the bundled arm the trial runs, for placements that depend on its links; ``obstacles``:
            None, or boxes replacing the task's own obstacle placement).
        place: ``place(scene, setup)`` puts the objects of ``setup`` into a :class:`MujocoScene`, at rest.
        skills: ``skills(setup, skill_seed, with_orientation) -> {name: Skill}``, the task's skills
            anchored where the objects are perceived (fresh objects: a correction changes only this trial's).
        template: ``template(skills, options) -> SharedControlTemplate`` on those skills.
        monitor: ``monitor(scene, setup) -> TaskMonitor``, made after :attr:`place`.
        start_skill: the skill whose start the arm begins at; start_phase: its phase there.
        frames: ``frames() -> {name: (rotation (3, 3), origin (3,) m)}``, the object frames of the task's
            scene at its nominal placement, where a skill in that frame is anchored (:meth:`anchored`);
            skills in other frames than these and "world" do not fit the task.
    """

    name: str
    description: str
    scene: str
    time_limit: float
    sample: Callable[..., TaskSetup]
    place: Callable[[MujocoScene, TaskSetup], None]
    skills: Callable[[TaskSetup, int, bool], dict[str, Skill]]
    template: Callable[[dict[str, Skill], TemplateOptions], SharedControlTemplate]
    monitor: Callable[[MujocoScene, TaskSetup], TaskMonitor]
    start_skill: str = "approach"
    start_phase: float = 0.02
    frames: Callable[[], Mapping[str, tuple[np.ndarray, np.ndarray]]] = dict

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name):
            raise InvalidParameterError(f"Task.name must be a non-empty string, got {self.name!r}")
        if self.scene not in ("scene", "scene_box"):
            raise InvalidParameterError(
                f"task {self.name}: scene must be 'scene' or 'scene_box', got {self.scene!r}"
            )
        if not self.time_limit > 0.0:
            raise InvalidParameterError(
                f"task {self.name}: time_limit must be > 0 s, got {self.time_limit!r}"
            )
        for part in ("sample", "place", "skills", "template", "monitor", "frames"):
            if not callable(getattr(self, part)):
                raise InvalidParameterError(f"task {self.name}: {part} must be callable")

    def frame_names(self) -> tuple[str, ...]:
        """The frames a skill may be in to run in this task: "world" and the scene's object frames."""
        return (WORLD_FRAME, *self.frames())

    def anchored(self, skill: Skill, where: str) -> Skill:
        """``skill`` in the world: as it is when its :attr:`~sctqp.skills.Skill.frame` is "world", else
        anchored (:func:`~sctqp.templates.anchor_skill`) where its object stands at the nominal placement.

        Raises:
            InvalidParameterError: a frame the task's scene does not have; one line starting with ``where``
                (e.g. the skill file) naming the frame and the frames allowed.
        """
        if not isinstance(skill, Skill):
            raise InvalidParameterError(f"{where}: must be a Skill, got {type(skill).__name__}")
        if skill.frame == WORLD_FRAME:
            return skill
        frames = self.frames()
        if skill.frame not in frames:
            raise InvalidParameterError(
                f"{where}: skill {skill.name!r:.60} is in the frame {skill.frame!r}, which the scene of task "
                f"{self.name} does not have; allowed frames: {', '.join(self.frame_names())}"
            )
        rotation, origin = frames[skill.frame]
        return anchor_skill(skill, rotation, origin)
