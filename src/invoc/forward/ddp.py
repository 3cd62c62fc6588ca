"""Differential dynamic programming and iterative LQR for discrete-time problems.

Appendix C of the dissertation (Jacobson and Mayne's DDP) and appendix D
(iterative LQR).  From a nominal input sequence ``u`` and its rollout ``x``,
the *backward sweep* expands the cost-to-go to second order along the
trajectory,

.. math::

    Q_x = L_x + F_x^T V_x',\\quad Q_u = L_u + F_u^T V_x',\\quad
    Q_{xx} = H_{xx} + F_x^T V_{xx}' F_x,\\quad
    Q_{ux} = H_{ux} + F_u^T V_{xx}' F_x,\\quad
    Q_{uu} = H_{uu} + F_u^T V_{xx}' F_u

with the pseudo-Hamiltonian ``H = L + V_x'^T F`` (eqs. C.10-C.21; ``L = c^T
phi``, primes: stage ``k+1``), and gives the local policy ``du = alpha +
beta dx`` with ``alpha = -Q_uu^{-1} Q_u``, ``beta = -Q_uu^{-1} Q_ux``
(C.22-C.23) and the recursion of ``V_x, V_xx`` and of the predicted cost
change ``a`` (C.25-C.28).  The *forward sweep* applies ``u + eps alpha + beta
(x_new - x)`` and accepts the step when the cost decreases by at least a
fraction of the prediction ``a_0(eps) = eps a_lin + eps^2 a_quad``
(``-eps (1 - eps/2) sum Q_u^T Q_uu^{-1} Q_u`` at ``mu = 0``, eq. C.30),
halving ``eps`` otherwise (figure C.1).  It stops when the predicted decrease
``|a_lin|`` is below the tolerance (figure C.1, step 4).

*iLQR* (appendix D) is the same sweep with the Hessian of the stage cost
``L`` in place of that of ``H`` (the dynamics linearized, eqs. D.23-D.43):
its gains ``K, K_v, K_u`` of eq. (D.41) are those of the backward sweep above
written for the deviation from the nominal input.  It needs only first
derivatives of the dynamics and converges linearly (quadratically when the
optimal costate is small or the dynamics linear); DDP converges
quadratically.

*First-order DDP* (figure C.5, eqs. C.63-C.64) steps ``u <- u - eps H_u``
with the costate of the nominal trajectory.

Extensions a user of these methods expects:

- Levenberg-Marquardt regularization ``Q_uu + mu I``, raised when ``Q_uu``
  is not positive definite or no step is accepted, lowered after success
  (Tassa, Erez, Todorov 2012).
- Input bounds: box-DDP (Tassa, Mansard, Todorov 2014): a projected-Newton
  box QP per stage, zero feedback on clamped inputs, clamped forward pass.
- A fixed final state by an augmented Lagrangian on ``x_T = x_f``: exact at
  convergence, not a penalty.
- Defects ``d_k = F(x_k, u_k) - x_{k+1}`` in the backward sweep (``V_x' + V_xx'
  d``), used by iLQR with an inaccurate model (:mod:`invoc.forward.ilqr`).

Two implementations of the sweeps, held together by the tests to 1e-9:
``backend="casadi"`` compiles each sweep over the whole horizon into one
CasADi ``mapaccum`` Function (one call per sweep, no Python loop over
stages); ``backend="numpy"`` is the plain loop over stages, and the only one
with input bounds.

References
----------
D. H. Jacobson, D. Q. Mayne, *Differential Dynamic Programming*, Elsevier, 1970.
W. Li, E. Todorov, "Iterative linear quadratic regulator design for
nonlinear biological movement systems", ICINCO 2004.
Y. Tassa, T. Erez, E. Todorov, "Synthesis and stabilization of complex
behaviors through online trajectory optimization", IROS 2012.
Y. Tassa, N. Mansard, E. Todorov, "Control-limited differential dynamic
programming", ICRA 2014.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .._casadi_buffers import BufferedFunction as _Buffered

from ..errors import ForwardSolveError
from ..trajectory import SolverStats

__all__ = ["solve_ddp", "DEFAULT_DDP_OPTIONS", "BACKENDS"]

BACKENDS = ("auto", "casadi", "numpy")

#: Options of :func:`solve_ddp` (``ddp_options=`` of :func:`invoc.solve_forward`).
DEFAULT_DDP_OPTIONS = {
    "max_iterations": 500,
    #: Stop when the predicted decrease |a_lin| <= tol * (1 + |J|).  |a_lin| is
    #: about the squared norm of the gradient, so 1e-20 puts the inputs about
    #: 1e-10 from the optimum (relative to the curvature).
    "tol": 1e-20,
    #: Also stop (successfully) when no step decreases the cost while
    #: |a_lin| <= stall_tol * (1 + |J|): the decrease is below rounding.
    "stall_tol": 1e-12,
    #: Accept a step when the actual decrease is at least this fraction of
    #: the predicted one (the ``c`` of figure C.1).
    "acceptance": 0.1,
    #: Smallest line-search step before the regularization is raised.
    "min_step": 2.0 ** -20,
    "regularization": 0.0,
    "min_regularization": 1e-9,
    "max_regularization": 1e10,
    "regularization_factor": 10.0,
    "backend": "auto",
    #: Compile the CasADi sweeps to C with the system compiler (CasADi's
    #: "shell" compiler; needs gcc or clang): about twenty times faster sweeps,
    #: seconds of compilation per problem.
    "jit": False,
    #: 2: DDP (or iLQR with method="ilqr"); 1: first-order DDP (figure C.5).
    "order": 2,
    #: Fixed final state: tolerance on max |x_T - x_f| and outer iterations.
    "constraint_tol": 1e-10,
    "max_outer_iterations": 50,
    "penalty": 1e2,
}


# ---------------------------------------------------------------------------
# Compiled sweeps
# ---------------------------------------------------------------------------

@dataclass
class _Compiled:
    backward: "_Buffered"      # mapaccum over the reversed horizon
    forward: "_Buffered"       # mapaccum over the horizon
    terminal: "_Buffered"      # (x, p, c) -> (L_T, L_T,x, L_T,xx)
    stage: ca.Function         # (k, x, u, p, c) -> derivatives (NumPy backend), mapped


def _over_horizon(step: ca.Function, T: int, n_accum: int, jit: bool) -> "_Buffered":
    """``step`` accumulated over the horizon (``mapaccum``), as one zero-copy call.

    Without ``jit`` the accumulated function is expanded into one SX
    function (evaluated by CasADi's virtual machine); with ``jit`` it is
    compiled to C by the system compiler (CasADi's "shell" compiler), a loop
    over the stages.
    """
    acc = step.mapaccum(step.name().replace("_step", ""), T, n_accum)
    if jit:
        import tempfile
        ins = acc.mx_in()
        # The generated C file and the compiled library go to the temporary
        # folder, not to the working directory.
        tmp = tempfile.gettempdir()
        fn = ca.Function(acc.name() + "_jit", ins, acc.call(ins),
                         {"jit": True, "compiler": "shell",
                          "jit_name": f"invoc_{acc.name()}",
                          "jit_options": {"flags": ["-O2"], "verbose": False,
                                          "directory": tmp}})
    else:
        fn = acc.expand()
    return _Buffered(fn)


def _compile(problem, second_order: bool, jit: bool = False) -> _Compiled:
    s = problem.symbols
    n, m, T = problem.n_states, problem.n_inputs, problem.horizon
    k, x, u, p = s["k"], s["x"], s["u"], s["p"]
    c = ca.SX.sym("c", problem.n_basis)
    Vx, Vxx = ca.SX.sym("Vx", n), ca.SX.sym("Vxx", n, n)
    d, mu = ca.SX.sym("d", n), ca.SX.sym("mu")
    F, L = s["F"], ca.dot(c, s["phi"])
    lam = Vx + Vxx @ d
    z = ca.vertcat(x, u)
    Fz = ca.jacobian(F, z)
    Lz = ca.gradient(L, z)
    Hzz = ca.hessian(L + ca.dot(lam, F) if second_order else L, z)[0]
    Fx, Fu = Fz[:, :n], Fz[:, n:]
    Qx = Lz[:n] + Fx.T @ lam
    Qu = Lz[n:] + Fu.T @ lam
    Qxx = Hzz[:n, :n] + Fx.T @ Vxx @ Fx
    Qux = Hzz[n:, :n] + Fu.T @ Vxx @ Fx
    Quu = Hzz[n:, n:] + Fu.T @ Vxx @ Fu
    sol = ca.solve(Quu + mu * ca.SX.eye(m), ca.horzcat(Qu, Qux))
    kff, K = -sol[:, 0], -sol[:, 1:]
    Vx_new = Qx + K.T @ Quu @ kff + K.T @ Qu + Qux.T @ kff
    Vxx_new = Qxx + K.T @ Quu @ K + K.T @ Qux + Qux.T @ K
    Vxx_new = 0.5 * (Vxx_new + Vxx_new.T)
    step = ca.Function("backward_step", [Vx, Vxx, k, x, u, p, d, c, mu],
                       [ca.densify(e) for e in (Vx_new, Vxx_new, K, kff, Quu, ca.dot(kff, Qu),
                                                0.5 * ca.dot(kff, Quu @ kff))])
    backward = _over_horizon(step, T, 2, jit)

    xk, xbar, ubar = ca.SX.sym("xk", n), ca.SX.sym("xbar", n), ca.SX.sym("ubar", m)
    kf, KK, eps = ca.SX.sym("kff", m), ca.SX.sym("K", m, n), ca.SX.sym("eps")
    lb, ub = ca.SX.sym("lb", m), ca.SX.sym("ub", m)
    unew = ca.fmin(ca.fmax(ubar + eps * kf + KK @ (xk - xbar), lb), ub)
    fstep = ca.Function("forward_step", [xk, k, xbar, ubar, kf, KK, p, c, eps, lb, ub],
                        [ca.densify(e) for e in (problem.F(k, xk, unew, p), unew,
                                                 ca.dot(c, problem.phi(k, xk, unew, p)))])
    forward = _over_horizon(fstep, T, 1, jit)

    LT = ca.dot(c, s["phi_T"])
    LTx, LTxx = ca.gradient(LT, x), ca.hessian(LT, x)[0]
    terminal = _Buffered(ca.Function("terminal", [x, p, c],
                                     [ca.densify(e) for e in (LT, LTx, LTxx)]))

    # NumPy backend: every stage derivative along the horizon in one mapped call;
    # the dynamics' second derivatives as one (n, nz*nz) block per stage.
    Fzz = ca.vertcat(*[ca.reshape(ca.hessian(F[i], z)[0], 1, -1) for i in range(n)]) \
        if second_order else ca.SX.zeros(n, (n + m) ** 2)
    Lzz = ca.hessian(L, z)[0]
    stage = ca.Function("stage", [k, x, u, p, c], [F, L, Fz, Lz, Lzz, Fzz]).map(T)
    return _Compiled(backward=backward, forward=forward, terminal=terminal, stage=stage)


def _compiled(problem, second_order: bool, jit: bool = False) -> _Compiled:
    return problem.cache(("ddp", bool(second_order), bool(jit)),
                         lambda: _compile(problem, second_order, jit))


# ---------------------------------------------------------------------------
# Box QP (box-DDP)
# ---------------------------------------------------------------------------

def box_qp(H: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray,
           x0: np.ndarray | None = None, max_iterations: int = 100, tol: float = 1e-13):
    """``min 0.5 x^T H x + g^T x`` s.t. ``lower <= x <= upper`` by projected Newton.

    Returns ``(x, free, ok)``: the minimizer, the mask of the inputs not held
    at a bound, and whether the free block of ``H`` is positive definite.
    (Tassa, Mansard, Todorov 2014, algorithm 3.)
    """
    x = np.clip(np.zeros_like(g) if x0 is None else x0, lower, upper)
    free = np.ones(g.size, bool)
    for _ in range(max_iterations):
        grad = g + H @ x
        clamped = ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
        free = ~clamped
        if not free.any():
            return x, free, True
        Hff = H[np.ix_(free, free)]
        try:
            Lc = np.linalg.cholesky(Hff)
        except np.linalg.LinAlgError:
            return x, free, False
        step = np.zeros_like(x)
        step[free] = -np.linalg.solve(Lc.T, np.linalg.solve(Lc, grad[free]))
        if np.linalg.norm(grad[free]) <= tol * (1 + np.linalg.norm(g)):
            return x, free, True
        value = 0.5 * x @ H @ x + g @ x
        a = 1.0
        while a > 1e-12:  # projected Armijo search
            xn = np.clip(x + a * step, lower, upper)
            if 0.5 * xn @ H @ xn + g @ xn <= value + 1e-8 * grad @ (xn - x):
                break
            a *= 0.5
        if np.max(np.abs(xn - x)) <= 1e-15 * (1 + np.max(np.abs(x))):
            return xn, free, True
        x = xn
    return x, free, True


# ---------------------------------------------------------------------------
# The solver
# ---------------------------------------------------------------------------

def _min_eig(M: np.ndarray) -> float:
    return float(min(np.linalg.eigvalsh(M).min(), 0.0))


class Sweeps:
    """Backward and forward sweeps of one problem, weights and backend."""

    def __init__(self, problem, c, second_order: bool, backend: str, defects=None,
                 state_regularization: float = 0.0, jit: bool = False):
        self.problem, self.c, self.backend = problem, c, backend
        self.comp = _compiled(problem, second_order, jit and backend == "casadi")
        self.T, self.n, self.m = problem.horizon, problem.n_states, problem.n_inputs
        self.lb, self.ub = problem.input_bounds
        self.par = problem.parameters
        self.defects = np.zeros((self.T, self.n)) if defects is None else defects
        self.state_regularization = float(state_regularization)   # NumPy backend only

    def terminal(self, xT):
        LT, LTx, LTxx = self.comp.terminal(xT, self.par[-1], self.c)
        return float(LT[0]), LTx.copy(), LTxx.reshape(self.n, self.n).T.copy()

    def forward(self, x0, xbar, ubar, kff, K, eps):
        """Rollout of ``u = ubar + eps kff + K (x - xbar)``: ``(x, u, sum of stage costs)``."""
        T, n, m = self.T, self.n, self.m
        if self.backend == "casadi":
            xs, us, Ls = self.comp.forward(x0, self.problem.stages, xbar[:T], ubar, kff,
                                           K.transpose(0, 2, 1), self.par[:T], self.c, eps,
                                           self.lb, self.ub)
            return np.vstack([x0, xs.reshape(T, n)]), us.reshape(T, m).copy(), float(Ls.sum())
        F, phi = self.problem.F, self.problem.phi
        x = np.empty((T + 1, n))
        u = np.empty((T, m))
        x[0] = x0
        total = 0.0
        for k in range(T):  # the slow, obviously correct twin
            u[k] = np.clip(ubar[k] + eps * kff[k] + K[k] @ (x[k] - xbar[k]), self.lb, self.ub)
            x[k + 1] = np.asarray(F(k, x[k], u[k], self.par[k])).ravel()
            total += float(self.c @ np.asarray(phi(k, x[k], u[k], self.par[k])).ravel())
        return x, u, total

    def backward(self, x, u, mu, VxT, VxxT):
        """Gains ``K (T, m, n), kff (T, m)``, ``(a_lin, a_quad)`` and the costates
        ``Vx (T+1, n)``; when ``Q_uu + mu I`` is not positive definite at some
        stage, instead a float: its smallest eigenvalue there (<= 0)."""
        T, n, m = self.T, self.n, self.m
        if self.backend == "casadi":
            # The sweep runs forward over the stages in reversed order.
            out = self.comp.backward(VxT, VxxT.T, self.problem.stages[::-1], x[:T][::-1],
                                     u[::-1], self.par[:T][::-1], self.defects[::-1], self.c, mu)
            Vx, _, Kh, kffh, Quuh, dV1, dV2 = out
            Quu = Quuh.reshape(T, m, m)[::-1]
            if not np.all(np.isfinite(Quu)):
                return -np.inf
            Qr = Quu + mu * np.eye(m)
            try:   # one batched factorization; the eigenvalues only on failure
                np.linalg.cholesky(Qr)
                definite = True
            except np.linalg.LinAlgError:
                definite = False
            if not definite:
                # The latest stage (largest k) where Q_uu + mu I fails is the
                # first the sweep met; the stages before it were computed from
                # garbage.
                eig = np.linalg.eigvalsh(Qr).min(axis=1)
                return float(eig[eig <= 0].max()) if np.any(eig <= 0) else -np.inf
            if not np.all(np.isfinite(Kh)):
                return -np.inf
            K = Kh.reshape(T, n, m).transpose(0, 2, 1)[::-1].copy()
            kff = kffh.reshape(T, m)[::-1].copy()
            Vxs = np.vstack([Vx.reshape(T, n)[::-1], VxT])
            return K, kff, float(dV1.sum()), float(dV2.sum()), Vxs
        return self._backward_numpy(x, u, mu, VxT, VxxT)

    def _backward_numpy(self, x, u, mu, VxT, VxxT):
        T, n, m = self.T, self.n, self.m
        nz = n + m
        out = self.comp.stage(self.problem.stages[None, :], x[:T].T, u.T, self.par[:T].T, self.c)
        Fz = np.asarray(out[2]).reshape(n, T, nz).transpose(1, 0, 2)
        Lz = np.asarray(out[3]).T
        Lzz = np.asarray(out[4]).reshape(nz, T, nz).transpose(1, 0, 2)
        Fzz = np.asarray(out[5]).reshape(n, T, nz * nz).transpose(1, 0, 2).reshape(T, n, nz, nz)
        bounded = self.problem.has_input_bounds
        K = np.zeros((T, m, n))
        kff = np.zeros((T, m))
        Vxs = np.empty((T + 1, n))
        Vxs[T] = VxT
        Vx, Vxx = VxT, VxxT
        a_lin = a_quad = 0.0
        for k in range(T - 1, -1, -1):  # dynamic programming: sequential by nature
            lam = Vx + Vxx @ self.defects[k]
            Fx, Fu = Fz[k][:, :n], Fz[k][:, n:]
            Hzz = Lzz[k] + np.einsum("i,ijk->jk", lam, Fzz[k])
            Qx = Lz[k][:n] + Fx.T @ lam
            Qu = Lz[k][n:] + Fu.T @ lam
            Qxx = Hzz[:n, :n] + Fx.T @ Vxx @ Fx + self.state_regularization * np.eye(n)
            Qux = Hzz[n:, :n] + Fu.T @ Vxx @ Fx
            Quu = Hzz[n:, n:] + Fu.T @ Vxx @ Fu
            Qr = Quu + mu * np.eye(m)
            if bounded:
                kk, free, ok = box_qp(Qr, Qu, self.lb - u[k], self.ub - u[k])
                if not ok:
                    return _min_eig(Qr)
                Kk = np.zeros((m, n))
                if free.any():
                    Kk[free] = -np.linalg.solve(Qr[np.ix_(free, free)], Qux[free])
            else:
                try:
                    Lc = np.linalg.cholesky(Qr)
                except np.linalg.LinAlgError:
                    return _min_eig(Qr)
                sol = np.linalg.solve(Lc.T, np.linalg.solve(Lc, np.column_stack([Qu, Qux])))
                kk, Kk = -sol[:, 0], -sol[:, 1:]
            K[k], kff[k] = Kk, kk
            a_lin += kk @ Qu
            a_quad += 0.5 * kk @ Quu @ kk
            Vx = Qx + Kk.T @ Quu @ kk + Kk.T @ Qu + Qux.T @ kk
            Vxx = Qxx + Kk.T @ Quu @ Kk + Kk.T @ Qux + Qux.T @ Kk
            Vxx = 0.5 * (Vxx + Vxx.T)
            Vxs[k] = Vx
        return K, kff, a_lin, a_quad, Vxs


def _check_options(options: dict | None) -> dict:
    opts = dict(DEFAULT_DDP_OPTIONS)
    for key, val in (options or {}).items():
        if key not in opts:
            raise TypeError(f"unknown DDP option {key!r}; known: {sorted(opts)}")
        opts[key] = val
    if opts["backend"] not in BACKENDS:
        raise ValueError(f"ddp_options['backend'] must be one of {BACKENDS}, "
                         f"got {opts['backend']!r}")
    if opts["order"] not in (1, 2):
        raise ValueError(f"ddp_options['order'] must be 1 or 2, got {opts['order']!r}")
    return opts


def solve_ddp(problem, weights, x0, xf=None, *, method: str = "ddp", initial_inputs=None,
              ddp_options: dict | None = None, raise_on_failure: bool = True):
    """DDP (``method="ddp"``) or iLQR (``method="ilqr"``) on a discrete problem.

    Called as ``invoc.solve_forward(problem, weights, x0, method="ddp")``.

    Parameters
    ----------
    problem : DiscreteOptimalControlProblem
    weights : array_like (k,)
    x0 : array_like (n,)
    xf : array_like (n,), optional
        Final state; required when ``problem.terminal == "fixed"``.
    method : {"ddp", "ilqr"}
        Second-order sweep (Hessian of ``H``) or Gauss-Newton (Hessian of
        ``L``).
    initial_inputs : array_like (T, m), optional
        Nominal inputs of the first iteration (default zero, clipped to the
        bounds).
    ddp_options : dict, optional
        Keys of :data:`DEFAULT_DDP_OPTIONS`.  ``backend``: ``"auto"``
        (CasADi without input bounds, NumPy with), ``"casadi"``, ``"numpy"``.
        ``order=1``: the first-order method of figure C.5.
    raise_on_failure : bool
        Raise :class:`~invoc.errors.ForwardSolveError` when it does not
        converge (default).

    Returns
    -------
    DiscreteTrajectory
        ``x (T+1, n)``, ``u (T, m)``, ``costate (T+1, n)`` and ``stats``:
        ``objective`` (the cost ``c^T mu``), ``iterations`` (accepted steps),
        ``extra``: ``backward_passes``, ``history`` (cost after each
        accepted step), ``predicted_decrease`` (final ``|a_lin|``),
        ``regularization``, ``backend``, and for a fixed final state
        ``constraint_violation`` and ``outer_iterations``.
    """
    from ..discrete import DiscreteTrajectory

    start = time.perf_counter()
    opts = _check_options(ddp_options)
    c = problem.check_weights(weights)
    x0, xf = problem.check_boundary(x0, xf)
    lb, ub = problem.input_bounds
    u = (np.zeros((problem.horizon, problem.n_inputs)) if initial_inputs is None
         else problem.check_inputs(initial_inputs, "initial_inputs"))
    u = np.clip(u, lb, ub)
    backend = opts["backend"]
    if backend == "auto":
        backend = "numpy" if problem.has_input_bounds else "casadi"
    if backend == "casadi" and problem.has_input_bounds:
        raise ValueError("ddp_options['backend']='casadi' does not handle input bounds; "
                         "use 'numpy' or 'auto' (box-DDP)")
    second_order = method == "ddp"
    sweeps = Sweeps(problem, c, second_order, backend, jit=bool(opts["jit"]))
    fixed = xf is not None
    nu = np.zeros(problem.n_states)           # multiplier of x_T = x_f
    rho = float(opts["penalty"]) if fixed else 0.0

    x, u, Lsum = sweeps.forward(x0, np.zeros((problem.horizon + 1, problem.n_states)), u,
                                np.zeros_like(u), np.zeros((problem.horizon, problem.n_inputs,
                                                            problem.n_states)), 0.0)
    stats = {"iterations": 0, "backward_passes": 0, "history": [], "mu": float(
        opts["regularization"]), "outer": 0}
    converged = False
    message = ""
    violation = np.inf
    for outer in range(int(opts["max_outer_iterations"]) if fixed else 1):
        stats["outer"] = outer + 1
        if opts["order"] == 1:
            x, u, converged, message, Vxs = _first_order(sweeps, x0, x, u, nu, rho, xf,
                                                          opts, stats)
        else:
            x, u, converged, message, Vxs = _second_order(sweeps, x0, x, u, nu, rho, xf,
                                                           opts, stats)
        if not fixed or not converged:
            break
        gap = x[-1] - xf
        new_violation = float(np.max(np.abs(gap)))
        if new_violation <= opts["constraint_tol"] * max(1.0, float(np.max(np.abs(xf)))):
            violation = new_violation
            break
        nu = nu + rho * gap
        if new_violation > 0.25 * violation:
            rho *= 10.0
        violation = new_violation
        converged = False
        message = "final-state constraint not met"
    if fixed:
        violation = float(np.max(np.abs(x[-1] - xf)))
        if converged and violation > opts["constraint_tol"] * max(1.0, float(np.max(np.abs(xf)))):
            converged, message = False, (f"final state misses x_f by {violation:.3g} after "
                                         f"{stats['outer']} augmented-Lagrangian updates")
    _, LTx, _ = sweeps.terminal(x[-1])
    lam_T = LTx + (nu + rho * (x[-1] - xf) if fixed else 0.0)
    costate = problem.costates(c, x, u, lam_T=lam_T)
    objective = problem.cost(c, x, u)
    extra = {"backward_passes": stats["backward_passes"], "history": stats["history"],
             "predicted_decrease": stats.get("a_lin", np.nan), "regularization": stats["mu"],
             "backend": backend, "order": opts["order"]}
    if fixed:
        extra.update(constraint_violation=violation, outer_iterations=stats["outer"])
    st = SolverStats(method=method, success=bool(converged), status=message,
                     iterations=stats["iterations"], wall_time=time.perf_counter() - start,
                     objective=objective, extra=extra)
    traj = DiscreteTrajectory(x, u, costate=costate, stats=st, dt=problem.dt, t0=problem.t0)
    if not converged and raise_on_failure:
        raise ForwardSolveError(f"{method} did not converge: {message}", status=message,
                                iterations=stats["iterations"], method=method, trajectory=traj)
    return traj


def _terminal_terms(sweeps, xT, nu, rho, xf):
    LT, LTx, LTxx = sweeps.terminal(xT)
    if xf is not None:
        gap = xT - xf
        LT += nu @ gap + 0.5 * rho * gap @ gap
        LTx = LTx + nu + rho * gap
        LTxx = LTxx + rho * np.eye(xT.size)
    return LT, LTx, LTxx


def _second_order(sweeps, x0, x, u, nu, rho, xf, opts, stats):
    T = sweeps.T
    LT, VxT, VxxT = _terminal_terms(sweeps, x[-1], nu, rho, xf)
    J = sweeps.forward(x0, x, u, np.zeros_like(u), np.zeros((T, sweeps.m, sweeps.n)), 0.0)[2] \
        + LT
    mu = max(float(opts["regularization"]), 0.0)
    Vxs = None
    rounding_steps = 0
    for _ in range(int(opts["max_iterations"])):
        res = sweeps.backward(x, u, mu, VxT, VxxT)
        stats["backward_passes"] += 1
        if isinstance(res, float):  # Q_uu not positive definite: regularize more, at
            # least past the negative curvature met (finite) at the failing stage
            shift = mu - 1.5 * res if np.isfinite(res) else 0.0
            mu = max(mu * opts["regularization_factor"], opts["min_regularization"], shift)
            if mu > opts["max_regularization"]:
                return x, u, False, "Q_uu not positive definite at the largest regularization", Vxs
            continue
        K, kff, a_lin, a_quad, Vxs = res
        stats["a_lin"] = abs(a_lin)
        scale = 1.0 + abs(J)
        if abs(a_lin) <= opts["tol"] * scale:
            stats["mu"] = mu
            return x, u, True, "predicted decrease below tolerance", Vxs
        # Below stall_tol the decrease (|a_lin| / 2) is too close to rounding
        # for the line search to see: take the full step unless it makes the
        # cost worse beyond rounding, and count on the shrinking prediction.
        near = abs(a_lin) <= opts["stall_tol"] * scale
        eps = 1.0
        accepted = False
        while eps >= opts["min_step"]:
            xn, un, Ls = sweeps.forward(x0, x, u, kff, K, eps)
            Jn = Ls + _terminal_terms(sweeps, xn[-1], nu, rho, xf)[0] \
                if np.all(np.isfinite(xn)) else np.inf
            dJ = Jn - J
            if near:
                accepted = dJ <= 1e-13 * scale
                break
            expected = eps * a_lin + eps ** 2 * a_quad
            if dJ < 0 and dJ <= opts["acceptance"] * expected:
                accepted = True
                break
            eps *= 0.5
        if accepted:
            x, u, J = xn, un, Jn
            stats["iterations"] += 1
            stats["history"].append(J)
            LT, VxT, VxxT = _terminal_terms(sweeps, x[-1], nu, rho, xf)
            mu = 0.0 if mu <= opts["min_regularization"] else mu / opts["regularization_factor"]
            rounding_steps = rounding_steps + 1 if near else 0
            if rounding_steps >= 20:
                stats["mu"] = mu
                return x, u, True, "decrease at rounding level for 20 steps", Vxs
            continue
        if near:
            stats["mu"] = mu
            return x, u, True, "no decrease beyond rounding", Vxs
        mu = max(mu * opts["regularization_factor"], opts["min_regularization"])
        if mu > opts["max_regularization"]:
            stats["mu"] = mu
            return x, u, False, "no descent step at the largest regularization", Vxs
    stats["mu"] = mu
    return x, u, False, f"no convergence in {opts['max_iterations']} iterations", Vxs


def _first_order(sweeps, x0, x, u, nu, rho, xf, opts, stats):
    """Figure C.5: ``u <- u - eps H_u``, costate of the nominal trajectory (C.63-C.64)."""
    problem, c = sweeps.problem, sweeps.c
    T = sweeps.T
    zero_K = np.zeros((T, sweeps.m, sweeps.n))
    LT, VxT, _ = _terminal_terms(sweeps, x[-1], nu, rho, xf)
    J = sweeps.forward(x0, x, u, np.zeros_like(u), zero_K, 0.0)[2] + LT
    eps = 1.0
    lam = None
    for _ in range(int(opts["max_iterations"])):
        lam = problem.costates(c, x, u, lam_T=VxT)
        d = problem.eval_derivatives(x, u)
        Hu = np.einsum("j,kjm->km", c, d["phiu"]) + np.einsum("knm,kn->km", d["Fu"], lam[1:])
        if problem.has_input_bounds:  # projected gradient: no push against an active bound
            lb, ub = problem.input_bounds
            Hu[((u <= lb) & (Hu > 0)) | ((u >= ub) & (Hu < 0))] = 0.0
        g2 = float(np.sum(Hu * Hu))
        stats["backward_passes"] += 1
        stats["a_lin"] = g2
        if g2 <= opts["tol"] * (1.0 + abs(J)):
            return x, u, True, "gradient below tolerance", lam
        eps = min(2.0 * eps, 1e6)
        for _ in range(80):
            xn, un, Ls = sweeps.forward(x0, x, u, -Hu, zero_K, eps)
            Jn = Ls + _terminal_terms(sweeps, xn[-1], nu, rho, xf)[0]
            if np.isfinite(Jn) and Jn - J <= -1e-4 * eps * g2:   # Armijo on a_0 = -eps |H_u|^2
                break
            eps *= 0.5
        else:
            if g2 <= opts["stall_tol"] * (1.0 + abs(J)):
                return x, u, True, "no decrease beyond rounding", lam
            return x, u, False, "no descent step", lam
        if Jn >= J:
            return x, u, True, "no further decrease at rounding level", lam
        x, u, J = xn, un, Jn
        LT, VxT, _ = _terminal_terms(sweeps, x[-1], nu, rho, xf)
        stats["iterations"] += 1
        stats["history"].append(J)
    return x, u, False, f"no convergence in {opts['max_iterations']} iterations", lam
