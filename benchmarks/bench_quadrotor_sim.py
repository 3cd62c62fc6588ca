"""Closed-loop quadrotor simulation: compiled inner loop against its NumPy twin.

Both fly the same flights (3 s, 1 kHz inner / 100 Hz outer, mismatched vehicle
with gusts); the ratio is the speed-up of the compiled path.  Run:
``PYTHONPATH=src python benchmarks/bench_quadrotor_sim.py``.
"""

import time

import numpy as np

from invoc.systems import quadrotor as Q


def main(batch=(1, 16), duration=1.0, repeats=2):
    rng = np.random.default_rng(0)
    veh = Q.mismatched_vehicle(Q.Gusts.random(rng, duration))
    for B in batch:
        x0 = np.zeros((B, 12))
        x0[:, :3] = rng.normal(0, 0.3, (B, 3))
        times = {}
        for compiled in (True, False):
            best = np.inf
            for _ in range(repeats):
                ctl = Q.HierarchicalController(Q.PositionLQR([2.0, 0.0, 0.0]))
                t0 = time.perf_counter()
                Q.simulate(veh, ctl, x0, duration, compiled=compiled)
                best = min(best, time.perf_counter() - t0)
            times[compiled] = best
        print(f"B={B:3d}  {duration:.1f} s of flight: compiled {times[True]:.3f} s, "
              f"NumPy {times[False]:.3f} s, ratio {times[False] / times[True]:.1f}x")


if __name__ == "__main__":
    main()
