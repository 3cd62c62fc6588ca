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
