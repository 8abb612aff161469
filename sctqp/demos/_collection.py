"""The immutable sequence behind DemonstrationSet and OrientationDemonstrationSet (validation, slicing)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from typing import ClassVar, Generic, Self, TypeVar, overload

from sctqp.errors import InvalidDemonstrationError

__all__ = ["DemonstrationCollection"]

Item = TypeVar("Item")


class DemonstrationCollection(Sequence[Item], Generic[Item]):
    """An ordered, immutable collection of at least one ``item_type`` (a subclass sets ``item_type`` and
    ``item_label``, the name used in messages). Items need ``n_samples`` and ``name``."""

    item_type: ClassVar[type]
    item_label: ClassVar[str]

    def __init__(self, demonstrations: Iterable[Item]):
        demos = list(demonstrations)
        label = self.item_label
        if not demos:
            raise InvalidDemonstrationError(f"a set of {label}s needs at least 1 {label}, got 0")
        for i, d in enumerate(demos):
            if not isinstance(d, self.item_type):
                raise InvalidDemonstrationError(
                    f"{label} {i}: expected a {self.item_type.__name__}, got {type(d).__name__}"
                )
        self._demos: tuple[Item, ...] = tuple(demos)

    @overload
    def __getitem__(self, index: int) -> Item: ...
    @overload
    def __getitem__(self, index: slice) -> Self: ...
    def __getitem__(self, index: int | slice) -> Item | Self:
        if isinstance(index, slice):
            return type(self)(self._demos[index])
        return self._demos[index]

    def __len__(self) -> int:
        return len(self._demos)

    def __iter__(self) -> Iterator[Item]:
        return iter(self._demos)

    def __repr__(self) -> str:
        lengths = [d.n_samples for d in self._demos]  # type: ignore[attr-defined]
        return f"{type(self).__name__}(n_demos={len(self)}, samples={min(lengths)}..{max(lengths)})"

    @property
    def names(self) -> list[str]:
        return [d.name for d in self._demos]  # type: ignore[attr-defined]
