"""Orientation references for the tick (:class:`~sctqp.control.protocols.OrientationReference`): fixed and
tabulated over the phase.

:class:`FixedOrientation` holds one rotation and one cone half-angle (e.g. "keep the grasp orientation within
10 degrees": ``FixedOrientation(R_grasp, math.radians(10))``, or re-captured in place with :meth:`capture`).
:class:`TabulatedOrientation` interpolates a few rotations over the phase (geodesic, constant angular rate
between two knots) and their half-angles (linearly). Both write into the caller's (3, 3) buffer without
allocating. The learned reference (a KMP on quaternions) is :mod:`sctqp.learning.orientation`.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike

from sctqp.errors import InvalidParameterError

__all__ = ["FixedOrientation", "TabulatedOrientation", "check_rotation", "check_tool_axis"]

_ORTHONORMAL_TOLERANCE = 1e-6


def check_rotation(value: object, name: str) -> np.ndarray:
    """A finite, orthonormal (3, 3) float64 array with determinant +1 (within 1e-6), re-orthonormalised."""
    try:
        array = np.array(value, dtype=np.float64)
    except Exception:
        raise InvalidParameterError(
            f"{name} must be a finite (3, 3) rotation matrix, got {value!r}"
        ) from None
    if array.shape != (3, 3) or not np.all(np.isfinite(array)):
        raise InvalidParameterError(
            f"{name} must be a finite (3, 3) rotation matrix, got shape {array.shape}"
        )
    if np.abs(array @ array.T - np.eye(3)).max() > _ORTHONORMAL_TOLERANCE or np.linalg.det(array) < 0.0:
        raise InvalidParameterError(
            f"{name} must be orthonormal with determinant +1 (within {_ORTHONORMAL_TOLERANCE}), got {array!r}"
        )
    u, _, vt = np.linalg.svd(array)
    return np.ascontiguousarray(u @ vt)


def check_tool_axis(value: object, name: str = "tool_axis") -> np.ndarray:
    """A finite (3,) axis of norm > 1e-9, normalised to a unit vector."""
    try:
        array = np.array(value, dtype=np.float64)
    except Exception:
        raise InvalidParameterError(f"{name} must be a finite non-zero (3,) vector, got {value!r}") from None
    if array.shape != (3,) or not np.all(np.isfinite(array)) or float(np.linalg.norm(array)) < 1e-9:
        raise InvalidParameterError(f"{name} must be a finite non-zero (3,) vector, got {value!r}")
    return array / float(np.linalg.norm(array))


def _check_half_angle(value: object, name: str) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    out = float(value) if ok else math.nan  # type: ignore[arg-type]
    if not (math.isfinite(out) and 0.0 < out < math.pi):
        raise InvalidParameterError(f"{name} must be a half-angle in (0, pi) rad, got {value!r}")
    return out


class FixedOrientation:
    """A constant reference rotation (3, 3) (world <- end effector) and cone half-angle (rad, in (0, pi))
    about the tool axis (3,) (end-effector frame, normalised)."""

    def __init__(
        self, rotation: ArrayLike, half_angle: float, tool_axis: ArrayLike = (0.0, 0.0, 1.0)
    ) -> None:
        self.rotation = check_rotation(rotation, "rotation")
        self.half_angle = _check_half_angle(half_angle, "half_angle")
        self.tool_axis = check_tool_axis(tool_axis)

    def capture(self, rotation: ArrayLike) -> None:
        """Hold ``rotation`` (3, 3) from now on (e.g. the end effector's at a state's entry)."""
        self.rotation[:] = check_rotation(rotation, "rotation")

    def orientation_at(self, phase: float, rotation_out: np.ndarray) -> float:
        """Write the rotation into ``rotation_out`` (3, 3); return the half-angle (rad). Any phase."""
        rotation_out[:] = self.rotation
        return self.half_angle


@numba.njit(cache=True)
def _tabulated_into(
    phases: np.ndarray,
    rotations: np.ndarray,
    steps: np.ndarray,
    half_angles: np.ndarray,
    phase: float,
    out: np.ndarray,
) -> float:
    """R_i exp(u [w_i]x) into out (3, 3) on the knot interval holding ``phase`` (clamped; NaN: the first
    knot), with steps[i] = log(R_i^T R_{i+1}) (3,); return the interpolated half-angle."""
    n = phases.shape[0]
    if not phase > phases[0]:  # NaN too
        out[:, :] = rotations[0]
        return half_angles[0]
    if phase >= phases[n - 1]:
        out[:, :] = rotations[n - 1]
        return half_angles[n - 1]
    i = 0
    while i + 2 < n and phase >= phases[i + 1]:
        i += 1
    u = (phase - phases[i]) / (phases[i + 1] - phases[i])
    wx, wy, wz = u * steps[i, 0], u * steps[i, 1], u * steps[i, 2]
    angle = math.sqrt(wx * wx + wy * wy + wz * wz)
    if angle < 1e-8:
        a, b = 1.0, 0.5
    else:
        a = math.sin(angle) / angle
        b = (1.0 - math.cos(angle)) / (angle * angle)
    # exp([w]x) = I + a [w]x + b [w]x^2
    e00 = 1.0 - b * (wy * wy + wz * wz)
    e11 = 1.0 - b * (wx * wx + wz * wz)
    e22 = 1.0 - b * (wx * wx + wy * wy)
    e01 = -a * wz + b * wx * wy
    e10 = a * wz + b * wx * wy
    e02 = a * wy + b * wx * wz
    e20 = -a * wy + b * wx * wz
    e12 = -a * wx + b * wy * wz
    e21 = a * wx + b * wy * wz
    r = rotations[i]
    for k in range(3):
        r0, r1, r2 = r[k, 0], r[k, 1], r[k, 2]
        out[k, 0] = r0 * e00 + r1 * e10 + r2 * e20
        out[k, 1] = r0 * e01 + r1 * e11 + r2 * e21
        out[k, 2] = r0 * e02 + r1 * e12 + r2 * e22
    return (1.0 - u) * half_angles[i] + u * half_angles[i + 1]


def _rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """log(R) (3,) rad of a rotation (construction only)."""
    from sctqp.control.input_mapping import rotation_log

    return np.array(rotation_log(rotation))


class TabulatedOrientation:
    """Rotations (K, 3, 3) and half-angles (K,) rad at increasing phases (K,) in [0, 1], K >= 1; between two
    knots the rotation turns at a constant rate about a fixed axis (the geodesic; successive knots less than
    pi apart) and the half-angle is linear; clamped outside [phases[0], phases[-1]]."""

    def __init__(
        self,
        phases: ArrayLike,
        rotations: ArrayLike,
        half_angles: ArrayLike,
        tool_axis: ArrayLike = (0.0, 0.0, 1.0),
    ) -> None:
        phases = np.array(phases, dtype=np.float64).reshape(-1)
        try:
            stack = np.array(rotations, dtype=np.float64)
        except Exception:
            raise InvalidParameterError(f"rotations must be a (K, 3, 3) array, got {rotations!r}") from None
        angles = np.array(half_angles, dtype=np.float64).reshape(-1)
        k = phases.shape[0]
        if k < 1 or not np.all(np.isfinite(phases)) or np.any(np.diff(phases) <= 0.0):
            raise InvalidParameterError(
                f"phases must be K >= 1 finite, strictly increasing values, got {phases}"
            )
        if phases[0] < 0.0 or phases[-1] > 1.0:
            raise InvalidParameterError(f"phases must lie in [0, 1], got {phases}")
        if stack.shape != (k, 3, 3):
            raise InvalidParameterError(f"rotations must have shape ({k}, 3, 3), got {stack.shape}")
        if angles.shape != (k,):
            raise InvalidParameterError(f"half_angles must have shape ({k},), got {angles.shape}")
        self.rotations = np.ascontiguousarray(
            [check_rotation(r, f"rotations[{i}]") for i, r in enumerate(stack)]
        )
        self.half_angles = np.array([_check_half_angle(a, f"half_angles[{i}]") for i, a in enumerate(angles)])
        self.phases = phases
        self.tool_axis = check_tool_axis(tool_axis)
        steps = np.zeros((max(k - 1, 1), 3))
        for i in range(k - 1):
            relative = self.rotations[i].T @ self.rotations[i + 1]
            if 0.5 * (np.trace(relative) - 1.0) < math.cos(math.pi - 1e-3):
                raise InvalidParameterError(
                    f"rotations[{i}] and rotations[{i + 1}] are (nearly) pi apart: the geodesic between them "
                    f"is not unique; add a knot in between"
                )
            steps[i] = _rotation_vector(relative)
        self._steps = steps
        _tabulated_into(self.phases, self.rotations, self._steps, self.half_angles, 0.5, np.empty((3, 3)))

    def orientation_at(self, phase: float, rotation_out: np.ndarray) -> float:
        """Write the rotation at ``phase`` (clamped; NaN: the first knot) into ``rotation_out`` (3, 3,
        float64, C-contiguous); return the half-angle (rad)."""
        return _tabulated_into(
            self.phases, self.rotations, self._steps, self.half_angles, float(phase), rotation_out
        )
