"""h-refinement of a collocation mesh by the dynamics defect between nodes.

Collocation imposes ``xdot = f`` only at the Radau points.  Between them the
state polynomial's derivative and ``f`` evaluated on the interpolated state
and input differ by an amount that measures the local discretization error
(the relative defect used by GPOPS-II's mesh refinement, Patterson & Rao
2014).  Intervals whose defect exceeds the tolerance are split in two and
the problem is solved again, warm-started from the previous solution.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .collocation import Mesh, solve_collocation

__all__ = ["collocation_defect", "refine_collocation"]


def collocation_defect(problem, traj, mesh: Mesh) -> np.ndarray:
    """Relative dynamics defect per mesh interval, shape (n_intervals,).

    Evaluated halfway between consecutive nodes of each interval, where
    collocation does not impose the dynamics: ``max |xdot - f| / (1 + max |f|)``.
    """
    edges = traj.breaks
    d = mesh.degree
    tau = np.concatenate([[0.0], np.asarray(_radau(d))])
    mid = 0.5 * (tau[:-1] + tau[1:])
    h = np.diff(edges)
    tq = (edges[:-1, None] + h[:, None] * mid[None, :]).ravel()
    xq, uq = traj.state_at(tq), traj.input_at(tq)
    xdot = traj.state_at(tq, nu=1)
    f = problem.eval_dynamics(tq, xq, uq)
    scale = 1.0 + np.max(np.abs(f), axis=0)
    err = np.max(np.abs(xdot - f) / scale, axis=1)
    return err.reshape(len(h), d).max(axis=1)


def _radau(d):
    import casadi as ca
    return ca.collocation_points(d, "radau")


def refine_collocation(problem, weights, x0, xf, traj, *, mesh: Mesh, ipopt_options: dict,
                       tol: float, max_refinements: int, raise_on_failure: bool):
    """Split intervals until every interval's defect is below ``tol``.

    Returns the last trajectory; its ``stats.extra`` gains ``refinements``
    (the number of re-solves), ``max_defect`` and the final mesh fractions.
    The result's ``stats.success`` is False when the tolerance was not met
    within ``max_refinements``.
    """
    refinements = 0
    while True:
        err = collocation_defect(problem, traj, mesh)
        bad = err > tol
        if not bad.any() or refinements >= max_refinements:
            break
        fr = np.asarray(mesh.fractions)
        mids = 0.5 * (fr[:-1] + fr[1:])[bad]
        mesh = Mesh.make(np.sort(np.concatenate([fr, mids])), mesh.degree)
        traj = solve_collocation(problem, weights, x0, xf, mesh=mesh,
                                 ipopt_options=ipopt_options, warm_start=traj,
                                 raise_on_failure=raise_on_failure)
        refinements += 1
    s = traj.stats
    met = bool(err.max() <= tol)
    extra = dict(s.extra, refinements=refinements, max_defect=float(err.max()),
                 mesh_fractions=mesh.fractions, refine_tol=tol)
    traj.stats = dataclasses.replace(
        s, success=s.success and met,
        status=s.status if met else f"{s.status}; mesh tolerance {tol:g} "
        f"not met (defect {err.max():.2e})", extra=extra)
    return traj
