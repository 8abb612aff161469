"""T3's obstacles: one box per trial, sampled where the arm following the learned pick collides with it and a
collision-free way exists.

Three kinds (:data:`OBSTACLE_KINDS`), each standing where the learned motion meets it:

- ``on_path``: a column on the approach path at hand height (its top 1-3 cm above the path at phase
  0.3-0.6): the hand's own path goes through it; the way is over it (a corrected path, condition C3);
- ``beside``: a column beside the path whose top is at forearm height: the hand's path is free, the
  forearm or wrist of the arm following it is not; the way is the elbow moved aside (the collision rows);
- ``shelf``: a plate in front of the arm's start posture, its underside 1-4 cm below the highest link (not
  the hand) that the learned motion brings under it: the way is that link kept lower.

The learned motion is the arm's reference posture sequence (:func:`reference_postures`): the controller
driving the anchored approach, descend and lift tubes along their means, tracked perfectly (kinematics, no
MuJoCo). A candidate (:func:`sample_obstacle`) is kept only when that motion goes at least :data:`MIN_DEPTH`
into it and the start posture clears it by :data:`MIN_CLEARANCE`; it becomes a T3 placement only when the
autonomous reference with the collision rows (and, for ``on_path``, the path corrected over it) succeeds in
closed loop (:func:`sctqp.trials.free_path.free_way_exists`). experiments/t3_placements.py writes each arm's
validated placements into ``data/t3_placements_<arm>.json``; a trial draws one of them
(:func:`t3_placement`). Decision: docs/decisions/0115-t3-obstacle-kinds.md.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from sctqp.control.constraints.arm_collision import ArmCollisionAvoidance
from sctqp.control.constraints.block import BlockViews, TickContext
from sctqp.errors import InvalidParameterError
from sctqp.learning.threads import with_one_blas_thread
from sctqp.robot.collision_geometry import BoxObstacle, link_capsules
from sctqp.tasks.pick.objects import BOTTLE_HEIGHT, BOTTLE_NOMINAL_BASE, BOTTLE_RADIUS
from sctqp.tasks.pick.skills import anchored_pick_skills

__all__ = [
    "MIN_CLEARANCE",
    "MIN_DEPTH",
    "OBSTACLE_KINDS",
    "ObstaclePlacement",
    "load_placements",
    "obstacle_clearance",
    "placement_to_json",
    "placements_path",
    "reference_postures",
    "sample_obstacle",
    "t3_placement",
]

OBSTACLE_KINDS = ("on_path", "beside", "shelf")
#: The learned motion must go at least this far (m) into a kept placement (capsule distance).
MIN_DEPTH = 0.005
#: The start, grasp and lift postures must clear a kept placement by this much (m, capsule distance).
MIN_CLEARANCE = 0.03
#: Per arm, the links whose path a ``beside`` column meets (forearm and wrist).
FOREARM_LINKS = {
    "panda": ("panda_link4", "panda_link5", "panda_link6"),
    "jaco2": ("j2s6s200_link_3", "j2s6s200_link_4"),
    "ur5": ("forearm_link", "wrist_1_link"),
}
COLUMN_HALF = 0.035  # m, a column's half width
BOTTLE_GAP = 0.025  # m, the least distance between an obstacle and the bottle
SHELF_HALF = (0.15, 0.25, 0.01)  # m
_ATTEMPTS = 200


@dataclass(frozen=True)
class ObstaclePlacement:
    """One trial's obstacle: its ``kind`` (:data:`OBSTACLE_KINDS`) and the ``box`` (a
    :class:`~sctqp.robot.collision_geometry.BoxObstacle` named "box" or "shelf"), the depth (m) to which the
    learned motion goes into it and the clearance (m) of the postures every way must pass."""

    kind: str
    box: BoxObstacle
    depth: float
    clearance: float


@functools.lru_cache(maxsize=8)
@with_one_blas_thread
def reference_postures(arm: str, skill_seed: int = 0) -> dict[str, np.ndarray]:
    """The arm's postures (k, nq) along the learned approach, descend and lift at the nominal bottle, every
    10 ms of a kinematic rollout: the controller of each tube commanded along the tube's mean
    (the autonomous reference's heading), its joint velocities integrated exactly. Keys: "approach",
    "descend", "lift" and "start" (1, nq). Cached per arm and skill seed (read-only arrays)."""
    from sctqp.control import ControllerConfig, LinearVelocityMapping, SharedController
    from sctqp.sim.arms import arm_spec

    spec = arm_spec(arm)
    robot = spec.robot()
    skills = anchored_pick_skills(skill_seed, tuple(float(v) for v in BOTTLE_NOMINAL_BASE))
    q = spec.start_configuration(robot, skills["approach"].kmp.predict_mean([0.02])[0])
    out: dict[str, np.ndarray] = {"start": q[None].copy()}
    dt = 1e-3
    for name in ("approach", "descend", "lift"):
        cylinder = skills[name].cylinder
        controller = SharedController(robot, cylinder, LinearVelocityMapping(), ControllerConfig(dt=dt))
        centres = cylinder.centers
        postures = []
        for tick in range(6000):
            position = robot.kinematics(q)[0]
            query = controller.last_query
            index = 0 if query is None else int(query.index)
            target = centres[min(index + 3, centres.shape[0] - 1)]
            command = (target - position) / 0.01
            norm = float(np.linalg.norm(command))
            command = command / norm if norm > 1.0 else command
            result = controller.step(q, command, tick * dt, tick * dt)
            q = robot.clip_to_limits(robot.integrate(q, result.velocity, dt))
            if tick % 10 == 0:
                postures.append(q.copy())
            if query is not None and query.phase > 0.98 and float(np.linalg.norm(target - position)) < 0.01:
                break
        out[name] = np.array(postures)
        out[name].setflags(write=False)
    return out


class _Probe:
    """Capsule distances of an arm to one obstacle at given postures (the collision block, off the QP)."""

    def __init__(self, arm: str, box: BoxObstacle) -> None:
        from sctqp.sim.arms import arm_spec

        robot = arm_spec(arm).robot()
        self.block = ArmCollisionAvoidance(robot, [box])
        self.block.measure_every_pair()
        nv = robot.nv
        self.block.bind(BlockViews(np.zeros((self.block.n_rows, nv)), np.zeros(self.block.n_rows),
                                   np.zeros(self.block.n_rows), np.zeros(nv), np.zeros(nv)))  # fmt: skip
        self.tick = TickContext(nv, np.zeros(32), 1e-3)
        # the hand: the capsules moving with the end effector's joint (their pose is the grasp's)
        hand_joint = robot.model.frames[robot.frame_id].parentJoint
        hand = {c.frame for c in self.block.capsules
                if robot.model.frames[robot.model.getFrameId(c.frame)].parentJoint == hand_joint}  # fmt: skip
        names = [name.split(" / ")[0] for name in self.block.pair_names]
        link = np.array(
            [name in {c.frame for c in self.block.capsules} for name in names]
        )  # not the held object
        in_hand = np.array([name in hand for name in names])
        self.masks = {"all": link, "hand": in_hand, "arm": link & ~in_hand}

    def closest(self, postures: np.ndarray, part: str = "all") -> float:
        """The smallest capsule distance (m) over ``postures`` (k, nq) of the ``part``'s capsules: "all",
        "hand" (those moving with the end effector's joint) or "arm" (the others)."""
        mask = self.masks[part]
        best = math.inf
        for q in postures:
            self.tick.q = q
            self.tick.configuration = q
            self.block.update(self.tick)
            best = min(best, float(np.min(self.block.distances[mask])))
        return best


def obstacle_clearance(arm: str, box: BoxObstacle, postures: np.ndarray) -> float:
    """The smallest distance (m) between the arm's link capsules and ``box`` over ``postures`` (k, nq)."""
    return _Probe(arm, box).closest(np.asarray(postures, dtype=np.float64))


def _capsules_in_world(
    arm: str, postures: np.ndarray
) -> list[list[tuple[str, np.ndarray, np.ndarray, float, bool]]]:
    """Per posture of ``postures`` (k, nq), each link capsule in the world: (frame, start (3,) m, end (3,) m,
    radius m, whether it moves with the end effector's joint, the hand)."""
    from sctqp.sim.arms import arm_spec

    robot = arm_spec(arm).robot()
    model = robot.model
    data = model.createData()
    hand_joint = model.frames[robot.frame_id].parentJoint
    capsules = [(c, model.getFrameId(c.frame)) for c in link_capsules(robot)]
    out = []
    for q in postures:
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        out.append([(c.frame, data.oMf[f].act(c.start), data.oMf[f].act(c.end), c.radius,
                     model.frames[f].parentJoint == hand_joint) for c, f in capsules])  # fmt: skip
    return out


def _column(name: str, centre_xy: np.ndarray, top: float) -> BoxObstacle:
    """A column standing on the table (z = 0) up to ``top`` m."""
    return BoxObstacle(name, np.array([centre_xy[0], centre_xy[1], 0.5 * top]),
                       np.array([COLUMN_HALF, COLUMN_HALF, 0.5 * top]))  # fmt: skip


def _candidate(kind: str, rng: np.random.Generator, arm: str, postures: dict[str, np.ndarray],
               path: np.ndarray) -> BoxObstacle:  # fmt: skip
    """One unchecked placement of ``kind`` around the learned motion (see the module docstring)."""
    if kind == "on_path":
        point = path[int(rng.uniform(0.3, 0.6) * (path.shape[0] - 1))]
        top = float(point[2]) + rng.uniform(0.01, 0.03)
        return _column("box", point[:2] + rng.uniform(-0.01, 0.01, 2), top)
    motion = np.vstack([postures["approach"], postures["descend"]])
    late = motion[int(rng.uniform(0.3, 0.8) * (motion.shape[0] - 1))][None]  # where the links moved most
    if kind == "beside":
        links = [c for c in _capsules_in_world(arm, late)[0] if c[0] in FOREARM_LINKS[arm]]
        _, start, end, _, _ = links[rng.integers(len(links))]
        point = 0.5 * (start + end)
        side = np.array([0.0, rng.choice([-1.0, 1.0])])
        centre = point[:2] + side * rng.uniform(0.04, 0.1)
        return _column("box", centre, float(point[2]) + rng.uniform(0.0, 0.05))
    # a shelf in front of every link at the start, its underside just below the highest link top (not the
    # hand's) that the learned motion brings under it
    (start_posture,) = _capsules_in_world(arm, postures["start"])
    front = float(max(max(a[0], b[0]) + radius for _, a, b, radius, _ in start_posture)) + 0.03
    tops = [end[2] + radius for posture in _capsules_in_world(arm, motion[::5])
            for _, a, b, radius, hand in posture if not hand for end in (a, b) if end[0] > front]  # fmt: skip
    if not tops:
        return BoxObstacle("shelf", np.array([front + SHELF_HALF[0], 0.0, 2.0]), np.array(SHELF_HALF))
    underside = float(max(tops)) - rng.uniform(0.01, 0.04)
    centre = np.array([front + SHELF_HALF[0] + rng.uniform(0.0, 0.03), rng.uniform(-0.03, 0.03),
                       underside + SHELF_HALF[2]])  # fmt: skip
    return BoxObstacle("shelf", centre, np.array(SHELF_HALF))


def sample_obstacle(
    rng: np.random.Generator, arm: str, skill_seed: int = 0, kind: str | None = None
) -> ObstaclePlacement:
    """Draw a candidate obstacle for ``arm`` (``kind``: one of :data:`OBSTACLE_KINDS`, default uniform).

    Kept when the learned motion goes at least MIN_DEPTH into it, the start posture clears it by
    MIN_CLEARANCE (every way starts there) and it stands at least 5 cm from the bottle; drawn again
    otherwise. Whether a free way exists is for the closed-loop check that builds the shipped placements
    (:func:`sctqp.trials.free_path.free_way_exists`, experiments/t3_placements.py).

    Raises:
        InvalidParameterError: an unknown kind; no candidate kept in 60 draws.
    """
    if kind is not None and kind not in OBSTACLE_KINDS:
        raise InvalidParameterError(f"kind must be one of {OBSTACLE_KINDS}, got {kind!r}")
    postures = reference_postures(arm, skill_seed)
    skills = anchored_pick_skills(skill_seed, tuple(float(v) for v in BOTTLE_NOMINAL_BASE))
    path = skills["approach"].cylinder.centers
    learned = np.vstack([postures["approach"], postures["descend"]])
    must_pass = np.vstack([postures["descend"][-3:], postures["lift"]])
    bottle = np.asarray(BOTTLE_NOMINAL_BASE, dtype=np.float64) + np.array([0.0, 0.0, 0.5 * BOTTLE_HEIGHT])
    bottle_half = np.array([BOTTLE_RADIUS, BOTTLE_RADIUS, 0.5 * BOTTLE_HEIGHT])
    for _ in range(_ATTEMPTS):
        chosen = kind if kind is not None else str(rng.choice(OBSTACLE_KINDS))
        box = _candidate(chosen, rng, arm, postures, path)
        gap = np.abs(bottle - box.center) - box.half_extents - bottle_half
        if float(np.linalg.norm(np.maximum(gap, 0.0))) < BOTTLE_GAP:
            continue
        probe = _Probe(arm, box)
        clearance = probe.closest(postures["start"])
        if clearance < MIN_CLEARANCE:
            continue
        # the hand's own way: through the column on the path, else free all along; grasp and lift clear
        hand_way = must_pass if chosen == "on_path" else np.vstack([learned, postures["lift"]])
        clearance = min(clearance, probe.closest(hand_way, "hand"))
        if clearance < MIN_CLEARANCE:
            continue
        depth = -probe.closest(learned, "all" if chosen == "on_path" else "arm")
        if depth >= MIN_DEPTH:
            return ObstaclePlacement(chosen, box, depth, clearance)
    raise InvalidParameterError(
        f"no {kind or 'T3'} obstacle candidate for the {arm} in {_ATTEMPTS} draws: the learned motion met "
        f"none that the start posture clears by {MIN_CLEARANCE} m"
    )


def placements_path(arm: str) -> Path:
    """The shipped file of ``arm``'s validated T3 placements."""
    return Path(str(resources.files("sctqp.tasks.pick") / "data" / f"t3_placements_{arm}.json"))


def placement_to_json(placement: ObstaclePlacement) -> dict[str, object]:
    """A placement as plain JSON values (m)."""
    box = placement.box
    return {"kind": placement.kind, "name": box.name, "center": box.center.tolist(),
            "half_extents": box.half_extents.tolist(), "depth": placement.depth,
            "clearance": placement.clearance}  # fmt: skip


@functools.lru_cache(maxsize=4)
def load_placements(arm: str) -> tuple[ObstaclePlacement, ...]:
    """``arm``'s validated T3 placements (the shipped file written by experiments/t3_placements.py).

    Raises:
        InvalidParameterError: no file for this arm, or a file that is not a list of placements.
    """
    path = placements_path(arm)
    try:
        entries = json.loads(path.read_text())
        placements = tuple(
            ObstaclePlacement(
                str(entry["kind"]),
                BoxObstacle(str(entry["name"]), np.array(entry["center"]), np.array(entry["half_extents"])),
                float(entry["depth"]),
                float(entry["clearance"]),
            )
            for entry in entries["placements"]
        )
    except FileNotFoundError:
        raise InvalidParameterError(
            f"no validated T3 placements for the arm {arm!r} ({path}); write them with "
            f"experiments/t3_placements.py --arm {arm}"
        ) from None
    except (ValueError, KeyError, TypeError) as error:
        raise InvalidParameterError(f"{path}: not a T3 placements file ({error})") from None
    if not placements or any(p.kind not in OBSTACLE_KINDS for p in placements):
        raise InvalidParameterError(f"{path}: needs placements of the kinds {OBSTACLE_KINDS}")
    return placements


def t3_placement(rng: np.random.Generator, arm: str) -> ObstaclePlacement:
    """One of ``arm``'s validated placements, drawn uniformly with ``rng``."""
    placements = load_placements(arm)
    return placements[int(rng.integers(len(placements)))]
