"""A trial's measurements: :class:`TrialMetrics` accumulates them tick by tick, :class:`TrialResult` is the
row they end in (SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from sctqp.control.status import StepDiagnostics
from sctqp.cylinder import SectionQuery

__all__ = ["DEADLOCK_TIME", "WALL_LEVEL", "TrialMetrics", "TrialResult"]

#: A trial is deadlocked when it stays in one template state longer than this (s).
DEADLOCK_TIME = 10.0
#: The level from which the end effector counts as on the wall.
WALL_LEVEL = 0.98


@dataclass
class TrialResult:
    """One trial's metrics (SI units).

    success; time_s: completion time (the trial's length when it failed); effort: integral of |u| dt over
    the device command (s); mode_switches: "mode" presses; path_length: m of the hand; collisions: contact
    onsets between the arm and the table or box; touched_box; peak_bottle_force: N, largest normal contact
    force between the arm and the bottle; deadlock: some template state lasted > DEADLOCK_TIME s;
    longest_state_s; time_on_wall: s with level >= WALL_LEVEL; depth_beyond_wall: m, largest;
    lift: m the bottle's base rose; tilt_deg; final_state; states: the states entered, in order;
    simulated_s: simulated time; corrections: corrections started (C3).
    """

    task: str
    condition: str
    interface: str
    severity: str
    user_seed: int
    perception_error: float
    success: bool
    time_s: float
    effort: float
    mode_switches: int
    path_length: float
    collisions: int
    touched_box: bool
    peak_bottle_force: float
    deadlock: bool
    longest_state_s: float
    time_on_wall: float
    depth_beyond_wall: float
    lift: float
    tilt_deg: float
    final_state: str | None
    states: list[str] = field(default_factory=list)
    simulated_s: float = 0.0
    corrections: int = 0
    fallbacks: int = 0

    def row(self) -> dict[str, object]:
        """The scalar fields, for a CSV row."""
        return {k: v for k, v in self.__dict__.items() if k != "states"}


class TrialMetrics:
    """What a trial measures as it runs; every ``record_*`` is one stage of a tick.

    Args:
        arm_geoms: (ngeom,) bool, the geoms of the arm (and its gripper); target_geom: the object to grasp;
            obstacle_geoms: geoms the arm must not touch. start: (3,) m, the hand at the start.
    """

    def __init__(
        self, arm_geoms: np.ndarray, target_geom: int, obstacle_geoms: tuple[int, ...], start: np.ndarray
    ) -> None:
        self.arm_geoms = arm_geoms
        self.target_geom = target_geom
        self.obstacle_geoms = obstacle_geoms
        self.previous = start
        self.effort = self.path_length = self.time_on_wall = self.depth = self.peak_force = 0.0
        self.mode_switches = self.collisions = self.corrections = 0
        self.touching = self.touched_obstacle = self.target_touched = False
        self.states: list[str] = []
        self.state_since = 0.0
        self.longest_state = 0.0
        self._force = np.zeros(6)

    def record_motion(self, position: np.ndarray) -> None:
        """The hand moved to ``position`` (3,) m since the last tick."""
        step_vector = position - self.previous
        self.path_length += math.sqrt(float(step_vector.dot(step_vector)))  # = np.linalg.norm, bit for bit
        self.previous = position

    def record_effort(self, device: object, dt: float) -> None:
        """|u| dt of a device command that reached the controller (clipped to the unit box, at most 1); a
        non-finite or non-numeric command adds nothing."""
        if type(device) is np.ndarray and device.dtype == np.float64:  # the usual case, cheaper
            if np.isfinite(device).all():
                clipped = np.minimum(np.maximum(device, -1.0), 1.0)
                effort = math.sqrt(float(clipped.dot(clipped)))  # np.linalg.norm, bit for bit
                self.effort += min(1.0, effort) * dt
        elif isinstance(device, np.ndarray) and device.dtype.kind in "iuf" and np.all(np.isfinite(device)):
            self.effort += min(1.0, float(np.linalg.norm(np.clip(device, -1.0, 1.0)))) * dt
        # anything else is not a command (the controller reports it as invalid input): no effort

    def record_state(self, name: str, t: float) -> None:
        """The template entered state ``name`` at ``t`` s."""
        self.states.append(name)
        self.state_since = t

    def record_state_time(self, t: float) -> None:
        """The active state has lasted until ``t`` s."""
        self.longest_state = max(self.longest_state, t - self.state_since)

    def record_constraint(self, diagnostics: StepDiagnostics, query: SectionQuery | None, dt: float) -> None:
        """Time on the tube's wall and depth beyond it, from the controller's tick."""
        if not math.isfinite(diagnostics.level):
            return
        if diagnostics.level >= WALL_LEVEL:
            self.time_on_wall += dt
        if query is not None and query.level > 1.0:
            self.depth = max(self.depth, math.hypot(*query.local) * (1.0 - 1.0 / query.level))

    def record_contacts(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """The arm's contacts this tick: with the target (and its normal force), with an obstacle, with
        anything else (a collision onset is counted once); the target touching an obstacle counts as the arm
        touching it."""
        contact_now = self.target_touched = False
        if data.ncon:
            contact_geoms = data.contact.geom
            if self.obstacle_geoms:  # the object to grasp touching an obstacle (held, or knocked into it)
                target = (contact_geoms == self.target_geom).any(axis=1)
                for i in target.nonzero()[0].tolist():
                    if (
                        int(contact_geoms[i, 0] + contact_geoms[i, 1] - self.target_geom)
                        in self.obstacle_geoms
                    ):
                        self.touched_obstacle = True
            on_arm = self.arm_geoms[contact_geoms]  # (ncon, 2)
            for i in (on_arm[:, 0] != on_arm[:, 1]).nonzero()[0].tolist():
                other = int(contact_geoms[i, 1] if on_arm[i, 0] else contact_geoms[i, 0])
                if other == self.target_geom:
                    self.target_touched = True
                    mujoco.mj_contactForce(model, data, i, self._force)
                    self.peak_force = max(self.peak_force, abs(float(self._force[0])))
                else:
                    contact_now = True
                    if other in self.obstacle_geoms:
                        self.touched_obstacle = True
        if contact_now and not self.touching:
            self.collisions += 1
        self.touching = contact_now
