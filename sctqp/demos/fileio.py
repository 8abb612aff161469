"""Bounded, pickle-free reading and checked writing of demonstration files (CSV text and NPZ archives).

Every limit is checked before the bytes it guards are read: the file size from ``os.stat``, each NPZ member's
uncompressed size from the zip directory, each array's shape and dtype from its ``.npy`` header, CSV line
lengths and sample counts while streaming. A file that breaks a limit or cannot be parsed raises
:class:`~sctqp.errors.InvalidFileError` whose one-line message starts with the path and names the problem.
Writing is atomic (:mod:`sctqp.demos.atomic`). Design notes: docs/decisions/0028-two-file-error-classes.md,
0029-bounded-file-reading.md, 0030-checked-savers.md and 0098-atomic-file-writes.md.
"""

from __future__ import annotations

import csv
import math
import os
import re
import stat
import zipfile
import zlib
from array import array
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from sctqp.demos.atomic import AtomicFile
from sctqp.errors import InvalidFileError, InvalidParameterError

MAX_FILE_BYTES: int = 256 * 2**20
"""Largest demonstration file accepted (bytes on disk); also the largest uncompressed NPZ content."""
MAX_DEMONSTRATIONS: int = 10_000
"""Most demonstrations in one file."""
MAX_SAMPLES_PER_DEMONSTRATION: int = 1_000_000
"""Most samples in one demonstration (16.7 min at 1 kHz)."""
MAX_TOTAL_SAMPLES: int = 2_000_000
"""Most samples in one file, all demonstrations together."""
MAX_NAME_CHARS: int = 256
"""Longest demonstration name (characters)."""
MAX_CSV_LINE_BYTES: int = 65_536
"""Longest CSV line (bytes of UTF-8, line end included)."""
MAX_CSV_LINES: int = MAX_TOTAL_SAMPLES + 100_000
"""Most CSV lines, header, comments and blank lines included."""
MAX_NPY_HEADER_BYTES: int = 10_000
"""Longest ``.npy`` header in an NPZ member (numpy's own default)."""

NPY_MAGIC = b"\x93NUMPY"
UTF8_BOM = b"\xef\xbb\xbf"
_CONTROL_BYTES = re.compile(rb"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")
ZIP_MAGICS = (b"PK\x03\x04", b"PK\x05\x06", b"PK\x07\x08")


def describe_path(path: str | os.PathLike[str]) -> str:
    """The path as text for a one-line message (escaped when it holds non-printable characters)."""
    text = os.fsdecode(os.fspath(path))
    return text if text.isprintable() else repr(text)


def checked_path(path: object) -> Path:
    """``path`` (str or os.PathLike) as a Path, or InvalidParameterError naming what was given."""
    if not isinstance(path, str | os.PathLike):
        raise InvalidParameterError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    return Path(os.fsdecode(os.fspath(path)))


def check_readable_file(path: str | os.PathLike[str], kind: str) -> tuple[str, int]:
    """Return (display path, size in bytes) of an existing, non-empty regular file within MAX_FILE_BYTES."""
    path = checked_path(path)
    where = describe_path(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise InvalidFileError(f"{where}: no such file") from None
    except NotADirectoryError:
        raise InvalidFileError(f"{where}: no such file (a parent of the path is not a directory)") from None
    except (OSError, ValueError) as error:
        raise InvalidFileError(f"{where}: cannot be read ({_reason(error)})") from None
    if stat.S_ISDIR(info.st_mode):
        raise InvalidFileError(f"{where}: is a directory; expected {kind} file")
    if not stat.S_ISREG(info.st_mode):
        raise InvalidFileError(
            f"{where}: is not a regular file (device, pipe or socket); expected {kind} file"
        )
    if info.st_size == 0:
        raise InvalidFileError(f"{where}: empty file; expected {kind} file")
    if info.st_size > MAX_FILE_BYTES:
        raise InvalidFileError(f"{where}: {info.st_size} bytes, more than the {MAX_FILE_BYTES} bytes allowed")
    return where, int(info.st_size)


def _reason(error: BaseException) -> str:
    """One-line reason of an exception (strerror for OSError)."""
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    return " ".join(str(error).split()) or type(error).__name__


def read_head(path: str | os.PathLike[str], where: str, n_bytes: int = 8) -> bytes:
    """The first n_bytes of a file (fewer when it is shorter)."""
    try:
        with open(path, "rb") as f:
            return f.read(n_bytes)
    except OSError as error:
        raise InvalidFileError(f"{where}: cannot be read ({_reason(error)})") from None


def describe_binary_head(head: bytes) -> str | None:
    """What a file that is not UTF-8 text looks like from its first bytes, or None when it may be text."""
    if head.startswith(ZIP_MAGICS):
        return "is a zip archive (an .npz file?), not CSV text"
    if head.startswith(NPY_MAGIC):
        return "is a single .npy array, not an .npz archive or CSV text"
    if head.startswith((b"\xff\xfe\x00\x00", b"\x00\x00\xfe\xff")):
        return "is UTF-32 text; save it as UTF-8"
    if head.startswith((b"\xff\xfe", b"\xfe\xff")):
        return "is UTF-16 text; save it as UTF-8 (in Excel: 'CSV UTF-8')"
    if len(head) >= 2 and head[0] == 0x80 and 2 <= head[1] <= 5:
        return "looks like a Python pickle, which is never loaded (it can run code)"
    return None


# --- NPZ ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ArraySpec:
    """What one NPZ member must hold: dtype kinds (numpy ``dtype.kind`` letters), a shape pattern, limits.

    ``shape`` entries are fixed sizes or None (any size up to ``max_length``); ``max_itemsize`` bounds the
    bytes per element (e.g. the length of a string dtype).
    """

    kinds: str
    shape: tuple[int | None, ...]
    max_length: int
    max_itemsize: int = 16
    description: str = ""

    def max_bytes(self) -> int:
        fixed = math.prod(n for n in self.shape if n is not None)
        return self.max_length * fixed * self.max_itemsize


def read_npz_arrays(path: str | os.PathLike[str], specs: Mapping[str, ArraySpec]) -> dict[str, np.ndarray]:
    """Read the arrays named in ``specs`` from an NPZ archive without pickle; other members are not read.

    Checks, in order: the file (exists, regular, size); the zip magic; the zip directory (members present,
    not encrypted, stored or deflated, declared uncompressed sizes within the specs' limits); each ``.npy``
    header (version, dtype kind, no objects, shape, element count); the data size against the header; the CRC.
    Raises InvalidFileError naming the file and the problem.
    """
    where, _ = check_readable_file(path, "an NPZ")
    head = read_head(path, where)
    if head.startswith(NPY_MAGIC):
        raise InvalidFileError(f"{where}: is a single .npy array, not an .npz archive of named arrays")
    if not head.startswith(ZIP_MAGICS):
        seen = describe_binary_head(head)
        if seen is None:
            seen = "looks like text" if _looks_like_text(head) else f"starts with bytes {head[:4].hex(' ')}"
        raise InvalidFileError(f"{where}: not an NPZ (zip) archive ({seen})")
    try:
        with zipfile.ZipFile(path) as archive:
            members = _required_members(archive, specs, where)
            return {
                name: _read_member(archive, members[name], spec, where, name) for name, spec in specs.items()
            }
    except InvalidFileError:
        raise
    except zipfile.BadZipFile as error:
        raise InvalidFileError(f"{where}: corrupt or truncated zip archive ({_reason(error)})") from None
    except (zlib.error, EOFError) as error:
        raise InvalidFileError(f"{where}: corrupt compressed data ({_reason(error)})") from None
    except (OSError, ValueError, NotImplementedError, RuntimeError) as error:
        raise InvalidFileError(f"{where}: not a readable NPZ archive ({_reason(error)})") from None


def _looks_like_text(head: bytes) -> bool:
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return b"\x00" not in head


def _required_members(
    archive: zipfile.ZipFile, specs: Mapping[str, ArraySpec], where: str
) -> dict[str, zipfile.ZipInfo]:
    found: dict[str, zipfile.ZipInfo] = {}
    for info in archive.infolist():
        name = info.filename.removesuffix(".npy")
        if name not in specs:
            continue
        if name in found:
            raise InvalidFileError(f"{where}: the archive holds array {name!r} twice")
        found[name] = info
    missing = [name for name in specs if name not in found]
    if missing:
        raise InvalidFileError(
            f"{where}: missing array(s) {missing}; an NPZ demonstration file holds {', '.join(specs)}"
        )
    total = 0
    for name, info in found.items():
        if info.flag_bits & 0x1:
            raise InvalidFileError(f"{where}: array {name!r} is encrypted")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise InvalidFileError(
                f"{where}: array {name!r} uses zip compression method {info.compress_type}; "
                "only stored and deflated members are read"
            )
        allowed = specs[name].max_bytes() + MAX_NPY_HEADER_BYTES + 16
        if info.file_size > allowed:
            raise InvalidFileError(
                f"{where}: array {name!r} declares {info.file_size} bytes uncompressed, more than the "
                f"{allowed} bytes allowed (at most {specs[name].max_length} {specs[name].description})"
            )
        total += info.file_size
    if total > MAX_FILE_BYTES:
        raise InvalidFileError(
            f"{where}: the arrays declare {total} bytes uncompressed, more than the {MAX_FILE_BYTES} allowed"
        )
    return found


def _read_member(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, spec: ArraySpec, where: str, name: str
) -> np.ndarray:
    label = f"{where}: array {name!r}"
    with archive.open(info) as member:
        try:
            version = np.lib.format.read_magic(member)
            if version == (1, 0):
                shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(
                    member, max_header_size=MAX_NPY_HEADER_BYTES
                )
            elif version == (2, 0):
                shape, fortran_order, dtype = np.lib.format.read_array_header_2_0(
                    member, max_header_size=MAX_NPY_HEADER_BYTES
                )
            else:
                raise InvalidFileError(
                    f"{label}: .npy format version {version} is not supported (1.0 or 2.0)"
                )
        except InvalidFileError:
            raise
        except (ValueError, TypeError, SyntaxError, KeyError) as error:
            raise InvalidFileError(f"{label}: not a valid .npy header ({_reason(error)})") from None
        _check_header(label, spec, shape, dtype)
        count = math.prod(shape)
        n_bytes = count * dtype.itemsize
        available = info.file_size - member.tell()
        if n_bytes != available:
            raise InvalidFileError(
                f"{label}: header declares {n_bytes} data bytes but the member holds {available} "
                "(truncated or corrupt)"
            )
        data = member.read(n_bytes)
        if len(data) != n_bytes:
            raise InvalidFileError(f"{label}: truncated ({len(data)} of {n_bytes} data bytes)")
    values = np.frombuffer(data, dtype=dtype, count=count)
    return values.reshape(shape, order="F" if fortran_order else "C")


def _check_header(label: str, spec: ArraySpec, shape: tuple[int, ...], dtype: np.dtype) -> None:
    if dtype.hasobject or dtype.names is not None or dtype.subdtype is not None:
        raise InvalidFileError(
            f"{label}: holds Python objects or records (dtype {dtype}); only plain numeric or string arrays "
            "are read (never pickle)"
        )
    if dtype.kind not in spec.kinds:
        raise InvalidFileError(
            f"{label}: dtype {dtype} is not allowed; expected {spec.description or spec.kinds}"
        )
    if dtype.itemsize == 0 or dtype.itemsize > spec.max_itemsize:
        raise InvalidFileError(
            f"{label}: dtype {dtype} has {dtype.itemsize} bytes per element; at most {spec.max_itemsize} "
            "allowed"
        )
    pattern = ", ".join("N" if n is None else str(n) for n in spec.shape)
    pattern = f"({pattern},)" if len(spec.shape) == 1 else f"({pattern})"
    if len(shape) != len(spec.shape) or any(
        want is not None and got != want for got, want in zip(shape, spec.shape, strict=True)
    ):
        raise InvalidFileError(f"{label}: shape {shape}; expected {pattern}")
    length = shape[0]
    if length > spec.max_length:
        raise InvalidFileError(
            f"{label}: shape {shape} declares {length} {spec.description}, more than the {spec.max_length} "
            "allowed"
        )


# --- CSV ----------------------------------------------------------------------------------------------------


class _BoundedLines:
    """Iterate the lines of a binary file decoded as UTF-8 (a leading byte-order mark dropped), each at most
    MAX_CSV_LINE_BYTES, at most MAX_CSV_LINES of them; raise InvalidFileError naming the line otherwise."""

    def __init__(self, stream: IO[bytes], where: str):
        self._stream = stream
        self._where = where
        self.count = 0

    def __iter__(self) -> Iterator[str]:
        return self

    def __next__(self) -> str:
        raw = self._stream.readline(MAX_CSV_LINE_BYTES + 1)
        if not raw:
            raise StopIteration
        self.count += 1
        where = f"{self._where}: line {self.count}"
        if len(raw) > MAX_CSV_LINE_BYTES:
            raise InvalidFileError(
                f"{where} is longer than {MAX_CSV_LINE_BYTES} bytes (lines must end with \\n or \\r\\n)"
            )
        if self.count > MAX_CSV_LINES:
            raise InvalidFileError(f"{self._where}: more than {MAX_CSV_LINES} lines")
        if self.count == 1 and raw.startswith(UTF8_BOM):
            raw = raw[len(UTF8_BOM) :]
        control = _CONTROL_BYTES.search(raw)
        if control is not None:
            raise InvalidFileError(
                f"{where} contains the control byte 0x{control.group()[0]:02x} (a binary file, or UTF-16 "
                "without a byte-order mark?); expected UTF-8 CSV text"
            )
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as error:
            raise InvalidFileError(
                f"{where} is not UTF-8 text (byte 0x{raw[error.start]:02x} at offset {error.start}); "
                "save the file as UTF-8 (in Excel: 'CSV UTF-8')"
            ) from None


def read_csv_columns(
    path: str | os.PathLike[str], header: tuple[str, ...]
) -> tuple[list[str], list[np.ndarray]]:
    """Read a demonstration CSV: names in order of first appearance, one (T_i, len(header) - 1) array each.

    UTF-8 text, with or without a byte-order mark; the first line that is not blank and not a ``#`` comment is
    the header, which must start with ``header``; extra columns are ignored. Raises InvalidFileError for
    anything that is not such a file (with the line number when the problem is on a line).
    """
    where, _ = check_readable_file(path, "a CSV")
    seen = describe_binary_head(read_head(path, where))
    if seen is not None:
        raise InvalidFileError(f"{where}: {seen}; expected UTF-8 CSV text with a header {','.join(header)}")
    n_values = len(header) - 1
    groups: dict[str, array] = {}
    total = 0
    lines: _BoundedLines | None = None
    try:
        with open(path, "rb") as stream:
            lines = _BoundedLines(stream, where)
            reader = csv.reader(lines)
            header_seen = False
            for row in reader:
                if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
                    continue
                number = reader.line_num
                if not header_seen:
                    _check_csv_header(where, number, row, header)
                    header_seen = True
                    continue
                name = row[0].strip()
                if len(row) < len(header):
                    raise InvalidFileError(
                        f"{where}: line {number} (demonstration {name!r:.80}): {len(row)} columns, need "
                        f"{len(header)} ({','.join(header)})"
                    )
                try:
                    values = [float(v) for v in row[1 : len(header)]]
                except ValueError:
                    shown = ", ".join(repr(v[:40]) for v in row[1 : len(header)])
                    raise InvalidFileError(
                        f"{where}: line {number} (demonstration {name!r:.80}): non-numeric value in [{shown}]"
                    ) from None
                samples = groups.get(name)
                if samples is None:
                    if len(name) > MAX_NAME_CHARS:
                        raise InvalidFileError(
                            f"{where}: line {number}: demonstration name of {len(name)} characters; at most "
                            f"{MAX_NAME_CHARS} allowed"
                        )
                    if len(groups) == MAX_DEMONSTRATIONS:
                        raise InvalidFileError(
                            f"{where}: line {number}: more than {MAX_DEMONSTRATIONS} demonstrations"
                        )
                    samples = groups[name] = array("d")
                samples.extend(values)
                total += 1
                if len(samples) > n_values * MAX_SAMPLES_PER_DEMONSTRATION:
                    raise InvalidFileError(
                        f"{where}: line {number}: demonstration {name!r:.80} has more than "
                        f"{MAX_SAMPLES_PER_DEMONSTRATION} samples"
                    )
                if total > MAX_TOTAL_SAMPLES:
                    raise InvalidFileError(f"{where}: line {number}: more than {MAX_TOTAL_SAMPLES} samples")
    except InvalidFileError:
        raise
    except csv.Error as error:
        line = lines.count if lines is not None else 0
        raise InvalidFileError(f"{where}: line {line}: not valid CSV ({_reason(error)})") from None
    except OSError as error:
        raise InvalidFileError(f"{where}: cannot be read ({_reason(error)})") from None
    if not header_seen:
        raise InvalidFileError(
            f"{where}: no header line (only blank or comment lines); expected {','.join(header)}"
        )
    if not groups:
        raise InvalidFileError(f"{where}: no samples after the header")
    names = list(groups)
    arrays = [np.frombuffer(groups[n], dtype=np.float64).reshape(-1, n_values) for n in names]
    return names, arrays


def _check_csv_header(where: str, number: int, row: list[str], header: tuple[str, ...]) -> None:
    cells = [cell.strip().lower() for cell in row]
    if tuple(cells[: len(header)]) == header:
        return
    shown = ",".join(cells)[:120]
    hint = ""
    if len(row) == 1 and ";" in row[0]:
        hint = " (the columns are separated by ';'; use ',')"
    elif len(row) == 1 and "\t" in row[0]:
        hint = " (the columns are separated by tabs; use ',')"
    raise InvalidFileError(
        f"{where}: line {number}: header must start with {','.join(header)}, got {shown!r}{hint}"
    )


# --- writing ------------------------------------------------------------------------------------------------


def open_for_writing(path: str | os.PathLike[str], kind: str, *, binary: bool) -> AtomicFile:
    """Open ``path`` for an atomic write; InvalidFileError when it is a directory or cannot be written.

    Use as ``with open_for_writing(path, kind, binary=...) as handle:``: the bytes go to a temporary file
    beside ``path`` that replaces it when the block ends normally; on an exception the old file is left as it
    was and no temporary stays (OSErrors become InvalidFileError naming ``path``; see
    :class:`sctqp.demos.atomic.AtomicFile`). The parent directory must exist (it is not created). Text files
    are UTF-8 with "\\n" line ends.
    """
    target = checked_path(path)
    where = describe_path(target)
    if target.is_dir():
        raise InvalidFileError(f"{where}: is a directory; give the path of the {kind} file to write")
    parent = target.parent
    if not parent.exists():
        raise InvalidFileError(
            f"{where}: cannot be written (the folder {describe_path(parent)} does not exist)"
        )
    if not parent.is_dir():
        raise InvalidFileError(f"{where}: cannot be written ({describe_path(parent)} is not a folder)")
    return AtomicFile(target, where, binary=binary)


def save_figure(figure: Any, path: str | os.PathLike[str], **options: Any) -> Path:
    """Write a matplotlib figure atomically (:func:`open_for_writing`) and return the path written.

    The format is the suffix's (case-insensitive); a path without one gets matplotlib's default format and
    its suffix appended, as ``figure.savefig(path)`` does. ``options`` go to ``savefig`` (e.g. ``dpi``).
    """
    target = checked_path(path)
    suffix = target.suffix[1:].lower()
    if not suffix:
        import matplotlib

        suffix = str(matplotlib.rcParams["savefig.format"])
        target = target.with_name(f"{target.name}.{suffix}")
    with open_for_writing(target, "figure", binary=True) as handle:
        figure.savefig(handle, format=suffix, **options)
    return target
