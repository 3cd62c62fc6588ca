"""Smoothing-parameter selection: invoc's log-scale GCV against SciPy's own.

For a smooth signal on [0, 10] sampled at N points with Gaussian noise of
standard deviation sigma, this prints, per (N, sigma), the wall time and the
maximum error against the noise-free signal of

* ``invoc.observe.smooth_channels(t, y)`` (GCV minimized over log lam, the
  criterion evaluated in O(N) per lam from the Reinsch form), and
* the baseline ``scipy.interpolate.make_smoothing_spline(t, y)`` (lam=None:
  SciPy's GCV, searched on the linear interval (0, N)),

measured in the same run on the same data, with the time ratio ours/SciPy.
Two channels are smoothed (the baseline is called once per channel).

Run:  python benchmarks/bench_smoothing.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.interpolate import make_smoothing_spline

from invoc.observe import smooth_channels


def signal(t):
    return np.column_stack([np.sin(t), np.cos(0.3 * t) ** 2])


def best_time(fn, repeats):
    best = np.inf
    out = None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    grid = np.linspace(0.0, 10.0, 20001)
    truth = signal(grid)
    print(f"{'N':>6} {'sigma':>7} | {'ours s':>8} {'max err':>9} | {'scipy s':>8} "
          f"{'max err':>9} | {'time ratio':>10}")
    for N in (101, 1001, 5001):
        t = np.linspace(0.0, 10.0, N)
        for sigma in (0.0, 1e-3, 1e-2):
            y = signal(t) + sigma * rng.standard_normal((N, 2))
            t_ours, (spl, _) = best_time(lambda: smooth_channels(t, y), args.repeats)
            t_ref, refs = best_time(lambda: [make_smoothing_spline(t, y[:, j])
                                             for j in range(2)], args.repeats)
            e_ours = np.max(np.abs(spl(grid) - truth))
            e_ref = max(np.max(np.abs(r(grid) - truth[:, j])) for j, r in enumerate(refs))
            print(f"{N:6d} {sigma:7.0e} | {t_ours:8.3f} {e_ours:9.2e} | {t_ref:8.3f} "
                  f"{e_ref:9.2e} | {t_ours / t_ref:10.2f}")


if __name__ == "__main__":
    main()
