"""The three bi-level IOC methods beside the residual method, one trial each.

For one random 5x3 LQR trial (eq. 2.40) and one random unicycle trial (eq.
2.48), drawn by the system zoo's trial generators with perfect observations
(the Riccati solution, and collocation refined by the indirect method), this
runs Mombaur (Nelder-Mead), Abbeel-Ng (max margin), Ratliff (maximum margin
planning) and the residual method with their default options and prints,
per method: wall time of the fit, forward solves (failed ones in brackets),
iterations, and the Table 2.1 errors (parameter error after unit-norm
scaling, feature error, trajectory error; predictions by the most exact
forward method, as the experiments do; a prediction that fails is flagged
and its errors print as nan).  The figure to watch is the last
column, the ratio of each method's time to the residual method's measured in
the same run (the dissertation's was about 70 for LQR, Table 2.1).  Every
method is run once on the walk-through first, untimed, so that per-process
costs (imports, CasADi's first compilations) are not charged to one method.

Run:  python benchmarks/bench_prior_methods.py [--seed 0] [--systems lqr unicycle]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from invoc import fit
from invoc.metrics import evaluate
from invoc.systems import TRIAL_GENERATORS, perfect_observation, walkthrough_trials

METHODS = ("mombaur", "abbeel", "ratliff", "residual")
PREDICTION = {"lqr": {"method": "riccati"}, "unicycle": {"method": "indirect"}}


def run_trial(system: str, seed: int) -> list[dict]:
    trial = TRIAL_GENERATORS[system](np.random.default_rng(seed))
    obs = perfect_observation(trial)
    rows = []
    for method in METHODS:
        start = time.perf_counter()
        res = fit(trial.problem, obs, method=method)
        wall = time.perf_counter() - start
        ev = evaluate(trial.problem, res.weights, obs, trial.weights,
                      forward_options=PREDICTION[system])
        rows.append({"system": system, "method": method, "time": wall,
                     "solves": res.n_forward_solves, "failed": res.n_failed_forward_solves,
                     "iterations": res.n_iterations, "success": res.success, **ev})
    base = next(r["time"] for r in rows if r["method"] == "residual")
    for r in rows:
        r["ratio"] = r["time"] / base
    return rows


def warm_up() -> None:
    """Run every method once on the walk-through, untimed.

    Imports (cvxpy) and CasADi's first compilations happen once per process,
    not per trial; without this the first method timed would pay them.
    """
    trial = walkthrough_trials()[0]
    obs = perfect_observation(trial)
    for method in METHODS:
        fit(trial.problem, obs, method=method, **({} if method == "residual"
                                                  else {"max_iterations": 2}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="seed of the random trials")
    ap.add_argument("--systems", nargs="+", default=["lqr", "unicycle"],
                    choices=sorted(PREDICTION))
    args = ap.parse_args()
    warm_up()
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"python {platform.python_version()}; seed {args.seed}")
    head = (f"{'system':9s} {'method':9s} {'time (s)':>9s} {'solves':>10s} {'iter':>5s} "
            f"{'param err':>10s} {'feat err':>10s} {'traj err':>10s} {'ok':>3s} "
            f"{'/residual':>10s}")
    print(head)
    print("-" * len(head))
    for system in args.systems:
        for r in run_trial(system, args.seed):
            solves = f"{r['solves']}" + (f" [{r['failed']}]" if r["failed"] else "")
            print(f"{r['system']:9s} {r['method']:9s} {r['time']:9.3f} {solves:>10s} "
                  f"{r['iterations']:5d} {r['parameter_error']:10.2e} "
                  f"{r['feature_error']:10.2e} {r['trajectory_error']:10.2e} "
                  f"{'y' if r['success'] else 'n':>3s} {r['ratio']:10.1f}"
                  + ("  (prediction failed)" if r["n_failed_predictions"] else ""))


if __name__ == "__main__":
    main()
