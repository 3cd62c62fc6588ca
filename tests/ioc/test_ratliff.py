"""Tests of maximum margin planning (invoc.ioc.ratliff).

Observations are exact LQR optima from an independent Riccati integration;
the loss feature is checked against its NumPy formula on the observation's
own interpolant; the subgradient against central differences of J(c)
computed from independent forward solves (envelope theorem).
"""

from __future__ import annotations

import numpy as np
import pytest
from _bilevel_helpers import fit_each_counted, walkthrough_case, install_counter, lqr_observation, random_lqr, walkthrough

from invoc import IOCSolveError, fit, solve_forward
from invoc.ioc.ratliff import fit_ratliff, loss_augmented_problem, project_weights
from invoc.metrics import evaluate
from invoc.systems import linear_quadratic

HISTORY_FIELDS = {"iteration", "weights", "feature_error", "objective", "step_size",
                  "n_forward_solves", "progress"}


@pytest.fixture(scope="module")
def walk():
    return walkthrough_case()


@pytest.fixture(scope="module")
def walk_fits(walk):
    """One fit per observation of the walk-through, with the solves counted."""
    problem, observations, _ = walk
    return fit_each_counted(problem, observations, "ratliff")


def test_walkthrough_feature_error(walk, walk_fits):
    problem, observations, costs = walk
    for (res, _), obs, c in zip(walk_fits, observations, costs):
        assert res.success, res.message
        assert evaluate(problem, res.weights, obs, c)["feature_error"] < 1e-2


def test_walkthrough_terminates_and_counts(walk_fits):
    for res, calls in walk_fits:
        cap = res.options["max_iterations"]
        assert 0 < res.n_iterations <= cap
        if res.n_iterations < cap:
            assert "< tol" in res.message
        assert res.n_forward_solves == calls == res.n_iterations + 1
        assert res.n_failed_forward_solves == 0
        assert len(res.history) == res.n_iterations + 1
        for i, rec in enumerate(res.history):
            assert set(rec) == HISTORY_FIELDS and rec["iteration"] == i
            assert np.all(rec["weights"] >= 0)
            assert np.linalg.norm(rec["weights"]) == pytest.approx(1.0, rel=1e-12)
        # The diminishing rule: alpha / j.
        alpha = res.options["step_size"]
        for rec in res.history[:-1]:
            assert rec["step_size"] == pytest.approx(alpha / (rec["iteration"] + 1), rel=1e-12)
        # The subgradient method makes its progress early (section 2.1.3).
        fe = [h["feature_error"] for h in res.history]
        assert fe[-1] < 0.1 * fe[0]


def test_loss_feature_matches_numpy(walk):
    problem, observations, _ = walk
    obs = observations[0]
    sigma = 0.7
    aug = loss_augmented_problem(problem, obs, sigma=sigma, samples=201)
    assert aug.n_basis == problem.n_basis + 1 and aug.basis_names[-1] == "loss"
    t = np.linspace(0.0, 10.0, 57)
    x = obs.state_at(t) + np.random.default_rng(0).normal(0, 0.5, (57, 2))
    u = obs.input_at(t)
    phi = aug.eval_basis(t, x, u)
    twin = 1.0 - np.exp(-np.sum((x - obs.state_at(t)) ** 2, axis=1) / sigma ** 2)
    np.testing.assert_allclose(phi[:, -1], twin, atol=1e-7)
    np.testing.assert_allclose(phi[:, :-1], problem.eval_basis(t, x, u), rtol=1e-14)
    # Zero along the observation (up to the B-spline's interpolation error).
    assert np.max(aug.eval_basis(t, obs.state_at(t), u)[:, -1]) < 1e-12


def test_subgradient_is_the_gradient_of_J(walk):
    """Eq. (2.24) against central differences of J (2.20) from forward solves."""
    problem, observations, _ = walk
    obs = observations[1]
    lam, wl = 1e-3, 0.1
    res = fit_ratliff(problem, obs, max_iterations=1, regularization=lam, loss_weight=wl,
                      initial_weights=[0.6, 0.5, 0.4])
    c = res.history[0]["weights"]
    aug = loss_augmented_problem(problem, obs, sigma=1.0, samples=201)
    mu_star = obs.feature_vector(problem)
    tight = {"ipopt_options": {"tol": 1e-13}}

    def J(cc):
        tr = solve_forward(aug, np.r_[cc, -wl], obs.x0, warm_start=obs, **tight)
        return 0.5 * lam * cc @ cc + cc @ mu_star - tr.cost(aug, np.r_[cc, -wl])

    tr = solve_forward(aug, np.r_[c, -wl], obs.x0, warm_start=obs, **tight)
    g = lam * c + mu_star - tr.feature_vector(problem)
    assert res.history[0]["objective"] == pytest.approx(J(c), rel=1e-7)
    h = 1e-4
    for d in np.eye(3):
        fd = (J(c + h * d) - J(c - h * d)) / (2 * h)
        assert fd == pytest.approx(g @ d, rel=1e-4, abs=1e-7)
    # The first step is c1 = P(c0 - alpha g) with the recorded alpha.
    np.testing.assert_allclose(res.history[1]["weights"],
                               project_weights(c - res.history[0]["step_size"] * g),
                               rtol=1e-6)


def test_loss_is_subtracted_from_the_cost(walk):
    """At the true weights the loss-augmented optimum leaves the observation.

    With the loss subtracted, trajectories away from the observation gain
    up to ``w_L`` per unit time, so the inner minimum of (2.21) falls below
    ``c^T mu*`` and the slack is positive; were it added, the observation
    itself would be the inner optimum and the slack zero.  (With the default
    ``loss_weight=0.1`` the loss is too weak here to move the optimum off
    the observation; with 1 it does.)
    """
    problem, observations, costs = walk
    c = costs[0] / np.linalg.norm(costs[0])
    lam = 1e-3
    res = fit_ratliff(problem, observations[0], initial_weights=c, max_iterations=1,
                      regularization=lam, loss_weight=1.0)
    rec = res.history[0]
    assert rec["objective"] - 0.5 * lam > 0.1
    assert rec["feature_error"] > 1e-3
    assert np.all(res.extra["losses"] >= 0)


def test_constant_rule_one_over_lambda_is_memoryless(walk):
    """With alpha = 1/lambda, c1 = P(mu_aug(c0) - mu*) whatever lambda is."""
    problem, observations, _ = walk
    obs = observations[0]
    c0 = np.array([0.3, 0.9, 0.2])
    for lam in (0.01, 1.0):
        res = fit_ratliff(problem, obs, step_rule="constant", regularization=lam,
                          max_iterations=1, initial_weights=c0)
        assert res.options["step_size"] == pytest.approx(1 / lam)
        aug = loss_augmented_problem(problem, obs)
        tr = solve_forward(aug, np.r_[res.history[0]["weights"], -0.1], obs.x0,
                           warm_start=obs)
        ref = project_weights(tr.feature_vector(problem) - obs.feature_vector(problem))
        np.testing.assert_allclose(res.history[1]["weights"], ref, atol=1e-6)


def test_projection_onto_nonnegative_unit_sphere():
    rng = np.random.default_rng(2)
    for _ in range(20):
        v = rng.normal(size=4)
        p = project_weights(v)
        assert np.all(p >= 0) and np.linalg.norm(p) == pytest.approx(1.0)
        # No feasible point is closer (random search over the feasible set).
        q = np.abs(rng.normal(size=(4000, 4)))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        assert np.linalg.norm(p - v) <= np.min(np.linalg.norm(q - v, axis=1)) + 1e-12
    np.testing.assert_array_equal(project_weights([-1.0, -0.2, -3.0]), [0.0, 1.0, 0.0])


def test_lqr_5x3():
    A, B, c, x0 = random_lqr(np.random.default_rng(1))
    problem = linear_quadratic(A, B)
    obs = lqr_observation(A, B, c, x0)
    res = fit(problem, obs, method="ratliff")
    assert res.success, res.message
    assert res.n_iterations <= res.options["max_iterations"]
    assert evaluate(problem, res.weights, obs)["feature_error"] < 1e-2


def test_two_observations_average_subgradients(walk):
    problem, observations, costs = walk
    A, B, _, _ = walkthrough()
    obs = [observations[0], lqr_observation(A, B, costs[0], np.array([1.0, 1.0]))]
    with pytest.MonkeyPatch.context() as mp:
        counter = install_counter(mp)
        res = fit(problem, obs, method="ratliff", max_iterations=20)
    assert res.n_forward_solves == counter.calls == 2 * (res.n_iterations + 1)
    assert evaluate(problem, res.weights, obs)["feature_error"] < 1e-2


def test_forced_failure_reduces_the_step(walk, monkeypatch):
    problem, observations, _ = walk
    # Calls 4 and 5 (iteration 3 and its retry) fail: the weights stay and
    # every later step is halved.
    counter = install_counter(monkeypatch, fail_on={4, 5})
    res = fit(problem, observations[0], method="ratliff", max_iterations=8, tol=0.0)
    assert res.n_failed_forward_solves == counter.failed == 2
    assert res.n_forward_solves == counter.calls == 10
    bad = res.history[3]
    assert np.isnan(bad["feature_error"]) and np.isnan(bad["objective"])
    alpha = res.options["step_size"]
    assert res.history[1]["step_size"] == pytest.approx(alpha / 2)
    assert res.history[2]["step_size"] == pytest.approx(alpha / 3)       # failed step
    assert res.history[4]["step_size"] == pytest.approx(0.5 * alpha / 5)
    # The failed iteration's weights are not adopted.
    np.testing.assert_allclose(res.history[4]["weights"],
                               project_weights(res.history[2]["weights"]
                                               - 0.5 * alpha / 4 * _grad(problem,
                                                                         observations[0],
                                                                         res.history[2])),
                               atol=1e-6)
    assert res.success


def _grad(problem, obs, rec):
    aug = loss_augmented_problem(problem, obs)
    tr = solve_forward(aug, np.r_[rec["weights"], -0.1], obs.x0, warm_start=obs)
    return 1e-3 * rec["weights"] + obs.feature_vector(problem) - tr.feature_vector(problem)


def test_initial_failure_raises_and_bad_input(walk, monkeypatch):
    problem, observations, _ = walk
    obs = observations[0]
    with pytest.raises(ValueError, match="step_rule"):
        fit_ratliff(problem, obs, step_rule="armijo")
    with pytest.raises(ValueError, match="loss_sigma"):
        fit_ratliff(problem, obs, loss_sigma=0.0)
    with pytest.raises(ValueError, match="step_reduction"):
        fit_ratliff(problem, obs, step_reduction=1.5)
    with pytest.raises(ValueError, match="regularization"):
        fit_ratliff(problem, obs, step_rule="constant", regularization=0.0)
    install_counter(monkeypatch, fail_if=lambda w: True)
    with pytest.raises(IOCSolveError, match="initial weights"):
        fit(problem, obs, method="ratliff")
