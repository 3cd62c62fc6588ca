"""Recovery of unobserved inputs (invoc.observe.inputs).

References: the true inputs of a forward-solved unicycle; closed-form
inverses of a nonlinear system; a per-sample ``numpy.linalg.lstsq`` loop for
an over-determined affine system; SciPy's own spline derivative.
"""

import casadi as ca
import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from invoc import OptimalControlProblem, solve_forward
from invoc.observe import InputRecoveryError, from_samples, recover_inputs, sample_trajectory
from invoc.systems import unicycle


@pytest.fixture(scope="module")
def unicycle_truth():
    problem = unicycle()
    weights = np.array([0.5, 0.8, 0.3, 0.6])
    # A fine collocation mesh: states and inputs accurate far below the
    # spline errors measured here.
    traj = solve_forward(problem, weights, [1.0, -1.5, 0.7], intervals=60, degree=8)
    return problem, traj


def test_unicycle_inputs_recovered_to_spline_accuracy(unicycle_truth):
    problem, truth = unicycle_truth
    grid = np.linspace(problem.t0, problem.tf, 4001)
    hs, errs = [], []
    for k in (200, 400, 800, 1600):
        s = sample_trajectory(truth, problem.tf / k, channels=["x1", "x2", "x3"])
        obs = from_samples(s.t, s.values, problem=problem, smoothing=0)
        # Twin: for the unicycle u = x3dot, so at the samples the recovered
        # input is SciPy's not-a-knot spline of x3, differentiated.
        ref = make_interp_spline(s.t, s.values[:, 2], k=3).derivative()(s.t)
        np.testing.assert_allclose(obs.u[:, 0], ref, rtol=0, atol=1e-10)
        hs.append(problem.tf / k)
        errs.append(np.max(np.abs(obs.input_at(grid)[:, 0] - truth.input_at(grid)[:, 0])))
        rec = obs.stats.extra["input_recovery"]
        # the position equations are not satisfied exactly by a spline (O(h^3))
        assert rec["residual_max"] < 10 * hs[-1] ** 3
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    # derivative of a cubic interpolant: third order (the largest error is at
    # the ends; the interior converges faster)
    assert 2.6 < slope < 3.4, (slope, errs)
    assert errs[-1] < 1e-7


def _nonlinear_problem():
    # xdot1 = sinh(u1) + x2, xdot2 = u2^3 + u2 + x1: Gauss-Newton needs several
    # steps; the inverses are closed form.
    return OptimalControlProblem(
        dynamics=lambda t, x, u: [ca.sinh(u[0]) + x[1], u[1] ** 3 + u[1] + x[0]],
        basis=lambda t, x, u: [x[0] ** 2, u[0] ** 2, u[1] ** 2],
        n_states=2, n_inputs=2, tf=1.0)


def _cubic_root(b):
    # the real root of v^3 + v - b = 0 (Cardano, discriminant > 0)
    q = np.sqrt(b ** 2 / 4 + 1 / 27)
    return np.cbrt(b / 2 + q) + np.cbrt(b / 2 - q)


def test_nonlinear_inputs_match_closed_form():
    problem = _nonlinear_problem()
    rng = np.random.default_rng(0)
    N = 200
    t = np.linspace(0, 1, N)
    x = rng.standard_normal((N, 2))
    xdot = 3 * rng.standard_normal((N, 2))
    u, info = recover_inputs(problem, t, x, xdot, return_info=True)
    np.testing.assert_allclose(u[:, 0], np.arcsinh(xdot[:, 0] - x[:, 1]), atol=1e-10)
    np.testing.assert_allclose(u[:, 1], _cubic_root(xdot[:, 1] - x[:, 0]), atol=1e-10)
    assert info["iterations"] > 2
    assert info["residual_max"] < 1e-10


def test_overdetermined_affine_system_is_least_squares():
    # xdot = a(x) + b(x) u with n = 3 > m = 2; twin: lstsq at each sample.
    problem = OptimalControlProblem(
        dynamics=lambda t, x, u: [x[1] + u[0] + 2 * u[1], ca.sin(x[0]) * u[0] - u[1],
                                  x[2] + (1 + x[0] ** 2) * u[1]],
        basis=lambda t, x, u: [u[0] ** 2, u[1] ** 2],
        n_states=3, n_inputs=2, tf=1.0)
    rng = np.random.default_rng(1)
    N = 50
    t = np.linspace(0, 1, N)
    x = rng.standard_normal((N, 3))
    xdot = rng.standard_normal((N, 3))
    u = recover_inputs(problem, t, x, xdot)
    for i in range(N):
        a = np.array([x[i, 1], 0.0, x[i, 2]])
        b = np.array([[1.0, 2.0], [np.sin(x[i, 0]), -1.0], [0.0, 1 + x[i, 0] ** 2]])
        ref = np.linalg.lstsq(b, xdot[i] - a, rcond=None)[0]
        np.testing.assert_allclose(u[i], ref, atol=1e-10)


def test_fixed_inputs_are_kept_and_the_rest_solved():
    problem = _nonlinear_problem()
    rng = np.random.default_rng(2)
    t = np.linspace(0, 1, 30)
    x = rng.standard_normal((30, 2))
    xdot = rng.standard_normal((30, 2))
    known = rng.standard_normal(30)
    u = recover_inputs(problem, t, x, xdot, fixed_inputs={0: known})
    np.testing.assert_array_equal(u[:, 0], known)
    np.testing.assert_allclose(u[:, 1], _cubic_root(xdot[:, 1] - x[:, 0]), atol=1e-10)


def test_rank_deficient_inputs_raise():
    # the two inputs enter only as their sum: df/du has rank 1 < 2 everywhere
    summed = OptimalControlProblem(
        dynamics=lambda t, x, u: [x[1], u[0] + u[1]],
        basis=lambda t, x, u: [u[0] ** 2, u[1] ** 2], n_states=2, n_inputs=2, tf=1.0)
    t = np.linspace(0, 1, 10)
    z = np.zeros((10, 2))
    with pytest.raises(ValueError, match=r"do not determine the inputs \['u1', 'u2'\].*rank 1 < 2"):
        recover_inputs(summed, t, z, z)
    # the input is lost where x1 = 0 (sample 4 of these)
    scaled = OptimalControlProblem(
        dynamics=lambda t, x, u: [x[0] * u[0]],
        basis=lambda t, x, u: [u[0] ** 2], n_states=1, n_inputs=1, tf=1.0)
    x = np.linspace(-1, 1, 9)[:, None]
    with pytest.raises(ValueError, match=r"rank 0 < 1 at sample 4 \(t=0.5\)"):
        recover_inputs(scaled, np.linspace(0, 1, 9), x, np.ones((9, 1)))
    # ... and through from_samples, with the missing inputs
    with pytest.raises(ValueError, match="do not determine"):
        from_samples(np.linspace(0, 1, 10), np.column_stack([np.linspace(0, 1, 10)] * 2),
                     problem=summed)


def test_non_convergence_raises_typed_error():
    problem = _nonlinear_problem()
    t = np.linspace(0, 1, 5)
    x = np.zeros((5, 2))
    xdot = np.full((5, 2), 50.0)
    with pytest.raises(InputRecoveryError, match="did not converge") as info:
        recover_inputs(problem, t, x, xdot, max_iter=2)
    assert info.value.status == "max_iter" and info.value.iterations == 2


def test_from_samples_with_one_input_column_unobserved():
    # u2 not measured (a NaN column): u1 is smoothed like the states, u2
    # recovered; reference: the closed-form inverse at the spline's values.
    problem = _nonlinear_problem()
    t = np.linspace(0.0, 1.0, 41)
    x = np.column_stack([np.sin(2 * t), t ** 2])
    u = np.column_stack([0.3 * t, np.full_like(t, np.nan)])
    obs = from_samples(t, x, u, problem=problem, smoothing=0)
    np.testing.assert_allclose(obs.u[:, 0], 0.3 * t, atol=1e-12)
    xdot = obs.state_at(t, nu=1)
    np.testing.assert_allclose(obs.u[:, 1], _cubic_root(xdot[:, 1] - obs.x[:, 0]), atol=1e-10)
    assert obs.stats.extra["samples"].channels == ("x1", "x2", "u1")
