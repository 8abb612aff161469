"""Rotation vectors (axis * angle, rad) of 3x3 rotations as Python floats, for the per-tick input mappings.

Scalar code on nested lists of entries: cheaper than array-returning alternatives for a single matrix.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["relative_log", "rotation_log", "rotation_log_entries"]


def rotation_log(rotation: np.ndarray) -> tuple[float, float, float]:
    """Rotation vector (axis * angle, rad) of a rotation matrix (3, 3), as Python floats.

    Robust near 0 and near pi. Cheaper than array-returning alternatives for a single 3x3 matrix.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(rotation, dtype=np.float64).tolist()
    return rotation_log_entries(r00, r01, r02, r10, r11, r12, r20, r21, r22)


def rotation_log_entries(
    r00: float,
    r01: float,
    r02: float,
    r10: float,
    r11: float,
    r12: float,
    r20: float,
    r21: float,
    r22: float,
) -> tuple[float, float, float]:
    """:func:`rotation_log` of the matrix with these entries (row-major), Python floats."""
    cos_angle = 0.5 * (r00 + r11 + r22 - 1.0)
    cos_angle = min(1.0, max(-1.0, cos_angle))
    sx = 0.5 * (r21 - r12)
    sy = 0.5 * (r02 - r20)
    sz = 0.5 * (r10 - r01)
    sin_angle = math.sqrt(sx * sx + sy * sy + sz * sz)
    angle = math.atan2(sin_angle, cos_angle)
    if angle < 1e-6:
        return sx, sy, sz  # first order: log(R) ~ vee((R - R^T) / 2)
    if angle < math.pi - 1e-4:
        k = angle / sin_angle
        return k * sx, k * sy, k * sz
    # near pi: axis from the symmetric part, sign from the skew part
    xx = max(0.0, (r00 + 1.0) * 0.5)
    yy = max(0.0, (r11 + 1.0) * 0.5)
    zz = max(0.0, (r22 + 1.0) * 0.5)
    ax, ay, az = math.sqrt(xx), math.sqrt(yy), math.sqrt(zz)
    if ax >= ay and ax >= az:
        ay = math.copysign(ay, r01 + r10)
        az = math.copysign(az, r02 + r20)
        if sx < 0.0:
            ax, ay, az = -ax, -ay, -az
    elif ay >= az:
        ax = math.copysign(ax, r01 + r10)
        az = math.copysign(az, r12 + r21)
        if sy < 0.0:
            ax, ay, az = -ax, -ay, -az
    else:
        ax = math.copysign(ax, r02 + r20)
        ay = math.copysign(ay, r12 + r21)
        if sz < 0.0:
            ax, ay, az = -ax, -ay, -az
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    return angle * ax / norm, angle * ay / norm, angle * az / norm


def relative_log(a: list[list[float]], b: list[list[float]]) -> tuple[float, float, float]:
    """log3(A B^T) (3,) rad of two rotations given as nested lists of entries (row-major)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = b
    # entry (i, j) of A B^T = row i of A . row j of B
    return rotation_log_entries(
        a00 * b00 + a01 * b01 + a02 * b02,
        a00 * b10 + a01 * b11 + a02 * b12,
        a00 * b20 + a01 * b21 + a02 * b22,
        a10 * b00 + a11 * b01 + a12 * b02,
        a10 * b10 + a11 * b11 + a12 * b12,
        a10 * b20 + a11 * b21 + a12 * b22,
        a20 * b00 + a21 * b01 + a22 * b02,
        a20 * b10 + a21 * b11 + a22 * b12,
        a20 * b20 + a21 * b21 + a22 * b22,
    )
