"""The closed-form solve of time-invariant LQ problems (``method="riccati"``,
``algorithm="eigen"``; invoc.riccati.hamiltonian), each against a reference
that does not share its code:

- a slow, obviously correct NumPy twin: the Pontryagin system in ``(x, p, 1)``
  (augmented by the constant, so the affine terms need no particular
  solution) propagated by ``scipy.linalg.expm`` and shot from ``t0``, on short
  horizons where ``expm`` is accurate; it also imposes terminal conditions
  per component;
- the Riccati differential equation (``algorithm="ode"``: ``solve_ivp``,
  ``rtol = atol = 1e-12``);
- the algebraic Riccati equation (``scipy.linalg.solve_continuous_are``) in
  the middle of a horizon so long that ``expm(M T)`` overflows;
- collocation (another discretization altogether), for mixed terminal
  conditions;
- the trajectory's own quadrature of the running cost, for the objective.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_are

from invoc import OptimalControlProblem, solve_forward
from invoc.errors import ForwardSolveError
from invoc.forward.lqr import lq_from_problem, solve_lq_problem
from invoc.ioc._bilevel import ForwardSolves
from invoc.riccati.hamiltonian import phi1, phi2
from invoc.systems import linear_quadratic, random_stable_lqr


def _lti(rng, n, m, *, affine=True, cross=True, scale_u=1.0, rotation=0.0):
    """A random convex LQ problem with constant coefficients.

    Basis: the full quadratic ``x^T Q x + u^T R u + 2 x^T S u + 2 q^T x +
    2 r^T u + c0`` (weight 1) and ``u^T u`` (weight 0.5); dynamics
    ``A x + B u + w``.  Returns the problem, the weights and the coefficients
    of the standard form.
    """
    A, B = random_stable_lqr(rng, n, m)
    A = A + rotation * (np.eye(n, k=1) - np.eye(n, k=-1))
    F = rng.normal(size=(n + m + 2, n + m))
    H = F.T @ F / (n + m) + 0.1 * np.eye(n + m)        # jointly convex
    Q, S, R0 = H[:n, :n], H[:n, n:] if cross else np.zeros((n, m)), scale_u * H[n:, n:]
    if not cross:
        Q = Q + 0.0
    w = rng.normal(size=n) if affine else np.zeros(n)
    q = rng.normal(size=n) if affine else np.zeros(n)
    r = rng.normal(size=m) if affine else np.zeros(m)
    c0 = 0.7 if affine else 0.0
    Ad, Bd, wd = ca.DM(A), ca.DM(B), ca.DM(w)
    Qd, Rd, Sd, qd, rd = ca.DM(Q), ca.DM(R0), ca.DM(S), ca.DM(q), ca.DM(r)

    def dynamics(t, x, u):
        return ca.mtimes(Ad, x) + ca.mtimes(Bd, u) + wd

    def basis(t, x, u):
        quad = (ca.dot(x, ca.mtimes(Qd, x)) + ca.dot(u, ca.mtimes(Rd, u))
                + 2 * ca.dot(x, ca.mtimes(Sd, u)) + 2 * ca.dot(qd, x) + 2 * ca.dot(rd, u) + c0)
        return [quad, ca.dot(u, u)]

    coefs = dict(A=A, B=B, w=w, Q=Q, R=R0 + 0.5 * np.eye(m), S=S, q=q, r=r, c0=c0)
    return dynamics, basis, np.array([1.0, 0.5]), coefs


def _problem(rng, n, m, tf, terminal="free", **kw):
    dynamics, basis, c, coefs = _lti(rng, n, m, **kw)
    return OptimalControlProblem(dynamics, basis, n, m, tf, terminal=terminal), c, coefs


def _expm_twin(coefs, t0, tf, x0, fixed, xf, times):
    """x, u, p at ``times`` from expm of the Pontryagin system in (x, p, 1)."""
    A, B, w, Q, R, S, q, r = (coefs[k] for k in ("A", "B", "w", "Q", "R", "S", "q", "r"))
    n, m = B.shape
    Ri = np.linalg.inv(R)
    # u = Ku [x; p; 1] from dH/du = 2 R u + 2 S^T x + 2 r + B^T p = 0
    Ku = -Ri @ np.hstack([S.T, 0.5 * B.T, r[:, None]])
    # xdot = A x + B u + w;  pdot = -(2 Q x + 2 S u + 2 q + A^T p)
    Mx = np.hstack([A, np.zeros((n, n)), w[:, None]]) + B @ Ku
    Mp = -(np.hstack([2 * Q, A.T, 2 * q[:, None]]) + 2 * S @ Ku)
    M = np.vstack([Mx, Mp, np.zeros((1, 2 * n + 1))])
    Phi = expm(M * (tf - t0))
    rows = np.where(fixed, np.arange(n), n + np.arange(n))
    target = np.where(fixed, np.nan_to_num(xf if xf is not None else np.zeros(n)), 0.0)
    # z(tf)[rows] = Phi[rows] @ [x0; p0; 1] = target: solve for p0
    base = Phi[rows][:, :n] @ x0 + Phi[rows][:, -1]
    p0 = np.linalg.solve(Phi[rows][:, n:2 * n], target - base)
    z0 = np.concatenate([x0, p0, [1.0]])
    Z = np.array([expm(M * (s - t0)) @ z0 for s in times])
    return Z[:, :n], Z @ Ku.T, Z[:, n:2 * n]


def _close(a, b, rtol=1e-9):
    b = np.asarray(b)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * max(1.0, np.abs(b).max(initial=0.0)))


@pytest.mark.parametrize("n, m, terminal", [
    (1, 1, "free"), (3, 2, "free"), (2, 1, "fixed"), (4, 2, ("fixed", "free", "free", "fixed")),
    (5, 3, ("free", "fixed", "free", "free", "free")),
])
def test_closed_form_matches_expm_twin(n, m, terminal):
    rng = np.random.default_rng(10 * n + m)
    problem, c, coefs = _problem(rng, n, m, 2.5, terminal)
    x0 = rng.normal(size=n)
    fixed = problem.terminal_fixed
    xf = np.where(fixed, rng.normal(size=n), np.nan) if fixed.any() else None
    traj = solve_forward(problem, c, x0, xf, method="riccati")
    assert traj.stats.extra["riccati_method"] == "eigen"
    times = np.sort(rng.uniform(0.0, 2.5, 60))
    X, U, P = _expm_twin(coefs, 0.0, 2.5, x0, fixed, xf, times)
    _close(traj.state_at(times), X)
    _close(traj.input_at(times), U)
    _close(traj.costate_at(times), P)
    if fixed.any():
        np.testing.assert_allclose(traj.x[-1, fixed], xf[fixed], rtol=1e-12)
    _close(traj.costate_at([2.5])[0, ~fixed], np.zeros((~fixed).sum()))
    # The objective from the extremal (no quadrature) against the quadrature of c^T phi.
    assert traj.stats.objective == pytest.approx(traj.cost(problem, c), rel=1e-10, abs=1e-10)
    # Derivatives of the interpolants are those of the closed form: xdot = f.
    f = problem.eval_dynamics(times, traj.state_at(times), traj.input_at(times))
    _close(traj.state_at(times, 1), f)


@pytest.mark.parametrize("n, m, affine, rotation", [(2, 1, True, 3.0), (5, 3, True, 2.0),
                                                    (4, 2, False, 0.0)])
def test_closed_form_matches_riccati_ode(n, m, affine, rotation):
    rng = np.random.default_rng(n + 7 * m)
    problem, c, coefs = _problem(rng, n, m, 6.0, affine=affine, rotation=rotation)
    x0 = 2.0 * rng.normal(size=n)
    fast = solve_lq_problem(problem, c, x0)
    ode = solve_lq_problem(problem, c, x0, algorithm="ode")
    assert fast.stats.extra["riccati_method"] == "eigen"
    assert ode.stats.extra["riccati_method"] in ("DOP853", "Radau")
    if rotation:
        # complex eigenvalues of the Hamiltonian
        assert np.abs(fast.stats.extra["eigenvalues"].imag).max() > 0.5
    t = np.linspace(0.0, 6.0, 997)
    for name in ("state_at", "input_at", "costate_at"):
        _close(getattr(fast, name)(t), getattr(ode, name)(t))
    assert fast.stats.objective == pytest.approx(ode.stats.objective, rel=1e-9)
    assert fast.t.shape == (2001,)          # no fast mode: the uniform samples alone


def test_long_horizon_with_fast_modes_stays_exact():
    """T = 200 with modes up to |lambda| ~ 30: exp(M T) is e^6000 (overflow);
    far from both ends the solution is the infinite-horizon (algebraic
    Riccati) one."""
    rng = np.random.default_rng(3)
    n, m, T = 4, 2, 200.0
    A, B = random_stable_lqr(rng, n, m)
    Qw, Rw = np.array([900.0, 400.0, 1.0, 0.3]), np.array([1.0, 0.5])
    problem = linear_quadratic(A, B, T)
    c = np.concatenate([Qw, Rw])
    x0 = rng.normal(size=n)
    Q, R = np.diag(Qw), np.diag(Rw)
    H = np.block([[A, -B @ np.linalg.solve(R, B.T)], [-Q, -A.T]])
    with np.errstate(over="ignore", invalid="ignore"):
        assert not np.all(np.isfinite(expm(H * T)))        # the naive form fails
    traj = solve_forward(problem, c, x0, method="riccati", n_samples=401)
    assert traj.stats.extra["riccati_method"] == "eigen"
    ev = traj.stats.extra["eigenvalues"]
    assert np.abs(ev).max() * (T / 400) > 10                # uniform samples too coarse...
    assert traj.t.size > 401 and np.diff(traj.t[:5]).max() < 0.2   # ...so graded ones added
    P = solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    t = np.linspace(0.0, 30.0, 301)
    X = np.array([expm((A - B @ K) * s) @ x0 for s in t])
    _close(traj.state_at(t), X, 1e-10)
    _close(traj.input_at(t), -X @ K.T, 1e-10)
    _close(traj.costate_at(t), 2 * X @ P, 1e-10)
    assert traj.stats.objective == pytest.approx(x0 @ P @ x0, rel=1e-10)
    assert np.all(np.isfinite(traj.state_at(np.linspace(0, T, 5001))))
    _close(traj.costate_at([T]), np.zeros((1, n)))
    # The trajectory's quadrature resolves the layer at t0: cost = objective.
    assert traj.cost(problem, c) == pytest.approx(traj.stats.objective, rel=1e-10)


@pytest.mark.parametrize("eps", [1e-6, 1e-12])
def test_nearly_free_input_boundary_layer(eps):
    """Cost x^2 + eps u^2 for xdot = u: a layer of width sqrt(eps) at t0 (e.g. 1e-6, where
    cond(V) ~ 1e6 and the Riccati ODE is hopelessly stiff), against the closed form
    x = x0 (exp(-t/se) + exp(-(2T - t)/se)) / (1 + exp(-2T/se)), se = sqrt(eps)."""
    T, x0, se = 5.0, 1.3, np.sqrt(eps)
    problem = linear_quadratic([[0.0]], [[1.0]], T)
    traj = solve_forward(problem, [1.0, eps], [x0], method="riccati", n_samples=41)
    assert traj.stats.extra["riccati_method"] == "eigen"
    assert traj.t.size > 41 and traj.t[1] < 10 * se        # graded samples in the layer
    t = np.concatenate([np.geomspace(se / 100, 40 * se, 400), np.linspace(0.0, T, 401)])
    x = x0 * (np.exp(-t / se) + np.exp(-(2 * T - t) / se)) / (1 + np.exp(-2 * T / se))
    _close(traj.state_at(t)[:, 0], x, 1e-10)
    u = -np.tanh((T - t) / se) * x / se
    _close(traj.input_at(t)[:, 0], u, 1e-10)
    assert traj.stats.objective == pytest.approx(x0 ** 2 * se * np.tanh(T / se), rel=1e-10)
    assert traj.cost(problem, [1.0, eps]) == pytest.approx(traj.stats.objective, rel=1e-9)


def test_mixed_terminal_conditions_against_collocation():
    rng = np.random.default_rng(21)
    problem, c, _ = _problem(rng, 3, 1, 4.0, ("fixed", "free", "fixed"))
    x0, xf = rng.normal(size=3), np.array([0.5, np.nan, -0.3])
    exact = solve_forward(problem, c, x0, xf, method="riccati")
    coll = solve_forward(problem, c, x0, xf, intervals=40, degree=8)
    t = np.linspace(0.0, 4.0, 301)
    _close(exact.state_at(t), coll.state_at(t), 1e-7)
    _close(exact.input_at(t), coll.input_at(t), 1e-7)
    _close(exact.costate_at(t), coll.costate_at(t), 1e-6)
    assert exact.stats.objective == pytest.approx(coll.stats.objective, rel=1e-8)


def test_fallbacks_are_taken_and_recorded():
    # Not convex (-x^2 in the cost), short horizon (no conjugate point): the
    # closed form after its conjugate-point test, x = cos(1 - t) / cos 1.
    problem = linear_quadratic([[0.0]], [[1.0]], 1.0)
    traj = solve_forward(problem, [-1.0, 1.0], [1.0], method="riccati")
    assert traj.stats.extra["riccati_method"] == "eigen"
    assert traj.stats.extra["conjugate_point_checked"] and \
        traj.stats.extra["convexity_margin"] < 0
    t = np.linspace(0, 1, 51)
    _close(traj.state_at(t)[:, 0], np.cos(1 - t) / np.cos(1.0))
    # ... and with a fixed final state, x = sin(1 - t) / sin 1, after the same test
    # (Jacobi's condition with x(tf) fixed); over 4 > pi the extremal is not a
    # minimizer, which algorithm="eigen" returns on request.
    fixed = linear_quadratic([[0.0]], [[1.0]], 1.0, terminal="fixed")
    traj = solve_forward(fixed, [-1.0, 1.0], [1.0], [0.0], method="riccati")
    assert traj.stats.extra["riccati_method"] == "eigen"
    assert traj.stats.extra["conjugate_point_checked"]
    _close(traj.state_at(t)[:, 0], np.sin(1 - t) / np.sin(1.0))
    long_fixed = linear_quadratic([[0.0]], [[1.0]], 4.0, terminal="fixed")
    with pytest.raises(ForwardSolveError, match="conjugate point"):
        solve_forward(long_fixed, [-1.0, 1.0], [1.0], [0.0], method="riccati")
    t4 = np.linspace(0, 4, 51)
    forced = solve_forward(long_fixed, [-1.0, 1.0], [1.0], [0.0], method="riccati",
                           algorithm="eigen")           # the extremal, on request
    assert not forced.stats.extra["conjugate_point_checked"]
    _close(forced.state_at(t4)[:, 0], np.sin(4 - t4) / np.sin(4.0))
    # Time-varying coefficients: the ODE; the closed form refuses.
    varying = OptimalControlProblem(lambda t, x, u: [(1 + t) * u[0]],
                                    lambda t, x, u: [x[0] ** 2, u[0] ** 2], 1, 1, 2.0)
    traj = solve_forward(varying, [1.0, 1.0], [1.0], method="riccati")
    assert "time-varying" in traj.stats.extra["eigen_skipped"] and \
        traj.stats.extra["time_varying"] == ("B",)
    with pytest.raises(ValueError, match="time-varying"):
        solve_forward(varying, [1.0, 1.0], [1.0], method="riccati", algorithm="eigen")
    # A defective Hamiltonian: the double integrator without a position weight
    # (a double eigenvalue 0 with one eigenvector).
    di = linear_quadratic([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 3.0)
    traj = solve_forward(di, [0.0, 1.0, 1.0], [1.0, 0.5], method="riccati")
    assert "condition number" in traj.stats.extra["eigen_skipped"]
    np.testing.assert_allclose(traj.u[-1], 0.0, atol=1e-10)
    di_fixed = linear_quadratic([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 3.0, terminal="fixed")
    with pytest.raises(ForwardSolveError, match="closed form is not available"):
        solve_forward(di_fixed, [0.0, 1.0, 1.0], [1.0, 0.5], [0.0, 0.0], method="riccati")


def test_conjugate_point_test_decides_as_the_riccati_ode():
    """Random nonconvex LQRs (state weights of either sign) on three horizons:
    the closed form's conjugate-point test fails exactly the solves whose
    Riccati ODE escapes, and the others agree with the ODE's trajectories."""
    outcomes = {"both solved": 0, "both failed": 0}
    for seed in range(12):
        rng = np.random.default_rng(seed)
        A, B = random_stable_lqr(rng, 3, 2)
        c = np.concatenate([rng.uniform(-1.0, 1.0, 3), rng.uniform(0.2, 1.0, 2)])
        if np.all(c[:3] >= 0):
            c[0] = -0.5
        for T in (0.5, 2.0, 6.0):
            problem = linear_quadratic(A, B, T)
            x0 = rng.normal(size=3)
            try:
                ode = solve_forward(problem, c, x0, method="riccati", algorithm="ode")
            except ForwardSolveError:
                with pytest.raises(ForwardSolveError, match="conjugate point"):
                    solve_forward(problem, c, x0, method="riccati")
                outcomes["both failed"] += 1
                continue
            fast = solve_forward(problem, c, x0, method="riccati")
            assert fast.stats.extra["riccati_method"] == "eigen"
            assert fast.stats.extra["conjugate_point_checked"]
            t = np.linspace(0, T, 41)
            _close(fast.state_at(t), ode.state_at(t))
            _close(fast.input_at(t), ode.input_at(t))
            assert fast.stats.objective == pytest.approx(ode.stats.objective, rel=1e-9)
            outcomes["both solved"] += 1
    assert min(outcomes.values()) >= 5, outcomes



def _scalar_pairs(T, terminal, a, x0, xf):
    """``xdot = u`` per component, cost ``sum u_i^2 - a_i^2 x_i^2``: the closed-form
    solve, or None where it reports a conjugate point."""
    n = len(a)
    problem = linear_quadratic(np.zeros((n, n)), np.eye(n), T, terminal=terminal)
    weights = np.concatenate([-np.asarray(a, float) ** 2, np.ones(n)])
    try:
        traj = solve_forward(problem, weights, x0, xf, method="riccati")
    except ForwardSolveError as exc:
        assert "conjugate point" in str(exc)
        return None
    assert traj.stats.extra["riccati_method"] == "eigen"
    assert traj.stats.extra["conjugate_point_checked"]
    return traj


@pytest.mark.parametrize("a1, a2", [(1.0, 0.6), (1.0, 0.4), (2.5, 0.3)])
def test_conjugate_points_of_fixed_and_mixed_final_states_in_closed_form(a1, a2):
    """Jacobi's equation of ``xdot = u``, cost ``u^2 - a^2 x^2`` is ``xddot = -a^2
    x``: the last point conjugate to ``tf`` is at ``tf - pi / a`` for a fixed final
    state and at ``tf - pi / (2 a)`` for a free one, so the extremal is the
    minimizer exactly on shorter horizons.  Each component alone, fixed and free,
    and the decoupled pair with the first fixed and the second free (limit: the
    shorter of its two), just inside (solved) and just outside (conjugate point)."""
    limits = [(("fixed",), [a1], np.pi / a1), (("free",), [a2], np.pi / (2 * a2)),
              (("fixed", "free"), [a1, a2], min(np.pi / a1, np.pi / (2 * a2)))]
    for terminal, a, limit in limits:
        n = len(a)
        x0 = np.array([1.0, -0.5][:n])
        xf = np.array([0.3, np.nan][:n]) if terminal[0] == "fixed" else None
        term = terminal if n > 1 else terminal[0]
        assert _scalar_pairs(1.05 * limit, term, a, x0, xf) is None, (terminal, a)
        T = 0.95 * limit
        traj = _scalar_pairs(T, term, a, x0, xf)
        assert traj is not None, (terminal, a)
        t = np.linspace(0.0, T, 41)
        # The extremals in closed form: x = (x0 sin a(T - t) + xf sin a t) / sin aT
        # (fixed), x = x0 cos a(T - t) / cos aT (free).
        for i, (kind, ai) in enumerate(zip(terminal, a)):
            if kind == "fixed":
                ref = (x0[i] * np.sin(ai * (T - t)) + xf[i] * np.sin(ai * t)) / np.sin(ai * T)
            else:
                ref = x0[i] * np.cos(ai * (T - t)) / np.cos(ai * T)
            _close(traj.state_at(t)[:, i], ref, 1e-9)


def _second_variation_minimum(A, B, Qd, Rd, T, fixed, N):
    """Smallest eigenvalue of the cost's second variation ``int dx^T Q dx + du^T R du``
    (per unit ``h``) over piecewise-constant ``du`` on N steps (explicit Euler), with
    ``dx(0) = 0`` and ``dx_i(T) = 0`` where ``fixed``: positive exactly when the
    discretized problem has a unique minimizer.  A reference that shares nothing
    with the closed form."""
    n, m = B.shape
    h = T / N
    Phi, hB = np.eye(n) + h * A, h * B
    L = np.zeros((N + 1, n, N * m))                 # dx_k = L[k] du
    for k in range(N):
        L[k + 1] = Phi @ L[k]
        L[k + 1, :, k * m:(k + 1) * m] += hB
    LQ = (L[:N] * np.asarray(Qd, float)[None, :, None]).reshape(N * n, N * m)
    H = LQ.T @ L[:N].reshape(N * n, N * m) + np.kron(np.eye(N), np.diag(Rd))
    C = L[N][np.asarray(fixed, bool)]
    if C.shape[0]:
        Z = np.linalg.svd(C)[2][C.shape[0]:].T      # feasible directions
        H = Z.T @ H @ Z
    return float(np.linalg.eigvalsh(0.5 * (H + H.T))[0])


def test_conjugate_point_test_with_fixed_final_states_against_the_second_variation():
    """Random coupled nonconvex LQRs (3 states, 2 inputs, state weights of either
    sign) with fixed and mixed final states on three horizons: the closed form
    solves exactly those whose discretized second variation is positive definite
    (decided where Euler with 150 and 300 steps agree in sign by a clear margin)."""
    outcomes = {"minimizer": 0, "conjugate point": 0}
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        A, B = random_stable_lqr(rng, 3, 2)
        c = np.concatenate([rng.uniform(-1.5, 0.5, 3), rng.uniform(0.2, 1.0, 2)])
        terminal = ("fixed", "fixed", "fixed") if seed % 2 else ("fixed", "free", "fixed")
        fixed = np.array([s == "fixed" for s in terminal])
        for T in (0.5, 2.0, 6.0):
            coarse, fine = (_second_variation_minimum(A, B, c[:3], c[3:], T, fixed, N)
                            for N in (150, 300))
            if np.sign(coarse) != np.sign(fine) or abs(fine) < 5 * abs(fine - coarse):
                continue                            # too close to call at this resolution
            problem = linear_quadratic(A, B, T, terminal=terminal)
            x0, xf = rng.normal(size=3), np.where(fixed, rng.normal(size=3), np.nan)
            if fine > 0:
                traj = solve_forward(problem, c, x0, xf, method="riccati")
                assert traj.stats.extra["conjugate_point_checked"] or \
                    traj.stats.extra["convexity_margin"] >= 0
                np.testing.assert_allclose(traj.x[-1, fixed], xf[fixed], atol=1e-9)
                outcomes["minimizer"] += 1
            else:
                with pytest.raises(ForwardSolveError, match="conjugate point"):
                    solve_forward(problem, c, x0, xf, method="riccati")
                outcomes["conjugate point"] += 1
    assert min(outcomes.values()) >= 5, outcomes



@pytest.mark.parametrize("terminal", ["fixed", ("fixed", "free"), ("free", "fixed")])
def test_conjugate_points_of_the_double_integrator_against_the_second_variation(terminal):
    """The double integrator's position is reached by the input only through the
    velocity (``B R^{-1} B^T`` is zero on it), so with the position fixed ``det X``
    leaves zero at ``tf`` like ``(tf - t)^3`` rather than linearly: nonconvex weights
    of three kinds on five horizons, decided as the discretized second variation
    (Euler, 200 and 400 steps) decides them."""
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    fixed = np.array([terminal == "fixed" or terminal[0] == "fixed",
                      terminal == "fixed" or terminal[1] == "fixed"])
    decided = {True: 0, False: 0}
    for w in ([-1.0, 0.5, 1.0], [-0.2, -0.3, 1.0], [0.5, -1.0, 0.3]):
        for T in (0.5, 1.5, 3.0, 5.0, 8.0):
            coarse, fine = (_second_variation_minimum(A, B, w[:2], w[2:], T, fixed, N)
                            for N in (200, 400))
            if np.sign(coarse) != np.sign(fine) or abs(fine) < 5 * abs(fine - coarse):
                continue                            # too close to call at this resolution
            problem = linear_quadratic(A, B, T, terminal=terminal)
            xf = np.where(fixed, 0.3, np.nan)
            if fine > 0:
                traj = solve_forward(problem, w, [1.0, -0.5], xf, method="riccati")
                assert traj.stats.extra["conjugate_point_checked"]
                np.testing.assert_allclose(traj.x[-1, fixed], 0.3, atol=1e-9)
            else:
                with pytest.raises(ForwardSolveError, match="conjugate point"):
                    solve_forward(problem, w, [1.0, -0.5], xf, method="riccati")
            decided[bool(fine > 0)] += 1
    assert min(decided.values()) >= 3, decided


def test_input_weight_without_minimizer_is_a_failed_forward_solve():
    problem = linear_quadratic(*random_stable_lqr(np.random.default_rng(0), 3, 2), 5.0)
    good = np.ones(5)
    bad = np.array([1.0, 1.0, 1.0, -0.2, 1.0])            # R not positive definite
    with pytest.raises(ForwardSolveError, match="no minimizer") as info:
        solve_forward(problem, bad, np.ones(3), method="riccati")
    assert info.value.method == "riccati" and "positive definite" in info.value.status
    with pytest.raises(ForwardSolveError):
        solve_forward(problem, bad, np.ones(3), method="riccati", raise_on_failure=False)
    with pytest.raises(ValueError, match="positive definite"):
        lq_from_problem(problem, bad)
    # The bi-level methods' inner loop records it as a bad candidate and goes on.
    obs = solve_forward(problem, good, np.ones(3), method="riccati")
    solves = ForwardSolves(problem, [obs], {"method": "riccati", "n_samples": 21},
                           warm_start="observation")
    assert solves.solve(bad, 0, 0) is None
    assert solves.n_failed == 1 and "no minimizer" in solves.failures[0].status
    assert solves.solve(good, 0, 1) is not None
    assert solves.given[-1]["warm_start"] is None          # riccati takes no guess


def test_phi_functions_against_extended_precision():
    z = np.concatenate([-np.geomspace(1e-12, 30, 40), np.geomspace(1e-12, 30, 40)])
    zl = z.astype(np.longdouble)
    ref1 = np.expm1(zl) / zl
    # phi_2 from the series in extended precision (60 terms) below 1, directly above.
    series = sum(zl ** k / np.prod(np.arange(1, k + 3, dtype=np.longdouble)) for k in range(60))
    ref2 = np.where(np.abs(zl) < 1, series, (np.expm1(zl) - zl) / zl ** 2)
    np.testing.assert_allclose(phi1(z).real, ref1.astype(float), rtol=1e-14)
    np.testing.assert_allclose(phi2(z).real, ref2.astype(float), rtol=1e-14)
    assert phi1(np.array([0.0]))[0] == 1 and phi2(np.array([0.0]))[0] == 0.5
    zc = np.array([1e-3 + 2j, 0.5j, -4 + 1j])
    np.testing.assert_allclose(phi1(zc), np.expm1(zc) / zc, rtol=1e-14)
    np.testing.assert_allclose(phi2(zc), (np.exp(zc) - 1 - zc) / zc ** 2, rtol=1e-12)
