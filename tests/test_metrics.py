"""Tests of invoc.metrics and IOCResult.summary.

References: closed-form integrals of polynomials (numpy.polynomial), an
adaptive-quadrature twin (scipy.integrate.quad with the breakpoints given),
the closed-form minimum-energy double integrator, and an exact Riccati
solution integrated by SciPy (tests/ioc/_lqr_reference.py's method, repeated
here so this file stands alone).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial import Polynomial as P
from scipy.integrate import quad, solve_ivp

import invoc.forward
from invoc import ForwardSolveError, IOCResult, Trajectory, solve_forward
from invoc.metrics import (TrajectoryErrorEvaluator, evaluate, feature_error,
                           normalize_weights, parameter_error, predict, trajectory_error)
from invoc.systems import double_integrator, linear_quadratic

A2 = np.array([[0.0, 1.0], [0.0, 0.0]])
B2 = np.array([[0.0], [1.0]])


def poly_traj(t, xs, us):
    """A trajectory sampled from polynomials (cubic splines reproduce degree <= 3)."""
    t = np.asarray(t, float)
    return Trajectory(t, np.column_stack([p(t) for p in xs]),
                      np.column_stack([p(t) for p in us]))


def riccati_observation(weights, x0, tf=10.0, samples=801):
    """Exact free-endpoint LQR optimum of the double integrator (Riccati + closed loop)."""
    Q, R = np.diag(weights[:2]), np.diag(weights[2:])
    Rinv = np.linalg.inv(R)
    ric = solve_ivp(lambda t, p: -(A2.T @ p.reshape(2, 2) + p.reshape(2, 2) @ A2
                                   - p.reshape(2, 2) @ B2 @ Rinv @ B2.T @ p.reshape(2, 2)
                                   + Q).ravel(),
                    (tf, 0.0), np.zeros(4), method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    K = lambda t: Rinv @ B2.T @ ric.sol(t).reshape(2, 2)  # noqa: E731
    t = np.linspace(0.0, tf, samples)
    sim = solve_ivp(lambda t, x: (A2 - B2 @ K(t)) @ x, (0.0, tf), x0, method="DOP853",
                    rtol=1e-12, atol=1e-12, t_eval=t)
    u = np.array([-K(ti) @ xi for ti, xi in zip(t, sim.y.T)])
    return Trajectory(t, sim.y.T, u)


# --------------------------------------------------------------- parameter error
def test_parameter_error_unit_norm_closed_form():
    assert parameter_error([2.0, 0.0], [1.0, 0.0]) == 0.0
    # [1, 1]/sqrt 2 against [1, 0]: (1/sqrt2 - 1)^2 + 1/2 = 2 - sqrt 2.
    assert parameter_error([1.0, 1.0], [3.0, 0.0]) == pytest.approx(2 - np.sqrt(2), rel=1e-14)
    # Scale invariance in both arguments.
    a, b = np.array([0.3, 0.7, 0.1]), np.array([0.5, 0.2, 0.9])
    assert parameter_error(7 * a, 0.1 * b) == pytest.approx(parameter_error(a, b), rel=1e-13)


def test_parameter_error_first_weight_convention():
    # [2, 4] -> [1, 2]; [1, 1] -> [1, 1]: squared difference 1.
    assert parameter_error([2.0, 4.0], [1.0, 1.0], "first") == pytest.approx(1.0, rel=1e-15)
    assert parameter_error([4.0, 2.0], [1.0, 1.0], "first", index=1) == pytest.approx(1.0)
    np.testing.assert_allclose(normalize_weights([2.0, 4.0], "first"), [1.0, 2.0])


def test_parameter_error_bad_input():
    with pytest.raises(ValueError, match="weights\\[0\\] is zero"):
        parameter_error([0.0, 1.0], [1.0, 1.0], "first")
    with pytest.raises(ValueError, match="all zero"):
        parameter_error([0.0, 0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="length"):
        parameter_error([1.0, 1.0], [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="normalization"):
        parameter_error([1.0], [1.0], "sum")
    with pytest.raises(ValueError, match="finite"):
        parameter_error([np.nan, 1.0], [1.0, 1.0])


# --------------------------------------------------------------- trajectory error
def test_trajectory_error_closed_form_on_different_grids():
    tf = 2.0
    pred = poly_traj(np.linspace(0, tf, 11), [P([0, 0, 1]), P([0, 1])], [P([1, -1])])
    obs = poly_traj(np.array([0.0, 0.3, 0.35, 1.1, 1.5, 1.9, 2.0]),
                    [P([0, 0, 0, 1]), P([0.0])], [P([0, 1])])
    integrand = (P([0, 0, 1, -1]) ** 2 + P([0, 1]) ** 2 + P([1, -2]) ** 2).integ()
    exact = integrand(tf) - integrand(0.0)
    assert trajectory_error(pred, obs) == pytest.approx(exact, rel=1e-13)
    assert trajectory_error(obs, pred) == pytest.approx(exact, rel=1e-13)


def test_trajectory_error_matches_adaptive_quadrature_twin():
    # A solver trajectory (polynomial pieces on the mesh intervals) against a spline
    # on an unrelated grid: only merged breakpoints integrate this exactly.
    problem = double_integrator()
    pred = solve_forward(problem, [1.0, 0.5, 0.3], [1.0, -0.5])
    tg = np.sort(np.concatenate([[0.0, 10.0], np.random.default_rng(3).uniform(0, 10, 30)]))
    obs = Trajectory(tg, np.column_stack([np.cos(tg), np.sin(0.3 * tg)]), 0.1 * tg)

    def sq(t):
        dx = pred.state_at(t) - obs.state_at(t)
        du = pred.input_at(t) - obs.input_at(t)
        return float(dx @ dx + du @ du)

    breaks = np.unique(np.concatenate([pred.breaks, obs.breaks]))
    twin = sum(quad(sq, a, b, epsabs=1e-14, epsrel=1e-13, limit=200)[0]
               for a, b in zip(breaks[:-1], breaks[1:]))
    fast = trajectory_error(pred, obs)
    assert fast == pytest.approx(twin, rel=1e-10)


def test_projection_evaluator_matches_direct_quadrature():
    """The fast path of Mombaur's objective against trajectory_error itself."""
    problem = double_integrator()
    c = np.array([1.0, 0.5, 0.3])
    # A dense observation (3000 spline pieces) on a grid unrelated to the mesh.
    obs = riccati_observation(c, np.array([1.0, -0.5]), samples=3001)
    ev = TrajectoryErrorEvaluator(obs)
    preds = [solve_forward(problem, c * s, [1.0, -0.5]) for s in
             ([1.0, 1.0, 1.0], [1.0, 1.3, 1.0], [1.0, 1.0, 0.7], [1.0, 1.0001, 1.0])]
    for pred in preds:
        slow = trajectory_error(pred, obs)
        assert ev(pred) == pytest.approx(slow, rel=1e-10, abs=1e-18)
    assert set(ev.paths()) == {"projection"}   # fast path in use
    # Near the optimum the two terms of the split stay accurate (no cancellation).
    assert ev(preds[0]) < 1e-12 and ev(preds[3]) > ev(preds[0])


def test_projection_evaluator_falls_back_when_not_polynomial():
    # Cubic-spline interpolants declared with a 2-point rule: the prediction
    # is not of degree < 2 on its pieces, so the split does not hold and the
    # first-call check must send this mesh to the direct computation.
    t = np.linspace(0.0, 2.0, 9)
    base = poly_traj(t, [P([0, 0, 0, 1]), P([1, 1])], [P([0, 1, 1])])
    pred = Trajectory.from_interpolants(base.t, base.x, base.u, None, base.state_interpolant,
                                        base.input_interpolant, None, quad_points=2)
    obs = poly_traj(np.linspace(0.0, 2.0, 6), [P([0, 1]), P([0])], [P([1])])
    ev = TrajectoryErrorEvaluator(obs)
    first, second = ev(pred), ev(pred)
    assert ev.paths() == ["direct"]
    assert first == second == trajectory_error(pred, obs)


def test_trajectory_error_bad_input():
    a = poly_traj(np.linspace(0, 1, 5), [P([0, 1])], [P([1])])
    b = poly_traj(np.linspace(0, 2, 5), [P([0, 1])], [P([1])])
    with pytest.raises(ValueError, match="same horizon"):
        trajectory_error(a, b)
    c = poly_traj(np.linspace(0, 1, 5), [P([0, 1]), P([1])], [P([1])])
    with pytest.raises(ValueError, match="\\(n, m\\)"):
        trajectory_error(a, c)
    with pytest.raises(ValueError, match="predicted must be a Trajectory"):
        trajectory_error(np.zeros(3), a)


# ------------------------------------------------------------------ feature error
def test_feature_error_closed_form():
    problem = double_integrator(tf=2.0)                  # basis x1^2, x2^2, u^2
    t = np.linspace(0, 2, 9)
    pred = poly_traj(t, [P([0, 1]), P([1])], [P([0, 0, 1])])
    obs = poly_traj(t, [P([1]), P([0, 1])], [P([0])])

    def mu(xs, u):
        return np.array([(p ** 2).integ()(2.0) for p in (*xs, u)])

    d = mu([P([0, 1]), P([1])], P([0, 0, 1])) - mu([P([1]), P([0, 1])], P([0]))
    assert feature_error(problem, pred, obs) == pytest.approx(float(d @ d), rel=1e-13)


# ------------------------------------------------------------------------ predict
def test_predict_free_endpoint_matches_riccati():
    problem = double_integrator()
    c = np.array([1.0, 0.5, 0.5])
    obs = riccati_observation(c, np.array([-2.0, 1.0]))
    pred = predict(problem, c, obs)
    assert trajectory_error(pred, obs) < 1e-10
    # Shifted from the observation's initial state, the prediction must differ.
    shifted = Trajectory(obs.t, obs.x + np.array([0.5, 0.0]), obs.u)
    assert trajectory_error(predict(problem, c, shifted), obs) > 1e-2


def test_predict_fixed_endpoint_uses_observation_xf():
    # Minimum energy (c = [0, 0, 1]) between fixed states: u is linear in t
    # and x1 cubic, so the observation below is exact.
    tf, a, b = 2.0, np.array([1.0, 0.0]), np.array([0.0, 1.0])
    # x2(tf) = a2 + al tf + be tf^2/2;  x1(tf) = a1 + a2 tf + al tf^2/2 + be tf^3/6.
    M = np.array([[tf ** 2 / 2, tf ** 3 / 6], [tf, tf ** 2 / 2]])
    al, be = np.linalg.solve(M, [b[0] - a[0] - a[1] * tf, b[1] - a[1]])
    obs = poly_traj(np.linspace(0, tf, 7),
                    [P([a[0], a[1], al / 2, be / 6]), P([a[1], al, be / 2])], [P([al, be])])
    problem = linear_quadratic(A2, B2, tf, terminal="fixed")
    pred = predict(problem, [0.0, 0.0, 1.0], obs)
    np.testing.assert_allclose(pred.xf, b, atol=1e-12)
    assert trajectory_error(pred, obs) < 1e-16


def test_predict_bad_forward_options():
    problem = double_integrator()
    obs = riccati_observation(np.array([1.0, 1.0, 1.0]), np.array([1.0, 0.0]), samples=101)
    with pytest.raises(ValueError, match="x0"):
        predict(problem, [1.0, 1.0, 1.0], obs, forward_options={"x0": [0.0, 0.0]})


# ----------------------------------------------------------------- evaluate, summary
def test_evaluate_and_summary_agree_with_the_parts(monkeypatch):
    problem = double_integrator()
    c_true = np.array([1.0, 0.5, 0.5])
    obs = [riccati_observation(c_true, np.array([-2.0, 1.0])),
           riccati_observation(c_true, np.array([1.0, 1.0]))]
    c_hat = np.array([1.0, 0.6, 0.45])
    parts = [(feature_error(problem, predict(problem, c_hat, o), o),
              trajectory_error(predict(problem, c_hat, o), o)) for o in obs]
    ev = evaluate(problem, c_hat, obs, c_true)
    assert ev["feature_error"] == pytest.approx(np.mean([p[0] for p in parts]), rel=1e-9)
    assert ev["trajectory_error"] == pytest.approx(np.mean([p[1] for p in parts]), rel=1e-9)
    u = c_hat / np.linalg.norm(c_hat) - c_true / np.linalg.norm(c_true)
    assert ev["parameter_error"] == pytest.approx(float(u @ u), rel=1e-12)
    assert ev["parameter_error_first"] == pytest.approx(0.1 ** 2 + 0.05 ** 2, rel=1e-12)
    assert ev["trajectory_error"] > 1e-6          # wrong weights do show

    result = IOCResult(weights=c_hat, method="test", n_forward_solves=12,
                       n_failed_forward_solves=1, n_iterations=5, elapsed=2.5)
    row = result.summary(c_true, problem=problem, observations=obs)
    assert row["forward_problems"] == 12 and row["failed_forward_problems"] == 1
    assert row["iterations"] == 5 and row["computation_s"] == 2.5
    for key in ("feature_error", "trajectory_error", "parameter_error",
                "parameter_error_first"):
        assert row[key] == pytest.approx(ev[key], rel=1e-9)
    assert "feature_error" not in result.summary(c_true)
    with pytest.raises(ValueError, match="together"):
        result.summary(problem=problem)
    with pytest.raises(ValueError, match="shape"):
        result.summary([1.0, 2.0])

    # A prediction that fails is counted and reported as nan, not dropped.
    def failing(*args, **kwargs):
        raise ForwardSolveError("forced", status="Forced_Failure")
    monkeypatch.setattr(invoc.forward, "solve_forward", failing)
    ev_fail = evaluate(problem, c_hat, obs)
    assert ev_fail["n_failed_predictions"] == 2
    assert np.isnan(ev_fail["feature_error"]) and np.isnan(ev_fail["trajectory_error"])
