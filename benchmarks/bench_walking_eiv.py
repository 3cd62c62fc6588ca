"""Walking: how many walks the weights need, and EIV against smoothing + residual.

Prints (1) the Cramer-Rao standard deviations of the weights ``c[1:]``
(``c[0] = 1``) that one walk allows, for each of the eight gates of
``gate_goals(8)`` (Mombaur et al.'s weights, 100 Hz, 1 cm / 0.01 rad, positions and
heading; and positions only), pooled over the eight, and the walks needed for
a target relative precision; (2) the errors-in-variables fit
(``fit_walks_eiv``) against the smoothing + residual fit (the baseline), error
against the true weights and time, on synthetic lab walks (100 Hz positions
and heading) and on synthetic pedestrian tracks (2.5 Hz positions only, the
ETH/UCY format).  Times are CPU seconds of this process (the machine may be
shared) with the ratio to the baseline.

    PYTHONPATH=src python3 benchmarks/bench_walking_eiv.py [--quick]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from invoc.errors import IdentifiabilityWarning
from invoc.ioc import fit
from invoc.ioc.cramer_rao import pooled_covariance
from invoc.observe import Samples
from invoc.systems.pedestrians import (SYNTHETIC_PEDESTRIAN, pedestrian_problem,
                                       synthetic_tracks, track_observation)
from invoc.systems.walking import (BASIS_NAMES, MOMBAUR_WEIGHTS, fit_walks_eiv, gate_goals,
                                   observe_walk, synthetic_walks, to_goal_frame,
                                   walk_cramer_rao, walk_from_samples, walking)


def _residual(problem, trajectories):
    res = fit(problem, trajectories, method="residual")
    if np.any(res.weights <= 0):      # as table-4.1 and fit_tracks do
        res = fit(problem, trajectories, method="residual", normalization="nonnegative")
        res.weights = res.weights / res.weights[0]
    return res


def _timed(fn, *args):
    start = time.process_time()
    out = fn(*args)
    return out, time.process_time() - start


def _err(w, truth):
    return float(np.max(np.abs(np.asarray(w)[1:] / truth[1:] - 1.0)))


def how_many_walks(walks):
    names = BASIS_NAMES[1:]
    print("(1) Cramer-Rao standard deviation per walk (Mombaur weights "
          f"{MOMBAUR_WEIGHTS.tolist()}), 100 Hz, 1 cm / 0.01 rad")
    for heading in (True, False):
        covs = []
        print(f"  {'positions and heading' if heading else 'positions only'}:")
        print("    walk   tf(s)  " + "  ".join(f"{n:>8}" for n in names))
        for i, w in enumerate(walks):
            cov, _ = walk_cramer_rao(w, MOMBAUR_WEIGHTS, heading=heading)
            covs.append(cov)
            print(f"    {i:4d}  {w.trajectory.tf:6.2f}  "
                  + "  ".join(f"{v:8.4f}" for v in np.sqrt(np.diag(cov))))
        sd_pool = np.sqrt(np.diag(pooled_covariance(covs)))
        print(f"    all {len(walks)} pooled  " + "  ".join(f"{v:8.4f}" for v in sd_pool))
        # Walks to gates spread like these: the pooled bound scales as
        # 1/sqrt(walks) (information adds), so M walks give sd_pool sqrt(n/M).
        for target in (0.05, 0.02, 0.01):
            need = np.ceil(len(walks) * (sd_pool / (target * MOMBAUR_WEIGHTS[1:])) ** 2)
            print(f"    walks for an SD of {target:.0%} of each weight: "
                  + ", ".join(f"{n} {int(k)}" for n, k in zip(names, need)))


def lab_walks(walks, rng):
    problem = walking()
    print("(2a) synthetic lab walks (100 Hz, positions and heading; true weights Mombaur's)")
    samples = [observe_walk(w, rng) for w in walks]
    smoothed = [walk_from_samples(s.t, s.values[:, :2], s.values[:, 2]) for s in samples]
    for label, sl in (("walk 0", slice(0, 1)), (f"{len(walks)} walks pooled", slice(None))):
        base, tb = _timed(_residual, problem, smoothed[sl])
        eiv, te = _timed(fit_walks_eiv, problem, samples[sl])
        print(f"  {label}: max relative weight error: smoothing+residual "
              f"{_err(base.weights, MOMBAUR_WEIGHTS):.3f} ({tb:.1f} s CPU), EIV "
              f"{_err(eiv.weights, MOMBAUR_WEIGHTS):.3f} ({te:.1f} s CPU, {te / tb:.0f}x); "
              f"EIV weights {np.round(eiv.weights, 3).tolist()} se "
              f"{np.round(eiv.standard_errors, 3).tolist()}")


def pedestrian_tracks(count, rng):
    problem = pedestrian_problem()
    tracks = synthetic_tracks(count, rng)
    print(f"(2b) {count} synthetic pedestrian tracks (2.5 Hz, positions only, 2 cm; true "
          f"weights {SYNTHETIC_PEDESTRIAN.tolist()}), pooled")
    obs, samples = [], []
    for tr in tracks:
        traj, goal = track_observation(tr)
        obs.append(traj)
        samples.append(Samples(traj.t, to_goal_frame(tr.xy, goal)[:, :2], ["x1", "x2"]))
    base, tb = _timed(_residual, problem, obs)
    eiv, te = _timed(lambda: fit_walks_eiv(problem, samples, noise=(0.02, 1.0),
                                           raise_on_failure=False))
    print(f"  smoothing+residual {np.round(base.weights, 3).tolist()} (max relative error "
          f"{_err(base.weights, SYNTHETIC_PEDESTRIAN):.3f}, {tb:.1f} s CPU)")
    print(f"  EIV {np.round(eiv.weights, 3).tolist()} se {np.round(eiv.standard_errors, 3).tolist()}"
          f" (max relative error {_err(eiv.weights, SYNTHETIC_PEDESTRIAN):.3f}, {te:.1f} s CPU, "
          f"{te / tb:.0f}x; {eiv.message}, goodness of fit {eiv.goodness_of_fit:.2f})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 walks, 2 tracks")
    args = ap.parse_args()
    warnings.simplefilter("ignore", IdentifiabilityWarning)
    rng = np.random.default_rng(0)
    n = 3 if args.quick else 8
    walks = synthetic_walks(MOMBAUR_WEIGHTS, gate_goals(8)[:n])
    how_many_walks(walks)
    lab_walks(walks[: min(n, 4)], rng)
    pedestrian_tracks(2 if args.quick else 4, rng)


if __name__ == "__main__":
    main()
