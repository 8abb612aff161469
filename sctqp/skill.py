"""A shared-control skill: a KMP, the generalized cylinder derived from it, and the correction mode.

Correction mode (paper section 3.2): the user triggers a correction at the phase ``s_hat`` where the arm is;
while it lasts, joystick commands deform the KMP mean through the null-space term of eq. (2) instead of moving
the arm; the covariance, and so the section shapes, are kept; the cylinder is regenerated from the deformed
mean. A second trigger ends the correction and execution resumes on the adapted cylinder.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import DemonstrationSet
from sctqp.errors import InvalidParameterError
from sctqp.learning import KMP

__all__ = ["Skill"]


class Skill:
    """A KMP and its generalized cylinder of ``n_sections`` sections (:meth:`GeneralizedCylinder.from_kmp`).

    The sections are spaced uniformly in arc length of the mean (labelled by their KMP phase) with chord
    tangents over the local section size, so the tube stays regular where the mean moves slowly (the rest
    poses at the start and the end); the section phases therefore change when a correction deforms the mean.

    Args:
        kmp: the learned movement primitive (position output, D = 3).
        n_sections: number of cylinder sections (>= 2).
        confidence: 2-D confidence level of the section ellipses, in (0, 1).
        name: a label for plots and logs.

    Attributes:
        cylinder: the current cylinder (adapted by corrections).
        original_cylinder: the cylinder of the unadapted KMP.
        phases: (n_sections,) the current cylinder's section phases, strictly increasing from 0 to 1 (not
            equally spaced).
    """

    def __init__(self, kmp: KMP, *, n_sections: int = 200, confidence: float = 0.95, name: str = "skill"):
        if kmp.dim != 3:
            raise InvalidParameterError(f"a skill needs a KMP with 3-D position output, got D = {kmp.dim}")
        if not (isinstance(n_sections, int) and n_sections >= 2):
            raise InvalidParameterError(f"n_sections must be an integer >= 2, got {n_sections!r}")
        self.kmp = kmp
        self.name = name
        self.confidence = float(confidence)
        self.n_sections = n_sections
        self.cylinder = self._build_cylinder()
        self.original_cylinder = self.cylinder
        self._last_step: tuple[float, np.ndarray] | None = (
            None  # (s_hat, mean weight change w_c) of correct()
        )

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
        **kmp_kwargs: float | str,
    ) -> Skill:
        """Fit GMM/GMR and a KMP on ``demos`` (see :meth:`KMP.fit`) and derive the cylinder."""
        kmp = KMP.fit(demos, n_phases=n_phases, n_components=n_components, rng=rng, **kmp_kwargs)
        return cls(kmp, n_sections=n_sections, confidence=confidence, name=name)

    @property
    def phases(self) -> np.ndarray:
        """(n_sections,) the current cylinder's section phases."""
        return self.cylinder.phases

    def _build_cylinder(self) -> GeneralizedCylinder:
        # the KMP caches the covariance of the equally spaced grid from_kmp predicts it on
        return GeneralizedCylinder.from_kmp(self.kmp, n_sections=self.n_sections, confidence=self.confidence)

    # ------------------------------------------------------------------ correction mode
    @property
    def correcting(self) -> bool:
        """True while a correction is active (commands deform the skill)."""
        return self.kmp.active_correction is not None

    def begin_correction(self, phase: float) -> None:
        """Start a correction at phase ``s_hat`` in [0, 1] (usually the arm's current section phase)."""
        s_hat = float(phase)
        if not (math.isfinite(s_hat) and 0.0 <= s_hat <= 1.0):
            raise InvalidParameterError(f"correction phase must be in [0, 1], got {phase!r}")
        self.kmp.start_correction(s_hat)

    def correct(self, command: ArrayLike, dt: float) -> GeneralizedCylinder:
        """Integrate one joystick command (3,) held for ``dt`` s into the active correction.

        Returns the regenerated cylinder (also stored as :attr:`cylinder`). Cost: one small update of the
        KMP weights (no refactorisation) and one cylinder build, O(N n_sections).
        """
        active = self.kmp.active_correction
        before = self.kmp.corrections[active][1] if active is not None else None
        self.kmp.apply_correction_command(command, dt)
        assert before is not None and self.kmp.active_correction is not None
        s_hat, after = self.kmp.corrections[self.kmp.active_correction]
        self._last_step = (s_hat, after - before)
        self.cylinder = self._build_cylinder()
        return self.cylinder

    def end_correction(self) -> GeneralizedCylinder:
        """End the active correction; it stays applied. Returns the adapted cylinder."""
        self.kmp.end_correction()
        return self.cylinder

    def reset_corrections(self) -> GeneralizedCylinder:
        """Drop every correction: back to the learned skill."""
        self.kmp.clear_corrections()
        self.cylinder = self.original_cylinder
        self._last_step = None
        return self.cylinder

    def directrix_displacement(self) -> np.ndarray:
        """(n_sections, 3) m: how far the mean has moved from the learned skill, at the current phases."""
        return self.kmp.predict_mean(self.phases) - self.kmp.predict_mean_without_corrections(self.phases)

    def section_velocity(self, phase: float, dt: float) -> np.ndarray:
        """(3,) m/s: velocity of the mean m(phase) during the last :meth:`correct` step of duration ``dt``.

        This is P(phase, s_hat) delta_w / dt (the KMP correction term of that step at a fixed phase), zero
        before any step and after :meth:`reset_corrections`.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise InvalidParameterError(f"dt must be a finite duration > 0 (s), got {dt!r}")
        if self._last_step is None:
            return np.zeros(3)
        s_hat, step = self._last_step
        s = float(np.clip(phase, 0.0, 1.0))
        return (self.kmp.correction_projector(np.array([s]), s_hat)[0] @ step) / dt
