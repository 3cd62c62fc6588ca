"""Pooled residual fits of many unicycle observations: in process, ``n_jobs=2``, Dask.

Fits ``M`` = 100, 1,000 and 10,000 unicycle observations (1000 samples each,
``costates=False``) three ways, in the same run:

* in process (``n_jobs=1``);
* ``n_jobs=2`` (joblib's loky processes, the observations split in 8 chunks);
* ``client=`` a 2-worker :class:`distributed.LocalCluster` (worker processes,
  one thread each, loopback), the observations in chunks of
  ``invoc.ioc.residual.CLUSTER_CHUNK``, at most two chunks per worker in
  flight.

For each: wall time, CPU time (the client's plus, with workers, the
workers' CPU time of the reductions), time per observation, the peak
resident memory of the client process and of the largest worker process
during the fit (sampled every 20 ms with psutil), time(1,000) / time(100)
and time(10,000) / time(1,000) (linear: 10; target, issue 16: <= 11 each),
and, for the cluster, the number of tasks run against the number of chunks
(each chunk's data is part of its task, so a task run is one shipment of its
observations: equal counts mean no observation was sent twice).  The weights
of the three are compared (they must agree to rounding).

The sizes are interleaved: each mode runs them up and back down (100, 1,000,
10,000, 1,000, 100), and a size's time is the mean of its runs.  On a machine
whose load drifts during the run, a linear drift then hits the smaller sizes'
mean as it hits the largest one, where measuring the sizes one after the
other put all of the drift into the last ratio (session 2 of issue 16:
11.7 in one pass against 9.9 interleaved).  ``--quick`` measures 100, 1,000
and 3,000 (time(3,000) / time(1,000); linear: 3).

Observations: ``--distinct`` (default 50) collocation solves from random
``x0 ~ N(0, 5 I)`` with one set of weights, resampled on 1000 points and
cycled; every observation is a separate Trajectory and is reduced in full.
The client holds all observations (about 0.1 MB each); that memory is
reported separately ("data").

The machine's load average is printed before and after: on a shared machine
the absolute times move with the load, the ratios much less.

Run:  python benchmarks/bench_scale.py [--sizes 100 1000 10000] [--distinct 50] [--quick]
      [--modes process n_jobs=2 dask] [--no-interleave]
"""

from __future__ import annotations

import argparse
import os
import threading
import time
import warnings

import numpy as np
import psutil

import invoc
from bench_residual import SAMPLES, unicycle_set
from invoc import fit


class PeakMemory:
    """Peak RSS of this process and of each of its descendants while active."""

    def __init__(self, interval=0.02):
        self.interval, self.peaks = interval, {}
        self._stop = threading.Event()

    def _sample(self):
        me = psutil.Process()
        for proc in [me] + me.children(recursive=True):
            try:
                rss = proc.memory_info().rss
            except psutil.Error:
                continue
            self.peaks[proc.pid] = max(self.peaks.get(proc.pid, 0), rss)

    def _run(self):
        while not self._stop.wait(self.interval):
            self._sample()

    def __enter__(self):
        self._sample()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self._sample()

    def client(self):
        return self.peaks.get(os.getpid(), 0)

    def largest_child(self, exclude=()):
        others = [v for pid, v in self.peaks.items() if pid != os.getpid() and pid not in exclude]
        return max(others, default=0)


def observations(distinct, count):
    # bench_residual's pooled set: the same solves, resampled and cycled.
    problem, _, obs, _ = unicycle_set(distinct, count)
    return problem, obs


def mb(nbytes):
    return nbytes / 2 ** 20


def schedule(sizes, interleave=True):
    """The order the sizes are measured in: up and back down when interleaved."""
    sizes = sorted(set(sizes))
    return sizes + sizes[-2::-1] if interleave else sizes


def child_pids():
    return {p.pid for p in psutil.Process().children(recursive=True)}


def run(label, problem, obs, sizes, exclude=(), **options):
    """Fit the first M observations for each M of ``sizes``; ``exclude``: the
    process ids of other modes' workers, left out of the worker memory."""
    rows, weights = [], None
    for M in sizes:
        with PeakMemory() as mem:
            cpu = time.process_time()
            start = time.perf_counter()
            res = fit(problem, obs[:M], method="residual", costates=False, **options)
            wall = time.perf_counter() - start
            cpu = time.process_time() - cpu
        if res.extra["workers"] > 1 or options.get("client") is not None:
            cpu += res.extra["reduction_cpu_time"]      # the workers' share
        share = res.extra["reduction_cpu_time"] / max(res.extra["reduction_busy_time"], 1e-12)
        worker = mem.largest_child(exclude)
        rows.append((M, wall, cpu, mem.client(), worker, share))
        if M == max(sizes):
            weights = res.weights
        print(f"{label:10s} {M:6d} {wall:9.2f} s {cpu:9.2f} s {1e3 * wall / M:8.2f} ms/obs "
              f"client {mb(mem.client()):7.0f} MB  largest worker "
              f"{mb(worker):7.0f} MB  core share {share:4.2f}", flush=True)
    return rows, weights


def ratios(rows):
    """time(b) / time(a) of consecutive sizes, wall and CPU, each size's runs averaged."""
    sizes = sorted({M for M, *_ in rows})
    wall = {M: np.mean([w for m, w, *_ in rows if m == M]) for M in sizes}
    cpu = {M: np.mean([c for m, _, c, *_ in rows if m == M]) for M in sizes}
    return "; ".join(f"time({b})/time({a}) = {wall[b] / wall[a]:.2f} wall, "
                     f"{cpu[b] / cpu[a]:.2f} CPU (linear {b / a:g})"
                     for a, b in zip(sizes, sizes[1:]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000])
    ap.add_argument("--distinct", type=int, default=50)
    ap.add_argument("--modes", nargs="+", default=["process", "n_jobs=2", "dask"],
                    choices=["process", "n_jobs=2", "dask"])
    ap.add_argument("--quick", action="store_true", help="sizes 100, 1,000 and 3,000")
    ap.add_argument("--no-interleave", dest="interleave", action="store_false",
                    help="each size once, smallest first")
    args = ap.parse_args(argv)
    if args.quick:
        args.sizes = [100, 1000, 3000]
    order = schedule(args.sizes, args.interleave)
    warnings.simplefilter("error", invoc.IdentifiabilityWarning)
    print(f"invoc {invoc.__version__}, {os.cpu_count()} CPUs, load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    start = time.perf_counter()
    rss0 = psutil.Process().memory_info().rss
    problem, obs = observations(args.distinct, max(args.sizes))
    print(f"{len(obs)} observations of {SAMPLES} samples ({args.distinct} distinct solves) "
          f"made in {time.perf_counter() - start:.1f} s; data "
          f"{mb(psutil.Process().memory_info().rss - rss0):.0f} MB in the client")
    fit(problem, obs[:2], method="residual")                     # compile in the client
    print(f"sizes measured in the order {', '.join(map(str, order))}")
    print(f"{'':10s} {'M':>6s} {'wall':>11s} {'CPU':>11s}")
    results = {}
    if "process" in args.modes:
        results["process"] = run("process", problem, obs, order)
    if "n_jobs=2" in args.modes:
        fit(problem, obs[:4], method="residual", n_jobs=2)        # start the workers
        results["n_jobs=2"] = run("n_jobs=2", problem, obs, order, n_jobs=2)
    if "dask" in args.modes:
        from distributed import Client, LocalCluster
        from invoc.ioc.residual import CLUSTER_CHUNK
        # joblib's workers from the n_jobs=2 mode stay alive: not the cluster's.
        others = child_pids()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          host="127.0.0.1", dashboard_address=None, silence_logs=40) as cluster, \
                Client(cluster) as client:
            client.wait_for_workers(2)
            fit(problem, obs[:4], method="residual", client=client)   # warm the workers
            from distributed import get_task_stream
            with get_task_stream(client) as ts:
                results["dask"] = run("dask", problem, obs, order, exclude=others,
                                      client=client)
            tasks = [t for t in ts.data if str(t["key"]).startswith("invoc-residual")]
            keys = [t["key"] for t in tasks]
            chunks = sum(-(-M // max(1, min(CLUSTER_CHUNK, -(-M // 8)))) for M in order)
            print(f"dask: {len(tasks)} tasks run ({len(set(keys))} distinct) for {chunks} "
                  f"chunks: each observation's data sent to a worker "
                  f"{'once' if len(set(keys)) == len(keys) == chunks else 'MORE THAN ONCE'}")
    print()
    for label, (rows, _) in results.items():
        print(f"{label:10s} {ratios(rows)}   (target, 10x sizes: <= 11)")
    labels = list(results)
    for other in labels[1:]:
        diff = np.abs(results[other][1] - results[labels[0]][1]).max()
        print(f"max |weights({other}) - weights({labels[0]})| at M = {max(args.sizes)}: "
              f"{diff:.1e}")
    print(f"load average at the end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
