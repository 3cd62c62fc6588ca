"""Timings of the residual IOC method (``invoc.fit(..., method="residual")``).

Prints four tables:

1. one observation of 1000 samples (LQR 5x3, unicycle, elastica): fit time
   of the direct solver (the default) and of the dissertation's Riccati
   solver measured in the same run, their ratio, and the difference of
   their weights;
2. M = 1, 10, 100, 1000 pooled unicycle observations (1000 samples each):
   fit time in process and with ``n_jobs=2``, time(1000) / time(100), and the
   share of a core the two workers actually got (their CPU time over their
   busy wall time: on a machine shared with other work it falls below 1 and
   the speed-up with it);
3. one unicycle fit against the baseline of one vectorized evaluation of the
   Jacobians it needs (``Abar``, ``Bbar`` at its 2997 quadrature nodes, one
   mapped CasADi call through the buffer interface, one node per lane: the
   issue's baseline), and against the same evaluation with several nodes
   per lane (what the fit itself uses: eight since the fourth session,
   sixteen since the fifth), measured in interleaved rounds in wall time and
   in this thread's CPU time, and the ratios (target, issue 16: <= 5); 3b.
   the same ratios on the LQR 5x3 and the elastica; 3c. the floor of the
   algorithm: its batched products, LAPACK calls and Jacobians alone;
4. import and first fit in a fresh interpreter (target < 100 ms for the fit,
   its CasADi Functions built inside it).

Where the time went (profiled with line_profiler and per-stage timers,
issue 16).  Before: 14 ms per unicycle fit, of which the banded Cholesky
factorization of the whole costate system (9000 unknowns, bandwidth 11:
LAPACK's unblocked ``pbtrf`` pays a BLAS call per column) and its two solves
took 4.5 ms, assembling the blocks' Kronecker structure by broadcasting over
five small axes (inner loops of length 3 or 4) 4 ms, ``matmul`` on transposed
views (NumPy's slow path) 1.2 ms, finiteness checks 0.3 ms, ``PPoly``'s
input checks and an ``einsum`` for the costate 0.9 ms.  Now: the rows of the
weighted residual are built per interval as one batched outer product, ``K``
and ``G`` as batched products of contiguous blocks, the interior nodes of
each interval are eliminated interval by interval (static condensation with
a Cholesky written entry by entry over all intervals at once), and only the
interval end nodes go to LAPACK (3000 unknowns, bandwidth 5).  What is left
(CPU time, load average 8 on 2 cores): interpolants 0.35 ms, CasADi blocks
0.75 ms, residual rows 0.6 ms, condensation 1.3 ms, the two banded solves 1.2
ms, residuals, QR, normalization and costate 1.5 ms.

Profiled again with py-spy (issue 16, second session; shares of one
unicycle fit of 6.3 ms at load 0.9): CasADi blocks and interpolants 0.94
ms, building the residual rows ``A`` 0.9 ms and ``K = A^T A`` 0.35 ms, the
condensation (batched 6 x 6 Cholesky entry by entry 0.5 ms, Schur
complement 0.25 ms, banded assembly 0.2 ms, ``dpbtrf`` 0.17 ms) 1.15 ms, two
solves 1.0 ms (``dpbtrs`` with four right-hand sides 0.2 ms each), two
residual evaluations 0.5 ms, QR 0.12 ms, and in ``fit_residual`` validation,
normalization and the costate interpolants 0.9 ms.  About a thousand NumPy
calls per fit, most on arrays whose last axes have 3 to 12 entries, so the
time is spread over many small passes rather than one hot loop.  Tried and
dropped: forming ``K`` and ``G`` without the rows, from per-point Gram
matrices and the node-basis tables in Kronecker form (two GEMMs over all
intervals, point-major quadrature nodes): ``H`` and the costates agreed with
the current code to 3e-14 (relative) on LQR, unicycle and elastica at four
(degree, points) settings, but the fit was 20% slower, since the strided
transposes that scatter the Kronecker products into the interval blocks
cost more than the batched products they replace.

Third session (issue 16, 2026-12-15; CPU time of one thread, the code
before and after interleaved in one process, load average 4.6 on 2 cores):
the fit went from 8.37 to 7.18 ms (0.86 of the time) against 0.89 ms for
the Jacobians, ratio 9.4 -> 8.1; this script's table 3 in the same minutes
gave 7.6 (CPU) and 7.8 (wall).  What changed: everything that depends on
the sample times and the mesh only (quadrature nodes and weights, the
node-basis tables, index arrays, and for trajectories made from samples the
B-spline design matrix at the nodes) is cached per mesh (LRU of 8 meshes),
so the state and input at the 2997 nodes are one sparse product (0.06 ms
instead of 0.38 ms; the matrix is built on the second observation seen on
the same knots); the residual rows are node-major and ``A^T`` is one
broadcast product whose inner loop runs over all rows of an interval (rows
and ``K``, ``G`` 1.1 instead of 1.5 ms); the costate interpolant is one
product for all intervals (0.13 instead of 0.27 ms).  A fit on sample times
not seen before builds its tables and costs 10-15 % more than a repeated
one.  Where the time goes now (cProfile shares of the fit): the Jacobians
12 %, the condensation 24 % (batched 6 x 6 inverse 8 %, banded assembly 4
%, ``dpbtrf`` and the Schur products the rest), the two solves 16 %
(``dpbtrs`` about 40 % of each), the two residual evaluations 6 %, the rows
13 %, QR 2 %, pooling and normalization 6 %, the costate interpolant 2 %.
Tried and dropped this session: NumPy's batched ``cholesky`` for the 6 x 6
blocks (0.39-0.51 against 0.30 ms for the entry-by-entry one); ``K`` and
``G`` as one product with ``[A | b]`` (faster alone, 0.19 against 0.30 ms,
but the fit was slower: more memory traffic between the stages, 7.0 against
6.7 ms for the reduction); one product ``[[0, Kii^-1], [I, -Kei Kii^-1]]``
for both halves of a solve's condensation (its assembly cost more than it
saved); the residual as one product with ``[A | b]`` and ``[P; I]`` (the
longer inner dimension cost more than the addition it saved).  No stage is
more than a quarter of the fit and most are NumPy's per-call cost on arrays
whose last axes have 3 to 16 entries: the 5x target needs a compiled
per-interval kernel (see docs/residual.md).

Fourth session (issue 16, 2026-12-15; CPU time of one thread, the code
before and after interleaved in one process through the machine's lock,
load average 2.2-3.0 on 2 cores).  Profiled again (py-spy, cProfile and
per-stage timers): a mapped CasADi call pays about 0.2 us per lane, several
times what the unicycle's Jacobians cost, so the evaluator now runs eight
nodes per lane and writes its outputs in place: the Jacobians at the 2997
nodes take 0.43 instead of 0.86 ms (LQR 5x3 0.73 instead of 1.06, elastica
0.67 instead of 1.07), the same operations on the same numbers.  The costate
iterations work on each interval's own node values (no gather and scatter
per solve), the costate derivative enters ``A^T`` through one strided view
of its diagonal, and the banded assembly is two cached gathers.  Whole fit
6.47 -> 6.09 ms (unicycle; LQR 18.2 -> 17.7, elastica 7.6 -> 6.8), results
bit-identical (weights, ``H`` and costates of 64 fits over the three systems
and all options).  Ratio fit / Jacobians: 7.4 -> 7.0 against the issue's
baseline (one node per lane), 14 against the eight-per-lane evaluation the
fit now uses (LQR 16.7 and 24, elastica 6.4 and 10): **the 5x target is not
met**.  Where the time goes now (unicycle, isolated stages, sum 4.5 ms of
the 5.2 ms reduction; the fit 5.8 ms): the Jacobians and the state at the
nodes 0.57 ms (10 %), the residual rows 0.88 (15 %), ``K`` and ``G`` 0.23
(4 %), the condensation 1.17 (20 %: 6 x 6 inverses 0.40, ``dpbtrf`` 0.24,
banded assembly 0.11, the Schur products 0.4), the two solves 1.08 (19 %:
``dpbtrs`` with four right-hand sides 0.26 each), two residuals and
``A^T r`` 0.30 (5 %), QR 0.10 (2 %); the stages run one after the other
cost 0.7 ms (12 %) more than alone (their arrays, 1 MB each, leave the
cache), and the fit around the reduction (pooling, normalization, costate
trajectories, checks) 0.53 ms (9 %).  LAPACK's banded routines alone are
0.76 ms, paid per column by the unblocked code.  Tried and dropped
(measured): a per-interval CasADi Function returning ``A^T``, ``A`` and
``b`` directly (1.5 ms against 1.25 ms for the grouped evaluation plus the
NumPy rows: CasADi's virtual machine spends about 3 ns per operation, more
than NumPy's vectorized products); a per-interval Function returning the
weighted blocks in the rows' layout (0.56 against 0.65 ms, not worth a
second code path); Gauss-Jordan inversion of the 6 x 6 blocks (0.44
against 0.47 ms) and ``numpy.linalg.inv`` (1.18 ms); ``K`` from a
transposed view of ``A^T`` (0.43 against 0.29 ms with the copy); reusing
``normalize_reduced_form``'s SVD of the reduced factor (not bit-identical,
and a module other methods share).  Reaching 5x of the issue's baseline
would take the fit to 4.2 ms, of the grouped evaluation to 2.2 ms; the
condensation, the solves and LAPACK alone are 2.3 ms.  What would: a
compiled kernel per interval (the rows, the condensation and both solves in
one pass).

Fifth session (issue 16, 2026-12-15; the code before and after interleaved
in one process through the machine's lock, CPU time of the thread, best of
12 rounds, load average 3.5-4.2 on 2 cores with one other CPU-bound
process).  Profiled again (py-spy with native frames, line timers, stage
timers).  The costate-derivative term of ``A^T`` was added through one
strided view whose inner loops had q = 3 entries (0.27 ms); it is now one
pass per (component, quadrature point) over all intervals and nodes (0.08
ms).  The grouped Jacobian evaluation runs sixteen nodes per lane (unicycle
0.41 -> 0.37 ms, elastica 0.69 -> 0.60, LQR 0.71 either way; 32 and 64 are
slower on the LQR).  The 6 x 6 inverses check their pivots once after the
loop; a solve's interior nodes go to a contiguous temporary (a product
written into a strided slice is buffered); ``G`` follows ``K`` while ``A^T``
is in cache.  Results bit-identical (weights, ``H``, costates of 76 fits).
Whole fit 5.18 -> 4.80 ms on the unicycle (LQR 13.5 -> 13.0, elastica 6.41
-> 5.82); fit / Jacobians against one node per lane (0.68 ms in this run)
7.7 -> 7.1, against sixteen per lane 14.8; this script's table 3 in the same
run 6.5 (CPU) and 6.4 (wall), 14.2 against sixteen per lane; table 3b LQR
14.0, elastica 5.9.  **The 5x target is not met.**  Where the unicycle fit
goes now (isolated stages, CPU, load 3.7; reduction 4.33 ms, fit 4.94 ms):
Jacobians 0.35 and the state at the nodes 0.06, with the checks 0.46 (9 %);
residual rows 0.60 (12 %); ``K`` 0.15 and ``G`` 0.08 (5 %); condensation
1.07 (22 %: 6 x 6 inverses 0.35, ``dpbtrf`` 0.20, banded assembly 0.10);
two solves 0.93 (19 %: ``dpbtrs`` 0.22 each); residuals and ``A^T r`` 0.28
(6 %); QR 0.09 (2 %); the stages in sequence 0.67 ms (14 %) more than
alone; pooling, normalization and costate trajectories 0.6 (12 %).  The
reduction costs about 0.33 ms plus 4.0 us per interval at every length from
125 to 2000 samples (4.6, 4.1 and 4.1 us per interval at 500, 1000 and
2000, arrays of 0.7 to 6 MB): the per-interval cost does not jump when the
arrays outgrow the 2 MB L2 cache, so processing the intervals in chunks
would only add calls.  Measured and dropped: ``K`` and ``G`` as one product
with ``[A | b]`` (3-22 % faster alone, not bit-identical on the LQR, and
``A`` as a view of it slows the residuals); ``K`` from a transposed view of
``A`` (2.3-2.6 times slower); the band assembly by strided band rows (0.12
against 0.05 ms for the two gathers); ``dpbtrs`` on a Fortran-ordered
right-hand side with ``overwrite_b`` (0.236 against 0.241 ms: LAPACK's
per-column work, not the copy); batched ``numpy.linalg`` for the
condensation (``inv`` 0.97, ``solve`` with the ten right-hand sides 1.41 ms
against 0.35 ms for the entry-by-entry inverse); BLAS threads (the fit
already runs with one OpenBLAS thread; the tiny SVDs outside it are the
same with one or two).  A block-tridiagonal (Riccati-like) recursion is
sequential over the 1000 intervals: at NumPy's 1-3 us per call on 3 x 3
blocks it would cost more than the whole fit.  A compiled kernel, measured
as a prototype (C with run-time sizes, and again with the unicycle's sizes
fixed at compile time: no faster; gcc -O3 -march=native, the same
algorithm, LAPACK for the banded system and QR; ``H`` within 3e-15 of this
code): 6.2 ms for the unicycle's reduction against NumPy's 4.5 ms, 31
against 15 ms on the LQR 5x3, because plain loops reach about 1.5 GMAC/s
while the OpenBLAS small-matrix kernels behind NumPy's batched products
reach 10-14 (``K = A^T A``).  A kernel that beats this code needs
size-specialized vectorized code, i.e. a build step (see
dev-notes/issue-16.md).

Sixth session (issue 16, 2026-12-15, the lead; this script, load average
0.5 on 2 cores).  New table 3c: the floor of this algorithm in NumPy, each
batched product, LAPACK call and the Jacobian evaluation of one unicycle
reduction timed alone on the reduction's own arrays.  Floor 2.27 ms
(batched products 0.89, ``dpbtrf``, ``dpbtrs`` and ``dgeqrf`` 0.85, the
Jacobians and the state at the nodes 0.50); the reduction 5.15 ms, so 2.88
ms (56 %) of it are elementwise passes, copies, checks and Python; the fit
6.04 ms against 0.87 ms for the baseline, 6.9x, while the floor alone is
2.6x and the floor plus the fit around the reduction (pooling,
normalization, costate trajectories: 0.9 ms in sequence) 3.6x.  5x needs
1.6 ms (55 %) of that elementwise work gone: its largest blocks are the
residual rows (0.6 ms), the entry-by-entry 6 x 6 inverses (0.35), the
solves' assembly and copies (0.3) and 0.4-0.6 ms more in sequence than
alone, all on arrays whose last axes hold 3 to 24 entries (a second run at
the session's end, the machine faster: floor 1.88 ms, 2.5x; fit 4.65 ms,
6.3x; 45 % to remove).  The refinement
(0.8 ms) is not optional: without it the costate map is off by 4e-10 (LQR)
to 2e-6 (elastica, relative) and the elastica's weights by 8.5e-12.  Changed
this session: ``A^T``'s product runs its inner loops over whole intervals
(0.25 -> 0.21 ms alone; bit-identical).  **The 5x target is not met** (7.0
in this run's table 3, CPU).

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
from invoc._blas import single_blas_thread
from invoc.forward import integrate_extremal
from invoc.systems import elastica, unicycle
from invoc.systems.trials import lqr_trial

SAMPLES = 1000


def timed(fn, repeats, clock=time.perf_counter):
    times, out = [], None
    for _ in range(repeats):
        start = clock()
        out = fn()
        times.append(clock() - start)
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
    from invoc.ioc._residual_blocks import BlockEvaluator
    from invoc.ioc._residual_direct import reduce_direct, reference_tables
    from invoc.ioc.residual import _evaluator
    print("\n3. One unicycle fit (1000 samples) against evaluating the Jacobians it needs")
    _, problem, obs, _ = single_cases()[1]
    ev = _evaluator(problem)
    # The baseline: one mapped CasADi call with one sample per lane.
    ev_node = BlockEvaluator(problem, group=1)
    fit(problem, obs, method="residual")
    breaks = obs.t
    xi, _, _, _, _ = reference_tables(3, 3)
    half = 0.5 * np.diff(breaks)
    tq = ((breaks[:-1] + half)[:, None] + half[:, None] * xi[None, :]).ravel()
    xq, uq = obs.state_at(tq), obs.input_at(tq)
    # Observations of the same trajectory on sample grids that differ from
    # each other (and from obs's), more of them than the mesh cache holds:
    # every fit of these builds its quadrature and interpolation tables.
    from invoc.ioc._residual_direct import QUADRATURE_CACHE_SIZE
    rng = np.random.default_rng(5)
    fresh = []
    for _ in range(4 * QUADRATURE_CACHE_SIZE):
        t = np.sort(np.concatenate([[obs.t0, obs.tf],
                                    rng.uniform(obs.t0, obs.tf, len(obs) - 2)]))
        fresh.append(Trajectory(t, obs.state_at(t), obs.input_at(t)))
    cycle = iter(fresh * 10 ** 4)
    ev_node(tq, xq, uq)
    cases = [lambda: ev_node(tq, xq, uq), lambda: ev(tq, xq, uq),
             lambda: ev(obs.t, obs.x, obs.u),
             lambda: (obs.state_at(tq), obs.input_at(tq)),
             lambda: reduce_direct(ev, obs, breaks, 3, 3, True, None, refinements=0),
             lambda: reduce_direct(ev, obs, breaks, 3, 3, True, None),
             lambda: fit(problem, obs, method="residual", costates=False),
             lambda: fit(problem, obs, method="residual"),
             lambda: fit(problem, next(cycle), method="residual")]
    # Interleaved rounds, so that load from other processes hits every case
    # alike; CPU time of this thread (everything here runs on one thread) as
    # well as wall time, since on a shared machine a few-millisecond call is
    # often descheduled part-way while a sub-millisecond one is not.
    rows = {"wall": [], "cpu": []}
    with single_blas_thread():
        for _ in range(max(repeats, 5)):
            for name, clock in (("wall", time.perf_counter), ("cpu", time.thread_time)):
                rows[name].append([timed(fn, 5, clock)[0] for fn in cases])
    for name in ("wall", "cpu"):
        jac, jac_g, jac_s, interp, red0, red1, fit_nc, fit_full, fit_new = np.min(rows[name],
                                                                                   axis=0)
        _print_breakdown(name, tq.size, len(obs), ev.group, jac, jac_g, jac_s, interp, red0,
                         red1, fit_nc, fit_full, fit_new)


def _print_breakdown(clock, nodes, samples, group, jac, jac_g, jac_s, interp, red0, red1,
                     fit_nc, fit_full, fit_new):
    print(f"   [{clock} time, best of rounds]")
    lines = [
        (f"Jacobians at the {nodes} nodes, one mapped CasADi call, one node per lane "
         "(baseline)", jac),
        (f"the same, {group} nodes per lane (what the fit uses)", jac_g),
        (f"the same at the {samples} samples, {group} per lane", jac_s),
        ("state and input interpolants at the nodes", interp),
        ("reduction, no refinement", red0),
        ("reduction, one refinement (default)", red1),
        ("whole fit, costates=False", fit_nc),
        ("whole fit (default, costates recovered)", fit_full),
        ("whole fit on new sample times (mesh tables built)", fit_new)]
    for label, value in lines:
        print(f"   {label:78} {1e3 * value:7.3f} ms")
    print(f"   ratio fit / Jacobians at the nodes: {fit_full / jac:.1f} "
          f"(costates=False {fit_nc / jac:.1f}; new sample times {fit_new / jac:.1f}; "
          "target <= 5)")
    print(f"   against the {group}-per-lane evaluation: {fit_full / jac_g:.1f} "
          f"(costates=False {fit_nc / jac_g:.1f}; new sample times {fit_new / jac_g:.1f})")


def table_other_systems(repeats):
    """Table 3's ratio on the LQR 5x3 and the elastica (the fit is general)."""
    from invoc.ioc._residual_blocks import BlockEvaluator
    from invoc.ioc._residual_direct import _quadrature
    from invoc.ioc.residual import _evaluator
    print("\n3b. The same ratio on the other systems (1000 samples; CPU time of the "
          "thread, interleaved rounds, best of rounds)")
    from invoc.ioc._residual_blocks import GROUP
    print(f"{'system':16} {'Jacobians, 1/lane':>18} {f'{GROUP}/lane':>8} {'fit':>8} "
          f"{'fit/J(1)':>9} {f'fit/J({GROUP})':>9}")
    for name, problem, obs, _ in single_cases():
        ev = _evaluator(problem)
        ev_node = BlockEvaluator(problem, group=1)
        fit(problem, obs, method="residual")
        quad = _quadrature(np.asarray(obs.t, float), 3, 3)
        xq, uq = obs.state_at(quad.tq), obs.input_at(quad.tq)
        ev_node(quad.tq, xq, uq)
        cases = [lambda: ev_node(quad.tq, xq, uq), lambda: ev(quad.tq, xq, uq),
                 lambda: fit(problem, obs, method="residual")]
        with single_blas_thread():
            best = np.min([[timed(fn, 5, time.thread_time)[0] for fn in cases]
                           for _ in range(max(repeats, 5))], axis=0)
        jac, jac_g, full = best
        print(f"{name:16} {1e3 * jac:15.3f} ms {1e3 * jac_g:5.3f} ms {1e3 * full:5.2f} ms "
              f"{full / jac:9.1f} {full / jac_g:9.1f}")


def table_floor(repeats):
    """What the direct solver's algorithm cannot go below in NumPy (issue 16, sixth session).

    Each batched product, LAPACK call and Jacobian evaluation of one unicycle
    reduction, timed alone on the reduction's own arrays: the work that no
    rearrangement of the NumPy code around them removes.  Their sum is the
    reduction's floor; the rest of the reduction is elementwise passes,
    copies, checks and Python.
    """
    from scipy.linalg.lapack import dgeqrf, dpbtrf, dpbtrs
    from invoc.ioc import _residual_direct as D
    from invoc.ioc._residual_blocks import BlockEvaluator
    from invoc.ioc.residual import _evaluator
    print("\n3c. The floor of the direct solver's algorithm in NumPy (one unicycle fit, "
          "1000 samples; CPU time of the thread, each call alone, best of rounds)")
    _, problem, obs, _ = single_cases()[1]
    ev, ev_node = _evaluator(problem), BlockEvaluator(problem, group=1)
    fit(problem, obs, method="residual")
    n, k, d = ev.n, ev.k, 3
    quad = D._quadrature(np.asarray(obs.t, float), d, 3)
    xq, uq = D._samples_at(obs, quad)
    abar, bbar, phi, f = D._blocks_at(ev, obs, quad, None)
    At, A, b = D._residual_rows(quad, abar, bbar, phi, f, n, ev.m, k, None)
    K, G = At @ A, At @ b
    factor = D._CondensedCholesky(K, d, n, True)
    e = 2 * n
    Kinv = D._spd_inverse(np.ascontiguousarray(K[:, e:, e:]), 1.0)
    local = factor.solve_local(G)
    r = A @ local + b
    pairs = np.ascontiguousarray(local[:, :e])
    S = K[:, :e, :e] - K[:, :e, e:] @ factor.Z
    ab = D._assemble_banded(S, n, (quad.Ni + 1) * n)[:, :factor.nfree]
    rhs = np.ones((factor.nfree, k))
    # (label, call, calls per fit)
    parts = [
        ("K = A^T A", lambda: At @ A, 1), ("G = A^T b", lambda: At @ b, 1),
        ("K_ii^-1 from its triangular inverse", lambda: Kinv @ Kinv, 1),
        ("Z, V and the Schur complement", lambda: K[:, e:, :e] @ Kinv, 3),
        ("condensed right-hand sides", lambda: factor.V @ G[:, e:], 2),
        ("interior nodes", lambda: factor.Z @ pairs, 2),
        ("residuals A P", lambda: A @ local, 2), ("A^T r", lambda: At @ r, 1),
        ("dpbtrf", lambda: dpbtrf(ab), 1), ("dpbtrs", lambda: dpbtrs(factor.cb, rhs), 2),
        ("dgeqrf", lambda: dgeqrf(r.reshape(-1, k)), 1),
        ("Jacobians (the fit's evaluation)", lambda: ev(quad.tq, xq, uq), 1),
        ("state and input at the nodes", lambda: D._samples_at(obs, quad), 1)]
    whole = [lambda: ev_node(quad.tq, xq, uq),
             lambda: D.reduce_direct(ev, obs, quad.breaks, d, 3, True, None),
             lambda: fit(problem, obs, method="residual")]
    calls = [fn for _, fn, _ in parts] + whole
    with single_blas_thread():
        best = np.min([[timed(fn, 5, time.thread_time)[0] for fn in calls]
                       for _ in range(max(repeats, 5))], axis=0)
    floor = 0.0
    for (label, _, count), t in zip(parts, best):
        floor += count * t
        print(f"   {label:44} {count} x {1e3 * t:6.3f} ms")
    base, reduction, full = best[len(parts):]
    print(f"   floor of the reduction: {1e3 * floor:.3f} ms; the reduction {1e3 * reduction:.3f} "
          f"ms ({1e3 * (reduction - floor):.3f} ms elementwise passes, copies, checks and "
          f"Python); the fit {1e3 * full:.3f} ms")
    print(f"   baseline (Jacobians, one node per lane) {1e3 * base:.3f} ms: fit / baseline "
          f"{full / base:.1f}; floor / baseline {floor / base:.1f}; floor plus the fit around "
          f"the reduction {(floor + full - reduction) / base:.1f} (target <= 5)")


def first_fit_fresh_process():
    """Import, data and first fit in a new interpreter: the fit's own time includes
    building and compiling its CasADi Functions."""
    import subprocess
    import sys
    code = (
        "import time, numpy as np\n"
        "t0 = time.perf_counter()\n"
        "import invoc\n"
        "from invoc.systems import unicycle\n"
        "t1 = time.perf_counter()\n"
        "problem = unicycle()\n"
        "t = np.linspace(0, 10, 1000)\n"
        "x = np.column_stack([np.cos(t), np.sin(t), 0.1 * t])\n"
        "u = np.sin(t)[:, None]\n"
        "obs = invoc.Trajectory(t, x, u)\n"
        "t2 = time.perf_counter()\n"
        "invoc.fit(problem, obs, method='residual')\n"
        "t3 = time.perf_counter()\n"
        "invoc.fit(problem, obs, method='residual')\n"
        "t4 = time.perf_counter()\n"
        "print(t1 - t0, t3 - t2, t4 - t3)\n")
    env = dict(os.environ)
    src = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src")
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")])
    runs = [list(map(float, subprocess.run([sys.executable, "-c", code], env=env, check=True,
                                           capture_output=True, text=True).stdout.split()))
            for _ in range(3)]
    imp, first, second = np.min(runs, axis=0)
    print(f"\n4. Fresh process (best of 3): import invoc {1e3 * imp:.0f} ms; first unicycle "
          f"fit {1e3 * first:.1f} ms (target < 100 ms; functions built inside it); second "
          f"fit {1e3 * second:.1f} ms")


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
    table_other_systems(args.repeats)
    table_floor(args.repeats)
    first_fit_fresh_process()
    print(f"\nload average at the end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
