"""Tests of the exact linear-quadratic solvers (appendix B), each against an
independent reference: closed forms, scipy's algebraic Riccati solver, a dense
least-squares solve of the discrete problem, the discrete solver as dt -> 0,
the augmented-state form of the affine terms, a matrix-exponential solution of
the Hamiltonian boundary value problem, and collocation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_are

from invoc import OptimalControlProblem, solve_forward
from invoc.errors import ForwardSolveError
from invoc.forward.lqr import (
    lq_from_problem,
    solve_discrete_riccati,
    solve_lq_problem,
    solve_riccati,
    solve_riccati_fgh,
)
from invoc.systems import elastica, linear_quadratic, random_stable_lqr, unicycle


def _random_system(rng, n, m):
    return random_stable_lqr(rng, n, m)


# ---------------------------------------------------------------- closed forms

def test_scalar_closed_form_tanh():
    # xdot = u, cost x^2 + u^2: -Pdot = 1 - P^2, P(tf) = 0  =>  P = tanh(tf - t),
    # K = -P, d = 0, c = 0 (hand derivation).
    tf = 3.0
    sol = solve_riccati((0.0, tf), [[0.0]], [[1.0]], [[1.0]], [[1.0]])
    t = np.linspace(0.0, tf, 301)
    P = sol.P(t)
    assert P.shape == (301, 1, 1)
    np.testing.assert_allclose(P[:, 0, 0], np.tanh(tf - t), rtol=0, atol=1e-10)
    np.testing.assert_allclose(sol.K(t)[:, 0, 0], -np.tanh(tf - t), rtol=0, atol=1e-10)
    np.testing.assert_allclose(sol.d(t), 0.0, atol=1e-14)
    np.testing.assert_allclose(sol.c(t), 0.0, atol=1e-14)
    assert sol.value(0.5, [2.0]) == pytest.approx(4.0 * np.tanh(tf - 0.5), abs=1e-10)
    # scalar time -> no leading axis
    assert sol.P(1.0).shape == (1, 1) and sol.K(1.0).shape == (1, 1)
    assert sol.kff(1.0).shape == (1,)


def test_scalar_closed_form_terminal_weight_and_stiff():
    # With P(tf) = pf < 1: P = tanh(tf - t + atanh(pf)).  With cost x^2 + eps u^2:
    # P = sqrt(eps) tanh((tf - t)/sqrt(eps)), a stiff problem for small eps.
    tf = 2.0
    t = np.linspace(0.0, tf, 2001)
    sol = solve_riccati((0.0, tf), [[0.0]], [[1.0]], [[1.0]], [[1.0]], P_final=[[0.5]])
    np.testing.assert_allclose(sol.P(t)[:, 0, 0], np.tanh(tf - t + np.arctanh(0.5)), atol=1e-10)
    eps = 1e-6
    se = np.sqrt(eps)
    stiff = solve_riccati((0.0, 10.0), [[0.0]], [[1.0]], [[1.0]], [[eps]])
    assert stiff.method == "Radau"          # chosen by the stiffness estimate
    assert stiff.stiffness > 1e4
    tt = np.linspace(0.0, 10.0, 20001)
    np.testing.assert_allclose(stiff.P(tt)[:, 0, 0] / se, np.tanh((10.0 - tt) / se),
                               atol=1e-8)


def test_scalar_linear_terms_closed_form():
    # xdot = u + w, cost x^2 + u^2 + 2 q x on [0, T].  With s = T - t (derived by
    # hand): P = tanh s; kff = -d; d' = q + w tanh s - d tanh s in s, so
    # (d cosh s)' = q cosh s + w sinh s and d = (q sinh s + w (cosh s - 1)) / cosh s;
    # c' = 2 w d - d^2 in s, c(0) = 0, integrated here by adaptive quadrature.
    from scipy.integrate import quad
    T, q, w = 2.5, 0.7, -0.4
    sol = solve_riccati((0.0, T), [[0.0]], [[1.0]], [[1.0]], [[1.0]], q=[q], drift=[w])
    t = np.linspace(0.0, T, 101)

    def d_exact(s):
        return (q * np.sinh(s) + w * (np.cosh(s) - 1.0)) / np.cosh(s)

    np.testing.assert_allclose(sol.d(t)[:, 0], d_exact(T - t), atol=1e-10)
    np.testing.assert_allclose(sol.kff(t)[:, 0], -d_exact(T - t), atol=1e-10)
    c_exact = [quad(lambda s: 2 * w * d_exact(s) - d_exact(s) ** 2, 0.0, T - ti,
                    epsabs=1e-14, epsrel=1e-13)[0] for ti in t[::10]]
    np.testing.assert_allclose(sol.c(t[::10]), c_exact, atol=1e-10)


def test_long_horizon_matches_algebraic_riccati():
    # Over a long horizon P(t0) converges to the stabilizing solution of the ARE,
    # computed independently by scipy's Schur method.
    rng = np.random.default_rng(3)
    n, m = 4, 2
    A, B = _random_system(rng, n, m)
    Q = np.diag(rng.uniform(0.2, 1.0, n))
    R = np.diag(rng.uniform(0.2, 1.0, m))
    S = 0.1 * rng.normal(size=(n, m))
    assert np.linalg.eigvalsh(Q - S @ np.linalg.solve(R, S.T)).min() > 0
    for cross in (None, S):
        P_are = solve_continuous_are(A, B, Q, R, s=None if cross is None else S)
        K_are = -np.linalg.solve(R, (0 if cross is None else S.T) + B.T @ P_are)
        # P(t) - P_are decays like exp(2 lambda_slow (tf - t)): a horizon of
        # 16 / |lambda_slow| leaves a difference of ~ e^-32 ~ 1e-14.
        slow = np.abs(np.linalg.eigvals(A + B @ K_are).real).min()
        tf = 16.0 / slow
        sol = solve_riccati((0.0, tf), A, B, Q, R, cross)
        np.testing.assert_allclose(sol.P(0.0), P_are, rtol=0, atol=1e-9 * np.abs(P_are).max())
        np.testing.assert_allclose(sol.K(0.0), K_are, atol=1e-9 * np.abs(K_are).max())
        P = sol.P(np.linspace(0, tf, 7))
        np.testing.assert_array_equal(P, np.swapaxes(P, 1, 2))   # symmetrized


def test_stiff_matrix_problem_matches_algebraic_riccati():
    rng = np.random.default_rng(4)
    n, m = 5, 3
    A, B = _random_system(rng, n, m)
    Q = np.diag(rng.uniform(0.1, 1.0, n))
    R = 1e-6 * np.diag(rng.uniform(0.05, 1.0, m))
    sol = solve_riccati((0.0, 20.0), A, B, Q, R)
    assert sol.method == "Radau"
    P_are = solve_continuous_are(A, B, Q, R)
    np.testing.assert_allclose(sol.P(0.0), P_are, atol=1e-8 * np.abs(P_are).max())


# ------------------------------------------------- affine terms: augmented state

def test_affine_terms_match_augmented_state():
    # V(x) = x'Px + 2d'x + c is the quadratic form of the augmented state
    # [x; 1] with dynamics [[A, w], [0, 0]] and weights [[Q, q], [q', c0]],
    # [[S], [r']]: the d and c equations must reproduce blocks of the augmented P
    # (which is computed by the P equation alone, with d = 0, c = 0).
    rng = np.random.default_rng(5)
    n, m = 3, 2
    A, B = _random_system(rng, n, m)
    M = rng.normal(size=(n + m + 3, n + m + 1))
    W = M.T @ M                              # positive definite block cost
    Q, S, q = W[:n, :n], W[:n, n:n + m], W[:n, -1]
    R, r, c0 = W[n:n + m, n:n + m], W[n:n + m, -1], W[-1, -1]
    w = rng.normal(size=n)
    Pf = np.eye(n) * 0.3
    df = rng.normal(size=n)
    cf = 0.8
    tf = 2.0
    # time-varying coefficients, as callables
    At = lambda t: A * (1 + 0.3 * np.sin(t))                      # noqa: E731
    wt = lambda t: w * np.cos(2 * t)                              # noqa: E731
    qt = lambda t: q * (1 + t)                                    # noqa: E731
    sol = solve_riccati((0.0, tf), At, B, Q, R, S, qt, r, drift=wt, const=c0,
                        P_final=Pf, d_final=df, c_final=cf)

    def Aa(t):
        out = np.zeros((n + 1, n + 1))
        out[:n, :n], out[:n, n] = At(t), wt(t)
        return out

    def Qa(t):
        out = np.empty((n + 1, n + 1))
        out[:n, :n], out[:n, n], out[n, :n], out[n, n] = Q, qt(t), qt(t), c0
        return out

    Ba = np.vstack([B, np.zeros((1, m))])
    Sa = np.vstack([S, r[None, :]])
    Pfa = np.block([[Pf, df[:, None]], [df[None, :], np.array([[cf]])]])
    aug = solve_riccati((0.0, tf), Aa, Ba, Qa, R, Sa, P_final=Pfa)
    t = np.linspace(0.0, tf, 41)
    Pa = aug.P(t)
    scale = np.abs(Pa).max()
    np.testing.assert_allclose(sol.P(t), Pa[:, :n, :n], atol=1e-10 * scale)
    np.testing.assert_allclose(sol.d(t), Pa[:, :n, n], atol=1e-10 * scale)
    np.testing.assert_allclose(sol.c(t), Pa[:, n, n], atol=1e-10 * scale)
    Ka = aug.K(t)
    np.testing.assert_allclose(sol.K(t), Ka[:, :, :n], atol=1e-10 * np.abs(Ka).max())
    np.testing.assert_allclose(sol.kff(t), Ka[:, :, n], atol=1e-10 * np.abs(Ka).max())
    x = rng.normal(size=(41, n))
    xa = np.hstack([x, np.ones((41, 1))])
    np.testing.assert_allclose(sol.value(t, x), np.einsum("ni,nij,nj->n", xa, Pa, xa),
                               rtol=1e-10)


def test_fgh_form_equals_standard_form_products():
    # The conversion Q = F'F, ... is checked against solve_riccati given the
    # products computed here.
    rng = np.random.default_rng(6)
    n, m, p = 3, 2, 6
    F0, G0, h0 = rng.normal(size=(p, n)), rng.normal(size=(p, m)), rng.normal(size=p)
    def F(t):
        return F0 * (1.0 + 0.5 * np.sin(t))

    def G(t):
        return G0 + 0.1 * t

    def h(t):
        return h0 * np.cos(t)

    A, B = _random_system(rng, n, m)
    sol = solve_riccati_fgh((0.0, 3.0), A, B, F, G, h)
    std = solve_riccati((0.0, 3.0), A, B, lambda t: F(t).T @ F(t), lambda t: G(t).T @ G(t),
                        lambda t: F(t).T @ G(t), lambda t: F(t).T @ h(t),
                        lambda t: G(t).T @ h(t), const=lambda t: h(t) @ h(t))
    t = np.linspace(0, 3, 13)
    np.testing.assert_allclose(sol.P(t), std.P(t), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sol.d(t), std.d(t), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sol.c(t), std.c(t), rtol=1e-10, atol=1e-12)


def test_callables_returning_lists_and_scalars():
    # Same problem given as arrays and as callables returning lists / Python
    # floats / integer arrays: identical results (the conversion is kept).
    F0 = [[1.0, 0.0], [0.0, 2.0], [0.0, 0.0]]
    G0 = [[0.0], [0.0], [1.0]]
    arrays = solve_riccati_fgh((0.0, 2.0), np.zeros((2, 2)), np.array([[0.0], [1.0]]),
                               np.array(F0), np.array(G0))
    lists = solve_riccati_fgh((0.0, 2.0), lambda t: [[0, 0], [0, 0]], lambda t: [[0], [1]],
                              lambda t: F0, lambda t: np.array(G0, dtype=int))
    t = np.linspace(0, 2, 5)
    np.testing.assert_allclose(lists.P(t), arrays.P(t), rtol=1e-12, atol=1e-14)
    scal = solve_riccati((0.0, 1.0), lambda t: 0.0, lambda t: 1, lambda t: 1.0, lambda t: 1.0)
    np.testing.assert_allclose(scal.P(t / 2)[:, 0, 0], np.tanh(1.0 - t / 2), atol=1e-10)


def test_fgh_callables_called_once_per_rhs_evaluation():
    rng = np.random.default_rng(7)
    n, m, p = 2, 1, 3
    F0, G0 = rng.normal(size=(p, n)), rng.normal(size=(p, m))
    count = {"F": 0, "G": 0}

    def F(t):
        count["F"] += 1
        return F0 * (1 + 0.2 * t)

    def G(t):
        count["G"] += 1
        return G0

    sol = solve_riccati_fgh((0.0, 1.0), np.zeros((n, n)), np.ones((n, m)), F, G)
    # validation: 11 probe times (+1 shape probe for F); auto method: 5 stiffness
    # probes; then exactly one call per right-hand-side evaluation.
    assert count["F"] == 12 + 5 + sol.nfev
    assert count["G"] == 11 + 11 + 5 + sol.nfev     # G is also probed for G'G > 0


def test_residual_ioc_structure_A_zero_B_selector():
    # eqs. (2.34)-(2.36): A = 0, B = [0; I], F(t), G(t) callables; compare with
    # the dense least-squares discrete solution as dt -> 0 (done generally in
    # test_continuous_is_limit_of_discrete); here: value equals the cost of the
    # simulated closed loop, computed by independent quadrature.
    rng = np.random.default_rng(8)
    k, n = 3, 2
    nz = k + n
    Bsel = np.vstack([np.zeros((k, n)), np.eye(n)])
    Fa, Fb = rng.normal(size=(n + 1, nz)), rng.normal(size=(n + 1, nz))
    G = np.vstack([np.eye(n), np.zeros((1, n))])
    F = lambda t: Fa + np.sin(3 * t) * Fb                      # noqa: E731
    sol = solve_riccati_fgh((0.0, 1.0), np.zeros((nz, nz)), Bsel, F, G)
    z0 = rng.normal(size=nz)
    from scipy.integrate import solve_ivp

    def rhs(t, y):
        z = y[:nz]
        v = sol.K(t) @ z + sol.kff(t)
        res = F(t) @ z + G @ v
        return np.concatenate([Bsel @ v, [res @ res]])

    out = solve_ivp(rhs, (0.0, 1.0), np.concatenate([z0, [0.0]]), method="DOP853",
                    rtol=1e-12, atol=1e-12)
    assert out.success
    assert out.y[-1, -1] == pytest.approx(sol.value(0.0, z0), rel=1e-9)


# ---------------------------------------------------------------- discrete

def _dense_discrete_reference(A, B, F, G, h, z0):
    """Slow, obviously correct twin: write every z_k as an affine function of
    z0 and all inputs, stack every residual F z + G v + h into one vector and
    solve the resulting linear least-squares problem with numpy.linalg.lstsq."""
    N, n, m = B.shape
    p = F.shape[1]
    # z_k = Phi_k z0 + sum_j Gam_kj v_j
    Phi = [np.eye(n)]
    Gam = [np.zeros((n, N * m))]
    for k in range(N):
        Phi.append(A[k] @ Phi[k])
        g = A[k] @ Gam[k]
        g[:, k * m:(k + 1) * m] += B[k]
        Gam.append(g)
    M = np.zeros((N * p, N * m))
    b = np.zeros(N * p)
    for k in range(N):
        rows = slice(k * p, (k + 1) * p)
        M[rows] = F[k] @ Gam[k]
        M[rows, k * m:(k + 1) * m] += G[k]
        b[rows] = F[k] @ Phi[k] @ z0 + h[k]
    v, *_ = np.linalg.lstsq(M, -b, rcond=None)
    res = M @ v + b
    z = np.array([Phi[k] @ z0 + Gam[k] @ v for k in range(N + 1)])
    return float(res @ res), z, v.reshape(N, m)


def test_discrete_matches_dense_least_squares():
    rng = np.random.default_rng(9)
    N, n, m, p = 15, 3, 2, 5
    A = rng.normal(size=(N, n, n)) * 0.6
    B = rng.normal(size=(N, n, m))
    F = rng.normal(size=(N, p, n))
    G = rng.normal(size=(N, p, m))
    h = rng.normal(size=(N, p))
    sol = solve_discrete_riccati(A, B, F, G, h)
    assert sol.P.shape == (N + 1, n, n) and sol.K.shape == (N, m, n)
    assert sol.d.shape == (N + 1, n) and sol.c.shape == (N + 1,) and sol.kff.shape == (N, m)
    np.testing.assert_array_equal(sol.P[-1], 0.0)
    for trial in range(3):
        z0 = rng.normal(size=n) * 2
        J_ref, z_ref, v_ref = _dense_discrete_reference(A, B, F, G, h, z0)
        z, v = sol.simulate(z0)
        assert sol.value(z0) == pytest.approx(J_ref, rel=1e-9)
        np.testing.assert_allclose(z, z_ref, rtol=0, atol=1e-9 * np.abs(z_ref).max())
        np.testing.assert_allclose(v, v_ref, rtol=0, atol=1e-9 * np.abs(v_ref).max())
        res = np.einsum("kpi,ki->kp", F, z[:-1]) + np.einsum("kpj,kj->kp", G, v) + h
        assert np.sum(res ** 2) == pytest.approx(J_ref, rel=1e-9)


def test_discrete_constant_matrices_with_N():
    rng = np.random.default_rng(10)
    n, m, p, N = 2, 1, 3, 12
    A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
    F, G, h = rng.normal(size=(p, n)), rng.normal(size=(p, m)), rng.normal(size=p)
    sol = solve_discrete_riccati(A, B, F, G, h, N=N)
    z0 = rng.normal(size=n)
    stack = lambda a: np.broadcast_to(a, (N,) + a.shape)     # noqa: E731
    J_ref, z_ref, v_ref = _dense_discrete_reference(stack(A), stack(B), stack(F), stack(G),
                                                    stack(h), z0)
    assert sol.value(z0) == pytest.approx(J_ref, rel=1e-9)
    z, v = sol.simulate(z0)
    np.testing.assert_allclose(v, v_ref, atol=1e-9 * np.abs(v_ref).max())
    # mixed: time-varying A with constant others
    At = rng.normal(size=(N, n, n)) * 0.5
    sol2 = solve_discrete_riccati(At, B, F, G, h)
    J2, *_ = _dense_discrete_reference(At, stack(B), stack(F), stack(G), stack(h), z0)
    assert sol2.value(z0) == pytest.approx(J2, rel=1e-9)


def test_discrete_text_recursion_b9_as_printed_is_wrong():
    # Documents the misprint: eq. (B.9) as printed, with 2 F'G K and 2 A'B K,
    # does not give the optimal cost (the dense least-squares value), while
    # the derived recursion does.
    rng = np.random.default_rng(11)
    N, n, m, p = 6, 2, 1, 3
    A = rng.normal(size=(N, n, n))
    B = rng.normal(size=(N, n, m))
    F = rng.normal(size=(N, p, n))
    G = rng.normal(size=(N, p, m))
    h = np.zeros((N, p))
    z0 = rng.normal(size=n)
    J_ref, *_ = _dense_discrete_reference(A, B, F, G, h, z0)
    P = np.zeros((n, n))
    for k in range(N - 1, -1, -1):
        K = -np.linalg.solve(G[k].T @ G[k] + B[k].T @ P @ B[k],
                             G[k].T @ F[k] + B[k].T @ P @ A[k])
        P = (F[k].T @ F[k] + K.T @ G[k].T @ G[k] @ K + 2 * F[k].T @ G[k] @ K
             + A[k].T @ P @ A[k] + K.T @ B[k].T @ P @ B[k] @ K + 2 * A[k].T @ B[k] @ K)
    assert abs(z0 @ P @ z0 - J_ref) > 1e-3 * J_ref
    assert solve_discrete_riccati(A, B, F, G, h).value(z0) == pytest.approx(J_ref, rel=1e-9)


# ---------------------------------------------- continuous = limit of discrete

def test_continuous_is_limit_of_discrete():
    # Euler discretization z+ = (I + dt A) z + dt B v, cost sum dt ||F z + G v + h||^2
    # (i.e. F, G, h scaled by sqrt(dt)) converges to the continuous problem with
    # error O(dt): the observed order must be 1 and the Richardson extrapolate
    # must agree to O(dt^2).
    rng = np.random.default_rng(12)
    n, m, p = 2, 1, 3
    A0, B0 = _random_system(rng, n, m)
    Fa, Fb = rng.normal(size=(p, n)), rng.normal(size=(p, n))
    G0, h0 = rng.normal(size=(p, m)), rng.normal(size=p)
    F = lambda t: Fa + np.sin(2 * t) * Fb                     # noqa: E731
    G = lambda t: G0 * (1 + 0.3 * t)                          # noqa: E731
    h = lambda t: h0 * np.cos(t)                              # noqa: E731
    A = lambda t: A0 + 0.2 * np.cos(t) * np.eye(n)            # noqa: E731
    T = 2.0
    z0 = np.array([1.0, -0.5])
    cont = solve_riccati_fgh((0.0, T), A, B0, F, G, h)
    V = cont.value(0.0, z0)
    values = []
    Ns = [100, 200, 400, 800]
    for N in Ns:
        dt = T / N
        tk = dt * np.arange(N)
        s = np.sqrt(dt)
        disc = solve_discrete_riccati(
            np.array([np.eye(n) + dt * A(t) for t in tk]), np.broadcast_to(dt * B0, (N, n, m)),
            np.array([s * F(t) for t in tk]), np.array([s * G(t) for t in tk]),
            np.array([s * h(t) for t in tk]))
        values.append(disc.value(z0))
    err = np.abs(np.array(values) - V)
    orders = np.log2(err[:-1] / err[1:])
    np.testing.assert_allclose(orders, 1.0, atol=0.1)
    richardson = 2 * values[-1] - values[-2]
    assert abs(richardson - V) < 0.05 * err[-1]


# ---------------------------------------------------------------- lq_from_problem

def test_lq_from_problem_linear_quadratic_system():
    rng = np.random.default_rng(13)
    n, m = 3, 2
    A, B = _random_system(rng, n, m)
    c = np.array([0.5, 1.0, 2.0, 0.3, 0.7])
    lq = lq_from_problem(linear_quadratic(A, B, 5.0), c)
    np.testing.assert_array_equal(lq.A, A)
    np.testing.assert_array_equal(lq.B, B)
    np.testing.assert_array_equal(lq.Q, np.diag(c[:n]))
    np.testing.assert_array_equal(lq.R, np.diag(c[n:]))
    for zero in (lq.S, lq.q, lq.r, lq.drift):
        np.testing.assert_array_equal(zero, 0.0)
    assert lq.const == 0.0 and lq.time_varying == ()


def _cross_problem(tf=2.0):
    # xdot = [x2 + sin t, -x1 + (1 + t) u + 0.5]
    # cost  3 x1^2 + x1 x2 + 2 (1 + t/2) x2^2 + x1 u + u^2 + 4 x2 - u + cos t
    def dynamics(t, x, u):
        return [x[1] + ca.sin(t), -x[0] + (1 + t) * u[0] + 0.5]

    def basis(t, x, u):
        return [x[0] ** 2, x[0] * x[1], (1 + t / 2) * x[1] ** 2, x[0] * u[0], u[0] ** 2,
                x[1], u[0], ca.cos(t), x[0] ** 4]
    c = np.array([3.0, 1.0, 2.0, 1.0, 1.0, 4.0, -1.0, 1.0, 0.0])   # x1^4 has weight 0
    return OptimalControlProblem(dynamics, basis, 2, 1, tf), c


def _cross_reference(t):
    # the coefficients of _cross_problem, derived by hand
    return dict(
        A=np.array([[0.0, 1.0], [-1.0, 0.0]]), B=np.array([[0.0], [1 + t]]),
        drift=np.array([np.sin(t), 0.5]),
        Q=np.array([[3.0, 0.5], [0.5, 2 * (1 + t / 2)]]), R=np.array([[1.0]]),
        S=np.array([[0.5], [0.0]]), q=np.array([0.0, 2.0]), r=np.array([-0.5]),
        const=np.cos(t))


def test_lq_from_problem_cross_terms_time_varying():
    problem, c = _cross_problem()
    lq = lq_from_problem(problem, c)
    assert set(lq.time_varying) == {"B", "drift", "Q", "const"}
    for t in (0.0, 0.7, 2.0):
        ref = _cross_reference(t)
        for name, value in ref.items():
            got = getattr(lq, name)
            got = got(t) if callable(got) else got
            np.testing.assert_allclose(got, value, atol=1e-14, err_msg=name)


def test_lq_from_problem_errors():
    with pytest.raises(ValueError, match=r"not affine.*f\[0\] \(x1\), f\[1\] \(x2\)"):
        lq_from_problem(unicycle(), [1.0, 1.0, 1.0, 1.0])
    problem, c = _cross_problem()
    c_bad = c.copy()
    c_bad[-1] = 1.0                         # now x1^4 counts
    with pytest.raises(ValueError, match=r"not quadratic.*phi\[8\]"):
        lq_from_problem(problem, c_bad)
    lqp = linear_quadratic(np.eye(2), np.ones((2, 1)))
    with pytest.raises(ValueError, match="positive definite"):
        lq_from_problem(lqp, [1.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="positive definite"):
        lq_from_problem(lqp, [1.0, 1.0, -1.0])
    with pytest.raises(ValueError, match="weights"):
        lq_from_problem(lqp, [1.0, 1.0])


# ---------------------------------------------------------------- solve_lq_problem

def test_solve_lq_problem_scalar_closed_form_between_samples():
    # xdot = u, cost x^2 + u^2 on [0, T]: x = x0 cosh(T - t)/cosh T,
    # u = -x0 sinh(T - t)/cosh T, p = 2 P x, J = x0^2 tanh T.
    T, x0 = 4.0, 1.7
    problem = linear_quadratic([[0.0]], [[1.0]], T)
    traj = solve_forward(problem, [1.0, 1.0], [x0], method="riccati")
    assert traj.stats.method == "riccati" and traj.stats.success
    assert traj.stats.objective == pytest.approx(x0 ** 2 * np.tanh(T), rel=1e-11)
    t = np.sort(np.random.default_rng(0).uniform(0, T, 3000))   # off the sample grid
    x = x0 * np.cosh(T - t) / np.cosh(T)
    u = -x0 * np.sinh(T - t) / np.cosh(T)
    np.testing.assert_allclose(traj.state_at(t)[:, 0], x, atol=1e-11 * x0)
    np.testing.assert_allclose(traj.input_at(t)[:, 0], u, atol=1e-11 * x0)
    np.testing.assert_allclose(traj.costate_at(t)[:, 0], 2 * np.tanh(T - t) * x,
                               atol=1e-11 * x0)
    np.testing.assert_allclose(traj.state_at(t, 1)[:, 0], u, atol=1e-8 * x0)
    assert traj.cost(problem, [1.0, 1.0]) == pytest.approx(x0 ** 2 * np.tanh(T), rel=1e-11)


def test_solve_lq_problem_stiff_scalar_closed_form():
    # cost x^2 + eps u^2, se = sqrt(eps): P = se tanh((T - t)/se) and
    # x = x0 (exp(-t/se) + exp(-(2T - t)/se)) / (1 + exp(-2T/se)), u = -P x / eps.
    eps, T, x0 = 1e-6, 5.0, 1.3
    se = np.sqrt(eps)
    problem = linear_quadratic([[0.0]], [[1.0]], T)
    traj = solve_lq_problem(problem, [1.0, eps], [x0], algorithm="ode")
    assert traj.stats.extra["riccati_method"] == "Radau"
    # the integrators' steps crowd into the boundary layer and join the samples
    assert len(traj.t) > 2001 and np.sum(traj.t < 0.01) > 100
    assert traj.stats.objective == pytest.approx(x0 ** 2 * se * np.tanh(T / se), rel=1e-11)
    t = np.concatenate([np.linspace(0.0, 0.01, 2001), np.linspace(0.01, T, 2001)])
    x = x0 * (np.exp(-t / se) + np.exp(-(2 * T - t) / se)) / (1 + np.exp(-2 * T / se))
    np.testing.assert_allclose(traj.state_at(t)[:, 0], x, atol=1e-10 * x0)
    u = -se * np.tanh((T - t) / se) * x / eps
    np.testing.assert_allclose(traj.input_at(t)[:, 0], u, atol=1e-10 * np.abs(u).max())


def test_solve_lq_problem_matches_hamiltonian_expm():
    # Reference: the linear Hamiltonian system [x; p]' = H [x; p] with
    # u = -R^-1 B' p / 2, solved by the matrix exponential with p(tf) = 0.
    rng = np.random.default_rng(14)
    n, m = 3, 2
    A, B = _random_system(rng, n, m)
    c = np.concatenate([rng.uniform(0.1, 1, n), rng.uniform(0.2, 1, m)])
    Q, R = np.diag(c[:n]), np.diag(c[n:])
    tf = 3.0
    x0 = rng.normal(size=n) * 2
    H = np.block([[A, -0.5 * B @ np.linalg.solve(R, B.T)], [-2 * Q, -A.T]])
    Phi = expm(H * tf)
    p0 = np.linalg.solve(Phi[n:, n:], -Phi[n:, :n] @ x0)
    t = np.linspace(0, tf, 37)
    Y = np.array([expm(H * s) @ np.concatenate([x0, p0]) for s in t])
    traj = solve_lq_problem(linear_quadratic(A, B, tf), c, x0)
    np.testing.assert_allclose(traj.state_at(t), Y[:, :n], atol=1e-10)
    np.testing.assert_allclose(traj.costate_at(t), Y[:, n:], atol=1e-10)
    u = -0.5 * Y[:, n:] @ np.linalg.solve(R, B.T).T
    np.testing.assert_allclose(traj.input_at(t), u, atol=1e-10)


def test_solve_lq_problem_time_varying_cross_terms_vs_collocation():
    # Independent reference: LGR collocation on a fine mesh (different method).
    problem, c = _cross_problem()
    x0 = np.array([1.0, -0.5])
    traj = solve_lq_problem(problem, c, x0)
    ref = solve_forward(problem, c, x0, intervals=30, degree=8)
    assert traj.stats.objective == pytest.approx(ref.stats.objective, rel=1e-9)
    assert traj.cost(problem, c) == pytest.approx(traj.stats.objective, rel=1e-11)
    t = np.linspace(0, problem.tf, 801)
    np.testing.assert_allclose(traj.state_at(t), ref.state_at(t), atol=1e-8)
    np.testing.assert_allclose(traj.costate_at(t), ref.costate_at(t), atol=1e-6)
    # and the Riccati form built by hand gives the same value function
    sol = solve_riccati((0.0, problem.tf), lambda s: _cross_reference(s)["A"],
                        lambda s: _cross_reference(s)["B"], lambda s: _cross_reference(s)["Q"],
                        [[1.0]], [[0.5], [0.0]], [0.0, 2.0], [-0.5],
                        drift=lambda s: _cross_reference(s)["drift"], const=np.cos)
    assert sol.value(0.0, x0) == pytest.approx(traj.stats.objective, rel=1e-10)


def test_solve_lq_problem_bad_inputs_and_failures():
    with pytest.raises(ValueError, match="affine"):
        solve_forward(elastica(), np.ones(5), np.zeros(3), np.ones(3), method="riccati")
    fixed_end = linear_quadratic([[0.0]], [[1.0]], 3.0, terminal="fixed")
    with pytest.raises(ValueError, match="free-final-state problems only"):
        solve_forward(fixed_end, [1.0, 1.0], [1.0], [0.0], method="riccati", algorithm="ode")
    with pytest.raises(ValueError, match="algorithm must be one of"):
        solve_forward(fixed_end, [1.0, 1.0], [1.0], [0.0], method="riccati", algorithm="expm")
    with pytest.raises(ValueError, match="affine"):
        solve_forward(unicycle(), np.ones(4), np.zeros(3), method="riccati")
    bounded = OptimalControlProblem(lambda t, x, u: [u[0]], lambda t, x, u: [x[0] ** 2, u[0] ** 2],
                                    1, 1, 1.0, input_bounds=([-1.0], [1.0]))
    with pytest.raises(ValueError, match="input_bounds"):
        solve_lq_problem(bounded, [1.0, 1.0], [0.0])
    problem = linear_quadratic([[0.0]], [[1.0]], 3.0)
    with pytest.raises(ValueError, match="n_samples"):
        solve_lq_problem(problem, [1.0, 1.0], [1.0], n_samples=3)
    with pytest.raises(ValueError, match="x0"):
        solve_lq_problem(problem, [1.0, 1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="solve_ivp_kwargs"):
        solve_lq_problem(problem, [1.0, 1.0], [1.0], solve_ivp_kwargs={"t_eval": [0.0]})
    # cost -x^2 + u^2: P = -tan(tf - t) escapes at tf - t = pi/2 < 3 (not convex:
    # the closed form is skipped and the Riccati ODE finds the conjugate point)
    with pytest.raises(ForwardSolveError) as info:
        solve_lq_problem(problem, [-1.0, 1.0], [1.0])
    assert info.value.method == "riccati" and info.value.status


def test_solve_lq_problem_forward_failure_paths(monkeypatch):
    # Emulate a closed-loop integration that stops half way with a failure
    # status (the Riccati integration, backward, is left alone).
    import invoc.forward.lqr as lqr

    real = lqr.solve_ivp

    def failing(fun, t_span, y0, **kw):
        if t_span[1] > t_span[0]:
            res = real(fun, (t_span[0], 0.5 * (t_span[0] + t_span[1])), y0, **kw)
            res.success, res.message = False, "forced failure"
            return res
        return real(fun, t_span, y0, **kw)

    monkeypatch.setattr(lqr, "solve_ivp", failing)
    problem = linear_quadratic([[0.0]], [[1.0]], 4.0)
    with pytest.raises(ForwardSolveError, match="forced failure") as info:
        solve_lq_problem(problem, [1.0, 1.0], [1.0], algorithm="ode")
    assert info.value.status == "forced failure" and info.value.method == "riccati"
    traj = solve_lq_problem(problem, [1.0, 1.0], [1.0], raise_on_failure=False,
                            algorithm="ode")
    assert traj.stats.success is False and traj.stats.status == "forced failure"
    assert traj.tf == pytest.approx(2.0)
    t = np.linspace(0, 2, 50)
    np.testing.assert_allclose(traj.state_at(t)[:, 0], np.cosh(4 - t) / np.cosh(4), atol=1e-11)


# ---------------------------------------------------------------- bad inputs

@pytest.mark.parametrize("kwargs, match", [
    (dict(tspan=(1.0, 0.0)), "tspan"),
    (dict(tspan=(0.0, np.inf)), "tspan"),
    (dict(A=np.ones((2, 3))), "A must be a square"),
    (dict(B=np.ones((3, 1))), "B must have shape"),
    (dict(Q=np.array([[1.0, 1.0], [0.0, 1.0]])), "Q must be symmetric"),
    (dict(Q=np.ones((3, 3))), "Q must have shape"),
    (dict(R=[[0.0]]), "R must be positive definite"),
    (dict(R=[[np.nan]]), "R must be finite"),
    (dict(S=np.ones((2, 2))), "S must have shape"),
    (dict(q=np.ones(3)), "q must have shape"),
    (dict(r=np.ones(2)), "r must have shape"),
    (dict(Q=lambda t: np.eye(3)), r"Q\(0\) must have shape"),
    (dict(R=lambda t: np.array([[1.0 - t]])), r"positive definite.*t=1"),
    (dict(P_final=np.ones((2, 1))), "P_final"),
    (dict(solve_ivp_kwargs={"dense_output": False}), "solve_ivp_kwargs"),
    (dict(solve_ivp_kwargs=[1]), "solve_ivp_kwargs"),
])
def test_solve_riccati_bad_inputs(kwargs, match):
    args = dict(tspan=(0.0, 1.0), A=np.eye(2), B=np.ones((2, 1)), Q=np.eye(2), R=[[1.0]])
    args.update(kwargs)
    tspan = args.pop("tspan")
    with pytest.raises(ValueError, match=match):
        solve_riccati(tspan, **args)


def test_fgh_and_discrete_bad_inputs():
    with pytest.raises(ValueError, match="G\\^T G must be positive definite"):
        solve_riccati_fgh((0, 1), np.eye(2), np.ones((2, 2)), np.eye(2), np.ones((2, 2)))
    with pytest.raises(ValueError, match="F must have shape"):
        solve_riccati_fgh((0, 1), np.eye(2), np.ones((2, 1)), np.eye(3), np.ones((3, 1)))
    with pytest.raises(ValueError, match="G must have shape"):
        solve_riccati_fgh((0, 1), np.eye(2), np.ones((2, 1)), np.eye(2), np.ones((3, 1)))
    with pytest.raises(ValueError, match="N is required"):
        solve_discrete_riccati(np.eye(2), np.ones((2, 1)), np.eye(2), np.ones((2, 1)))
    with pytest.raises(ValueError, match="inconsistent"):
        solve_discrete_riccati(np.ones((4, 2, 2)), np.ones((3, 2, 1)), np.eye(2),
                               np.ones((2, 1)))
    with pytest.raises(ValueError, match="inconsistent"):
        solve_discrete_riccati(np.ones((4, 2, 2)), np.ones((2, 1)), np.eye(2),
                               np.ones((2, 1)), N=5)
    with pytest.raises(ValueError, match="G must have stage shape"):
        solve_discrete_riccati(np.eye(2), np.ones((2, 1)), np.eye(2), np.ones((3, 1)), N=2)
    with pytest.raises(ValueError, match="stage k=1"):
        solve_discrete_riccati(np.eye(2), np.ones((2, 1)), np.eye(2), np.zeros((2, 1)), N=2)
    with pytest.raises(ValueError, match="finite"):
        solve_discrete_riccati(np.full((2, 2), np.nan), np.ones((2, 1)), np.eye(2),
                               np.ones((2, 1)), N=2)


def test_vectorized_gains_match_pointwise_formula():
    # Slow twin: K(t) = -R(t)^-1 (S(t)' + B(t)' P(t)) one time at a time.
    rng = np.random.default_rng(15)
    n, m = 3, 2
    A, B0 = _random_system(rng, n, m)
    R0 = np.diag([1.0, 2.0])
    Rt = lambda t: R0 * (1 + 0.5 * t)                         # noqa: E731
    Bt = lambda t: B0 * np.cos(t)                             # noqa: E731
    S = 0.1 * rng.normal(size=(n, m))
    r = rng.normal(size=m)
    sol = solve_riccati((0.0, 2.0), A, Bt, np.eye(n), Rt, S, r=r)
    t = np.linspace(0, 2, 9)
    K, kff = sol.gains(t)
    for i, s in enumerate(t):
        P, d = sol.P(s), sol.d(s)
        np.testing.assert_allclose(K[i], -np.linalg.solve(Rt(s), S.T + Bt(s).T @ P),
                                   rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(kff[i], -np.linalg.solve(Rt(s), r + Bt(s).T @ d),
                                   rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match=r"\[t0, tf\]"):
        sol.P(2.5)
