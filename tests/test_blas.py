"""BLAS thread control: the setters are found and do what they say.

Reference: OpenBLAS's own getters (``openblas_get_num_threads``) and the
previous value each thread-local setter returns.
"""

import os

import casadi

from invoc import _blas
from invoc._blas import set_solver_threads, single_blas_thread


def test_solver_threads_reach_casadis_openblas():
    from invoc import solve_forward
    from invoc.systems import unicycle
    solve_forward(unicycle(), [1.0, 1.0, 1.0, 1.0], [1.0, 0.0, 0.0])   # loads MUMPS
    folder = os.path.dirname(casadi.__file__)
    with open("/proc/self/maps") as fh:
        loaded = {line.split()[-1] for line in fh if "openblas" in line and folder in line}
    # Exactly one CasADi OpenBLAS is loaded (the one MUMPS links), and it is ours.
    assert len(loaded) == 1
    getters = _blas._openblas_symbols([folder], "openblas_get_num_threads")
    assert len(getters) == 1
    try:
        set_solver_threads(2)
        assert getters[0]() == 2
    finally:
        set_solver_threads(1)
    assert getters[0]() == 1


def test_single_blas_thread_sets_one_and_restores():
    with single_blas_thread():
        pass
    setters = _blas._LOCAL_SETTERS
    # The NumPy and SciPy wheels ship OpenBLAS >= 0.3.27 with the thread-local setter.
    assert setters
    before = [fn(3) for fn in setters]          # put a known value in place
    with single_blas_thread():
        inside = [fn(1) for fn in setters]      # returns the value in force
    after = [fn(b) for fn, b in zip(setters, before)]
    assert inside == [1] * len(setters)
    assert after == [3] * len(setters)
