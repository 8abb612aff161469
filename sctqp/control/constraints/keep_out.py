"""Keep-out rows for known obstacles: an axis-aligned box, inflated by a margin, that the end effector must
not enter (a :class:`~sctqp.control.constraints.block.ConstraintBlock`, plugged in with
``SharedController(..., extra_blocks=[BoxKeepOut(...)])``).

One hard row per box, a velocity damper on the distance d >= 0 from the end-effector point p to the inflated
box: with n the outward unit normal of the separating plane through the box's closest point (the face normal
in a face region, the direction from the closest edge or corner point otherwise),

    -n . J_p v <= gain max(d - standoff, 0)  (d approaches ``standoff`` > 0 exponentially, never 0),

inactive (zero row, ``PAD_UPPER``) beyond ``activation_distance``. Inside the inflated box (d < 0, a start
there) the row pushes out along the face of least penetration, softened by the shared slack so the QP stays
feasible. Why a box and a damper:
docs/decisions/0047-box-keep-out-rows.md.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from sctqp.control.constraints.block import PAD_UPPER, BlockViews, TickContext, check_number, pad_rows
from sctqp.errors import InvalidParameterError

__all__ = ["BoxKeepOut"]


def _vector(value: ArrayLike, name: str, *, positive: bool = False) -> np.ndarray:
    try:
        array = np.asarray(value)
    except Exception:
        raise InvalidParameterError(f"{name} must be a finite real (3,) array in m, got {value!r}") from None
    if array.shape != (3,) or array.dtype.kind not in "iuf" or not np.all(np.isfinite(array)):
        raise InvalidParameterError(f"{name} must be a finite real (3,) array in m, got {value!r}")
    out = array.astype(np.float64)
    if positive and not np.all(out > 0.0):
        raise InvalidParameterError(f"{name} must have every entry > 0 (m), got {value!r}")
    return out


class BoxKeepOut:
    """Keep the end effector out of the axis-aligned box ``center`` (3,) m, ``half_extents`` (3,) m > 0,
    inflated by ``margin`` m >= 0 on every side (world frame).

    ``gain`` 1/s > 0: the damper's rate (keep gain * dt well below 1);
    ``activation_distance`` m > 0: the row is off farther away than this; ``standoff`` m >= 0: the distance
    the damper settles at (it absorbs the tracking error of a real or simulated arm).

    Attributes (after each tick): ``distance`` m to the inflated box (negative inside), ``normal`` (3,) the
    separating plane's outward normal, ``closest_distance`` the smallest distance seen since construction or
    :meth:`reset_record`.
    """

    n_rows = 1

    def __init__(
        self,
        center: ArrayLike,
        half_extents: ArrayLike,
        *,
        margin: float = 0.02,
        gain: float = 10.0,
        activation_distance: float = 0.2,
        standoff: float = 0.002,
    ) -> None:
        self.center = _vector(center, "center")
        self.half_extents = _vector(half_extents, "half_extents", positive=True)
        self.margin = check_number(margin, "margin", "m", allow_zero=True)
        self.gain = check_number(gain, "gain", "1/s")
        self.activation_distance = check_number(activation_distance, "activation_distance", "m")
        self.standoff = check_number(standoff, "standoff", "m", allow_zero=True)
        self.inflated = self.half_extents + self.margin
        self.distance = math.inf
        self.closest_distance = math.inf
        self.normal = np.zeros(3)
        self._local = np.zeros(3)
        self._closest = np.zeros(3)
        self._views: BlockViews | None = None

    def signed_distance(self, point: ArrayLike) -> float:
        """Signed distance m from ``point`` (3,) to the inflated box (negative inside)."""
        local = _vector(point, "point") - self.center
        outside = np.abs(local) - self.inflated
        return float(np.linalg.norm(np.maximum(outside, 0.0)) + min(float(outside.max()), 0.0))

    def reset_record(self) -> None:
        self.closest_distance = math.inf

    def bind(self, views: BlockViews) -> None:
        self._views = views
        pad_rows(views)

    def update(self, tick: TickContext) -> None:
        views = self._views
        if views is None:
            return
        local, closest, normal = self._local, self._closest, self.normal
        np.subtract(tick.position, self.center, out=local)
        np.clip(local, -self.inflated, self.inflated, out=closest)
        np.subtract(local, closest, out=normal)
        distance = math.sqrt(float(normal @ normal))
        if distance == 0.0:  # inside: the face of least penetration
            depth = self.inflated - np.abs(local)
            axis = int(np.argmin(depth))
            normal[:] = 0.0
            normal[axis] = 1.0 if local[axis] >= 0.0 else -1.0
            distance = -float(depth[axis])
        else:
            normal /= distance
        self.distance = distance
        if distance < self.closest_distance:
            self.closest_distance = distance
        if not math.isfinite(distance) or distance > self.activation_distance:
            views.rows[0] = 0.0
            views.upper[0] = PAD_UPPER
            views.slack[0] = 0.0
            return
        np.matmul(normal, tick.jacobian[:3], out=views.rows[0])
        views.rows[0] *= -1.0
        # hard at and beyond the standoff (0 inside it: no closer), softened only inside the box
        views.upper[0] = self.gain * (distance - self.standoff) if distance >= self.standoff else 0.0
        if distance < 0.0:
            views.upper[0] = self.gain * distance
        views.slack[0] = -1.0 if distance < 0.0 else 0.0
