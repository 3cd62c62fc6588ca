"""The bi-level method of Mombaur, Truong and Laumond (section 2.1.1, fig. 2.1).

A derivative-free search over the weights (SciPy's Nelder-Mead, the
counterpart of MATLAB's ``fminsearch`` that the dissertation used, here with
dimension-adapted coefficients by default) of the summed trajectory error,
eq. (2.3):

.. math::

    \\min_c \\sum_{i=1}^M \\int_{t_0}^{t_f}
    \\| [x^{c(i)}(t); u^{c(i)}(t)] - [x^{*(i)}(t); u^{*(i)}(t)] \\|^2 dt

where ``(x^{c(i)}, u^{c(i)})`` solves the forward problem (1.1) with weights
``c`` from observation i's boundary conditions.

Two parametrizations of the search:

- ``"log"`` (default): the cost is invariant to a positive factor on ``c``,
  so the search space drops it: weight ``normalization_index`` is held at its
  initial value and the others are searched as ``c_j = c_fixed *
  exp(theta_j)``, which keeps them positive (a negative weight on a
  quadratic basis function makes the forward problem unbounded).
- ``"weights"``: the dissertation's search, ``fminsearch`` over ``c`` itself
  (all ``k`` components), from ``fminsearch``'s initial simplex: ``c_0`` and
  ``k`` vertices that each increase one component by 5% (a zero component
  is set to 0.00025).  A candidate with a negative component is solved like
  any other (its forward problem usually fails, and the candidate counts as
  ``inf``).  SciPy's Nelder-Mead with ``adaptive=False`` takes
  ``fminsearch``'s steps (reflection 1, expansion 2, contraction 0.5,
  shrink 0.5) and stops by the same rule (every vertex within ``xatol`` of
  the best in every component and within ``fatol`` in value).
"""

from __future__ import annotations

import time
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import minimize

from ..metrics import TrajectoryErrorEvaluator, on_observed_time, trajectory_error
from .._validate import check_index, check_int, check_positive, renamed_option
from ._bilevel import ForwardSolves, bilevel_result, check_normalization, initial_guess, prepare
from .result import IOCResult

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["fit_mombaur", "PARAMETRIZATIONS", "fminsearch_simplex"]

PARAMETRIZATIONS = ("log", "weights")


def fminsearch_simplex(c0: np.ndarray, step: float = 0.05,
                       zero_step: float = 0.00025) -> np.ndarray:
    """MATLAB ``fminsearch``'s initial simplex around ``c0``: shape (d + 1, d).

    Vertex 0 is ``c0``; vertex ``j + 1`` increases component ``j`` by the
    factor ``1 + step``, or sets it to ``zero_step`` where it is zero.
    """
    c0 = np.asarray(c0, dtype=float)
    simplex = np.tile(c0, (c0.size + 1, 1))
    for j in range(c0.size):
        simplex[j + 1, j] = (1.0 + step) * c0[j] if c0[j] != 0 else zero_step
    return simplex


class _NoSearch(Exception):
    """Every vertex of the initial simplex failed: stop the search, report it."""


def fit_mombaur(problem: "OptimalControlProblem", observations, *,
                initial_weights=None, seed=0, normalization: str = "first",
                normalization_index: int = 0, tol: float | None = None,
                xatol: float | None = None, fatol: float | None = None,
                max_iterations: int | None = None, max_evaluations: int | None = None,
                simplex_step: float | None = None, adaptive: bool = True,
                parametrization: str = "log", forward_warm_start: str = "observation",
                forward_stall_iterations: "int | str | None" = "adaptive",
                forward_options: dict | None = None,
                fixed_index: int | None = None, warm_start: str | None = None) -> IOCResult:
    """Learn weights by Nelder-Mead on the trajectory error (Mombaur et al.).

    Parameters
    ----------
    problem : OptimalControlProblem
    observations : Trajectory or list of Trajectory
        Each observation spans ``[problem.t0, problem.tf]``; its ``x0`` (and
        ``xf`` for a fixed endpoint) are the boundary conditions of its
        forward solves.
    initial_weights : array_like, shape (k,), optional
        Positive initial guess.  Default: uniform random on [0.1, 1] from
        ``seed``.
    seed : int or numpy.random.Generator
        Seed of the random initial guess (runs are reproducible).  Default 0.
    normalization : {"first", "unit"}
        Scaling of the returned weights: weight ``normalization_index`` equal
        to 1 (default) or unit Euclidean norm.
    normalization_index : int
        The weight held fixed during the search (the normalization removed
        from it), and the one set to 1 by ``normalization="first"``.
        Default 0.
    tol : float, optional
        Sets both ``xatol`` and ``fatol`` (as :func:`scipy.optimize.minimize`
        does for Nelder-Mead) unless they are given.
    xatol, fatol : float
        Termination (the dissertation's rule, ``fminsearch``'s defaults): stop
        when every simplex vertex is within ``xatol`` of the best one in the
        log-weights ``theta`` (a relative change of the weights) and within
        ``fatol`` of its trajectory error.  Default 1e-4 each.
    max_iterations, max_evaluations : int, optional
        Caps on Nelder-Mead iterations and objective evaluations; default
        ``200 * d`` each, as ``fminsearch``, with ``d`` the number of
        searched components (``k - 1`` for ``"log"``, ``k`` for
        ``"weights"``).
    simplex_step : float, optional
        The initial simplex.  ``"log"``: its edge in ``theta``, each other
        vertex multiplies one weight by ``exp(simplex_step)`` (default 0.5).
        ``"weights"``: the relative increase of one component per vertex
        (default 0.05, ``fminsearch``'s).
    adaptive : bool
        Use the dimension-adapted Nelder-Mead coefficients of Gao and Han
        (SciPy's ``adaptive``; identical to the standard ones for a
        two-dimensional search).  Default True (measured:
        ``docs/measured-choices.md``); False gives the standard
        coefficients 1, 2, 0.5, 0.5 of ``fminsearch``.
    parametrization : {"log", "weights"}
        Search over the log-weights with one weight held fixed (default),
        or over the weights themselves as ``fminsearch`` did in the
        dissertation (see the module docstring).
    forward_warm_start : {"observation", "previous", "none"}
        Initial guess of each forward solve: the observation itself
        (default), the last successful solution for the same observation,
        or none.  A failed solve is retried once from the other of the first
        two.  The default keeps the objective a function of the weights
        alone: on a nonconvex forward problem (the unicycle) a start from
        the previous candidate's solution makes the local minimum found, and
        so the objective, depend on the path of the search.
    forward_stall_iterations : None, "adaptive" or int
        When a forward solve that makes no progress is given up (and counted
        as failed, status ``"Stalled (no progress)"``): ``"adaptive"``
        (default) after ``max(200, 2 s)`` consecutive IPOPT iterations
        without progress, ``s`` the longest such run of this fit's successful
        solves so far, or once 50 consecutive iterates had an objective
        below ``-100 (1 + F)``, ``F`` the largest ``|objective|`` of those
        solves (a forward problem unbounded below; status ``"Objective below
        floor (unbounded below)"``); an int: after that many iterations without progress;
        None: only at IPOPT's ``max_iter``.  Collocation and indirect forward solves only.
    forward_options : dict, optional
        Passed to :func:`invoc.solve_forward` (``method``, ``intervals``,
        ``degree``, ``ipopt_options``...).
    fixed_index, warm_start
        Deprecated spellings of ``normalization_index`` and
        ``forward_warm_start``.

    Returns
    -------
    IOCResult
        ``weights`` (the best vertex), ``residual`` (its summed trajectory
        error), ``n_forward_solves``, ``n_failed_forward_solves``,
        ``n_iterations`` (Nelder-Mead iterations), ``history``: the initial
        guess (``iteration`` 0) and then one dict per iteration with
        ``iteration``, ``weights`` (best vertex, unscaled: weight
        ``normalization_index`` at its initial value), ``trajectory_error`` (its
        objective) and ``n_forward_solves`` (cumulative).  ``extra``
        holds ``evaluations`` (every candidate: ``weights``,
        ``trajectory_error``, ``inf`` when a forward solve failed, ``status``
        and the cumulative ``n_forward_solves``), ``failures`` and the SciPy
        message.  When the forward solves of every vertex of the initial
        simplex fail, the search stops there (Nelder-Mead cannot order a
        simplex of infinities): ``success`` False, ``message`` says so.

    Notes
    -----
    Each objective evaluation is ``M`` forward solves.  A forward solve that
    fails is retried once from the other initial guess; if that
    fails too, the candidate's objective is ``inf``: Nelder-Mead then treats
    it as the worst vertex and contracts away from it.  Every failed attempt
    is counted in ``n_failed_forward_solves`` (and every attempt in
    ``n_forward_solves``); the remaining observations' solves for a failed
    candidate are skipped.

    References
    ----------
    K. Mombaur, A. Truong, J.-P. Laumond, "From human to humanoid locomotion
    -- an inverse optimal control approach", Autonomous Robots 28(3), 2010.
    """
    start = time.perf_counter()
    obs, fwd = prepare(problem, observations, forward_options)
    k = problem.n_basis
    if k < 2:
        raise ValueError("Mombaur's method needs at least 2 basis functions (one is fixed "
                         "by the normalization)")
    if parametrization not in PARAMETRIZATIONS:
        raise ValueError(f"parametrization must be one of {PARAMETRIZATIONS}, got "
                         f"{parametrization!r}")
    fixed_index = check_index(renamed_option("fixed_index", fixed_index, "normalization_index",
                                             normalization_index, 0, "fit_mombaur"),
                              "normalization_index", k)
    forward_warm_start = renamed_option("warm_start", warm_start, "forward_warm_start",
                                        forward_warm_start, "observation", "fit_mombaur")
    default_tol = 1e-4 if tol is None else tol
    xatol = check_positive(default_tol if xatol is None else xatol, "xatol", allow_zero=True)
    fatol = check_positive(default_tol if fatol is None else fatol, "fatol", allow_zero=True)
    log_search = parametrization == "log"
    simplex_step = check_positive((0.5 if log_search else 0.05) if simplex_step is None
                                  else simplex_step, "simplex_step")
    normalization = check_normalization(normalization)
    dim = k - 1 if log_search else k
    max_iterations = check_int(200 * dim if max_iterations is None else max_iterations,
                               "max_iterations", 1)
    max_evaluations = check_int(200 * dim if max_evaluations is None
                                else max_evaluations, "max_evaluations", 1)
    c0 = initial_guess(problem, initial_weights, seed, positive=True)
    others = np.array([j for j in range(k) if j != fixed_index])
    c_fixed = float(c0[fixed_index])
    if log_search:
        theta0 = np.log(c0[others] / c_fixed)
        simplex = np.vstack([theta0, theta0 + simplex_step * np.eye(k - 1)])
    else:
        theta0 = c0.copy()
        simplex = fminsearch_simplex(c0, simplex_step)

    solves = ForwardSolves(problem, obs, fwd, warm_start=forward_warm_start,
                           stall=forward_stall_iterations)
    if problem.free_final_time:
        # Predictions end at their own optimal final time: compare in
        # normalized time (see _bilevel.on_observed_time).
        errors = [(lambda p, o=o: trajectory_error(on_observed_time(p, o), o)) for o in obs]
    else:
        errors = [TrajectoryErrorEvaluator(o) for o in obs]
    evaluations: list[dict] = []
    state = {"iteration": 0}

    def weights_of(theta: np.ndarray) -> np.ndarray:
        if not log_search:
            return np.array(theta, dtype=float)
        c = np.empty(k)
        c[fixed_index] = c_fixed
        with np.errstate(over="ignore"):
            c[others] = c_fixed * np.exp(theta)
        return c

    def objective(theta: np.ndarray) -> float:
        c = weights_of(theta)
        if not np.all(np.isfinite(c)) or (log_search and np.any(c == 0)) or not np.any(c):
            # exp over/underflow: not a weight vector a forward solve can take.
            evaluations.append({"weights": c, "trajectory_error": np.inf,
                                "status": "weights out of floating-point range or all zero",
                                "n_forward_solves": solves.n_solves})
            return np.inf
        preds = solves.solve_all(c, state["iteration"])
        if preds is None:
            value = np.inf
        else:
            value = float(sum(err(p) for err, p in zip(errors, preds)))
        evaluations.append({"weights": c, "trajectory_error": value,
                            "status": "ok" if preds is not None else "forward solve failed",
                            "n_forward_solves": solves.n_solves})
        if len(evaluations) == len(simplex) and not any(
                np.isfinite(e["trajectory_error"]) for e in evaluations):
            # Nelder-Mead cannot order a simplex of infinities: it would only
            # shrink it, spending every remaining evaluation on failing solves.
            raise _NoSearch(
                f"the forward solves of every vertex of the initial simplex failed "
                f"({solves.n_failed} failed solves, last status "
                f"{solves.failures[-1].status if solves.failures else 'n/a'}); no search "
                "is possible from these weights")
        return value

    history: list[dict] = []

    def callback(intermediate_result):
        state["iteration"] += 1
        history.append({"iteration": state["iteration"],
                        "weights": weights_of(np.asarray(intermediate_result.x)),
                        "trajectory_error": float(intermediate_result.fun),
                        "n_forward_solves": solves.n_solves})

    try:
        res = minimize(objective, theta0, method="Nelder-Mead", callback=callback,
                       options={"xatol": xatol, "fatol": fatol, "maxiter": max_iterations,
                                "maxfev": max_evaluations, "initial_simplex": simplex,
                                "adaptive": bool(adaptive)})
        no_search = None
    except _NoSearch as exc:
        # Reported like any other failed search (the result says why), not raised.
        no_search = str(exc)
        res = SimpleNamespace(x=theta0, fun=np.inf, nit=0, nfev=len(evaluations),
                              success=False, message=no_search)
    c_best = weights_of(np.asarray(res.x))
    best = float(res.fun)
    # SciPy counts the iteration in which it stops without calling back.
    while state["iteration"] < res.nit:
        callback(res)
    # history[0]: the initial guess, the first point Nelder-Mead evaluates.
    history.insert(0, {"iteration": 0, "weights": c0.copy(),
                       "trajectory_error": evaluations[0]["trajectory_error"],
                       "n_forward_solves": evaluations[0]["n_forward_solves"]})
    if no_search is not None:
        raw, success, message = c0, False, no_search
    elif not np.isfinite(best):
        raw = c0
        success = False
        message = ("every candidate's forward solve failed: "
                   f"{solves.n_failed} failures, last status "
                   f"{solves.failures[-1].status if solves.failures else 'n/a'}")
    else:
        raw = c_best
        success = bool(res.success)
        message = (f"Nelder-Mead: {res.message}" if success else
                   f"Nelder-Mead stopped before its tolerances were met: {res.message}")
    return bilevel_result(
        "mombaur", problem, raw, solves, start, success=success, message=message,
        residual=best, residual_measure="trajectory_error", history=history,
        progress="trajectory_error", n_iterations=res.nit, normalization=normalization,
        normalization_index=fixed_index,
        options={"initial_weights": c0, "seed": seed if not isinstance(seed, np.random.Generator)
                 else "Generator", "normalization_index": fixed_index, "xatol": xatol,
                 "fatol": fatol, "max_iterations": max_iterations,
                 "max_evaluations": max_evaluations, "simplex_step": simplex_step,
                 "adaptive": bool(adaptive), "parametrization": parametrization,
                 "initial_simplex": simplex, "forward_warm_start": forward_warm_start,
                 "forward_stall_iterations": forward_stall_iterations, "forward_options": fwd,
                 "normalization": normalization},
        extra={"evaluations": evaluations, "scipy_message": str(res.message),
               "n_evaluations": int(res.nfev)})
