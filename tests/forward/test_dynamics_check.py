"""The post-solve dynamics check of every forward method (issue 17, defect 3).

``xdot = exp(x) + u`` from ``x0 = 5`` has a transient far faster than the
default mesh resolves: IPOPT converges on the discrete problem
(``Solve_Succeeded``) although the polynomial misses the dynamics by 20% of
their size between the nodes.  Reference for "wrong": the defect recomputed
point by point below (slow twin), independent of the vectorized check.
"""

import casadi as ca
import numpy as np
import pytest

from invoc import ForwardSolveError, OptimalControlProblem, Trajectory, solve_forward
from invoc.forward.checks import DYNAMICS_TOL, dynamics_defect
from invoc.systems import double_integrator, unicycle


def _stiff():
    return OptimalControlProblem(lambda t, x, u: [ca.exp(x[0]) + u[0]],
                                 lambda t, x, u: [u[0] ** 2, x[0] ** 2], 1, 1, 10.0)


def _slow_defect(problem, traj):
    """Piece by piece with adaptive quadrature (scipy.integrate.quad), one component at a time."""
    from scipy.integrate import quad

    t, x = traj.t, traj.x
    n = x.shape[1]

    def f(s, j):
        xs, us = traj.state_at(np.array([s]))[0], traj.input_at(np.array([s]))[0]
        return float(np.asarray(problem.f(s, xs, us)).ravel()[j])

    total = np.zeros(n)
    for k in range(len(t) - 1):
        for j in range(n):
            integral = quad(f, t[k], t[k + 1], args=(j,), epsabs=1e-14, epsrel=1e-12)[0]
            total[j] += abs(x[k + 1, j] - x[k, j] - integral)
    return float(np.max(total / (1.0 + np.abs(x).max(axis=0))))


def test_converged_but_wrong_collocation_raises():
    with pytest.raises(ForwardSolveError, match="does not satisfy the dynamics") as info:
        solve_forward(_stiff(), [1.0, 1.0], [5.0])
    traj = info.value.trajectory
    assert traj.stats.success is False
    defect = traj.stats.extra["dynamics_defect"]
    assert defect > 0.09 > DYNAMICS_TOL
    # 4-point Gauss against adaptive quadrature: equal to the quadrature error.
    assert defect == pytest.approx(_slow_defect(_stiff(), traj), rel=1e-3)


def test_without_raising_the_reason_is_in_the_status():
    traj = solve_forward(_stiff(), [1.0, 1.0], [5.0], raise_on_failure=False)
    assert traj.stats.success is False
    assert "dynamics defect" in traj.stats.status and "dynamics_tol" in traj.stats.status


def test_refine_that_misses_its_tolerance_raises():
    # Before: success=False returned although raise_on_failure defaults to True.
    with pytest.raises(ForwardSolveError, match="mesh tolerance"):
        solve_forward(_stiff(), [1.0, 1.0], [5.0], refine=True, max_refinements=1)
    traj = solve_forward(_stiff(), [1.0, 1.0], [5.0], refine=True, max_refinements=1,
                         raise_on_failure=False)
    assert traj.stats.success is False


def test_riccati_solution_passes_and_records_its_defect():
    problem = double_integrator()
    traj = solve_forward(problem, [1.0, 1.0, 1.0], [1.0, -0.5], method="riccati")
    d = traj.stats.extra["dynamics_defect"]
    assert d < 1e-6


def test_accurate_solutions_pass_and_record_their_defect():
    problem = unicycle()
    w, x0 = [0.5, 0.8, 0.3, 0.6], [1.5, -2.0, 0.7]
    col = solve_forward(problem, w, x0)
    ind = solve_forward(problem, w, x0, method="indirect", warm_start=col)
    for traj in (col, ind):
        d = traj.stats.extra["dynamics_defect"]
        assert d < 1e-6


def test_a_wrong_trajectory_fails_the_check():
    # The indirect solution's states with another input: the dynamics do not hold.
    problem = unicycle()
    ind = solve_forward(problem, [0.5, 0.8, 0.3, 0.6], [1.5, -2.0, 0.7], method="indirect")
    t = np.linspace(ind.t0, ind.tf, 41)
    wrong = Trajectory(t, ind.state_at(t), ind.input_at(t) + 0.1)
    d, t_max = dynamics_defect(problem, wrong)
    assert d > DYNAMICS_TOL and wrong.t0 <= t_max <= wrong.tf
    assert d == pytest.approx(_slow_defect(problem, wrong), rel=1e-3)


def test_tolerance_is_validated():
    with pytest.raises(ValueError, match="dynamics_tol"):
        solve_forward(unicycle(), [1, 1, 1, 1], [1, 0, 0], dynamics_tol=-1.0)
