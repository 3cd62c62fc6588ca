"""Errors-in-variables IOC with a free final time and per-component transversality.

Reference: a Pontryagin extremal of the double integrator with cost
``integral (1 + c1 u^2 + c2 v^2) dt``, free final velocity and free final
time (indirect solver, H = 0 along it); the EIV estimate on its samples must
return the true weights and satisfy H(tf) = 0 and p_v(tf) = 0; on noisy
samples of the position alone it must lie within 4 standard deviations of
the Cramer-Rao bound (computed by shooting, ``invoc.ioc.cramer_rao``).
"""

import casadi as ca
import numpy as np

import invoc
from invoc import OptimalControlProblem, solve_forward
from invoc.ioc.cramer_rao import shooting_bound

TRUTH = np.array([1.0, 0.5, 0.3])


def test_eiv_free_final_time_on_exact_samples():
    problem = OptimalControlProblem(lambda t, x, u: [x[1], u[0]],
                                    lambda t, x, u: [1, u[0] ** 2, x[1] ** 2], 2, 1,
                                    tf="free", tf_bounds=(0.2, 20.0),
                                    terminal=["fixed", "free"])
    ext = solve_forward(problem, TRUTH, [0.0, 0.0], [3.0, np.nan], method="indirect")
    t = np.linspace(0.0, ext.tf, 41)
    obs = invoc.Trajectory(t, ext.state_at(t), ext.input_at(t))
    res = invoc.fit(problem, obs, method="eiv", noise_levels=0.01)
    np.testing.assert_allclose(res.weights, TRUTH, atol=1e-6)
    est = res.trajectories[0]
    assert abs(est.tf - ext.tf) < 1e-12                       # the horizon ends at the last sample
    assert abs(est.costate[-1, 1]) < 1e-8                      # p_v(tf) = 0 (free velocity)
    H = problem.hamiltonian(est.tf, est.xf, est.u[-1], est.costate[-1], res.weights)
    assert abs(float(H)) < 1e-8
    assert res.options["final_time"] == "free"


def test_eiv_free_final_time_checks_the_horizon():
    problem = OptimalControlProblem(lambda t, x, u: [x[1], u[0]],
                                    lambda t, x, u: [1, u[0] ** 2], 2, 1, tf="free",
                                    tf_bounds=(0.2, 2.0), terminal=["fixed", "free"])
    t = np.linspace(0.0, 3.0, 20)
    obs = invoc.Samples(t, np.column_stack([t, np.ones_like(t)]), ["x1", "x2"])
    import pytest
    with pytest.raises(ValueError, match=r"observation 0 spans \[0.0, 3.0\]: with a free final "
                                         "time"):
        invoc.fit(problem, obs, method="eiv")


def _double_integrator_extremal(z, th):
    """State-costate ODE and end conditions of the extremals, weights (1, th)."""
    x, v, px, pv = z[0], z[1], z[2], z[3]
    u = -pv / (2 * th[0])                                     # H_u = 0
    H = 1 + th[0] * u ** 2 + th[1] * v ** 2 + px * v + pv * u
    return ca.vertcat(v, u, 0, -(2 * th[1] * v + px)), ca.vertcat(pv, H)


def test_eiv_on_noisy_positions_within_four_cramer_rao_sd():
    """The second free-time system of the walking fix: positions only, 1 cm noise,
    the default initialization (no start given): the estimate is the true
    extremal, not the degenerate constant-velocity one (c1 -> 0) that an
    initialization fit interpolating the noise led to."""
    problem = OptimalControlProblem(lambda t, x, u: [x[1], u[0]],
                                    lambda t, x, u: [1, u[0] ** 2, x[1] ** 2], 2, 1,
                                    tf="free", tf_bounds=(0.2, 20.0),
                                    terminal=["fixed", "free"])
    ext = solve_forward(problem, TRUTH, [0.0, 0.0], [3.0, np.nan], method="indirect")
    t = np.linspace(0.0, ext.tf, int(ext.tf * 100) + 1)
    rng = np.random.default_rng(1)
    obs = invoc.Samples(t, ext.state_at(t)[:, :1] + 0.01 * rng.standard_normal((len(t), 1)),
                        ["x1"])
    cov, nominal = shooting_bound(lambda z, th: _double_integrator_extremal(z, th)[0],
                                 lambda z, th: _double_integrator_extremal(z, th)[1], 4, 2,
                                 TRUTH[1:], np.concatenate([ext.x0, ext.costate[0]]), t, [0],
                                 [0.01])
    sd = np.sqrt(np.diag(cov))
    assert np.abs(nominal[:, 0] - ext.state_at(t)[:, 0]).max() < 1e-6
    res = invoc.fit(problem, obs, method="eiv", noise_levels=[0.01, 1.0, 1.0], intervals=10,
                    degree=4)
    assert res.success
    assert np.all(np.abs(res.weights[1:] - TRUTH[1:]) < 4 * sd), (res.weights, sd)
    assert res.weights[1] > 0.25        # not the degenerate extremal
    assert res.extra["initialization_regularization"][0] > 1e-8   # the discrepancy principle acted
