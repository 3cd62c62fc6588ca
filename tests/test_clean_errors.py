"""Errors from deep inside NumPy, CasADi or joblib become ValueError/TypeError
naming the argument (issue 17, defect 10)."""

import casadi as ca
import numpy as np
import pytest

import invoc
from invoc import OptimalControlProblem, Trajectory, fit, solve_forward
from invoc.systems import unicycle

W, X0 = [0.5, 0.8, 0.3, 0.6], [1.5, -2.0, 0.7]


@pytest.fixture(scope="module")
def uni():
    problem = unicycle()
    return problem, solve_forward(problem, W, X0, method="indirect")


def test_noise_levels_of_the_wrong_length(uni):
    problem, obs = uni
    with pytest.raises(ValueError, match=r"noise_levels must be one positive number or 4"):
        fit(problem, obs, method="eiv", noise_levels=[1, 2])


def test_unknown_ipopt_option(uni):
    problem, obs = uni
    for call in (lambda: solve_forward(problem, W, X0, ipopt_options={"bogus_opt": 3}),
                 lambda: fit(problem, obs, method="eiv", ipopt_options={"bogus_opt": 3}),
                 lambda: fit(problem, obs, method="mombaur",
                             forward_options={"ipopt_options": {"bogus_opt": 3}})):
        with pytest.raises(ValueError, match="ipopt_options.*No such IPOPT option: bogus_opt"):
            call()
    with pytest.raises(ValueError, match="ipopt_options"):
        solve_forward(problem, W, X0, ipopt_options={"max_iter": -3})
    with pytest.raises(TypeError, match="ipopt_options"):
        solve_forward(problem, W, X0, ipopt_options={"max_iter": [3]})


@pytest.mark.parametrize("n_jobs, error", [(0, ValueError), (-5, ValueError),
                                           ("abc", TypeError), (2.5, TypeError),
                                           (True, TypeError)])
def test_bad_n_jobs(uni, n_jobs, error):
    problem, obs = uni
    with pytest.raises(error, match="n_jobs"):
        fit(problem, [obs, obs], method="residual", n_jobs=n_jobs)


def test_index_past_the_state_vector():
    with pytest.raises(ValueError, match=r"dynamics\(t, x, u\) raised .*x\[0\]\.\.x\[2\]"):
        OptimalControlProblem(lambda t, x, u: [x[5], x[1], u[0]],
                              lambda t, x, u: [u[0] ** 2], 3, 1, 1.0)
    with pytest.raises(ValueError, match=r"basis\(t, x, u\) raised"):
        OptimalControlProblem(lambda t, x, u: [u[0]], lambda t, x, u: [u[3] ** 2], 1, 1, 1.0)


def test_complex_samples_are_refused():
    t = np.linspace(0, 1, 5)
    with pytest.raises(TypeError, match="x is complex"):
        Trajectory(t, np.ones((5, 1)) * (1 + 1j), np.ones((5, 1)))
    with pytest.raises(TypeError, match="complex"):
        Trajectory(t + 0j, np.ones((5, 1)), np.ones((5, 1)))
    with pytest.raises(TypeError, match="x0 is complex"):
        solve_forward(unicycle(), W, np.array(X0) + 1j)
    with pytest.raises(TypeError, match="weights is complex"):
        solve_forward(unicycle(), np.array(W) * 1j, X0)
    with pytest.raises(TypeError, match="complex"):
        invoc.observe.from_samples(t, np.ones((5, 1)) * 1j, np.ones((5, 1)))
