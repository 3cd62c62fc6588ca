"""Tests of Mombaur et al.'s bi-level method (invoc.ioc.mombaur).

Observations are exact LQR optima from an independent Riccati integration
(_bilevel_helpers.lqr_observation); errors are measured by invoc.metrics
with fresh forward solves; forward solves are counted by a stand-in for the
solver that the method calls.
"""

from __future__ import annotations

import numpy as np
import pytest
from _bilevel_helpers import fit_each_counted, walkthrough_case, install_counter, lqr_observation, random_lqr, walkthrough

from invoc import Trajectory, fit
from invoc.ioc.mombaur import fit_mombaur
from invoc.metrics import evaluate, predict, trajectory_error
from invoc.systems import linear_quadratic

HISTORY_FIELDS = {"iteration", "weights", "trajectory_error", "n_forward_solves", "progress"}


@pytest.fixture(scope="module")
def walk():
    return walkthrough_case()


@pytest.fixture(scope="module")
def walk_fits(walk):
    """One fit per observation of the walk-through, with the solves counted."""
    problem, observations, _ = walk
    return fit_each_counted(problem, observations, "mombaur")


def test_walkthrough_recovers_each_cost(walk, walk_fits):
    problem, observations, costs = walk
    for (res, _), obs, c in zip(walk_fits, observations, costs):
        assert res.success, res.message
        assert res.method == "mombaur" and res.normalization == "first"
        assert res.weights[0] == 1.0
        ev = evaluate(problem, res.weights, obs, c)
        assert ev["trajectory_error"] < 1e-3
        # Perfect observations: the weights themselves are found too.
        assert ev["parameter_error"] < 1e-6


def test_walkthrough_terminates_by_its_tolerances(walk_fits):
    k = 3
    for res, _ in walk_fits:
        # Converged (xatol/fatol met) well inside the fminsearch-style caps.
        assert "terminated successfully" in res.message
        assert 0 < res.n_iterations < 200 * (k - 1)
        assert res.extra["n_evaluations"] < 200 * (k - 1)
        # The simplex has collapsed: the last iterations' best values agree.
        last = [h["trajectory_error"] for h in res.history[-5:]]
        assert max(last) - min(last) <= res.options["fatol"]


def test_walkthrough_counts_and_history(walk_fits):
    for res, calls in walk_fits:
        assert res.n_forward_solves == calls
        assert res.n_failed_forward_solves == 0
        # One evaluation is one forward solve here (one observation).
        assert res.extra["n_evaluations"] == calls
        assert len(res.history) == res.n_iterations + 1 > 1
        assert [h["iteration"] for h in res.history] == list(range(res.n_iterations + 1))
        np.testing.assert_array_equal(res.history[0]["weights"],
                                      res.options["initial_weights"])
        for rec in res.history:
            assert set(rec) == HISTORY_FIELDS
            assert rec["weights"].shape == (3,)
        # Nelder-Mead's best vertex never gets worse.
        errs = np.array([h["trajectory_error"] for h in res.history])
        assert np.all(np.diff(errs) <= 0)
        assert res.history[-1]["trajectory_error"] == pytest.approx(res.residual, rel=1e-12)
        assert [h["n_forward_solves"] for h in res.history] == sorted(
            h["n_forward_solves"] for h in res.history)


def test_history_objective_is_the_trajectory_error(walk):
    """The recorded objective equals an independent forward solve's error."""
    problem, observations, _ = walk
    res = fit_mombaur(problem, observations[0], max_iterations=6)
    assert not res.success and "Maximum number of iterations" in res.message
    assert res.n_iterations == 6
    rec = res.history[2]
    pred = predict(problem, rec["weights"], observations[0])
    assert rec["trajectory_error"] == pytest.approx(trajectory_error(pred, observations[0]),
                                                    rel=1e-6)


def test_lqr_5x3():
    A, B, c, x0 = random_lqr(np.random.default_rng(1))
    problem = linear_quadratic(A, B)
    obs = lqr_observation(A, B, c, x0)
    res = fit(problem, obs, method="mombaur", xatol=1e-2, fatol=1e-5)
    assert res.success, res.message
    assert res.n_iterations < 200 * 7
    assert evaluate(problem, res.weights, obs)["trajectory_error"] < 1e-3


def test_two_observations_sum_the_errors(walk):
    problem, observations, costs = walk
    A, B, _, _ = walkthrough()
    c = costs[1]
    obs = [observations[1], lqr_observation(A, B, c, np.array([1.5, 0.5]))]
    with pytest.MonkeyPatch.context() as mp:
        counter = install_counter(mp)
        res = fit(problem, obs, method="mombaur")
    assert res.success
    assert res.n_forward_solves == counter.calls == 2 * res.extra["n_evaluations"]
    ev = evaluate(problem, res.weights, obs, c)
    assert ev["trajectory_error"] < 1e-3
    # The objective is the sum over observations (eq. 2.3).
    total = sum(trajectory_error(predict(problem, res.history[-1]["weights"], o), o)
                for o in obs)
    assert res.residual == pytest.approx(total, rel=1e-6)


def test_forced_failures_are_survived_and_counted(walk, monkeypatch):
    problem, observations, costs = walk
    # Call 5 fails and so does its retry (call 6): that candidate is bad.
    # Call 12 fails, its retry (13) succeeds.  Every weight with
    # c2 > 0.8 c1 fails too (twice: the retry as well), which the initial simplex
    # reaches.
    counter = install_counter(monkeypatch, fail_on={5, 6, 12},
                              fail_if=lambda w: w[1] > 0.8 * w[0])
    res = fit(problem, observations[0], method="mombaur")
    assert res.n_forward_solves == counter.calls
    assert res.n_failed_forward_solves == counter.failed > 3
    assert len(res.extra["failures"]) == counter.failed
    assert all(f["status"] == "Forced_Failure" for f in res.extra["failures"])
    bad = [e for e in res.extra["evaluations"] if e["status"] != "ok"]
    assert bad and all(e["trajectory_error"] == np.inf for e in bad)
    assert res.success
    assert evaluate(problem, res.weights, observations[0])["trajectory_error"] < 1e-3


def test_every_solve_failing_is_reported_not_raised(walk, monkeypatch):
    problem, observations, _ = walk
    counter = install_counter(monkeypatch, fail_if=lambda w: True)
    res = fit(problem, observations[0], method="mombaur", max_evaluations=10)
    assert not res.success and "failed" in res.message
    assert res.n_forward_solves == counter.calls == res.n_failed_forward_solves
    assert res.residual == np.inf


def test_seed_and_initial_weights(walk):
    problem, observations, _ = walk
    a = fit_mombaur(problem, observations[0], seed=7, max_iterations=3)
    b = fit_mombaur(problem, observations[0], seed=7, max_iterations=3)
    c = fit_mombaur(problem, observations[0], seed=8, max_iterations=3)
    np.testing.assert_array_equal(a.options["initial_weights"], b.options["initial_weights"])
    assert [h["trajectory_error"] for h in a.history] == [h["trajectory_error"]
                                                           for h in b.history]
    assert not np.allclose(a.options["initial_weights"], c.options["initial_weights"])
    w0 = np.array([2.0, 1.0, 1.0])
    d = fit_mombaur(problem, observations[0], initial_weights=w0, max_iterations=1)
    np.testing.assert_array_equal(d.options["initial_weights"], w0)
    # The fixed weight keeps its initial value during the search.
    assert d.history[0]["weights"][0] == 2.0


def test_bad_input(walk):
    problem, observations, _ = walk
    obs = observations[0]
    with pytest.raises(ValueError, match="initial_weights must be positive"):
        fit_mombaur(problem, obs, initial_weights=[1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="normalization_index"):
        fit_mombaur(problem, obs, normalization_index=3)
    with pytest.raises(ValueError, match=r"forward_options may not set \['x0'\]"):
        fit_mombaur(problem, obs, forward_options={"x0": [0.0, 0.0]})
    with pytest.raises(ValueError, match="forward_warm_start"):
        fit_mombaur(problem, obs, forward_warm_start="best")
    with pytest.raises(ValueError, match="observation 1 spans"):
        fit_mombaur(problem, [obs, obs.resample(np.linspace(0.0, 5.0, 50))])
    with pytest.raises(ValueError, match="observation 0 is a"):
        fit_mombaur(problem, [problem])
    wrong = Trajectory(obs.t, np.hstack([obs.x, obs.x[:, :1]]), obs.u)
    with pytest.raises(ValueError, match="observation 1 has n=3 states"):
        fit_mombaur(problem, [obs, wrong])
    with pytest.raises(TypeError):
        fit(problem, obs, method="mombaur", tolerance=1e-3)


def test_section_2_4_1_pattern_on_the_walkthrough(walk, walk_fits, monkeypatch):
    """Mombaur uses the most forward solves, the residual method none (fig. 2.5)."""
    problem, observations, _ = walk
    for (mom, _), obs in zip(walk_fits, observations):
        others = {}
        for method in ("abbeel", "ratliff", "residual"):
            counter = install_counter(monkeypatch)
            res = fit(problem, obs, method=method)
            others[method] = res.n_forward_solves
            if method != "residual":
                assert res.n_forward_solves == counter.calls
        assert others["residual"] == 0
        assert mom.n_forward_solves > max(others["abbeel"], others["ratliff"])
