"""Atomic replacement of a user's file: the old file or the complete new one, never a partial one.

:class:`AtomicFile` writes into a temporary file in the target's folder (same filesystem), named
``.<name>.<12 hex digits>.tmp``, and on success flushes and fsyncs it, moves it over the target with
``os.replace`` and fsyncs the folder. On any error (a full disk, a read-only folder, an exception raised by
whatever produces the bytes, KeyboardInterrupt) the temporary file is removed and the target is untouched;
an OSError becomes an :class:`~sctqp.errors.InvalidFileError` naming the target and the reason, any other
exception propagates unchanged.

A process killed by SIGKILL mid-write leaves its temporary file behind. The writer holds an exclusive
``flock`` on it while writing (the kernel drops it when the process dies), so the next write to the same
target removes the temporaries that no live process holds; they are always safe to delete by hand.
Decision record: docs/decisions/0098-atomic-file-writes.md.
"""

from __future__ import annotations

import os
import re
import secrets
import stat
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from sctqp.errors import InvalidFileError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no flock, orphaned temporaries are left for the user
    fcntl = None  # type: ignore[assignment]

TEMPORARY_SUFFIX = ".tmp"
"""Suffix of the temporary files (``.<name>.<12 hex digits>.tmp``)."""
_TOKEN_DIGITS = 12
_LONGEST_STEM = 50
"""A target name longer than this (characters) is cut to it in the temporary's name (255-byte limit)."""


def _reason(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    return " ".join(str(error).split()) or type(error).__name__


def _stem(target: Path) -> str:
    name = target.name
    return name if len(os.fsencode(name)) <= 4 * _LONGEST_STEM else name[:_LONGEST_STEM]


def temporary_pattern(target: Path) -> re.Pattern[str]:
    """The names of the temporary files written for ``target`` (in its folder)."""
    token = rf"[0-9a-f]{{{_TOKEN_DIGITS}}}"
    return re.compile(rf"\.{re.escape(_stem(target))}\.{token}{re.escape(TEMPORARY_SUFFIX)}")


def remove_orphaned_temporaries(target: Path) -> list[Path]:
    """Delete the temporary files of ``target`` that no live writer holds (left by a killed process).

    Best effort: a file that cannot be locked or deleted is left. Returns the paths deleted.
    """
    if fcntl is None:
        return []
    pattern = temporary_pattern(target)
    removed: list[Path] = []
    try:
        entries = [e.name for e in os.scandir(target.parent) if pattern.fullmatch(e.name)]
    except OSError:
        return removed
    for name in entries:
        path = target.parent / name
        try:
            fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        except OSError:
            continue
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                continue
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # raises while its writer is alive
            if os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino:
                os.unlink(path)
                removed.append(path)
        except OSError:
            continue
        finally:
            os.close(fd)
    return removed


def _create_temporary(target: Path) -> tuple[Path, int]:
    """Create, lock and return (path, fd) of a new temporary file beside ``target`` (umask's mode)."""
    for _ in range(100):
        path = target.parent / f".{_stem(target)}.{secrets.token_hex(_TOKEN_DIGITS // 2)}{TEMPORARY_SUFFIX}"
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)
        except FileExistsError:
            continue
        if fcntl is None:
            return path, fd
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            if os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino:
                return path, fd
        except FileNotFoundError:
            pass  # removed as an orphan between its creation and its lock: take another name
        except BaseException:
            os.close(fd)
            _unlink(path)
            raise
        os.close(fd)
    raise FileExistsError(17, "no free temporary file name", str(target))


def _unlink(path: Path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (skipped where folders cannot be opened or fsynced)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class AtomicFile:
    """A file written beside ``target`` and moved over it once complete (see the module docstring).

    ``with AtomicFile(target, where, binary=True) as handle:`` gives the open temporary file (``IO[bytes]``,
    or UTF-8 text with untranslated line ends when ``binary`` is False); leaving the block normally replaces
    the target, leaving it by an exception discards the temporary. Outside a ``with`` the object forwards to
    the handle and :meth:`close` commits. ``where`` is the target as shown in messages. A symbolic link is
    followed (its target is replaced, the link kept). A target that exists and is not a regular file (a
    device, a pipe) is written in place, as there is nothing to replace. An existing file's permission bits
    are kept; a new file gets the umask's default, as ``open`` gives.
    """

    def __init__(self, target: Path, where: str, *, binary: bool):
        self.where = where
        self.target = Path(os.path.realpath(target)) if os.path.islink(target) else target
        self._temporary: Path | None = None
        self._closed = False
        try:
            info: os.stat_result | None = os.stat(self.target)
        except OSError:
            info = None
        fd: int | None = None
        try:
            if info is not None and not stat.S_ISREG(info.st_mode):
                fd = os.open(self.target, os.O_WRONLY | os.O_TRUNC | getattr(os, "O_CLOEXEC", 0))
            else:
                remove_orphaned_temporaries(self.target)
                self._temporary, fd = _create_temporary(self.target)
                if info is not None:
                    os.fchmod(fd, stat.S_IMODE(info.st_mode))
            if binary:
                self._handle: IO[Any] = os.fdopen(fd, "wb")
            else:
                self._handle = os.fdopen(fd, "w", encoding="utf-8", newline="")
        except BaseException as error:
            self._closed = True
            if fd is not None and "_handle" not in self.__dict__:
                os.close(fd)
            self._discard()
            if isinstance(error, OSError):
                raise InvalidFileError(f"{where}: cannot be written ({_reason(error)})") from None
            raise

    @property
    def temporary(self) -> Path | None:
        """The temporary file being written (None when writing a non-regular target in place)."""
        return self._temporary

    def __enter__(self) -> IO[Any]:
        return self._handle

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        if error is None:
            self.close()
            return
        self.discard()
        if isinstance(error, OSError):
            raise InvalidFileError(f"{self.where}: cannot be written ({_reason(error)})") from None

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._handle, name)

    def close(self) -> None:
        """Flush, fsync and move the temporary over the target, then fsync the folder (once)."""
        if self._closed:
            return
        self._closed = True
        replacing = self._temporary is not None
        try:
            self._handle.flush()
            if self._temporary is not None:  # a device or pipe written in place is only flushed
                os.fsync(self._handle.fileno())
                if fcntl is None:
                    self._handle.close()  # Windows cannot replace with an open file
                os.replace(self._temporary, self.target)  # the lock is held until after the rename
                self._temporary = None
            self._handle.close()
        except BaseException as error:
            self._discard()
            if isinstance(error, OSError):
                raise InvalidFileError(f"{self.where}: cannot be written ({_reason(error)})") from None
            raise
        if replacing:
            _fsync_folder(self.target.parent)

    def discard(self) -> None:
        """Close and delete the temporary; the target is left as it was."""
        if not self._closed:
            self._closed = True
            self._discard()

    def _discard(self) -> None:
        try:
            self._handle.close()
        except (OSError, AttributeError, ValueError):
            pass
        if self._temporary is not None:
            _unlink(self._temporary)
            self._temporary = None

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            self.discard()
