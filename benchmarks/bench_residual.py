"""Timings of the residual IOC method (``invoc.fit(..., method="residual")``).

Prints three tables:

1. one observation of 1000 samples (LQR 5x3, unicycle, elastica): fit time
   of the direct solver (the default) and of the dissertation's Riccati
   solver measured in the same run, their ratio, and the difference of
   their weights;
2. M = 1, 10, 100, 1000 pooled unicycle observations (1000 samples each):
   fit time in process and with ``n_jobs=2``, time(1000) / time(100), and the
   share of a core the two workers actually got (their CPU time over their
   busy wall time: on a machine shared with other work it falls below 1 and
   the speed-up with it);
3. where the time of one direct fit goes (blocks, elimination, rest).

Targets (issue 3): one observation <= 20 ms; 1000 observations <= 10 s with
``n_jobs=2``; time(1000) / time(100) <= 12.

Observations.  Forward solves are the slow part of making data, so the
pooled unicycle set is built from ``--distinct`` (default 200) collocation
solves from random initial states ``x0 ~ N(0, 5 I)`` with one set of true
weights, each resampled on a 1000-point uniform grid; the 1000-observation
set cycles through them (observation ``i`` is a fresh Trajectory of solve
``i mod distinct``).  The residual method does the full work for every
observation (nothing is cached between observations), so the timings are
those of 1000 distinct ones.  LQR: the exact Riccati solution; elastica: the
Pontryagin equations integrated from a chosen initial costate.

Figures are wall times, best of ``--repeats`` runs (median in brackets),
measured with ``time.perf_counter``; the machine's load average is printed
with them.

Run:  python benchmarks/bench_residual.py [--repeats 7] [--distinct 200] [--quick]
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np

import invoc
from invoc import Trajectory, fit, solve_forward
from invoc.forward import integrate_extremal
from invoc.systems import elastica, unicycle
from invoc.systems.trials import lqr_trial

SAMPLES = 1000


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return min(times), float(np.median(times)), out


def resample(traj, samples=SAMPLES):
    t = np.linspace(traj.t0, traj.tf, samples)
    return Trajectory(t, traj.state_at(t), traj.input_at(t))


def single_cases():
    rng = np.random.default_rng(0)
    trial = lqr_trial(rng)
    lqr_obs = resample(solve_forward(trial.problem, trial.weights, trial.x0, method="riccati"))
    uni = unicycle()
    w_uni = np.array([1.0, 0.6, 0.3, 0.8])
    uni_obs = resample(solve_forward(uni, w_uni, [1.5, -2.0, 0.7], method="indirect"))
    ela = elastica(5)
    w_ela = np.array([1.0, 0.3, 0.5, 0.2, 0.7])
    ela_obs = integrate_extremal(ela, w_ela, np.zeros(3), np.array([1.0, -0.5, 2.0]),
                                 t_eval=np.linspace(0.0, 1.0, SAMPLES))
    ela_obs = Trajectory(ela_obs.t, ela_obs.x, ela_obs.u)
    return [("LQR 5x3 (k=8)", trial.problem, lqr_obs, trial.weights),
            ("unicycle (k=4)", uni, uni_obs, w_uni),
            ("elastica (k=5)", ela, ela_obs, w_ela)]


def sq_err(w, truth):
    return float(np.sum((w / w[0] - truth / truth[0]) ** 2))


def table_single(repeats):
    print(f"\n1. One observation, {SAMPLES} samples: direct (default) vs Riccati solver")
    print(f"{'system':16} {'direct ms':>18} {'riccati ms':>20} {'ratio':>7} "
          f"{'err direct':>11} {'err riccati':>11} {'|diff|':>9}")
    for name, problem, obs, truth in single_cases():
        fit(problem, obs, method="residual")                        # compile once
        d_min, d_med, d = timed(lambda: fit(problem, obs, method="residual"), repeats)
        r_min, r_med, r = timed(lambda: fit(problem, obs, method="residual",
                                            solver="riccati"), max(2, repeats // 3))
        print(f"{name:16} {1e3 * d_min:8.1f} [{1e3 * d_med:7.1f}] {1e3 * r_min:9.1f} "
              f"[{1e3 * r_med:8.1f}] {r_min / d_min:7.0f} {sq_err(d.weights, truth):11.1e} "
              f"{sq_err(r.weights, truth):11.1e} {np.abs(d.weights - r.weights).max():9.1e}")
    print("   err = sum (w_hat - w_true)^2 with w[0] = 1; |diff| = max |w_direct - w_riccati|")


def unicycle_set(distinct, count):
    problem = unicycle()
    truth = np.array([1.0, 0.6, 0.3, 0.8])
    rng = np.random.default_rng(1)
    base, warm = [], None
    start = time.perf_counter()
    while len(base) < distinct:
        x0 = rng.normal(0.0, np.sqrt(5.0), 3)
        try:
            traj = solve_forward(problem, truth, x0, warm_start=warm)
        except invoc.ForwardSolveError:
            continue
        base.append(traj)
        warm = traj
    gen = time.perf_counter() - start
    obs = [resample(base[i % distinct]) for i in range(count)]
    return problem, truth, obs, gen


def table_pooled(repeats, distinct, sizes):
    problem, truth, obs, gen = unicycle_set(distinct, max(sizes))
    print(f"\n2. Pooled unicycle observations ({SAMPLES} samples each; {distinct} distinct "
          f"collocation solves, made in {gen:.1f} s, cycled)")
    print(f"{'M':>6} {'n_jobs=1 s':>20} {'per obs ms':>11} {'n_jobs=2 s':>20} {'speed-up':>9} "
          f"{'core share':>11} {'err':>9}")
    fit(problem, obs[:2], method="residual", n_jobs=2)                # start the workers
    serial, parallel = {}, {}
    for M in sizes:
        reps = repeats if M <= 100 else max(1, repeats // 3)
        s_min, s_med, s = timed(lambda: fit(problem, obs[:M], method="residual"), reps)
        p_min, p_med, p = timed(lambda: fit(problem, obs[:M], method="residual", n_jobs=2),
                                reps)
        serial[M], parallel[M] = s_min, p_min
        # CPU seconds the workers got per second they were busy: 1.0 means a
        # whole core each; below that, other load took the rest.
        share = p.extra["reduction_cpu_time"] / p.extra["reduction_busy_time"]
        print(f"{M:6d} {s_min:9.3f} [{s_med:8.3f}] {1e3 * s_min / M:11.2f} {p_min:9.3f} "
              f"[{p_med:8.3f}] {s_min / p_min:9.2f} {share:11.2f} "
              f"{sq_err(s.weights, truth):9.1e}")
    if 100 in serial and 1000 in serial:
        print(f"   time(1000) / time(100): n_jobs=1 {serial[1000] / serial[100]:.2f}, "
              f"n_jobs=2 {parallel[1000] / parallel[100]:.2f}   (linear: 10; target <= 12)")
        print(f"   1000 observations with n_jobs=2: {parallel[1000]:.2f} s (target <= 10 s)")
    no_cost = timed(lambda: fit(problem, obs[:max(sizes)], method="residual", n_jobs=2,
                                costates=False), 1)[0]
    print(f"   {max(sizes)} observations, n_jobs=2, costates=False: {no_cost:.2f} s")


def table_breakdown(repeats):
    from invoc.ioc._residual_direct import reduce_direct
    from invoc.ioc.residual import _evaluator
    print("\n3. Where one direct fit's time goes (unicycle, 1000 samples)")
    _, problem, obs, _ = single_cases()[1]
    ev = _evaluator(problem)
    breaks = obs.t
    tq = np.linspace(obs.t0, obs.tf, 4 * (len(obs) - 1))
    blocks = timed(lambda: ev(tq, obs.state_at(tq), obs.input_at(tq)), repeats)[0]
    red0 = timed(lambda: reduce_direct(ev, obs, breaks, 3, 4, True, None, refinements=0),
                 repeats)[0]
    red1 = timed(lambda: reduce_direct(ev, obs, breaks, 3, 4, True, None, refinements=1),
                 repeats)[0]
    total = timed(lambda: fit(problem, obs, method="residual"), repeats)[0]
    print(f"   interpolants + CasADi blocks at {tq.size} nodes: {1e3 * blocks:6.2f} ms")
    print(f"   reduction, no refinement:                {1e3 * red0:6.2f} ms")
    print(f"   reduction, one refinement (default):     {1e3 * red1:6.2f} ms")
    print(f"   whole fit (normalization, costates):     {1e3 * total:6.2f} ms")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--distinct", type=int, default=200)
    ap.add_argument("--quick", action="store_true", help="M up to 100 only")
    args = ap.parse_args(argv)
    warnings.simplefilter("error", invoc.IdentifiabilityWarning)
    print(f"invoc {invoc.__version__}, {os.cpu_count()} CPUs, load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    table_single(args.repeats)
    table_pooled(args.repeats, min(args.distinct, 100 if args.quick else args.distinct),
                 [1, 10, 100] if args.quick else [1, 10, 100, 1000])
    table_breakdown(args.repeats)
    print(f"\nload average at the end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
