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
    """A KMP and its generalized cylinder on a fixed grid of ``n_sections`` phases in [0, 1].

    Args:
        kmp: the learned movement primitive (position output, D = 3).
        n_sections: number of cylinder sections (>= 2).
        confidence: 2-D confidence level of the section ellipses, in (0, 1).
        name: a label for plots and logs.

    Attributes:
        cylinder: the current cylinder (adapted by corrections).
        original_cylinder: the cylinder of the unadapted KMP.
        phases: (n_sections,) the section phases.
    """

    def __init__(self, kmp: KMP, *, n_sections: int = 200, confidence: float = 0.95, name: str = "skill"):
        if kmp.dim != 3:
            raise InvalidParameterError(f"a skill needs a KMP with 3-D position output, got D = {kmp.dim}")
        if not (isinstance(n_sections, int) and n_sections >= 2):
            raise InvalidParameterError(f"n_sections must be an integer >= 2, got {n_sections!r}")
        self.kmp = kmp
        self.name = name
        self.confidence = float(confidence)
        self.phases = np.linspace(0.0, 1.0, n_sections)
        # the covariance profile never changes under corrections: predict it once
        self._covariances = kmp.predict_covariance(self.phases)
        self.cylinder = self._build_cylinder()
        self.original_cylinder = self.cylinder
        self._previous_centers = self.cylinder.centers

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

    def _build_cylinder(self) -> GeneralizedCylinder:
        mean = self.kmp.predict_mean(self.phases)
        tangents = self.kmp.predict_mean_derivative(self.phases)
        return GeneralizedCylinder.from_trajectory(
            self.phases, mean, self._covariances, confidence=self.confidence, tangents=tangents
        )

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
        self._previous_centers = self.cylinder.centers
        self.kmp.apply_correction_command(command, dt)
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
        self._previous_centers = self.cylinder.centers
        return self.cylinder

    def directrix_displacement(self) -> np.ndarray:
        """(n_sections, 3) m: how far every section centre has moved from the learned skill."""
        return self.cylinder.centers - self.original_cylinder.centers

    def section_velocity(self, phase: float, dt: float) -> np.ndarray:
        """(3,) m/s: the velocity of the section centre at ``phase`` during the last :meth:`correct` step."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise InvalidParameterError(f"dt must be a finite duration > 0 (s), got {dt!r}")
        moved = self.cylinder.centers - self._previous_centers
        index = float(np.clip(phase, 0.0, 1.0)) * (len(self.phases) - 1)
        low = min(int(index), len(self.phases) - 2)
        weight = index - low
        return ((1.0 - weight) * moved[low] + weight * moved[low + 1]) / dt
