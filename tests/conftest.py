"""Fixtures shared by the whole suite."""

from __future__ import annotations

import threading

import pytest


def _run_in_threads(work, count: int, *, names=None, timeout: float = 300.0) -> list:
    """``work(i)`` for ``i < count``, each in its own thread, all started at once.

    Returns the results in order.  An exception raised in a thread is raised
    here (a thread's failure would otherwise show only as a missing result),
    and so is a thread still running after ``timeout`` seconds.
    """
    results, errors = [None] * count, []

    def target(i):
        try:
            results[i] = work(i)
        except BaseException as exc:            # noqa: BLE001 - re-raised below
            errors.append(exc)
    threads = [threading.Thread(target=target, args=(i,),
                                name=names[i] if names else f"worker{i}")
               for i in range(count)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout)
    if any(t.is_alive() for t in threads):
        raise AssertionError(f"a thread did not finish within {timeout} s")
    if errors:
        raise errors[0]
    return results


@pytest.fixture
def run_in_threads():
    """:func:`_run_in_threads`: concurrent work for the thread-safety tests."""
    return _run_in_threads
