"""Discrete-time IOC: the residual and errors-in-variables methods.

Observations are discrete-optimal trajectories computed by DDP (held to the
direct transcription in tests/forward/test_ddp.py); the weights that made them
are the reference.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest

import invoc
from invoc import DiscreteOptimalControlProblem, DiscreteTrajectory, discretize, solve_forward
from invoc.errors import IdentifiabilityWarning
from invoc.systems import linear_quadratic
from invoc.systems.discrete_quadrotor import (QUADROTOR_WEIGHTS, QuadrotorParameters,
                                              discrete_quadrotor, quadrotor_initial_states)


def _unicycle(T=30, dt=0.1, terminal="free", duplicate=False):
    def basis(k, x, u):
        feats = [x[0] ** 2 + x[1] ** 2, x[2] ** 2, u[0] ** 2, u[1] ** 2]
        return feats + ([2 * u[1] ** 2] if duplicate else [])

    def terminal_basis(x):
        return [x[0] ** 2 + x[1] ** 2, x[2] ** 2, 0, 0] + ([0] if duplicate else [])

    return DiscreteOptimalControlProblem(
        dynamics=lambda k, x, u: [x[0] + dt * ca.cos(x[2]) * u[0],
                                  x[1] + dt * ca.sin(x[2]) * u[0], x[2] + dt * u[1]],
        basis=basis, terminal_basis=terminal_basis,
        n_states=3, n_inputs=2, horizon=T, dt=dt, terminal=terminal)


W = np.array([1.0, 0.5, 0.2, 0.4])
X0S = [[1.0, -1.0, 0.6], [-0.8, 0.5, -0.3], [0.4, 1.2, 1.0]]


def test_residual_recovers_weights_and_costates():
    problem = _unicycle()
    demos = [solve_forward(problem, W, x0, method="ddp") for x0 in X0S]
    res = invoc.fit(problem, demos, method="residual")
    np.testing.assert_allclose(res.weights, W, rtol=1e-10)
    assert res.unidentified == [] and res.residual < 1e-18
    for demo, est in zip(demos, res.costates):
        np.testing.assert_allclose(est.costate, demo.costate, atol=1e-9)
    # Another normalization: the same direction.
    res2 = invoc.fit(problem, demos, method="residual", normalization_index=2,
                     normalization_value=2.0)
    np.testing.assert_allclose(res2.weights, W * 2.0 / W[2], rtol=1e-10)


def test_residual_fixed_final_state_has_free_terminal_multiplier():
    problem = _unicycle(T=25, terminal="fixed")
    demos = [solve_forward(problem, W, x0, [0.1, 0.0, 0.0], method="direct") for x0 in X0S[:2]]
    res = invoc.fit(problem, demos, method="residual")
    np.testing.assert_allclose(res.weights, W, rtol=1e-8)
    assert res.extra["transversality"] == [False, False]


def test_residual_reports_unidentified_combination():
    problem = _unicycle(duplicate=True)
    demos = [solve_forward(problem, np.append(W, 0.0), x0, method="ddp") for x0 in X0S[:2]]
    with pytest.warns(IdentifiabilityWarning):
        res = invoc.fit(problem, demos, method="residual")
    assert len(res.unidentified) == 1
    v = res.unidentified[0]
    assert abs(abs(v[3]) - 2 / np.sqrt(5)) < 1e-6 and abs(abs(v[4]) - 1 / np.sqrt(5)) < 1e-6


def test_discrete_fit_is_exact_where_continuous_fit_is_biased_by_the_step():
    # Demonstrations optimal for the Euler discretization of a continuous LQ
    # problem: the discrete fit recovers the weights, the continuous fit of the
    # same samples is off by O(dt).
    cont = linear_quadratic([[0.0, 1.0], [-1.0, -0.2]], [[0.0], [1.0]], tf=4.0)
    truth = np.array([1.0, 0.5, 0.3])
    errors = {}
    for T in (40, 80):
        problem = discretize(cont, T, scheme="euler")
        demos = [solve_forward(problem, truth, x0, method="ddp") for x0 in ([1.0, 0.0], [0.0, 1.0])]
        disc = invoc.fit(problem, demos, method="residual")
        np.testing.assert_allclose(disc.weights, truth, rtol=1e-10)
        as_continuous = [invoc.Trajectory(d.t, d.x, np.vstack([d.u, d.u[-1:]])) for d in demos]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", IdentifiabilityWarning)
            cfit = invoc.fit(cont, as_continuous, method="residual")
        errors[T] = np.max(np.abs(cfit.weights - truth) / truth)
    assert errors[40] > 1e-3                      # a bias, far above the discrete fit's error
    assert 1.6 < errors[40] / errors[80] < 2.5    # first order in dt


def test_quadrotor_residual_recovers_weights():
    problem = discrete_quadrotor(dt=0.1, horizon=50)
    hover = np.full((50, 4), QuadrotorParameters().hover_thrust)
    demos = [solve_forward(problem, QUADROTOR_WEIGHTS, x0, method="ddp", initial_inputs=hover)
             for x0 in quadrotor_initial_states(2, seed=1)]
    res = invoc.fit(problem, demos, method="residual")
    np.testing.assert_allclose(res.weights, QUADROTOR_WEIGHTS, rtol=1e-8)
    norm = np.linalg.norm(demos[0].x[:, 6:10], axis=1)
    assert np.max(np.abs(norm - 1.0)) < 1e-4      # the quaternion stays near unit norm


def test_eiv_at_zero_noise_agrees_with_residual_and_standard_errors_cover():
    problem = _unicycle(T=20)
    demos = [solve_forward(problem, W, x0, method="ddp") for x0 in X0S[:2]]
    res = invoc.fit(problem, demos, method="residual")
    eiv = invoc.fit(problem, demos, method="eiv", noise_levels=1e-3)
    np.testing.assert_allclose(eiv.weights, res.weights, rtol=1e-8)
    assert eiv.goodness_of_fit < 1e-12
    for est, demo in zip(eiv.trajectories, demos):
        np.testing.assert_allclose(est.x, demo.x, atol=1e-8)
        np.testing.assert_allclose(est.costate, demo.costate, atol=1e-6)
    # With noise: the estimate is within a few standard errors of the truth.
    rng = np.random.default_rng(5)
    sigma = 3e-3
    noisy = [DiscreteTrajectory(d.x + sigma * rng.normal(size=d.x.shape),
                                d.u + sigma * rng.normal(size=d.u.shape)) for d in demos]
    est = invoc.fit(problem, noisy, method="eiv", noise_levels=sigma)
    se = est.standard_errors
    assert se[0] == 0 and np.all(se[1:] > 0)
    assert np.all(np.abs(est.weights - W) <= 4 * se + 1e-12)
    assert 0.5 < est.goodness_of_fit < 1.5


def test_bad_observations_are_named():
    problem = _unicycle(T=10)
    traj = invoc.Trajectory(np.linspace(0, 1, 11), np.zeros((11, 3)), np.zeros((11, 2)))
    with pytest.raises(ValueError, match="observation 0 is a Trajectory"):
        invoc.fit(problem, [traj], method="residual")
    with pytest.raises(ValueError, match="observation 1 has horizon 5"):
        invoc.fit(problem, [DiscreteTrajectory(np.zeros((11, 3)), np.zeros((10, 2))),
                            DiscreteTrajectory(np.zeros((6, 3)), np.zeros((5, 2)))],
                  method="residual")
    with pytest.raises(ValueError, match="for a discrete-time problem"):
        invoc.fit(problem, [traj], method="mombaur")


@pytest.mark.parametrize("method", ["residual", "eiv"])
def test_both_discrete_methods_check_their_shared_arguments_up_front(method):
    # One preamble (check_discrete_arguments): the same message from both
    # methods, before any reduction or NLP is built.
    problem = _unicycle(T=10, terminal="fixed")
    demo = DiscreteTrajectory(np.zeros((11, 3)), np.zeros((10, 2)), dt=0.1)
    for kwargs, msg in [({"normalization_index": 4}, r"normalization_index must be an integer in \[0, 4\)"),
                        ({"normalization_index": True}, "normalization_index"),
                        ({"normalization_value": 0.0}, "normalization_value must be finite and nonzero"),
                        ({"normalization_value": "one"}, "normalization_value"),
                        ({"transversality": True}, "cannot be imposed on a fixed final state")]:
        with pytest.raises(ValueError, match=msg):
            invoc.fit(problem, [demo], method=method, **kwargs)


def test_batched_reduction_matches_per_observation_twin():
    """The stage QRs batched over observations = the per-observation sweep (1e-9), both
    transversality settings, noisy (non-optimal) data so that the residual is not zero."""
    from invoc.ioc.discrete_residual import (_costates_batch, reduce_discrete,
                                             reduce_discrete_batch)
    problem = _unicycle()
    rng = np.random.default_rng(3)
    obs = [DiscreteTrajectory(d.x + 1e-2 * rng.normal(size=d.x.shape), d.u, dt=0.1)
           for d in (solve_forward(problem, W, x0, method="ddp") for x0 in X0S)]
    for flag in (True, False):
        fast = reduce_discrete_batch(problem, obs, flag)
        lam = _costates_batch(fast, W)
        for o, f, lf in zip(obs, fast, lam):
            slow = reduce_discrete(problem, o, flag)
            H = slow.R.T @ slow.R
            np.testing.assert_allclose(f.R.T @ f.R, H, atol=1e-9 * np.abs(H).max())
            np.testing.assert_allclose(lf, slow.costates(W), atol=1e-9)
