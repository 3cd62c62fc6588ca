"""The indirect method (Pontryagin BVP) and extremals from initial conditions.

References used here, none of them the code under test:

* closed forms: the elastica's input ``u = -p3 / (2 c^T sigma(t))`` and its
  derivative; the scalar LQ extremal ``x'' = x`` (cosh / sinh);
* the linear Hamiltonian system of an LQ problem solved by ``scipy.linalg.expm``
  (Bryson & Ho, sec. 5.2), with the optimal cost ``(p0.x0 - pT.xT) / 2``
  (from ``d/dt (p.x) = -2 (x'Qx + u'Ru)`` along an extremal);
* a plain NumPy Newton solve of ``H_u = 0`` on ``eval_pontryagin`` and the
  total Jacobian assembled in NumPy, and central finite differences;
* the LGR collocation solver (a direct method, an independent discretization).
"""

import numpy as np
import pytest
from scipy.linalg import expm

from invoc import ForwardSolveError, OptimalControlProblem, Trajectory, solve_forward
from invoc.forward import check_second_order, integrate_extremal, solve_indirect
from invoc.forward.indirect import eliminate_input, input_rate
from invoc.systems import double_integrator, elastica, linear_quadratic, unicycle

ELASTICA_C = np.array([1.0, 0.3, 0.5, 0.2, 0.4])


def _sigma(t):
    t = np.asarray(t, float)
    return np.column_stack([np.ones_like(t), 1 + np.sin(2 * np.pi * t), 1 + np.sin(4 * np.pi * t),
                            1 + np.cos(2 * np.pi * t), 1 + np.cos(4 * np.pi * t)])


def _numpy_twin(problem, c, t, x, p, u0):
    """Newton on H_u = 0 with eval_pontryagin, then dF/dy assembled in NumPy."""
    u = u0.copy()
    for _ in range(50):
        q = problem.eval_pontryagin(t, x, u, p, c)
        step = np.linalg.solve(q["Huu"], q["Hu"][:, :, None])[:, :, 0]
        u = u - step
        if np.max(np.abs(step)) < 1e-14:
            break
    q = problem.eval_pontryagin(t, x, u, p, c)
    fx = -np.swapaxes(q["pdot_p"], 1, 2)          # pdot_p = -f_x^T
    fu = np.swapaxes(q["Hup"], 1, 2)              # H_up = f_u^T
    du_dy = -np.linalg.solve(q["Huu"], np.concatenate([q["Hux"], q["Hup"]], axis=2))
    N, n = x.shape
    A = np.zeros((N, 2 * n, 2 * n))
    for i in range(N):  # deliberately per sample
        A[i, :n, :n] = fx[i] + fu[i] @ du_dy[i, :, :n]
        A[i, :n, n:] = fu[i] @ du_dy[i, :, n:]
        A[i, n:, :n] = q["pdot_x"][i] + q["pdot_u"][i] @ du_dy[i, :, :n]
        A[i, n:, n:] = q["pdot_p"][i] + q["pdot_u"][i] @ du_dy[i, :, n:]
    return u, np.hstack([q["xdot"], q["pdot"]]), A


def _two_input_problem():
    # Nonlinear, two inputs, input-state coupling and a non-quadratic input
    # cost: exercises the m > 1 reshapes and Newton beyond one step.
    return OptimalControlProblem(
        dynamics=lambda t, x, u: [x[1] + u[0] * (1 + 0.3 * x[0] ** 2), -x[0] + u[1] + 0.2 * u[0]],
        basis=lambda t, x, u: [x[0] ** 2, x[1] ** 2, u[0] ** 2 + 0.1 * u[0] ** 4,
                               u[1] ** 2 + (1 + t) * u[0] * u[1] * 0.2],
        n_states=2, n_inputs=2, tf=2.0)


@pytest.mark.parametrize("which", ["elastica", "two_input"])
def test_elimination_matches_numpy_twin_and_finite_differences(which):
    rng = np.random.default_rng(3)
    if which == "elastica":
        problem, c = elastica(), ELASTICA_C
    else:
        problem, c = _two_input_problem(), np.array([1.0, 0.5, 1.0, 0.8])
    n, m, N = problem.n_states, problem.n_inputs, 40
    t = np.sort(rng.uniform(problem.t0, problem.tf, N))
    x, p = rng.normal(size=(N, n)), rng.normal(size=(N, n))
    u0 = np.zeros((N, m))
    el = eliminate_input(problem, c, t, x, p, u0, jacobian=True)
    u_ref, F_ref, A_ref = _numpy_twin(problem, c, t, x, p, u0)
    np.testing.assert_allclose(el.u, u_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(el.F, F_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(el.A, A_ref, rtol=1e-10, atol=1e-11)
    if which == "elastica":
        # Closed form of H_u = 2 c.sigma u + p3 = 0.
        np.testing.assert_allclose(el.u[:, 0], -p[:, 2] / (2 * _sigma(t) @ c), rtol=1e-13)
        np.testing.assert_allclose(el.min_eig_Huu, 2 * _sigma(t) @ c, rtol=1e-13)
    # dF/dy by central differences of F(t, y) with u re-eliminated.
    h = 1e-6
    y = np.hstack([x, p])
    A_fd = np.zeros_like(A_ref)
    for j in range(2 * n):
        e = np.zeros(2 * n)
        e[j] = h
        Fp = eliminate_input(problem, c, t, (y + e)[:, :n], (y + e)[:, n:], el.u).F
        Fm = eliminate_input(problem, c, t, (y - e)[:, :n], (y - e)[:, n:], el.u).F
        A_fd[:, :, j] = (Fp - Fm) / (2 * h)
    np.testing.assert_allclose(el.A, A_fd, rtol=1e-6, atol=1e-7)
    # The single-sample path (one unmapped call per Newton step) is the same.
    one = eliminate_input(problem, c, t[5:6], x[5:6], p[5:6], u0[5:6], jacobian=True)
    np.testing.assert_allclose(one.A[0], el.A[5], rtol=1e-13, atol=1e-14)


def test_input_rate_matches_closed_form_on_elastica():
    # u = -p3 / (2 s), s = c.sigma(t); du/dt = -(p3' s - p3 s') / (2 s^2) with
    # p3' = -H_x3 = p1 sin x3 - p2 cos x3.
    rng = np.random.default_rng(0)
    problem, c = elastica(), ELASTICA_C
    N = 30
    t = rng.uniform(0, 1, N)
    x, p = rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
    u = eliminate_input(problem, c, t, x, p, np.zeros((N, 1))).u
    s = _sigma(t) @ c
    w = 2 * np.pi
    ds = np.column_stack([0 * t, w * np.cos(w * t), 2 * w * np.cos(2 * w * t),
                          -w * np.sin(w * t), -2 * w * np.sin(2 * w * t)]) @ c
    dp3 = p[:, 0] * np.sin(x[:, 2]) - p[:, 1] * np.cos(x[:, 2])
    exact = -(dp3 * s - p[:, 2] * ds) / (2 * s ** 2)
    np.testing.assert_allclose(input_rate(problem, c, t, x, u, p)[:, 0], exact, rtol=1e-12)


def test_unicycle_indirect_agrees_with_collocation_and_pontryagin():
    problem = unicycle()
    c = np.array([0.5, 0.8, 0.3, 0.6])
    x0 = np.array([1.5, -2.0, 0.7])
    col = solve_forward(problem, c, x0)
    ind = solve_indirect(problem, c, x0, None, warm_start=col)
    st = ind.stats
    assert st.success and st.method == "indirect" and st.iterations >= 1
    assert st.extra["max_rms_residual"] <= 1e-10
    # Two independent discretizations of the same optimum (collocation is
    # accurate to ~1e-11 relative on this problem).
    assert st.objective == pytest.approx(col.stats.objective, rel=1e-8)
    assert st.objective == pytest.approx(ind.cost(problem, c), rel=1e-13)
    assert np.max(np.abs(ind.costate[-1])) < 1e-12
    np.testing.assert_allclose(ind.x0, x0, atol=1e-14)
    # Pontryagin's equations between the mesh nodes, with the interpolants'
    # own derivatives: xdot = f, pdot = -H_x, H_u = 0.  The BVP tolerance
    # 1e-10 is on the rms residual relative to d + |F|; pointwise 1e-8 holds.
    ts = np.random.default_rng(1).uniform(0, 10, 3000)
    x, u, p = ind.state_at(ts), ind.input_at(ts), ind.costate_at(ts)
    q = problem.eval_pontryagin(ts, x, u, p, c)
    assert np.max(np.abs(ind.state_at(ts, 1) - q["xdot"])) < 1e-8
    assert np.max(np.abs(ind.costate_at(ts, 1) - q["pdot"])) < 1e-8
    assert np.max(np.abs(q["Hu"])) < 1e-8
    # u's Hermite interpolant has the chain-rule slopes: its derivative
    # matches -H_x3 / (2 c4) = pdot3-based closed form u' = -p3' / (2 c4).
    np.testing.assert_allclose(ind.input_at(ts, 1)[:, 0], -q["pdot"][:, 2] / (2 * c[3]),
                               atol=1e-7)


def _lq_reference(A, B, q, r, x0, tf, xf=None):
    """Closed-form LQ extremal from the Hamiltonian matrix exponential."""
    n = A.shape[0]
    Q, Rinv = np.diag(q), np.diag(1 / np.asarray(r))
    M = np.block([[A, -0.5 * B @ Rinv @ B.T], [-2 * Q, -A.T]])
    Phi = expm(M * tf)
    if xf is None:   # p(tf) = 0
        p0 = -np.linalg.solve(Phi[n:, n:], Phi[n:, :n] @ x0)
    else:            # x(tf) = xf
        p0 = np.linalg.solve(Phi[:n, n:], xf - Phi[:n, :n] @ x0)

    def at(t):
        return np.array([expm(M * s) @ np.concatenate([x0, p0]) for s in np.atleast_1d(t)])
    yT = Phi @ np.concatenate([x0, p0])
    cost = 0.5 * (p0 @ x0 - yT[n:] @ yT[:n])
    return p0, at, cost


def test_double_integrator_free_endpoint_matches_expm():
    problem = double_integrator()
    c = np.array([1.0, 0.5, 0.2])
    x0 = np.array([1.0, -0.5])
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    p0, at, cost = _lq_reference(A, B, c[:2], c[2:], x0, problem.tf)
    traj = solve_forward(problem, c, x0, method="indirect")
    assert traj.stats.objective == pytest.approx(cost, rel=1e-9)
    np.testing.assert_allclose(traj.costate[0], p0, rtol=1e-8, atol=1e-10)
    ts = np.linspace(0, problem.tf, 37) + 0.0123
    ts = ts[ts < problem.tf]
    ref = at(ts)
    np.testing.assert_allclose(traj.state_at(ts), ref[:, :2], atol=1e-9)
    np.testing.assert_allclose(traj.costate_at(ts), ref[:, 2:], atol=1e-9)
    np.testing.assert_allclose(traj.input_at(ts)[:, 0], -ref[:, 3] / (2 * c[2]), atol=1e-9)


def test_lq_fixed_endpoint_matches_expm():
    A = np.array([[0.0, 1.0], [-2.0, -0.3]])
    B = np.array([[0.0], [1.0]])
    problem = linear_quadratic(A, B, tf=3.0, terminal="fixed")
    c = np.array([0.7, 0.2, 0.5])
    x0, xf = np.array([1.0, 0.0]), np.array([-0.5, 0.4])
    p0, at, cost = _lq_reference(A, B, c[:2], c[2:], x0, 3.0, xf)
    # seed=None: solve_indirect runs the default collocation solve itself.
    traj = solve_indirect(problem, c, x0, xf)
    assert traj.stats.objective == pytest.approx(cost, rel=1e-9)
    np.testing.assert_allclose(traj.xf, xf, atol=1e-12)
    np.testing.assert_allclose(traj.costate[0], p0, rtol=1e-8)
    ts = np.linspace(0.05, 2.95, 29)
    np.testing.assert_allclose(traj.state_at(ts), at(ts)[:, :2], atol=1e-9)


def test_integrate_extremal_matches_closed_form():
    # xdot = u, cost x^2 + u^2: u = -p/2, x'' = x, so x = x0 cosh t - (p0/2) sinh t.
    problem = linear_quadratic([[0.0]], [[1.0]], tf=2.0)
    x0, p0 = 0.8, -1.3
    ext = integrate_extremal(problem, [1.0, 1.0], [x0], [p0])
    assert ext.stats.method == "extremal" and ext.stats.success
    ts = np.linspace(0, 2, 1237)  # off the 2001-point output grid
    x = x0 * np.cosh(ts) - 0.5 * p0 * np.sinh(ts)
    p = -2 * (x0 * np.sinh(ts) - 0.5 * p0 * np.cosh(ts))
    np.testing.assert_allclose(ext.state_at(ts)[:, 0], x, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(ext.costate_at(ts)[:, 0], p, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(ext.input_at(ts)[:, 0], -p / 2, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(ext.input_at(ts, 1)[:, 0], x, rtol=1e-7, atol=1e-9)  # u' = -p'/2 = x
    # Cost = (p0 x0 - pT xT) / 2.
    xT, pT = x[-1], p[-1]
    assert ext.stats.objective == pytest.approx(0.5 * (p0 * x0 - pT * xT), rel=1e-10)
    part = integrate_extremal(problem, [1.0, 1.0], [x0], [p0], t_eval=np.linspace(0, 1, 11))
    assert part.tf == 1.0
    assert part.xf[0] == pytest.approx(x0 * np.cosh(1) - 0.5 * p0 * np.sinh(1), rel=1e-11)


def test_elastica_endpoint_from_an_extremal_is_recovered():
    # REFERENCE.md's recipe: p(0) -> integrate -> keep if no conjugate point -> b = x(1).
    problem, c = elastica(), ELASTICA_C
    p0 = np.array([1.0, -2.0, 1.5])
    ext = integrate_extremal(problem, c, np.zeros(3), p0)
    assert check_second_order(problem, c, ext).is_local_minimum
    b = ext.xf
    ts = np.linspace(0, 1, 1001)
    col = solve_forward(problem, c, np.zeros(3), b)
    ind = solve_forward(problem, c, np.zeros(3), b, method="indirect")
    for traj in (col, ind):
        np.testing.assert_allclose(traj.xf, b, atol=1e-8)
        np.testing.assert_allclose(traj.x0, 0.0, atol=1e-12)
    # Collocation (20 x 6 LGR) was accurate to ~2e-9 in the state here; the BVP
    # at tol 1e-10 to ~5e-12 (measured); both are held to a margin above.
    np.testing.assert_allclose(col.state_at(ts), ext.state_at(ts), atol=1e-7)
    np.testing.assert_allclose(ind.state_at(ts), ext.state_at(ts), atol=1e-9)
    np.testing.assert_allclose(ind.costate[0], p0, rtol=1e-8)
    np.testing.assert_allclose(ind.input_at(ts), ext.input_at(ts), atol=1e-8)
    assert ind.stats.objective == pytest.approx(ext.stats.objective, rel=1e-9)


def test_bvp_failure_is_reported():
    problem = unicycle()
    c, x0 = [0.5, 0.8, 0.3, 0.6], [1.5, -2.0, 0.7]
    col = solve_forward(problem, c, x0)
    with pytest.raises(ForwardSolveError) as info:
        solve_indirect(problem, c, x0, None, warm_start=col, max_nodes=len(col.t) + 5)
    err = info.value
    assert err.method == "indirect"
    assert "maximum number of mesh nodes" in err.status
    assert isinstance(err.iterations, int) and err.iterations >= 1
    assert isinstance(err.trajectory, Trajectory)
    traj = solve_indirect(problem, c, x0, None, warm_start=col, max_nodes=len(col.t) + 5,
                          raise_on_failure=False)
    assert traj.stats.success is False
    assert traj.stats.status == err.status
    assert traj.stats.extra["bvp_status"] == 1


def test_legendre_failure_stops_the_indirect_method():
    problem = unicycle()
    x0 = [1.5, -2.0, 0.7]
    seed = solve_forward(problem, [0.5, 0.8, 0.3, 0.6], x0)
    with pytest.raises(ForwardSolveError, match="Legendre") as info:
        solve_indirect(problem, [0.5, 0.8, 0.3, -0.6], x0, None, warm_start=seed)
    assert "not positive definite" in info.value.status
    traj = solve_indirect(problem, [0.5, 0.8, 0.3, -0.6], x0, None, warm_start=seed,
                          raise_on_failure=False)
    assert traj.stats.success is False and "Legendre" in traj.stats.status


def test_bad_inputs():
    problem = unicycle()
    c, x0 = [0.5, 0.8, 0.3, 0.6], [1.5, -2.0, 0.7]
    seed = solve_forward(problem, c, x0)
    with pytest.raises(ValueError, match="xf must be None"):
        solve_indirect(problem, c, x0, [0, 0, 0], warm_start=seed)
    with pytest.raises(ValueError, match="x0"):
        solve_indirect(problem, c, [1.0, 2.0], None, warm_start=seed)
    with pytest.raises(ValueError, match="weights"):
        solve_indirect(problem, [1.0, 2.0], x0, None, warm_start=seed)
    with pytest.raises(ValueError, match="costate"):
        solve_indirect(problem, c, x0, None, warm_start=Trajectory(seed.t, seed.x, seed.u))
    with pytest.raises(ValueError, match="horizon"):
        short = Trajectory(seed.t[:50], seed.x[:50], seed.u[:50], costate=seed.costate[:50])
        solve_indirect(problem, c, x0, None, warm_start=short)
    with pytest.raises(ValueError, match="warm_start must be a Trajectory"):
        solve_indirect(problem, c, x0, None, warm_start=np.zeros(3))
    with pytest.raises(ValueError, match="tol"):
        solve_indirect(problem, c, x0, None, warm_start=seed, tol=0.0)
    with pytest.raises(ValueError, match="max_nodes"):
        solve_indirect(problem, c, x0, None, warm_start=seed, max_nodes=1.5)
    with pytest.raises(ValueError, match=r"solve_bvp_kwargs may not set \['tol'\]"):
        solve_indirect(problem, c, x0, None, warm_start=seed, solve_bvp_kwargs={"tol": 1e-3})
    with pytest.raises(ValueError, match="xf is required"):
        solve_indirect(elastica(), ELASTICA_C, np.zeros(3), None, warm_start=seed)
    bounded = OptimalControlProblem(
        dynamics=lambda t, x, u: [u[0]], basis=lambda t, x, u: [x[0] ** 2, u[0] ** 2],
        n_states=1, n_inputs=1, tf=1.0, input_bounds=([-1.0], [1.0]))
    with pytest.raises(ValueError, match="unconstrained input"):
        solve_indirect(bounded, [1, 1], [1.0], None, warm_start=seed)
    with pytest.raises(ValueError, match="unconstrained input"):
        integrate_extremal(bounded, [1, 1], [1.0], [0.0])
    with pytest.raises(ValueError, match="p0"):
        integrate_extremal(problem, c, x0, [1.0, 2.0])
    with pytest.raises(ValueError, match="t_eval must start at t0"):
        integrate_extremal(problem, c, x0, [0, 0, 0], t_eval=[1.0, 2.0])
    with pytest.raises(ValueError, match="strictly increasing"):
        integrate_extremal(problem, c, x0, [0, 0, 0], t_eval=[0.0, 2.0, 1.0])
    with pytest.raises(ValueError, match="u_guess"):
        integrate_extremal(problem, c, x0, [0, 0, 0], u_guess=[0.0, 1.0])
    with pytest.raises(ValueError, match=r"solve_ivp_kwargs may not set \['t_eval'\]"):
        integrate_extremal(problem, c, x0, [0, 0, 0], solve_ivp_kwargs={"t_eval": [0, 1]})


def test_singular_Huu_is_reported():
    # No u^2 in the cost: H_uu = 0, u is not defined by H_u = 0.
    singular = OptimalControlProblem(
        dynamics=lambda t, x, u: [u[0]], basis=lambda t, x, u: [x[0] ** 2, x[0] * u[0]],
        n_states=1, n_inputs=1, tf=1.0)
    with pytest.raises(ForwardSolveError, match="singular H_uu") as info:
        integrate_extremal(singular, [1.0, 1.0], [1.0], [0.5])
    assert info.value.method == "extremal"
    t = np.linspace(0, 1, 11)
    seed = Trajectory(t, np.ones((11, 1)), np.zeros((11, 1)), costate=np.zeros((11, 1)))
    with pytest.raises(ForwardSolveError, match="singular H_uu"):
        solve_indirect(singular, [1.0, 1.0], [1.0], None, warm_start=seed)
    chk = check_second_order(singular, [1.0, 1.0], seed)
    assert not chk.legendre and not chk.is_local_minimum
    assert "cannot be eliminated" in chk.message and np.all(np.isnan(chk.test_function))
