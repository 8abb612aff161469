"""Orientation KMP (Huang, Abu-Dakka, Silverio, Caldwell, ICRA 2019) and its precomputed table for the tick.

Quaternions are (w, x, y, z), rotations frame <- end effector. A demonstrated orientation q(s) is mapped to
the tangent space of a reference q_ref by the logarithmic map, v(s) = log(q_ref^-1 q(s)) in R^3 (the rotation
vector, rad: twice the quaternion logarithm u arccos(w) of the paper; q and -q give the same v, which settles
the double cover); the 3-D signal v is learned by the position machinery (:func:`fit_reference_distribution`
GMM/GMR and :class:`~sctqp.learning.KMP`) and mapped back, q(s) = q_ref exp(m(s)).

The KMP covariance Sigma_v(s) (3, 3) lives in q_ref's tangent space; the cone uses the covariance of the
deviation in the mean's own end-effector frame, Sigma_b = J_r(m) Sigma_v J_r(m)^T (J_r the right Jacobian of
SO(3), first order), projected onto the plane perpendicular to the tool axis a (a rotation about a does not
move a): half-angle(s) = sqrt(chi2_2(confidence)) sqrt(lambda_max(P Sigma_b P^T)), clipped to
[min_half_angle, max_half_angle]. Math and choices:
docs/decisions/0088-tangent-space-orientation-kmp.md to 0090-orientation-track-table.md.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from sctqp.demos import DemonstrationSet
from sctqp.demos.orientation import OrientationDemonstrationSet, normalized_quaternions
from sctqp.errors import InvalidDemonstrationError, InvalidParameterError
from sctqp.learning.checks import integer, positive_number, real_array
from sctqp.learning.kmp import KMP, MAX_SYSTEM_SIZE
from sctqp.learning.kmp_parameters import query_phases

__all__ = [
    "DEFAULT_MAX_HALF_ANGLE",
    "DEFAULT_MIN_HALF_ANGLE",
    "DEFAULT_TOOL_AXIS",
    "DEFAULT_TRACK_SAMPLES",
    "MAX_TANGENT_ANGLE",
    "OrientationKMP",
    "OrientationTrack",
    "markley_mean",
    "quaternion_exp",
    "quaternion_log",
    "sign_aligned",
]

#: The tool axis in the end-effector frame (the Panda hand's z axis, along the fingers).
DEFAULT_TOOL_AXIS = (0.0, 0.0, 1.0)
#: Cone half-angle limits (rad): 2 and 45 degrees.
DEFAULT_MIN_HALF_ANGLE = math.radians(2.0)
DEFAULT_MAX_HALF_ANGLE = math.radians(45.0)
#: Phases tabulated by :meth:`OrientationKMP.track` (uniform in [0, 1]).
DEFAULT_TRACK_SAMPLES = 201
#: Largest angle (rad) between a demonstrated orientation and the reference: the tangent chart folds at pi.
MAX_TANGENT_ANGLE = math.radians(150.0)
#: Largest |R^T R - I| entry accepted for a rotation matrix argument.
_ROTATION_TOLERANCE = 1e-9
_MAX_TRACK_SAMPLES = 100_000


def _unit_quaternions(values: ArrayLike, name: str) -> np.ndarray:
    """normalized_quaternions with the argument's error class (InvalidParameterError)."""
    try:
        return normalized_quaternions(values, name)
    except InvalidDemonstrationError as error:
        raise InvalidParameterError(str(error)) from None


def _rotation_matrix(value: ArrayLike, name: str) -> np.ndarray:
    r = real_array(value, name, shape=(3, 3))
    if np.abs(r.T @ r - np.eye(3)).max() > _ROTATION_TOLERANCE or np.linalg.det(r) <= 0.0:
        raise InvalidParameterError(f"{name} must be a proper rotation matrix (R^T R = I, det R = +1)")
    return r


def _unit_vector(value: ArrayLike, name: str) -> np.ndarray:
    a = real_array(value, name, shape=(3,))
    norm = float(np.linalg.norm(a))
    if not norm > 1e-9:
        raise InvalidParameterError(f"{name} must be a non-zero (3,) vector, got {a.tolist()}")
    return a / norm


def _rotations(quaternions: np.ndarray) -> Rotation:
    return Rotation.from_quat(quaternions, scalar_first=True)


def _as_quaternions(rotations: Rotation) -> np.ndarray:
    """(Q, 4) (w, x, y, z) with w >= 0."""
    return np.atleast_2d(rotations.as_quat(canonical=True, scalar_first=True))


def quaternion_log(quaternions: ArrayLike) -> np.ndarray:
    """Rotation vectors (..., 3) rad (angle in [0, pi] times the unit axis) of quaternions (..., 4) (w, x, y,
    z); q and -q give the same vector. Norms within QUATERNION_NORM_TOLERANCE of 1 are normalised."""
    q = _unit_quaternions(quaternions, "quaternions")
    flat = q.reshape(-1, 4)
    return _rotations(flat).as_rotvec().reshape((*q.shape[:-1], 3))


def quaternion_exp(vectors: ArrayLike) -> np.ndarray:
    """Unit quaternions (..., 4) (w, x, y, z), w >= 0, of rotation vectors (..., 3) rad (the inverse of
    :func:`quaternion_log` for norms below pi)."""
    v = real_array(vectors, "rotation vectors")
    if v.ndim < 1 or v.shape[-1] != 3:
        raise InvalidParameterError(f"rotation vectors must have shape (..., 3), got {v.shape}")
    flat = v.reshape(-1, 3)
    return _as_quaternions(Rotation.from_rotvec(flat)).reshape((*v.shape[:-1], 4))


def sign_aligned(quaternions: ArrayLike, reference: ArrayLike) -> np.ndarray:
    """Quaternions (..., 4) with the sign of each flipped where its dot product with ``reference`` (4,) is
    negative (the same rotations, on the reference's side of the double cover)."""
    q = _unit_quaternions(quaternions, "quaternions")
    ref = _unit_quaternions(reference, "reference quaternion")
    if ref.shape != (4,):
        raise InvalidParameterError(f"reference quaternion must have shape (4,), got {ref.shape}")
    return np.where((q @ ref)[..., None] < 0.0, -q, q)


def markley_mean(quaternions: ArrayLike) -> np.ndarray:
    """(4,) (w, x, y, z), w >= 0: the eigenvector of the largest eigenvalue of sum q q^T (Markley et al. 2007,
    scipy's Rotation.mean), invariant to the quaternions' signs."""
    q = _unit_quaternions(quaternions, "quaternions").reshape(-1, 4)
    return _as_quaternions(_rotations(q).mean())[0]


def _skew(v: np.ndarray) -> np.ndarray:
    """(Q, 3, 3) cross-product matrices of v (Q, 3)."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def right_jacobians(vectors: np.ndarray) -> np.ndarray:
    """(Q, 3, 3) right Jacobians of SO(3) at rotation vectors (Q, 3): Exp(v + dv) ~ Exp(v) Exp(J_r(v) dv),
    J_r = I - (1 - cos t) / t^2 [v]x + (t - sin t) / t^3 [v]x^2, t = |v| (series below 1e-4 rad)."""
    theta = np.linalg.norm(vectors, axis=-1)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (safe - np.sin(safe)) / safe**3)
    k = _skew(vectors)
    return np.eye(3) - a[:, None, None] * k + b[:, None, None] * (k @ k)


def _half_angle_limits(min_half_angle: float, max_half_angle: float) -> tuple[float, float]:
    low = positive_number(min_half_angle, "min_half_angle", maximum=0.5 * math.pi, unit="rad")
    high = positive_number(max_half_angle, "max_half_angle", maximum=0.5 * math.pi, unit="rad")
    if low > high:
        raise InvalidParameterError(
            f"min_half_angle ({low:.6g} rad) must not exceed max_half_angle ({high:.6g} rad)"
        )
    return low, high


def _confidence(value: float) -> float:
    c = positive_number(value, "confidence", maximum=1.0)
    if not c < 1.0:
        raise InvalidParameterError(f"confidence must be in (0, 1), got {value!r}")
    return c


class OrientationTrack:
    """The learned orientation tabulated on M uniform phases in [0, 1], for the tick
    (:class:`sctqp.control.protocols.OrientationReference`).

    Args:
        quaternions: (M, 4) (w, x, y, z), M >= 2, frame <- end effector at phases linspace(0, 1, M); signs are
            made continuous (each on the side of its predecessor).
        half_angles: (M,) cone half-angles of the tool axis, rad, in (0, pi / 2].
        tool_axis: (3,) the tool axis in the end-effector frame (normalised).

    :meth:`orientation_at` interpolates linearly in phase: quaternion nlerp and a linear half-angle.
    """

    def __init__(
        self, quaternions: ArrayLike, half_angles: ArrayLike, tool_axis: ArrayLike = DEFAULT_TOOL_AXIS
    ):
        q = _unit_quaternions(quaternions, "quaternions")
        if q.ndim != 2 or not 2 <= q.shape[0] <= _MAX_TRACK_SAMPLES:
            raise InvalidParameterError(
                f"quaternions must have shape (M, 4) with 2 <= M <= {_MAX_TRACK_SAMPLES}, got {q.shape}"
            )
        m = q.shape[0]
        half = real_array(half_angles, "half_angles", shape=(m,))
        if not np.all((half > 0.0) & (half <= 0.5 * math.pi)):
            raise InvalidParameterError(
                f"half_angles must lie in (0, pi/2] rad, got range {half.min():.3g}..{half.max():.3g}"
            )
        for i in range(1, m):  # continuous signs: nlerp between neighbours takes the short way
            if q[i] @ q[i - 1] < 0.0:
                q[i] = -q[i]
        self.tool_axis = _unit_vector(tool_axis, "tool_axis")
        self.quaternions = q
        self.half_angles = half
        self.phases = np.linspace(0.0, 1.0, m)
        for a in (self.quaternions, self.half_angles, self.phases):  # tool_axis stays writable (numba)
            a.flags.writeable = False
        self._last = m - 1
        self._table = [(*row, h) for row, h in zip(q.tolist(), half.tolist(), strict=True)]

    @property
    def n_samples(self) -> int:
        return self._last + 1

    def __repr__(self) -> str:
        deg = np.degrees(self.half_angles)
        return (
            f"OrientationTrack({self.n_samples} phases, tool axis {self.tool_axis.round(3).tolist()}, "
            f"half-angles {deg.min():.2f}..{deg.max():.2f} deg)"
        )

    def orientation_at(self, phase: float, rotation_out: np.ndarray) -> float:
        """Write the rotation (3, 3) frame <- end effector at ``phase`` (clamped to [0, 1]; NaN reads as 0)
        into ``rotation_out`` and return the cone half-angle (rad) there; no array allocation, never raises
        for a float phase."""
        s = phase if phase > 0.0 else 0.0
        if s > 1.0:
            s = 1.0
        x = s * self._last
        i = int(x)
        if i >= self._last:
            i = self._last - 1
        f = x - i
        a = self._table[i]
        b = self._table[i + 1]
        w = a[0] + f * (b[0] - a[0])
        qx = a[1] + f * (b[1] - a[1])
        qy = a[2] + f * (b[2] - a[2])
        qz = a[3] + f * (b[3] - a[3])
        n2 = 2.0 / (w * w + qx * qx + qy * qy + qz * qz)
        xx, yy, zz = qx * qx * n2, qy * qy * n2, qz * qz * n2
        xy, xz, yz = qx * qy * n2, qx * qz * n2, qy * qz * n2
        wx, wy, wz = w * qx * n2, w * qy * n2, w * qz * n2
        rotation_out[0, 0] = 1.0 - yy - zz
        rotation_out[0, 1] = xy - wz
        rotation_out[0, 2] = xz + wy
        rotation_out[1, 0] = xy + wz
        rotation_out[1, 1] = 1.0 - xx - zz
        rotation_out[1, 2] = yz - wx
        rotation_out[2, 0] = xz - wy
        rotation_out[2, 1] = yz + wx
        rotation_out[2, 2] = 1.0 - xx - yy
        return a[4] + f * (b[4] - a[4])

    def transformed(self, rotation: ArrayLike) -> OrientationTrack:
        """The track seen from another frame: every orientation left-multiplied by ``rotation`` (3, 3) (e.g.
        world <- object, anchoring an object-relative skill); the half-angles and the tool axis are kept."""
        r = _rotation_matrix(rotation, "rotation")
        moved = Rotation.from_matrix(r) * _rotations(self.quaternions)
        return OrientationTrack(_as_quaternions(moved), self.half_angles.copy(), self.tool_axis.copy())

    def for_end_effector(self, alignment: ArrayLike) -> OrientationTrack:
        """The track for an arm whose end-effector frame differs from the demonstrations' hand frame by a
        fixed rotation: ``alignment`` (3, 3) with R_hand = R_arm @ alignment. Every orientation becomes
        R_ref @ alignment^T and the tool axis alignment @ a: the reference tool axis in the world is kept."""
        m = _rotation_matrix(alignment, "alignment")
        moved = _rotations(self.quaternions) * Rotation.from_matrix(m.T)
        return OrientationTrack(_as_quaternions(moved), self.half_angles.copy(), m @ self.tool_axis)


class OrientationKMP:
    """A KMP on the tangent vectors v = log(q_ref^-1 q) of demonstrated orientations, mapped back by exp.

    Args:
        kmp: the KMP on the tangent vectors (D = 3, rad); usually from :meth:`fit`.
        reference_quaternion: q_ref (4,) (w, x, y, z).
        tool_axis, min_half_angle, max_half_angle, n_track_samples: the settings of :meth:`track` (the cone
            of the tool axis, rad; half-angles within (0, pi/2]).
    """

    def __init__(
        self,
        kmp: KMP,
        reference_quaternion: ArrayLike,
        *,
        tool_axis: ArrayLike = DEFAULT_TOOL_AXIS,
        min_half_angle: float = DEFAULT_MIN_HALF_ANGLE,
        max_half_angle: float = DEFAULT_MAX_HALF_ANGLE,
        n_track_samples: int = DEFAULT_TRACK_SAMPLES,
    ):
        if not isinstance(kmp, KMP) or kmp.dim != 3:
            raise InvalidParameterError(f"kmp must be a KMP with 3-D output, got {kmp!r:.80}")
        ref = _unit_quaternions(reference_quaternion, "reference_quaternion")
        if ref.shape != (4,):
            raise InvalidParameterError(f"reference_quaternion must have shape (4,), got {ref.shape}")
        self.kmp = kmp
        self.reference_quaternion = ref
        self.reference_quaternion.flags.writeable = False
        self.tool_axis = _unit_vector(tool_axis, "tool_axis")
        self.min_half_angle, self.max_half_angle = _half_angle_limits(min_half_angle, max_half_angle)
        self.n_track_samples = integer(
            n_track_samples, "n_track_samples", minimum=2, maximum=_MAX_TRACK_SAMPLES
        )
        self._reference_rotation = _rotations(ref)

    @classmethod
    def fit(
        cls,
        demos: OrientationDemonstrationSet,
        *,
        rng: np.random.Generator,
        reference_quaternion: ArrayLike | None = None,
        n_phases: int = 100,
        n_components: int | None = None,
        tool_axis: ArrayLike = DEFAULT_TOOL_AXIS,
        min_half_angle: float = DEFAULT_MIN_HALF_ANGLE,
        max_half_angle: float = DEFAULT_MAX_HALF_ANGLE,
        n_track_samples: int = DEFAULT_TRACK_SAMPLES,
        **kmp_kwargs: Any,
    ) -> OrientationKMP:
        """Fit from orientation demonstrations: q_ref (default: :func:`markley_mean` of every sample), the
        tangent vectors, then :meth:`KMP.fit` on them (``n_phases``, ``n_components``, ``rng``,
        ``kmp_kwargs`` as there).

        Raises InvalidDemonstrationError when a sample is farther than MAX_TANGENT_ANGLE from q_ref.
        """
        if not isinstance(demos, OrientationDemonstrationSet):
            raise InvalidParameterError(
                f"demos must be an OrientationDemonstrationSet, got {type(demos).__name__}"
            )
        if reference_quaternion is None:
            ref = markley_mean(np.concatenate([d.quaternions for d in demos]))
        else:
            ref = _unit_quaternions(reference_quaternion, "reference_quaternion")
            if ref.shape != (4,):
                raise InvalidParameterError(f"reference_quaternion must have shape (4,), got {ref.shape}")
        inverse = _rotations(ref).inv()
        tangents = []
        for i, d in enumerate(demos):
            v = (inverse * _rotations(d.quaternions)).as_rotvec()
            angles = np.linalg.norm(v, axis=1)
            if angles.max() > MAX_TANGENT_ANGLE:
                row = int(np.argmax(angles))
                raise InvalidDemonstrationError(
                    f"orientation demonstration {i} ({d.name!r}): sample {row} is "
                    f"{math.degrees(angles[row]):.1f} deg from the reference orientation; at most "
                    f"{math.degrees(MAX_TANGENT_ANGLE):.0f} deg allowed (the tangent space folds at 180 "
                    "deg): split the skill or choose another reference_quaternion"
                )
            tangents.append(v)
        tangent_demos = DemonstrationSet.from_arrays(
            tangents, times=[d.times for d in demos], names=demos.names
        )
        integer(n_phases, "n_phases", minimum=2, maximum=MAX_SYSTEM_SIZE // 3)
        kmp = KMP.fit(tangent_demos, n_phases=n_phases, n_components=n_components, rng=rng, **kmp_kwargs)
        return cls(
            kmp,
            ref,
            tool_axis=tool_axis,
            min_half_angle=min_half_angle,
            max_half_angle=max_half_angle,
            n_track_samples=n_track_samples,
        )

    def __repr__(self) -> str:
        return (
            f"OrientationKMP(N={self.kmp.n_points}, reference {self.reference_quaternion.round(4).tolist()}, "
            f"tool axis {self.tool_axis.round(3).tolist()})"
        )

    def tangent_vectors(self, quaternions: ArrayLike) -> np.ndarray:
        """(..., 3) rad: log(q_ref^-1 q) of quaternions (..., 4) (w, x, y, z), sign-invariant."""
        q = _unit_quaternions(quaternions, "quaternions")
        flat = q.reshape(-1, 4)
        v = (self._reference_rotation.inv() * _rotations(flat)).as_rotvec()
        return v.reshape((*q.shape[:-1], 3))

    def predict(self, phases: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Mean quaternions (Q, 4) (w, x, y, z, w >= 0) q_ref exp(m(s)) and the KMP covariance of the tangent
        vectors (Q, 3, 3) rad^2 (in q_ref's tangent space) at phases (Q,)."""
        mean, covariance = self.kmp.predict(query_phases(phases))
        return self._quaternions_of(mean), covariance

    def predict_mean(self, phases: ArrayLike) -> np.ndarray:
        """Mean quaternions (Q, 4) (w, x, y, z, w >= 0) at phases (Q,)."""
        return self._quaternions_of(self.kmp.predict_mean(query_phases(phases)))

    def _quaternions_of(self, tangent: np.ndarray) -> np.ndarray:
        return _as_quaternions(self._reference_rotation * Rotation.from_rotvec(tangent))

    def body_covariance(self, phases: ArrayLike) -> np.ndarray:
        """(Q, 3, 3) rad^2: the covariance of the deviation delta in the mean's end-effector frame,
        q = q_mean exp(delta), J_r(m) Sigma_v J_r(m)^T (first order), at phases (Q,)."""
        mean, covariance = self.kmp.predict(query_phases(phases))
        jac = right_jacobians(mean)
        out = jac @ covariance @ np.swapaxes(jac, 1, 2)
        return 0.5 * (out + np.swapaxes(out, 1, 2))

    def half_angles(self, phases: ArrayLike, confidence: float) -> np.ndarray:
        """(Q,) rad: the cone half-angle of the tool axis at phases (Q,) for a 2-D ``confidence`` in (0, 1),
        sqrt(chi2_2(confidence) lambda_max(P Sigma_b P^T)) clipped to [min_half_angle, max_half_angle]."""
        level = _confidence(confidence)
        basis = np.linalg.svd(self.tool_axis[None, :])[2][1:]  # (2, 3): orthonormal, perpendicular to a
        projected = basis @ self.body_covariance(phases) @ basis.T  # (Q, 2, 2)
        largest = np.maximum(np.linalg.eigvalsh(projected)[:, -1], 0.0)
        chi2 = -2.0 * math.log1p(-level)  # the chi-square quantile with 2 degrees of freedom, exactly
        return np.clip(np.sqrt(chi2 * largest), self.min_half_angle, self.max_half_angle)

    def track(self, confidence: float) -> OrientationTrack:
        """The :class:`OrientationTrack` on n_track_samples uniform phases, cone at ``confidence``."""
        grid = np.linspace(0.0, 1.0, self.n_track_samples)
        return OrientationTrack(self.predict_mean(grid), self.half_angles(grid, confidence), self.tool_axis)

    def transformed(self, rotation: ArrayLike) -> OrientationKMP:
        """The model in another frame: q_ref left-multiplied by ``rotation`` (3, 3) (world <- object). The
        tangent vectors log(q_ref^-1 q) are unchanged by it, so the KMP is shared (a copy)."""
        r = _rotation_matrix(rotation, "rotation")
        moved = _as_quaternions(Rotation.from_matrix(r) * self._reference_rotation)[0]
        return OrientationKMP(
            self.kmp.copy(),
            moved,
            tool_axis=self.tool_axis,
            min_half_angle=self.min_half_angle,
            max_half_angle=self.max_half_angle,
            n_track_samples=self.n_track_samples,
        )
