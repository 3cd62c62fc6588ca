"""Errors-in-variables against the residual method on noisy unicycle samples.

For noise levels 0, 1e-3, 1e-2, 5e-2 (standard deviation as a fraction of
each channel's range), samples every 1% of tf of a perfect unicycle
observation (indirect method), this prints the mean parameter error
(unit-norm convention) and the mean fit time per observation of:

* ``residual``: the residual method on the library's smoothing-spline
  reconstruction (the baseline, measured in the same run);
* ``eiv``: errors-in-variables on the raw samples of every channel;
* ``eiv pos``: errors-in-variables on the positions ``x1, x2`` only (the
  residual method cannot run on those at all);

and the ratio of the errors eiv/residual.  Target at 1e-2: eiv under 2 s per
observation.

Then (issue 16) repeated fits of new noisy samples at the same sample times
and channels: each fit with every NLP built afresh (the solver cache and the
collocation-grid cache cleared before it: what every fit cost before the
cache) against the cached solvers, in the same run, their ratio (target >=
3) and the largest difference of their weights.

Run:  python benchmarks/bench_eiv.py [--seeds 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from invoc import fit
from invoc.experiments.common import draw_trial
from invoc.metrics import parameter_error
from invoc.observe import from_samples, sample_trajectory


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="trials per noise level")
    ap.add_argument("--cache-only", action="store_true", help="only the solver-cache table")
    args = ap.parse_args(argv)
    import os
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    if args.cache_only:
        cache_table()
        return
    levels = [0.0, 1e-3, 1e-2, 5e-2]
    print(f"{'noise':>7s} {'method':9s} {'param err':>10s} {'time (s)':>9s} {'failed':>7s}"
          f" {'err ratio':>10s}")
    for level in levels:
        rows = {"residual": ([], [], 0), "eiv": ([], [], 0), "eiv pos": ([], [], 0)}
        for i in range(args.seeds):
            trial, obs = draw_trial("unicycle", 0, i)
            problem = trial.problem
            ranges = np.ptp(np.hstack([obs.x, obs.u]), axis=0)
            smp = sample_trajectory(obs, 0.1, noise_std=level * ranges, seed=i)
            pos = sample_trajectory(obs, 0.1, channels=["x1", "x2"],
                                    noise_std=level * ranges[:2], seed=i)
            for name in rows:
                start = time.perf_counter()
                try:
                    if name == "residual":
                        rebuilt = from_samples(smp.t, smp.values[:, :3], smp.values[:, 3:],
                                               problem=problem)
                        res = fit(problem, rebuilt, method="residual")
                    else:
                        res = fit(problem, smp if name == "eiv" else pos, method="eiv")
                    err = parameter_error(res.weights, trial.weights, "unit")
                    errs, times, failed = rows[name]
                    rows[name] = (errs + [err], times + [time.perf_counter() - start], failed)
                except Exception:
                    errs, times, failed = rows[name]
                    rows[name] = (errs, times + [time.perf_counter() - start], failed + 1)
        base = np.mean(rows["residual"][0]) if rows["residual"][0] else np.nan
        for name, (errs, times, failed) in rows.items():
            e = np.mean(errs) if errs else np.nan
            ratio = "" if name == "residual" else f"{e / base:10.3g}"
            print(f"{level:7.0e} {name:9s} {e:10.2e} {np.mean(times):9.3f} {failed:7d} {ratio}")
    cache_table()


def cache_table(repeats=3):
    from invoc.ioc import eiv
    trial, obs = draw_trial("unicycle", 0, 0)
    problem = trial.problem
    ranges = np.ptp(np.hstack([obs.x, obs.u]), axis=0)
    fresh_t, cached_t, diff = [], [], 0.0
    for s in range(repeats):
        smp = sample_trajectory(obs, 0.1, noise_std=1e-2 * ranges, seed=100 + s)
        problem.__dict__.pop("_eiv_solvers", None)
        eiv._grid.cache_clear()
        start = time.perf_counter()
        fresh = fit(problem, smp, method="eiv")
        fresh_t.append(time.perf_counter() - start)
        # The solvers of this call are cached now; a new sampling reuses them.
        smp2 = sample_trajectory(obs, 0.1, noise_std=1e-2 * ranges, seed=200 + s)
        fit(problem, smp2, method="eiv")
        start = time.perf_counter()
        cached = fit(problem, smp, method="eiv")
        cached_t.append(time.perf_counter() - start)
        assert cached.extra["solver_cached"]
        diff = max(diff, float(np.abs(cached.weights - fresh.weights).max()))
    f, c = np.median(fresh_t), np.median(cached_t)
    print(f"\nrepeated fits, unicycle, 101 samples of every channel, noise 1e-2 "
          f"(median of {repeats}): fresh build {f:.3f} s, cached solvers {c:.3f} s, "
          f"ratio {f / c:.1f} (target >= 3); max |w_cached - w_fresh| = {diff:.1e}")


if __name__ == "__main__":
    main()
