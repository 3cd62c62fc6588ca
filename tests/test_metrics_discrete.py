"""Feature and trajectory errors of discrete-time results (invoc.metrics, IOCResult.summary).

Reference: the textbook discrete Riccati recursion (eq. C.39) gives the
prediction with the learned weights; its feature vector and the trajectory
error are summed here in plain NumPy, independently of invoc.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import invoc
from invoc import DiscreteOptimalControlProblem, DiscreteTrajectory, metrics

A = np.array([[1.0, 0.1], [0.0, 1.0]])
B = np.array([[0.005], [0.1]])
Q = np.diag([1.0, 0.3])
QF = np.diag([2.0, 1.0])
T, DT = 30, 0.1


def _problem():
    """Stage features (x'Qx/2, u'u/2), terminal (x'Qf x/2, 0): weights (c_x, c_u)."""
    Ad, Bd, Qd, Qfd = (ca.DM(M) for M in (A, B, Q, QF))
    return DiscreteOptimalControlProblem(
        dynamics=lambda k, x, u: Ad @ x + Bd @ u,
        basis=lambda k, x, u: [0.5 * ca.bilin(Qd, x, x), 0.5 * ca.sumsqr(u)],
        terminal_basis=lambda x: [0.5 * ca.bilin(Qfd, x, x), 0],
        n_states=2, n_inputs=1, horizon=T, dt=DT)


def _riccati(c, x0):
    """Eq. (C.39) for cost c_x x'Qx/2 + c_u u'u/2, terminal c_x x'Qf x/2."""
    Qc, Rc, P = c[0] * Q, c[1] * np.eye(1), c[0] * QF
    K = []
    for _ in range(T):
        Kk = np.linalg.solve(Rc + B.T @ P @ B, B.T @ P @ A)
        P = Qc + A.T @ P @ (A - B @ Kk)
        K.append(Kk)
    x, u = [np.asarray(x0, float)], []
    for Kk in K[::-1]:
        u.append(-Kk @ x[-1])
        x.append(A @ x[-1] + B @ u[-1])
    return np.array(x), np.array(u)


def _features(x, u):
    stage = [0.5 * np.einsum("ki,ij,kj->", x[:-1], Q, x[:-1]), 0.5 * np.sum(u ** 2)]
    return np.array(stage) + np.array([0.5 * x[-1] @ QF @ x[-1], 0.0])


def test_discrete_summary_matches_riccati_reference():
    problem = _problem()
    c_true, c_learned = np.array([1.0, 0.5]), np.array([1.0, 0.8])
    starts = [np.array([1.0, 0.0]), np.array([-0.5, 0.7]), np.array([0.3, -1.2])]
    observations = [DiscreteTrajectory(*_riccati(c_true, x0), dt=DT) for x0 in starts]
    # The learned weights: a residual fit of exact demonstrations for c_learned.
    res = invoc.fit(problem, [DiscreteTrajectory(*_riccati(c_learned, x0), dt=DT)
                              for x0 in starts[:2]], method="residual")
    np.testing.assert_allclose(res.weights, c_learned, rtol=1e-10)

    feat_ref, traj_ref = [], []
    for obs, x0 in zip(observations, starts):
        xp, up = _riccati(res.weights, x0)
        d = _features(xp, up) - _features(obs.x, obs.u)
        feat_ref.append(d @ d)
        traj_ref.append(DT * (np.sum((xp - obs.x) ** 2) + np.sum((up - obs.u) ** 2)))
    row = res.summary(c_true, problem=problem, observations=observations)
    assert row["failed_predictions"] == 0
    assert min(feat_ref) > 1e-6 and min(traj_ref) > 1e-6      # the errors are not trivially 0
    np.testing.assert_allclose(row["feature_error"], np.mean(feat_ref), rtol=1e-8)
    np.testing.assert_allclose(row["trajectory_error"], np.mean(traj_ref), rtol=1e-8)
    assert row["parameter_error"] == pytest.approx(metrics.parameter_error(c_learned, c_true))
    # With the true weights the predictions reproduce the observations.
    ev = metrics.evaluate(problem, c_true, observations, forward_options={"method": "direct"})
    assert ev["feature_error"] < 1e-16 and ev["trajectory_error"] < 1e-16


def test_discrete_metrics_name_bad_input():
    problem = _problem()
    x, u = _riccati(np.array([1.0, 0.5]), [1.0, 0.0])
    with pytest.raises(ValueError, match="DiscreteTrajectory"):
        metrics.evaluate(problem, [1.0, 0.5], [(x, u)])   # arrays, not a trajectory
    with pytest.raises(ValueError, match="forward_options may not set"):
        metrics.predict(problem, [1.0, 0.5], DiscreteTrajectory(x, u), forward_options={"x0": x[0]})
