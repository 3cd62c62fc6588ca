"""The bi-level methods' adaptive objective floor (invoc.ioc._bilevel.ForwardSolves)."""

from __future__ import annotations

import numpy as np

from invoc import solve_forward
from invoc.forward._stall import UNBOUNDED_STATUS
from invoc.ioc._bilevel import UNBOUNDED_FACTOR, ForwardSolves
from invoc.systems import unicycle


def test_the_floor_follows_the_successful_solves_and_stops_an_unbounded_candidate():
    problem = unicycle(4.0)
    x0 = np.array([1.0, -1.0, 0.5])
    obs = solve_forward(problem, [1.0, 0.5, 0.8, 0.3], x0, intervals=10, degree=4)
    opts = {"intervals": 10, "degree": 4, "ipopt_options": {"max_iter": 300}}
    solves = ForwardSolves(problem, [obs], opts, warm_start="none", stall="adaptive")
    first = solves.solve(np.array([1.0, 0.7, 0.8, 0.3]), 0, 0)
    assert first is not None and solves.given[-1]["objective_floor"] is None
    second = solves.solve(np.array([2.0, 0.5, 0.8, 0.3]), 0, 1)
    largest = max(abs(first.stats.objective), abs(second.stats.objective))
    assert solves.given[-1]["objective_floor"] == -UNBOUNDED_FACTOR * (1 + abs(first.stats.objective))
    # Unbounded below (negative input weight): stopped at the floor, long before
    # IPOPT's 300 iterations, and recorded as a failed solve.
    assert solves.solve(np.array([1.0, 0.5, 0.8, -0.3]), 0, 2) is None
    assert solves.given[-1]["objective_floor"] == -UNBOUNDED_FACTOR * (1 + largest)
    assert solves.failures[-1].status == UNBOUNDED_STATUS and solves.n_failed == 1
    # Without the adaptive mode there is no floor: the same candidate runs to max_iter.
    plain = ForwardSolves(problem, [obs], opts, warm_start="none", stall=None)
    plain.solve(np.array([1.0, 0.7, 0.8, 0.3]), 0, 0)
    assert plain.solve(np.array([1.0, 0.5, 0.8, -0.3]), 0, 1) is None
    assert plain.given[-1]["objective_floor"] is None
    assert plain.failures[-1].status == "Maximum_Iterations_Exceeded"
