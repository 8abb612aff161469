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
that changes the level too; with ``tangent_step`` set, the rows get their tangential slope, so they bound the
level as a function of p (first order) rather than with the section held fixed. Without it, motion along the
tangent is unconstrained by the section rows and the level can creep past 1 where the cylinder curves or
narrows (measured: up to 1.3 in a 20 s run on a learned cylinder with a user pushing outward and forward).

The slope (``slope="analytic"``, default) is d z / d t, the change of the whitened section coordinates
z = L(s) (p - m(s)), L = W B^T, per metre of motion along the tangent, by implicit differentiation of the
section condition f(p, s) = (p - m(s)) . t~(s) = 0 on the located segment [i, i + 1] with L, m and the
unnormalised tangent t~ linear in the interpolation weight u (per-segment differences of the cylinder's public
arrays ``centers``, ``tangents``, ``bases``, ``whitenings``, cached per cylinder):

    du/dt = |t~| / (|t~| (dm . t) - (p - m) . dt~),   dz/dt = (dL (p - m) - L dm) du/dt

(dm, dt~, dL: differences of section i + 1 and i). ``slope="difference"`` instead locates p + tangent_step t
(one extra cylinder query, about 10 us a tick) and takes the forward difference; both agree to first order in
the segment length (tested). The slope is discarded where the section does not move smoothly with p: where
du/dt <= 0 or the phase would move faster than ``max_phase_jump`` per ``tangent_step`` (0.01 per 0.2 mm: the
sections are wider than the directrix's bend radius, the cylinder folds onto itself and the level is not a
smooth function of p, so no linearisation is reliable), and outside the span. The slope may be reused while p
stays within ``slope_reuse_distance`` (m) of where it was computed (default 0: every tick; 0.5 mm let the
level reach 1.028 in a fold of a learned cylinder, where the slope changes quickly).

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
SLOPE_METHODS = ("analytic", "difference")  # how the rows' tangential slope is obtained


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
        slope: str = "analytic",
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
        if slope not in SLOPE_METHODS:
            raise InvalidParameterError(f"slope must be one of {list(SLOPE_METHODS)}, got {slope!r}")
        self.slope = slope
        self._segment_cylinder: Any = None  # the cylinder whose per-section data are cached
        self._segment_rows: list[list[float] | None] = []
        self._cap_cylinder: Any = None  # the cylinder whose (constant) cap planes are cached
        self._caps: list[tuple[float, float, float, float] | None] = [None, None]
        self._cap_padded = [False, False]  # cap row written as padding on the last tick (end, start)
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
        angles = 2.0 * math.pi * np.arange(self.n_sides) / self.n_sides
        cos, sin = np.cos(angles), np.sin(angles)
        self._polygon_normals = np.ascontiguousarray(np.stack([cos, sin], axis=1))  # (n, 2) unit a_k
        # |a_k^T L|^2 = (cos^2, 2 cos sin, sin^2) . (r1.r1, r1.r2, r2.r2) for L = [r1; r2]
        self._gram_weights = np.ascontiguousarray(np.stack([cos * cos, 2.0 * cos * sin, sin * sin], axis=1))
        self._cos_half_angle = math.cos(math.pi / self.n_sides)
        # [-gain a_k, gain chi cos(pi/n) (1 - wall_margin)] @ [z1, z2, 1]: the rows' distances times gain
        self._affine = np.zeros((self.n_sides, 3))
        self._affine[:, :2] = -self.gain * self._polygon_normals
        self._affine_chi: float | None = None  # the chi the constant column was computed for
        self._gram = np.zeros(3)
        self._whitened = np.array([0.0, 0.0, 1.0])
        self._sloped = np.zeros((2, 3))  # L + (dz/dt) t^T: the rows' directions before normalisation
        self._sloped_flat = self._sloped.reshape(-1)
        self._inv_norms = np.zeros(self.n_sides)
        self._inv_norms_column = self._inv_norms.reshape(-1, 1)
        self._raw = np.zeros((self.n_sides, 3))
        self._tmp = np.zeros(self.n_sides)
        self._probe = np.zeros(3)

    def pad(self) -> None:
        """Make every row inactive."""
        self.directions.fill(0.0)
        self.upper.fill(PAD_UPPER)
        self._cap_padded = [False, False]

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
            # row k: a_k . L (p - m) <= chi cos(pi / n), a_k the unit 2-D polygon normals, L = W B^T (2, 3),
            # z = L (p - m): unit direction a_k L / |a_k L| (plus the tangential slope), distance
            # (chi cos(pi/n) - a_k . z) / |a_k L|
            (r1x, r1y, r1z), (r2x, r2y, r2z) = query.world_whitening.tolist()
            mx, my, mz = query.center.tolist()
            dx, dy, dz = px - mx, py - my, pz - mz
            z1 = r1x * dx + r1y * dy + r1z * dz
            z2 = r2x * dx + r2y * dy + r2z * dz
            gram = self._gram
            gram[0] = r1x * r1x + r1y * r1y + r1z * r1z
            gram[1] = r1x * r2x + r1y * r2y + r1z * r2z
            gram[2] = r2x * r2x + r2y * r2y + r2z * r2z
            inv_norms = self._inv_norms
            np.matmul(self._gram_weights, gram, out=inv_norms)
            np.power(inv_norms, -0.5, out=inv_norms)
            slope = None
            if self.tangent_step is not None:
                slope = self._tangent_derivative(cylinder, query, px, py, pz)
            sloped = self._sloped_flat
            if slope is None:
                sloped[0] = r1x
                sloped[1] = r1y
                sloped[2] = r1z
                sloped[3] = r2x
                sloped[4] = r2y
                sloped[5] = r2z
            else:
                # the section moves with p along the tangent: row k gains a_k . dz/dt / |a_k L| along t
                s1, s2 = slope
                tx, ty, tz = query.tangent.tolist()
                sloped[0] = r1x + s1 * tx
                sloped[1] = r1y + s1 * ty
                sloped[2] = r1z + s1 * tz
                sloped[3] = r2x + s2 * tx
                sloped[4] = r2y + s2 * ty
                sloped[5] = r2z + s2 * tz
            d = self.directions[: self.n_sides]
            np.matmul(self._polygon_normals, self._sloped, out=self._raw)
            np.multiply(self._raw, self._inv_norms_column, out=d)
            chi = cylinder.chi
            if chi != self._affine_chi:  # the constant column: gain chi (1 - wall_margin) cos(pi / n)
                self._affine[:, 2] = gain * chi * self._wall_scale * self._cos_half_angle
                self._affine_chi = chi
            whitened = self._whitened
            whitened[0] = z1
            whitened[1] = z2
            up = self.upper[: self.n_sides]
            np.matmul(self._affine, whitened, out=up)  # gain (chi cos(pi/n) - a_k . z)
            up *= inv_norms
            np.maximum(up, -v_rec, out=up)
            if section_velocity is not None:
                np.matmul(d, section_velocity, out=self._tmp)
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
            self._cap_row(k, 0, active, cylinder, cylinder.end_cap_row, query, px, py, pz, section_velocity)
            k += 1
        if self.start_cap:
            active = query.region == "before_start" or query.phase <= self.start_cap_phase
            self._cap_row(k, 1, active, cylinder, cylinder.start_cap_row, query, px, py, pz, section_velocity)

    @staticmethod
    def _whitened_of(query: Any) -> tuple[float, float]:
        (w00, w01), (w10, w11) = query.whitening.tolist()
        y0, y1 = query.local.tolist()
        return w00 * y0 + w01 * y1, w10 * y0 + w11 * y1

    def _tangent_derivative(
        self, cylinder: Any, query: Any, px: float, py: float, pz: float
    ) -> tuple[float, float] | None:
        """d z / d t (2,): whitened section coordinates' change per metre along the tangent (see the module
        docstring); None outside the span or where the section does not move smoothly with p."""
        if query.region != "inside_span":
            return None
        reuse = self.reuse_distance_sq > 0.0
        if reuse:
            cache = self._slope_cache
            if cache is not None and cylinder is self._slope_cylinder:
                cx, cy, cz, slope = cache
                dx, dy, dz = px - cx, py - cy, pz - cz
                if dx * dx + dy * dy + dz * dz < self.reuse_distance_sq:
                    return slope
            self._slope_cache = None
            self._slope_cylinder = cylinder
        if self.slope == "analytic":
            slope = self._analytic_slope(cylinder, query, px, py, pz)
        else:
            slope = self._difference_slope(cylinder, query, px, py, pz)
        if reuse and slope is not None:
            self._slope_cache = (px, py, pz, slope)
        return slope

    def _segment_row(self, cylinder: Any, i: int) -> list[float]:
        """Section i as Python floats: L = W B^T (6, row-major), centre (3), tangent (3), phase (1).

        Computed lazily for the sections a tick touches and cached per cylinder, so that a cylinder swapped
        in every tick (a correction in progress) costs two sections, not the whole grid."""
        if cylinder is not self._segment_cylinder:
            self._segment_rows = [None] * int(cylinder.n_sections)
            self._segment_cylinder = cylinder
        row = self._segment_rows[i]
        if row is None:
            (w11, w12), (w21, w22) = cylinder.whitenings[i].tolist()
            (e1x, e2x), (e1y, e2y), (e1z, e2z) = cylinder.bases[i].tolist()
            row = [
                w11 * e1x + w12 * e2x,
                w11 * e1y + w12 * e2y,
                w11 * e1z + w12 * e2z,
                w21 * e1x + w22 * e2x,
                w21 * e1y + w22 * e2y,
                w21 * e1z + w22 * e2z,
                *cylinder.centers[i].tolist(),
                *cylinder.tangents[i].tolist(),
                float(cylinder.phases[i]),
            ]
            self._segment_rows[i] = row
        return row

    def _analytic_slope(
        self, cylinder: Any, query: Any, px: float, py: float, pz: float
    ) -> tuple[float, float] | None:
        i = int(query.index)
        u = float(query.weight)
        if u >= 1.0 - 1e-9 and i + 2 < cylinder.n_sections:
            i, u = i + 1, 0.0  # on section i + 1 itself: the slope ahead (motion along +t) is segment i + 1's
        if i < 0 or i + 1 >= cylinder.n_sections:
            return None
        a = self._segment_row(cylinder, i)
        b = self._segment_row(cylinder, i + 1)
        v = 1.0 - u
        (l11, l12, l13), (l21, l22, l23) = query.world_whitening.tolist()
        mx, my, mz = query.center.tolist()
        tx, ty, tz = query.tangent.tolist()
        ox, oy, oz = px - mx, py - my, pz - mz  # p - m
        gx, gy, gz = b[6] - a[6], b[7] - a[7], b[8] - a[8]  # dm / du
        hx, hy, hz = b[9] - a[9], b[10] - a[10], b[11] - a[11]  # dt~ / du
        wx, wy, wz = v * a[9] + u * b[9], v * a[10] + u * b[10], v * a[11] + u * b[11]  # t~(u)
        t_norm = math.sqrt(wx * wx + wy * wy + wz * wz)
        denominator = t_norm * (gx * tx + gy * ty + gz * tz) - (ox * hx + oy * hy + oz * hz)
        if not denominator > 0.0:  # f does not decrease through the section: a fold, or degenerate
            return None
        du_dt = t_norm / denominator
        if abs(du_dt * (b[12] - a[12])) * self.tangent_step > self.max_phase_jump:  # type: ignore[operator]
            return None  # the phase would jump: sections wider than the bend radius (a fold)
        dz1 = (b[0] - a[0]) * ox + (b[1] - a[1]) * oy + (b[2] - a[2]) * oz - (l11 * gx + l12 * gy + l13 * gz)
        dz2 = (b[3] - a[3]) * ox + (b[4] - a[4]) * oy + (b[5] - a[5]) * oz - (l21 * gx + l22 * gy + l23 * gz)
        d0 = dz1 * du_dt
        d1 = dz2 * du_dt
        if not (math.isfinite(d0) and math.isfinite(d1)):
            return None
        return d0, d1

    def _difference_slope(
        self, cylinder: Any, query: Any, px: float, py: float, pz: float
    ) -> tuple[float, float] | None:
        step = self.tangent_step
        assert step is not None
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
        return d0, d1

    def forget(self) -> None:
        """Drop the cached slope, segment differences and cap planes (call when the cylinder is replaced or
        deformed; a new cylinder object is detected by identity anyway)."""
        self._slope_cache = None
        self._slope_cylinder = None
        self._segment_cylinder = None
        self._cap_cylinder = None
        self._cap_padded = [False, False]

    def _cap_row(
        self,
        k: int,
        which: int,
        active: bool,
        cylinder: Any,
        row_function: Any,
        query: Any,
        px: float,
        py: float,
        pz: float,
        section_velocity: np.ndarray | None,
    ) -> None:
        """Row k for the cap plane ``which`` (0 end, 1 start); the plane a . p <= b of a cylinder is constant
        (the span's end planes), so its unit normal and offset are cached per cylinder."""
        d = self.directions
        if not active:
            if self._cap_padded[which]:
                return  # padded on the last tick already (pad() and forget() clear this)
            d[k, 0] = d[k, 1] = d[k, 2] = 0.0
            self.upper[k] = PAD_UPPER
            self._cap_padded[which] = True
            return
        self._cap_padded[which] = False
        if cylinder is not self._cap_cylinder:
            self._cap_cylinder = cylinder
            self._caps = [None, None]
        plane = self._caps[which]
        if plane is None:
            a, b = row_function(query)
            ax, ay, az = (float(v) for v in np.asarray(a, dtype=np.float64).reshape(3))
            an = math.sqrt(ax * ax + ay * ay + az * az)
            if an < 1e-12 or not math.isfinite(an) or not math.isfinite(float(b)):
                d[k, 0] = d[k, 1] = d[k, 2] = 0.0
                self.upper[k] = PAD_UPPER
                return
            inv = 1.0 / an
            plane = self._caps[which] = (ax * inv, ay * inv, az * inv, float(b) * inv)
        ux, uy, uz, offset = plane
        d[k] = plane[:3]
        dist = offset - ux * px - uy * py - uz * pz - self.cap_margin
        r = max(self.gain * dist, -self.recovery_speed)
        if section_velocity is not None:
            vx, vy, vz = section_velocity.tolist()
            r += ux * vx + uy * vy + uz * vz
        self.upper[k] = r
