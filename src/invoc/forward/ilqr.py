"""Iterative LQR: tracking problems, and iLQR with an inaccurate model (appendix D).

``invoc.solve_forward(problem, weights, x0, method="ilqr")`` runs iLQR on a
model (:mod:`invoc.forward.ddp`).  This module adds the two settings of
appendix D around it:

:func:`tracking_problem`
    The quadratic tracking cost of eqs. (D.3) and (D.15) for a reference
    ``x*_k, u*_k`` (set-point regulation: a constant reference), as a
    :class:`~invoc.discrete.DiscreteOptimalControlProblem` whose weights are
    the diagonals of ``Q`` and ``R`` (the terminal weight ``Q_N`` is ``Q``
    times ``terminal_scale``).
:func:`ilqr_real_system`
    Section D.5: the policy is improved by executions on a *real* system
    (any callable), the model serving only for the derivatives.  Each
    iteration executes the current policy on the real system, linearizes the
    model about the executed trajectory, keeps the model's prediction error
    ``d_k = F(x_k, u_k) - x_{k+1}`` as the affine term of the linearized
    dynamics (eqs. D.44-D.48), solves the resulting LQ problem by the
    backward sweep with the blended cost of eq. (D.49),
    ``(1 - alpha) g + alpha (||dx||^2 + ||du||^2)``, and executes the new
    policy ``u = u^(i) + eps kff + K (x - x^(i))``; ``eps`` is halved (one
    more real execution each time) until the real cost does not increase.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import ForwardSolveError

__all__ = ["tracking_problem", "ilqr_real_system", "RealSystemResult"]


def tracking_problem(dynamics: Callable, n_states: int, n_inputs: int, x_ref, u_ref=None, *,
                     terminal_scale: float = 1.0, **problem_options):
    """A tracking problem ``sum_k ||x_k - x*_k||_Q^2 + ||u_k - u*_k||_R^2 + ||x_T - x*_T||_{Q_N}^2``.

    Parameters
    ----------
    dynamics : callable
        ``F(k, x, u)`` as for :class:`~invoc.discrete.DiscreteOptimalControlProblem`.
    n_states, n_inputs : int
    x_ref : array_like (T+1, n) or (n,)
        Reference states (a single state: set-point regulation, eq. D.22).
    u_ref : array_like (T, m) or (m,), optional
        Reference inputs, default zero.
    terminal_scale : float
        ``Q_N = terminal_scale * Q`` (default 1).
    **problem_options
        Passed to the problem (``horizon`` is required when both references
        are constant, else taken from ``x_ref``).

    Returns
    -------
    DiscreteOptimalControlProblem
        With ``n + m`` features ``(x_i - x*_i)^2``, ``(u_j - u*_j)^2``: the
        weights are ``concatenate([diag(Q), diag(R)])``.
    """
    from ..discrete import DiscreteOptimalControlProblem

    n, m = int(n_states), int(n_inputs)
    xr = np.asarray(x_ref, dtype=float)
    horizon = problem_options.pop("horizon", None)
    if xr.ndim == 2:
        if horizon is not None and horizon != xr.shape[0] - 1:
            raise ValueError(f"horizon={horizon} does not match x_ref with {xr.shape[0]} rows")
        horizon = xr.shape[0] - 1
    elif horizon is None:
        raise ValueError("horizon is required with a constant x_ref")
    T = int(horizon)
    xr = np.broadcast_to(xr, (T + 1, n)) if xr.ndim == 1 else xr
    if xr.shape != (T + 1, n):
        raise ValueError(f"x_ref must have shape ({T + 1}, {n}) or ({n},), got {xr.shape}")
    ur = np.zeros(m) if u_ref is None else np.asarray(u_ref, dtype=float)
    ur = np.broadcast_to(ur, (T, m)) if ur.ndim == 1 else ur
    if ur.shape != (T, m):
        raise ValueError(f"u_ref must have shape ({T}, {m}) or ({m},), got {ur.shape}")
    par = np.hstack([xr, np.vstack([ur, np.zeros((1, m))])])
    s = float(terminal_scale)

    return DiscreteOptimalControlProblem(
        dynamics=lambda k, x, u, p: dynamics(k, x, u),
        basis=lambda k, x, u, p: ca.vertcat((x - p[:n]) ** 2, (u - p[n:]) ** 2),
        terminal_basis=lambda x, p: ca.vertcat(s * (x - p[:n]) ** 2, ca.SX.zeros(m, 1)),
        n_states=n, n_inputs=m, horizon=T, parameters=par, **problem_options)


@dataclass
class RealSystemResult:
    """The outcome of :func:`ilqr_real_system`.

    Attributes
    ----------
    trajectory : DiscreteTrajectory
        The last execution on the real system.
    real_costs : ndarray (iterations + 1,)
        Real-system cost ``c^T mu`` after each iteration (entry 0: the
        initial policy).
    gains : ndarray (T, m, n)
        Feedback gains of the last policy.
    executions : int
        Real-system executions performed (trials).
    history : list of dict
        Per iteration: ``eps``, ``real_cost``, ``model_error`` (max |d_k|).
    elapsed : float
    """

    trajectory: object
    real_costs: np.ndarray
    gains: np.ndarray
    executions: int
    history: list = field(default_factory=list)
    elapsed: float = 0.0


def _execute(real_system, problem, x0, xbar, ubar, kff, K, eps):
    """Run ``u = ubar + eps kff + K (x - xbar)`` on the real system."""
    T, n, m = problem.horizon, problem.n_states, problem.n_inputs
    lb, ub = problem.input_bounds
    x = np.empty((T + 1, n))
    u = np.empty((T, m))
    x[0] = x0
    for k in range(T):  # the real system is a black box stepped once per stage
        u[k] = np.clip(ubar[k] + eps * kff[k] + K[k] @ (x[k] - xbar[k]), lb, ub)
        nxt = np.asarray(real_system(k, x[k].copy(), u[k].copy()), dtype=float).ravel()
        if nxt.shape != (n,) or not np.all(np.isfinite(nxt)):
            raise ValueError(f"real_system returned {nxt!r} at stage {k}; expected a finite "
                             f"state of length {n}")
        x[k + 1] = nxt
    return x, u


def ilqr_real_system(problem, weights, x0, real_system: Callable, *, iterations: int = 10,
                     blend: float = 0.0, model_correction: str = "bias",
                     initial_policy=None, ddp_options: dict | None = None,
                     max_halvings: int = 10) -> RealSystemResult:
    """iLQR with an inaccurate model, improved by executions on the real system (D.44-D.49).

    Parameters
    ----------
    problem : DiscreteOptimalControlProblem
        The model ``F`` and the cost; the model need not match the real system.
    weights : array_like (k,)
    x0 : array_like (n,)
    real_system : callable
        ``real_system(k, x, u) -> x_next`` (NumPy arrays): one step of the
        real (or high-fidelity simulated) system.
    iterations : int
        Policy improvements (default 10).
    blend : float in [0, 1)
        ``alpha`` of eq. (D.49): weight of ``||dx||^2 + ||du||^2`` against the
        cost (default 0).  Larger values keep the executions near the
        trajectory the model was linearized about.
    model_correction : {"bias", "none"}
        ``"bias"`` (default): the model is shifted at each stage to reproduce
        the executed trajectory (Abbeel, Quigley, Ng 2006), so the affine
        term of eq. (D.47) vanishes and only the model's derivatives are
        used; with a model that errs by an additive disturbance the
        iterations converge to the real system's optimum.  ``"none"``: the
        model's prediction error ``d_k`` is kept as the affine term of (D.47)
        and (D.48) as printed; the plan then corrects towards the model's
        prediction, and the iterations stop short of the real optimum
        (docs/discrete.md).
    initial_policy : DiscreteTrajectory, optional
        Nominal trajectory and feedback to start from; default the model's
        iLQR optimum, executed with its feedback gains.
    ddp_options : dict, optional
        For the initial model solve.
    max_halvings : int
        Halvings of the feedforward step per iteration before giving up on
        that iteration (the policy is then left unchanged).

    Returns
    -------
    RealSystemResult
    """
    from ..discrete import DiscreteTrajectory
    from ..trajectory import SolverStats
    from .ddp import Sweeps, solve_ddp

    start = time.perf_counter()
    c = problem.check_weights(weights)
    x0 = problem.check_state(x0, "x0")
    if problem.terminal != "free":
        raise ValueError("ilqr_real_system handles a free final state only")
    if not callable(real_system):
        raise ValueError("real_system must be callable as real_system(k, x, u)")
    if model_correction not in ("bias", "none"):
        raise ValueError(f"model_correction must be 'bias' or 'none', got {model_correction!r}")
    alpha = float(blend)
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f"blend must be in [0, 1), got {blend!r}")
    T, n, m = problem.horizon, problem.n_states, problem.n_inputs
    if initial_policy is None:
        nominal = solve_ddp(problem, c, x0, method="ilqr", ddp_options=ddp_options,
                            raise_on_failure=False)
    else:
        initial_policy.check_problem(problem, "initial_policy")
        nominal = initial_policy
    # Gains of the nominal policy from one backward sweep of the model about it.
    sweeps = Sweeps(problem, c, False, "numpy")
    _, VxT, VxxT = sweeps.terminal(nominal.x[-1])
    res = sweeps.backward(np.array(nominal.x), np.array(nominal.u), 1e-9, VxT, VxxT)
    K = res[0] if not isinstance(res, float) else np.zeros((T, m, n))
    x, u = _execute(real_system, problem, x0, nominal.x, nominal.u, np.zeros((T, m)), K, 0.0)
    executions = 1
    costs = [problem.cost(c, x, u)]
    history = []
    for _ in range(int(iterations)):
        defects = problem.eval_dynamics(x, u) - x[1:]
        blended = Sweeps(problem, (1.0 - alpha) * c, False, "numpy",
                          defects=defects if model_correction == "none" else None,
                          state_regularization=2.0 * alpha)
        _, VxT, VxxT = blended.terminal(x[-1])
        mu = 2.0 * alpha
        res = blended.backward(x, u, mu, VxT, VxxT)
        while isinstance(res, float):
            mu = max(10.0 * mu, 1e-9, mu - 1.5 * res)
            res = blended.backward(x, u, mu, VxT, VxxT)
        Knew, kff = res[0], res[1]
        eps, accepted = 1.0, False
        for _ in range(int(max_halvings) + 1):
            xn, un = _execute(real_system, problem, x0, x, u, kff, Knew, eps)
            executions += 1
            Jn = problem.cost(c, xn, un)
            if Jn <= costs[-1]:
                accepted = True
                break
            eps *= 0.5
        if accepted:
            x, u, K = xn, un, Knew
        history.append({"eps": eps if accepted else 0.0, "real_cost": min(Jn, costs[-1]),
                        "model_error": float(np.max(np.abs(defects)))})
        costs.append(problem.cost(c, x, u))
    stats = SolverStats(method="ilqr-real", success=True, status="iterations done",
                        iterations=int(iterations), wall_time=time.perf_counter() - start,
                        objective=costs[-1], extra={"executions": executions})
    traj = DiscreteTrajectory(x, u, stats=stats, dt=problem.dt, t0=problem.t0)
    if not np.all(np.isfinite(costs)):
        raise ForwardSolveError("ilqr_real_system: the real cost is not finite",
                                method="ilqr-real", trajectory=traj)
    return RealSystemResult(trajectory=traj, real_costs=np.array(costs), gains=K,
                            executions=executions, history=history,
                            elapsed=time.perf_counter() - start)
