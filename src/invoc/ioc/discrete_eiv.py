"""Errors-in-variables IOC for discrete-time problems.

States and inputs are measured with noise.  The method estimates, for every
observation, the true states ``x_0..x_T``, inputs ``u_0..u_{T-1}`` and
multipliers ``lambda_0..lambda_T``, and the shared weights ``c``, from

.. math::

    \\min \\frac1R \\sum_i \\sum_{k, j}
        \\Big(\\frac{y_{i,k,j} - [x_i; u_i]_{k,j}}{\\sigma_j}\\Big)^2
    \\quad\\text{s.t.}\\quad
    x_{k+1} = F_k,\\;
    \\phi_{u,k}^T c + F_{u,k}^T \\lambda_{k+1} = 0,\\;
    \\lambda_k = \\phi_{x,k}^T c + F_{x,k}^T \\lambda_{k+1},\\;
    \\lambda_T = \\phi_{T,x}^T c \\text{ (free final state)},\\;
    c_j = v

(``R`` measured values, ``sigma_j`` the noise level of channel ``j``: the
objective is the goodness of fit, about 1 at the noise level).  One sparse
NLP with exact derivatives, IPOPT through CasADi; started from the discrete
residual method on the raw data.  The standard errors of the weights are the
Gauss-Newton covariance of the constrained misfit
(:mod:`invoc.ioc._uncertainty`, the continuous method's).
"""

from __future__ import annotations

import time
import warnings

import casadi as ca
import numpy as np

from .._blas import apply_solver_threads
from .._channels import channel_names
from .._interrupt import solve_nlp
from ..errors import IdentifiabilityWarning, IOCSolveError
from ..forward.collocation import DEFAULT_IPOPT_OPTIONS
from ._uncertainty import WeightCovariance, constrained_least_squares_covariance
from .discrete_residual import check_discrete_arguments, fit_discrete_residual
from .eiv import estimate_noise_levels
from .result import IOCResult

__all__ = ["fit_discrete_eiv"]


def _stage_conditions(problem):
    """``(k, x, u, x_next, lam, lam_next, c, p) -> [x_next - F; H_u; H_x - lam]``."""
    def build():
        s = problem.symbols
        n = problem.n_states
        x, u, k, p = s["x"], s["u"], s["k"], s["p"]
        c = ca.SX.sym("c", problem.n_basis)
        xn, lam, lamn = ca.SX.sym("xn", n), ca.SX.sym("lam", n), ca.SX.sym("lamn", n)
        H = ca.dot(c, s["phi"]) + ca.dot(lamn, s["F"])
        g = ca.vertcat(xn - s["F"], ca.gradient(H, u), ca.gradient(H, x) - lam)
        return ca.Function("stage_conditions", [k, x, u, xn, lam, lamn, c, p], [g])
    return problem.cache("eiv_stage_conditions", build)


def _terminal_condition(problem):
    def build():
        s = problem.symbols
        c, lam = ca.SX.sym("c", problem.n_basis), ca.SX.sym("lam", problem.n_states)
        g = ca.jacobian(s["phi_T"], s["x"]).T @ c - lam
        return ca.Function("terminal_condition", [s["x"], lam, c, s["p"]], [g])
    return problem.cache("eiv_terminal_condition", build)


def _sigma(problem, obs_list, noise_levels) -> np.ndarray:
    n, m = problem.n_states, problem.n_inputs
    if noise_levels is None:
        est = []
        for o in obs_list:
            est.append(np.concatenate([estimate_noise_levels(np.arange(o.horizon + 1), o.x),
                                       estimate_noise_levels(np.arange(o.horizon), o.u)]))
        sigma = np.sqrt(np.mean(np.square(est), axis=0))
        spread = np.concatenate([np.ptp(np.vstack([o.x for o in obs_list]), axis=0),
                                 np.ptp(np.vstack([o.u for o in obs_list]), axis=0)])
        return np.maximum(sigma, 1e-4 * np.maximum(spread, 1e-12))
    sig = np.broadcast_to(np.asarray(noise_levels, dtype=float), (n + m,)).copy() \
        if np.ndim(noise_levels) == 0 else np.asarray(noise_levels, dtype=float)
    if sig.shape != (n + m,) or not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise ValueError(f"noise_levels must be a positive scalar or n + m = {n + m} positive "
                         f"values (x1..xn, u1..um), got {noise_levels!r}")
    return sig


def _covariance(solver, wopt, sigma, obs_list, fixed, k) -> WeightCovariance:
    """Gauss-Newton covariance of the weights (:mod:`invoc.ioc._uncertainty`).

    The misfit is linear in the decision vector (a selection scaled by
    ``1/sigma``), so its Jacobian is assembled directly; the constraint
    Jacobian is IPOPT's own (``nlp_jac_g`` of the solver), evaluated once at
    the solution (deriving it again from the MX graph took longer than the
    solve).
    """
    import scipy.sparse as sp
    try:
        Gd = solver.get_function("nlp_jac_g")(ca.DM(wopt), ca.DM())[1]
        rows, cols = Gd.sparsity().get_triplet()
        G = sp.csc_matrix((np.asarray(Gd.nonzeros(), float), (rows, cols)), shape=Gd.shape)
    except RuntimeError as exc:
        return WeightCovariance(np.full((k, k), np.nan), np.full(k, np.nan),
                                f"the constraint Jacobian could not be evaluated: {exc}")
    n = obs_list[0].n_states
    m = obs_list[0].n_inputs
    T = obs_list[0].horizon
    sx, su = sigma[:n], sigma[n:]
    diag, idx = [], []
    off = k
    for _ in obs_list:
        idx.append(off + np.arange(n * (T + 1)))
        diag.append(np.tile(1.0 / sx, T + 1))
        off += n * (T + 1)
        idx.append(off + np.arange(m * T))
        diag.append(np.tile(1.0 / su, T))
        off += m * T + n * (T + 1)
    idx, diag = np.concatenate(idx), np.concatenate(diag)
    J = sp.csc_matrix((diag, (np.arange(idx.size), idx)), shape=(idx.size, wopt.size))
    return constrained_least_squares_covariance(J, G, fixed, range(k))


def fit_discrete_eiv(problem, observations, *, noise_levels=None,
                     normalization_index: int = 0, normalization_value: float = 1.0,
                     nonnegative: bool = False, transversality: bool | None = None,
                     initial_weights=None, ipopt_options: dict | None = None,
                     raise_on_failure: bool = True) -> IOCResult:
    """Errors-in-variables IOC for a discrete problem on noisy states and inputs.

    Called as ``invoc.fit(problem, noisy_obs, method="eiv", ...)`` with a
    :class:`~invoc.discrete.DiscreteOptimalControlProblem`.

    Parameters
    ----------
    problem : DiscreteOptimalControlProblem
    observations : DiscreteTrajectory or list of them
        Noisy measurements of every state and input.
    noise_levels : float or array_like (n + m,), optional
        Noise standard deviation per channel (``x1..xn, u1..um``); default
        estimated from the data (difference-based,
        :func:`invoc.ioc.eiv.estimate_noise_levels`), pooled over the
        observations.
    normalization_index, normalization_value
        ``c[normalization_index] = normalization_value``.
    nonnegative : bool
        Constrain ``c >= 0``.
    transversality : bool, optional
        Impose ``lambda_T = c^T d phi_T/dx``; default for a free final state.
    initial_weights : array_like (k,), optional
        Start from these weights instead of the residual method's.
    ipopt_options : dict, optional
        On top of the forward solver's defaults.
    raise_on_failure : bool

    Returns
    -------
    IOCResult
        ``weights``, ``standard_errors``, ``covariance``, ``trajectories``
        (estimated states and inputs with their multipliers as
        DiscreteTrajectory), ``noise_levels``, ``goodness_of_fit``, the
        residual method's identifiability diagnostics at the estimates.
    """
    from ..discrete import DiscreteTrajectory

    start = time.perf_counter()
    obs_list, normalization_index, value, transversality = check_discrete_arguments(
        problem, observations, normalization_index, normalization_value, transversality,
        per_observation=False)
    n, m, k, T = problem.n_states, problem.n_inputs, problem.n_basis, problem.horizon
    sigma = _sigma(problem, obs_list, noise_levels)
    sx, su = sigma[:n], sigma[n:]

    # Start: the residual method on the raw data.
    start_kind = "residual"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        try:
            init = fit_discrete_residual(problem, obs_list, normalization_index=normalization_index,
                                         normalization_value=value,
                                         transversality=bool(transversality))
            c0, lam0 = init.weights, [t.costate for t in init.costates]
        except IOCSolveError:
            init = None
    if initial_weights is not None:
        c0 = problem.check_weights(initial_weights, "initial_weights")
        start_kind = "initial_weights"
        lam0 = [problem.costates(c0, o.x, o.u) for o in obs_list]
    elif init is None:
        c0 = np.ones(k)
        c0[normalization_index] = value
        lam0 = [np.zeros((T + 1, n)) for _ in obs_list]
        start_kind = "unit weights"

    c = ca.MX.sym("c", k)
    stage, term = _stage_conditions(problem), _terminal_condition(problem)
    M = len(obs_list)
    ks = ca.DM(np.tile(problem.stages, M)[None, :])
    P = problem.parameters.T
    w_parts, r_parts, w0_parts, cols = [c], [], [c0], []
    for o, lam in zip(obs_list, lam0):
        X, U, L = ca.MX.sym("X", n, T + 1), ca.MX.sym("U", m, T), ca.MX.sym("L", n, T + 1)
        w_parts += [ca.vec(X), ca.vec(U), ca.vec(L)]
        w0_parts += [o.x.ravel(), o.u.ravel(), lam.ravel()]
        cols.append((X, U, L))
        r_parts += [ca.vec((X - ca.DM(o.x.T)) / ca.DM(sx)), ca.vec((U - ca.DM(o.u.T)) / ca.DM(su))]
    # One map over the M T stages of all observations: one call node in the
    # graph, whose derivatives are mapped derivative functions of the stage.
    g = stage.map(M * T)(ks, ca.horzcat(*[X[:, :T] for X, _, _ in cols]),
                         ca.horzcat(*[U for _, U, _ in cols]),
                         ca.horzcat(*[X[:, 1:] for X, _, _ in cols]),
                         ca.horzcat(*[L[:, :T] for _, _, L in cols]),
                         ca.horzcat(*[L[:, 1:] for _, _, L in cols]), c,
                         ca.DM(np.tile(P[:, :T], (1, M))))
    g_parts = [ca.vec(g)]
    if transversality:
        g_parts.append(ca.vec(term.map(M)(ca.horzcat(*[X[:, T] for X, _, _ in cols]),
                                          ca.horzcat(*[L[:, T] for _, _, L in cols]), c,
                                          ca.DM(np.tile(P[:, T:T + 1], (1, M))))))
    w, g_all, resid = ca.vertcat(*w_parts), ca.vertcat(*g_parts), ca.vertcat(*r_parts)
    count = resid.shape[0]
    nlp = {"x": w, "f": ca.sumsqr(resid) / count, "g": g_all}
    opts = dict(DEFAULT_IPOPT_OPTIONS)
    opts.update(ipopt_options or {})
    # Not expanded to SX: the Hessian of the mapped stage conditions stays one
    # mapped derivative Function instead of T copies of third derivatives of F.
    t_build = time.perf_counter()
    solver = ca.nlpsol("discrete_eiv", "ipopt", nlp, {"ipopt": opts, "print_time": False})
    lbx = np.full(w.shape[0], -np.inf)
    ubx = np.full(w.shape[0], np.inf)
    lbx[normalization_index] = ubx[normalization_index] = value
    if nonnegative:
        lbx[:k] = np.maximum(lbx[:k], 0.0)
    apply_solver_threads()
    t_solve = time.perf_counter()
    sol, st = solve_nlp(solver, x0=np.concatenate(w0_parts), lbx=lbx, ubx=ubx, lbg=0.0,
                        ubg=0.0)
    success = bool(st.get("success", False))
    status = str(st.get("return_status"))
    wopt = np.asarray(sol["x"]).ravel()
    weights = wopt[:k].copy()
    if not success and raise_on_failure:
        raise IOCSolveError(f"discrete errors-in-variables IOC: IPOPT did not converge "
                            f"({status})")
    trajectories, per_obs = [], []
    off = k
    for o in obs_list:
        x = wopt[off:off + n * (T + 1)].reshape(T + 1, n)
        off += n * (T + 1)
        u = wopt[off:off + m * T].reshape(T, m)
        off += m * T
        lam = wopt[off:off + n * (T + 1)].reshape(T + 1, n)
        off += n * (T + 1)
        trajectories.append(DiscreteTrajectory(x, u, costate=lam, dt=o.dt, t0=o.t0))
        per_obs.append(float(np.sum(((x - o.x) / sx) ** 2) + np.sum(((u - o.u) / su) ** 2)))
    gof = float(sum(per_obs) / count)
    fixed = [normalization_index]
    if nonnegative:
        fixed += [j for j in range(k) if j != normalization_index and weights[j] <= 1e-9]
    t_cov = time.perf_counter()
    unc = _covariance(solver, wopt, sigma, obs_list, fixed, k)
    t_done = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", IdentifiabilityWarning)
        diag = fit_discrete_residual(problem, trajectories, normalization_index=normalization_index,
                                     normalization_value=value,
                                     transversality=bool(transversality), costates=False)
    for wmsg in caught:
        warnings.warn(IdentifiabilityWarning(f"discrete errors-in-variables IOC: "
                                             f"{wmsg.message}"), stacklevel=3)
    names = channel_names(n, m)
    return IOCResult(
        weights=weights, method="eiv", success=success, message=f"IPOPT: {status}",
        normalization=f"c[{normalization_index}] = {value:g}", residual=gof,
        residual_per_observation=np.array(per_obs), costates=trajectories,
        eigenvalues=diag.eigenvalues, condition=diag.condition,
        unidentified=list(diag.unidentified), n_iterations=int(st.get("iter_count", -1)),
        elapsed=time.perf_counter() - start, basis_names=tuple(problem.basis_names),
        trajectories=trajectories, noise_levels={nm: float(s) for nm, s in zip(names, sigma)},
        goodness_of_fit=gof, standard_errors=unc.standard_errors, covariance=unc.covariance,
        options=dict(noise_levels=noise_levels, normalization_index=normalization_index,
                     normalization_value=value, nonnegative=nonnegative,
                     transversality=transversality),
        extra={"start": start_kind, "initial_weights": c0,
               "standard_errors_message": unc.message, "discrete": True,
               "timings_s": {"start": t_build - start, "build": t_solve - t_build,
                             "ipopt": t_cov - t_solve, "covariance": t_done - t_cov,
                             "ipopt_functions": {key: float(v) for key, v in st.items()
                                                 if key.startswith("t_wall_nlp")}}})
