"""A small least-recently-used cache, the one memory bound for compiled objects.

Compiled CasADi Functions, NLP transcriptions and mapped Functions are built
once and reused; what is asked for with ever new keys (``solve_bvp`` asks for a
new length at every mesh it tries, mesh refinement makes a new mesh per step)
must not grow without bound.  Each *group* of keys (the first element of a
tuple key) keeps its ``size`` most recently used entries, so that a burst of
one kind of entry (mapped Functions) never evicts another kind (the NLP the
bi-level methods reuse at every iteration).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

__all__ = ["LRUCache"]


class LRUCache:
    """Entries built on first use by ``build()``, least recently used out first.

    Parameters
    ----------
    size : int
        Entries kept per group.
    """

    def __init__(self, size: int = 128):
        self.size = int(size)
        self._groups: dict[Hashable, OrderedDict] = {}

    @staticmethod
    def group_of(key: Hashable) -> Hashable:
        return key[0] if isinstance(key, tuple) and key else key

    def get(self, key: Hashable, build: Callable[[], Any], size: int | None = None) -> Any:
        """The entry for ``key``, built by ``build()`` if absent (then kept).

        ``size`` bounds the key's group more tightly than the default (for
        large entries such as NLPs with their IPOPT instances).
        """
        group = self._groups.setdefault(self.group_of(key), OrderedDict())
        try:
            group.move_to_end(key)
            return group[key]
        except KeyError:
            pass
        value = build()
        # Threads that built the same key at once all use the first entry
        # stored (a solver's warm start recognises the NLP it came from by
        # identity), the others' builds are dropped; no lock is held while
        # building, since builds may nest.
        value = group.setdefault(key, value)
        while len(group) > (self.size if size is None else min(int(size), self.size)):
            group.popitem(last=False)
        return value

    def __contains__(self, key: Hashable) -> bool:
        return key in self._groups.get(self.group_of(key), ())

    def __len__(self) -> int:
        return sum(len(g) for g in self._groups.values())

    def count(self, group: Hashable) -> int:
        """Number of entries kept in ``group``."""
        return len(self._groups.get(group, ()))

    def clear(self, group: Hashable | None = None) -> None:
        """Drop every entry, or those of ``group``."""
        if group is None:
            self._groups.clear()
        else:
            self._groups.pop(group, None)
