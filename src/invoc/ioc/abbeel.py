"""The max-margin method of Abbeel and Ng (section 2.1.2, fig. 2.2).

Apprenticeship learning via inverse reinforcement learning, adapted to
deterministic continuous time: the *feature vector*
``mu = integral phi(t, x, u) dt`` (eq. 2.5) takes the place of the feature
expectations.  Starting from the forward solution for initial weights
``c^(0)``, each iteration solves the max-margin problem (2.6)

.. math::

    \\max_{c, m}\\; m \\quad \\text{s.t.}\\quad
    c^T \\mu^* \\le c^T \\mu^{(j)} - m \\;\\; (j = 0, \\dots, i-1),\\quad
    \\|c\\|_2 \\le 1,\\quad c \\ge 0,

a second-order cone program solved by cvxpy with Clarabel, stops when the
margin ``m^(i)`` falls to ``tol``, and otherwise solves the forward
problem with ``c^(i)`` to add ``mu^(i)`` to the set.  (Figure 2.2 writes the
forward solve with ``c^(i)`` where the new weights ``c^(i+1)`` are meant.)

Deviations from the original, all forced by the setting:

* ``c >= 0`` (option ``nonnegative``, default True): without it the max
  margin direction generally has negative components, which make the
  forward problem with a nonnegative basis (``x_i^2``, ``u_j^2``) unbounded.
* No weight below ``weight_floor`` (default 1e-2) times the largest, with
  ``c >= 0``: the cone program's optimum sits on a face of the cone, often
  with a zero weight on an input's ``u_j^2``; that forward problem has no
  minimizer (the optimal input is an impulse), so its solve fails and the
  method could not go on.
* Several observations: the observed feature vectors are averaged, and so
  are the forward feature vectors of each candidate over the observations'
  boundary conditions, as the original does for feature expectations.
* The mixture of policies has no deterministic counterpart, so the method
  returns the candidate whose feature vector is closest to the observed one,
  plus the whole set in ``extra``.

The projection variant of the same paper (``variant="projection"``) replaces
the cone program by the orthogonal projection of ``mu*`` onto the line
through the previous projection ``mu_bar`` and the newest feature vector
(eq. 2.8); its weights are ``c = mu_bar - mu*`` (projected onto ``c >= 0``
and scaled to unit norm) and its margin is ``||mu* - mu_bar||``.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import IOCSolveError
from .._validate import check_index, check_int, check_positive, renamed_option
from ._bilevel import (ForwardSolves, bilevel_result, check_normalization, check_stall,
                       initial_guess, prepare)
from .result import IOCResult

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["fit_abbeel"]

VARIANTS = ("max_margin", "projection")

#: Default ``weight_floor`` of :func:`fit_abbeel` with ``nonnegative=True``.
WEIGHT_FLOOR = 1e-2


def max_margin(mu_star: np.ndarray, mus: np.ndarray, nonnegative: bool,
               solver_options: dict, weight_floor: float = 0.0
               ) -> tuple[np.ndarray, float, str]:
    """Solve the max-margin problem (2.6) for the candidates' feature vectors so far.

    ``mu_star: (k,)`` the observed feature vector, ``mus: (J, k)`` the
    candidates'; ``solver_options`` go to ``cvxpy.Problem.solve`` (default
    Clarabel); with ``nonnegative``, ``weight_floor`` adds
    ``min c >= weight_floor * max c``.  Returns the weights ``(k,)`` (unit
    norm, clipped to ``c >= 0`` and the floor with ``nonnegative``), the
    margin and the solver status; NaN weights and margin when the cone
    program fails.
    """
    import cvxpy as cp

    k = mu_star.shape[0]
    c = cp.Variable(k)
    m = cp.Variable()
    cons = [(mus - mu_star[None, :]) @ c >= m, cp.norm(c, 2) <= 1]
    if nonnegative:
        cons.append(c >= 0)
        if weight_floor > 0:
            # min c >= floor * max c, linear through the bound t on the largest weight.
            t = cp.Variable()
            cons += [c <= t, c >= weight_floor * t]
    prob = cp.Problem(cp.Maximize(m), cons)
    opts = {"solver": cp.CLARABEL}
    opts.update(solver_options)
    try:
        with warnings.catch_warnings():
            # "Solution may be inaccurate": reported through the status instead.
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(**opts)
    except cp.error.SolverError as exc:
        return np.full(k, np.nan), np.nan, f"solver error: {exc}"
    status = str(prob.status)
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or c.value is None:
        return np.full(k, np.nan), np.nan, status
    cv = np.asarray(c.value, dtype=float)
    if nonnegative:
        # Interior-point solutions sit a hair inside the cone; a weight of
        # -1e-10 must not reach the forward problem.
        cv = np.maximum(cv, weight_floor * np.max(cv))
    # With a positive margin the optimum lies on ||c|| = 1; the solver stops
    # a hair inside, and the forward problem only sees the direction.
    norm = np.linalg.norm(cv)
    if norm > 0:
        cv = cv / norm
    return cv, float(m.value), status


def fit_abbeel(problem: "OptimalControlProblem", observations, *,
               variant: str = "max_margin", initial_weights=None, seed=0,
               tol: float = 1e-4, relative_margin: bool = True,
               max_iterations: int = 100, nonnegative: bool = True,
               weight_floor: float | None = None,
               forward_warm_start: str = "observation",
               forward_stall_iterations: "int | str | None" = "adaptive",
               forward_options: dict | None = None,
               solver_options: dict | None = None, normalization: str = "first",
               normalization_index: int = 0, margin_tol: float | None = None,
               warm_start: str | None = None) -> IOCResult:
    """Learn weights by the max-margin (or projection) method of Abbeel and Ng.

    Parameters
    ----------
    problem : OptimalControlProblem
    observations : Trajectory or list of Trajectory
        Their feature vectors are averaged into ``mu*``.
    variant : {"max_margin", "projection"}
        The cone program (2.6) (default) or the projection method.
    initial_weights : array_like, shape (k,), optional
        Nonnegative, not all zero.  Default: uniform random on [0.1, 1] from
        ``seed``.
    seed : int or numpy.random.Generator
        Seed of the random initial weights.  Default 0.
    tol : float
        The termination threshold epsilon: stop when the margin
        ``m^(i) <= tol`` (times ``||mu*||`` when ``relative_margin``).
        Default 1e-4 (measured: ``docs/measured-choices.md``).
    relative_margin : bool
        Measure the margin relative to ``||mu*||`` (default True), so that
        the rule does not depend on the scale of the basis functions.
    max_iterations : int
        Cap on iterations (cone programs).  Default 100.
    nonnegative : bool
        Constrain ``c >= 0`` (default True; see the module notes).
    weight_floor : float, optional
        With ``nonnegative``, also constrain every weight to at least
        ``weight_floor`` times the largest (``min c >= weight_floor * max c``,
        linear constraints in (2.6)); in ``[0, 1)``.  Default 1e-2 with
        ``nonnegative``, 0 without (a floor needs ``nonnegative=True``).
        Without a floor the cone program's weights can put zero weight on an
        input, whose forward problem then has no minimizer (the optimal input
        is an impulse: its ``integral u_j^2`` grows with the mesh), so that
        solve fails and the method stops; 1e-2 was chosen by measurement
        (``docs/measured-choices.md``).  Where a true weight is below the
        floor it costs at most ``weight_floor**2`` per weight in parameter
        error.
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
        Passed to :func:`invoc.solve_forward`.
    solver_options : dict, optional
        Passed to ``cvxpy.Problem.solve`` (e.g. ``{"solver": "SCS"}``);
        default Clarabel with its default tolerances.
    normalization : {"first", "unit"}
        Scaling of the returned weights (``"first"`` falls back to
        ``"unit"`` when the chosen weights have a zero first weight; the
        result's ``normalization`` says which was applied).
    normalization_index : int
        The weight set to 1 by ``normalization="first"``.  Default 0.
    margin_tol, warm_start
        Deprecated spellings of ``tol`` and ``forward_warm_start``.

    Returns
    -------
    IOCResult
        ``weights``: the candidate whose (averaged) forward feature vector is
        closest to ``mu*``; ``residual``: that candidate's
        ``||mu - mu*||^2``; ``history``: one dict per iteration with
        ``iteration``, ``weights`` (``c^(i)``, unit norm), ``margin``
        (``m^(i)``, ``nan`` for the initial guess), ``feature_error``
        (``||mu^(i) - mu*||^2`` of its forward solution, ``nan`` when the
        solve failed or was not needed) and ``n_forward_solves``
        (cumulative).  ``extra`` has ``candidate_weights`` (every ``c^(i)``
        with a forward solution, unit norm), ``feature_vectors``,
        ``observed_feature_vector``, ``selected`` (index of the returned
        candidate), ``margins``, ``epsilon`` (the threshold applied),
        ``cone_program_status`` (Clarabel's status per iteration, e.g.
        ``"optimal_inaccurate"``) and ``failures``.

    Raises
    ------
    IOCSolveError
        The forward solve for the initial weights failed, so there is no
        feature vector to start from.

    Notes
    -----
    A forward solve for ``c^(i)`` that fails is retried once from the
    other initial guess (see ``forward_warm_start``; both count as forward solves).  If that
    fails too, the candidate is skipped: it adds no constraint to (2.6).
    Since the next cone program would then return the same weights, the
    method stops there (``success=False``) and returns the best candidate so
    far.

    References
    ----------
    P. Abbeel, A. Y. Ng, "Apprenticeship learning via inverse reinforcement
    learning", ICML 2004.
    """
    start = time.perf_counter()
    obs, fwd = prepare(problem, observations, forward_options)
    args = _check_arguments(problem, variant, tol, margin_tol, forward_warm_start, warm_start,
                            normalization_index, max_iterations, normalization, solver_options)
    args.forward_stall_iterations = check_stall(forward_stall_iterations)
    args.weight_floor = _check_floor(weight_floor, nonnegative)
    c0 = initial_guess(problem, initial_weights, seed, positive=False)
    c0 = c0 / np.linalg.norm(c0)
    search = _Search.start(problem, obs, fwd, c0, args, relative_margin)
    _iterate(search, args, nonnegative)
    return _build_result(problem, search, args, start, c0, seed, relative_margin, nonnegative,
                         fwd)


# ---------------------------------------------------------------------------
# The stages of fit_abbeel: check the arguments, start, iterate, build the result
# ---------------------------------------------------------------------------

@dataclass
class _Arguments:
    """The options of :func:`fit_abbeel`, checked, deprecated spellings resolved."""

    variant: str
    tol: float
    forward_warm_start: str
    normalization_index: int
    max_iterations: int
    normalization: str
    solver_options: dict
    forward_stall_iterations: "int | str | None" = "adaptive"
    weight_floor: float = 0.0


def _check_floor(weight_floor, nonnegative: bool) -> float:
    """The floor applied: the default with ``nonnegative``, none without."""
    if weight_floor is None:
        return WEIGHT_FLOOR if nonnegative else 0.0
    weight_floor = check_positive(weight_floor, "weight_floor", allow_zero=True)
    if weight_floor > 0 and not nonnegative:
        raise ValueError("weight_floor bounds the weights away from zero from above c >= 0; "
                         "it needs nonnegative=True")
    if weight_floor >= 1:
        raise ValueError(f"weight_floor must be below 1 (a fraction of the largest weight), "
                         f"got {weight_floor}")
    return float(weight_floor)


def _check_arguments(problem, variant, tol, margin_tol, forward_warm_start, warm_start,
                     normalization_index, max_iterations, normalization,
                     solver_options) -> _Arguments:
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    tol = check_positive(renamed_option("margin_tol", margin_tol, "tol", tol, 1e-4,
                                        "fit_abbeel"), "tol", allow_zero=True)
    forward_warm_start = renamed_option("warm_start", warm_start, "forward_warm_start",
                                        forward_warm_start, "observation", "fit_abbeel")
    normalization_index = check_index(normalization_index, "normalization_index",
                                      problem.n_basis)
    max_iterations = check_int(max_iterations, "max_iterations", 1)
    normalization = check_normalization(normalization)
    if solver_options is not None and not isinstance(solver_options, dict):
        raise ValueError("solver_options must be a dict of cvxpy solve() arguments")
    return _Arguments(variant, tol, forward_warm_start, normalization_index, max_iterations,
                      normalization, dict(solver_options or {}))


@dataclass
class _Search:
    """The state of the search: candidates, their feature vectors, the record."""

    problem: object
    mu_star: np.ndarray          # (k,) the observations' averaged feature vector
    eps: float                   # the margin threshold applied
    solves: ForwardSolves
    cands: list                  # c^(i) with a forward solution, unit norm
    mus: list                    # their averaged feature vectors
    history: list
    mu_bar: np.ndarray           # the projection variant's current projection
    margins: list = field(default_factory=list)
    statuses: list = field(default_factory=list)
    success: bool = False
    message: str = ""
    iteration: int = 0

    @classmethod
    def start(cls, problem, obs, fwd, c0, args: _Arguments, relative_margin) -> "_Search":
        """``mu*``, the threshold, and the forward solution for ``c0``."""
        mu_star = np.mean([o.feature_vector(problem) for o in obs], axis=0)
        scale = float(np.linalg.norm(mu_star)) if relative_margin else 1.0
        if scale == 0.0:
            raise ValueError("the observations' feature vector is zero; use "
                             "relative_margin=False")
        solves = ForwardSolves(problem, obs, fwd, warm_start=args.forward_warm_start,
                               stall=args.forward_stall_iterations)
        search = cls(problem, mu_star, args.tol * scale, solves, [], [], [], None)
        mu0 = search.features(c0, 0)
        if mu0 is None:
            raise IOCSolveError(f"the forward solve for the initial weights {c0} failed: "
                                f"{solves.failures[-1].status}")
        search.cands, search.mus = [c0], [mu0]
        search.history = [{"iteration": 0, "weights": c0, "margin": np.nan,
                           "feature_error": float(np.sum((mu0 - mu_star) ** 2)),
                           "n_forward_solves": solves.n_solves}]
        search.mu_bar = mu0.copy()
        search.message = f"reached max_iterations={args.max_iterations}"
        return search

    def features(self, c, iteration):
        """The forward feature vector of ``c`` averaged over the observations (None: failed)."""
        trajs = self.solves.solve_all(c, iteration)
        if trajs is None:
            return None
        return np.mean([tr.feature_vector(self.problem) for tr in trajs], axis=0)


def _iterate(search: _Search, args: _Arguments, nonnegative: bool) -> None:
    """Cone programs (or projections) and forward solves until the margin is small."""
    mu_star, solves = search.mu_star, search.solves
    for iteration in range(1, args.max_iterations + 1):
        search.iteration = iteration
        if args.variant == "max_margin":
            c, margin, status = max_margin(mu_star, np.asarray(search.mus), nonnegative,
                                           args.solver_options, args.weight_floor)
            if not np.isfinite(margin):
                search.message = f"the max-margin cone program failed: status {status!r}"
                search.history.append({"iteration": iteration, "weights": c,
                                       "margin": np.nan, "feature_error": np.nan,
                                       "n_forward_solves": solves.n_solves})
                break
        else:
            margin = float(np.linalg.norm(mu_star - search.mu_bar))
            c = search.mu_bar - mu_star
            if nonnegative:
                c = np.maximum(c, 0.0)
                if np.any(c > 0):
                    c = np.maximum(c, args.weight_floor * np.max(c))
            norm = np.linalg.norm(c)
            c = c / norm if norm > 0 else c
        search.margins.append(margin)
        rec = {"iteration": iteration, "weights": c, "margin": margin,
               "feature_error": np.nan, "n_forward_solves": solves.n_solves}
        if args.variant == "max_margin":
            search.statuses.append(status)
        search.history.append(rec)
        if margin <= search.eps:
            search.success = True
            search.message = (f"margin {margin:.3g} <= epsilon {search.eps:.3g} after "
                              f"{iteration} iterations")
            break
        if not np.any(c > 0) or np.linalg.norm(c) < 1e-12:
            # The projection variant with c >= 0: mu_bar - mu* has no positive
            # component, so no admissible cost pushes the features toward mu*.
            search.message = ("no nonnegative weights separate the observation from the "
                              f"candidates (margin {margin:.3g}); stopped")
            break
        mu = search.features(c, iteration)
        rec["n_forward_solves"] = solves.n_solves
        if mu is None:
            search.message = (f"the forward solve for c^({iteration}) failed "
                              f"({solves.failures[-1].status}); stopped, since the next cone "
                              "program would return the same weights")
            break
        rec["feature_error"] = float(np.sum((mu - mu_star) ** 2))
        search.cands.append(c)
        search.mus.append(mu)
        if args.variant == "projection":
            d = mu - search.mu_bar
            dd = float(d @ d)
            if dd > 0:
                # Eq. (2.8), with the step clipped to [0, 1] so mu_bar stays
                # in the convex hull of the feature vectors.
                step = float(np.clip(d @ (mu_star - search.mu_bar) / dd, 0.0, 1.0))
                search.mu_bar = search.mu_bar + step * d


def _build_result(problem, search: _Search, args: _Arguments, start, c0, seed,
                  relative_margin, nonnegative, fwd) -> IOCResult:
    """The candidate whose feature vector is closest to ``mu*``, with the record."""
    mus_arr = np.asarray(search.mus)
    dist = np.sum((mus_arr - search.mu_star[None, :]) ** 2, axis=1)
    best = int(np.argmin(dist))
    return bilevel_result(
        "abbeel", problem, search.cands[best], search.solves, start, success=search.success,
        message=search.message, residual=float(dist[best]), residual_measure="feature_error",
        history=search.history, progress="margin", n_iterations=search.iteration,
        normalization=args.normalization, normalization_index=args.normalization_index,
        options={"variant": args.variant, "initial_weights": c0, "seed": seed
                 if not isinstance(seed, np.random.Generator) else "Generator",
                 "tol": args.tol, "relative_margin": relative_margin,
                 "max_iterations": args.max_iterations, "nonnegative": nonnegative,
                 "weight_floor": args.weight_floor,
                 "forward_warm_start": args.forward_warm_start,
                 "forward_stall_iterations": args.forward_stall_iterations,
                 "forward_options": fwd,
                 "solver_options": args.solver_options, "normalization": args.normalization},
        extra={"candidate_weights": np.asarray(search.cands), "feature_vectors": mus_arr,
               "observed_feature_vector": search.mu_star, "selected": best,
               "margins": np.asarray(search.margins), "epsilon": search.eps,
               "cone_program_status": search.statuses})

