"""A small least-recently-used cache, the one memory bound for compiled objects.

Compiled CasADi Functions, NLP transcriptions and mapped Functions are built
once and reused; what is asked for with ever new keys (``solve_bvp`` asks for a
new length at every mesh it tries, mesh refinement makes a new mesh per step)
must not grow without bound.  Each *group* of keys (the first element of a
tuple key) keeps its ``size`` most recently used entries, so that a burst of
one kind of entry (mapped Functions) never evicts another kind (the NLP the
bi-level methods reuse at every iteration).

Threads may share a cache (a problem's, in a thread pool): a key is built
once, a second thread asking for it meanwhile waits for that build, except
a thread that is itself inside a build, which builds the key on its own
(builds nest, and only a thread that holds no build of its own waits, so no
two threads can wait for each other).  Concurrent builds of the same key,
which that exception allows, settle on the first entry stored.
"""

from __future__ import annotations

import threading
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
        self._pending: dict[Hashable, threading.Event] = {}   # keys being built
        self._lock = threading.Lock()

    def __getstate__(self):
        return {"size": self.size, "_groups": self._groups}

    def __setstate__(self, state):
        self.__init__(state["size"])
        self._groups = state["_groups"]

    @staticmethod
    def group_of(key: Hashable) -> Hashable:
        return key[0] if isinstance(key, tuple) and key else key

    def get(self, key: Hashable, build: Callable[[], Any], size: int | None = None) -> Any:
        """The entry for ``key``, built by ``build()`` if absent (then kept).

        ``size`` bounds the key's group more tightly than the default (for
        large entries such as NLPs with their IPOPT instances).
        """
        group = self._groups.setdefault(self.group_of(key), OrderedDict())
        mine = None
        while True:
            try:
                group.move_to_end(key)
                return group[key]
            except KeyError:
                pass
            with self._lock:
                pending = self._pending.get(key)
                if pending is None:
                    mine = self._pending[key] = threading.Event()
                    break
            if _inside_build():
                break                       # waiting here could close a cycle
            pending.wait()                  # then look again: the build may have failed
        _BUILDING.depth = _inside_build() + 1
        try:
            # A concurrent build of the same key (by a thread inside a build of
            # its own) settles on the first entry stored: a solver's warm start
            # recognises the NLP it came from by identity.
            value = group.setdefault(key, build())
            while len(group) > (self.size if size is None else min(int(size), self.size)):
                group.popitem(last=False)
        finally:
            _BUILDING.depth -= 1
            if mine is not None:            # stored (or failed): the waiting threads look again
                with self._lock:
                    del self._pending[key]
                mine.set()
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


#: How many builds the calling thread is inside (nested builds count each).
_BUILDING = threading.local()


def _inside_build() -> int:
    return getattr(_BUILDING, "depth", 0)
