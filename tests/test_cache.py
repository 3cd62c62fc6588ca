"""The least-recently-used store of compiled objects (invoc._cache.LRUCache)."""

from __future__ import annotations

import threading

from invoc._cache import LRUCache


def test_groups_keep_their_most_recently_used_entries():
    cache = LRUCache(2)
    built = []

    def build(v):
        built.append(v)
        return v
    for k in ("a", "b", "a", "c"):                  # "b" is the least recently used
        assert cache.get(("g", k), lambda k=k: build(k)) == k
    assert built == ["a", "b", "c"] and cache.count("g") == 2
    assert ("g", "b") not in cache and ("g", "a") in cache and ("g", "c") in cache
    assert cache.get(("other", 1), lambda: 1) == 1 and cache.count("g") == 2
    assert cache.get(("g", "x"), lambda: "x", size=1) == "x" and cache.count("g") == 1


def test_threads_that_build_one_key_at_once_share_the_first_entry(run_in_threads):
    # Both threads miss the key and build it at the same time (held at a barrier
    # inside build); both must come back with the one object the cache keeps.
    cache = LRUCache(4)
    barrier = threading.Barrier(2, timeout=30)

    def build():
        barrier.wait()
        return object()
    got = run_in_threads(lambda i: cache.get(("nlp", "mesh"), build), 2)
    assert got[0] is got[1]
    assert cache.get(("nlp", "mesh"), object) is got[0]
