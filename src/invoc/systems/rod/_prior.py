"""The three prior methods of section 2.1 for the rod, forward problems solved by shooting.

Each forward problem is the rod with candidate stiffnesses held at the
observation's own end placement ``b = q(1)``: Newton shooting
(:func:`~invoc.systems.rod.shoot`) from the initial costate that best
explains the observation for those stiffnesses (the residual method's
costate, :func:`~invoc.systems.rod._ioc.costate_for`), or, if that fails,
from the last solution for the same observation.  The three methods are
those of :mod:`invoc.ioc.mombaur`, :mod:`invoc.ioc.abbeel` and
:mod:`invoc.ioc.ratliff` with the rod's features ``integral u_i^2 ds`` and
its trajectory error ``integral |R - R*|_F^2 + |p - p*|^2 + |u - u*|^2 ds``
(the ambient coordinates of the 12-entry state, as the chapter-2 metric).

Maximum margin planning's loss-augmented problem subtracts
``w_L integral |u - u*(s)|^2 ds`` from the energy: still left-invariant, so
the Lie-Poisson equations hold with ``u = (m - 2 w_L u*) / (c - 2 w_L)``
(a rod of stiffness ``c - 2 w_L`` with a preferred curvature); its
stiffnesses are kept above ``2 w_L`` by the projection.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.optimize import minimize

from ...errors import ForwardSolveError
from ...ioc._bilevel import as_rng
from ...ioc.result import IOCResult
from ._ioc import as_observations, costate_for
from ._observe import RodObservation
from ._shape import is_stable, shoot, solve_shape

__all__ = ["RodForward", "fit_mombaur", "fit_abbeel", "fit_ratliff", "trajectory_error",
           "feature_error", "predict"]


def features(shape) -> np.ndarray:
    """``integral (u1^2, u2^2, u3^2) ds`` (trapezoid on the samples)."""
    return np.trapezoid(np.asarray(shape.u) ** 2, np.asarray(shape.s), axis=0)


def trajectory_error(pred, obs: RodObservation) -> float:
    """``integral |R - R*|_F^2 + |p - p*|^2 + |u - u*|^2 ds`` on the observation's samples."""
    d = (np.sum((pred.R - obs.R) ** 2, axis=(1, 2)) + np.sum((pred.p - obs.p) ** 2, axis=1)
         + np.sum((pred.u - obs.u) ** 2, axis=1))
    return float(np.trapezoid(d, obs.s))


def feature_error(pred, obs: RodObservation) -> float:
    """``|mu_pred - mu_obs|^2`` of the feature vectors."""
    return float(np.sum((features(pred) - features(obs)) ** 2))


class RodForward:
    """Counted shooting solves from each observation's placement.

    Two counts, because a forward problem may take two shooting runs:

    ``n_solves``
        Forward problems posed: one per candidate stiffness and
        observation (what the dissertation's tables count, and what
        Mombaur's evaluation cap bounds: at most ``max_evaluations``
        times the number of observations).
    ``n_shooting_runs``
        Newton shooting runs: the start from the residual method's
        costate for the candidate and, when that fails, the retry from the
        last solution for the same observation.

    ``failures`` records each failed run; ``n_failed`` counts the forward
    problems that no run solved.
    """

    def __init__(self, observations: list[RodObservation], steps: int):
        self.obs, self.steps = observations, steps
        self.last = [None] * len(observations)
        self.n_solves = 0
        self.n_shooting_runs = 0
        self.n_failed = 0
        self.failures: list[dict] = []

    def solve(self, c, i: int, u_offset=None, c_model=None):
        """The equilibrium for stiffnesses ``c`` at observation i's placement, or None."""
        o = self.obs[i]
        self.n_solves += 1
        starts = [costate_for(o, c if c_model is None else c_model)]
        if self.last[i] is not None:
            starts.append(self.last[i])
        for a0 in starts:
            self.n_shooting_runs += 1
            try:
                a, _, _ = shoot(c, o.b, a0, tol=1e-10, max_iterations=15, steps=self.steps,
                                u_offset=u_offset)
                shape = solve_shape(c, a, o.s, steps=self.steps, u_offset=u_offset)
            except (ValueError, ForwardSolveError) as exc:
                self.failures.append({"observation": i, "weights": np.array(c), "status": str(exc)})
                continue
            self.last[i] = a
            return shape
        self.n_failed += 1
        return None

    def solve_all(self, c):
        out = []
        for i in range(len(self.obs)):
            sh = self.solve(c, i)
            if sh is None:
                return None
            out.append(sh)
        return out


def predict(c, obs: RodObservation, *, steps: int = 1000, check_stability: bool = True):
    """The shape the stiffnesses ``c`` predict at ``obs``'s end placement, at ``obs.s``.

    Shooting from the residual method's costate for ``c``; with
    ``check_stability`` the solution is also tested (an unstable equilibrium
    is not what the rod would show).  Returns ``(shape, stable)``.
    """
    a0 = costate_for(obs, c)
    a, _, _ = shoot(c, obs.b, a0, tol=1e-10, steps=steps)
    shape = solve_shape(c, a, obs.s, steps=steps, jacobi=check_stability)
    return shape, (is_stable(shape) if check_stability else None)


def _result(method, c, t0, fwd, normalization_index, history, success, message, extra):
    c = np.asarray(c, float)
    w = c / c[normalization_index]
    return IOCResult(weights=w, method=method, success=success, message=message,
                     normalization=f"c[{normalization_index}] = 1",
                     n_forward_solves=fwd.n_solves, n_failed_forward_solves=fwd.n_failed,
                     n_iterations=len(history), history=history,
                     elapsed=time.perf_counter() - t0, basis_names=("u1^2", "u2^2", "u3^2"),
                     extra=dict(extra, failures=fwd.failures,
                                n_shooting_runs=fwd.n_shooting_runs))


def fit_mombaur(problem, observations, *, initial_weights=None, seed=0,
                normalization_index: int = 1, xatol: float = 1e-4, fatol: float = 1e-4,
                max_evaluations: int = 400, simplex_step: float = 0.5) -> IOCResult:
    """Nelder-Mead on the summed trajectory error (Mombaur et al.), shooting per evaluation.

    The searched weights are ``c_j = c_fixed exp(theta_j)`` for the two free
    stiffnesses (positive); termination as :func:`invoc.ioc.mombaur.fit_mombaur`.
    ``max_evaluations`` caps the Nelder-Mead evaluations (SciPy never
    exceeds it), each one forward problem per observation, so
    ``n_forward_solves <= max_evaluations * len(observations)``; the
    shooting runs (with the retries of :class:`RodForward`) are
    ``extra["n_shooting_runs"]``.
    """
    t0 = time.perf_counter()
    obs = as_observations(observations, method="mombaur")
    fwd = RodForward(obs, problem.steps)
    c0 = (problem.check_weights(initial_weights, "initial_weights") if initial_weights is not None
          else as_rng(seed).uniform(0.1, 1.0, 3))
    others = [j for j in range(3) if j != normalization_index]
    cf = float(c0[normalization_index])
    history: list[dict] = []

    def weights_of(theta):
        c = np.empty(3)
        c[normalization_index] = cf
        c[others] = cf * np.exp(np.clip(theta, -30, 30))
        return c

    def objective(theta):
        c = weights_of(theta)
        preds = fwd.solve_all(c)
        val = np.inf if preds is None else sum(trajectory_error(p, o) for p, o in zip(preds, obs))
        history.append({"weights": c, "trajectory_error": val, "n_forward_solves": fwd.n_solves})
        return val

    theta0 = np.log(c0[others] / cf)
    simplex = np.vstack([theta0, theta0 + simplex_step * np.eye(2)])
    res = minimize(objective, theta0, method="Nelder-Mead",
                   options={"xatol": xatol, "fatol": fatol, "maxfev": max_evaluations,
                            "initial_simplex": simplex})
    return _result("mombaur", weights_of(res.x), t0, fwd, normalization_index, history,
                   bool(res.success) and np.isfinite(res.fun), f"Nelder-Mead: {res.message}",
                   {"trajectory_error": float(res.fun)})


def fit_abbeel(problem, observations, *, initial_weights=None, seed=0,
               normalization_index: int = 1, margin_tol: float = 1e-4,
               max_iterations: int = 100, solver_options: dict | None = None) -> IOCResult:
    """Max-margin feature matching (Abbeel and Ng), shooting per candidate.

    As :func:`invoc.ioc.abbeel.fit_abbeel` (cone program (2.6) by cvxpy,
    ``c >= 0``, margin relative to ``|mu*|``); returns the candidate whose
    feature vector is closest to the observed one.
    """
    from ...ioc.abbeel import max_margin
    t0 = time.perf_counter()
    obs = as_observations(observations, method="abbeel")
    fwd = RodForward(obs, problem.steps)
    mu_star = np.mean([features(o) for o in obs], axis=0)
    c = (problem.check_weights(initial_weights, "initial_weights") if initial_weights is not None
         else as_rng(seed).uniform(0.1, 1.0, 3))
    cands, mus, history = [], [], []
    message, success = "iteration cap reached", False
    for it in range(max_iterations):
        preds = fwd.solve_all(np.maximum(c, 1e-6))
        if preds is None:
            message = "a forward solve failed for the max-margin weights"
            break
        mu = np.mean([features(p) for p in preds], axis=0)
        cands.append(np.maximum(c, 1e-6))
        mus.append(mu)
        c_new, margin, status = max_margin(mu_star, np.array(mus), True, solver_options or {})
        history.append({"iteration": it, "weights": cands[-1], "margin": margin,
                        "n_forward_solves": fwd.n_solves})
        if not np.all(np.isfinite(c_new)):
            message = f"cone program: {status}"
            break
        if margin <= margin_tol * np.linalg.norm(mu_star):
            message, success = "margin below tolerance", True
            break
        c = c_new
    if not cands:
        return _result("abbeel", np.ones(3), t0, fwd, normalization_index, history, False,
                       message, {})
    best = int(np.argmin([np.sum((m - mu_star) ** 2) for m in mus]))
    return _result("abbeel", cands[best], t0, fwd, normalization_index, history, success,
                   message, {"candidates": cands, "feature_vectors": mus})


def fit_ratliff(problem, observations, *, initial_weights=None, seed=0,
                normalization_index: int = 1, regularization: float = 1e-3,
                step_size: float = 0.5, max_iterations: int = 50, tol: float = 1e-4,
                loss_weight: float = 0.02) -> IOCResult:
    """Maximum margin planning (Ratliff et al.), loss-augmented shooting per iteration.

    Subgradient steps ``c <- P(c - alpha_j (lambda c + mu* - mu_aug))`` with
    ``alpha_j = step_size / j`` and ``P`` the projection onto
    ``{c >= 4 w_L, |c| = 1}`` (clip, scale); stops when the weights move less
    than ``tol``.  ``mu_aug`` is the feature vector of the loss-augmented
    rod (module docstring) at each observation's placement.
    """
    t0 = time.perf_counter()
    obs = as_observations(observations, method="ratliff")
    fwd = RodForward(obs, problem.steps)
    mu_star = np.mean([features(o) for o in obs], axis=0)
    wl = float(loss_weight)
    floor = 4.0 * wl
    u_star = [make_interp_spline(o.s, o.u, k=3, axis=0) for o in obs]

    def project(c):
        c = np.maximum(c, floor)
        for _ in range(5):           # clip and scale until both constraints hold
            c = np.maximum(c / np.linalg.norm(c), floor)
        return c / np.linalg.norm(c)

    c = project(problem.check_weights(initial_weights, "initial_weights")
                if initial_weights is not None else as_rng(seed).uniform(0.1, 1.0, 3))
    history, success, message = [], False, "iteration cap reached"
    for it in range(1, max_iterations + 1):
        ceff = c - 2 * wl
        mus = []
        for i in range(len(obs)):
            sp = u_star[i]
            sh = fwd.solve(ceff, i, u_offset=lambda s, sp=sp: -2 * wl * sp(s) / ceff, c_model=c)
            if sh is None:
                break
            mus.append(features(sh))
        if len(mus) < len(obs):
            message = "a loss-augmented forward solve failed"
            break
        g = regularization * c + mu_star - np.mean(mus, axis=0)
        c_new = project(c - step_size / it * g / max(np.linalg.norm(mu_star), 1e-300))
        history.append({"iteration": it, "weights": c_new, "n_forward_solves": fwd.n_solves})
        moved = np.linalg.norm(c_new - c)
        c = c_new
        if moved < tol:
            success, message = True, "weights converged"
            break
    return _result("ratliff", c, t0, fwd, normalization_index, history, success, message, {})
