"""Orientation demonstrations: time-stamped unit quaternions of the end effector, validated, and their CSV.

A quaternion is (w, x, y, z) (scalar first, as the recorder writes it), the rotation world <- end effector
(or object <- end effector for an object-relative skill). The phase of a sample is its normalised time, as
for positions (:class:`~sctqp.demos.Demonstration`), so a skill's position and orientation demonstrations
recorded on the same clock share their phases.

CSV (``load_csv`` / ``save_csv``): a header ``demo,t,qw,qx,qy,qz`` and one row per sample, otherwise the
rules of the position CSV (grouping by name in file order, ``#`` comments, extra columns ignored, UTF-8,
the limits of :mod:`sctqp.demos.fileio`).

Quaternions are normalised when their norm is within :data:`QUATERNION_NORM_TOLERANCE` of 1 (rounding in a
file); a zero, NaN or inf quaternion, or one whose norm is farther from 1 (columns mixed up, not rounding),
is rejected with an :class:`~sctqp.errors.InvalidDemonstrationError` naming the demonstration and the row.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from sctqp.demos._collection import DemonstrationCollection
from sctqp.demos.demonstration import DemonstrationSet, check_increasing_times, real_array
from sctqp.demos.fileio import checked_path, describe_path, open_for_writing, read_csv_columns
from sctqp.errors import InvalidDemonstrationError, InvalidParameterError

__all__ = [
    "ORIENTATION_CSV_HEADER",
    "QUATERNION_NORM_TOLERANCE",
    "OrientationDemonstration",
    "OrientationDemonstrationSet",
    "normalized_quaternions",
]

ORIENTATION_CSV_HEADER: tuple[str, ...] = ("demo", "t", "qw", "qx", "qy", "qz")

#: A quaternion whose norm differs from 1 by at most this is normalised; farther, it is rejected.
QUATERNION_NORM_TOLERANCE = 0.1

#: Largest relative mismatch of a position and an orientation demonstration's first and last time stamps
#: (in units of the demonstration's duration) for them to be one demonstration (same phases).
TIME_SPAN_TOLERANCE = 1e-6


def normalized_quaternions(values: ArrayLike, what: str) -> np.ndarray:
    """``values`` (..., 4) (w, x, y, z) as a new float64 array of unit quaternions.

    Raises InvalidDemonstrationError naming ``what`` and the first bad row for a shape other than (..., 4), a
    non-real, NaN or inf entry, or a norm farther than QUATERNION_NORM_TOLERANCE from 1 (zero included).
    """
    q = real_array(values, what)
    if q.ndim < 1 or q.shape[-1] != 4:
        raise InvalidDemonstrationError(
            f"{what} must have shape (..., 4) (quaternions w, x, y, z), got shape {q.shape}"
        )
    flat = q.reshape(-1, 4)
    bad = np.flatnonzero(~np.all(np.isfinite(flat), axis=1))
    if bad.size:
        raise InvalidDemonstrationError(
            f"{what}: {bad.size} quaternion(s) contain NaN or inf (first at row {int(bad[0])}); all values "
            "must be finite"
        )
    with np.errstate(over="ignore"):  # entries near 1e308: the norm is inf, and refused below
        norms = np.linalg.norm(flat, axis=1)
    bad = np.flatnonzero(~(np.abs(norms - 1.0) <= QUATERNION_NORM_TOLERANCE))
    if bad.size:
        row = int(bad[0])
        raise InvalidDemonstrationError(
            f"{what}: quaternion at row {row} has norm {norms[row]:.6g} ({bad.size} such row(s)); a "
            f"quaternion (w, x, y, z) must have a norm within {QUATERNION_NORM_TOLERANCE:g} of 1 (it is then "
            "normalised; zero quaternions are refused)"
        )
    # rows already unit to rounding are kept bit for bit (normalising twice gives the same numbers)
    scale = np.where(np.abs(norms - 1.0) <= 4.0 * np.finfo(np.float64).eps, 1.0, norms)
    return (flat / scale[:, None]).reshape(q.shape)


def _label(name: str, index: int | None) -> str:
    return (
        f"orientation demonstration {name!r}"
        if index is None
        else f"orientation demonstration {index} ({name!r})"
    )


@dataclass(frozen=True, eq=False)
class OrientationDemonstration:
    """One orientation demonstration: ``times`` (T,) s strictly increasing, T >= 2; ``quaternions`` (T, 4)
    (w, x, y, z), normalised on construction (see :func:`normalized_quaternions`)."""

    times: np.ndarray
    quaternions: np.ndarray
    name: str = "demo"

    def __post_init__(self) -> None:
        label = _label(str(self.name), None)
        q = normalized_quaternions(self.quaternions, f"{label}: quaternions")
        if q.ndim != 2:
            raise InvalidDemonstrationError(f"{label}: quaternions must have shape (T, 4), got {q.shape}")
        t = real_array(self.times, f"{label}: times")
        if t.ndim != 1:
            raise InvalidDemonstrationError(f"{label}: times must have shape (T,), got shape {t.shape}")
        if t.shape[0] != q.shape[0]:
            raise InvalidDemonstrationError(
                f"{label}: {t.shape[0]} time stamps but {q.shape[0]} quaternions; they must have the same "
                "length"
            )
        if t.shape[0] < 2:
            raise InvalidDemonstrationError(f"{label}: has {t.shape[0]} sample(s); at least 2 are needed")
        if not np.all(np.isfinite(t)):
            raise InvalidDemonstrationError(f"{label}: times must be finite (no NaN or inf)")
        check_increasing_times(t, label)
        t.flags.writeable = False
        q.flags.writeable = False
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "quaternions", q)
        object.__setattr__(self, "name", str(self.name))

    @property
    def n_samples(self) -> int:
        return int(self.times.shape[0])

    @property
    def phases(self) -> np.ndarray:
        """(T,) phase of each sample, (t - t_0) / (t_T - t_0); exactly 0 and 1 at the ends."""
        s = (self.times - self.times[0]) / (self.times[-1] - self.times[0])
        s[-1] = 1.0
        return s


class OrientationDemonstrationSet(DemonstrationCollection[OrientationDemonstration]):
    """An ordered, immutable collection of orientation demonstrations (at least one)."""

    item_type = OrientationDemonstration
    item_label = "orientation demonstration"

    @classmethod
    def from_arrays(
        cls,
        quaternions: Sequence[ArrayLike],
        times: Sequence[ArrayLike],
        names: Sequence[str] | None = None,
    ) -> OrientationDemonstrationSet:
        """A set from per-demo quaternion arrays (T_i, 4) (w, x, y, z) and time stamps (T_i,) s."""
        if isinstance(quaternions, str | bytes) or not isinstance(quaternions, Iterable):
            raise InvalidParameterError(
                f"quaternions must be a sequence of (T_i, 4) arrays, got {type(quaternions).__name__}"
            )
        if isinstance(times, str | bytes) or not isinstance(times, Iterable):
            raise InvalidParameterError(
                f"times must be a sequence of (T_i,) arrays, got {type(times).__name__}"
            )
        quats, stamps = list(quaternions), list(times)
        if len(quats) != len(stamps):
            raise InvalidDemonstrationError(
                f"{len(stamps)} time arrays for {len(quats)} quaternion arrays; give one per demonstration"
            )
        labels = [f"demo_{i:02d}" for i in range(len(quats))] if names is None else [str(n) for n in names]
        if len(labels) != len(quats):
            raise InvalidParameterError(f"{len(labels)} names for {len(quats)} orientation demonstrations")
        out = []
        for i, (q, t, name) in enumerate(zip(quats, stamps, labels, strict=True)):
            try:
                out.append(OrientationDemonstration(t, q, name))
            except InvalidDemonstrationError as error:
                raise InvalidDemonstrationError(f"{_label(name, i)}: {error}") from None
        return cls(out)

    @classmethod
    def load_csv(cls, path: str | os.PathLike[str]) -> OrientationDemonstrationSet:
        """Read a UTF-8 CSV with header demo,t,qw,qx,qy,qz (see the module docstring).

        Raises InvalidFileError when the file is not such a CSV (as :meth:`DemonstrationSet.load_csv`) and
        InvalidDemonstrationError, naming the file, when a demonstration is not valid (NaN, a zero or far from
        unit quaternion, non-increasing times, < 2 samples).
        """
        where = describe_path(checked_path(path))
        names, arrays = read_csv_columns(path, ORIENTATION_CSV_HEADER)
        try:
            return cls.from_arrays([a[:, 1:5] for a in arrays], [a[:, 0] for a in arrays], names)
        except InvalidDemonstrationError as error:
            raise InvalidDemonstrationError(f"{where}: {error}") from None

    def save_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the set as CSV (demo,t,qw,qx,qy,qz; shortest round-tripping floats); returns the path.

        Raises InvalidParameterError for a name that would not read back and InvalidFileError for a path
        that cannot be written.
        """
        target = checked_path(path)
        for name in self.names:
            if not name or name != name.strip() or name.startswith("#") or any(c in name for c in ',"\r\n'):
                raise InvalidParameterError(
                    f"orientation demonstration name {name!r} cannot be written to CSV: names must be "
                    "non-empty text without commas, quotes, line breaks, surrounding spaces or a leading '#'"
                )
        with open_for_writing(target, "CSV", binary=False) as handle:
            handle.write(",".join(ORIENTATION_CSV_HEADER) + "\n")
            for d in self._demos:
                for t, q in zip(d.times.tolist(), d.quaternions.tolist(), strict=True):
                    handle.write(d.name + "," + ",".join(repr(float(v)) for v in (t, *q)) + "\n")
        return target

    def transformed(self, rotation: ArrayLike) -> OrientationDemonstrationSet:
        """The set in another frame: every quaternion left-multiplied by ``rotation`` (3, 3), e.g. R_object^T
        to turn world orientations into an object frame's (R_object: world <- object)."""
        try:
            r = np.array(np.asarray(rotation), dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidParameterError(
                f"rotation must be a (3, 3) rotation matrix, got {rotation!r:.80}"
            ) from None
        if (
            r.shape != (3, 3)
            or not np.all(np.isfinite(r))
            or np.abs(r.T @ r - np.eye(3)).max() > 1e-9
            or np.linalg.det(r) <= 0.0
        ):
            raise InvalidParameterError(
                "rotation must be a proper (3, 3) rotation matrix (R^T R = I, det R = +1)"
            )
        turn = Rotation.from_matrix(r)
        return OrientationDemonstrationSet(
            OrientationDemonstration(
                d.times,
                (turn * Rotation.from_quat(d.quaternions, scalar_first=True)).as_quat(scalar_first=True),
                d.name,
            )
            for d in self._demos
        )

    def check_matches(self, positions: DemonstrationSet) -> None:
        """Raise InvalidDemonstrationError unless ``positions`` has as many demonstrations, each spanning the
        same time stamps (first and last, to TIME_SPAN_TOLERANCE of its duration): the same phases."""
        if not isinstance(positions, DemonstrationSet):
            raise InvalidParameterError(
                f"positions must be a DemonstrationSet, got {type(positions).__name__}"
            )
        if len(positions) != len(self):
            raise InvalidDemonstrationError(
                f"orientations: {len(self)} orientation demonstration(s) for {len(positions)} position "
                "demonstration(s); give one per demonstration, in the same order"
            )
        for i, (p, o) in enumerate(zip(positions, self, strict=True)):
            tolerance = TIME_SPAN_TOLERANCE * max(p.duration, 1e-300)
            if abs(p.times[0] - o.times[0]) > tolerance or abs(p.times[-1] - o.times[-1]) > tolerance:
                raise InvalidDemonstrationError(
                    f"orientations: {_label(o.name, i)} spans t = {o.times[0]:.6g} .. {o.times[-1]:.6g} s "
                    f"but position demonstration {i} ({p.name!r}) spans {p.times[0]:.6g} .. "
                    f"{p.times[-1]:.6g} s; "
                    "they must be recorded on the same clock (same phases)"
                )
