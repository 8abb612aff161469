"""One study run per output folder: an OS lock on ``OUT/.study.lock`` held for the whole run.

The lock is ``fcntl.flock`` on the lock file: the kernel drops it when its process ends, however it ends
(SIGKILL included), so a killed run never blocks the next one. The file also holds the owner's PID, host and
start time, for the messages only: a second run is refused with them; a run that finds the lock free but a
name left in the file (its owner was killed) takes it over and says so. A name from another host is not
judged (its PID means nothing here, and a network file system may not pass locks between hosts): the run
refuses and says how to clear it. A clean end empties the file (an empty lock file is a free folder).
"""

from __future__ import annotations

import errno
import json
import os
import socket
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from sctqp.errors import SctqpError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: the PID in the file is the only guard
    fcntl = None  # type: ignore[assignment]

__all__ = ["LOCK_FILE", "LockOwner", "StudyLock", "StudyLockedError", "study_lock"]

#: The lock file's name in a study's output folder.
LOCK_FILE = ".study.lock"


class StudyLockedError(SctqpError, RuntimeError):
    """Another study run owns the output folder (or may: a lock named by another host)."""


@dataclass(frozen=True)
class LockOwner:
    """The run named in a lock file: its PID, host name and start time (ISO 8601, local with offset)."""

    pid: int
    host: str
    since: str

    def describe(self) -> str:
        return f"PID {self.pid} on host {self.host}, since {self.since}"

    def is_gone(self) -> bool:
        """True when no process of this PID runs on this host (meaningful only for this host's names)."""
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:  # alive, another user's
            return False
        return False


def _this_host() -> str:
    return socket.gethostname()


def _read_owner(fd: int) -> LockOwner | None:
    """The owner named in the lock file, or None (empty: free; unreadable: killed while naming itself)."""
    try:
        data = json.loads(os.pread(fd, 4096, 0).decode() or "null")
        return LockOwner(int(data["pid"]), str(data["host"]), str(data["since"]))
    except (ValueError, TypeError, KeyError, OSError):
        return None


def _flock(fd: int) -> bool:
    """Take the lock without waiting: True if taken, False if another open file holds it."""
    if fcntl is None:  # pragma: no cover
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError as error:  # pragma: no cover - a file system without locks: the PID in the file guards
        if error.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
            raise
    return True


class StudyLock:
    """The lock of one study output folder (created if missing); :meth:`acquire` it, then :meth:`release`.

    Args:
        folder: the output folder; the lock file is ``folder / LOCK_FILE``.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self._fd = -1

    @property
    def held(self) -> bool:
        return self._fd >= 0

    def acquire(self) -> str | None:
        """Take the folder for this process. Returns a one-line note when a stale lock was taken over.

        Raises:
            StudyLockedError: another run holds the lock (the message names it), or the file names a run on
                another host (it cannot be judged from here).
        """
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        try:
            note = self._take(fd)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return note

    def _take(self, fd: int) -> str | None:
        here = _this_host()
        taken = _flock(fd)
        owner = _read_owner(fd)  # after the flock: only its holder writes the file
        if taken and fcntl is None and owner is not None and owner.host == here and not owner.is_gone():
            taken = False  # pragma: no cover - no OS lock: a live PID of this host owns it
        if not taken:
            who = owner.describe() if owner is not None else "a run that is still writing its name"
            raise StudyLockedError(
                f"{self.folder} is in use by another study run ({who}; lock {self.path}); wait for it to "
                "end or give another output folder"
            )
        if owner is not None and owner.host != here:
            raise StudyLockedError(
                f"{self.path} names a study run of {owner.describe()}, which cannot be checked from host "
                f"{here}; if you know that run has ended, delete {self.path} and run again"
            )
        os.ftruncate(fd, 0)
        since = datetime.now().astimezone().isoformat("T", "seconds")
        me = {"pid": os.getpid(), "host": here, "since": since}
        os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
        os.fsync(fd)
        if owner is None:
            return None
        why = "which is gone" if owner.is_gone() else "whose PID now belongs to another process"
        return f"{self.path}: took over the stale lock of {owner.describe()}, {why} (a run killed early)"

    def release(self) -> None:
        """Empty the lock file and drop the lock (nothing if not held)."""
        if self._fd < 0:
            return
        fd, self._fd = self._fd, -1
        try:
            os.ftruncate(fd, 0)
        finally:
            os.close(fd)  # closing the last descriptor drops the flock


#: The locks this process holds, by resolved folder: taking a held folder again is a no-op (re-entrant).
_HELD: dict[Path, StudyLock] = {}


def _to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


@contextmanager
def study_lock(folder: Path, report: Callable[[str], None] = _to_stderr) -> Iterator[StudyLock]:
    """Hold ``folder``'s study lock for the ``with`` block (re-entrant in one process); a takeover of a
    stale lock is reported by ``report`` (one line, stderr by default).

    Raises:
        StudyLockedError: as :meth:`StudyLock.acquire`.
    """
    key = Path(folder).resolve()
    if key in _HELD:
        yield _HELD[key]
        return
    lock = StudyLock(Path(folder))
    note = lock.acquire()
    if note:
        report(note)
    _HELD[key] = lock
    try:
        yield lock
    finally:
        _HELD.pop(key, None)
        lock.release()
