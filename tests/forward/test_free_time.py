"""Free final time and per-component terminal conditions in the forward solvers.

References: the double integrator ``x'' = u`` with cost ``integral (c0 + u^2) dt``
from rest at 0 to position D has closed-form optimal final times.  At rest at
D (both components fixed) the minimum energy for horizon T is ``12 D^2 / T^3``,
so ``T* = (36 D^2 / c0)^(1/4)``; with the final velocity free it is
``3 D^2 / T^3`` and ``T* = (9 D^2 / c0)^(1/4)``.  For the walking model the
reference is Pontryagin's free-time condition ``H(t) = 0`` along the whole
trajectory (time-invariant problem).
"""

import numpy as np
import pytest

import invoc
from invoc import OptimalControlProblem, solve_forward
from invoc.systems.walking import MOMBAUR_WEIGHTS, walking

C0, D = 2.0, 3.0
CASES = [(["fixed", "fixed"], (36 * D ** 2 / C0) ** 0.25, [D, 0.0]),
         (["fixed", "free"], (9 * D ** 2 / C0) ** 0.25, [D, np.nan])]


def _double_integrator(terminal):
    return OptimalControlProblem(lambda t, x, u: [x[1], u[0]], lambda t, x, u: [1, u[0] ** 2],
                                 2, 1, tf="free", tf_bounds=(0.2, 20.0), terminal=terminal)


def _hamiltonian(problem, traj, c):
    t = np.linspace(traj.t0, traj.tf, 400)
    p = traj.costate_at(t)
    f = problem.eval_dynamics(t, traj.state_at(t), traj.input_at(t))
    phi = problem.eval_basis(t, traj.state_at(t), traj.input_at(t))
    return phi @ c + np.sum(p * f, axis=1)


@pytest.mark.parametrize("terminal, T_ref, xf", CASES)
@pytest.mark.parametrize("method", ["collocation", "indirect"])
def test_double_integrator_optimal_final_time(terminal, T_ref, xf, method):
    problem = _double_integrator(terminal)
    c = np.array([C0, 1.0])
    traj = solve_forward(problem, c, [0.0, 0.0], xf, method=method)
    assert traj.stats.success
    assert abs(traj.t[-1] - T_ref) < 1e-8
    assert abs(traj.xf[0] - D) < 1e-10
    if terminal[1] == "fixed":
        assert abs(traj.xf[1]) < 1e-10
    else:
        assert abs(traj.costate[-1, 1]) < 1e-8          # transversality of the free velocity
    assert np.max(np.abs(_hamiltonian(problem, traj, c))) < 1e-8
    # The cost from the closed form: c0 T + k D^2 / T^3.
    k = 12.0 if terminal[1] == "fixed" else 3.0
    assert abs(traj.cost(problem, c) - (C0 * T_ref + k * D ** 2 / T_ref ** 3)) < 1e-8


def test_walking_free_time_reaches_goal_with_zero_hamiltonian():
    problem = walking()
    c = MOMBAUR_WEIGHTS
    x0 = np.array([-3.0, -1.0, 0.3, 0.0, 0.0, 0.0])
    traj = solve_forward(problem, c, x0, xf=np.zeros(6), method="indirect", bvp_tol=1e-8)
    assert traj.stats.success
    np.testing.assert_allclose(traj.xf[:3], 0.0, atol=1e-9)         # goal pose reached
    np.testing.assert_allclose(traj.costate[-1, 3:], 0.0, atol=1e-9)  # velocities free
    assert traj.xf[3] > 0.5                                          # still walking at the gate
    assert np.max(np.abs(_hamiltonian(problem, traj, c))) < 1e-8
    assert abs(traj.stats.extra["tf"] - traj.t[-1]) == 0.0
    # Longer walks take longer: the optimal final time responds to the goal.
    far = solve_forward(problem, c, [-6.0, -2.0, 0.3, 0, 0, 0], xf=np.zeros(6))
    assert far.t[-1] > traj.t[-1] + 1.0


def test_free_time_bounds_are_honoured():
    problem = OptimalControlProblem(lambda t, x, u: [x[1], u[0]],
                                    lambda t, x, u: [1, u[0] ** 2], 2, 1, tf="free",
                                    tf_bounds=(0.2, 2.0), terminal="fixed")
    # The unconstrained optimum is 3.57 s; the bound binds.
    traj = solve_forward(problem, [C0, 1.0], [0, 0], [D, 0.0])
    assert abs(traj.t[-1] - 2.0) < 1e-6          # IPOPT relaxes bounds by 1e-8 relative
    with pytest.raises(invoc.ForwardSolveError, match="left tf_bounds"):
        solve_forward(problem, [C0, 1.0], [0, 0], [D, 0.0], method="indirect")


def test_free_time_rejects_riccati_and_bad_xf():
    problem = _double_integrator(["fixed", "free"])
    with pytest.raises(ValueError, match="method='riccati' needs a fixed final time"):
        solve_forward(problem, [1.0, 1.0], [0, 0], [1.0, np.nan], method="riccati")
    with pytest.raises(ValueError, match="xf is required"):
        solve_forward(problem, [1.0, 1.0], [0, 0])


def test_warm_start_of_another_horizon():
    problem = _double_integrator(["fixed", "fixed"])
    first = solve_forward(problem, [C0, 1.0], [0, 0], [D, 0.0])
    again = solve_forward(problem, [0.5 * C0, 1.0], [0, 0], [D, 0.0], warm_start=first)
    assert abs(again.t[-1] - (36 * D ** 2 / (0.5 * C0)) ** 0.25) < 1e-8
