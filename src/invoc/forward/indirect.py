"""The indirect method: Pontryagin's two-point boundary value problem.

With the Hamiltonian ``H = c^T phi(t, x, u) + p^T f(t, x, u)``, an extremal of
problem (1.1) with an unconstrained input satisfies

.. math::

    \\dot x = f, \\qquad \\dot p = -H_x, \\qquad H_u = 0,

with ``x(t0) = x0`` and, per component, ``p_i(tf) = 0`` (free) or
``x_i(tf) = xf_i`` (fixed), and ``H(tf) = 0`` when the final time is free.  Where the strengthened Legendre condition
``H_uu > 0`` holds, ``H_u(t, x, u, p) = 0`` defines ``u = u(t, x, p)``
implicitly (implicit function theorem), and the extremals are the solutions
of the ODE in ``y = (x, p)`` alone:

.. math::

    \\dot y = F(t, y) = \\begin{bmatrix} f(t, x, u(t, x, p)) \\\\
                                       -H_x(t, x, u(t, x, p), p) \\end{bmatrix}.

:func:`solve_indirect` solves the boundary value problem with
:func:`scipy.integrate.solve_bvp` (fourth-order collocation with residual
control), seeded by a collocation solution that carries a costate;
:func:`integrate_extremal` integrates the same ODE forward from an initial
state and costate (the exponential map used to generate elastica
observations and, in :mod:`invoc.forward.second_order`, to test for
conjugate points).

The input is eliminated by Newton's method on ``H_u = 0`` with Jacobian
``H_uu``, vectorized over all times at once: each Newton step, and ``F`` and
its Jacobian after it, is one mapped CasADi call compiled from the problem's
symbols (the same expressions as ``problem.pontryagin``; the tests hold the
two together).  The total derivative through
``u`` follows from differentiating ``H_u(t, x, u(t, x, p), p) = 0``:

.. math::

    \\frac{\\partial u}{\\partial (x, p)} = -H_{uu}^{-1} [H_{ux},\\, H_{up}],
    \\qquad
    \\frac{du}{dt} = -H_{uu}^{-1} (H_{ut} + H_{ux} \\dot x + H_{up} \\dot p),

which gives ``solve_bvp`` an exact Jacobian of ``F`` and the returned input
interpolant its slopes.

A free final time is ``solve_bvp``'s unknown parameter ``T``: the BVP is
solved in ``s = (t - t0) / (T - t0) in [0, 1]`` with ``dy/ds = (T - t0) F``,
and ``H(tf) = 0`` is the extra boundary condition that determines ``T``.

References
----------
A. E. Bryson, Y.-C. Ho, *Applied Optimal Control*, Hemisphere, 1975,
chapters 2 and 6 (necessary conditions, the Legendre-Clebsch condition).

J. Kierzenka, L. F. Shampine, "A BVP solver based on residual control and the
MATLAB PSE", ACM TOMS 27(3), 2001 (the algorithm of ``solve_bvp``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from scipy.integrate import solve_bvp, solve_ivp
from scipy.interpolate import CubicHermiteSpline, PPoly

from .._validate import (SOLVE_IVP_RESERVED, check_horizon, check_int, check_options,
                         renamed_option)
from .._casadi_buffers import BufferedFunction, buffered_per_thread
from ..errors import ForwardSolveError
from ..trajectory import SolverStats, Trajectory
from .collocation import DEFAULT_IPOPT_OPTIONS, Mesh, solve_collocation

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["solve_indirect", "integrate_extremal"]

#: Newton on ``H_u = 0`` stops when the next step is below this, relative to
#: ``1 + |u|``.  Each call returns one step and the next step after it, so on
#: the problems of chapter 2 (quadratic in ``u``: one step is exact) a single
#: vectorized call both solves and verifies.
NEWTON_RTOL = 1e-12
NEWTON_MAX_ITER = 50

#: ``solve_bvp`` options set by :func:`solve_indirect` itself.
_RESERVED_BVP = ("fun", "bc", "x", "y", "p", "S", "fun_jac", "bc_jac", "tol", "max_nodes")
#: Defaults of the extremal integration: tight enough that the integration
#: error is far below the tolerances of the forward solvers it is compared with.
DEFAULT_EXTREMAL_IVP = {"method": "DOP853", "rtol": 1e-12, "atol": 1e-12}


class InputEliminationError(RuntimeError):
    """``H_u = 0`` could not be solved for ``u``, or ``H_uu`` is not as required."""


# ----------------------------------------------------------------------------------
# Input elimination and the Pontryagin system with u = u(t, x, p)
# ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Elimination:
    """The input eliminated by ``H_u = 0`` at N samples, and what follows from it.

    Attributes
    ----------
    u : ndarray, shape (N, m)
        The solution of ``H_u(t, x, u, p) = 0``.
    F : ndarray, shape (N, 2n)
        The Pontryagin right-hand side ``[f; -H_x]`` at ``u``.
    A : ndarray, shape (N, 2n, 2n), or None
        Its total Jacobian ``dF/dy`` through ``u = u(t, x, p)`` (when asked for).
    Huu : ndarray, shape (N, m, m)
    min_eig_Huu : ndarray, shape (N,)
        Smallest eigenvalue of ``H_uu`` at each sample.
    """

    u: np.ndarray
    F: np.ndarray
    A: np.ndarray | None
    Huu: np.ndarray
    min_eig_Huu: np.ndarray


def _newton_function(problem: "OptimalControlProblem", jacobian: bool,
                     N: int) -> BufferedFunction:
    """One Newton step on ``H_u = 0`` and the Pontryagin system after it, as one call.

    ``(t, x, u, p, c) -> [u1; s1; vec(H_uu); F; vec(A)]`` where
    ``u1 = u - H_uu^{-1} H_u`` and, evaluated at ``u1``: the next step
    ``s1 = H_uu^{-1} H_u``, ``H_uu``, ``F = [f; -H_x]`` and (``jacobian=True``)
    ``A = dF/dy + dF/du du/dy`` with ``du/dy = -H_uu^{-1} [H_ux, H_up]``.
    One stacked output, called through NumPy buffers (no CasADi-to-NumPy
    conversions, which cost more than the evaluation).  Mapped over N
    samples (the plain Function for N = 1), cached on the problem.
    """
    def build():
        s = problem.symbols
        t, x, u, p, c = s["t"], s["x"], s["u"], s["p"], s["c"]
        H = ca.dot(c, s["phi"]) + ca.dot(p, s["f"])
        Hu = ca.gradient(H, u)
        Huu = ca.jacobian(Hu, u)
        F = ca.vertcat(s["f"], -ca.gradient(H, x))
        outs = [ca.solve(Huu, Hu), ca.vec(Huu), F]
        if jacobian:
            y = ca.vertcat(x, p)
            du_dy = -ca.solve(Huu, ca.jacobian(Hu, y))
            outs.append(ca.vec(ca.jacobian(F, y) + ca.mtimes(ca.jacobian(F, u), du_dy)))
        u1 = u - ca.solve(Huu, Hu)
        at_u1 = ca.substitute(outs, [u], [u1])
        # Dense: the buffer then holds every entry, structural zeros included.
        return ca.Function("newton_hu", [t, x, u, p, c],
                           [ca.densify(ca.vertcat(u1, *at_u1))])
    return _buffered_function(problem, "newton_jac" if jacobian else "newton", build, N)


def _cached_function(problem: "OptimalControlProblem", name: str, build, N: int) -> ca.Function:
    """The Function ``build()`` (built once per problem), mapped over N samples.

    Both live in the problem's bounded cache: solve_bvp asks for a new length
    at every mesh, and an IOC loop runs many solves; the least recently used
    lengths are dropped.
    """
    base = problem.cache(("indirect", name), build)
    if N == 1:
        return base
    return problem.cache(("indirect-mapped", name, int(N)), lambda: base.map(int(N)))


def _buffered_function(problem: "OptimalControlProblem", name: str, build,
                       N: int) -> BufferedFunction:
    """:func:`_cached_function` called through NumPy buffers, one per thread."""
    fn = _cached_function(problem, name, build, N)
    return buffered_per_thread(problem.cache, ("indirect-buffered", name, int(N)), fn)


def eliminate_input(problem: "OptimalControlProblem", c: np.ndarray, t: np.ndarray,
                    x: np.ndarray, p: np.ndarray, u_guess: np.ndarray, *,
                    jacobian: bool = False, require: str = "positive") -> Elimination:
    """Solve ``H_u(t, x, u, p) = 0`` for ``u`` at all samples at once (Newton).

    Parameters
    ----------
    problem : OptimalControlProblem
    c : ndarray, shape (k,)
        Weights.
    t : ndarray, shape (N,)
    x, p : ndarray, shape (N, n)
        States and costates.
    u_guess : ndarray, shape (N, m)
        Newton's starting point.
    jacobian : bool
        Also return the total Jacobian ``A`` of the Pontryagin system.
    require : {"positive", "nonsingular"}
        ``"positive"``: ``H_uu`` must be positive definite at the solution
        (strengthened Legendre condition); ``"nonsingular"``: invertible only.

    Returns
    -------
    Elimination

    Raises
    ------
    InputEliminationError
        Newton did not converge in ``NEWTON_MAX_ITER`` steps (each step one
        vectorized call), met a singular ``H_uu`` or a non-finite value, or
        ``H_uu`` is not positive definite where that is required.

    Notes
    -----
    Newton stops when its next step is below ``NEWTON_RTOL (1 + |u|)`` at
    every sample; all outputs are evaluated at the returned ``u``.
    """
    n, m = problem.n_states, problem.n_inputs
    N = t.shape[0]
    fn = _newton_function(problem, jacobian, N)
    # (N, n) C-ordered arrays are the column-major (n, N) inputs; c is repeated.
    x, p = np.asarray(x, float), np.asarray(p, float)
    c = np.asarray(c, float)
    u = np.array(u_guess, dtype=float).reshape(N, m)
    for _ in range(NEWTON_MAX_ITER):
        # The (rows, N) column-major output as a (rows, N) view of the buffer;
        # u below is a view of it, copied into the input buffer by the next call.
        out = fn(t, x, u, p, c)[0].reshape(N, -1).T
        bad = ~np.all(np.isfinite(out), axis=0)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise InputEliminationError(
                f"Newton on H_u = 0 met a singular H_uu or a non-finite value at "
                f"t = {t[i]:.6g}")
        u1, s1 = out[:m].T, out[m:2 * m].T
        if np.max(np.abs(s1) / (1.0 + np.abs(u1))) <= NEWTON_RTOL:
            break
        u = u1
    else:
        raise InputEliminationError(f"Newton on H_u = 0 did not converge in "
                                    f"{NEWTON_MAX_ITER} iterations")
    out = out.copy()      # the buffer is overwritten by the next call
    u1 = out[:m].T
    r = 2 * m
    # vec() is column-major: a row-major reshape gives the transpose.
    Huu = out[r:r + m * m].T.reshape(N, m, m).transpose(0, 2, 1)
    r += m * m
    F = out[r:r + 2 * n].T
    r += 2 * n
    A = out[r:].T.reshape(N, 2 * n, 2 * n).transpose(0, 2, 1) if jacobian else None
    eig = np.linalg.eigvalsh(0.5 * (Huu + Huu.transpose(0, 2, 1)))[:, 0]
    if require == "positive" and not np.all(eig > 0):
        i = int(np.argmin(eig))
        raise InputEliminationError(
            f"H_uu is not positive definite at t = {t[i]:.6g} (smallest eigenvalue "
            f"{eig[i]:.3e}): the strengthened Legendre condition fails, so the "
            "extremal is not a minimum candidate for the indirect method")
    return Elimination(u=u1, F=F, A=A, Huu=Huu, min_eig_Huu=eig)


def _hut_function(problem: "OptimalControlProblem", N: int) -> ca.Function:
    """``(t, x, u, p, c) -> dH_u/dt`` (partial in t), mapped over N samples, cached."""
    def build():
        s = problem.symbols
        H = ca.dot(s["c"], s["phi"]) + ca.dot(s["p"], s["f"])
        Hut = ca.jacobian(ca.gradient(H, s["u"]), s["t"])
        return ca.Function("Hut", [s["t"], s["x"], s["u"], s["p"], s["c"]], [Hut])
    return _cached_function(problem, "Hut", build, N)


def input_rate(problem: "OptimalControlProblem", c: np.ndarray, t: np.ndarray,
               x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``du/dt`` along an extremal by the chain rule, shape (N, m).

    ``du/dt = -H_uu^{-1} (H_ut + H_ux xdot + H_up pdot)`` at ``(t, x, u, p)``
    (``u`` the solution of ``H_u = 0``), from
    :meth:`OptimalControlProblem.eval_pontryagin` and the partial ``H_ut``.
    """
    N = t.shape[0]
    q = problem.eval_pontryagin(t, x, u, p, c)
    Hut = np.asarray(_hut_function(problem, N).call(
        [t[None, :], x.T, u.T, p.T, np.repeat(c[:, None], N, axis=1)])[0]).T
    rhs = Hut + (q["Hux"] @ q["xdot"][:, :, None])[:, :, 0] \
        + (q["Hup"] @ q["pdot"][:, :, None])[:, :, 0]
    return -np.linalg.solve(q["Huu"], rhs[:, :, None])[:, :, 0]


def _ft_function(problem: "OptimalControlProblem", N: int) -> ca.Function:
    """``(t, x, u, p, c) -> [dF/dt; dH/dt]``, the partials in ``t`` at fixed
    ``(x, p)`` through ``u = u(t, x, p)`` (``du/dt = -H_uu^{-1} H_ut``), and
    ``[H_x; f]`` (the gradient of ``H`` in ``(x, p)`` at ``H_u = 0``).
    Mapped over N samples, cached."""
    def build():
        s = problem.symbols
        t, x, u, p, c = s["t"], s["x"], s["u"], s["p"], s["c"]
        H = ca.dot(c, s["phi"]) + ca.dot(p, s["f"])
        Hu = ca.gradient(H, u)
        F = ca.vertcat(s["f"], -ca.gradient(H, x))
        dudt = -ca.solve(ca.jacobian(Hu, u), ca.jacobian(Hu, t))
        Ft = ca.jacobian(F, t) + ca.mtimes(ca.jacobian(F, u), dudt)
        Ht = ca.jacobian(H, t)          # H_u = 0: u's change does not enter
        return ca.Function("Ft", [t, x, u, p, c],
                           [ca.vertcat(Ft, Ht, ca.gradient(H, x), s["f"], H)])
    return _cached_function(problem, "Ft", build, N)


# ----------------------------------------------------------------------------------
# The boundary value problem
# ----------------------------------------------------------------------------------
def solve_indirect(problem: "OptimalControlProblem", weights, x0, xf=None, *,
                   warm_start: Trajectory | None = None, tol: float = 1e-10,
                   max_nodes: int = 100_000, solve_bvp_kwargs: dict | None = None,
                   raise_on_failure: bool = True,
                   seed: Trajectory | None = None) -> Trajectory:
    """Solve the forward problem by Pontryagin's boundary value problem.

    Parameters
    ----------
    problem : OptimalControlProblem
        Without input bounds (the method assumes an unconstrained input).
    weights : array_like, shape (k,)
        Cost weights ``c``.
    x0 : array_like, shape (n,)
        Initial state.
    xf : array_like, shape (n,), optional
        Final state: required when some component is fixed (entries of free
        components are ignored), None for ``terminal == "free"``.  Free
        components get ``p_i(tf) = 0``.
    warm_start : Trajectory, optional
        Initial guess with a costate, normally the collocation solution
        (``solve_forward(..., method="indirect")`` passes it).  Its sample
        times are the initial BVP mesh, its input the starting point of the
        Newton solves of ``H_u = 0``.  Default: a collocation solve with the
        default mesh.
    tol : float
        ``solve_bvp``'s tolerance on the relative collocation residual
        (default 1e-10); the boundary conditions are held to the same.  The
        BVP is solved for ``y_i / d_i`` with ``d_i = max(1, max_t |seed
        y_i|)``, so the residual of component i is relative to
        ``d_i + |F_i|`` (see Notes).
    max_nodes : int
        Largest mesh ``solve_bvp`` may build.
    solve_bvp_kwargs : dict, optional
        Further options of :func:`scipy.integrate.solve_bvp` (``verbose``,
        ``bc_tol``).
    raise_on_failure : bool
        Raise :class:`~invoc.errors.ForwardSolveError` when ``solve_bvp``
        does not converge (default); otherwise return the last iterate with
        ``stats.success == False``.

    Returns
    -------
    Trajectory
        On ``solve_bvp``'s final mesh (``t: (N,)``): ``x`` and ``costate``
        interpolated by ``solve_bvp``'s own C1 cubic, ``u`` by the cubic
        Hermite interpolant with slopes ``du/dt`` from the chain rule, all
        fourth-order accurate.  ``stats.method == "indirect"``,
        ``stats.objective`` the cost by Gauss-Legendre quadrature (4 points
        per mesh interval), ``stats.iterations`` ``solve_bvp``'s ``niter``,
        ``stats.extra`` with ``nodes``, ``max_rms_residual`` (of the scaled
        problem), ``bc_residual`` (max abs, unscaled), ``min_eig_Huu``,
        ``bvp_status`` and the scales ``d``; for a free final time
        also ``tf`` and ``hamiltonian_tf`` (``H`` at the end).

    Raises
    ------
    ValueError
        Bad input, input bounds, a warm start without costate.
    ForwardSolveError
        ``solve_bvp`` did not converge (``status`` its message,
        ``iterations`` its ``niter``), or ``H_u = 0`` could not be solved
        for ``u`` with ``H_uu > 0`` along an iterate.  With
        ``raise_on_failure=False`` the trajectory is returned instead; when
        the failure is in the input elimination there is no iterate and the
        warm start is returned, resampled, with ``stats.success == False``.

    Notes
    -----
    ``solve_bvp`` measures the collocation residual of component i relative
    to ``1 + |F_i|``.  For a costate of size 100 with a constant component
    (``F_i = 0``: the elastica's ``p1, p2``) that is below the round-off of
    the collocation differences at fine meshes, and the mesh refinement runs
    away; the scaling by ``d`` removes that.

    The strengthened Legendre condition ``H_uu > 0`` is checked at every
    evaluation; an extremal that violates it cannot be a minimum, and ``u``
    would not be defined by ``H_u = 0`` near it.  Second-order sufficiency
    (no conjugate point) is a separate test:
    :func:`invoc.forward.second_order.check_second_order`.

    Examples
    --------
    >>> from invoc import solve_forward
    >>> from invoc.systems import unicycle
    >>> traj = solve_forward(unicycle(), [1, 1, 1, 1], [1.0, -1.0, 0.5], method="indirect")
    >>> traj.stats.method, traj.stats.success
    ('indirect', True)
    """
    c = problem.check_weights(weights)
    x0, xf = problem.check_boundary(x0, xf)
    if problem.has_input_bounds:
        raise ValueError("the indirect method assumes an unconstrained input, but the "
                         "problem has input_bounds; use method='collocation'")
    tol = float(tol)
    if not (np.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a positive number, got {tol}")
    max_nodes = check_int(max_nodes, "max_nodes", 2)
    bvp_opts = check_options(solve_bvp_kwargs, _RESERVED_BVP, "solve_bvp_kwargs")
    seed = renamed_option("seed", seed, "warm_start", warm_start, None, "solve_indirect")
    seed = _checked_seed(problem, c, x0, xf, seed)
    bvp = _boundary_value_problem(problem, c, x0, xf, seed)
    start = time.perf_counter()
    try:
        sol = solve_bvp(bvp.fun, bvp.bc, bvp.mesh, bvp.y0, p=bvp.params, fun_jac=bvp.fun_jac,
                        bc_jac=bvp.bc_jac, tol=tol, max_nodes=int(max_nodes), **bvp_opts)
    except InputEliminationError as exc:
        return _elimination_failure(seed, exc, time.perf_counter() - start, raise_on_failure)
    wall = time.perf_counter() - start
    return _build_trajectory(problem, c, x0, xf, seed, bvp, sol, wall, tol, raise_on_failure)


# ----------------------------------------------------------------------------------
# The stages of solve_indirect: the seed, the scaled BVP, the result
# ----------------------------------------------------------------------------------

def _checked_seed(problem, c, x0, xf, seed) -> Trajectory:
    """The initial guess: the given one, checked, or a default collocation solve."""
    if seed is None:
        seed = solve_collocation(problem, c, x0, xf, mesh=Mesh.make(),
                                 ipopt_options=dict(DEFAULT_IPOPT_OPTIONS), warm_start=None,
                                 raise_on_failure=True)
    if not isinstance(seed, Trajectory):
        raise ValueError(f"warm_start must be a Trajectory, got {type(seed).__name__}")
    seed.check_problem(problem, "warm_start")
    if seed.costate is None:
        raise ValueError("warm_start must carry a costate (e.g. a collocation solution)")
    check_horizon(problem, seed, "warm_start")
    return seed


@dataclass
class _ScaledBVP:
    """``solve_bvp``'s arguments for the scaled state-costate system ``y / d``."""

    fun: object
    fun_jac: object
    bc: object
    bc_jac: object
    mesh: np.ndarray      # initial mesh (in s in [0, 1] for a free final time)
    y0: np.ndarray        # (2n, N) the seed, scaled
    params: np.ndarray | None   # [T] for a free final time
    d: np.ndarray         # (2n,) the scales


def _boundary_value_problem(problem, c, x0, xf, seed: Trajectory) -> _ScaledBVP:
    """Pontryagin's BVP for ``y = [x; p]``, scaled, with its Jacobians."""
    n = problem.n_states
    t0 = problem.t0
    free_tf = problem.free_final_time
    T_seed = seed.tf if free_tf else problem.tf
    mesh = np.clip(seed.t, t0, T_seed)
    if free_tf:
        mesh = (mesh - t0) / (T_seed - t0)     # s in [0, 1]
    y_seed = np.vstack([seed.x.T, seed.costate.T])
    # solve_bvp measures residuals relative to 1 + |f|.  A costate of size
    # 100 (the elastica with a large initial costate) and a constant
    # component (f_i = 0) put that criterion below the round-off of the
    # collocation differences, and mesh refinement then runs away.  Solving
    # for y / d with d_i = max(1, max |seed_i|) makes it relative to d_i + |f_i|.
    d = np.maximum(1.0, np.max(np.abs(y_seed), axis=1))
    d_ratio = d[None, :, None] / d[:, None, None]  # (A_scaled)_ij = A_ij d_j / d_i

    # Newton starts from the last solution when solve_bvp evaluates on the
    # same points again (its Newton iterations and the Jacobian after F), and
    # from the seed's input on a new mesh.
    last = {"t": None}

    def evaluate(t, ys, jacobian):
        if last["t"] is not None and np.array_equal(last["t"], t):
            if last["el"].A is not None and np.array_equal(last["ys"], ys):
                return last["el"]
            guess = last["el"].u
        else:
            guess = seed.input_at(np.clip(t, seed.t0, seed.tf))
        y = ys * d[:, None]
        el = eliminate_input(problem, c, t, y[:n].T, y[n:].T, guess, jacobian=jacobian)
        last.update(t=t.copy(), ys=ys.copy(), el=el)
        return el

    fixed = problem.terminal_fixed
    I, Z = np.eye(n), np.zeros((n, n))
    dx = d[:n]
    # Boundary conditions in the scaled variables, each row divided by the
    # scale of the variable it constrains: x(t0) = x0, then per component
    # x_i(tf) = xf_i (fixed) or p_i(tf) = 0 (free).
    xf_scaled = np.where(fixed, np.nan_to_num(xf if xf is not None else np.zeros(n)), 0.0) / dx
    end_rows = np.where(fixed[:, None], np.hstack([I, Z]), np.hstack([Z, I]))
    bc_jacs = (np.block([[I, Z], [Z, Z]]), np.vstack([np.zeros((n, 2 * n)), end_rows]))

    def bc_end(yb):
        return np.where(fixed, yb[:n] - xf_scaled, yb[n:])

    if not free_tf:
        def fun(t, ys):
            return evaluate(t, ys, False).F.T / d[:, None]

        def fun_jac(t, ys):
            return evaluate(t, ys, True).A.transpose(1, 2, 0) * d_ratio

        def bc(ya, yb):
            return np.concatenate([ya[:n] - x0 / dx, bc_end(yb)])

        def bc_jac(ya, yb):
            return bc_jacs
        params = None
    else:
        # y(s) on [0, 1], t = t0 + (T - t0) s; the unknown parameter is T.
        # The H(tf) = 0 row is relative to the cost rate's size at the seed.
        h_scale = 1.0 + abs(float(seed.stats.objective) / (T_seed - t0)) \
            if seed.stats is not None and seed.stats.objective is not None else 1.0

        def times(s_, T):
            return t0 + (T[0] - t0) * s_

        def fun(s_, ys, T):
            return (T[0] - t0) * evaluate(times(s_, T), ys, False).F.T / d[:, None]

        def fun_jac(s_, ys, T):
            t = times(s_, T)
            el = evaluate(t, ys, True)
            A = (T[0] - t0) * el.A.transpose(1, 2, 0) * d_ratio
            y = ys * d[:, None]
            ft = _ft(t, y, el.u)
            # d/dT [(T - t0) F(t0 + (T - t0) s, y)] = F + (T - t0) s dF/dt
            dT = (el.F + (T[0] - t0) * s_[:, None] * ft[:, :2 * n]).T / d[:, None]
            return A, dT[:, None, :]

        def _ft(t, y, u):
            N = t.shape[0]
            out = _ft_function(problem, N).call(
                [t[None, :], y[:n], u.T, y[n:], np.repeat(c[:, None], N, axis=1)])[0]
            return np.asarray(out).T

        def end_values(yb, T):
            tb = np.array([T[0]])
            el = evaluate_end(tb, yb)
            y = (yb * d)[:, None]
            return el, _ft(tb, y, el.u)[0]

        end_cache = {}

        def evaluate_end(tb, yb):
            key = (float(tb[0]), yb.tobytes())
            if key not in end_cache:
                end_cache.clear()
                guess = end_cache_u.get("u", seed.input_at(np.array([seed.tf])))
                y = yb * d
                el = eliminate_input(problem, c, tb, y[None, :n], y[None, n:], guess)
                end_cache_u["u"] = el.u
                end_cache[key] = el
            return end_cache[key]
        end_cache_u = {}

        def bc(ya, yb, T):
            _, ft = end_values(yb, T)
            H = ft[-1]
            return np.concatenate([ya[:n] - x0 / dx, bc_end(yb), [H / h_scale]])

        def bc_jac(ya, yb, T):
            _, ft = end_values(yb, T)
            Ht, Hx, f = ft[2 * n], ft[2 * n + 1: 3 * n + 1], ft[3 * n + 1: 4 * n + 1]
            ja = np.vstack([bc_jacs[0], np.zeros((1, 2 * n))])
            jb = np.vstack([bc_jacs[1], np.concatenate([Hx, f]) * d / h_scale])
            jp = np.zeros((2 * n + 1, 1))
            jp[-1, 0] = Ht / h_scale
            return ja, jb, jp
        params = np.array([T_seed])
    return _ScaledBVP(fun, fun_jac, bc, bc_jac, mesh, y_seed / d[:, None], params, d)


def _elimination_failure(seed: Trajectory, exc, wall: float, raise_on_failure: bool):
    """``H_u = 0`` had no admissible solution along an iterate: no trajectory to return."""
    status = f"input elimination failed: {exc}"
    if raise_on_failure:
        raise ForwardSolveError(f"indirect method failed: {status}", status=status,
                                method="indirect", trajectory=None) from exc
    traj = seed.resample(seed.t)
    traj.stats = SolverStats(method="indirect", success=False, status=status,
                             iterations=None, wall_time=wall, objective=None,
                             extra={"nodes": len(seed.t), "failed_in": "H_u = 0"})
    return traj


def _build_trajectory(problem, c, x0, xf, seed: Trajectory, bvp: _ScaledBVP, sol, wall: float,
                      tol: float, raise_on_failure: bool) -> Trajectory:
    """The solution's Trajectory with its stats, or the failure raised or flagged."""
    free_tf = problem.free_final_time
    fixed = problem.terminal_fixed
    status = str(sol.message)
    success = bool(sol.success)
    T_sol = float(sol.p[0]) if free_tf else None
    if free_tf and not (problem.tf_bounds[0] <= T_sol <= problem.tf_bounds[1]):
        success = False
        status = (f"{status}; the final time {T_sol:.6g} left tf_bounds="
                  f"{problem.tf_bounds} (the free-time condition H(tf) = 0 has no root "
                  "inside them near the seed)")
    try:
        traj, min_eig = _bvp_trajectory(problem, c, sol, bvp.d, seed, T_sol)
    except InputEliminationError as exc:
        # Only reachable when solve_bvp stopped on a failure, at an iterate
        # where H_u = 0 has no admissible solution.
        traj = None
        status = f"{status}; the final iterate admits no input: {exc}"
        success = False
    if traj is not None:
        end = np.where(fixed, traj.xf - np.nan_to_num(xf if xf is not None else 0.0),
                       traj.costate[-1])
        bc_res = np.concatenate([traj.x0 - x0, end])
        extra = {"nodes": int(sol.x.shape[0]),
                 "max_rms_residual": float(np.max(sol.rms_residuals)),
                 "bc_residual": float(np.max(np.abs(bc_res))), "min_eig_Huu": min_eig,
                 "bvp_status": int(sol.status), "tol": tol, "scales": bvp.d}
        if free_tf:
            H_end = float(problem.hamiltonian(traj.tf, traj.xf, traj.u[-1], traj.costate[-1], c))
            extra.update(tf=T_sol, hamiltonian_tf=H_end)
        traj.stats = SolverStats(
            method="indirect", success=success, status=status, iterations=int(sol.niter),
            wall_time=wall, objective=traj.cost(problem, c), extra=extra)
    if not success:
        if raise_on_failure:
            raise ForwardSolveError(
                f"indirect method did not converge: solve_bvp status {sol.status} "
                f"({status}) after {sol.niter} iterations, {sol.x.shape[0]} nodes",
                status=status, iterations=int(sol.niter), method="indirect",
                trajectory=traj)
        if traj is None:
            traj = seed.resample(seed.t)
            traj.stats = SolverStats(method="indirect", success=False, status=status,
                                     iterations=int(sol.niter), wall_time=wall,
                                     objective=None, extra={"nodes": int(sol.x.shape[0])})
    return traj


def _bvp_trajectory(problem, c, sol, d: np.ndarray, seed: Trajectory,
                    T: float | None = None):
    """The Trajectory of a (scaled) ``solve_bvp`` result, and the smallest eigenvalue of H_uu.

    With a free final time ``T`` the result's mesh is in ``s in [0, 1]`` and
    is mapped to ``t = t0 + (T - t0) s``.
    """
    n = problem.n_states
    coef = sol.sol.c * d[None, None, :]
    if T is None:
        t = sol.x
    else:
        scale = T - problem.t0
        t = problem.t0 + scale * sol.x
        # (s - s_i)^j = ((t - t_i) / scale)^j: rescale by power, highest first.
        powers = np.arange(coef.shape[0] - 1, -1, -1)
        coef = coef / scale ** powers[:, None, None]
    y = sol.y * d[:, None]
    x, p = y[:n].T, y[n:].T
    el = eliminate_input(problem, c, t, x, p, seed.input_at(np.clip(t, seed.t0, seed.tf)))
    u = el.u
    dudt = input_rate(problem, c, t, x, u, p)
    # sol.sol is a PPoly with coefficients (4, intervals, 2n) and axis=1;
    # re-wrap with time first so that interp(t, nu) -> (len(t), dim), and undo
    # the scaling (the coefficients are linear in y).
    x_pp = PPoly(coef[:, :, :n], t, extrapolate=True)
    p_pp = PPoly(coef[:, :, n:], t, extrapolate=True)
    u_pp = CubicHermiteSpline(t, u, dudt, axis=0)
    traj = Trajectory.from_interpolants(t, x, u, p, x_pp, u_pp, p_pp, quad_points=4,
                                         breaks=t)
    return traj, float(np.min(el.min_eig_Huu))


# ----------------------------------------------------------------------------------
# Extremals from initial conditions
# ----------------------------------------------------------------------------------
def integrate_extremal(problem: "OptimalControlProblem", weights, x0, p0, *,
                       t_eval=None, u_guess=None,
                       solve_ivp_kwargs: dict | None = None) -> Trajectory:
    """Integrate the Pontryagin equations forward from ``(x(t0), p(t0)) = (x0, p0)``.

    Parameters
    ----------
    problem : OptimalControlProblem
        Without input bounds.
    weights : array_like, shape (k,)
        Cost weights ``c``.
    x0, p0 : array_like, shape (n,)
        Initial state and costate.
    t_eval : array_like, shape (N,), optional
        Strictly increasing output times starting at ``t0`` and ending at or
        before ``tf`` (the integration stops at ``t_eval[-1]``).  Default:
        2001 equally spaced times on ``[t0, tf]``.
    u_guess : array_like, shape (m,), optional
        Newton's starting point for ``H_u = 0`` at ``t0`` (default 0); later
        solves start from the previous one, and the solves at the output times
        from the inputs met during the integration.
    solve_ivp_kwargs : dict, optional
        Options of :func:`scipy.integrate.solve_ivp` on top of
        :data:`DEFAULT_EXTREMAL_IVP` (DOP853, ``rtol = atol = 1e-12``).

    Returns
    -------
    Trajectory
        Samples at ``t_eval``; ``x``, ``costate`` and ``u`` interpolated by
        cubic Hermite splines with the exact slopes ``f``, ``-H_x`` and
        ``du/dt`` (fourth order).  ``stats.method == "extremal"``,
        ``stats.objective`` the cost over ``[t0, t_eval[-1]]`` by
        Gauss-Legendre quadrature (4 points per interval), ``stats.extra`` with
        ``nfev`` and ``min_eig_Huu`` (the smallest eigenvalue of ``H_uu``
        at the samples: negative means the strengthened Legendre condition
        fails, which this function reports but does not forbid).

    Raises
    ------
    ValueError
        Bad input.
    ForwardSolveError
        ``solve_ivp`` failed, or ``H_u = 0`` could not be solved with
        ``H_uu`` invertible (``method="extremal"``).

    Notes
    -----
    Extremals from initial conditions are how the elastica observations of
    section 2.3.2 are generated: sample ``p(0)``, integrate, keep the curve
    if :func:`~invoc.forward.second_order.check_second_order` finds no
    conjugate point, and take ``b = x(1)``.

    Examples
    --------
    >>> import numpy as np
    >>> from invoc.systems import elastica
    >>> problem = elastica()
    >>> ext = integrate_extremal(problem, [1, 0.3, 0.5, 0.2, 0.4], np.zeros(3), [1.0, -2.0, 1.5])
    >>> ext.x.shape
    (2001, 3)
    """
    c = problem.check_weights(weights)
    x0 = problem.check_state(x0, "x0")
    p0 = problem.check_state(p0, "p0")
    if problem.has_input_bounds:
        raise ValueError("integrate_extremal assumes an unconstrained input, but the "
                         "problem has input_bounds")
    m, n = problem.n_inputs, problem.n_states
    if t_eval is None:
        t_eval = np.linspace(problem.t0, problem.tf, 2001)
    t_eval = np.asarray(t_eval, dtype=float)
    span = problem.tf - problem.t0
    if t_eval.ndim != 1 or t_eval.shape[0] < 2 or not np.all(np.isfinite(t_eval)):
        raise ValueError("t_eval must be a 1-D array of at least 2 finite times")
    if np.any(np.diff(t_eval) <= 0):
        raise ValueError("t_eval must be strictly increasing")
    if abs(t_eval[0] - problem.t0) > 1e-12 * span or t_eval[-1] > problem.tf + 1e-12 * span:
        raise ValueError(f"t_eval must start at t0={problem.t0} and end at or before "
                         f"tf={problem.tf}, got [{t_eval[0]}, {t_eval[-1]}]")
    if u_guess is None:
        u_guess = np.zeros(m)
    u_guess = np.asarray(u_guess, dtype=float)
    if u_guess.shape != (m,) or not np.all(np.isfinite(u_guess)):
        raise ValueError(f"u_guess must be a finite array of length n_inputs={m}, "
                         f"got shape {u_guess.shape}")
    opts = dict(DEFAULT_EXTREMAL_IVP)
    opts.update(check_options(solve_ivp_kwargs, SOLVE_IVP_RESERVED, "solve_ivp_kwargs"))

    last_u = u_guess.copy()
    # Inputs met along the integration: the starting points of the vectorized
    # Newton solve at the output times afterwards.
    seen_t, seen_u = [], []

    def rhs(t, y):
        el = eliminate_input(problem, c, np.array([t]), y[None, :n], y[None, n:], last_u,
                             require="nonsingular")
        last_u[:] = el.u[0]
        seen_t.append(t)
        seen_u.append(el.u[0])
        return el.F[0]

    start = time.perf_counter()
    try:
        sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), np.concatenate([x0, p0]),
                        t_eval=t_eval, **opts)
    except InputEliminationError as exc:
        raise ForwardSolveError(f"integrate_extremal: {exc}", status=str(exc),
                                method="extremal") from exc
    wall = time.perf_counter() - start
    if not sol.success:
        raise ForwardSolveError(f"integrate_extremal: solve_ivp failed: {sol.message}",
                                status=str(sol.message), method="extremal")
    x, p = sol.y[:n].T, sol.y[n:].T
    order = np.argsort(seen_t, kind="stable")
    ts_seen, us_seen = np.asarray(seen_t)[order], np.asarray(seen_u)[order]
    guess = np.column_stack([np.interp(t_eval, ts_seen, us_seen[:, j]) for j in range(m)])
    try:
        el = eliminate_input(problem, c, t_eval, x, p, guess, require="nonsingular")
    except InputEliminationError as exc:
        raise ForwardSolveError(f"integrate_extremal: {exc}", status=str(exc),
                                method="extremal") from exc
    u = el.u
    dudt = input_rate(problem, c, t_eval, x, u, p)
    xdot, pdot = el.F[:, :n], el.F[:, n:]
    traj = Trajectory.from_interpolants(
        t_eval, x, u, p, CubicHermiteSpline(t_eval, x, xdot, axis=0),
        CubicHermiteSpline(t_eval, u, dudt, axis=0),
        CubicHermiteSpline(t_eval, p, pdot, axis=0), quad_points=4, breaks=t_eval)
    traj.stats = SolverStats(
        method="extremal", success=True, status=str(sol.message), iterations=None,
        wall_time=wall, objective=traj.cost(problem, c),
        extra={"nfev": int(sol.nfev), "min_eig_Huu": float(np.min(el.min_eig_Huu)),
               "solve_ivp": {k: v for k, v in opts.items()}})
    return traj
