"""The errors-in-variables NLP cached with the data as parameters.

Reference: the same fit with the cache cleared (a fresh build of every NLP
for this call's data).  Cached and fresh solvers are the same NLP with the
same data, started from the same point, so IPOPT takes the same steps: the
weights, their standard errors and the goodness of fit agree to 1e-12.
"""

from __future__ import annotations

import numpy as np
import pytest

from invoc import fit, solve_forward
from invoc.observe import sample_trajectory
from invoc.systems import unicycle

TRUTH = np.array([1.0, 0.6, 0.3, 0.8])


@pytest.fixture(scope="module")
def exact():
    problem = unicycle()
    return problem, solve_forward(problem, TRUTH, [1.5, -2.0, 0.7])


def test_repeated_fit_reuses_the_solver_and_matches_a_fresh_build(exact):
    problem, obs = exact
    ranges = np.ptp(np.hstack([obs.x, obs.u]), axis=0)
    a, b = (sample_trajectory(obs, 0.2, noise_std=1e-2 * ranges, seed=s) for s in (1, 2))
    first = fit(problem, a, method="eiv")
    assert not first.extra["solver_cached"]
    second = fit(problem, b, method="eiv")          # new values, same times and channels
    assert second.extra["solver_cached"] and second.extra["initialization_solvers_cached"] == 1
    assert np.abs(second.weights - first.weights).max() > 1e-6   # it did see the new data
    problem.clear_cache("eiv")
    fresh = fit(problem, b, method="eiv")
    assert not fresh.extra["solver_cached"]
    np.testing.assert_allclose(second.weights, fresh.weights, rtol=0, atol=1e-12)
    np.testing.assert_allclose(second.standard_errors, fresh.standard_errors, rtol=1e-10,
                               atol=1e-14)
    assert second.goodness_of_fit == pytest.approx(fresh.goodness_of_fit, rel=1e-12)
    # Other channels are another NLP.
    pos = sample_trajectory(obs, 0.2, channels=["x1", "x2"], noise_std=1e-2 * ranges[:2],
                            seed=3)
    assert not fit(problem, pos, method="eiv").extra["solver_cached"]


def test_threads_fitting_with_one_cached_solver_get_their_own_fits(exact, run_in_threads):
    # Two threads fit new samples of one problem at once, both through its cached NLP
    # (the same sample times and channels): each fit must equal the same fit run alone.
    # Calls of one nlpsol from two threads at once crashed the interpreter before
    # invoc._interrupt.solve_nlp made them take turns.
    problem, obs = exact
    ranges = np.ptp(np.hstack([obs.x, obs.u]), axis=0)
    data = [sample_trajectory(obs, 0.2, noise_std=1e-2 * ranges, seed=s) for s in (11, 12)]
    alone = [fit(problem, d, method="eiv") for d in data]
    assert alone[1].extra["solver_cached"]
    out = run_in_threads(lambda i: fit(problem, data[i], method="eiv"), 2)
    for i in range(2):
        assert out[i].extra["solver_cached"]
        np.testing.assert_array_equal(out[i].weights, alone[i].weights)
        assert out[i].goodness_of_fit == alone[i].goodness_of_fit
