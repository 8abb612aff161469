"""A shared-control skill: a KMP, the generalized cylinder derived from it, and the correction mode.

Correction mode (paper section 3.2): the user starts a correction at a phase ``s_hat`` (any phase: the arm's,
or a preview point placed ahead or behind it, :meth:`Skill.preview_position`); while it lasts, joystick
commands deform the KMP mean ("arc_bump" by default, or the null-space term of eq. (2), "paper_eq2") instead
of moving the arm; the covariance, and so the section shapes, are kept; the cylinder is regenerated from the
deformed mean, and a step that would fold it is limited (:class:`CorrectionStep`). Ending the correction
resumes execution on the adapted cylinder. Method comparison: docs/decisions/0044-two-correction-methods.md.

Orientation (optional): an :class:`~sctqp.learning.orientation.OrientationKMP` learned from the same
demonstrations' orientations, exposed to the tick as :attr:`Skill.orientation`, an
:class:`~sctqp.learning.orientation.OrientationTrack` (a
:class:`sctqp.control.protocols.OrientationReference`) whose cone uses the skill's confidence.
Corrections deform the position only.

Frame: a skill records the frame its positions are in, :attr:`Skill.frame`: "world" (the robot's base
frame: it runs as it is) or an object of the scene ("bottle": learned relative to the object, anchored where
the object stands by :func:`sctqp.templates.anchor_skill`, which returns a world-frame skill).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import DemonstrationSet, OrientationDemonstrationSet
from sctqp.demos.frames import WORLD_FRAME, check_frame
from sctqp.errors import InvalidParameterError, SctqpError
from sctqp.learning import KMP
from sctqp.learning.checks import integer, positive_number, real_number, unit_phase
from sctqp.learning.corrections import CORRECTION_METHODS, Corrections
from sctqp.learning.kmp import DEFAULT_CORRECTION_WIDTH
from sctqp.learning.orientation import OrientationKMP, OrientationTrack

__all__ = [
    "CORRECTION_METHODS",
    "DEFAULT_CORRECTION_METHOD",
    "DEFAULT_CORRECTION_WIDTH",
    "FOLD_FLOOR",
    "MAX_SECTIONS",
    "CorrectionStep",
    "Skill",
]

#: The correction mode's default method (chosen from experiments/adaptation.py:
#: docs/decisions/0044-two-correction-methods.md).
DEFAULT_CORRECTION_METHOD = "arc_bump"

#: Smallest fold level (GeneralizedCylinder.fold_levels) a correction step may leave between neighbouring
#: sections (or the learned tube's own minimum, if that is lower).
FOLD_FLOOR = 1.0

_LIMIT_BISECTIONS = 10


@dataclass(frozen=True)
class CorrectionStep:
    """What the last :meth:`Skill.correct` did: ``fraction`` in [0, 1] of the requested step applied
    (1: all of it), ``limited`` (True: the full step would have folded the tube, it was cut down),
    ``min_fold_level`` of the resulting cylinder and the ``floor`` it had to stay at or above."""

    fraction: float
    limited: bool
    min_fold_level: float
    floor: float


#: Largest number of cylinder sections of a skill (a cylinder build costs O(N n_sections)).
MAX_SECTIONS = 20000


class Skill:
    """A KMP and its generalized cylinder of ``n_sections`` sections (:meth:`GeneralizedCylinder.from_kmp`).

    The sections are spaced uniformly in arc length of the mean (labelled by their KMP phase) with chord
    tangents over the local section size, so the tube stays regular where the mean moves slowly (the rest
    poses at the start and the end); the section phases therefore change when a correction deforms the mean.

    Args:
        kmp: the learned movement primitive (position output, D = 3).
        n_sections: number of cylinder sections, in [2, MAX_SECTIONS].
        confidence: 2-D confidence level of the section ellipses, in (0, 1).
        name: a label for plots and logs.
        orientation: the learned orientation (:meth:`OrientationKMP.fit`), or None (position only).
        frame: the frame the KMP's positions are in: "world" (default) or an object's name, e.g. "bottle"
            (:data:`sctqp.demos.frames.FRAME_RULE`).

    Attributes:
        cylinder: the current cylinder (adapted by corrections).
        original_cylinder: the cylinder of the unadapted KMP.
        phases: (n_sections,) the current cylinder's section phases, strictly increasing from 0 to 1 (not
            equally spaced).
        orientation_model: the OrientationKMP, or None.
        orientation: its OrientationTrack at ``confidence`` (what the tick reads), or None.
        frame: the frame the positions (KMP, cylinder) are in.
    """

    def __init__(
        self,
        kmp: KMP,
        *,
        n_sections: int = 200,
        confidence: float = 0.95,
        name: str = "skill",
        orientation: OrientationKMP | None = None,
        frame: str = WORLD_FRAME,
    ):
        if not isinstance(kmp, KMP):
            raise InvalidParameterError(f"kmp must be a KMP, got {type(kmp).__name__}")
        if kmp.dim != 3:
            raise InvalidParameterError(f"a skill needs a KMP with 3-D position output, got D = {kmp.dim}")
        sections = integer(n_sections, "n_sections", minimum=2, maximum=MAX_SECTIONS)
        level = real_number(confidence, "confidence")
        if not 0.0 < level < 1.0:
            raise InvalidParameterError(f"confidence must be in (0, 1), got {confidence!r}")
        if not isinstance(name, str):
            raise InvalidParameterError(f"name must be a string, got {type(name).__name__}")
        if orientation is not None and not isinstance(orientation, OrientationKMP):
            raise InvalidParameterError(
                f"orientation must be an OrientationKMP or None, got {type(orientation).__name__}"
            )
        self.frame = check_frame(frame, "the skill's frame")
        self.orientation_model = orientation
        self.orientation: OrientationTrack | None = (
            None if orientation is None else orientation.track(confidence=level)
        )
        self.kmp = kmp
        self.name = name
        self.confidence = level
        self.n_sections = sections
        self.cylinder = self.build_cylinder()
        self.original_cylinder = self.cylinder
        self.fold_floor = min(FOLD_FLOOR, float(self.cylinder.fold_levels().min()))
        self._last_step: tuple[int, np.ndarray] | None = None  # (correction index, w_c change) of correct()
        self.last_step_report: CorrectionStep | None = None

    @classmethod
    def learn(
        cls,
        demos: DemonstrationSet,
        *,
        rng: np.random.Generator,
        n_phases: int = 100,
        n_components: int | None = None,
        n_sections: int = 200,
        confidence: float = 0.95,
        name: str = "skill",
        orientations: OrientationDemonstrationSet | None = None,
        frame: str = WORLD_FRAME,
        **kmp_kwargs: Any,
    ) -> Skill:
        """Fit GMM/GMR and a KMP on ``demos`` (see :meth:`KMP.fit`) and derive the cylinder.

        ``n_phases`` (KMP reference points) is at most ``MAX_SYSTEM_SIZE // 3`` = 1365: the KMP's cost grows
        as n_phases^3 (about 26 s at 3000 on the development machine).

        ``orientations``: the same demonstrations' orientations (one per demonstration, same time stamps:
        :meth:`OrientationDemonstrationSet.check_matches`), learned by :meth:`OrientationKMP.fit` with the
        same ``n_phases``, ``n_components`` and ``rng`` and its default settings (tool axis z, reference the
        Markley mean); for other settings pass ``orientation=OrientationKMP.fit(...)`` to the constructor.
        ``frame``: the frame the demonstrations are in ("world", or an object's name such as "bottle").
        """
        check_frame(frame, "the skill's frame")
        if orientations is not None:
            if not isinstance(demos, DemonstrationSet):
                raise InvalidParameterError(f"demos must be a DemonstrationSet, got {type(demos).__name__}")
            if not isinstance(orientations, OrientationDemonstrationSet):
                raise InvalidParameterError(
                    "orientations must be an OrientationDemonstrationSet or None, got "
                    f"{type(orientations).__name__}"
                )
            orientations.check_matches(demos)
        kmp = KMP.fit(demos, n_phases=n_phases, n_components=n_components, rng=rng, **kmp_kwargs)
        orientation = (
            None
            if orientations is None
            else OrientationKMP.fit(orientations, rng=rng, n_phases=n_phases, n_components=n_components)
        )
        return cls(
            kmp, n_sections=n_sections, confidence=confidence, name=name, orientation=orientation, frame=frame
        )

    def __repr__(self) -> str:
        c = self.cylinder
        active = self.kmp.active_correction
        corrections = len(self.kmp.corrections)
        state = f"{corrections} correction(s)" + (f", #{active} active" if active is not None else "")
        if self.orientation is not None:
            state += ", with orientation"
        if self.frame != WORLD_FRAME:
            state += f", in the {self.frame!r} frame"
        start, goal = ("[" + ", ".join(f"{v:.3f}" for v in p) + "]" for p in (c.centers[0], c.centers[-1]))
        return (
            f"Skill(name={self.name!r}, KMP N={self.kmp.n_points} D={self.kmp.dim}, "
            f"{self.n_sections} sections at confidence {self.confidence:g}, {state}, "
            f"directrix {start} -> {goal} m)"
        )

    @property
    def phases(self) -> np.ndarray:
        """(n_sections,) the current cylinder's section phases."""
        return self.cylinder.phases

    def build_cylinder(self) -> GeneralizedCylinder:
        """A new cylinder from the KMP's current mean and covariance (n_sections sections; not assigned).

        The KMP caches the covariance of the equally spaced grid from_kmp predicts it on."""
        return GeneralizedCylinder.from_kmp(self.kmp, n_sections=self.n_sections, confidence=self.confidence)

    # ------------------------------------------------------------------ correction mode
    @property
    def correcting(self) -> bool:
        """True while a correction is active (commands deform the skill)."""
        return self.kmp.active_correction is not None

    def preview_position(self, phase: float) -> np.ndarray:
        """(3,) m: the current mean at ``phase`` in [0, 1] (where a correction there would act)."""
        return self.kmp.predict_mean([unit_phase(phase, "preview phase")])[0]

    def begin_correction(
        self,
        phase: float,
        *,
        method: str = DEFAULT_CORRECTION_METHOD,
        width: float = DEFAULT_CORRECTION_WIDTH,
    ) -> None:
        """Start a correction at any phase ``s_hat`` in [0, 1]; ``method`` in :data:`CORRECTION_METHODS`;
        ``width``: full width at half maximum in metres of path, in (0, 10] ("arc_bump"; eq. 2's width is the
        kernel's)."""
        self.kmp.start_correction(unit_phase(phase, "correction phase"), method=method, width=width)

    def correct(self, command: ArrayLike, dt: float) -> GeneralizedCylinder:
        """Integrate one joystick command (3,) held for ``dt`` s into the active correction.

        ``command``: real numbers, clipped to [-1, 1] per axis and then norm-limited to 1 (the tick's rule);
        ``dt`` in [0, MAX_CORRECTION_DT] = [0, 1] s (0: no motion, the cylinder is rebuilt). Returns the
        regenerated cylinder (also stored as :attr:`cylinder`). A step whose cylinder would fold (a fold
        level below :attr:`fold_floor`) is cut to the largest fraction that does not (bisection); what was
        applied is in :attr:`last_step_report`. A rejected call (bad command or dt, no active correction, a
        cylinder that cannot be built) leaves the skill exactly as it was. Cost: one small update of the KMP
        weights (no refactorisation) and one cylinder build, O(N n_sections) (about 10 more when limited).
        """
        active = self.kmp.active_correction
        snapshot = self.kmp.corrections_snapshot()
        self.kmp.apply_correction_command(command, dt)  # validates before it changes anything
        assert active is not None
        step_time = float(dt)
        fraction = 1.0
        try:
            cylinder = self.build_cylinder()
            level = float(cylinder.fold_levels().min())
            if not level >= self.fold_floor:
                fraction, cylinder, level = self._limited_step(snapshot, command, step_time)
        except SctqpError:
            self.kmp.restore_corrections(snapshot)
            raise
        after = self.kmp.corrections[active][1]
        self._last_step = (active, after - snapshot.amounts[active])
        self.last_step_report = CorrectionStep(fraction, fraction < 1.0, level, self.fold_floor)
        self.cylinder = cylinder
        return self.cylinder

    def _limited_step(
        self, snapshot: Corrections, command: ArrayLike, step_time: float
    ) -> tuple[float, GeneralizedCylinder, float]:
        """The largest fraction f of the step (bisection) whose cylinder keeps every fold level >= the floor,
        applied; (f, its cylinder, its smallest fold level). f = 0 restores the state before the step."""
        self.kmp.restore_corrections(snapshot)
        best = (0.0, self.cylinder, float(self.cylinder.fold_levels().min()))
        low, high = 0.0, 1.0
        for _ in range(_LIMIT_BISECTIONS):
            middle = 0.5 * (low + high)
            self.kmp.restore_corrections(snapshot)
            self.kmp.apply_correction_command(command, middle * step_time)
            cylinder = self.build_cylinder()
            level = float(cylinder.fold_levels().min())
            if level >= self.fold_floor:
                low, best = middle, (middle, cylinder, level)
            else:
                high = middle
        self.kmp.restore_corrections(snapshot)
        if best[0] > 0.0:
            self.kmp.apply_correction_command(command, best[0] * step_time)
        return best

    def end_correction(self) -> GeneralizedCylinder:
        """End the active correction; it stays applied. Returns the adapted cylinder."""
        self.kmp.end_correction()
        return self.cylinder

    def reset_corrections(self) -> GeneralizedCylinder:
        """Drop every correction: back to the learned skill."""
        self.kmp.clear_corrections()
        self.cylinder = self.original_cylinder
        self._last_step = None
        self.last_step_report = None
        return self.cylinder

    def directrix_displacement(self) -> np.ndarray:
        """(n_sections, 3) m: how far the mean has moved from the learned skill, at the current phases."""
        return self.kmp.predict_mean(self.phases) - self.kmp.predict_mean_without_corrections(self.phases)

    def section_velocity(self, phase: float, dt: float) -> np.ndarray:
        """(3,) m/s: velocity of the mean m(phase) during the last :meth:`correct` step of duration ``dt``.

        This is R(phase) delta_w / dt, R = :meth:`KMP.correction_response` of that correction (P(phase, s_hat)
        for eq. 2), the correction term of that step at a fixed phase, zero
        before any step and after :meth:`reset_corrections`. ``phase`` is clipped to [0, 1]; ``dt`` > 0 s.
        """
        step_time = positive_number(dt, "dt", unit="s")
        s = min(max(real_number(phase, "phase"), 0.0), 1.0)
        if self._last_step is None:
            return np.zeros(3)
        index, step = self._last_step
        return (self.kmp.correction_response(np.array([s]), index)[0] @ step) / step_time
