"""End-effector demonstrations: validation, phase normalisation, resampling and file io.

A demonstration is a time-stamped sequence of 3-D end-effector positions, recorded at any rate and for any
duration. The phase of a sample is its normalised time, ``s = (t - t_0) / (t_T - t_0)``, so every
demonstration runs from s = 0 to s = 1. :meth:`DemonstrationSet.resample` brings all demonstrations to one
common phase grid by linear interpolation in phase (each axis separately), which keeps the first and last
samples exactly.

File formats
------------
CSV (``save_csv`` / ``load_csv``): one header line ``demo,t,x,y,z`` and one row per sample. ``demo`` is the
demonstration's name (any text without commas); ``t`` is the time stamp in seconds (any origin, strictly
increasing within a demonstration); ``x, y, z`` are positions in metres in the robot base frame, or in the
frame a comment line ``# frame: NAME`` before the header says (e.g. ``bottle``: :mod:`sctqp.demos.frames`).
Rows of one demonstration need not be contiguous: samples are grouped by name, in file order, and the
demonstrations appear in the order their names first occur. Blank lines and lines starting with ``#`` are
ignored by the loader. Extra columns after ``z`` are ignored, so a recorder may log more (e.g. orientation).

The file is UTF-8 text, with or without a byte-order mark (Excel's "CSV UTF-8").

NPZ (``save_npz`` / ``load_npz``): arrays ``names`` (n_demos,) str, ``lengths`` (n_demos,) int, ``times``
(sum T_i,) float64 and ``positions`` (sum T_i, 3) float64, the demonstrations concatenated in order. It is
read without pickle: object arrays are refused.

:meth:`DemonstrationSet.load` picks the format by suffix (case-insensitive) or by the file's first bytes.

Limits and errors
-----------------
Both loaders refuse, before reading the bytes concerned, files beyond the limits of :mod:`sctqp.demos.fileio`:
``MAX_FILE_BYTES`` (256 MiB on disk, and uncompressed for NPZ), ``MAX_DEMONSTRATIONS`` (10 000),
``MAX_SAMPLES_PER_DEMONSTRATION`` (1 000 000), ``MAX_TOTAL_SAMPLES`` (2 000 000), ``MAX_NAME_CHARS`` (256),
``MAX_CSV_LINE_BYTES`` (65 536). Two error classes, both with a one-line message that starts with the path:

- :class:`~sctqp.errors.InvalidFileError`: the file cannot be turned into the arrays above (missing, a
  directory, empty, too large, not UTF-8 or not a zip, truncated, corrupt, wrong header, arrays, dtypes or
  shapes, a short row or a non-numeric value, a limit exceeded), or a saver cannot write the path;
- :class:`~sctqp.errors.InvalidDemonstrationError`: the file was read, but a demonstration in it is not valid
  (NaN or inf values, time stamps not strictly increasing, fewer than 2 samples).
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from sctqp.demos._collection import DemonstrationCollection
from sctqp.demos.fileio import (
    MAX_DEMONSTRATIONS,
    MAX_NAME_CHARS,
    MAX_SAMPLES_PER_DEMONSTRATION,
    MAX_TOTAL_SAMPLES,
    ZIP_MAGICS,
    ArraySpec,
    check_readable_file,
    checked_path,
    describe_path,
    open_for_writing,
    read_csv_columns,
    read_head,
    read_npz_arrays,
)
from sctqp.demos.frames import frame_comment
from sctqp.errors import InvalidDemonstrationError, InvalidFileError, InvalidParameterError

CSV_HEADER: tuple[str, ...] = ("demo", "t", "x", "y", "z")
MAX_RESAMPLED_PHASES: int = 1_000_000
"""Largest common phase grid of :meth:`DemonstrationSet.resample`."""

NPZ_LAYOUT: dict[str, ArraySpec] = {
    "names": ArraySpec("U", (None,), MAX_DEMONSTRATIONS, 4 * MAX_NAME_CHARS, "names (unicode strings)"),
    "lengths": ArraySpec("iu", (None,), MAX_DEMONSTRATIONS, 8, "lengths (integers)"),
    "times": ArraySpec("iuf", (None,), MAX_TOTAL_SAMPLES, 16, "time stamps (numbers)"),
    "positions": ArraySpec("iuf", (None, 3), MAX_TOTAL_SAMPLES, 16, "positions (numbers)"),
}
"""The arrays of an NPZ demonstration file: dtype kinds, shapes and limits checked before reading."""


def _label(name: str, index: int | None) -> str:
    if index is None:
        return f"demonstration {name!r}"
    return f"demonstration {index} ({name!r})"


def _is_integral(value: object) -> bool:
    """True for an int, or a float equal to an integer (numpy scalars too); False for bool and the rest."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        return False
    return math.isfinite(value) and int(value) == value


def real_array(values: ArrayLike, what: str) -> np.ndarray:
    """A float64 copy of ``values`` when its elements are real numbers (integers or floats), else raise."""
    try:
        raw = np.asarray(values)
    except (TypeError, ValueError) as error:
        raise InvalidDemonstrationError(f"{what} must be an array of real numbers ({error})") from None
    if raw.dtype.kind not in "iuf":
        raise InvalidDemonstrationError(f"{what} must be real numbers, got dtype {raw.dtype}")
    return np.array(raw, dtype=np.float64)


def _validated_arrays(
    times: ArrayLike, positions: ArrayLike, name: str, index: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Return float64 copies of (times (T,), positions (T, 3)) or raise naming the demonstration.

    Only real numbers are accepted: strings, booleans, complex values and objects are refused, not converted.
    """
    label = _label(name, index)
    t = real_array(times, f"{label}: times")
    p = real_array(positions, f"{label}: positions")
    if t.ndim != 1:
        raise InvalidDemonstrationError(f"{label}: times must have shape (T,), got shape {t.shape}")
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidDemonstrationError(f"{label}: positions must have shape (T, 3), got shape {p.shape}")
    if t.shape[0] != p.shape[0]:
        raise InvalidDemonstrationError(
            f"{label}: {t.shape[0]} time stamps but {p.shape[0]} positions; they must have the same length"
        )
    if t.shape[0] < 2:
        raise InvalidDemonstrationError(f"{label}: has {t.shape[0]} sample(s); at least 2 are needed")
    bad_rows = np.flatnonzero(~(np.isfinite(t) & np.all(np.isfinite(p), axis=1)))
    if bad_rows.size:
        shown = ", ".join(str(r) for r in bad_rows[:5]) + (" ..." if bad_rows.size > 5 else "")
        raise InvalidDemonstrationError(
            f"{label}: {bad_rows.size} row(s) contain NaN or inf (rows {shown}); all values must be finite"
        )
    check_increasing_times(t, label)
    return t, p


def check_increasing_times(t: np.ndarray, label: str) -> None:
    """Raise InvalidDemonstrationError naming ``label`` unless the (T,) time stamps ``t`` strictly rise."""
    bad_steps = np.flatnonzero(np.diff(t) <= 0.0)
    if bad_steps.size:
        r = int(bad_steps[0])
        raise InvalidDemonstrationError(
            f"{label}: time stamps must be strictly increasing, but t[{r + 1}] = {t[r + 1]!r} <= "
            f"t[{r}] = {t[r]!r} ({bad_steps.size} non-increasing step(s))"
        )


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One demonstration: ``times`` (T,) s strictly increasing, T >= 2; ``positions`` (T, 3) m, finite."""

    times: np.ndarray
    positions: np.ndarray
    name: str = "demo"

    def __post_init__(self) -> None:
        t, p = _validated_arrays(self.times, self.positions, str(self.name))
        t.flags.writeable = False
        p.flags.writeable = False
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "name", str(self.name))

    @property
    def n_samples(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        """Time from the first to the last sample (s)."""
        return float(self.times[-1] - self.times[0])

    @property
    def phases(self) -> np.ndarray:
        """(T,) phase of each sample, s = (t - t_0) / (t_T - t_0) in [0, 1]; exactly 0 and 1 at the ends."""
        s = (self.times - self.times[0]) / (self.times[-1] - self.times[0])
        s[-1] = 1.0
        return s

    def resample(self, phases: ArrayLike) -> np.ndarray:
        """Positions (Q, 3) at the given phases (Q,) in [0, 1], linear interpolation in phase."""
        try:
            q = np.asarray(phases, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidParameterError(f"phases must be numbers in [0, 1], got {phases!r:.80}") from None
        if not np.all((q >= 0.0) & (q <= 1.0)):
            raise InvalidParameterError("phases must be finite numbers in [0, 1]")
        s = self.phases
        return np.stack([np.interp(q, s, self.positions[:, k]) for k in range(3)], axis=-1)


class DemonstrationSet(DemonstrationCollection[Demonstration]):
    """An ordered, immutable collection of demonstrations (at least one)."""

    item_type = Demonstration
    item_label = "demonstration"

    # --- construction --------------------------------------------------------------------------------------
    @classmethod
    def from_arrays(
        cls,
        positions: Sequence[ArrayLike],
        times: Sequence[ArrayLike] | None = None,
        rate: float | None = None,
        names: Sequence[str] | None = None,
    ) -> DemonstrationSet:
        """Build a set from per-demo position arrays (T_i, 3).

        Give either ``times`` (one (T_i,) array of time stamps in s per demo) or ``rate`` (Hz, common to all
        demos: t = arange(T_i) / rate). ``names`` default to ``demo_00``, ``demo_01``, ...
        """
        if isinstance(positions, str | bytes) or not isinstance(positions, Iterable):
            raise InvalidParameterError(
                "from_arrays: positions must be a sequence of (T_i, 3) arrays, got "
                f"{type(positions).__name__}"
            )
        positions = list(positions)
        n = len(positions)
        if n == 0:
            raise InvalidDemonstrationError("from_arrays needs at least 1 position array, got 0")
        if (times is None) == (rate is None):
            raise InvalidParameterError(
                "from_arrays: give exactly one of `times` (per-demo stamps) or `rate` (Hz)"
            )
        if names is None:
            names = [f"demo_{i:02d}" for i in range(n)]
        if isinstance(names, str | bytes) or not isinstance(names, Iterable):
            raise InvalidParameterError(f"from_arrays: names must be a sequence of str, got {names!r:.80}")
        names = [str(x) for x in names]
        if len(names) != n:
            raise InvalidParameterError(f"from_arrays: {len(names)} names for {n} demonstrations")
        if times is not None:
            if isinstance(times, str | bytes) or not isinstance(times, Iterable):
                raise InvalidParameterError(
                    f"from_arrays: times must be a sequence of (T_i,) arrays, got {type(times).__name__}"
                )
            times = list(times)
            if len(times) != n:
                raise InvalidDemonstrationError(
                    f"from_arrays: {len(times)} time arrays for {n} position arrays; "
                    "give one per demonstration"
                )
        else:
            if isinstance(rate, bool) or not isinstance(rate, int | float | np.integer | np.floating):
                raise InvalidParameterError(f"from_arrays: rate must be a number (Hz), got {rate!r:.80}")
            rate = float(rate)
            if not np.isfinite(rate) or rate <= 0.0:
                raise InvalidParameterError(
                    f"from_arrays: rate must be a finite positive number (Hz), got {rate}"
                )
        demos = []
        for i in range(n):
            p = positions[i]
            if times is not None:
                t = times[i]
            else:
                p_arr = real_array(p, f"{_label(names[i], i)}: positions")
                length = p_arr.shape[0] if p_arr.ndim >= 1 else 0
                t = np.arange(length, dtype=np.float64) / rate
            t_arr, p_arr = _validated_arrays(t, p, names[i], i)
            demos.append(Demonstration(t_arr, p_arr, names[i]))
        return cls(demos)

    # --- checks and resampling -----------------------------------------------------------------------------
    def require_spread(self, minimum: int = 2) -> None:
        """Raise when fewer than ``minimum`` demonstrations are present (a spread cannot be estimated)."""
        if not _is_integral(minimum) or minimum < 1:
            raise InvalidParameterError(f"minimum must be an integer >= 1, got {minimum!r:.80}")
        if len(self) < minimum:
            raise InvalidDemonstrationError(
                f"{len(self)} demonstration(s) given ({', '.join(repr(n) for n in self.names)}); at least "
                f"{minimum} are needed to estimate how the demonstrations vary"
            )

    def resample(self, n_phases: int) -> tuple[np.ndarray, np.ndarray]:
        """Common phase grid (n_phases,) = linspace(0, 1) and positions (n_demos, n_phases, 3) on it.

        Linear interpolation in phase: the first and last samples of every demonstration are kept exactly.
        """
        if not _is_integral(n_phases) or not 2 <= n_phases <= MAX_RESAMPLED_PHASES:
            raise InvalidParameterError(
                f"n_phases must be an integer from 2 to {MAX_RESAMPLED_PHASES}, got {n_phases!r:.80}"
            )
        grid = np.linspace(0.0, 1.0, int(n_phases))
        out = np.empty((len(self), int(n_phases), 3))
        for i, d in enumerate(self._demos):
            out[i] = d.resample(grid)
        return grid, out

    # --- io ------------------------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> DemonstrationSet:
        """Read a CSV or NPZ file, chosen by suffix, case-insensitive (``.npz``/``.NPZ``: NPZ, ``.csv``: CSV),
        or for any other suffix by the file's first bytes (a zip archive is NPZ, anything else CSV).

        Raises InvalidFileError or InvalidDemonstrationError as :meth:`load_csv` / :meth:`load_npz`.
        """
        suffix = checked_path(path).suffix.lower()
        if suffix == ".npz":
            return cls.load_npz(path)
        if suffix == ".csv":
            return cls.load_csv(path)
        where, _ = check_readable_file(path, "a CSV or NPZ")
        if read_head(path, where).startswith(ZIP_MAGICS):
            return cls.load_npz(path)
        return cls.load_csv(path)

    @classmethod
    def _from_file(
        cls, where: str, positions: list[np.ndarray], times: list[np.ndarray], names: list[str]
    ) -> DemonstrationSet:
        """from_arrays, with the file named in a content error."""
        try:
            return cls.from_arrays(positions, times=times, names=names)
        except InvalidDemonstrationError as error:
            raise InvalidDemonstrationError(f"{where}: {error}") from None

    def _check_writable_limits(self, path: str | os.PathLike[str]) -> None:
        """Refuse to write what the loaders would refuse to read (file limits in sctqp.demos.fileio)."""
        where = describe_path(path)
        total = sum(d.n_samples for d in self._demos)
        longest = max(d.n_samples for d in self._demos)
        name = max(self.names, key=len)
        problem = None
        if len(self) > MAX_DEMONSTRATIONS:
            problem = f"{len(self)} demonstrations, the loaders read at most {MAX_DEMONSTRATIONS}"
        elif total > MAX_TOTAL_SAMPLES:
            problem = f"{total} samples in all, the loaders read at most {MAX_TOTAL_SAMPLES}"
        elif longest > MAX_SAMPLES_PER_DEMONSTRATION:
            limit = MAX_SAMPLES_PER_DEMONSTRATION
            problem = f"a demonstration of {longest} samples, the loaders read at most {limit}"
        elif len(name) > MAX_NAME_CHARS:
            problem = f"a name of {len(name)} characters, the loaders read at most {MAX_NAME_CHARS}"
        if problem is not None:
            raise InvalidParameterError(f"{where}: cannot write {problem}")

    def save_npz(self, path: str | os.PathLike[str]) -> Path:
        """Write the set to ``path`` (.npz; layout in the module docstring) and return the path written.

        ``.npz`` is appended when the path has another suffix (as numpy does). Raises InvalidFileError when
        the path is a directory or cannot be written, InvalidParameterError when the set exceeds the limits.
        """
        target = checked_path(path)
        if target.suffix.lower() != ".npz":
            target = target.with_name(target.name + ".npz")
        self._check_writable_limits(target)
        for name in self.names:
            if "\x00" in name:
                raise InvalidParameterError(
                    f"demonstration name {name!r} cannot be written to NPZ: it contains a NUL character"
                )
        with open_for_writing(target, "NPZ", binary=True) as f:
            np.savez(
                f,
                names=np.array(self.names, dtype=str),
                lengths=np.array([d.n_samples for d in self._demos], dtype=np.int64),
                times=np.concatenate([d.times for d in self._demos]),
                positions=np.concatenate([d.positions for d in self._demos], axis=0),
            )
        return target

    @classmethod
    def load_npz(cls, path: str | os.PathLike[str]) -> DemonstrationSet:
        """Read a set written by :meth:`save_npz` (never unpickles; limits checked before reading).

        Raises InvalidFileError when the file is not such an archive (missing, a directory, empty, larger than
        MAX_FILE_BYTES, not a zip, a lone .npy, truncated, corrupt, missing arrays, object or wrong dtypes,
        shapes, sizes or counts beyond the limits of sctqp.demos.fileio) and InvalidDemonstrationError when
        the arrays are readable but a demonstration is not valid (NaN, non-increasing times, < 2 samples).
        """
        where = describe_path(checked_path(path))
        data = read_npz_arrays(path, NPZ_LAYOUT)
        names = [str(x) for x in data["names"]]
        lengths = data["lengths"]
        times = data["times"]
        positions = data["positions"]
        if lengths.shape[0] != len(names):
            raise InvalidFileError(f"{where}: {len(names)} names but {lengths.shape[0]} lengths")
        if np.any(lengths < 0) or np.any(lengths > MAX_SAMPLES_PER_DEMONSTRATION):
            raise InvalidFileError(
                f"{where}: lengths must be in 0..{MAX_SAMPLES_PER_DEMONSTRATION}, got {int(lengths.min())}.."
                f"{int(lengths.max())}"
            )
        total = int(lengths.astype(np.int64).sum())
        if total != times.shape[0] or times.shape[0] != positions.shape[0]:
            raise InvalidFileError(
                f"{where}: inconsistent sizes: {len(names)} names, {lengths.shape[0]} lengths summing to "
                f"{total}, {times.shape[0]} times, {positions.shape[0]} positions"
            )
        bounds = np.concatenate([[0], np.cumsum(lengths.astype(np.int64))])
        return cls._from_file(
            where,
            [positions[a:b] for a, b in itertools.pairwise(bounds)],
            [times[a:b] for a, b in itertools.pairwise(bounds)],
            names,
        )

    def save_csv(
        self, path: str | os.PathLike[str], *, decimals: int | None = None, frame: str | None = None
    ) -> Path:
        """Write the set as UTF-8 CSV with columns demo,t,x,y,z (layout in the module docstring).

        ``frame``: the frame the positions are in ("world", "bottle"...: :mod:`sctqp.demos.frames`), written
        as a first line ``# frame: NAME`` (:func:`~sctqp.demos.frames.read_csv_frame`); None writes none.

        ``decimals=None`` writes the shortest text that reads back to the same float64 (exact round trip);
        an integer writes that many digits after the point (e.g. 7: 0.1 um, 0.1 us), giving smaller files.
        Returns the path written. Raises InvalidParameterError for a name that would not read back (empty,
        comma, quote, line break, surrounding spaces, leading ``#``) or a set beyond the file limits, and
        InvalidFileError when the path is a directory or cannot be written.
        """
        target = checked_path(path)
        comment = "" if frame is None else frame_comment(frame)
        for d in self._demos:
            name = d.name
            if (
                not name
                or name != name.strip()
                or name.startswith("#")
                or any(c in name for c in ',"\r\n')
                or not name.isprintable()
            ):
                raise InvalidParameterError(
                    f"demonstration name {name!r} cannot be written to CSV: names must be non-empty "
                    "printable text without commas, quotes, line breaks, surrounding spaces or a leading '#'"
                )
        self._check_writable_limits(target)
        if decimals is None:

            def fmt(v: float) -> str:
                return repr(float(v))
        else:
            if isinstance(decimals, bool) or int(decimals) != decimals or not 0 <= decimals <= 17:
                raise InvalidParameterError(f"decimals must be None or an integer in 0..17, got {decimals!r}")
            spec = f".{int(decimals)}f"

            def fmt(v: float) -> str:
                return format(float(v), spec)

        with open_for_writing(target, "CSV", binary=False) as f:
            f.write(comment + ",".join(CSV_HEADER) + "\n")
            for d in self._demos:
                for t, p in zip(d.times.tolist(), d.positions.tolist(), strict=True):
                    f.write(f"{d.name},{fmt(t)},{fmt(p[0])},{fmt(p[1])},{fmt(p[2])}\n")
        return target

    @classmethod
    def load_csv(cls, path: str | os.PathLike[str]) -> DemonstrationSet:
        """Read a UTF-8 CSV (a byte-order mark is accepted) with header demo,t,x,y,z (layout in the module
        docstring; limits checked while reading).

        Raises InvalidFileError when the file is not such a CSV (missing, a directory, empty, too large,
        UTF-16 or binary, not UTF-8, no or a wrong header, a short row, a non-numeric value, a line or field
        too long, too many samples; the message names the line) and InvalidDemonstrationError when the values
        are read but a demonstration is not valid (NaN, non-increasing times, < 2 samples).
        """
        where = describe_path(checked_path(path))
        names, arrays = read_csv_columns(path, CSV_HEADER)
        return cls._from_file(where, [a[:, 1:4] for a in arrays], [a[:, 0] for a in arrays], names)
