"""The pick tasks T1-T3: placement per trial, what a person sees of the objects, and the success test.

T1: pick and lift the bottle at its nominal pose. T2: the bottle placed 0-10 cm from the nominal pose (random
per trial); the template is anchored at its pose perceived with an error of 0, 1, 2 or 5 cm. T3: T1 with an
obstacle where the arm following the learned pick collides and a free way exists (one of the arm's validated
placements, :mod:`sctqp.tasks.pick.obstacles`): a column on the approach path, a column beside it at forearm
height or a shelf above the elbow; any contact of the arm, the hand or the bottle with it is a failure.
Success: the bottle lifted >= 10 cm and tilted < 20 degrees, nothing touched that must not be, within the
trial's time.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.robot.collision_geometry import BoxObstacle
from sctqp.skills import Skill
from sctqp.tasks.pick.objects import (
    BOTTLE_HEIGHT,
    BOTTLE_NOMINAL_BASE,
    BOX_HALF_SIZE,
    GRASP_MIN_OPENING,
    bottle_base,
    bottle_sizes,
    bottle_tilt,
    nominal_object_frames,
    place_bottle,
    place_obstacle,
)
from sctqp.tasks.pick.obstacles import t3_placement
from sctqp.tasks.pick.skills import anchored_pick_skills, fresh_skills
from sctqp.tasks.pick.template import build_pick_states
from sctqp.tasks.task import MujocoScene, Task, TaskSetup, TemplateOptions
from sctqp.templates import SharedControlTemplate

__all__ = [
    "FALLEN_TILT_DEG",
    "PERCEPTION_ERRORS",
    "PICK_TASKS",
    "SUCCESS_LIFT",
    "SUCCESS_TILT_DEG",
    "TASKS",
    "PickMonitor",
    "sample_task",
]

#: Success: the bottle's base raised at least this much (m), tilted less than this (degrees).
SUCCESS_LIFT = 0.10
SUCCESS_TILT_DEG = 20.0
#: The bottle has fallen (the trial ends) when it tilts more than this (degrees).
FALLEN_TILT_DEG = 60.0
#: The perception errors of T2 (m): the distance between the bottle's true and perceived positions.
PERCEPTION_ERRORS = (0.0, 0.01, 0.02, 0.05)
PICK_TASKS = ("T1", "T2", "T3")
#: The pick's trial length (s).
PICK_TIME_LIMIT = 60.0


def sample_task(
    task: str,
    rng: np.random.Generator,
    *,
    perception_error: float = 0.0,
    displacement: float | None = None,
    box_path: np.ndarray | None = None,
    arm: str = "panda",
    obstacles: tuple[BoxObstacle, ...] | None = None,
) -> TaskSetup:
    """Draw a trial's placement of ``task``.

    T2: the bottle displaced in a uniformly random direction on the table by ``displacement`` m (default
    uniform in [0, 0.1]) and perceived ``perception_error`` m away from it in a random direction. T3: one of
    ``arm``'s validated obstacle placements (:func:`~sctqp.tasks.pick.obstacles.t3_placement`), or, with
    ``box_path`` (n, 3) m, the column of the first T3 at the middle of that path, its top 2 cm above it; or
    ``obstacles``, one given box (kind "given").

    Raises:
        InvalidParameterError: an unknown task or arm, a negative error or displacement.
    """
    if task not in PICK_TASKS:
        raise InvalidParameterError(f"task must be one of {PICK_TASKS}, got {task!r}")
    error = float(perception_error)
    if not (math.isfinite(error) and 0.0 <= error <= 0.2):
        raise InvalidParameterError(f"perception_error must be in [0, 0.2] m, got {perception_error!r}")
    nominal = np.asarray(BOTTLE_NOMINAL_BASE, dtype=np.float64)
    base = nominal.copy()
    if task == "T2":
        distance = rng.uniform(0.0, 0.1) if displacement is None else float(displacement)
        if not (math.isfinite(distance) and 0.0 <= distance <= 0.2):
            raise InvalidParameterError(f"displacement must be in [0, 0.2] m, got {displacement!r}")
        angle = rng.uniform(0.0, 2 * math.pi)
        base = nominal + distance * np.array([math.cos(angle), math.sin(angle), 0.0])
    perceived = base.copy()
    if error > 0.0:
        angle = rng.uniform(0.0, 2 * math.pi)
        perceived = base + error * np.array([math.cos(angle), math.sin(angle), 0.0])
    objects = {"bottle": base.copy()}
    if task != "T3":
        return TaskSetup(task, base, perceived, error, None, objects)
    if obstacles is not None:
        (obstacle,) = obstacles
        kind = "given"
    elif box_path is not None:
        path = np.asarray(box_path, dtype=np.float64)
        middle = path[path.shape[0] // 2]
        top = float(middle[2]) + 0.02
        obstacle = BoxObstacle("box", np.array([middle[0], middle[1], 0.5 * top]),
                               np.array([BOX_HALF_SIZE[0], BOX_HALF_SIZE[1], 0.5 * top]))  # fmt: skip
        kind = "on_path"
    else:
        placement = t3_placement(rng, arm)
        obstacle, kind = placement.box, placement.kind
    bottom = obstacle.center - np.array([0.0, 0.0, obstacle.half_extents[2]])
    objects[obstacle.name] = bottom
    return TaskSetup(task, base, perceived, error, None, objects, (obstacle,), kind)


def sampler(name: str) -> Callable[..., TaskSetup]:
    """The placement sampler of the pick task ``name`` (a :attr:`Task.sample`)."""

    def sample(
        rng: np.random.Generator,
        *,
        perception_error: float = 0.0,
        displacement: float | None = None,
        skill_seed: int = 0,
        arm: str = "panda",
        obstacles: tuple[BoxObstacle, ...] | None = None,
    ) -> TaskSetup:
        return sample_task(
            name,
            rng,
            perception_error=perception_error,
            displacement=displacement,
            arm=arm,
            obstacles=obstacles,
        )

    return sample


def place_objects(scene: MujocoScene, setup: TaskSetup) -> None:
    """Stand the bottle where ``setup`` says, and T3's obstacle."""
    place_bottle(scene, setup.bottle_base)
    for obstacle in setup.obstacles:
        place_obstacle(scene, obstacle)


def anchored_skills(setup: TaskSetup, skill_seed: int, with_orientation: bool) -> dict[str, Skill]:
    """Fresh pick skills anchored at the perceived bottle."""
    base = tuple(float(v) for v in setup.perceived_base)
    return fresh_skills(anchored_pick_skills(skill_seed, base, with_orientation))


def pick_template(skills: dict[str, Skill], options: TemplateOptions) -> SharedControlTemplate:
    """The pick template (:func:`~sctqp.tasks.pick.template.build_pick_states`) for a condition's options."""
    return build_pick_states(
        skills,
        user_gripper=options.user_gripper,
        orientation="track" if options.orientation == "track" else "hold",
        alignment=options.alignment,
    )


class PickMonitor:
    """The pick's per-tick view of the scene (a :class:`~sctqp.tasks.task.TaskMonitor`): the bottle's
    base, lift and tilt read from MuJoCo's arrays in place, the success test and the fall test."""

    def __init__(self, scene: MujocoScene, setup: TaskSetup) -> None:
        model, data = scene.model, scene.data
        self.scene = scene
        self.sizes = {"bottle": bottle_sizes()}
        self.grasp_opening = GRASP_MIN_OPENING
        self.target_geom = int(model.geom("bottle").id)
        self.obstacle_geoms: tuple[int, ...] = ()
        self._obstacles: dict[str, np.ndarray] = {}
        for obstacle in setup.obstacles:  # T3's one box (the scene's geom "box", sized and placed)
            self.sizes[obstacle.name] = 2.0 * obstacle.half_extents
            self.obstacle_geoms = (int(model.geom("box").id),)
            self._obstacles[obstacle.name] = setup.objects[obstacle.name]
        body = model.body("bottle").id
        self._position, self._rotation = data.xpos[body], data.xmat[body]  # views, (3,), (9,)
        self._half_height = 0.5 * BOTTLE_HEIGHT
        self.start_base_z = float(bottle_base(scene)[2])
        self.lift = 0.0
        self.tilt_deg = 0.0
        self.succeeded = False
        self.failed = False

    def objects(self) -> dict[str, np.ndarray]:
        """What a person sees now: the bottle's base centre (3,) m (and the obstacle's bottom centre)."""
        objects = {"bottle": self._position - self._half_height * self._rotation[2::3]}  # = bottle_base
        objects.update(self._obstacles)
        return objects

    def update(self) -> None:
        """Read the bottle once: lift (m), tilt (degrees), success and fall."""
        rotation = self._rotation
        self.lift = float(self._position[2] - self._half_height * rotation[8]) - self.start_base_z
        self.tilt_deg = math.degrees(math.acos(min(1.0, max(-1.0, float(rotation[8])))))
        self.failed = self.tilt_deg > FALLEN_TILT_DEG
        self.succeeded = self.lift >= SUCCESS_LIFT and self.tilt_deg < SUCCESS_TILT_DEG

    def final(self) -> tuple[float, float]:
        """The bottle's lift (m) and tilt (degrees) at the end, read afresh."""
        return float(bottle_base(self.scene)[2]) - self.start_base_z, bottle_tilt(self.scene)


_DESCRIPTIONS = {
    "T1": "pick and lift the bottle at its nominal pose",
    "T2": "the bottle moved up to 10 cm, perceived with an error",
    "T3": "T1 with an obstacle where the learned pick collides",
}

TASKS = tuple(
    Task(
        name=name,
        description=_DESCRIPTIONS[name],
        scene="scene_box" if name == "T3" else "scene",
        time_limit=PICK_TIME_LIMIT,
        sample=sampler(name),
        place=place_objects,
        skills=anchored_skills,
        template=pick_template,
        monitor=PickMonitor,
        frames=nominal_object_frames,
    )
    for name in PICK_TASKS
)
"""The pick tasks, declared (found by :mod:`sctqp.tasks.registry`)."""
