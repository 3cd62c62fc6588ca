"""``invoc demo``: the unicycle of eq. (2.48), solved forward, then its weights learned back."""

from __future__ import annotations

import numpy as np

HELP = ("solve the unicycle of eq. (2.48) forward and print the optimal cost, then learn "
        "its weights back from that trajectory by the residual IOC method")


def add_parser(sub):
    p = sub.add_parser("demo", help=HELP, description=HELP)
    p.add_argument("--seed", type=int, default=0, help="seed of the random boundary condition")
    return p


def run(args) -> int:
    from .. import fit, solve_forward
    from ..systems import unicycle

    rng = np.random.default_rng(args.seed)
    problem = unicycle()
    weights = np.concatenate([rng.uniform(0, 1, 3), rng.uniform(0.05, 1, 1)])
    x0 = rng.normal(0.0, np.sqrt(5.0), 3)
    traj = solve_forward(problem, weights, x0)
    indirect = solve_forward(problem, weights, x0, method="indirect", warm_start=traj)
    s = traj.stats
    print("Unicycle, eq. (2.48): xdot = [cos x3, sin x3, u], cost c^T [x1^2, x2^2, x3^2, u^2]")
    print(f"  weights c      = {np.array2string(weights, precision=4)}")
    print(f"  x0             = {np.array2string(x0, precision=4)}, tf = {problem.tf:g}, "
          "x(tf) free")
    print(f"  optimal cost   = {s.objective:.12g}  (collocation, {s.extra['mesh_intervals']} "
          f"intervals x degree {s.extra['degree']})")
    print(f"  IPOPT          : {s.status}, {s.iterations} iterations, "
          f"{1e3 * s.wall_time:.1f} ms solve, {1e3 * s.extra['build_time']:.0f} ms build")
    cost_ind = indirect.cost(problem, weights)
    print(f"  indirect (BVP) = {cost_ind:.12g}  ({indirect.stats.status}; relative "
          f"difference {abs(cost_ind - s.objective) / abs(cost_ind):.1e})")
    print(f"  x(tf)          = {np.array2string(traj.xf, precision=4)}, "
          f"|p(tf)| = {np.linalg.norm(indirect.costate[-1]):.1e}")
    # The inverse problem: the weights back from the trajectory alone.
    res = fit(problem, indirect, method="residual")
    truth = weights / weights[0]
    print("Residual IOC (section 2.2): weights from the indirect trajectory, weights[0] = 1")
    print(f"  learned c      = {np.array2string(res.weights, precision=6)}")
    print(f"  true c         = {np.array2string(truth, precision=6)}")
    print(f"  error          = {np.sum((res.weights - truth) ** 2):.1e} (sum of squares), "
          f"{1e3 * res.elapsed:.1f} ms, {res.n_forward_solves} forward solves, "
          f"condition {res.condition:.3g}")
    return 0
