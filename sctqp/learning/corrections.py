"""The corrections of a KMP's mean as one object: paper eq. (2) and the arc-length bump.

- ``"paper_eq2"``: m(s*) = k* (K + lambda Sigma)^-1 mu + sum_c P(s*, s_hat_c) w_c, with
  P(s*, s_hat) = k(s*, s_hat) I_D - k* (K + lambda Sigma)^-1 K_hat and K_hat = [k(s_n, s_hat)] kron I_D.
  The term -k* (K + lambda Sigma)^-1 K_hat w_c is folded into the mean's weights (``weight_shift``), the
  term k(s*, s_hat) w_c is added at prediction (``kernel_mask`` = 1).
- ``"arc_bump"``: the reference means are shifted, mu_n + b_c(s_n) G_c^-1 w_c, by a raised-cosine bump b_c
  in arc length of the mean (full width at half maximum ``width`` m) centred at s_hat_c, G_c the (D, D)
  response of that shift at s_hat_c (so m(s_hat_c) moves by exactly w_c); only the weights change
  (``kernel_mask`` = 0), the covariance is untouched. Why:
  docs/decisions/0044-two-correction-methods.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Names of the correction methods.
CORRECTION_METHODS = ("paper_eq2", "arc_bump")


@dataclass(frozen=True)
class BumpProfile:
    """A raised-cosine bump in arc length: arc (G,) m of the mean on the phases grid (G,) at the start of
    the correction, the centre's phase and arc length ``centre`` m, the full width at half maximum ``width``
    m."""

    grid: np.ndarray
    arc: np.ndarray
    phase: float
    centre: float
    width: float

    def __call__(self, phases: np.ndarray) -> np.ndarray:
        """Bump values (Q,) in [0, 1] at phases (Q,): 0.5 (1 + cos(pi x / width)) for |x| < width, else 0."""
        x = (np.interp(phases, self.grid, self.arc) - self.centre) / self.width
        return np.where(np.abs(x) < 1.0, 0.5 * (1.0 + np.cos(np.pi * np.clip(x, -1.0, 1.0))), 0.0)


def arc_length_profile(grid: np.ndarray, means: np.ndarray, centre_phase: float, width: float) -> BumpProfile:
    """The bump of ``width`` m centred at ``centre_phase`` on the mean (G, D) sampled at phases ``grid``
    (G,)."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(means, axis=0), axis=1))])
    return BumpProfile(
        grid.copy(), arc, float(centre_phase), float(np.interp(centre_phase, grid, arc)), float(width)
    )


class Corrections:
    """Phases s_hat_c (C,), methods (C,), bump profiles (None for eq. 2), weight columns (C, N, D, D) (block n
    holds rows n D .. n D + D - 1), accumulated w_c (C, D) m, kernel_mask (C,) (1: eq. 2 adds
    k(s*, s_hat) w_c), the active index, and the weight shift sum_c columns_c w_c (N, D) subtracted from the
    mean's weights. Every mutation keeps these consistent."""

    def __init__(self, n_points: int, dim: int):
        self.dim = dim
        self.phases = np.empty(0)
        self.amounts = np.empty((0, dim))
        self.kernel_mask = np.empty(0)
        self.methods: list[str] = []
        self.profiles: list[BumpProfile | None] = []
        self.columns: list[np.ndarray] = []
        self.active: int | None = None
        self.weight_shift = np.zeros((n_points, dim))

    def __len__(self) -> int:
        return len(self.columns)

    def kernel_amounts(self) -> np.ndarray:
        """(C, D) the w_c that enter through k(s*, s_hat_c) (eq. 2 only; zero rows for bumps)."""
        return self.amounts * self.kernel_mask[:, None]

    def start(
        self, phase: float, columns: np.ndarray, method: str = "paper_eq2", profile: BumpProfile | None = None
    ) -> int:
        """Append a correction at ``phase`` with weight columns (N, D, D); it becomes the active one."""
        self.phases = np.append(self.phases, phase)
        self.amounts = np.concatenate([self.amounts, np.zeros((1, self.dim))], axis=0)
        self.kernel_mask = np.append(self.kernel_mask, 1.0 if method == "paper_eq2" else 0.0)
        self.methods.append(method)
        self.profiles.append(profile)
        self.columns.append(columns)
        self.active = len(self.columns) - 1
        return self.active

    def accumulate(self, delta: np.ndarray) -> None:
        """Add ``delta`` (D,) m to the active correction's w_c (the caller checks there is one)."""
        assert self.active is not None
        self.amounts[self.active] += delta
        self.weight_shift += self.columns[self.active] @ delta

    def end(self) -> None:
        self.active = None

    def reprojected(
        self, columns_at: Callable[[float, str, BumpProfile | None], np.ndarray], n_points: int
    ) -> Corrections:
        """The same corrections (phases, methods, amounts, active) with columns recomputed by
        ``columns_at(phase, method, profile)`` (after a via-point changed the factor or the points)."""
        out = self.copy()
        out.columns = [
            columns_at(float(p), m, b)
            for p, m, b in zip(self.phases, self.methods, self.profiles, strict=True)
        ]
        out.weight_shift = np.zeros((n_points, self.dim))
        for columns, amount in zip(out.columns, out.amounts, strict=True):
            out.weight_shift += columns @ amount
        return out

    def copy(self) -> Corrections:
        """An independent copy (the columns are never modified in place, so they are shared)."""
        out = Corrections(self.weight_shift.shape[0], self.dim)
        out.phases = self.phases.copy()
        out.amounts = self.amounts.copy()
        out.kernel_mask = self.kernel_mask.copy()
        out.methods = list(self.methods)
        out.profiles = list(self.profiles)
        out.columns = list(self.columns)
        out.active = self.active
        out.weight_shift = self.weight_shift.copy()
        return out


def limit_command(command: np.ndarray) -> np.ndarray:
    """A finite command (D,) clipped to [-1, 1] per axis, then scaled down to Euclidean norm <= 1 (the rule
    of the tick's input mapping)."""
    u = np.clip(command, -1.0, 1.0)
    norm = float(np.linalg.norm(u))
    return u / norm if norm > 1.0 else u
