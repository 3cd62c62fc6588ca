"""Time-invariant linear-quadratic problems in closed form, from the Hamiltonian's eigenvectors.

For constant coefficients the Pontryagin conditions of the standard LQ problem
(:mod:`invoc.riccati.continuous`)

.. math::

    \\min_u \\int_{t_0}^{t_f} x^T Q x + u^T R u + 2 x^T S u + 2 q^T x + 2 r^T u + c_0
    \\, dt, \\qquad \\dot x = A x + B u + w, \\; x(t_0) = x_0,

are a linear two-point boundary value problem.  With ``lam = p / 2`` (``p`` the
costate of ``H = c^T phi + p^T f``), ``u = -R^{-1}(S^T x + r + B^T lam)`` and
``z = [x; lam]``

.. math::

    \\dot z = M z + g, \\quad M = \\begin{bmatrix} \\tilde A & -B R^{-1} B^T \\\\
    -\\tilde Q & -\\tilde A^T \\end{bmatrix}, \\quad
    g = \\begin{bmatrix} w - B R^{-1} r \\\\ -(q - S R^{-1} r) \\end{bmatrix},

``tilde A = A - B R^{-1} S^T``, ``tilde Q = Q - S R^{-1} S^T``; ``M`` is a
Hamiltonian matrix (its eigenvalues come in pairs ``lambda, -lambda``).  With
``M = V diag(lambda) V^{-1}`` and ``y = V^{-1} z``, ``h = V^{-1} g``, each mode
is solved exactly:

.. math::

    y_k(t) = e^{\\lambda_k (t - \\tau_k)} a_k + h_k \\, \\psi(\\lambda_k, t - \\tau_k),
    \\qquad \\psi(\\lambda, s) = \\frac{e^{\\lambda s} - 1}{\\lambda} = s\\,\\varphi_1(\\lambda s),

where the reference time ``tau_k`` is ``tf`` for a mode with
``Re lambda_k > 0`` and ``t0`` otherwise.  Each mode is thereby normalized at
the end of the horizon where it is largest, so only decaying exponentials
(``|e^{lambda (t - tau)}| <= 1``) are ever evaluated: the negative exponential
form of Vaughan (1969).  A naive ``expm(M (tf - t0))`` overflows, or loses all
accuracy to cancellation, as soon as ``|lambda| (tf - t0)`` is a few hundred;
this form stays accurate on any horizon.  The affine terms enter through
``psi``, which is bounded the same way (no particular solution ``-M^{-1} g``
is formed, so a nearly singular ``M`` costs no accuracy).  The ``2n`` unknowns
``a`` come from ``x(t0) = x0`` and, at ``tf``, ``x_i(tf) = xf_i`` for fixed
components and ``lam_i(tf) = 0`` for free ones: one ``2n x 2n`` complex linear
system, well conditioned for long horizons because the coupling terms between
the ends are the small exponentials ``e^{-|Re lambda| (tf - t0)}``.

The cost follows from the extremal without quadrature: along it
``L = -d(lam^T x)/dt + q^T x + r^T u + w^T lam + c_0``, so

.. math::

    J = \\lambda(t_0)^T x_0 - \\lambda(t_f)^T x(t_f)
        + \\int_{t_0}^{t_f} \\ell^T z + \\ell_0 \\, dt,

``ell = [q - S R^{-1} r; w - B R^{-1} r]``, ``ell_0 = c_0 - r^T R^{-1} r``,
and ``int z dt`` is again exact per mode (through
``phi_2(z) = (e^z - 1 - z) / z^2``).

The stationary trajectory is the minimizer when the cost is jointly convex in
``(x, u)``, or else when no point of ``[t0, tf)`` is conjugate to ``tf``
(:func:`conjugate_point`, for a free, fixed or mixed final state); the caller
(:func:`invoc.forward.lqr.solve_lq_problem`) checks that and the conditioning
of ``V`` before it uses this form.

References
----------
D. R. Vaughan, "A negative exponential solution for the matrix Riccati
equation", IEEE Transactions on Automatic Control 14(1), 72-75, 1969.

A. J. Laub, "A Schur method for solving algebraic Riccati equations", IEEE
Transactions on Automatic Control 24(6), 913-921, 1979 (the Hamiltonian
matrix's invariant subspaces).

M. Hochbruck and A. Ostermann, "Exponential integrators", Acta Numerica 19,
209-286, 2010 (the functions ``phi_1``, ``phi_2``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .._blas import single_blas_thread

__all__ = ["HamiltonianSolution", "ClosedFormSignal", "ClosedFormUnavailable", "solve_lti_lq",
           "conjugate_point", "sample_times", "phi1", "phi2", "convexity_margin",
           "MAX_EIGENVECTOR_CONDITION", "MAX_RESIDUAL"]

#: Largest condition number of the Hamiltonian's eigenvector matrix ``V`` for
#: which the closed form is tried.  A defective Hamiltonian, e.g. the double
#: integrator with no weight on its position, has ``cond(V) = inf``; a nearly
#: free input makes ``V`` ill-conditioned without harm (Table 2.1's LQR with
#: an input weight of 1e-12: ``cond(V) = 2e6``, residuals 2e-16), so the
#: closed form's own residual decides (:data:`MAX_RESIDUAL`).
MAX_EIGENVECTOR_CONDITION = 1e12

#: Largest relative residual of the closed form (the linear ODE ``zdot = M z
#: + g`` at 33 times and the boundary conditions) that is accepted; an
#: inaccurate ``V^{-1}`` (a nearly defective Hamiltonian) shows here.
MAX_RESIDUAL = 1e-10


class ClosedFormUnavailable(Exception):
    """The closed form does not apply to this problem; ``str(exc)`` says why."""


def phi1(z: np.ndarray) -> np.ndarray:
    """``phi_1(z) = (e^z - 1) / z`` (1 at 0), elementwise, accurate near 0."""
    z = np.asarray(z, dtype=complex)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.divide(np.expm1(z), z, out=np.ones_like(z), where=z != 0)


_PHI2_TERMS = 1.0 / np.array([float(np.prod(np.arange(1, k + 3))) for k in range(20)])


def phi2(z: np.ndarray) -> np.ndarray:
    """``phi_2(z) = (e^z - 1 - z) / z^2`` (1/2 at 0), elementwise.

    The Taylor series ``sum z^k / (k + 2)!`` (20 terms, error below 1e-21)
    for ``|z| < 1``, where the direct formula cancels; the formula elsewhere.
    """
    z = np.asarray(z, dtype=complex)
    out = np.empty_like(z)
    small = np.abs(z) < 1.0
    zs = z[small]
    out[small] = np.polynomial.polynomial.polyval(zs, _PHI2_TERMS)
    zl = z[~small]
    out[~small] = (np.expm1(zl) - zl) / (zl * zl)
    return out


def convexity_margin(Q: np.ndarray, R: np.ndarray, S: np.ndarray) -> float:
    """Smallest eigenvalue of ``[[Q, S], [S^T, R]]`` relative to its largest magnitude.

    Nonnegative (to rounding) when the running cost is jointly convex in
    ``(x, u)``.
    """
    H = np.block([[Q, S], [S.T, R]])
    ev = np.linalg.eigvalsh(0.5 * (H + H.T))
    return float(ev.min() / max(1.0, float(np.abs(ev).max())))


@dataclass
class HamiltonianSolution:
    """The extremal of a time-invariant LQ problem, exact at any time in ``[t0, tf]``.

    Attributes
    ----------
    t0, tf : float
    n_states, n_inputs : int
    eigenvalues : ndarray (2n,) complex
        Of the Hamiltonian matrix ``M``.
    eigenvector_condition : float
        2-norm condition number of the eigenvector matrix (costate balanced).
    boundary_condition : float
        Condition number of the ``2n x 2n`` boundary system.
    objective : float
        The cost ``J`` of the extremal (module notes).
    """

    t0: float
    tf: float
    n_states: int
    n_inputs: int
    eigenvalues: np.ndarray
    eigenvector_condition: float
    boundary_condition: float
    objective: float = float("nan")
    V: np.ndarray = field(repr=False, default=None)
    a: np.ndarray = field(repr=False, default=None)
    h: np.ndarray = field(repr=False, default=None)
    tau: np.ndarray = field(repr=False, default=None)
    input_map: tuple = field(repr=False, default=())
    V_balanced: np.ndarray = field(repr=False, default=None)
    _outputs: tuple | None = field(repr=False, default=None, compare=False)

    def modes(self, t: np.ndarray, nu: int = 0) -> np.ndarray:
        """``y(t) = V^{-1} z(t)`` or its ``nu``-th derivative: (N, 2n) complex."""
        s = np.asarray(t, dtype=float)[:, None] - self.tau[None, :]
        lam = self.eigenvalues[None, :]
        e = np.exp(lam * s)
        if nu == 0:
            if not self.h.any():            # no affine terms: no particular part
                return e * self.a[None, :]
            return e * self.a[None, :] + self.h[None, :] * s * phi1(lam * s)
        # d/dt psi(lam, s) = e^{lam s}
        return lam ** (nu - 1) * e * (lam * self.a[None, :] + self.h[None, :])

    def z(self, t, nu: int = 0) -> np.ndarray:
        """``z(t) = [x(t); p(t) / 2]`` (or its ``nu``-th derivative): (N, 2n)."""
        return (self.modes(np.atleast_1d(np.asarray(t, dtype=float)), nu) @ self.V.T).real

    def state_input_costate(self, t, nu: int = 0
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``x: (N, n)``, ``u: (N, m)``, costate ``p = 2 lam: (N, n)`` at times
        ``t: (N,)`` (or their ``nu``-th derivatives)."""
        n, m = self.n_states, self.n_inputs
        if self._outputs is None:
            Kx, Kl, u0 = self.input_map           # u = Kx x + Kl lam + u0
            V = self.V
            rows = np.vstack([V[:n], Kx @ V[:n] + Kl @ V[n:], 2.0 * V[n:]])
            self._outputs = (np.ascontiguousarray(rows.T), np.concatenate([
                np.zeros(n), u0, np.zeros(n)]))
        W, offset = self._outputs
        with single_blas_thread():
            # (N, 2n) x (2n, 2n + m): a second BLAS thread only synchronises.
            out = (self.modes(np.atleast_1d(np.asarray(t, dtype=float)), nu) @ W).real
        if nu == 0:
            out += offset[None, :]
        return out[:, :n], out[:, n:n + m], out[:, n + m:]

    def integral(self) -> np.ndarray:
        """``integral_{t0}^{tf} z dt``: (2n,)."""
        lam = self.eigenvalues
        s1 = self.tf - self.tau
        s0 = self.t0 - self.tau
        exp_part = s1 * phi1(lam * s1) - s0 * phi1(lam * s0)          # int e^{lam s} ds
        psi_part = s1 * s1 * phi2(lam * s1) - s0 * s0 * phi2(lam * s0)  # int psi ds
        return (self.V @ (self.a * exp_part + self.h * psi_part)).real


class ClosedFormSignal:
    """The state, input or costate of a :class:`HamiltonianSolution` as an
    interpolant of a :class:`~invoc.trajectory.Trajectory`: exact at every time.

    ``signal(t, nu=0) -> (N, dim)``, the ``nu``-th derivative.  The three
    signals of one solution share their last evaluation (a trajectory asks
    for the state and then the input at the same nodes).
    """

    _index = {"state": 0, "input": 1, "costate": 2}

    def __init__(self, solution: "HamiltonianSolution", which: str,
                 shared: dict | None = None):
        self.solution = solution
        self.which = which
        self._i = self._index[which]
        self._shared = shared if shared is not None else {}

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        last = self._shared.get(nu)
        if last is None or last[0].shape != t.shape or not np.array_equal(last[0], t):
            last = (t.copy(), self.solution.state_input_costate(t, nu))
            self._shared[nu] = last
        return last[1][self._i]

    def __getstate__(self):
        return {"solution": self.solution, "which": self.which}

    def __setstate__(self, state):
        self.__init__(state["solution"], state["which"])

    @staticmethod
    def triple(solution: "HamiltonianSolution") -> list["ClosedFormSignal"]:
        """State, input and costate interpolants sharing their evaluations."""
        shared: dict = {}
        return [ClosedFormSignal(solution, w, shared) for w in ("state", "input", "costate")]


def conjugate_point(sol: HamiltonianSolution, fixed: np.ndarray | None = None,
                    spacing: float = 0.25, max_points: int = 100_000) -> float | None:
    """The last conjugate point of the extremal in ``[t0, tf)``, or None if it has none.

    With ``R`` positive definite the extremal is the minimizer exactly when
    no point of ``[t0, tf)`` is conjugate to ``tf`` (Jacobi's condition);
    otherwise the cost is unbounded below.  The solutions of the Jacobi
    (Hamiltonian) system that meet the terminal conditions, ``dx_i(tf) = 0``
    where the final state is fixed and ``dlam_i(tf) = 0`` where it is free,
    are ``[X; Lam](t) = e^{M (t - tf)} [D_free; D_fixed]`` (``D`` the 0/1
    diagonal matrices of the two sets), and ``t`` is conjugate where ``X(t)``
    is singular.  With every component free this is where the Riccati
    solution ``P = Lam X^{-1}`` (``P(tf) = 0``) ceases to exist.  Written
    with Vaughan's normalization, ``X(t) M(t) = V_sx + V_ux e^{Lam_u (t -
    tf)} T e^{Lam_s (tf - t)}``, ``T = W_u W_s^{-1}`` (``W = V^{-1} [D_free;
    D_fixed]`` split into the stable and unstable modes; on the imaginary
    axis, as many as make n each), with bounded exponentials and ``det
    M(t)`` of known phase, so the sign of ``det X(t)`` is read on a grid of
    spacing ``spacing / max |lambda|`` (at most ``max_points``), from ``tf``
    backwards, at any horizon.  ``det X`` is positive just before ``tf``: 1
    at ``tf`` when every component is free; when some are fixed, ``X(tf)``
    is singular and ``det X(tf - s)`` grows from zero like ``s^k`` (``X``'s
    fixed columns are ``s`` times the input's reach ``B R^{-1} B^T`` to first
    order, the controllability Gramian of ``[tf - s, tf]`` in general), so
    the grid's first two spacings before ``tf`` are not read.

    Parameters
    ----------
    sol : HamiltonianSolution
    fixed : (n,) bool, optional
        Components of ``x(tf)`` that are imposed (default: none).
    spacing, max_points : float, int
        The grid, as above.

    Raises
    ------
    ClosedFormUnavailable
        ``W_s`` is singular, or rounding makes the sign unreadable.
    """
    lam, n = sol.eigenvalues, sol.n_states
    fixed = np.zeros(n, dtype=bool) if fixed is None else np.asarray(fixed, bool).reshape(n)
    # The balanced eigenvectors are the better conditioned.  Their lam rows are
    # scaled by a positive factor, which scales X's fixed columns by its inverse:
    # the same sign of det X.
    V = sol.V if sol.V_balanced is None else sol.V_balanced
    # The n modes of smallest real part (Re <= 0; a nonconvex cost can put pairs
    # on the imaginary axis, where either side keeps the exponentials bounded).
    # Of a pair +-i w on the axis, +i w first: taking both modes of one pair
    # leaves W_s singular when the pairs belong to decoupled components.
    lmax = float(np.abs(lam).max())
    axis = np.abs(lam.real) <= 1e-9 * lmax
    stable = np.zeros(2 * n, dtype=bool)
    stable[np.lexsort((-lam.imag, np.where(axis, 0.0, lam.real)))[:n]] = True
    W = np.linalg.solve(V, np.vstack([np.diag((~fixed).astype(float)),
                                      np.diag(fixed.astype(float))]))
    Ws, Wu = W[stable], W[~stable]
    try:
        Tm = np.linalg.solve(Ws.T, Wu.T).T                  # Wu Ws^{-1}
    except np.linalg.LinAlgError:
        raise ClosedFormUnavailable("the conjugate-point test needs an invertible W_s") from None
    ls, lu = lam[stable], lam[~stable]
    Vsx, Vux = V[:n, stable], V[:n, ~stable]
    T = sol.tf - sol.t0
    count = int(min(max_points, max(2, np.ceil(T * lmax / spacing) + 1)))
    back = np.linspace(0.0, T, count)                       # tf - t
    if fixed.any():
        # det X(tf) = 0 with a fixed component: the two spacings before tf are not read.
        back = back[back > 2.0 * spacing / max(lmax, np.finfo(float).tiny)]
        if back.size == 0:
            return None
    Es, Eu = np.exp(ls[None, :] * back[:, None]), np.exp(-lu[None, :] * back[:, None])
    Y = Vsx[None] + Vux[None] @ (Eu[:, :, None] * Tm[None] * Es[:, None, :])
    with single_blas_thread():
        det = np.linalg.det(Y)
    # det X = det Y / det M(t), det M = det(Ws)^{-1} prod e^{ls (tf - t)}: remove the phase.
    phase = np.exp(-1j * (ls.imag.sum() * back)) * np.linalg.det(Ws)
    signed = det * phase
    scale = np.prod(np.linalg.norm(Y, axis=1), axis=1)      # Hadamard's bound on |det Y|
    rel = signed / scale
    if np.any(np.abs(rel.imag) > 1e-6 * np.maximum(np.abs(rel.real), 1e-3)):
        raise ClosedFormUnavailable("the conjugate-point test is not reliable here "
                                    "(rounding in det X)")
    bad = rel.real <= 1e-10
    if not bad.any():
        return None
    return float(sol.tf - back[int(np.argmax(bad))])


def _check_residual(lam, Vb, Mb, gb, a, h, tau, t0, tf, K, rhs, cond) -> None:
    """ClosedFormUnavailable unless the closed form solves its ODE and boundary
    conditions to :data:`MAX_RESIDUAL` (relative): ``zdot - M z - g = (V Lam - M V) y
    + (V h - g)``, which rounding in an ill-conditioned ``V`` inflates."""
    t = np.linspace(t0, tf, 33)
    s = t[:, None] - tau[None, :]
    e = np.exp(lam[None, :] * s)
    y = e * a[None, :] + h[None, :] * s * phi1(lam[None, :] * s)
    dy = e * (lam[None, :] * a[None, :] + h[None, :])
    z, dz = y @ Vb.T, dy @ Vb.T
    ode = np.abs(dz - z @ Mb.T - gb[None, :]).max() / (
        np.abs(Mb).max() * np.abs(z).max() + np.abs(gb).max() + 1e-300)
    bc = np.abs(K @ a - rhs).max() / (np.abs(K).max() * np.abs(a).max() + np.abs(rhs).max()
                                        + 1e-300)
    worst = max(ode, bc)
    if not worst <= MAX_RESIDUAL:
        raise ClosedFormUnavailable(
            f"the closed form's relative residual {worst:.3g} exceeds {MAX_RESIDUAL:g} "
            f"(eigenvector matrix condition number {cond:.3g}: nearly defective Hamiltonian)")


def solve_lti_lq(A, B, Q, R, S, q, r, w, c0: float, t0: float, tf: float, x0: np.ndarray,
                 fixed: np.ndarray, xf: np.ndarray | None, *,
                 max_condition: float = MAX_EIGENVECTOR_CONDITION) -> HamiltonianSolution:
    """The extremal of a time-invariant LQ problem in closed form (module notes).

    Parameters
    ----------
    A : (n, n), B : (n, m), Q : (n, n), R : (m, m), S : (n, m), q : (n,), r : (m,), w : (n,)
        Constant coefficients of the standard form; ``R`` positive definite.
    c0 : float
    t0, tf : float
    x0 : (n,)
    fixed : (n,) bool
        Components of ``x(tf)`` that are imposed (the others have ``p_i(tf) = 0``).
    xf : (n,) or None
        Final state; read where ``fixed``.
    max_condition : float
        Largest accepted condition number of the eigenvector matrix.

    Returns
    -------
    HamiltonianSolution

    Raises
    ------
    ClosedFormUnavailable
        ``V`` is ill-conditioned (a defective Hamiltonian) or the boundary
        system is singular; the message says which.
    numpy.linalg.LinAlgError
        ``R`` is not positive definite (its Cholesky factorization fails).
    """
    n, m = B.shape
    cho = scipy.linalg.cho_factor(R)
    Rinv_BT, Rinv_ST, Rinv_r = np.split(
        scipy.linalg.cho_solve(cho, np.column_stack([B.T, S.T, r])), [n, 2 * n], axis=1)
    Rinv_r = Rinv_r[:, 0]
    At = A - B @ Rinv_ST
    G, Qt = B @ Rinv_BT, Q - S @ Rinv_ST
    g = np.concatenate([w - B @ Rinv_r, -(q - S @ Rinv_r)])
    # Balance the costate's scale, lam_b = s lam with s = sqrt(|G| / |Q~|): a nearly free
    # input (R -> 0) makes G huge against Q~, and the eigenvectors' x and lam parts
    # sizes apart by the same factor (measured on Table 2.1's LQR: an input weight of
    # 1e-12 gave cond(V) = 1.3e6 unbalanced; the ODE it fell back to did not finish).
    gn, qn = np.abs(G).max(), np.abs(Qt).max()
    scale = float(np.sqrt(gn / qn)) if gn > 0 and qn > 0 else 1.0
    Mb = np.block([[At, -G / scale], [-scale * Qt, -At.T]])
    lam, Vb = np.linalg.eig(Mb)
    cond = float(np.linalg.cond(Vb))
    if not cond <= max_condition:
        raise ClosedFormUnavailable(
            f"the Hamiltonian matrix's eigenvector matrix has condition number {cond:.3g} "
            f"> {max_condition:g} (defective or nearly defective Hamiltonian)")
    h = np.linalg.solve(Vb, np.concatenate([g[:n], scale * g[n:]]).astype(complex))
    V = np.vstack([Vb[:n], Vb[n:] / scale])                 # of z = [x; lam]
    T = tf - t0
    unstable = lam.real > 0
    tau = np.where(unstable, tf, t0)
    # s = t - tau at both ends: e^{lam s} never grows.
    s0 = np.where(unstable, -T, 0.0)
    s1 = np.where(unstable, 0.0, T)
    e0, e1 = np.exp(lam * s0), np.exp(lam * s1)
    p0, p1 = s0 * phi1(lam * s0), s1 * phi1(lam * s1)
    # Rows of z imposed at tf: x_i for fixed components, lam_i for free ones.
    fixed = np.asarray(fixed, dtype=bool)
    rows_f = np.where(fixed, np.arange(n), n + np.arange(n))
    target_f = np.where(fixed, np.nan_to_num(xf) if xf is not None else 0.0, 0.0)
    # (lam_i(tf) = 0 read on the balanced rows: the same condition, better scaled)
    Vx, Vf = V[:n], np.where(fixed[:, None], V[rows_f], Vb[rows_f])
    K = np.vstack([Vx * e0[None, :], Vf * e1[None, :]])
    rhs = np.concatenate([x0 - Vx @ (h * p0), target_f - Vf @ (h * p1)])
    kcond = float(np.linalg.cond(K))
    if not kcond < 1.0 / np.finfo(float).eps:
        raise ClosedFormUnavailable(f"the boundary conditions are singular for this problem "
                                    f"(condition number {kcond:.3g})")
    a = np.linalg.solve(K, rhs)
    input_map = (-Rinv_ST, -Rinv_BT, -Rinv_r)
    _check_residual(lam, Vb, Mb, np.concatenate([g[:n], scale * g[n:]]), a, h, tau, t0, tf,
                    K, rhs, cond)
    sol = HamiltonianSolution(t0=t0, tf=tf, n_states=n, n_inputs=m, eigenvalues=lam,
                              eigenvector_condition=cond, boundary_condition=kcond, V=V, a=a,
                              h=h, tau=tau, input_map=input_map, V_balanced=Vb)
    # The cost: J = lam(t0)^T x0 - lam(tf)^T x(tf) + int (ell^T z + ell0) dt.
    z0, z1 = sol.z(np.array([t0, tf]))
    ell = np.concatenate([q - S @ Rinv_r, w - B @ Rinv_r])
    ell0 = float(c0) - float(r @ Rinv_r)
    sol.objective = float(z0[n:] @ x0 - z1[n:] @ z1[:n] + ell @ sol.integral() + ell0 * T)
    return sol


def sample_times(eigenvalues: np.ndarray, t0: float, tf: float, n_samples: int,
                 spacing: float, growth: float) -> np.ndarray:
    """Equally spaced samples plus graded ones where a fast mode needs them.

    A mode ``e^{lambda (t - tau)}`` needs pieces no longer than
    ``spacing / |lambda|`` near its reference end ``tau``; farther away it has
    decayed by ``e^{-|Re lambda| s}``, and the allowed length grows like
    ``e^{|Re lambda| s / growth}`` (``growth``: the order of the error in the
    piece length, ``2q`` for a ``q``-point Gauss rule on its square).  Where
    that is finer than the uniform spacing ``h``, samples equidistributing
    ``integral dt / length(t)`` are added; one closer to a uniform sample, or
    to the previous added one, than a third of its own length is dropped (no
    sliver pieces).  Returns all samples, sorted: the uniform grid alone
    when no mode needs more.
    """
    T = tf - t0
    grid = np.linspace(t0, tf, n_samples)
    h = T / (n_samples - 1)
    speed = np.abs(eigenvalues)
    need = speed * h > spacing
    if not need.any():
        return grid
    pieces, local = [], []
    for end, sign in ((t0, 1.0), (tf, -1.0)):
        # Modes normalized at this end: stable ones at t0, unstable ones at tf.
        at_end = need & ((eigenvalues.real <= 0) if sign > 0 else (eigenvalues.real > 0))
        if not at_end.any():
            continue
        h0 = spacing / speed[at_end]
        decay = np.abs(eigenvalues.real[at_end])
        # Auxiliary points: log-spaced from the finest length to the horizon.
        s = np.concatenate([[0.0], np.geomspace(h0.min() / 4, T, 400)])
        with np.errstate(over="ignore"):
            length = np.minimum(h, np.min(h0[:, None] * np.exp(decay[:, None] * s[None, :]
                                                               / growth), axis=0))
        density = 1.0 / length
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1])
                                               * np.diff(s))])
        sj = np.interp(np.arange(1.0, np.floor(cum[-1]) + 1.0), cum, s)
        lj = np.interp(sj, s, length)
        keep = (lj < 0.5 * h) & (sj < T)
        pieces.append(end + sign * sj[keep])
        local.append(lj[keep])
    if not pieces:
        return grid
    extra, lj = np.concatenate(pieces), np.concatenate(local)
    order = np.argsort(extra)
    extra, lj = extra[order], lj[order]
    i = np.clip(np.searchsorted(grid, extra), 1, n_samples - 1)
    gap = np.minimum(extra - grid[i - 1], grid[i] - extra)
    dup = np.concatenate([[False], np.diff(extra) < lj[1:] / 3])
    extra = extra[(gap > lj / 3) & ~dup]
    return np.unique(np.concatenate([grid, extra]))
