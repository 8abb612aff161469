"""The study's ``trials.csv``: its columns, the checked reading of its rows, and its append-only writer.

The file is one header line and then one line per finished trial, appended and never rewritten
(:class:`TrialsLog`); only the unfinished last line a killed run leaves behind is cut off before appending.
:func:`load_trials` reads it line by line: a line that is not a whole, well-formed trial row (a cut line, a
second header, a hand edit, a word in a numeric column, a trial already seen on an earlier line) is skipped
and named by its line number in :attr:`TrialsFile.problems`; the good rows are kept.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from sctqp.errors import InvalidFileError
from sctqp.study.impairments import SEVERITIES
from sctqp.tasks.pick import PICK_TASKS
from sctqp.trials.settings import CONDITIONS, INTERFACES

__all__ = [
    "COLUMNS",
    "KEY_COLUMNS",
    "TrialsFile",
    "TrialsLog",
    "load_trials",
    "read_trials",
]

#: The CSV columns, in order: the trial's key, then its metrics, then the run's bookkeeping.
KEY_COLUMNS = ("task", "condition", "interface", "severity", "user_seed", "perception_error")
COLUMNS = (
    *KEY_COLUMNS,
    "success",
    "time_s",
    "effort",
    "mode_switches",
    "collisions",
    "deadlock",
    "path_length",
    "peak_bottle_force",
    "time_on_wall",
    "depth_beyond_wall",
    "touched_box",
    "longest_state_s",
    "lift",
    "tilt_deg",
    "final_state",
    "states",
    "corrections",
    "fallbacks",
    "simulated_s",
    "wall_s",
    "max_time",
)
#: Each text column of the key and the values it may hold (the analysis knows no others).
_WORDS = {"task": PICK_TASKS, "condition": CONDITIONS, "interface": INTERFACES, "severity": SEVERITIES}
_INTEGERS = ("user_seed", "mode_switches", "collisions", "corrections", "fallbacks")
_FLAGS = ("success", "deadlock", "touched_box")
_FLAG_WORDS = ("0", "1", "True", "False", "true", "false")
_TEXT = ("final_state", "states")
#: At most this many problems are listed one by one (the rest are counted).
SHOWN_PROBLEMS = 10


@dataclass
class TrialsFile:
    """A checked trials.csv: ``rows`` (the good trial rows, each trial once, in file order), ``problems``
    (the skipped lines, each (line number from 1, why)), ``lines`` (lines read, the header included)."""

    path: Path
    rows: list[dict[str, str]] = field(default_factory=list)
    problems: list[tuple[int, str]] = field(default_factory=list)
    lines: int = 0

    def problem_lines(self, shown: int = SHOWN_PROBLEMS) -> list[str]:
        """The problems to print, ``path:line: skipped: why``: the first ``shown`` and, past them, one line
        with the count of the rest."""
        lines = [f"{self.path}:{number}: skipped: {why}" for number, why in self.problems[:shown]]
        if len(self.problems) > shown:
            lines.append(f"{self.path}: {len(self.problems) - shown} more lines skipped (not listed)")
        return lines


def _split(line: str) -> list[str]:
    return next(csv.reader(io.StringIO(line, newline="")), [])


def _row_problem(row: dict[str, str]) -> str | None:
    """Why a row of the right width is not a trial row, or None."""
    for column, allowed in _WORDS.items():
        if row[column] not in allowed:
            return f"{column} {row[column]!r} is not one of {', '.join(allowed)}"
    for column in COLUMNS:
        value = row[column].strip()
        if column in _WORDS or column in _TEXT:
            continue
        if column in _FLAGS:
            if value not in _FLAG_WORDS:
                return f"{column} {row[column]!r} is not 0 or 1"
        elif column in _INTEGERS:
            try:
                int(value)
            except ValueError:
                return f"{column} {row[column]!r} is not an integer"
        else:
            try:
                number = float(value)
            except ValueError:
                return f"{column} {row[column]!r} is not a number"
            if column == "perception_error" and not math.isfinite(number):
                return f"perception_error {row[column]!r} is not a finite number"
    return None


def row_key(row: dict[str, str]) -> tuple[str, str, str, str, int, float]:
    """A checked row's trial identity (as ``TrialSpec.key``: perception error rounded to 0.1 mm)."""
    return (
        row["task"],
        row["condition"],
        row["interface"],
        row["severity"],
        int(row["user_seed"]),
        round(float(row["perception_error"]), 4),
    )


def _header(path: Path, first: str) -> list[str]:
    header = _split(first)
    missing = [c for c in COLUMNS if c not in header]
    if missing or len(set(header)) != len(header):
        raise InvalidFileError(
            f"{path}:1 is not a trials.csv header (missing or repeated columns: "
            f"{', '.join(missing) or 'repeated'}); the header must be: {','.join(COLUMNS)}"
        )
    return header


def load_trials(path: Path) -> TrialsFile:
    """Read and check a trials.csv (an absent or empty file has no rows).

    A line is skipped, with a problem naming its number, when it is unfinished (no newline at the end of the
    file), has another number of fields than the header, repeats the header, holds a value the analysis
    cannot read, or is a trial already seen on an earlier line (the first is kept: it is the one a resumed
    run counted as done). Blank lines are ignored.

    Raises:
        InvalidFileError: the file cannot be read, or its first line is not a header with every column.
    """
    path = Path(path)
    checked = TrialsFile(path)
    try:
        text = path.read_bytes().decode("utf-8", errors="replace") if path.exists() else ""
    except OSError as error:
        raise InvalidFileError(f"{path} cannot be read: {error.strerror or error}") from error
    lines = text.split("\n")  # the last is "" when the file ends with its newline, as it should
    checked.lines = len(lines) - (lines[-1] == "")
    if not text.strip():
        return checked
    if len(lines) == 1:
        checked.problems.append((1, "an unfinished header line (a run stopped while writing it)"))
        return checked
    header = _header(path, lines[0].removeprefix("\ufeff"))
    seen: dict[tuple, int] = {}
    for number, line in enumerate(lines[1:], start=2):
        why = None
        fields = _split(line)
        if not line.strip():
            continue
        if number == len(lines):
            why = "an unfinished last line (a run stopped while writing it)"
        elif fields == header:
            why = "a second header line"
        elif len(fields) != len(header):
            why = f"{len(fields)} fields, the header has {len(header)}"
        else:
            row = dict(zip(header, fields, strict=True))
            why = _row_problem(row)
            if why is None:
                key = row_key(row)
                if key in seen:
                    why = f"the trial {key} again (first on line {seen[key]}, which is kept)"
                else:
                    seen[key] = number
                    checked.rows.append(row)
                    continue
        checked.problems.append((number, why))
    return checked


def read_trials(path: Path) -> list[dict[str, str]]:
    """The good rows of a trials.csv (:func:`load_trials` without the problems)."""
    return load_trials(path).rows


class TrialsLog:
    """Appends trial rows to a trials.csv: one ``os.write`` per whole row (with its newline) on a file opened
    for appending, fsync'd after every row; the header only into a new or empty file.

    Open it only while holding the study folder's lock (:mod:`sctqp.study.lock`): one writer at a time.

    Raises (on open):
        InvalidFileError: the file's header is not :data:`COLUMNS` (rows of this version would not line up).
    """

    def __init__(self, path: Path, columns: Sequence[str] = COLUMNS) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        self.dropped = self._cut_unfinished_line()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            if os.fstat(self._fd).st_size == 0:
                self._write(self.columns)
            else:
                self._check_header()
        except BaseException:
            os.close(self._fd)
            raise

    def _cut_unfinished_line(self) -> int:
        """Cut the bytes after the last newline (a row a killed run did not finish); returns their count."""
        if not self.path.exists():
            return 0
        with self.path.open("r+b") as handle:
            data = handle.read()
            if not data or data.endswith(b"\n"):
                return 0
            keep = data.rfind(b"\n") + 1
            handle.truncate(keep)
            handle.flush()
            os.fsync(handle.fileno())
        return len(data) - keep

    def _check_header(self) -> None:
        with self.path.open(newline="") as handle:
            first = handle.readline()
        if tuple(_split(first)) != self.columns:
            raise InvalidFileError(
                f"{self.path}: its header is not this version's columns, so new rows would not line up; "
                f"move the file away or give another output folder (header: {','.join(self.columns)})"
            )

    def _write(self, values: Sequence[str]) -> None:
        buffer = io.StringIO()
        csv.writer(buffer).writerow(values)  # "\r\n" ends a line, as csv.DictWriter did
        data = buffer.getvalue().encode()
        written = os.write(self._fd, data)
        if written != len(data):  # pragma: no cover - a regular file takes a short write whole
            raise InvalidFileError(f"{self.path}: only {written} of {len(data)} bytes written (disk full?)")
        os.fsync(self._fd)

    def append(self, row: dict[str, str]) -> None:
        """Append one row (a dict over :attr:`columns`), whole, and fsync it."""
        self._write([row.get(column, "") for column in self.columns])

    def close(self) -> None:
        """Close the file (every row is already on disk)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> TrialsLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
