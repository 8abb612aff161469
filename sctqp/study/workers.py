"""The study's local worker processes: one BLAS thread each, and gone as soon as their parent is.

A spawned worker of :class:`concurrent.futures.ProcessPoolExecutor` holds both ends of its task queue, so it
never sees an end of file when the parent dies: killed with SIGKILL, a study left its workers (and through
them the resource tracker of :mod:`multiprocessing`, which exits only when every holder of its pipe has)
running for good. :func:`worker_init` makes each worker follow its parent: on Linux the kernel sends it
SIGKILL when the parent dies (``PR_SET_PDEATHSIG``), and everywhere a daemon thread polls ``os.getppid()``
and ends the process once it changed (the worker was handed to another parent).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

__all__ = ["PARENT_POLL_S", "die_with_parent", "limit_threads", "worker_init"]

#: How often (s) a worker checks that its parent is still there (where the kernel does not tell it).
PARENT_POLL_S = 0.2
_PR_SET_PDEATHSIG = 1


def limit_threads() -> None:
    """One BLAS/OpenMP thread in this process (anchoring a skill takes seconds otherwise); MuJoCo on EGL."""
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = "1"
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass


def _kill_on_parent_death() -> bool:
    """Ask the Linux kernel for SIGKILL when the parent dies; False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):  # pragma: no cover - no libc or no prctl
        return False


def _watch(parent_pid: int, poll_s: float) -> None:
    while os.getppid() == parent_pid:
        time.sleep(poll_s)
    os._exit(1)  # the parent is gone: nobody reads this worker's results any more


def die_with_parent(parent_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """End this process (at once, without cleanup) when the process ``parent_pid`` ends.

    Args:
        parent_pid: the PID of this process's parent when it started it; poll_s: s between two checks.
    """
    _kill_on_parent_death()
    if os.getppid() != parent_pid:  # it died before the kernel was asked
        os._exit(1)
    threading.Thread(target=_watch, args=(parent_pid, poll_s), name="sctqp-parent-watch", daemon=True).start()


def worker_init(parent_pid: int) -> None:
    """A study worker's initialiser: :func:`limit_threads` and :func:`die_with_parent` (``parent_pid``)."""
    limit_threads()
    die_with_parent(parent_pid)
