"""Tests of Abbeel and Ng's max-margin method (invoc.ioc.abbeel).

Observations are exact LQR optima from an independent Riccati integration;
the cone program (2.6) is checked against SciPy's SLSQP on the same
problem; the selected candidate is checked by fresh forward solves.
"""

from __future__ import annotations

import numpy as np
import pytest
from _bilevel_helpers import fit_each_counted, walkthrough_case, install_counter, lqr_observation, random_lqr, walkthrough
from scipy.optimize import minimize

from invoc import IOCSolveError, fit
from invoc.ioc.abbeel import max_margin, fit_abbeel
from invoc.metrics import evaluate, predict
from invoc.systems import linear_quadratic

HISTORY_FIELDS = {"iteration", "weights", "margin", "feature_error", "n_forward_solves",
                  "progress"}


@pytest.fixture(scope="module")
def walk():
    return walkthrough_case()


@pytest.fixture(scope="module")
def walk_fits(walk):
    """One fit per observation of the walk-through, with the solves counted."""
    problem, observations, _ = walk
    return fit_each_counted(problem, observations, "abbeel")


def test_walkthrough_feature_error(walk, walk_fits):
    problem, observations, costs = walk
    for (res, _), obs, c in zip(walk_fits, observations, costs):
        assert res.success, res.message
        assert evaluate(problem, res.weights, obs, c)["feature_error"] < 1e-2


def test_walkthrough_terminates_by_margin(walk_fits):
    for res, _ in walk_fits:
        margins = res.extra["margins"]
        assert margins[-1] <= res.extra["epsilon"] < margins[:-1].min()
        assert res.n_iterations == len(margins) < res.options["max_iterations"]
        # epsilon is relative to ||mu*|| by default.
        mu_star = res.extra["observed_feature_vector"]
        assert res.extra["epsilon"] == pytest.approx(1e-4 * np.linalg.norm(mu_star))
        assert all(st.startswith("optimal") for st in res.extra["cone_program_status"])


def test_walkthrough_counts_and_history(walk_fits):
    for res, calls in walk_fits:
        assert res.n_forward_solves == calls
        # One forward solve per iteration but the last (the margin test comes
        # first), plus the initial guess's.
        assert calls == res.n_iterations
        assert res.n_failed_forward_solves == 0
        assert len(res.history) == res.n_iterations + 1
        for i, rec in enumerate(res.history):
            assert set(rec) == HISTORY_FIELDS and rec["iteration"] == i
        assert np.isnan(res.history[0]["margin"])
        np.testing.assert_allclose([h["margin"] for h in res.history[1:]],
                                   res.extra["margins"])
        # Every forward-solved candidate is nonnegative with unit norm.
        W = res.extra["candidate_weights"]
        assert np.all(W >= 0)
        np.testing.assert_allclose(np.linalg.norm(W, axis=1), 1.0, rtol=1e-9)


def test_selected_candidate_is_closest_by_fresh_solves(walk, walk_fits):
    problem, observations, _ = walk
    res, _ = walk_fits[1]
    obs = observations[1]
    mu_star = obs.feature_vector(problem)
    np.testing.assert_allclose(res.extra["observed_feature_vector"], mu_star, rtol=1e-12)
    dist = [np.sum((predict(problem, w, obs).feature_vector(problem) - mu_star) ** 2)
            for w in res.extra["candidate_weights"]]
    assert int(np.argmin(dist)) == res.extra["selected"]
    assert res.residual == pytest.approx(min(dist), rel=1e-6)
    np.testing.assert_allclose(res.weights,
                               res.extra["candidate_weights"][res.extra["selected"]]
                               / res.extra["candidate_weights"][res.extra["selected"]][0])


def test_cone_program_matches_slsqp():
    """Problem (2.6) solved by Clarabel against SLSQP on the same problem."""
    rng = np.random.default_rng(4)
    mu_star = rng.uniform(1, 2, 4)
    # Candidates mostly costlier than the observation: a positive margin,
    # and then a unique optimum on ||c|| = 1.
    mus = mu_star + rng.uniform(-0.3, 1.0, (6, 4))
    c, m, status = max_margin(mu_star, mus, True, {})
    assert status == "optimal" and m > 0.1
    cons = [{"type": "ineq", "fun": lambda z, j=j: (mus[j] - mu_star) @ z[:4] - z[4]}
            for j in range(6)]
    cons.append({"type": "ineq", "fun": lambda z: 1.0 - z[:4] @ z[:4]})
    ref = minimize(lambda z: -z[4], np.r_[np.full(4, 0.25), -1.0], method="SLSQP",
                   constraints=cons, bounds=[(0, None)] * 4 + [(None, None)],
                   options={"ftol": 1e-12, "maxiter": 500})
    assert ref.success
    assert m == pytest.approx(ref.x[4], abs=1e-7)
    np.testing.assert_allclose(c, ref.x[:4], atol=1e-5)
    # The margin is what the weights achieve.
    assert m == pytest.approx(np.min((mus - mu_star) @ c), abs=1e-7)
    # Without c >= 0, and with every candidate well below the observation in
    # feature 0, the best margin needs a negative weight there: the direction
    # that would make the forward problem unbounded.
    mus[:, 0] -= 1.5
    c, m, _ = max_margin(mu_star, mus, True, {})
    c_free, m_free, _ = max_margin(mu_star, mus, False, {})
    ref_free = minimize(lambda z: -z[4], np.r_[np.full(4, 0.25), -1.0], method="SLSQP",
                        constraints=cons, options={"ftol": 1e-12, "maxiter": 500})
    assert m_free == pytest.approx(ref_free.x[4], abs=1e-7)
    assert m_free > m + 1e-3 and np.min(c_free) < 0


def test_lqr_5x3():
    A, B, c, x0 = random_lqr(np.random.default_rng(1))
    problem = linear_quadratic(A, B)
    obs = lqr_observation(A, B, c, x0)
    res = fit(problem, obs, method="abbeel")
    assert res.success, res.message
    assert evaluate(problem, res.weights, obs)["feature_error"] < 1e-2


def test_projection_variant(walk):
    problem, observations, costs = walk
    res = fit_abbeel(problem, observations[2], variant="projection", tol=5e-3)
    assert res.success, res.message
    # ||mu* - mu_bar|| never grows: each step projects onto a segment that
    # contains the previous mu_bar.
    margins = res.extra["margins"]
    assert np.all(np.diff(margins) <= 1e-12)
    assert evaluate(problem, res.weights, observations[2])["feature_error"] < 1e-2
    # The first projection-method weights are mu^(0) - mu*, clipped at 0 and
    # at the weight floor (1e-2 of the largest weight), unit norm.
    mu_star = res.extra["observed_feature_vector"]
    w1 = np.maximum(res.extra["feature_vectors"][0] - mu_star, 0)
    w1 = np.maximum(w1, 1e-2 * w1.max())
    np.testing.assert_allclose(res.history[1]["weights"], w1 / np.linalg.norm(w1),
                               rtol=1e-12)


def test_two_observations_average_feature_vectors(walk):
    problem, observations, costs = walk
    A, B, _, _ = walkthrough()
    obs = [observations[0], lqr_observation(A, B, costs[0], np.array([1.0, 1.0]))]
    res = fit(problem, obs, method="abbeel")
    np.testing.assert_allclose(res.extra["observed_feature_vector"],
                               np.mean([o.feature_vector(problem) for o in obs], axis=0),
                               rtol=1e-12)
    assert res.n_forward_solves == 2 * len(res.extra["candidate_weights"])
    # The averaged forward feature vector of the selected weights, recomputed.
    mu = np.mean([predict(problem, res.weights, o).feature_vector(problem) for o in obs],
                 axis=0)
    np.testing.assert_allclose(mu, res.extra["feature_vectors"][res.extra["selected"]],
                               rtol=1e-6)
    assert res.success and res.residual < 1e-2


def test_forced_failure_retried_and_counted(walk, monkeypatch):
    problem, observations, _ = walk
    # Call 3 (the solve for c^(2)) fails; its retry from the previous
    # solution succeeds and the method goes on.
    counter = install_counter(monkeypatch, fail_on={3})
    res = fit(problem, observations[0], method="abbeel")
    assert res.success
    assert res.n_failed_forward_solves == counter.failed == 1
    assert res.n_forward_solves == counter.calls
    assert res.extra["failures"][0]["iteration"] == 2


def test_forced_failure_that_persists_stops_with_best_so_far(walk, monkeypatch):
    problem, observations, _ = walk
    counter = install_counter(monkeypatch, fail_on={4, 5})
    res = fit(problem, observations[0], method="abbeel")
    assert not res.success and "failed" in res.message
    assert res.n_failed_forward_solves == counter.failed == 2
    assert res.n_forward_solves == counter.calls == 5
    assert len(res.extra["candidate_weights"]) == 3          # c^(0), c^(1), c^(2)
    assert np.isnan(res.history[-1]["feature_error"])


def test_initial_failure_raises(walk, monkeypatch):
    problem, observations, _ = walk
    install_counter(monkeypatch, fail_if=lambda w: True)
    with pytest.raises(IOCSolveError, match="initial weights"):
        fit(problem, observations[0], method="abbeel")


def test_seed_reproducible_and_bad_input(walk):
    problem, observations, _ = walk
    obs = observations[0]
    a = fit_abbeel(problem, obs, seed=0, max_iterations=2)
    b = fit_abbeel(problem, obs, seed=0, max_iterations=2)
    np.testing.assert_array_equal(a.extra["candidate_weights"], b.extra["candidate_weights"])
    assert not a.success and a.n_iterations == 2
    # Without the weight floor, seed 3 draws a first candidate with a nearly
    # free input whose collocation solve IPOPT reports as converged although
    # its states drift from the dynamics by 86% of their size (also on twice
    # the intervals): a failed forward solve, reported, where it used to be
    # used silently.  The default floor keeps that input's weight at 1e-2 of
    # the largest, and the solve succeeds.
    c = fit_abbeel(problem, obs, seed=3, max_iterations=2, weight_floor=0.0)
    assert not c.success and "dynamics defect" in c.message
    d = fit_abbeel(problem, obs, seed=3, max_iterations=2)
    assert d.n_failed_forward_solves == 0 and d.message == "reached max_iterations=2"
    with pytest.raises(ValueError, match="variant"):
        fit_abbeel(problem, obs, variant="mixture")
    with pytest.raises(ValueError, match="initial_weights must be nonnegative"):
        fit_abbeel(problem, obs, initial_weights=[1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="max_iterations"):
        fit_abbeel(problem, obs, max_iterations=0)
