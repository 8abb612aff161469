"""The study's goal-directed pick intent: waypoints relative to the seen object, gripper presses, lifting.

:class:`PickIntent` alone is an unimpaired 3-axis user (``intent(view: PersonView) -> UserOutput``, see
:mod:`sctqp.trials.view`); :class:`ObstacleAwarePickIntent` also routes over the obstacles it sees. Both see
only the view, never the tube or a state's goal; :mod:`sctqp.study.users` composes them with impairments and
an interface (and re-exports them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.study.impairments import Fatigue, as_float, finite_vector
from sctqp.trials.view import PersonView, UserOutput

__all__ = ["DEFAULT_STATE_PHASES", "PHASES", "ObstacleAwarePickIntent", "PickIntent"]

#: The pick intent's phases in order: reach above the bottle, go down to the grasp, grip, lift, done (rest).
PHASES = ("above", "down", "grip", "lift", "done")

#: Displayed template state -> the phase a person infers from it (states not listed are ignored). "manual"
#: (the template handed over): the person starts the pick again from above the object, by themselves.
DEFAULT_STATE_PHASES: Mapping[str, str] = {
    "approach": "above",
    "descend": "down",
    "grasp": "grip",
    "lift": "lift",
    "hold": "done",
    "done": "done",
    "manual": "above",
}

#: Extents (m) assumed for the target when the view gives none: the bundled scene's bottle.
_DEFAULT_BOTTLE_SIZE = np.array([0.07, 0.07, 0.2])


def _norm(vector: np.ndarray) -> float:
    """Euclidean norm of a small float array (cheaper than numpy.linalg.norm for (3,))."""
    return math.sqrt(float(vector.dot(vector)))


def _positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        raise InvalidParameterError(
            f"{name} must be a finite value {'>=' if allow_zero else '>'} 0, got {value}"
        )
    return value


class PickIntent:
    """A person who wants to pick the target object up, aiming at waypoints relative to what they see of it.

    Waypoints from the seen object (base centre ``b``, extents ``(dx, dy, h)``): the grasp
    ``g = b + (0, 0, h - grasp_depth)``, first ``g + (0, 0, approach_height)`` above it, then ``g``; at the
    grasp the person presses "gripper" (or waits if the display shows the system gripping), waits
    ``grip_wait`` s once the gripper is seen closed, then lifts ``lift_height`` m and holds it there.

    Drive: ``u = (w - p) / saturation_distance`` limited to norm 1, zero within ``dead_band`` m (world frame).
    A waypoint is reached within ``reach_tolerance`` m (horizontally ``align_tolerance`` m above the grasp),
    or when the hand has moved less than ``stall_distance`` m in ``stall_time`` s (the person accepts where
    it got); the person keeps steering ``settle_time`` s more (times the fatigue factor), then moves on. A
    change of the displayed state listed in ``state_phases`` moves the person to that phase (the system took
    over). The gripper is seen closed when its opening is ``closed_drop`` m below the widest opening seen;
    without closing, a press is repeated every ``grip_wait`` s (at most ``max_presses``), then the person
    lifts anyway. ``automatic_gripper``: the person was told that the system closes the gripper (as a study's
    participant is told the condition), so at its grasp it first waits ``patience`` s before pressing.
    ``phase`` is the current phase (:data:`PHASES`).
    """

    def __init__(
        self,
        *,
        target: str = "bottle",
        approach_height: float = 0.10,
        grasp_depth: float = 0.03,
        lift_height: float = 0.15,
        saturation_distance: float = 0.05,
        dead_band: float = 0.002,
        reach_tolerance: float = 0.01,
        align_tolerance: float = 0.005,
        settle_time: float = 0.4,
        grip_wait: float = 1.0,
        patience: float = 3.0,
        max_presses: int = 3,
        stall_time: float = 2.0,
        stall_distance: float = 0.005,
        closed_drop: float = 0.005,
        state_phases: Mapping[str, str] = DEFAULT_STATE_PHASES,
        automatic_gripper: bool = False,
        fatigue: Fatigue | None = None,
    ) -> None:
        self.target = str(target)
        self.automatic_gripper = bool(automatic_gripper)
        self.approach_height = _positive("approach_height", approach_height)
        self.grasp_depth = _positive("grasp_depth", grasp_depth, allow_zero=True)
        self.lift_height = _positive("lift_height", lift_height)
        self.saturation_distance = _positive("saturation_distance", saturation_distance)
        self.dead_band = _positive("dead_band", dead_band, allow_zero=True)
        self.reach_tolerance = _positive("reach_tolerance", reach_tolerance)
        self.align_tolerance = _positive("align_tolerance", align_tolerance)
        self.settle_time = _positive("settle_time", settle_time, allow_zero=True)
        self.grip_wait = _positive("grip_wait", grip_wait, allow_zero=True)
        self.patience = _positive("patience", patience, allow_zero=True)
        if not (isinstance(max_presses, int) and max_presses >= 1):
            raise InvalidParameterError(f"max_presses must be an integer >= 1, got {max_presses!r}")
        self.max_presses = max_presses
        self.stall_time = _positive("stall_time", stall_time)
        self.stall_distance = _positive("stall_distance", stall_distance, allow_zero=True)
        self.closed_drop = _positive("closed_drop", closed_drop)
        for state, phase in state_phases.items():
            if phase not in PHASES:
                raise InvalidParameterError(f"state_phases[{state!r}] must be one of {PHASES}, got {phase!r}")
        self.state_phases = dict(state_phases)
        self.fatigue = fatigue if fatigue is not None else Fatigue(0.0)
        self.phase = "above"
        #: Gripper presses made so far.
        self.presses = 0
        self._entered = 0.0
        self._system_grips = False
        self._settle_until: float | None = None
        self._shown_state: str | None = None
        self._widest_opening = -math.inf
        self._closed_since: float | None = None
        self._last_press = -math.inf
        self._lift_goal: np.ndarray | None = None
        self._stall_reference: np.ndarray | None = None
        self._stall_since = 0.0

    # -- phases -------------------------------------------------------------------------------------------

    def _enter(self, phase: str, t: float, hand: np.ndarray, *, by_display: bool) -> None:
        self.phase = phase
        self._entered = t
        self._settle_until = None
        self._stall_reference = hand.copy()
        self._stall_since = t
        if phase == "grip":
            self._system_grips = by_display
            self._closed_since = None
        if phase == "lift":
            self._lift_goal = hand + np.array([0.0, 0.0, self.lift_height])

    def _stalled(self, t: float, hand: np.ndarray) -> bool:
        if self._stall_reference is None or _norm(hand - self._stall_reference) > self.stall_distance:
            self._stall_reference = hand.copy()
            self._stall_since = t
            return False
        return t - self._stall_since >= self.stall_time

    def _drive(self, hand: np.ndarray, waypoint: np.ndarray) -> np.ndarray:
        error = waypoint - hand
        distance = _norm(error)
        if distance <= self.dead_band:
            return np.zeros(3)
        command = error / self.saturation_distance
        norm = _norm(command)
        return command / norm if norm > 1.0 else command

    def aim(self, view: PersonView, hand: np.ndarray, waypoint: np.ndarray) -> np.ndarray:
        """Where to steer now on the way to ``waypoint`` (3,) m: the waypoint itself (see the obstacle-aware
        subclass)."""
        return waypoint

    def _move(
        self, view: PersonView, t: float, hand: np.ndarray, waypoint: np.ndarray, reached: bool, after: str
    ):
        """Steer toward the waypoint; once reached (or stalled) keep steering for the settle time (the person
        reacts), then enter ``after``."""
        if self._settle_until is None and (reached or self._stalled(t, hand)):
            self._settle_until = t + self.settle_time * self.fatigue.factor(t)
        if self._settle_until is not None and t >= self._settle_until:
            self._enter(after, t, hand, by_display=False)
            return np.zeros(3)
        return self._drive(hand, self.aim(view, hand, waypoint))

    def _grip(self, opening: float, t: float, hand: np.ndarray, buttons: set[str]) -> np.ndarray:
        closed = opening <= self._widest_opening - self.closed_drop
        if closed:
            if self._closed_since is None:
                self._closed_since = t
            if t - self._closed_since >= self.grip_wait:
                self._enter("lift", t, hand, by_display=False)
            return np.zeros(3)
        self._closed_since = None
        if self.presses == 0 and not (self._system_grips or self.automatic_gripper):
            wait, since = 0.0, self._entered
        elif self.presses == 0:
            wait, since = self.patience, self._entered
        else:
            wait, since = self.grip_wait, self._last_press
        if t - since >= wait:
            if self.presses < self.max_presses:
                buttons.add("gripper")
                self.presses += 1
                self._last_press = t
            else:
                self._enter("lift", t, hand, by_display=False)
        return np.zeros(3)

    # -- the user -----------------------------------------------------------------------------------------

    def __call__(self, view: PersonView) -> UserOutput:
        t = as_float(view.time)
        try:
            hand = np.asarray(view.ee_position, dtype=np.float64)
        except (TypeError, ValueError):
            return UserOutput(None)
        if not (math.isfinite(t) and hand.shape == (3,) and finite_vector(hand)):
            return UserOutput(None)
        opening = as_float(view.gripper_opening)
        if math.isfinite(opening):
            self._widest_opening = max(self._widest_opening, opening)
        if view.state != self._shown_state:
            self._shown_state = view.state
            phase = self.state_phases.get(view.state) if isinstance(view.state, str) else None
            if phase is not None and phase != self.phase:
                self._enter(phase, t, hand, by_display=True)
        seen = view.objects.get(self.target)
        if seen is None:
            return UserOutput(np.zeros(3))
        try:
            base = np.asarray(seen, dtype=np.float64).reshape(3)
            size = np.asarray(view.object_sizes.get(self.target, _DEFAULT_BOTTLE_SIZE), dtype=np.float64)
            size = size.reshape(3)
        except (TypeError, ValueError):
            return UserOutput(np.zeros(3))
        if not (finite_vector(base) and finite_vector(size)):
            return UserOutput(np.zeros(3))
        grasp = base + np.array([0.0, 0.0, size[2] - self.grasp_depth])
        buttons: set[str] = set()
        if self.phase == "above":
            above = grasp + np.array([0.0, 0.0, self.approach_height])
            error = above - hand
            reached = (
                math.hypot(error[0], error[1]) <= self.align_tolerance
                and abs(error[2]) <= self.reach_tolerance
            )
            command = self._move(view, t, hand, above, reached, "down")
        elif self.phase == "down":
            reached = _norm(grasp - hand) <= self.reach_tolerance
            command = self._move(view, t, hand, grasp, reached, "grip")
        elif self.phase == "grip":
            command = self._grip(opening, t, hand, buttons)
        elif self.phase == "lift":
            goal = self._lift_goal if self._lift_goal is not None else hand
            reached = _norm(goal - hand) <= self.reach_tolerance
            command = self._move(view, t, hand, goal, reached, "done")
        else:  # done: keep the object where it was lifted to
            command = self._drive(hand, self._lift_goal) if self._lift_goal is not None else np.zeros(3)
        return UserOutput(command, frozenset(buttons))


def _segment_hits_box(start: np.ndarray, end: np.ndarray, low: np.ndarray, high: np.ndarray) -> bool:
    """Whether the segment start -> end (3,) meets the axis-aligned box [low, high] (slab test)."""
    t_in, t_out = 0.0, 1.0
    delta = end - start
    for axis in range(3):
        if abs(delta[axis]) < 1e-12:
            if start[axis] < low[axis] or start[axis] > high[axis]:
                return False
            continue
        t0 = (low[axis] - start[axis]) / delta[axis]
        t1 = (high[axis] - start[axis]) / delta[axis]
        t_in, t_out = max(t_in, min(t0, t1)), min(t_out, max(t0, t1))
        if t_in > t_out:
            return False
    return True


class ObstacleAwarePickIntent(PickIntent):
    """A :class:`PickIntent` that routes over the obstacles it sees (names in ``obstacles``, base centre and
    extents from the view): when the straight way to the waypoint meets an obstacle's box grown by
    ``hand_margin`` m sideways and ``top_margin`` m on top, it first rises above that box at its current
    position, then goes over at that height.

    With ``use_correction`` and a template on the display (``view.state`` not None), the person presses
    "correct" while detouring and the correction mode is off, and again once the way is clear and it is on
    (at most one press per ``correct_retry`` s, so a press the trial has not yet shown is not repeated).
    """

    def __init__(
        self,
        *,
        obstacles: Sequence[str] = ("box",),
        hand_margin: float = 0.06,
        top_margin: float = 0.04,
        use_correction: bool = False,
        correct_retry: float = 1.0,
        **kwargs: object,
    ) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.obstacles = tuple(str(name) for name in obstacles)
        self.hand_margin = _positive("hand_margin", hand_margin, allow_zero=True)
        self.top_margin = _positive("top_margin", top_margin, allow_zero=True)
        self.use_correction = bool(use_correction)
        self.correct_retry = _positive("correct_retry", correct_retry, allow_zero=True)
        self._detouring = False
        self._last_correct = -math.inf

    def __call__(self, view: PersonView) -> UserOutput:
        self._detouring = False
        out = super().__call__(view)
        t = as_float(view.time)
        wants_correction = self._detouring and self.phase in ("above", "down")
        if (
            self.use_correction
            and view.state is not None
            and wants_correction != bool(view.correcting)
            and t - self._last_correct >= self.correct_retry
        ):
            self._last_correct = t
            return UserOutput(out.command, out.buttons | {"correct"})
        return out

    def aim(self, view: PersonView, hand: np.ndarray, waypoint: np.ndarray) -> np.ndarray:
        for name in self.obstacles:
            if name not in view.objects or name not in view.object_sizes:
                continue
            try:
                base = np.asarray(view.objects[name], dtype=np.float64).reshape(3)
                size = np.asarray(view.object_sizes[name], dtype=np.float64).reshape(3)
            except (TypeError, ValueError):  # not a position and extents: not seen as an obstacle
                continue
            half = np.array([size[0] / 2 + self.hand_margin, size[1] / 2 + self.hand_margin, 0.0])
            low = base - half - np.array([0.0, 0.0, 1.0])  # down to (and below) the table
            high = base + half + np.array([0.0, 0.0, size[2] + self.top_margin])
            if not _segment_hits_box(hand, waypoint, low, high):
                continue
            safe = high[2] + 0.01
            self._detouring = True
            if hand[2] < high[2]:
                return np.array([hand[0], hand[1], safe])
            return np.array([waypoint[0], waypoint[1], max(waypoint[2], safe)])
        return waypoint
