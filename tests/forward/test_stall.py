"""Early recognition of a stalled IPOPT solve (invoc.forward._stall, ``stall_iterations``)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from invoc import solve_forward
from invoc.errors import ForwardSolveError
from invoc.forward._stall import FLOOR_ITERATIONS, STALL_STATUS, UNBOUNDED_STATUS, StallMonitor
from invoc.systems import unicycle


def _feed(monitor, pairs):
    """Feed (objective, constraint violation) iterates as IPOPT's callback gets them (CasADi
    DMs, the unread iterate empty); return the stop flags."""
    flags = []
    for f, viol in pairs:
        arg = [ca.DM(), ca.DM(f), ca.DM(np.full(monitor.ng, viol))]
        flags.append(monitor.eval(arg)[0])
    return flags


def test_monitor_stops_after_window_iterations_without_progress():
    m = StallMonitor(3)
    m.reset(3)
    # Progress (violation halves, then objective drops), then a cycle going nowhere.
    pairs = [(10.0, 1.0), (10.0, 0.4), (9.0, 0.4), (9.5, 0.3), (9.2, 0.35), (9.4, 0.3),
             (9.1, 0.3)]
    assert _feed(m, pairs) == [0, 0, 0, 0, 0, 1, 1]
    assert m.stopped and m.longest == 4
    m.reset(None)                                   # watching only: never stops
    assert _feed(m, pairs) == [0] * len(pairs) and not m.stopped and m.longest == 4


def test_monitor_stops_after_a_run_of_objectives_below_its_floor():
    m = StallMonitor(2)
    m.reset(None, floor=-100.0)
    # A dip below the floor that comes back (a solve with a minimum), then a steady
    # fall (every step progress for the window): stopped at the FLOOR_ITERATIONS-th
    # consecutive iterate below the floor, not before.
    dip = [(10.0, 1.0), (-500.0, 0.5)] + [(-200.0, 0.4)] * (FLOOR_ITERATIONS - 2) + [(-90.0, 0.3)]
    fall = [(-101.0 - i, 0.2) for i in range(FLOOR_ITERATIONS + 1)]
    flags = _feed(m, dip + fall)
    assert flags == [0] * (len(dip) + FLOOR_ITERATIONS - 1) + [1, 1]
    assert m.stopped and m.status == UNBOUNDED_STATUS
    m.reset(None)                                   # no floor: never stops
    assert not any(_feed(m, dip + fall)) and not m.stopped and m.status is None


def test_monitor_counts_a_small_objective_decrease_as_no_progress():
    m = StallMonitor(1, rtol=1e-6)
    m.reset(2)
    assert _feed(m, [(1.0, 0.0), (1.0 - 1e-9, 0.0), (1.0 - 2e-9, 0.0)]) == [0, 0, 1]


@pytest.fixture(scope="module")
def case():
    problem = unicycle(4.0)
    return problem, np.array([1.0, 0.5, 0.8, 0.3]), np.array([1.0, -1.0, 0.5])


def test_watching_solve_is_bit_identical_to_a_plain_one(case):
    problem, c, x0 = case
    plain = solve_forward(problem, c, x0, intervals=10, degree=4)
    watched = solve_forward(problem, c, x0, intervals=10, degree=4, stall_iterations=10**6)
    assert watched.stats.iterations == plain.stats.iterations
    np.testing.assert_array_equal(watched.x, plain.x)
    np.testing.assert_array_equal(watched.u, plain.u)
    assert watched.stats.extra["longest_stall"] >= 0


def test_a_solve_stopped_for_stalling_fails_with_its_status(case):
    problem, c, x0 = case
    # A window of one iteration stops the first iteration without progress.
    watched = solve_forward(problem, c, x0, intervals=10, degree=4, stall_iterations=10**6)
    assert watched.stats.extra["longest_stall"] >= 1, "the case needs a step without progress"
    with pytest.raises(ForwardSolveError, match="Stalled"):
        solve_forward(problem, c, x0, intervals=10, degree=4, stall_iterations=1)
    tr = solve_forward(problem, c, x0, intervals=10, degree=4, stall_iterations=1,
                       raise_on_failure=False)
    assert tr.stats.status == STALL_STATUS and not tr.stats.success
    with pytest.raises(ValueError, match="stall_iterations"):
        solve_forward(problem, c, x0, stall_iterations=0)


def test_an_unbounded_problem_stops_at_the_floor_and_a_bounded_one_is_untouched(case):
    problem, c, x0 = case
    # A negative weight on the input's u^2 makes c^T phi unbounded below: IPOPT's
    # objective falls for its whole iteration budget (here 300 iterations).
    bad = np.array([1.0, 0.5, 0.8, -0.3])
    opts = dict(intervals=10, degree=4, ipopt_options={"max_iter": 300}, raise_on_failure=False)
    plain = solve_forward(problem, bad, x0, **opts)
    assert plain.stats.iterations == 300 and plain.stats.objective < -1e6
    floored = solve_forward(problem, bad, x0, objective_floor=-1e3, **opts)
    assert floored.stats.status == UNBOUNDED_STATUS and not floored.stats.success
    assert floored.stats.iterations < 100 and floored.stats.objective < -1e3
    with pytest.raises(ForwardSolveError, match="unbounded below"):
        solve_forward(problem, bad, x0, intervals=10, degree=4, objective_floor=-1e3)
    # A negative weight with a finite minimum (objective about -39), and a floor below it:
    # the same solve as without the floor.
    neg = np.array([-1.0, 0.5, 0.8, 0.3])
    a = solve_forward(problem, neg, x0, intervals=10, degree=4)
    b = solve_forward(problem, neg, x0, intervals=10, degree=4, objective_floor=-1e3)
    assert a.stats.objective < 0 and b.stats.iterations == a.stats.iterations
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)
    with pytest.raises(ValueError, match="objective_floor"):
        solve_forward(problem, c, x0, objective_floor=float("nan"))


def test_each_thread_keeps_its_own_record(run_in_threads):
    # Thread a sets a window of 3, then thread b resets the same monitor to watching
    # only; a's next iterates must still stop at its own window (one record shared by
    # both would have taken b's settings).
    import threading
    m = StallMonitor(1)
    a_set, b_set = threading.Event(), threading.Event()
    flags = {}
    same = [(1.0, 1.0)] * 6                          # no progress after the first

    def a():
        m.reset(3)
        a_set.set()
        b_set.wait(10)
        flags["a"] = _feed(m, same)
        flags["a_state"] = (m.window, m.stopped, m.status, m.longest)

    def b():
        a_set.wait(10)
        m.reset(None, floor=-1.0)
        b_set.set()
        flags["b"] = _feed(m, same)
        flags["b_state"] = (m.window, m.floor, m.stopped, m.longest)

    run_in_threads(lambda i: (a, b)[i](), 2)
    assert flags["a"] == [0, 0, 0, 1, 1, 1]
    assert flags["a_state"] == (3, True, STALL_STATUS, 5)
    assert flags["b"] == [0] * 6 and flags["b_state"] == (None, -1.0, False, 5)
    # The main thread has a record of its own, untouched by both.
    assert m.window is None and not m.stopped and m.longest == 0


def test_threads_solving_one_problem_at_once_keep_their_own_floor(case, monkeypatch,
                                                                  run_in_threads):
    # Two threads share the cached, monitored NLP of one problem on one mesh: one
    # solves an unbounded problem with an objective floor, the other a bounded one,
    # only watched.  The floor's thread resets the monitor first and the other second,
    # both before either solve starts (the order of two threads that call solve_forward
    # at the same moment); each must still get its own outcome, as when run alone.
    import threading
    problem, c, x0 = case
    bad = np.array([1.0, 0.5, 0.8, -0.3])
    opts = dict(intervals=10, degree=4, ipopt_options={"max_iter": 300}, raise_on_failure=False)
    alone_bad = solve_forward(problem, bad, x0, objective_floor=-1e3, **opts)
    alone_good = solve_forward(problem, c, x0, stall_iterations=10**6, **opts)
    assert alone_bad.stats.status == UNBOUNDED_STATUS and alone_good.stats.success

    original = StallMonitor.reset
    first_done, both_done = threading.Event(), threading.Barrier(2, timeout=30)

    def ordered_reset(self, window, floor=None):
        if threading.current_thread().name == "second":
            first_done.wait(30)
        original(self, window, floor)
        if threading.current_thread().name == "first":
            first_done.set()
        if threading.current_thread().name in ("first", "second"):
            both_done.wait()
    monkeypatch.setattr(StallMonitor, "reset", ordered_reset)
    calls = [lambda: solve_forward(problem, bad, x0, objective_floor=-1e3, **opts),
             lambda: solve_forward(problem, c, x0, stall_iterations=10**6, **opts)]
    out = run_in_threads(lambda i: calls[i](), 2, names=["first", "second"])
    for got, alone in zip(out, (alone_bad, alone_good)):
        assert got.stats.status == alone.stats.status
        assert got.stats.iterations == alone.stats.iterations
        assert got.stats.extra["longest_stall"] == alone.stats.extra["longest_stall"]
        np.testing.assert_array_equal(got.x, alone.x)
