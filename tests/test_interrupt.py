"""Ctrl-C stops solves, fits and experiment units with KeyboardInterrupt.

CasADi catches SIGINT inside IPOPT and reports the solve as an ordinary
failure (status ``NonIpopt_Exception_Thrown``); without invoc's handling a
fit carried on after Ctrl-C and an experiment stored the unit as failed for
good.  Each test interrupts a solve that would otherwise run for minutes
(IPOPT with unreachable tolerances), from a timer thread, so the signal
lands inside IPOPT.
"""

import contextlib
import os
import signal
import sqlite3
import threading
import time

import numpy as np
import pytest

import invoc
from invoc.experiments.runner import run_units
from invoc.experiments.store import ResultStore
from invoc.systems import unicycle

#: Tolerances IPOPT cannot reach: on the default mesh the solve runs for
#: thousands of iterations (many seconds) unless interrupted.
ENDLESS = {"tol": 1e-300, "acceptable_iter": 0, "acceptable_tol": 1e-300,
           "constr_viol_tol": 1e-300, "dual_inf_tol": 1e-300, "compl_inf_tol": 1e-300,
           "max_iter": 3000}
W, X0 = [1.0, 1.0, 1.0, 0.01], [3.0, -3.0, 2.5]


@contextlib.contextmanager
def _sigint_after(seconds):
    """SIGINT to this process after ``seconds``, never after the block has ended.

    A signal left pending would interrupt whatever test runs next.
    """
    timer = threading.Timer(seconds, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        timer.join()
        try:                 # a signal sent just before the cancel lands here
            time.sleep(0.1)
        except KeyboardInterrupt:
            pass


def _endless_solve(problem, **kwargs):
    return invoc.solve_forward(problem, W, X0, ipopt_options=ENDLESS,
                               **kwargs)


def _build_endless(problem):
    """Build (and cache) the endless NLP, so that a later signal lands inside IPOPT."""
    try:
        with _sigint_after(0.3):
            _endless_solve(problem, raise_on_failure=False)
    except KeyboardInterrupt:
        pass


def test_ctrl_c_inside_ipopt_raises_keyboard_interrupt():
    problem = unicycle()
    _build_endless(problem)                     # build outside the timing
    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt), _sigint_after(0.5):
        _endless_solve(problem)
    assert time.perf_counter() - start < 30, "the solve must stop at the interrupt"
    # The handler is restored: the next solve works as usual.
    assert invoc.solve_forward(problem, [1.0, 1.0, 1.0, 1.0], [1.0, -1.0, 0.5]).stats.success


_PROBLEM = unicycle()


def _endless_worker(unit):
    if unit["i"] == 1:
        with _sigint_after(0.5):
            _endless_solve(_PROBLEM)          # prebuilt: the signal lands in IPOPT
    else:
        invoc.solve_forward(_PROBLEM, [1.0, 1.0, 1.0, 1.0], [1.0, -1.0, 0.5])
    return {"value": float(unit["i"])}


def test_interrupted_unit_is_not_stored(tmp_path):
    units = [{"key": f"u{i}", "i": i} for i in range(3)]
    _build_endless(_PROBLEM)
    with ResultStore(tmp_path / "results.sqlite") as store:
        with pytest.raises(KeyboardInterrupt):
            run_units("toy", {}, units, _endless_worker, store=store, progress=False)
        done = store.finished("toy", next(iter(_hashes(tmp_path / "results.sqlite"))))
    # Unit 0 finished and is kept; the interrupted unit 1 is not stored at all
    # (not as failed), and unit 2 never ran.
    assert sorted(done) == ["u0"]


def _hashes(path):
    # Read the file with sqlite3 itself, not through the store under test.
    with contextlib.closing(sqlite3.connect(path)) as con:
        return {h for (h,) in con.execute("SELECT DISTINCT config_hash FROM units")}


def test_ctrl_c_stops_a_fit():
    problem = unicycle()
    exact = invoc.solve_forward(problem, W, X0)
    options = {"ipopt_options": ENDLESS}
    _build_endless(problem)
    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt), _sigint_after(1.0):
        invoc.fit(problem, exact, method="mombaur", max_evaluations=3, forward_options=options)
    assert time.perf_counter() - start < 30


def test_one_solver_called_from_two_threads_at_once(run_in_threads):
    # solve_nlp makes calls of one nlpsol take turns: two threads calling it at once
    # through CasADi's call interface crashed the interpreter.  Each thread's
    # solution and statistics are those of its solve alone.
    import casadi as ca
    from invoc._interrupt import solve_nlp
    x, p = ca.SX.sym("x", 40), ca.SX.sym("p")
    f = ca.sumsqr(x - p) + p * ca.sum1(ca.sin(x) ** 2) ** 2
    solver = ca.nlpsol("s", "ipopt", {"x": x, "p": p, "f": f},
                       {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0})

    def solve(pv):
        sol, st = solve_nlp(solver, x0=np.zeros(40), p=pv)
        return st["iter_count"], st["return_status"], np.asarray(sol["x"]).ravel()
    alone = {pv: solve(pv) for pv in (0.1, 30.0)}
    assert alone[0.1][0] != alone[30.0][0]              # distinguishable statistics
    values = list(alone)
    for _ in range(20):
        out = dict(zip(values, run_in_threads(lambda i: solve(values[i]), 2)))
        for pv, (iters, status, xs) in alone.items():
            assert out[pv][:2] == (iters, status)
            np.testing.assert_array_equal(out[pv][2], xs)
