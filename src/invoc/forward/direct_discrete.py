"""Direct transcription of a discrete-time problem, solved by IPOPT.

The reference solver of :mod:`invoc.forward.ddp`: every state and input is a
decision variable, the dynamics ``x_{k+1} = F(k, x_k, u_k)`` are equality
constraints (multiple shooting at every stage), the input bounds are variable
bounds and a fixed final state fixes ``x_T``.  Exact Hessians from CasADi;
the costates are the multipliers of the dynamics constraints
(``lambda_{k+1} = -nu_k`` for ``g_k = x_{k+1} - F_k``), ``lambda_0`` from the
recursion ``lambda_0 = c^T phi_x + F_x^T lambda_1``.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .._blas import apply_solver_threads
from .._interrupt import solve_nlp
from ..errors import ForwardSolveError
from ..trajectory import SolverStats
from .collocation import DEFAULT_IPOPT_OPTIONS

__all__ = ["solve_direct_discrete", "DEFAULT_DIRECT_IPOPT_OPTIONS"]

#: IPOPT options of the transcription, on top of the collocation defaults: the
#: transcription is the reference against which DDP is tested to 1e-8.
#: IPOPT relaxes bounds by 1e-8 by default, which moved the optimal cost of
#: an input-bounded unicycle by 7e-9 relative: bounds are kept exact here.
DEFAULT_DIRECT_IPOPT_OPTIONS = {**DEFAULT_IPOPT_OPTIONS, "tol": 1e-12,
                                "bound_relax_factor": 0.0}


def _build(problem):
    n, m, T, q = problem.n_states, problem.n_inputs, problem.horizon, problem.parameters.shape[1]
    X = ca.MX.sym("X", n, T + 1)
    U = ca.MX.sym("U", m, T)
    c = ca.MX.sym("c", problem.n_basis)
    P = ca.MX.sym("P", q, T + 1)
    ks = ca.DM(problem.stages[None, :])
    Fmap, phimap = problem.F.map(T), problem.phi.map(T)
    g = X[:, 1:] - Fmap(ks, X[:, :T], U, P[:, :T])
    J = ca.sum2(ca.mtimes(c.T, phimap(ks, X[:, :T], U, P[:, :T]))) \
        + ca.dot(c, problem.phi_T(X[:, T], P[:, T]))
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    nlp = {"x": w, "f": J, "g": ca.vec(g), "p": ca.vertcat(c, ca.vec(P))}
    return nlp


def solve_direct_discrete(problem, weights, x0, xf=None, *, initial_inputs=None,
                          warm_start=None, ipopt_options: dict | None = None,
                          raise_on_failure: bool = True):
    """Solve a discrete problem by direct transcription with IPOPT.

    Called as ``invoc.solve_forward(problem, weights, x0, method="direct")``.

    Parameters
    ----------
    problem : DiscreteOptimalControlProblem
    weights, x0, xf
        As :func:`invoc.forward.ddp.solve_ddp`.
    initial_inputs : array_like (T, m), optional
        Initial guess of the inputs (the states from their rollout); default
        zero.
    warm_start : DiscreteTrajectory, optional
        Initial guess of states and inputs (takes precedence).
    ipopt_options : dict, optional
        On top of :data:`DEFAULT_DIRECT_IPOPT_OPTIONS`.
    raise_on_failure : bool

    Returns
    -------
    DiscreteTrajectory
        With ``costate`` from the multipliers and ``stats`` (IPOPT's status
        and iteration count).
    """
    from ..discrete import DiscreteTrajectory

    start = time.perf_counter()
    c = problem.check_weights(weights)
    x0, xf = problem.check_boundary(x0, xf)
    n, m, T = problem.n_states, problem.n_inputs, problem.horizon
    opts = dict(DEFAULT_DIRECT_IPOPT_OPTIONS)
    opts.update(ipopt_options or {})
    key = ("direct", tuple(sorted((k, repr(v)) for k, v in opts.items())))

    def build():
        return ca.nlpsol("direct", "ipopt", _build(problem),
                         {"ipopt": opts, "print_time": False})

    solver = problem.cache(key, build)
    lb, ub = problem.input_bounds
    if warm_start is not None:
        warm_start.check_problem(problem, "warm_start")
        xg, ug = np.array(warm_start.x), np.array(warm_start.u)
    else:
        ug = np.zeros((T, m)) if initial_inputs is None else problem.check_inputs(
            initial_inputs, "initial_inputs")
        ug = np.clip(ug, lb, ub)
        xg = problem.rollout(x0, ug)
        if not np.all(np.isfinite(xg)):
            xg = np.repeat(x0[None, :], T + 1, axis=0)
    lbx = np.concatenate([np.full(n * (T + 1), -np.inf), np.tile(lb, T)])
    ubx = np.concatenate([np.full(n * (T + 1), np.inf), np.tile(ub, T)])
    lbx[:n] = ubx[:n] = x0
    if xf is not None:
        lbx[n * T:n * (T + 1)] = ubx[n * T:n * (T + 1)] = xf
    w0 = np.concatenate([xg.ravel(), ug.ravel()])
    pars = np.concatenate([c, problem.parameters.ravel()])
    apply_solver_threads()
    sol, st = solve_nlp(solver, x0=w0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0, p=pars)
    w = np.asarray(sol["x"]).ravel()
    x = w[:n * (T + 1)].reshape(T + 1, n)
    u = w[n * (T + 1):].reshape(T, m)
    nu = np.asarray(sol["lam_g"]).ravel().reshape(T, n)
    lam = np.empty((T + 1, n))
    lam[1:] = -nu
    d = problem.eval_derivatives(x, u)
    lam[0] = c @ d["phix"][0] + d["Fx"][0].T @ lam[1]
    success = bool(st.get("success", False))
    stats = SolverStats(method="direct", success=success, status=str(st.get("return_status")),
                        iterations=int(st.get("iter_count", 0)),
                        wall_time=time.perf_counter() - start,
                        objective=problem.cost(c, x, u), extra={"ipopt": opts})
    traj = DiscreteTrajectory(x, u, costate=lam, stats=stats, dt=problem.dt, t0=problem.t0)
    if not success and raise_on_failure:
        raise ForwardSolveError(f"IPOPT did not converge on the direct transcription: "
                                f"{stats.status}", status=stats.status,
                                iterations=stats.iterations, method="direct", trajectory=traj)
    return traj
