"""Acceptance tests of the LGR collocation solver.

Reference: the exact solution of the linear-quadratic regulator by the Riccati
differential equation (:func:`invoc.forward.lqr.solve_lq_problem`, itself
tested against closed forms, the algebraic Riccati equation, a matrix
exponential and dense least squares in ``test_lqr.py``).

The random LQR instances follow section 2.3.2 with the settings of
REFERENCE.md: ``A`` with N(0, 1) entries scaled to spectral radius 0.9, ``B``
N(0, 1), controllable, ``Q = diag U[0, 1]``, ``R = diag U[0.05, 1]``,
``tf = 10``, ``x0 ~ N(0, 5 I)``.

Mesh.  The accuracy targets (relative cost 1e-8, state 1e-6) need 40
intervals of degree 9 on this class: closed-loop eigenvalues reach ~10 in
magnitude (hypothesis found one at -9.6, where 30 x 8 gave a state error of
2.2e-6 and 40 x 9 1.4e-8).  The default mesh (30 x 8) is coarser than that;
the former default 20 x 6 reached, on 11 random instances, a relative cost
error of 1.4e-8, a state error of 2.6e-5 and a relative costate error of
4.5e-5; ``test_default_mesh_accuracy`` holds the default to the bounds
measured for 20 x 6.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from invoc import OptimalControlProblem, solve_forward
from invoc.errors import ForwardSolveError
from invoc.forward.lqr import solve_lq_problem
from invoc.systems import linear_quadratic, lqr_trial, unicycle

MESH = {"intervals": 40, "degree": 9}
T_FINE = np.linspace(0.0, 10.0, 4001)


def random_lqr(rng: np.random.Generator, n: int = 5, m: int = 3):
    """A random stable, controllable LQR instance (eq. 2.40): problem, weights, x0."""
    trial = lqr_trial(rng, n, m)
    return trial.problem, trial.weights, trial.x0


def _errors(traj, exact):
    cost = abs(traj.stats.objective - exact.stats.objective) / abs(exact.stats.objective)
    state = np.abs(traj.state_at(T_FINE) - exact.state_at(T_FINE)).max()
    costate = (np.abs(traj.costate_at(T_FINE) - exact.costate_at(T_FINE)).max()
               / np.abs(exact.costate_at(T_FINE)).max())
    return cost, state, costate


def _check_against_riccati(problem, weights, x0, **mesh):
    exact = solve_lq_problem(problem, weights, x0)
    traj = solve_forward(problem, weights, x0, **mesh)
    assert traj.stats.success and exact.stats.success
    cost, state, costate = _errors(traj, exact)
    assert cost <= 1e-8
    assert state <= 1e-6
    # costate from the defect multipliers (Radau costate mapping), relative to max |p|
    assert costate <= 1e-6
    # the collocation objective is the cost of its own trajectory (quadrature)
    assert traj.cost(problem, weights) == pytest.approx(traj.stats.objective, rel=1e-9)
    return cost, state, costate


def test_random_lqr_matches_riccati():
    problem, weights, x0 = random_lqr(np.random.default_rng(2024))
    _check_against_riccati(problem, weights, x0, **MESH)


@settings(max_examples=8, deadline=None, derandomize=True)
@given(seed=st.integers(min_value=0, max_value=2**32 - 1))
@example(seed=2296477)          # closed-loop eigenvalue -9.6: the fastest met so far
def test_random_lqr_property(seed):
    problem, weights, x0 = random_lqr(np.random.default_rng(seed))
    _check_against_riccati(problem, weights, x0, **MESH)


def test_default_mesh_accuracy():
    # The default mesh on one instance of this class; the bounds are ~10x
    # above what the coarser former default 20 x 6 gave (relative cost
    # 2.0e-10, state 3.2e-6, relative costate 7.3e-6).
    problem, weights, x0 = random_lqr(np.random.default_rng(7))
    exact = solve_lq_problem(problem, weights, x0)
    traj = solve_forward(problem, weights, x0)
    cost, state, costate = _errors(traj, exact)
    assert cost <= 2e-9
    assert state <= 3e-5
    assert costate <= 7e-5


# ------------------------------------------------------ caching and warm start

C_UNI = np.array([0.5, 0.8, 0.3, 0.6])
X0_UNI = np.array([1.5, -2.0, 0.7])


def test_cached_nlp_reused_and_warm_start_saves_iterations():
    # The unicycle (nonlinear: IPOPT needs ~20 iterations; on an LQR, a convex
    # QP, IPOPT converges in one iteration and warm start cannot help).
    problem = unicycle()
    first = solve_forward(problem, C_UNI, X0_UNI)
    assert first.stats.extra["cached"] is False and first.stats.extra["build_time"] > 0
    c2 = C_UNI * np.array([1.02, 0.99, 1.01, 1.0])
    x2 = X0_UNI + np.array([0.05, -0.03, 0.02])
    cold = solve_forward(problem, c2, x2)
    assert cold.stats.extra["cached"] is True and cold.stats.extra["build_time"] == 0.0
    warm = solve_forward(problem, c2, x2, warm_start=first)
    assert warm.stats.extra["cached"] is True and warm.stats.extra["warm_started"]
    assert cold.stats.success and warm.stats.success
    assert warm.stats.iterations < cold.stats.iterations / 2
    # the same optimum either way (IPOPT tol 1e-10)
    assert warm.stats.objective == pytest.approx(cold.stats.objective, rel=1e-9)
    np.testing.assert_allclose(warm.state_at(T_FINE), cold.state_at(T_FINE), atol=1e-6)
    # a different mesh is a different NLP
    other = solve_forward(problem, C_UNI, X0_UNI, intervals=10)
    assert other.stats.extra["cached"] is False


# ------------------------------------------------------------- bad inputs

def _fresh_lqr():
    return linear_quadratic([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 5.0)


@pytest.mark.parametrize("args, kwargs, match", [
    (([1.0, 1.0, 1.0], [1.0, 0.0, 0.0]), {}, "x0"),                     # wrong-length x0
    (([1.0, 1.0], [1.0, 0.0]), {}, "weights"),                          # wrong-length weights
    (([1.0, np.nan, 1.0], [1.0, 0.0]), {}, "weights"),                  # NaN weight
    (([1.0, 1.0, 1.0], [np.nan, 0.0]), {}, "x0"),                       # NaN state
    (([1.0, 1.0, 1.0], [1.0, 0.0], [0.0, 0.0]), {}, "xf must be None"),  # xf on a free problem
    (([1.0, 1.0, 1.0], [1.0, 0.0]), {"method": "shooting"}, "method"),
    (([1.0, 1.0, 1.0], [1.0, 0.0]), {"intervals": 0}, "intervals"),
    (([1.0, 1.0, 1.0], [1.0, 0.0]), {"degree": 0}, "degree"),
    (([1.0, 1.0, 1.0], [1.0, 0.0]), {"warm_start": "guess"}, "warm_start"),
])
def test_bad_inputs_raise_before_any_solver_runs(args, kwargs, match):
    problem = _fresh_lqr()
    with pytest.raises(ValueError, match=match):
        solve_forward(problem, *args, **kwargs)
    # no NLP was built (the transcription cache is created by the first solve)
    assert not problem.cache_count("collocation")


def test_fixed_terminal_requires_xf_and_warm_start_dimensions():
    fixed = linear_quadratic([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 5.0, terminal="fixed")
    with pytest.raises(ValueError, match="xf is required"):
        solve_forward(fixed, [1.0, 1.0, 1.0], [1.0, 0.0])
    with pytest.raises(ValueError, match="xf"):
        solve_forward(fixed, [1.0, 1.0, 1.0], [1.0, 0.0], [1.0])
    assert not fixed.cache_count("collocation")
    uni = solve_forward(unicycle(), C_UNI, X0_UNI)
    problem = _fresh_lqr()
    with pytest.raises(ValueError, match="warm_start"):
        solve_forward(problem, [1.0, 1.0, 1.0], [1.0, 0.0], warm_start=uni)
    assert not problem.cache_count("collocation")


def test_basis_returning_a_matrix_is_rejected():
    with pytest.raises(ValueError, match="basis must return a vector"):
        OptimalControlProblem(lambda t, x, u: [u[0]],
                              lambda t, x, u: ca.vertcat(ca.horzcat(x[0], u[0]),
                                                         ca.horzcat(u[0], x[0])),
                              1, 1, 1.0)


# ------------------------------------------------------------- failures

def test_forced_failure_raises_with_status_and_iterations():
    problem = unicycle()
    with pytest.raises(ForwardSolveError) as info:
        solve_forward(problem, C_UNI, X0_UNI, ipopt_options={"max_iter": 1})
    err = info.value
    assert err.status == "Maximum_Iterations_Exceeded"
    assert err.iterations == 1 and err.method == "collocation"
    assert err.trajectory is not None and err.trajectory.stats.success is False
    traj = solve_forward(problem, C_UNI, X0_UNI, ipopt_options={"max_iter": 1},
                         raise_on_failure=False)
    assert traj.stats.success is False
    assert traj.stats.status == "Maximum_Iterations_Exceeded" and traj.stats.iterations == 1


def test_a_collocation_trajectory_pickles_without_its_warm_start():
    # The warm start restarts this process's solver object only; a trajectory
    # sent to a worker process (n_jobs, Dask) must pickle, and arrives without it.
    import pickle

    from invoc.systems import unicycle
    traj = solve_forward(unicycle(4.0), [1.0, 0.5, 0.8, 0.3], [1.0, -1.0, 0.5], intervals=10)
    assert traj.stats.warm_start is not None
    back = pickle.loads(pickle.dumps(traj))
    assert back.stats.warm_start is None and back.stats.iterations == traj.stats.iterations
    np.testing.assert_array_equal(back.x, traj.x)
    np.testing.assert_array_equal(back.costate, traj.costate)
