"""A value built on first use and then kept: how a KMP defers what its mean does not need.

A :class:`Lazy` never changes once built, so KMP copies share it safely; a build that raises leaves it unbuilt
(the next use raises again). The build function's inputs are released once the value exists.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Generic, TypeVar

T = TypeVar("T")
U = TypeVar("U")


class Lazy(Generic[T]):
    """``build()`` run on the first :meth:`get`, its result kept."""

    __slots__ = ("_build", "_value")

    def __init__(self, build: Callable[[], T]):
        self._build: Callable[[], T] | None = build
        self._value: T | None = None

    @classmethod
    def of(cls, value: T) -> Lazy[T]:
        """An already built value."""
        out: Lazy[T] = cls(partial(_constant, value))
        out.get()
        return out

    @property
    def ready(self) -> bool:
        """True once the value is built."""
        return self._build is None

    def get(self) -> T:
        """The value, built now if it was not yet."""
        build = self._build
        if build is not None:
            self._value = build()
            self._build = None  # release the inputs
        return self._value  # type: ignore[return-value]

    def then(self, step: Callable[[T], U]) -> Lazy[U]:
        """``step(value)``, built on first use (building this value first if needed)."""
        return Lazy(partial(_applied, step, self))


def _constant(value: T) -> T:
    return value


def _applied(step: Callable[[T], U], source: Lazy[T]) -> U:
    return step(source.get())
