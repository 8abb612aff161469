"""One BLAS thread for results that must not depend on the process's thread settings.

Learning, anchoring and correcting skills round differently with one or several BLAS threads (the last bits
of a factorisation, amplified by the arm's contacts into different trials:
docs/decisions/0064-reproducible-trials.md). What is cached and shared (the pick's learned and anchored
skills) and every study trial is computed under :func:`one_blas_thread`. threadpoolctl comes with
scikit-learn; a limit costs about 2 ms (the loaded libraries are scanned each time, so one loaded later is
limited too).
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import ParamSpec, TypeVar

__all__ = ["one_blas_thread", "with_one_blas_thread"]

P = ParamSpec("P")
R = TypeVar("R")


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Within the block, every loaded BLAS library runs on one thread (restored after)."""
    from threadpoolctl import ThreadpoolController

    with ThreadpoolController().limit(limits=1, user_api="blas"):
        yield


def with_one_blas_thread(function: Callable[P, R]) -> Callable[P, R]:
    """``function`` run under :func:`one_blas_thread`."""

    @functools.wraps(function)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with one_blas_thread():
            return function(*args, **kwargs)

    return wrapper
