"""The thread-local one-BLAS-thread guard of the residual method."""

from invoc.ioc import _blas_threads
from invoc.ioc._blas_threads import single_blas_thread


def test_sets_one_thread_and_restores():
    with single_blas_thread():
        pass
    setters = _blas_threads._SETTERS
    assert isinstance(setters, list)
    if not setters:  # a BLAS without the thread-local setting: nothing to check
        return
    before = [fn(3) for fn in setters]          # put a known value in place
    with single_blas_thread():
        inside = [fn(1) for fn in setters]      # returns the value in force
    after = [fn(b) for fn, b in zip(setters, before)]
    assert inside == [1] * len(setters)
    assert after == [3] * len(setters)
