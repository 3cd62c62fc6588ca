"""Calling a CasADi Function on NumPy arrays without conversions (``Function.buffer``).

``fn.call([...])`` converts every NumPy argument to a CasADi matrix and every
result back; for a Function mapped over thousands of samples those copies
through Python lists cost more than the evaluation itself.  CasADi's buffer
interface lets the Function read its inputs from, and write its outputs
into, NumPy memory directly: the same evaluation, the same numbers.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Hashable

import casadi as ca
import numpy as np

__all__ = ["BufferedFunction", "buffered_per_thread"]


class BufferedFunction:
    """Evaluation of a CasADi Function on NumPy arrays without copies.

    Inputs are given flat in CasADi's column-major order (an ``(n, T)``
    input is a C-ordered ``(T, n)`` array); an input shorter than expected
    is repeated (a constant per stage or sample).  The results are flat
    arrays of each output's nonzeros (every entry, in column-major order,
    for a dense output: densify a sparse one in the Function), overwritten
    by the next call: copy what must outlive it.  Not thread-safe (one
    instance per thread).
    """

    def __init__(self, fn: ca.Function):
        self.fn = fn
        #: ``(rows, cols)`` of each output, and whether all are dense (asked
        #: once: each query is a call through SWIG).
        self.shapes_out = tuple(tuple(fn.size_out(i)) for i in range(fn.n_out()))
        self.dense_out = all(fn.sparsity_out(i).is_dense() for i in range(fn.n_out()))
        self._buf, self._eval = fn.buffer()
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self.args):
            if a.size:
                self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *inputs) -> list[np.ndarray]:
        for a, v in zip(self.args, inputs):
            if not a.size:
                continue
            v = np.asarray(v, dtype=float).ravel()
            a.reshape(-1, v.size)[:] = v
        return self.evaluate()

    def evaluate(self) -> list[np.ndarray]:
        """Evaluate on :attr:`args` as they are: for callers that write the
        inputs in place (an ODE right-hand side called thousands of times
        saves the copies of :meth:`__call__`)."""
        self._eval()
        return self.res

    def stats(self) -> dict:
        """The Function's ``stats()`` of the last call (e.g. an nlpsol's IPOPT status)."""
        return self._buf.stats()


def buffered_per_thread(cache: Callable, key: tuple, fn: ca.Function) -> BufferedFunction:
    """This thread's :class:`BufferedFunction` of ``fn``, kept in ``cache`` under ``key``.

    ``cache(key, build)`` is a problem's :meth:`~invoc.OptimalControlProblem.cache`.
    The buffers hold a call's arguments and results, so threads sharing a
    problem (a Dask worker with ``processes=False``) each get their own.
    """
    return cache((*key, threading.get_ident()), lambda: BufferedFunction(fn))
