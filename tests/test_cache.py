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
    # Threads inside builds of their own do not wait for each other: both build the
    # inner key at once (held at a barrier inside its build), and both must come back
    # with the one entry the cache keeps.
    cache = LRUCache(4)
    barrier = threading.Barrier(2, timeout=30)

    def inner():
        barrier.wait()
        return object()

    def outer(i):
        return cache.get(("outer", i), lambda: cache.get(("nlp", "mesh"), inner))
    got = run_in_threads(outer, 2)
    assert got[0] is got[1]
    assert cache.get(("nlp", "mesh"), object) is got[0]


def test_a_second_thread_waits_for_the_build_under_way():
    # Thread a builds the key and is held inside its build until thread b has
    # asked for the same key; b must wait for a's entry, not build its own.
    cache = LRUCache(4)
    inside, release = threading.Event(), threading.Event()
    builds, out = [], {}

    def build():
        builds.append(threading.current_thread().name)
        inside.set()
        release.wait(30)
        return object()
    a = threading.Thread(target=lambda: out.__setitem__("a", cache.get("nlp", build)), name="a")
    b = threading.Thread(target=lambda: out.__setitem__("b", cache.get("nlp", build)), name="b")
    a.start()
    assert inside.wait(30)
    b.start()
    b.join(0.5)                                     # b is waiting, not building
    assert b.is_alive() and builds == ["a"]
    release.set()
    a.join(30)
    b.join(30)
    assert builds == ["a"] and out["a"] is out["b"]


def test_nested_builds_of_two_threads_do_not_wait_for_each_other(run_in_threads):
    # Thread 0 builds "x", whose build needs "y"; thread 1 builds "y", whose build
    # needs "x"; each is inside its build when it asks for the other key.  Waiting
    # for each other would hang: a thread inside a build builds the other key itself.
    cache = LRUCache(4)
    both_inside = threading.Barrier(2, timeout=30)

    def builder(mine, other):
        def build():
            both_inside.wait()
            return (mine, cache.get(other, lambda: (other, None)))
        return build
    got = run_in_threads(lambda i: cache.get(("x", "y")[i], builder(*(("x", "y"), ("y", "x"))[i])),
                         2, timeout=60)
    assert got[0][0] == "x" and got[1][0] == "y"
    # Each key keeps one entry, which both threads see from now on.
    assert cache.get("x", object) is cache.get("x", object)
