"""Collocation options: input bounds and mesh refinement.

References: Pontryagin's minimum principle with a box constraint (u minimizes
H over the box, so H_u = 0 where the bound is inactive and H_u has the sign
that pushes against an active bound), and the indirect (BVP) solution of the
same unicycle problem.
"""

import casadi as ca
import numpy as np

from invoc import OptimalControlProblem, solve_forward
from invoc.forward import Mesh
from invoc.forward.mesh_refinement import collocation_defect
from invoc.systems import unicycle

C = np.array([0.5, 0.8, 0.3, 0.6])
X0 = np.array([1.5, -2.0, 0.7])


def _bounded_unicycle(bound):
    return OptimalControlProblem(
        dynamics=lambda t, x, u: [ca.cos(x[2]), ca.sin(x[2]), u[0]],
        basis=lambda t, x, u: [x[0] ** 2, x[1] ** 2, x[2] ** 2, u[0] ** 2],
        n_states=3, n_inputs=1, tf=10.0, input_bounds=([-bound], [bound]))


def test_input_bounds_satisfy_minimum_principle():
    free = solve_forward(unicycle(), C, X0)
    bound = 0.5 * np.max(np.abs(free.u))
    problem = _bounded_unicycle(bound)
    traj = solve_forward(problem, C, X0, intervals=40)
    u = traj.u[1:, 0]                                  # values at the Radau points
    assert np.all(np.abs(u) <= bound * (1 + 1e-8))
    active = np.abs(np.abs(u) - bound) < 1e-6
    assert active.any() and (~active).any()
    P = problem.eval_pontryagin(traj.t[1:], traj.x[1:], traj.u[1:], traj.costate[1:], C)
    Hu = P["Hu"][:, 0]
    scale = np.max(np.abs(Hu))
    # Inactive bound: stationarity.  Active bound: moving inward raises H.
    assert np.max(np.abs(Hu[~active])) < 1e-4 * scale
    assert np.all(Hu[active] * np.sign(u[active]) <= 1e-6 * scale)
    assert traj.stats.objective > free.stats.objective


def test_mesh_refinement_reaches_tolerance_and_indirect_cost():
    problem = unicycle()
    coarse = solve_forward(problem, C, X0, intervals=5, degree=5)
    refined = solve_forward(problem, C, X0, intervals=5, degree=5, refine=True,
                            refine_tol=1e-7, max_refinements=8)
    exact = solve_forward(problem, C, X0, method="indirect")
    assert refined.stats.success
    assert refined.stats.extra["refinements"] >= 1
    assert refined.stats.extra["max_defect"] <= 1e-7
    err_coarse = abs(coarse.stats.objective - exact.stats.objective)
    err_refined = abs(refined.stats.objective - exact.stats.objective)
    assert err_refined < 1e-3 * err_coarse
    assert err_refined < 1e-8 * exact.stats.objective
    mesh = Mesh.make(list(refined.stats.extra["mesh_fractions"]), 5)
    assert collocation_defect(problem, refined, mesh).max() <= 1e-7
