"""Bounded per-process memos: a value computed once per key, the least recently used dropped first.

Every memo registers itself, so :func:`clear_all` gives the process what a fresh worker starts with
(benchmarks time that; tests check that a warm memo gives what a cold one computes).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

V = TypeVar("V")
_memos: list[Memo] = []


class Memo(Generic[V]):
    """At most ``size`` values by key; the key must hold everything the value is computed from."""

    def __init__(self, size: int):
        self.size = size
        self._values: OrderedDict[Hashable, V] = OrderedDict()
        _memos.append(self)

    def get(self, key: Hashable, make: Callable[[], V]) -> V:
        """The value of ``key``, made by ``make()`` the first time (an exception of ``make`` is not kept)."""
        if key in self._values:
            self._values.move_to_end(key)
            return self._values[key]
        value = self._values[key] = make()
        while len(self._values) > self.size:
            self._values.popitem(last=False)
        return value

    def __len__(self) -> int:
        return len(self._values)

    def clear(self) -> None:
        self._values.clear()


def clear_all() -> None:
    """Empty every memo of the process."""
    for memo in _memos:
        memo.clear()
