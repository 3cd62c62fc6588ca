"""BLAS thread counts: one thread where threads only cost synchronisation.

Two OpenBLAS builds are loaded in an invoc process, and both are best run
with one thread on the small problems of IOC, leaving the cores to process
parallelism across observations and trials (``n_jobs``, ``--jobs``):

* CasADi's wheel ships its own OpenBLAS (``libcasadi-tp-openblas``), used by
  MUMPS inside IPOPT.  On a 2-core machine IPOPT ran about 45% slower with
  two threads than with one.  :func:`apply_solver_threads` sets it (process
  wide) to ``INVOC_SOLVER_THREADS`` (default 1) before the first solver is
  built; :func:`set_solver_threads` changes it.
* NumPy's and SciPy's OpenBLAS does the residual method's long, narrow
  banded factorizations (LAPACK ``dpbtrf``, e.g. 15000 unknowns with
  bandwidth 20 for a 1000-sample 5x3 LQR observation), which work in blocks
  of the bandwidth's size: the factorization took 14 ms with two threads
  against 2.3 ms with one.  :func:`single_blas_thread` uses OpenBLAS's
  thread-local setting (``openblas_set_num_threads_local``, OpenBLAS >=
  0.3.27, as in the NumPy and SciPy wheels) for the calling thread only and
  restores it on exit; where the symbol is missing it does nothing.
"""

from __future__ import annotations

import ctypes
import glob
import os
import re
from contextlib import contextmanager

__all__ = ["set_solver_threads", "apply_solver_threads", "single_blas_thread"]

_solver = {"threads": int(os.environ.get("INVOC_SOLVER_THREADS", "1")), "applied": None}
_LOCAL_SETTERS: list | None = None


def _library_files(folder: str) -> list[str]:
    """The OpenBLAS files of ``folder`` that the dynamic linker would load.

    CasADi's wheel holds three copies of its OpenBLAS (``.so``, ``.so.0``,
    ``.so.0.3``), not links; only the one named like its soname (``.so.0``)
    is what MUMPS links, and loading another would load a second, unused
    library.  Wheels with one file (NumPy's, SciPy's) use that one.
    """
    files = sorted(glob.glob(os.path.join(folder, "*openblas*.so*"))
                   + glob.glob(os.path.join(folder, "*openblas*.dylib")))
    soname = [f for f in files if re.search(r"\.so\.\d+$", f)]
    return soname or files


def _openblas_symbols(folders, symbol: str) -> list:
    """``symbol`` of every distinct OpenBLAS library found in ``folders``."""
    found, seen = [], set()
    for folder in folders:
        for path in _library_files(folder):
            real = os.path.realpath(path)
            if real in seen:
                continue
            seen.add(real)
            try:
                found.append(getattr(ctypes.CDLL(real), symbol))
            except (OSError, AttributeError):
                continue
    return found


def set_solver_threads(n: int) -> None:
    """Set the number of BLAS threads IPOPT (MUMPS) uses (default 1)."""
    if int(n) < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    _solver["threads"] = int(n)
    _solver["applied"] = None
    apply_solver_threads()


def apply_solver_threads() -> None:
    """Apply the configured thread count to CasADi's OpenBLAS (idempotent, cheap)."""
    if _solver["applied"] == _solver["threads"]:
        return
    import casadi
    for fn in _openblas_symbols([os.path.dirname(casadi.__file__)], "openblas_set_num_threads"):
        fn.argtypes, fn.restype = [ctypes.c_int], None
        fn(_solver["threads"])
    _solver["applied"] = _solver["threads"]


@contextmanager
def single_blas_thread():
    """Run the body with one OpenBLAS thread in this thread (NumPy's and SciPy's)."""
    global _LOCAL_SETTERS
    if _LOCAL_SETTERS is None:
        import numpy
        import scipy
        folders = []
        for mod in (numpy, scipy):
            base = os.path.dirname(mod.__file__)
            folders += [os.path.join(base, "..", f"{mod.__name__}.libs"),
                        os.path.join(base, ".dylibs")]
        _LOCAL_SETTERS = _openblas_symbols(folders, "openblas_set_num_threads_local")
        for fn in _LOCAL_SETTERS:
            fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
    previous = [fn(1) for fn in _LOCAL_SETTERS]
    try:
        yield
    finally:
        for fn, value in zip(_LOCAL_SETTERS, previous):
            fn(value)
