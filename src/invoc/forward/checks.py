"""The post-solve check of every forward solve: do the dynamics hold between the nodes?

A solver reports convergence on its own discrete problem: collocation
imposes ``xdot = f`` only at the Radau points, ``solve_bvp`` at its mesh
nodes and midpoints, the Riccati method integrates to its own tolerances.
A converged discrete problem can still describe a trajectory that does not
satisfy the dynamics (a mesh far too coarse for a fast transient, e.g.
``xdot = exp(x) + u`` from ``x0 = 5``).  :func:`dynamics_defect` measures
that independently of the solver, in the integral form of the dynamics:
on every piece ``[t_k, t_k+1]`` between consecutive nodes of the returned
trajectory, ``d_k = x(t_k+1) - x(t_k) - integral f(t, x(t), u(t)) dt`` with
the integral taken by 4-point Gauss-Legendre quadrature at points where no
solver imposed anything.  The defect is ``max_j sum_k |d_kj| / (1 + max_t
|x_j|)``: a bound on how far the states drift from a solution of the
dynamics driven by the trajectory's own input, relative to each state's
size.  :func:`check_dynamics` turns a defect above the tolerance into a
failed solve.

The evaluation is one vectorized call of the problem's mapped dynamics and
of the trajectory's piecewise polynomials (``4 (N - 1)`` points), a small
fraction of the solve itself (``benchmarks/bench_forward.py`` prints the
ratio).
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np

from ..errors import ForwardSolveError
from ..trajectory import gauss_legendre_nodes

__all__ = ["DYNAMICS_TOL", "dynamics_defect", "check_dynamics"]

#: Default tolerance of :func:`check_dynamics`: the states may drift from a
#: solution of their dynamics by 6% of their size.  It is a guard against
#: wrong solutions reported as converged, not an accuracy target (that is
#: ``refine=True`` with ``refine_tol``).  Measured: the default collocation
#: mesh gives 1e-8 or less on the problems of chapter 2; candidate weights of
#: the bi-level methods with a nearly free input (an almost impulsive optimal
#: input at ``t0``) gave up to 0.054 with the cost still right to 1e-5, and
#: some gave 0.17 to 0.86 (states visibly off); the unresolved ``exp(x)``
#: transient of the module docstring gives 0.096 from ``x0 = 5`` and 1e21
#: from ``x0 = 50``.
DYNAMICS_TOL = 6e-2

_POINTS = 4


@lru_cache(maxsize=32)
def _nodes_between(t_bytes: bytes, points: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`gauss_legendre_nodes` of the float64 times in ``t_bytes`` (read-only):
    the trajectories of a solver's repeated solves share their times."""
    nodes, weights = gauss_legendre_nodes(np.frombuffer(t_bytes, dtype=np.float64), points)
    nodes.setflags(write=False)
    weights.setflags(write=False)
    return nodes, weights


def dynamics_defect(problem, traj) -> tuple[float, float]:
    """Relative dynamics defect of ``traj`` and the time where it is largest.

    Parameters
    ----------
    problem : OptimalControlProblem
    traj : Trajectory
        A trajectory with state and input interpolants, on the pieces
        between its samples ``traj.t`` (for collocation: between nodes).

    Returns
    -------
    defect : float
        ``max_j sum_k |x_j(t_k+1) - x_j(t_k) - integral_k f_j dt| / (1 + max |x_j|)``
        (see the module docstring); ``inf`` where the trajectory or the
        dynamics along it are not finite.
    t_worst : float
        The midpoint of the piece with the largest defect.
    """
    t = traj.t
    nodes, weights = _nodes_between(t.tobytes(), _POINTS)
    f = problem.eval_dynamics(nodes, traj.state_at(nodes), traj.input_at(nodes))
    with np.errstate(invalid="ignore", over="ignore"):
        integral = (weights[:, None] * f).reshape(t.shape[0] - 1, _POINTS, -1).sum(axis=1)
        piece = np.abs(np.diff(traj.x, axis=0) - integral)        # (N - 1, n)
        scale = 1.0 + np.max(np.abs(traj.x), axis=0)
        rel = piece / scale[None, :]
        total = rel.sum(axis=0)
    mid = 0.5 * (t[:-1] + t[1:])
    if not np.all(np.isfinite(total)):
        bad = ~np.all(np.isfinite(rel), axis=1)
        return float("inf"), float(mid[int(np.argmax(bad))] if bad.any() else t[0])
    j = int(np.argmax(total))
    return float(total[j]), float(mid[int(np.argmax(rel[:, j]))])


def check_dynamics(problem, traj, tol: float, raise_on_failure: bool, what: str = "between "
                   "the nodes"):
    """Record the dynamics defect in ``traj.stats`` and fail the solve above ``tol``.

    Returns ``traj`` with ``stats.extra["dynamics_defect"]`` (and
    ``"dynamics_tol"``); when the defect exceeds ``tol`` its ``stats.success``
    is False with the reason in ``stats.status``, and
    :class:`~invoc.errors.ForwardSolveError` is raised if ``raise_on_failure``.
    """
    s = traj.stats
    defect, t_max = dynamics_defect(problem, traj)
    extra = dict(s.extra, dynamics_defect=defect, dynamics_tol=tol)
    # A solve that already failed keeps the solver's own status as its reason.
    ok = defect <= tol or not s.success
    status = s.status if ok else (f"{s.status}; dynamics defect {defect:.3g} {what} (worst "
                                  f"near t = {t_max:.6g}) exceeds dynamics_tol = {tol:g}")
    traj.stats = dataclasses.replace(s, success=s.success and ok, status=status, extra=extra)
    if not ok and raise_on_failure:
        raise ForwardSolveError(
            f"{s.method} reported {s.status!r}, but the solution does not satisfy the "
            f"dynamics: relative defect {defect:.3g} {what} (worst near t = {t_max:.6g}) "
            f"exceeds dynamics_tol = {tol:g} (refine the mesh: more intervals, or "
            "refine=True)",
            status=traj.stats.status, iterations=s.iterations, method=s.method,
            trajectory=traj)
    return traj
