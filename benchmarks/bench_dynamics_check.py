"""Cost of the post-solve dynamics check on the repeated-solve path.

Every forward solve ends with :func:`invoc.forward.checks.dynamics_defect`
(issue 17).  For the unicycle (eq. 2.48) and a random stable 5x3 LQR this
prints, in the same run, the repeated collocation solve with new weights
(cached NLP, warm start from the previous solution; the check included) and
the check alone on the same trajectories, and their ratio.

Run:  python benchmarks/bench_dynamics_check.py [--repeats 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from invoc import solve_forward
from invoc.forward.checks import dynamics_defect
from invoc.systems import linear_quadratic, unicycle
from invoc.systems.trials import random_stable_lqr


def measure(problem, weight_sets, x0):
    traj = solve_forward(problem, weight_sets[0], x0)           # builds the NLP
    solve, check = [], []
    for w in weight_sets:
        start = time.perf_counter()
        traj = solve_forward(problem, w, x0, warm_start=traj)
        solve.append(time.perf_counter() - start)
        start = time.perf_counter()
        dynamics_defect(problem, traj)
        check.append(time.perf_counter() - start)
    return float(np.median(solve)), float(np.median(check))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    cases = [("unicycle", unicycle(), [1.5, -2.0, 0.7])]
    A, B = random_stable_lqr(rng, 5, 3)
    cases.append(("lqr 5x3", linear_quadratic(A, B), rng.normal(size=5)))
    print(f"{'problem':10s} {'solve (ms)':>11s} {'check (ms)':>11s} {'check/solve':>12s}")
    for name, problem, x0 in cases:
        weights = [rng.uniform(0.2, 1.0, problem.n_basis)
                   for _ in range(args.repeats)]
        solve, check = measure(problem, weights, np.asarray(x0, float))
        print(f"{name:10s} {1e3 * solve:11.2f} {1e3 * check:11.3f} {check / solve:12.3f}")


if __name__ == "__main__":
    main()
