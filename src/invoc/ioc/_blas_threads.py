"""One BLAS thread for the residual method's small banded factorizations.

The direct solver factors a long, narrow banded matrix (LAPACK ``dpbtrf``,
e.g. 15000 unknowns with bandwidth 20 for a 1000-sample 5x3 LQR
observation).  ``dpbtrf`` works in blocks of the bandwidth's size, and with
more than one OpenBLAS thread every one of those tiny block operations pays
for thread synchronisation: on a 2-core machine the factorization took
14 ms with two threads against 2.3 ms with one, and a whole fit five times
as long.  The work of the method is parallel across observations instead
(``n_jobs`` worker processes).

:func:`single_blas_thread` uses OpenBLAS's *thread-local* setting
(``openblas_set_num_threads_local``, OpenBLAS >= 0.3.27, shipped in the
NumPy and SciPy wheels), so only the calling thread is affected and the
previous value is restored on exit.  Where the symbol is not found (other
BLAS builds) it does nothing.
"""

from __future__ import annotations

import ctypes
import glob
import os
from contextlib import contextmanager

__all__ = ["single_blas_thread"]

_SETTERS: list | None = None


def _find_setters() -> list:
    setters = []
    import numpy
    import scipy
    dirs = []
    for mod in (numpy, scipy):
        base = os.path.dirname(mod.__file__)
        dirs += [os.path.join(base, "..", f"{mod.__name__}.libs"), os.path.join(base, ".dylibs")]
    seen = set()
    for d in dirs:
        for path in sorted(glob.glob(os.path.join(d, "*openblas*"))):
            real = os.path.realpath(path)
            if real in seen:
                continue
            seen.add(real)
            try:
                fn = ctypes.CDLL(real).openblas_set_num_threads_local
            except (OSError, AttributeError):
                continue
            fn.restype = ctypes.c_int
            fn.argtypes = [ctypes.c_int]
            setters.append(fn)
    return setters


@contextmanager
def single_blas_thread():
    """Run the body with one OpenBLAS thread in this thread (NumPy's and SciPy's)."""
    global _SETTERS
    if _SETTERS is None:
        _SETTERS = _find_setters()
    previous = [fn(1) for fn in _SETTERS]
    try:
        yield
    finally:
        for fn, value in zip(_SETTERS, previous):
            fn(value)
