"""DDP, iLQR and the direct transcription of discrete-time problems (appendices C, D).

References: the textbook discrete Riccati recursion (eq. C.39) and a dense
least-squares solve of the stacked LQ problem, written out here; IPOPT on the
direct transcription for the nonlinear, bounded and fixed-endpoint problems;
the NumPy twin of the compiled sweeps.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

import invoc
from invoc import DiscreteOptimalControlProblem, DiscreteTrajectory, discretize, solve_forward
from invoc.errors import ForwardSolveError
from invoc.forward.ilqr import ilqr_real_system, tracking_problem


def _lq_problem(A, B, Q, R, Qf, T):
    """Cost sum_k (x'Qx + u'Ru)/2 + x_T'Qf x_T/2 as weights [1] on one feature."""
    A, B, Q, R, Qf = (ca.DM(np.atleast_2d(M)) for M in (A, B, Q, R, Qf))
    return DiscreteOptimalControlProblem(
        dynamics=lambda k, x, u: A @ x + B @ u,
        basis=lambda k, x, u: [0.5 * ca.bilin(Q, x, x) + 0.5 * ca.bilin(R, u, u)],
        terminal_basis=lambda x: [0.5 * ca.bilin(Qf, x, x)],
        n_states=A.shape[0], n_inputs=B.shape[1], horizon=T)


def _riccati(A, B, Q, R, Qf, T, x0):
    """Eq. (C.39) backward from P_T = Qf, then the closed loop; cost x0'P_0 x0 / 2."""
    P = Qf
    K = []
    for _ in range(T):
        Kk = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ Kk)
        K.append(Kk)
    K = K[::-1]
    x = [x0]
    u = []
    for k in range(T):
        u.append(-K[k] @ x[-1])
        x.append(A @ x[-1] + B @ u[-1])
    return 0.5 * x0 @ P @ x0, np.array(x), np.array(u)


def test_ddp_is_riccati_in_one_iteration_table_c1():
    # Eqs. (C.42)-(C.45): dt = 0.01, N = 500, x0 = (1, 0), u = 0 initially.
    dt, T = 0.01, 500
    A, B = np.array([[1.0, dt], [0.0, 1.0]]), np.array([[0.0], [dt]])
    Q, R, Qf = np.eye(2), np.array([[0.5]]), 2.0 * np.eye(2)   # x'Qf x = (x'(2Qf)x)/2
    x0 = np.array([1.0, 0.0])
    cost, x_ref, u_ref = _riccati(A, B, Q, R, Qf, T, x0)
    traj = solve_forward(_lq_problem(A, B, Q, R, Qf, T), [1.0], x0, method="ddp")
    assert traj.stats.success and traj.stats.iterations == 1
    assert abs(traj.stats.objective - cost) <= 1e-12 * cost
    np.testing.assert_allclose(traj.u, u_ref, atol=1e-11)
    np.testing.assert_allclose(traj.x, x_ref, atol=1e-11)
    # Table C.1 reports twice this value (156.367): see docs/discrete.md.
    assert abs(2 * cost - 156.367) < 1e-3


def test_ddp_random_lq_against_dense_least_squares():
    rng = np.random.default_rng(3)
    n, m, T = 3, 2, 25
    A = rng.normal(size=(n, n))
    A *= 1.1 / np.abs(np.linalg.eigvals(A)).max()
    B = rng.normal(size=(n, m))
    G = rng.normal(size=(n, n))
    Q, R, Qf = G @ G.T + 0.1 * np.eye(n), np.diag(rng.uniform(0.2, 1.0, m)), np.eye(n)
    x0 = rng.normal(size=n)
    # Dense reference: x = Phi x0 + Gamma u, minimize the stacked quadratic in u.
    Phi = np.vstack([np.linalg.matrix_power(A, k) for k in range(T + 1)])
    Gam = np.zeros(((T + 1) * n, T * m))
    for k in range(1, T + 1):
        for j in range(k):
            Gam[k * n:(k + 1) * n, j * m:(j + 1) * m] = np.linalg.matrix_power(A, k - 1 - j) @ B
    W = np.kron(np.eye(T + 1), Q)
    W[-n:, -n:] = Qf
    Hd = Gam.T @ W @ Gam + np.kron(np.eye(T), R)
    u_ref = np.linalg.solve(Hd, -Gam.T @ W @ Phi @ x0).reshape(T, m)
    for method in ("ddp", "ilqr"):
        traj = solve_forward(_lq_problem(A, B, Q, R, Qf, T), [1.0], x0, method=method)
        assert traj.stats.iterations == 1
        np.testing.assert_allclose(traj.u, u_ref, atol=1e-10)


def _unicycle(T=40, dt=0.1, bounds=None, terminal="free"):
    return DiscreteOptimalControlProblem(
        dynamics=lambda k, x, u: [x[0] + dt * ca.cos(x[2]) * u[0],
                                  x[1] + dt * ca.sin(x[2]) * u[0], x[2] + dt * u[1]],
        basis=lambda k, x, u: [x[0] ** 2 + x[1] ** 2, x[2] ** 2, u[0] ** 2, u[1] ** 2],
        terminal_basis=lambda x: [x[0] ** 2 + x[1] ** 2, x[2] ** 2, 0, 0],
        n_states=3, n_inputs=2, horizon=T, dt=dt, input_bounds=bounds, terminal=terminal)


def test_ddp_ilqr_direct_agree_on_a_nonlinear_problem():
    problem = _unicycle()
    w, x0 = [1.0, 0.5, 0.2, 0.4], [1.0, -1.0, 0.6]
    ddp = solve_forward(problem, w, x0, method="ddp")
    ilqr = solve_forward(problem, w, x0, method="ilqr")
    direct = solve_forward(problem, w, x0, method="direct")
    for traj in (ilqr, direct):
        np.testing.assert_allclose(traj.u, ddp.u, atol=1e-8)
        np.testing.assert_allclose(traj.x, ddp.x, atol=1e-8)
        np.testing.assert_allclose(traj.costate, ddp.costate, atol=1e-7)
        assert abs(traj.stats.objective - ddp.stats.objective) <= 1e-10 * ddp.stats.objective
    # Discrete Pontryagin conditions at the optimum: H_u = 0.
    d = problem.eval_derivatives(ddp.x, ddp.u)
    Hu = np.einsum("j,kjm->km", w, d["phiu"]) + np.einsum("knm,kn->km", d["Fu"], ddp.costate[1:])
    assert np.max(np.abs(Hu)) < 1e-9
    # Second order converges in fewer iterations than Gauss-Newton.
    assert ddp.stats.iterations <= ilqr.stats.iterations


def test_compiled_sweeps_match_numpy_twin():
    problem = _unicycle(T=15)
    w, x0 = [1.0, 0.5, 0.2, 0.4], [1.0, -1.0, 0.6]
    for method in ("ddp", "ilqr"):
        a = solve_forward(problem, w, x0, method=method, ddp_options={"backend": "casadi"})
        b = solve_forward(problem, w, x0, method=method, ddp_options={"backend": "numpy"})
        np.testing.assert_allclose(a.u, b.u, atol=1e-9)
        # The same iterates until the decrease reaches rounding level.
        ha, hb = a.stats.extra["history"], b.stats.extra["history"]
        steps = min(len(ha), len(hb), 12)
        np.testing.assert_allclose(ha[:steps], hb[:steps], rtol=1e-11)


def test_box_ddp_matches_bounded_transcription():
    problem = _unicycle(T=30, bounds=([-0.6, -0.5], [0.6, 0.5]))
    w, x0 = [1.0, 0.5, 0.2, 0.4], [1.0, -1.0, 0.6]
    ddp = solve_forward(problem, w, x0, method="ddp")
    direct = solve_forward(problem, w, x0, method="direct")
    lb, ub = problem.input_bounds
    assert np.any(np.isclose(ddp.u, lb)) or np.any(np.isclose(ddp.u, ub))   # bounds active
    assert np.all(ddp.u >= lb) and np.all(ddp.u <= ub)
    np.testing.assert_allclose(ddp.u, direct.u, atol=1e-7)
    assert abs(ddp.stats.objective - direct.stats.objective) <= 1e-9 * direct.stats.objective


def test_fixed_final_state_by_augmented_lagrangian():
    problem = _unicycle(T=30, terminal="fixed")
    w, x0, xf = [1.0, 0.5, 0.2, 0.4], [1.0, -1.0, 0.6], [0.2, 0.1, 0.0]
    ddp = solve_forward(problem, w, x0, xf, method="ddp")
    direct = solve_forward(problem, w, x0, xf, method="direct")
    assert ddp.stats.extra["constraint_violation"] <= 1e-10
    np.testing.assert_allclose(ddp.x[-1], xf, atol=1e-10)
    np.testing.assert_allclose(ddp.u, direct.u, atol=1e-7)
    np.testing.assert_allclose(ddp.costate, direct.costate, atol=1e-6)
    with pytest.raises(ValueError, match="xf is required"):
        solve_forward(problem, w, x0, method="ddp")


def test_first_order_ddp_reaches_the_same_optimum():
    problem = _unicycle(T=20)
    w, x0 = [1.0, 0.5, 0.2, 0.4], [0.5, -0.5, 0.3]
    ref = solve_forward(problem, w, x0, method="ddp")
    fo = solve_forward(problem, w, x0, method="ddp",
                       ddp_options={"order": 1, "tol": 1e-16, "max_iterations": 5000})
    assert fo.stats.extra["order"] == 1
    assert abs(fo.stats.objective - ref.stats.objective) <= 1e-7 * ref.stats.objective
    assert np.all(np.diff(fo.stats.extra["history"]) <= 0)


def test_ilqr_with_inaccurate_model_reduces_the_real_cost():
    # The real system is pushed by a disturbance the model does not know.
    model = _unicycle(T=40)
    drift = np.array([0.03, -0.02, 0.01])
    real_problem = DiscreteOptimalControlProblem(
        dynamics=lambda k, x, u: model.F(k, x, u, ca.SX(0, 1)) + drift,
        basis=lambda k, x, u: model.phi(k, x, u, ca.SX(0, 1)),
        terminal_basis=lambda x: model.phi_T(x, ca.SX(0, 1)), n_states=3, n_inputs=2,
        horizon=40)

    def real(k, x, u):
        return np.asarray(real_problem.F(k, x, u, np.zeros(0))).ravel()

    w, x0 = [1.0, 0.5, 0.2, 0.4], [1.0, -1.0, 0.6]
    best = solve_forward(real_problem, w, x0, method="ddp").stats.objective
    res = ilqr_real_system(model, w, x0, real, iterations=8, blend=0.1)
    costs = res.real_costs
    assert np.all(np.diff(costs) <= 0) and res.executions >= 9
    assert costs[0] - best > 0.1 * best            # the model's policy is far from optimal
    assert costs[-1] - best < 1e-3 * (costs[0] - best)
    # Eq. (D.47) as printed (the model's prediction error kept) improves less.
    literal = ilqr_real_system(model, w, x0, real, iterations=8, model_correction="none")
    assert literal.real_costs[-1] < costs[0]
    assert literal.real_costs[-1] - best > 10 * (costs[-1] - best)


def test_tracking_problem_follows_a_feasible_reference():
    dt, T = 0.1, 30
    dyn = lambda k, x, u: [x[0] + dt * x[1], x[1] + dt * u[0]]   # noqa: E731
    u_ref = np.sin(0.2 * np.arange(T))[:, None]
    x_ref = np.zeros((T + 1, 2))
    for k in range(T):
        x_ref[k + 1] = [x_ref[k, 0] + dt * x_ref[k, 1], x_ref[k, 1] + dt * u_ref[k, 0]]
    problem = tracking_problem(dyn, 2, 1, x_ref, u_ref)
    traj = solve_forward(problem, [1.0, 1.0, 0.1], x_ref[0], method="ilqr")
    np.testing.assert_allclose(traj.u, u_ref, atol=1e-10)
    assert traj.stats.objective < 1e-20


def test_discretize_local_error_orders():
    # One stage of x' = A x + B u with u held: exact by the matrix exponential.
    A, B = np.array([[0.0, 1.0], [-2.0, -0.3]]), np.array([[0.0], [1.0]])
    cont = invoc.OptimalControlProblem(
        dynamics=lambda t, x, u: ca.DM(A) @ x + ca.DM(B) @ u,
        basis=lambda t, x, u: [x[0] ** 2, u[0] ** 2], n_states=2, n_inputs=1, tf=1.0)
    x0, u0 = np.array([1.0, 0.5]), np.array([0.3])
    errs = {}
    for scheme in ("euler", "rk4"):
        for T in (10, 20):
            prob = discretize(cont, T, scheme=scheme)
            h = prob.dt
            exact = expm(A * h) @ x0 + np.linalg.solve(A, (expm(A * h) - np.eye(2)) @ B @ u0)
            nxt = np.asarray(prob.F(0, x0, u0, np.zeros(0))).ravel()
            errs[scheme, T] = np.linalg.norm(nxt - exact)
    assert 3.5 < errs["euler", 10] / errs["euler", 20] < 4.5      # local error O(h^2)
    assert 25 < errs["rk4", 10] / errs["rk4", 20] < 40            # local error O(h^5)
    assert prob.horizon == 20 and prob.terminal == "free"


def test_bad_input_is_named():
    problem = _unicycle(T=5)
    with pytest.raises(ValueError, match="method must be one of"):
        solve_forward(problem, [1, 1, 1, 1], [0, 0, 0], method="collocation")
    with pytest.raises(ValueError, match="weights must have length"):
        solve_forward(problem, [1, 1], [0, 0, 0])
    with pytest.raises(ValueError, match="initial_inputs must have shape"):
        solve_forward(problem, [1, 1, 1, 1], [0, 0, 0], initial_inputs=np.zeros((4, 2)))
    with pytest.raises(TypeError, match="unknown DDP option"):
        solve_forward(problem, [1, 1, 1, 1], [0, 0, 0], ddp_options={"tolerance": 1})
    with pytest.raises(ValueError, match="same length"):
        DiscreteOptimalControlProblem(lambda k, x, u: x, lambda k, x, u: [x[0] ** 2, u[0] ** 2],
                                      terminal_basis=lambda x: [x[0] ** 2], n_states=1,
                                      n_inputs=1, horizon=3)
    with pytest.raises(ValueError, match="u must have shape"):
        DiscreteTrajectory(np.zeros((6, 3)), np.zeros((4, 2)))


def test_failure_raises_typed_error():
    problem = _unicycle(T=20)
    with pytest.raises(ForwardSolveError) as info:
        solve_forward(problem, [1.0, 0.5, 0.2, 0.4], [1.0, -1.0, 0.6], method="ilqr",
                      ddp_options={"max_iterations": 1})
    assert info.value.method == "ilqr" and info.value.trajectory is not None


def test_jit_compiled_sweeps_match():
    import shutil
    if not (shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")):
        pytest.skip("no C compiler on this machine: ddp_options['jit'] needs one")
    problem = _unicycle(T=8)
    w, x0 = [1.0, 0.5, 0.2, 0.4], [1.0, -1.0, 0.6]
    a = solve_forward(problem, w, x0, method="ilqr", ddp_options={"jit": True})
    b = solve_forward(problem, w, x0, method="ilqr")
    np.testing.assert_allclose(a.u, b.u, atol=1e-12)
