"""Thread count of the BLAS inside CasADi's IPOPT/MUMPS.

CasADi's wheel ships its own OpenBLAS (``libcasadi-tp-openblas``), used by
MUMPS inside IPOPT.  On small NLPs like ours, BLAS threads only add
synchronisation: on a 2-core machine IPOPT ran about 45% slower with two
threads than with one, and parallelism across trajectories (joblib processes)
is the better use of the cores.  invoc therefore sets that library to one
thread before building the first solver.  Override with the environment
variable ``INVOC_SOLVER_THREADS`` or :func:`set_solver_threads`.
"""

from __future__ import annotations

import ctypes
import glob
import os

import casadi

__all__ = ["set_solver_threads", "apply_solver_threads"]

_state = {"threads": int(os.environ.get("INVOC_SOLVER_THREADS", "1")), "applied": None}


def _openblas():
    libs = sorted(glob.glob(os.path.join(os.path.dirname(casadi.__file__),
                                         "libcasadi-tp-openblas.so*")))
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
            return lib.openblas_set_num_threads
        except (OSError, AttributeError):
            continue
    return None


def set_solver_threads(n: int) -> None:
    """Set the number of BLAS threads IPOPT uses (default 1)."""
    if int(n) < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    _state["threads"] = int(n)
    _state["applied"] = None
    apply_solver_threads()


def apply_solver_threads() -> None:
    """Apply the configured thread count (idempotent, cheap)."""
    if _state["applied"] == _state["threads"]:
        return
    setter = _openblas()
    if setter is not None:
        setter(ctypes.c_int(_state["threads"]))
    _state["applied"] = _state["threads"]
