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
    args = ap.parse_args(argv)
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


if __name__ == "__main__":
    main()
