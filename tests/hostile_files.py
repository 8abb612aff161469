"""Builders of hostile demonstration files, shared by tests/test_files_fuzz.py and tests/test_cli.py."""

from __future__ import annotations

import io
import os
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

from sctqp.demos import DemonstrationSet


def small_set() -> DemonstrationSet:
    rng = np.random.default_rng(3)
    return DemonstrationSet.from_arrays(
        [rng.normal(size=(5, 3)), rng.normal(size=(4, 3))], times=[np.arange(5.0), np.arange(4.0) * 0.5]
    )


def npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=True)
    return buffer.getvalue()


def npy_header(descr: str, shape: tuple[int, ...]) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": descr, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def write_zip(path: Path, entries: list[tuple[str, bytes, int, int, int]]) -> Path:
    """A zip archive written byte by byte: entries (name, stored bytes, method, crc32, declared size).

    The declared uncompressed size and the CRC are written as given, so an entry may lie about them.
    """
    body = bytearray()
    directory = bytearray()
    for name, data, method, crc, size in entries:
        encoded = name.encode()
        offset = len(body)
        body += struct.pack(
            "<4s5H3L2H", b"PK\x03\x04", 20, 0, method, 0, 33, crc, len(data), size, len(encoded), 0
        )
        body += encoded + data
        directory += struct.pack(
            "<4s6H3L5H2L", b"PK\x01\x02", 20, 20, 0, method, 0, 33, crc, len(data), size, len(encoded),
            0, 0, 0, 0, 0, offset,
        )  # fmt: skip
        directory += encoded
    end = struct.pack(
        "<4s4H2LH", b"PK\x05\x06", 0, 0, len(entries), len(entries), len(directory), len(body), 0
    )
    path.write_bytes(bytes(body + directory + end))
    return path


def stored(name: str, data: bytes) -> tuple[str, bytes, int, int, int]:
    return (name, data, zipfile.ZIP_STORED, zlib.crc32(data), len(data))


SMALL_MEMBERS = {"names": np.array(["a"]), "lengths": np.array([2]), "times": np.arange(2.0)}


def zip_bomb(path: Path, gigabytes: float = 1.5) -> Path:
    """A ~1.6 MB .npz whose positions member inflates to ``gigabytes`` GB of zeros (a valid deflate stream).

    After a full flush the deflater restarts, so one compressed 16 MiB block repeats: cheap to build.
    """
    chunk = bytes(2**24)
    repeats = round(gigabytes * 1e9 / len(chunk))
    header = npy_header("<f8", ((repeats * len(chunk)) // 24, 3))
    compressor = zlib.compressobj(9, zlib.DEFLATED, -15)
    stream = compressor.compress(header) + compressor.flush(zlib.Z_FULL_FLUSH)
    block = compressor.compress(chunk) + compressor.flush(zlib.Z_FULL_FLUSH)
    stream += block * repeats + compressor.flush()
    crc = zlib.crc32(header)
    for _ in range(repeats):
        crc = zlib.crc32(chunk, crc)
    entries = [stored(f"{k}.npy", npy(v)) for k, v in SMALL_MEMBERS.items()]
    entries.append(("positions.npy", stream, zipfile.ZIP_DEFLATED, crc, len(header) + repeats * len(chunk)))
    return write_zip(path, entries)


def bad_file(kind: str, tmp_path: Path) -> Path:
    good = small_set()
    if kind == "text as npz":
        path = tmp_path / "junk.npz"
        path.write_text("this is not an archive\n")
    elif kind == "truncated npz":
        raw = good.save_npz(tmp_path / "good.npz").read_bytes()
        path = tmp_path / "truncated.npz"
        path.write_bytes(raw[: len(raw) // 2])
    elif kind == "truncated npz tail":
        raw = good.save_npz(tmp_path / "good.npz").read_bytes()
        path = tmp_path / "truncated.npz"
        path.write_bytes(raw[:-10])
    elif kind == "empty npz":
        path = tmp_path / "empty.npz"
        path.write_bytes(b"")
    elif kind == "object arrays":
        path = tmp_path / "objects.npz"
        np.savez(path, names=np.array(["a"], dtype=object), lengths=np.array([2]), times=np.arange(2.0),
                 positions=np.zeros((2, 3)))  # fmt: skip
    elif kind == "renamed npy":
        path = tmp_path / "renamed.npz"
        path.write_bytes(npy(np.zeros((4, 3))))
    elif kind == "huge header shape":
        entries = [stored(f"{k}.npy", npy(v)) for k, v in SMALL_MEMBERS.items()]
        entries.append(stored("positions.npy", npy_header("<f8", (10**12, 3)) + bytes(48)))
        path = write_zip(tmp_path / "huge.npz", entries)
    elif kind == "lying header shape":
        entries = [stored(f"{k}.npy", npy(v)) for k, v in SMALL_MEMBERS.items()]
        entries.append(stored("positions.npy", npy_header("<f8", (1000, 3)) + bytes(48)))
        path = write_zip(tmp_path / "lying.npz", entries)
    elif kind == "missing array":
        path = tmp_path / "missing_array.npz"
        np.savez(path, names=np.array(["a"]), lengths=np.array([2]), times=np.arange(2.0))
    elif kind == "complex positions":
        path = tmp_path / "complex.npz"
        np.savez(path, names=np.array(["a"]), lengths=np.array([2]), times=np.arange(2.0),
                 positions=np.zeros((2, 3), dtype=complex))  # fmt: skip
    elif kind == "inconsistent lengths":
        path = tmp_path / "lengths.npz"
        np.savez(path, names=np.array(["a"]), lengths=np.array([3]), times=np.arange(2.0),
                 positions=np.zeros((2, 3)))  # fmt: skip
    elif kind == "bad crc":
        data = npy(np.zeros((2, 3)))
        entries = [stored(f"{k}.npy", npy(v)) for k, v in SMALL_MEMBERS.items()]
        entries.append(("positions.npy", data, zipfile.ZIP_STORED, zlib.crc32(data) ^ 1, len(data)))
        path = write_zip(tmp_path / "crc.npz", entries)
    elif kind == "utf-16 csv":
        path = tmp_path / "utf16.csv"
        path.write_text("demo,t,x,y,z\na,0,0,0,0\na,1,1,1,1\n", encoding="utf-16")
    elif kind == "binary csv":
        path = tmp_path / "binary.csv"
        path.write_bytes(bytes(range(1, 256)) * 8)
    elif kind == "invalid utf-8 csv":
        path = tmp_path / "invalid.csv"
        path.write_bytes(bytes(range(128, 256)) * 8)
    elif kind == "nul csv":
        path = tmp_path / "nul.csv"
        path.write_bytes(b"demo,t,x,y,z\na,0\x00,0,0,0\n")
    elif kind == "latin-1 csv":
        path = tmp_path / "latin1.csv"
        path.write_bytes("demo,t,x,y,z\nessai_\xe9,0,0,0,0\nessai_\xe9,1,0,0,0\n".encode("latin-1"))
    elif kind == "long field":
        path = tmp_path / "long_field.csv"
        path.write_text("demo,t,x,y,z\na,0,0,0,0\n" + '"' + "1" * 131073 + '",1,0,0,0\n')
    elif kind == "long quoted field":
        path = tmp_path / "long_quoted.csv"
        path.write_text('demo,t,x,y,z\na,"' + "1\n" * 65537 + '",0,0,0\n')
    elif kind == "npz as csv":
        path = tmp_path / "archive.csv"
        path.write_bytes(good.save_npz(tmp_path / "good.npz").read_bytes())
    elif kind == "missing file":
        path = tmp_path / "does_not_exist.csv"
    elif kind == "directory":
        path = tmp_path / "folder.npz"
        path.mkdir()
    elif kind == "named pipe":
        path = tmp_path / "pipe.csv"
        os.mkfifo(path)  # opening it for reading would block until a writer comes
    elif kind == "parent is a file":
        (tmp_path / "plain").write_text("x")
        path = tmp_path / "plain" / "demos.csv"
    else:  # pragma: no cover
        raise AssertionError(kind)
    return path


BAD_FILES = {
    "text as npz": r"not an NPZ \(zip\) archive \(looks like text\)",
    "truncated npz": "corrupt or truncated",
    "truncated npz tail": "corrupt or truncated",
    "empty npz": "empty file",
    "object arrays": "Python objects",
    "renamed npy": "single .npy array",
    "huge header shape": "more than the 2000000 allowed",
    "lying header shape": "truncated or corrupt",
    "missing array": r"missing array\(s\) \['positions'\]",
    "complex positions": "dtype complex128 is not allowed",
    "inconsistent lengths": "inconsistent sizes",
    "bad crc": "CRC",
    "utf-16 csv": "UTF-16",
    "nul csv": "line 2 contains the control byte 0x00",
    "binary csv": "line 1 contains the control byte 0x01",
    "invalid utf-8 csv": r"line 1 is not UTF-8 text \(byte 0x80",
    "latin-1 csv": r"line 2 is not UTF-8 text \(byte 0xe9",
    "long field": "line 3 is longer than 65536 bytes",
    "long quoted field": "field larger than field limit",
    "npz as csv": "zip archive",
    "missing file": "no such file",
    "directory": "is a directory",
    "parent is a file": "no such file",
    "named pipe": "is not a regular file",
}


def unwritable_folder(tmp_path: Path) -> Path:
    """A folder this process cannot write into (as root, chmod does not stop it: /sys refuses root too)."""
    if os.geteuid() == 0:
        return Path("/sys")
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(0o500)
    return folder


def rewrite_npz(source: Path, target: Path, **changes: object) -> Path:
    """A copy of the NPZ archive ``source`` at ``target`` with members replaced (``name=array``) or removed
    (``name=None``)."""
    with np.load(source, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    for name, value in changes.items():
        if value is None:
            arrays.pop(name)
        else:
            arrays[name] = value  # type: ignore[assignment]
    with target.open("wb") as handle:
        np.savez(handle, **arrays)
    return target
