"""The dissertation's Riccati route against the direct transcription.

The two solvers share nothing but the residual's coefficient blocks: one
integrates the Riccati differential equation of (2.36) with ``solve_ivp``
(forward in time with a Schur complement over ``p(t0)``, or in reversed time
when ``p(tf) = 0`` is imposed), the other discretizes the costate and
factors a banded matrix.  Their weights must agree to 1e-8 (largest absolute
difference, with ``weights[0] = 1``), their costates to 1e-7, on every
system; each is also checked against the true weights.
"""

from __future__ import annotations

import numpy as np
import pytest
from _residual_cases import (elastica_observation, lqr_case,
                             time_weighted_double_integrator)

from invoc import Trajectory, fit, solve_forward
from invoc.ioc._residual_blocks import BlockEvaluator
from invoc.ioc._residual_riccati import reduce_riccati
from invoc.systems import unicycle


def _compare(problem, obs, truth, **options):
    d = fit(problem, obs, method="residual", solver="direct", **options)
    r = fit(problem, obs, method="residual", solver="riccati", **options)
    assert r.n_forward_solves == 0 and r.extra["solver"] == "riccati"
    assert np.abs(d.weights - r.weights).max() <= 1e-8
    for cd, cr in zip(d.costates, r.costates):
        scale = max(1.0, np.abs(cd.costate).max())
        assert np.abs(cd.costate - cr.costate).max() <= 1e-7 * scale
    if truth is not None:
        assert np.sum((r.weights - truth) ** 2) <= 1e-10
    return d, r


def test_lqr_free_endpoint_reversed_time():
    trial, obs = lqr_case(seed=3)
    d, r = _compare(trial.problem, obs[0], trial.weights / trial.weights[0])
    assert r.extra["riccati_stats"][0]["reversed"] is True


def test_lqr_without_transversality_forward_time():
    trial, obs = lqr_case(seed=4)
    d, r = _compare(trial.problem, obs[0], trial.weights / trial.weights[0],
                    transversality=False)
    assert r.extra["riccati_stats"][0]["reversed"] is False


def test_unicycle():
    problem = unicycle()
    truth = np.array([1.0, 0.6, 0.3, 0.8])
    traj = solve_forward(problem, truth, [1.5, -2.0, 0.7], method="indirect")
    t = np.linspace(0.0, 10.0, 1000)
    _compare(problem, Trajectory(t, traj.state_at(t), traj.input_at(t)), truth)


def test_elastica():
    truth = np.array([1.0, 0.3, 0.5, 0.2, 0.7])
    problem, obs = elastica_observation(truth, np.array([1.0, -0.5, 2.0]))
    _compare(problem, obs, truth)


def test_free_final_time_row():
    problem, obs, truth = time_weighted_double_integrator(samples=801)
    _compare(problem, obs, truth, final_time="free", normalization_index=3,
             normalization_value=truth[3])


def test_forward_and_reversed_routes_give_one_form():
    """Without transversality both time directions solve the same problem: the
    cost-to-go minimized over p(t0) equals the cost-to-come minimized over p(tf)."""
    trial, obs = lqr_case(seed=5, n=3, m=2)
    ev = BlockEvaluator(trial.problem)
    fwd = reduce_riccati(ev, obs[0], False, None, None, costates=False)
    # Reversed time, then eliminate p(tf) by hand from the full cost-to-come.
    from invoc.riccati import solve_riccati_fgh
    k, n = trial.problem.n_basis, trial.problem.n_states
    o = obs[0]

    def F(s):
        tt = o.t0 + o.tf - s
        a, b, _, _ = ev.at(tt, o.state_at(tt), o.input_at(tt))
        return np.hstack([a, b])

    G = -np.vstack([np.eye(n), np.zeros((trial.problem.n_inputs, n))])
    B = np.vstack([np.zeros((k, n)), np.eye(n)])
    sol = solve_riccati_fgh((o.t0, o.tf), np.zeros((k + n, k + n)), B, F, G,
                            solve_ivp_kwargs={"method": "DOP853", "rtol": 1e-11,
                                              "atol": 1e-13})
    P = sol.P(o.t0)
    H_rev = P[:k, :k] - P[:k, k:] @ np.linalg.solve(P[k:, k:], P[k:, :k])
    np.testing.assert_allclose(fwd.H, H_rev, rtol=0, atol=1e-7 * np.abs(H_rev).max())


def test_riccati_flags_the_constant_feature():
    """The exact null direction survives the integration error as a flagged one."""
    from invoc import IdentifiabilityWarning
    problem, obs, truth = time_weighted_double_integrator(samples=801)
    with pytest.warns(IdentifiabilityWarning, match=r"c\[0\] \(1\)"):
        r = fit(problem, obs, method="residual", solver="riccati", normalization_index=3,
                normalization_value=truth[3])
    np.testing.assert_allclose(np.abs(r.unidentified[0]), [1, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(r.weights[1:], truth[1:], atol=1e-6)


def test_block_riccati_equations_2_53_to_2_55():
    """Eqs. (2.53)-(2.55), integrated as printed for two observations, against the
    dense Riccati solution of the pooled problem z = [c; p1; p2] (eq. 2.33), and the
    pooled form against the sum of the per-observation forms this module computes.

    With the value z^T P z of ||F z + G v||^2 and the Jacobians phix (k x n),
    fx (n x n), the printed equations hold as they stand (derivation in
    docs/residual.md).
    """
    from scipy.integrate import solve_ivp

    from invoc.riccati import solve_riccati_fgh
    trial, obs = lqr_case(seed=6, n=2, m=1, count=2)
    ev = BlockEvaluator(trial.problem)
    k, n, m = trial.problem.n_basis, trial.problem.n_states, trial.problem.n_inputs
    t0, tf = obs[0].t0, obs[0].tf
    def jac(o, t):
        a, b, _, _ = ev.at(t, o.state_at(t), o.input_at(t))
        return a[:n].T.copy(), a[n:].T.copy(), b[:n].T.copy(), b[n:].T.copy()  # phix, phiu, fx, fu

    # Dense pooled problem (eq. 2.33).
    nz = k + 2 * n

    def F(t):
        out = np.zeros((2 * (n + m), nz))
        for i, o in enumerate(obs):
            a, b, _, _ = ev.at(t, o.state_at(t), o.input_at(t))
            out[i * (n + m):(i + 1) * (n + m), :k] = a
            out[i * (n + m):(i + 1) * (n + m), k + i * n:k + (i + 1) * n] = b
        return out

    C = np.vstack([np.eye(n), np.zeros((m, n))])
    G = np.zeros((2 * (n + m), 2 * n))
    G[:n + m, :n] = C
    G[n + m:, n:] = C
    B = np.vstack([np.zeros((k, 2 * n)), np.eye(2 * n)])
    opts = {"method": "DOP853", "rtol": 1e-12, "atol": 1e-14}
    dense = solve_riccati_fgh((t0, tf), np.zeros((nz, nz)), B, F, G, solve_ivp_kwargs=opts)
    P = dense.P(t0)

    # Eqs. 2.53-2.55 as printed, backward from zero.
    def rhs(t, y):
        dP11 = np.zeros((k, k))
        out = []
        off = k * k
        for o in obs:
            P12 = y[off:off + k * n].reshape(k, n)
            P22 = y[off + k * n:off + k * n + n * n].reshape(n, n)
            phix, phiu, fx, fu = jac(o, t)
            dP11 += P12 @ P12.T + P12 @ phix.T + phix @ P12.T - phiu @ phiu.T
            dP12 = P12 @ P22 + P12 @ fx.T + phix @ P22 - phiu @ fu.T
            dP22 = P22 @ P22 + P22 @ fx.T + fx @ P22 - fu @ fu.T
            out += [dP12.ravel(), dP22.ravel()]
            off += k * n + n * n
        return np.concatenate([dP11.ravel()] + out)

    size = k * k + 2 * (k * n + n * n)
    sol = solve_ivp(rhs, (tf, t0), np.zeros(size), **opts)
    assert sol.success
    y = sol.y[:, -1]
    P11 = y[:k * k].reshape(k, k)
    scale = np.abs(P).max()
    np.testing.assert_allclose(P11, P[:k, :k], atol=1e-9 * scale)
    off = k * k
    for i in range(2):
        P12 = y[off:off + k * n].reshape(k, n)
        P22 = y[off + k * n:off + k * n + n * n].reshape(n, n)
        np.testing.assert_allclose(P12, P[:k, k + i * n:k + (i + 1) * n], atol=1e-9 * scale)
        np.testing.assert_allclose(P22, P[k + i * n:k + (i + 1) * n, k + i * n:k + (i + 1) * n],
                                   atol=1e-9 * scale)
        off += k * n + n * n
    # The costates of different observations do not couple (eq. 2.52).
    np.testing.assert_allclose(P[k:k + n, k + n:], 0.0, atol=1e-12 * scale)
    # Eliminating p1(t0), p2(t0) from the pooled P gives the sum of the forms.
    H_pooled = P[:k, :k] - P[:k, k:] @ np.linalg.solve(P[k:, k:], P[k:, :k])
    H_sum = sum(reduce_riccati(ev, o, False, None, None, costates=False).H for o in obs)
    np.testing.assert_allclose(H_sum, H_pooled, atol=1e-9 * np.abs(H_pooled).max())
