"""Errors-in-variables IOC with a free final time and per-component transversality.

Reference: a Pontryagin extremal of the double integrator with cost
``integral (1 + c1 u^2 + c2 v^2) dt``, free final velocity and free final
time (indirect solver, H = 0 along it); the EIV estimate on its samples must
return the true weights and satisfy H(tf) = 0 and p_v(tf) = 0.
"""

import numpy as np

import invoc
from invoc import OptimalControlProblem, solve_forward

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
