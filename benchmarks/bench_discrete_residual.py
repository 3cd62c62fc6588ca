"""Discrete residual IOC on the quadrotor demonstrations of the quadrotor-discrete experiment.

The 13-state discrete quadrotor (dt = 0.1, T = 50), discrete-optimal DDP
demonstrations from the experiment's aggressive starts
(:data:`invoc.experiments.discrete.QUADROTOR_DESIGN`).  Timed: the residual
fit (``invoc.fit(..., method="residual")``, stage QRs and costate
substitution batched over the observations) against its baseline in the same
run, the same fit with the per-observation sweep
(:func:`invoc.ioc.discrete_residual.reduce_discrete`, the slow twin).  Both
after one warm-up fit (the derivative map of the problem is compiled once);
medians of alternating repeats of wall time and of process CPU time (the CPU
time is the figure to read on a loaded machine).  Printed: the weight error
(target 1e-8 relative), the times (target under a second) and the ratio.

Run:  python benchmarks/bench_discrete_residual.py [--demos 10 20] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from unittest import mock

import numpy as np

import invoc
from invoc.experiments.discrete import QUADROTOR_DESIGN, _quadrotor_demonstration
from invoc.ioc import discrete_residual
from invoc.systems.discrete_quadrotor import (QUADROTOR_WEIGHTS, QuadrotorParameters,
                                              discrete_quadrotor, quadrotor_initial_states)


def _per_observation(problem, observations, transversality):
    return [discrete_residual.reduce_discrete(problem, o, transversality) for o in observations]


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, nargs="+", default=[10, 20])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    problem = discrete_quadrotor()
    c = QUADROTOR_WEIGHTS
    hover = np.full((problem.horizon, 4), QuadrotorParameters().hover_thrust)
    x0s = quadrotor_initial_states(max(args.demos), seed=np.random.default_rng(0),
                                   **QUADROTOR_DESIGN)
    demos = [_quadrotor_demonstration(problem, c, x0, hover) for x0 in x0s]
    invoc.fit(problem, demos[:2], method="residual")            # warm-up: compile
    print("demos | weight error | batched wall / CPU (s) | per-observation wall / CPU (s) | "
          "ratio (CPU)")
    for M in args.demos:
        obs = demos[:M]
        fast, slow = [], []
        for _ in range(args.repeats):
            res, w, cpu = _timed(lambda: invoc.fit(problem, obs, method="residual"))
            fast.append((w, cpu))
            with mock.patch.object(discrete_residual, "reduce_discrete_batch", _per_observation):
                ref, w, cpu = _timed(lambda: invoc.fit(problem, obs, method="residual"))
            slow.append((w, cpu))
        err = float(np.max(np.abs(res.weights - c) / c))
        assert np.allclose(res.weights, ref.weights, rtol=1e-9, atol=0)
        fw, fc = (statistics.median(v) for v in zip(*fast))
        sw, sc = (statistics.median(v) for v in zip(*slow))
        print(f"{M} | {err:.1e} | {fw:.3f} / {fc:.3f} | {sw:.3f} / {sc:.3f} | {sc / fc:.2f}")


if __name__ == "__main__":
    main()
