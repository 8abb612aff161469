"""The KMP's correction API (paper eq. (2) and the arc-length bump) and the correction speed's normalisation.

:class:`CorrectionMethods` is a base class of :class:`~sctqp.learning.kmp.KMP`: its methods work on the KMP's
factored mean system and its :class:`~sctqp.learning.corrections.Corrections`. The gain
alpha = correction_speed / max_{s in [l, 1 - l]} ||P(s, s)||_2 is computed on first use
(:func:`correction_normalisation`), from the factor the KMP was built with.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from sctqp.errors import CorrectionStateError, InvalidParameterError
from sctqp.learning.checks import positive_number, real_array, real_number, unit_phase
from sctqp.learning.corrections import (
    CORRECTION_METHODS,
    BumpProfile,
    Corrections,
    arc_length_profile,
    limit_command,
)
from sctqp.learning.kmp_parameters import DEFAULT_CORRECTION_WIDTH, MAX_CORRECTION_DT, query_phases
from sctqp.learning.lazy import Lazy
from sctqp.learning.system import FactoredSystem, kernel_blocks_transposed, squared_exponential

#: Phases on which the arc length of the mean is sampled for an "arc_bump" correction.
_ARC_GRID = 1001

_NORMALISATION_GRID = 201


def projector_diagonal(system: FactoredSystem, points: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """P(s, s) = I - |L^-1 k*^T|^2 (Q, D, D) of the mean ``system`` on the reference phases ``points`` (N,)
    for phases (Q,): one triangular solve."""
    d = system.dim
    kq = squared_exponential(phases, points, system.length_scale)
    v = scipy.linalg.solve_triangular(
        system.factor, kernel_blocks_transposed(kq, d), lower=True, check_finite=False
    ).reshape(-1, phases.shape[0], d)
    out = np.eye(d)[None] - np.matmul(v.transpose(1, 2, 0), v.transpose(1, 0, 2))
    return 0.5 * (out + out.transpose(0, 2, 1))


def correction_normalisation(
    system: FactoredSystem, points: np.ndarray, correction_speed: float
) -> tuple[float, float]:
    """(max_{s in [l, 1 - l]} ||P(s, s)||_2, correction_speed / that) on a grid of 201 phases (the middle one
    if the interval is empty). Raises InvalidParameterError when the projector vanishes there."""
    length_scale = system.length_scale
    grid = np.linspace(0.0, 1.0, _NORMALISATION_GRID)
    interior = grid[(grid >= length_scale) & (grid <= 1.0 - length_scale)]
    grid = interior if interior.size else np.array([0.5])
    norm_max = float(np.linalg.eigvalsh(projector_diagonal(system, points, grid))[:, -1].max())
    if not (math.isfinite(norm_max) and norm_max > 0.0):
        raise InvalidParameterError(
            "the correction projector vanishes on the interior phases: the reference leaves no freedom "
            "to correct (check the covariances and the regularization)"
        )
    return norm_max, correction_speed / norm_max


class CorrectionMethods:
    """Null-space corrections of a KMP's mean (the KMP supplies the attributes declared here)."""

    dim: int
    length_scale: float
    correction_speed: float
    _phases: np.ndarray
    _eye: np.ndarray
    _mean_system: FactoredSystem
    _corrections: Corrections
    _normalisation: Lazy[tuple[float, float]]
    predict_mean: Callable[[ArrayLike], np.ndarray]

    @property
    def n_points(self) -> int:
        return int(self._phases.shape[0])

    @property
    def projector_norm_max(self) -> float:
        """max ||P(s, s)||_2 over the interior phases [l, 1 - l], on the factor the KMP was built with."""
        return self._normalisation.get()[0]

    @property
    def correction_gain(self) -> float:
        """alpha = correction_speed / :attr:`projector_norm_max` (m/s per unit command, eq. 2)."""
        return self._normalisation.get()[1]

    def _projector_columns(self, s_hat: float) -> np.ndarray:
        """(K + lambda Sigma)^-1 K_hat as (N, D, D): one solve, D right-hand sides, on the cached factor."""
        k_hat = squared_exponential(self._phases, [s_hat], self.length_scale)[:, 0]
        rhs = kernel_blocks_transposed(k_hat[None, :], self.dim)  # (ND, D)
        return self._mean_system.solve(rhs).reshape(self.n_points, self.dim, self.dim)

    def _bump_columns(self, profile: BumpProfile) -> np.ndarray:
        """(K + lambda Sigma)^-1 (b kron I_D) G^-1 as (N, D, D), negated (the weight shift is subtracted),
        with b = profile(s_n), G = k(s_hat) (K + lambda Sigma)^-1 (b kron I_D): m(s_hat) moves by w."""
        b = profile(self._phases)
        rhs = np.zeros((self.n_points, self.dim, self.dim))
        rhs[:, self._eye.astype(bool)] = b[:, None]
        solved = self._mean_system.solve(rhs.reshape(-1, self.dim)).reshape(self.n_points, self.dim, self.dim)
        k_hat = squared_exponential([profile.phase], self._phases, self.length_scale)[0]
        response = np.einsum("n,nij->ij", k_hat, solved)
        return -(solved @ np.linalg.inv(response))

    def correction_columns(self, phase: float, method: str, profile: BumpProfile | None) -> np.ndarray:
        """(N, D, D): how a correction of ``method`` at ``phase`` (with its arc-length ``profile`` for
        "arc_bump") shifts the mean's weights per unit of its amount (what a skill file's loader rebuilds)."""
        if method == "paper_eq2":
            return self._projector_columns(phase)
        assert profile is not None
        return self._bump_columns(profile)

    def correction_response(self, phases: ArrayLike, index: int | None = None) -> np.ndarray:
        """(Q, D, D): d m(s*) / d w_c for phases (Q,) and correction ``index`` (default: the active one).

        P(s*, s_hat) for "paper_eq2"; k* (K + lambda Sigma)^-1 (b kron I) G^-1 for "arc_bump".
        """
        c = self._corrections
        which = c.active if index is None else index
        if which is None or not isinstance(which, (int, np.integer)) or not 0 <= which < len(c):
            raise InvalidParameterError(f"index must name one of the {len(c)} corrections, got {index!r}")
        if c.methods[which] == "paper_eq2":
            return self.correction_projector(phases, float(c.phases[which]))
        s = query_phases(phases)
        kq = squared_exponential(s, self._phases, self.length_scale)
        n, d = self.n_points, self.dim
        return -(kq @ c.columns[which].reshape(n, d * d)).reshape(-1, d, d)

    def correction_method(self, index: int) -> str:
        """The method ("paper_eq2" or "arc_bump") of correction ``index``."""
        return self._corrections.methods[index]

    def correction_projector(self, phases: ArrayLike, s_hat: float) -> np.ndarray:
        """P(s*, s_hat) (Q, D, D) for phases (Q,): k(s*, s_hat) I - k* (K + lambda Sigma)^-1 K_hat."""
        s = query_phases(phases)
        hat = unit_phase(s_hat, "s_hat")
        solved = self._projector_columns(hat)
        kq = squared_exponential(s, self._phases, self.length_scale)
        n, d = self.n_points, self.dim
        projected = (kq @ solved.reshape(n, d * d)).reshape(-1, d, d)
        return (
            squared_exponential(s, [hat], self.length_scale)[:, 0, None, None] * self._eye[None] - projected
        )

    @property
    def corrections(self) -> list[tuple[float, np.ndarray]]:
        """(phase s_hat, accumulated w_c (D,) in m) for every correction, in the order they were started."""
        c = self._corrections
        return [(float(p), a.copy()) for p, a in zip(c.phases, c.amounts, strict=True)]

    @property
    def active_correction(self) -> int | None:
        return self._corrections.active

    def start_correction(
        self, phase: float, *, method: str = "paper_eq2", width: float = DEFAULT_CORRECTION_WIDTH
    ) -> int:
        """Start a correction at s_hat = ``phase`` in [0, 1]; later commands accumulate into it. Returns its
        index.

        ``method``: "paper_eq2" (eq. 2, its width set by the kernel l) or "arc_bump" (a shift of the reference
        means by a raised cosine in arc length of full width at half maximum ``width`` m, in
        (0, 10] m). Cost: one solve with D right-hand sides on the cached factor.
        """
        s_hat = unit_phase(phase, "correction phase")
        if method not in CORRECTION_METHODS:
            raise InvalidParameterError(f"method must be one of {CORRECTION_METHODS}, got {method!r}")
        fwhm = positive_number(width, "width", maximum=10.0, unit="m")
        if method == "paper_eq2":
            return self._corrections.start(s_hat, self._projector_columns(s_hat))
        grid = np.linspace(0.0, 1.0, _ARC_GRID)
        profile = arc_length_profile(grid, self.predict_mean(grid), s_hat, fwhm)
        return self._corrections.start(s_hat, self._bump_columns(profile), method, profile)

    def end_correction(self) -> None:
        """Stop accumulating into the active correction (it stays applied)."""
        self._corrections.end()

    def apply_correction_command(self, command: ArrayLike, dt: float) -> None:
        """Accumulate alpha * u * dt into the active correction (alpha = correction_gain for eq. 2,
        correction_speed for "arc_bump": the mean at s_hat then moves at correction_speed m/s).

        ``command`` (D,) real numbers, clipped to [-1, 1] per axis and then scaled to norm <= 1 (the tick's
        input rule); ``dt`` in [0, MAX_CORRECTION_DT] s. A rejected call changes nothing.
        """
        if self._corrections.active is None:
            raise CorrectionStateError(
                "no active correction: call start_correction(phase) before sending commands"
            )
        u = real_array(command, "correction command", shape=(self.dim,), copy=False)
        step = real_number(dt, "dt")
        if not 0.0 <= step <= MAX_CORRECTION_DT:
            raise InvalidParameterError(
                f"dt must be a finite number in [0, {MAX_CORRECTION_DT:g}] (s), got {dt!r}"
            )
        u = limit_command(u)
        bump = self._corrections.methods[self._corrections.active] == "arc_bump"
        gain = self.correction_speed if bump else self.correction_gain
        self._corrections.accumulate((gain * step) * u)

    def corrections_snapshot(self) -> Corrections:
        """A copy of the corrections' state, for :meth:`restore_corrections`."""
        return self._corrections.copy()

    def restore_corrections(self, snapshot: Corrections) -> None:
        """Return to a state taken by :meth:`corrections_snapshot` on this KMP (same reference points)."""
        if not isinstance(snapshot, Corrections) or snapshot.weight_shift.shape != (self.n_points, self.dim):
            raise InvalidParameterError(
                "snapshot must be a Corrections taken by corrections_snapshot() on this KMP since its last "
                "via-point"
            )
        self._corrections = snapshot.copy()

    def clear_corrections(self) -> None:
        """Remove every correction: the mean is eq. (1) again."""
        self._corrections = Corrections(self.n_points, self.dim)
