"""A list whose items are made on first use: start-up pays only for the items it reads (a
large library's clips or layers are mostly not touched by the first frames)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

T = TypeVar("T")


class LazyList(Sequence[T]):
    """``size`` items, item ``i`` being ``make(i)``, made when first read and kept."""

    def __init__(self, size: int, make: Callable[[int], T]):
        self._make = make
        self._items: list[T | None] = [None] * size

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, i: int) -> T:  # type: ignore[override]  # items one at a time, no slices
        item = self._items[i]
        if item is None:
            item = self._items[i] = self._make(range(len(self))[i])
        return item

    def made(self) -> list[int]:
        """The indices of the items made so far."""
        return [i for i, item in enumerate(self._items) if item is not None]
