"""Generalized-cylinder constraint rows on the end-effector velocity.

Every row is written in velocity units (m/s) on the end-effector linear velocity pdot = J_p v:

    G_k . pdot - slack <= r_k,   G_k unit (3,), slack >= 0 (m/s, shared by all cylinder rows)

Polytope mode (inscribed n-gon of the section ellipse, conservative; the same rows as
``GeneralizedCylinder.polytope_rows``, normalised), with A_k unit rows of A p <= b:

    r_k = max(gain * (b_k - A_k p), -recovery_speed) + A_k . c_dot

Barrier mode (vector-field inequality, Marinho et al. 2019) on h = chi^2 - y^T S^-1 y >= 0:

    grad_h . (pdot - c_dot) >= -gain * h   ->   G = -grad_h / |grad_h|,
    r = max(gain * h / |grad_h|, -recovery_speed) + G . c_dot

``gain`` (1/s) is the rate at which the end effector may close its distance to the wall: with gain = 1/dt this
is the discrete "p + J_p v dt stays inside" condition; smaller gains slow down before the wall.
``c_dot`` (3,) m/s is the velocity of the section (moving or deforming cylinder); zero by default.
Outside the cylinder (b_k - A_k p < 0) the row asks for motion back inside at ``recovery_speed`` (m/s)
at most, so recovery speed is bounded; the slack keeps the QP feasible when the joint limits (which stay hard)
prevent even that, at a cost (see ``ControllerConfig``). Cap rows (same form): the end cap
t(1) . p <= t(1) . m(1) - cap_margin once the phase is past ``end_cap_phase`` or the point is after the end,
and the start cap -t(0) . p <= -t(0) . m(0) - cap_margin before ``start_cap_phase`` (``cap_margin`` m keeps
the end effector, including tracking overshoot, inside the span).

Moving sections. The section of p changes as p moves along the tangent, and in a curved or narrowing cylinder
that changes the level too; with ``tangent_step`` (m) set, a second locate at p + tangent_step t gives the
rows' tangential slope by a forward difference, so the rows bound the level as a function of p (first order)
rather than with the section held fixed. Without it, motion along the tangent is unconstrained by the section
rows and the level can creep past 1 where the cylinder curves or narrows (measured: up to 1.3 in a 20 s run
on a learned cylinder with a user pushing outward and forward). The probe is discarded when its phase jumps
by more than 0.01: that happens where the sections are wider than the directrix's bend radius, so that the
cylinder folds onto itself and the level is not a smooth function of p (no linearisation is then reliable).
The slope may be reused while p stays within ``slope_reuse_distance`` (m) of where it was probed (the probe
costs a second cylinder query, about 10 us a tick). Default 0: probe every tick. 0.5 mm saved about 8 us a
tick but let the level reach 1.028 in a fold of a learned cylinder, where the slope changes quickly.

``wall_margin`` (level units, default 0) pulls the wall in to level 1 - wall_margin, a buffer for tracking
errors of the real (or simulated) arm.

Inactive rows are padded (G = 0, r = PAD_UPPER) so the row count is fixed at construction.
"""

from __future__ import annotations

import enum
import math
from typing import Any

import numpy as np

from sctqp.errors import InvalidParameterError

PAD_UPPER = 1.0e20  # upper bound of an inactive row (never binding)


class RowMode(enum.Enum):
    """How the cylinder is turned into QP rows."""

    POLYTOPE = "polytope"
    BARRIER = "barrier"


class CylinderRows:
    """Preallocated cylinder rows.

    After :meth:`compute`, ``directions`` (n_rows, 3) and ``upper`` (n_rows,) hold G and r above.
    """

    def __init__(
        self,
        mode: RowMode | str = RowMode.POLYTOPE,
        *,
        n_sides: int = 8,
        gain: float = 50.0,
        recovery_speed: float = 0.05,
        end_cap: bool = True,
        end_cap_phase: float = 0.9,
        start_cap: bool = True,
        start_cap_phase: float = 0.1,
        cap_margin: float = 0.002,
        tangent_step: float | None = 0.0002,
        wall_margin: float = 0.0,
        slope_reuse_distance: float = 0.0,
    ) -> None:
        try:
            self.mode = RowMode(mode)
        except ValueError:
            raise InvalidParameterError(
                f"row mode must be one of {[m.value for m in RowMode]}, got {mode!r}"
            ) from None
        if int(n_sides) != n_sides or n_sides < 3:
            raise InvalidParameterError(f"n_sides must be an integer >= 3, got {n_sides}")
        if not (math.isfinite(gain) and gain > 0.0):
            raise InvalidParameterError(f"gain must be a finite value > 0 (1/s), got {gain}")
        if not (math.isfinite(recovery_speed) and recovery_speed > 0.0):
            raise InvalidParameterError(f"recovery_speed must be > 0 (m/s), got {recovery_speed}")
        if not (0.0 <= end_cap_phase <= 1.0 and 0.0 <= start_cap_phase <= 1.0):
            raise InvalidParameterError(
                f"end_cap_phase and start_cap_phase must be in [0, 1], got {end_cap_phase}, {start_cap_phase}"
            )
        if not (math.isfinite(cap_margin) and cap_margin >= 0.0):
            raise InvalidParameterError(f"cap_margin must be >= 0 (m), got {cap_margin}")
        self.n_sides = int(n_sides)
        self.gain = float(gain)
        self.recovery_speed = float(recovery_speed)
        self.end_cap = bool(end_cap)
        self.end_cap_phase = float(end_cap_phase)
        self.start_cap = bool(start_cap)
        self.start_cap_phase = float(start_cap_phase)
        self.cap_margin = float(cap_margin)
        if tangent_step is not None and not (math.isfinite(tangent_step) and tangent_step > 0.0):
            raise InvalidParameterError(f"tangent_step must be > 0 (m) or None, got {tangent_step}")
        self.tangent_step = None if tangent_step is None else float(tangent_step)
        self.max_phase_jump = 0.01  # per tangent_step: more means the probe crossed a fold of the cylinder
        if not (math.isfinite(slope_reuse_distance) and slope_reuse_distance >= 0.0):
            raise InvalidParameterError(f"slope_reuse_distance must be >= 0 (m), got {slope_reuse_distance}")
        self.reuse_distance_sq = float(slope_reuse_distance) ** 2
        self._slope_cache: tuple[float, float, float, tuple[float, float]] | None = None
        self._slope_cylinder: Any = None
        if not (math.isfinite(wall_margin) and 0.0 <= wall_margin < 1.0):
            raise InvalidParameterError(f"wall_margin must be in [0, 1) (level units), got {wall_margin}")
        self.wall_margin = float(wall_margin)
        self._wall_scale = 1.0 - self.wall_margin
        n_main = self.n_sides if self.mode is RowMode.POLYTOPE else 1
        self.n_main = n_main
        self.n_rows = n_main + (1 if self.end_cap else 0) + (1 if self.start_cap else 0)
        self.directions = np.zeros((self.n_rows, 3))
        self.upper = np.full(self.n_rows, PAD_UPPER)
        self._poly_a = np.zeros((self.n_sides, 3))
        self._norms = np.zeros(self.n_sides)
        self._norms_column = self._norms.reshape(-1, 1)
        self._tmp = np.zeros(self.n_sides)
        self._whitened = np.zeros(2)
        angles = 2.0 * math.pi * np.arange(self.n_sides) / self.n_sides
        self._polygon_normals = np.ascontiguousarray(np.stack([np.cos(angles), np.sin(angles)], axis=1))
        self._cos_half_angle = math.cos(math.pi / self.n_sides)
        self._scaled_normals = self.gain * self._polygon_normals
        self._dz = np.zeros(2)
        self._tmp_column = self._tmp.reshape(-1, 1)
        self._outer = np.zeros((self.n_sides, 3))
        self._probe = np.zeros(3)

    def pad(self) -> None:
        """Make every row inactive."""
        self.directions.fill(0.0)
        self.upper.fill(PAD_UPPER)

    def compute(
        self,
        cylinder: Any,
        query: Any,
        position: np.ndarray,
        section_velocity: np.ndarray | None = None,
    ) -> None:
        """Fill ``directions`` and ``upper`` for the end effector at ``position`` (3,) m.

        cylinder: a GeneralizedCylinder; query: its SectionQuery for ``position``;
        section_velocity: (3,) m/s velocity of the section, or None for a static cylinder.
        """
        gain = self.gain
        v_rec = self.recovery_speed
        px = float(position[0])
        py = float(position[1])
        pz = float(position[2])
        if self.mode is RowMode.POLYTOPE:
            # row k: a_k . W B^T (p - m) <= chi cos(pi / n), a_k the unit 2-D polygon normals; with
            # A = dirs W B^T, z = W y: unit direction A_k / |A_k|, distance (chi cos(pi/n) - a_k . z) / |A_k|
            a_rows = self._poly_a
            np.matmul(self._polygon_normals, query.world_whitening, out=a_rows)
            inv_norms = self._norms
            np.einsum("ij,ij->i", a_rows, a_rows, out=inv_norms)
            np.power(inv_norms, -0.5, out=inv_norms)
            d = self.directions[: self.n_sides]
            np.multiply(a_rows, self._norms_column, out=d)
            np.matmul(query.whitening, query.local, out=self._whitened)
            up = self.upper[: self.n_sides]
            np.matmul(self._scaled_normals, self._whitened, out=self._tmp)  # gain a_k . z
            np.subtract(gain * cylinder.chi * self._wall_scale * self._cos_half_angle, self._tmp, out=up)
            up *= inv_norms
            np.maximum(up, -v_rec, out=up)
            if self.tangent_step is not None:
                dz = self._tangent_derivative(cylinder, query, px, py, pz)
                if dz is not None:
                    # the section moves with p along the tangent: row k's tangential slope a_k . dz/dt / |A_k|
                    self._dz[0] = dz[0]
                    self._dz[1] = dz[1]
                    np.matmul(self._polygon_normals, self._dz, out=self._tmp)
                    self._tmp *= inv_norms
                    np.multiply(self._tmp_column, query.tangent, out=self._outer)
                    d += self._outer
            if section_velocity is not None:
                np.dot(d, section_velocity, out=self._tmp)
                up += self._tmp
        else:
            grad, h = cylinder.barrier_row(query)
            gx, gy, gz = grad.tolist()
            if self._wall_scale != 1.0:  # h for the wall pulled in to level 1 - wall_margin
                h = float(h) - cylinder.chi**2 * (1.0 - self._wall_scale**2)
            if self.tangent_step is not None:
                dz = self._tangent_derivative(cylinder, query, px, py, pz)
                if dz is not None:
                    # d h / d t = -2 z . dz/dt (the section moves with p along the tangent)
                    z1, z2 = self._whitened_of(query)
                    slope = -2.0 * (z1 * dz[0] + z2 * dz[1])
                    tx, ty, tz = query.tangent.tolist()
                    gx += slope * tx
                    gy += slope * ty
                    gz += slope * tz
            gnorm = math.sqrt(gx * gx + gy * gy + gz * gz)
            d = self.directions
            if gnorm < 1e-12 or not math.isfinite(gnorm):
                d[0, 0] = d[0, 1] = d[0, 2] = 0.0
                self.upper[0] = PAD_UPPER
            else:
                inv = 1.0 / gnorm
                d[0, 0] = -gx * inv
                d[0, 1] = -gy * inv
                d[0, 2] = -gz * inv
                r = max(gain * float(h) * inv, -v_rec)
                if section_velocity is not None:
                    r += (
                        d[0, 0] * float(section_velocity[0])
                        + d[0, 1] * float(section_velocity[1])
                        + d[0, 2] * float(section_velocity[2])
                    )
                self.upper[0] = r
        k = self.n_main
        if self.end_cap:
            active = query.region == "after_end" or query.phase >= self.end_cap_phase
            self._cap_row(k, active, cylinder.end_cap_row, query, px, py, pz, section_velocity)
            k += 1
        if self.start_cap:
            active = query.region == "before_start" or query.phase <= self.start_cap_phase
            self._cap_row(k, active, cylinder.start_cap_row, query, px, py, pz, section_velocity)

    @staticmethod
    def _whitened_of(query: Any) -> tuple[float, float]:
        (w00, w01), (w10, w11) = query.whitening.tolist()
        y0, y1 = query.local.tolist()
        return w00 * y0 + w01 * y1, w10 * y0 + w11 * y1

    def _tangent_derivative(
        self, cylinder: Any, query: Any, px: float, py: float, pz: float
    ) -> tuple[float, float] | None:
        """d z / d t (2,): whitened section coordinates' change per metre along the tangent, by a forward
        difference over ``tangent_step`` (one extra locate); None at the ends of the span."""
        if query.region != "inside_span":
            return None
        cache = self._slope_cache
        if cache is not None and cylinder is self._slope_cylinder:
            cx, cy, cz, slope = cache
            dx, dy, dz = px - cx, py - cy, pz - cz
            if dx * dx + dy * dy + dz * dz < self.reuse_distance_sq:
                return slope
        self._slope_cache = None
        self._slope_cylinder = cylinder
        step = self.tangent_step
        tx, ty, tz = query.tangent.tolist()
        probe = self._probe
        probe[0] = px + step * tx
        probe[1] = py + step * ty
        probe[2] = pz + step * tz
        ahead = cylinder.locate(probe, query.phase)
        if ahead.region != "inside_span" or abs(ahead.phase - query.phase) > self.max_phase_jump:
            return (
                None  # the end of the span, or a fold of the cylinder (sections wider than the bend radius)
            )
        a0, a1 = self._whitened_of(ahead)
        b0, b1 = self._whitened_of(query)
        inv = 1.0 / step
        d0 = (a0 - b0) * inv
        d1 = (a1 - b1) * inv
        if not (math.isfinite(d0) and math.isfinite(d1)):
            return None
        self._slope_cache = (px, py, pz, (d0, d1))
        return d0, d1

    def forget(self) -> None:
        """Drop the cached tangential slope (call when the cylinder is replaced or deformed)."""
        self._slope_cache = None
        self._slope_cylinder = None

    def _cap_row(
        self,
        k: int,
        active: bool,
        row_function: Any,
        query: Any,
        px: float,
        py: float,
        pz: float,
        section_velocity: np.ndarray | None,
    ) -> None:
        d = self.directions
        if not active:
            d[k, 0] = d[k, 1] = d[k, 2] = 0.0
            self.upper[k] = PAD_UPPER
            return
        a, b = row_function(query)
        ax = float(a[0])
        ay = float(a[1])
        az = float(a[2])
        an = math.sqrt(ax * ax + ay * ay + az * az)
        if an < 1e-12 or not math.isfinite(an):
            d[k, 0] = d[k, 1] = d[k, 2] = 0.0
            self.upper[k] = PAD_UPPER
            return
        inv = 1.0 / an
        d[k, 0] = ax * inv
        d[k, 1] = ay * inv
        d[k, 2] = az * inv
        dist = (float(b) - ax * px - ay * py - az * pz) * inv - self.cap_margin
        r = max(self.gain * dist, -self.recovery_speed)
        if section_velocity is not None:
            r += (
                d[k, 0] * float(section_velocity[0])
                + d[k, 1] * float(section_velocity[1])
                + d[k, 2] * float(section_velocity[2])
            )
        self.upper[k] = r
