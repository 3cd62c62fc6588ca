"""DDP / iLQR against crocoddyl on its own unicycle, in the same process.

crocoddyl's ``ActionModelUnicycle`` (dt = 0.1, cost weights (10, 1)):
``x+ = (x + v cos(th) dt, y + v sin(th) dt, th + w dt)``, running cost
``0.5 (100 |x|^2 + |u|^2)``, terminal cost ``0.5 * 100 |x_T|^2``; T = 500 and
``x0 = (-1, -1, 1)``, zero initial inputs.  invoc states the same problem
with the features ``[|x|^2/2, |u|^2/2]``, terminal ``[|x|^2/2, 0]`` and the
weights ``(100, 1)``.  crocoddyl's unicycle gives no second derivatives of
its dynamics, so its DDP is a Gauss-Newton method like invoc's ``"ilqr"``;
invoc's full second-order ``"ddp"`` is timed as well, and iLQR with its
sweeps compiled to C (``ddp_options={"jit": True}``, needs a C compiler).

Printed: the optimal costs and their relative difference (target 1e-8), the
solve times (median of alternating repeats, compile excluded and reported
separately) and the ratio invoc / crocoddyl (target <= 3), for the default
and, with ``--horizons``, other horizons.  ``--figure DIR`` writes
``bench-ddp.png`` and ``bench-ddp.md`` (time against horizon).

Run:  python benchmarks/bench_ddp.py [--repeats 10] [--horizons 100 250 500 1000]
      [--figure docs/results]

crocoddyl is an optional benchmark dependency: ``pip install ".[bench]"``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import casadi as ca
import numpy as np

import invoc


def invoc_unicycle(T: int, dt: float = 0.1):
    return invoc.DiscreteOptimalControlProblem(
        dynamics=lambda k, x, u: [x[0] + ca.cos(x[2]) * u[0] * dt,
                                  x[1] + ca.sin(x[2]) * u[0] * dt, x[2] + u[1] * dt],
        basis=lambda k, x, u: [0.5 * ca.sumsqr(x), 0.5 * ca.sumsqr(u)],
        terminal_basis=lambda x: [0.5 * ca.sumsqr(x), 0],
        n_states=3, n_inputs=2, horizon=T, dt=dt, name="crocoddyl unicycle")


KEYS = ("ilqr", "ddp", "ilqr_jit")


def run(T: int, repeats: int) -> dict:
    import crocoddyl

    x0 = np.array([-1.0, -1.0, 1.0])
    weights = [100.0, 1.0]
    problem = invoc_unicycle(T)
    start = time.perf_counter()
    invoc.solve_forward(problem, weights, x0, method="ilqr")
    compile_ilqr = time.perf_counter() - start
    start = time.perf_counter()
    invoc.solve_forward(problem, weights, x0, method="ddp")
    compile_ddp = time.perf_counter() - start
    start = time.perf_counter()
    invoc.solve_forward(problem, weights, x0, method="ilqr", ddp_options={"jit": True})
    compile_jit = time.perf_counter() - start
    model = crocoddyl.ActionModelUnicycle()
    shooting = crocoddyl.ShootingProblem(x0, [model] * T, model)
    # One thread, like invoc: crocoddyl's default threads (all cores) spin on a
    # shared machine and made it ten times slower here.
    shooting.nthreads = 1

    times = {"crocoddyl": [], "ilqr": [], "ddp": [], "ilqr_jit": []}
    out = {}
    for _ in range(repeats):   # alternate, so that all three see the same load
        solver = crocoddyl.SolverDDP(shooting)
        solver.th_stop = 1e-18
        start = time.perf_counter()
        solver.solve([], [], 500)
        times["crocoddyl"].append(time.perf_counter() - start)
        out["crocoddyl"] = (solver.cost, solver.iter)
        for key, method, jit in (("ilqr", "ilqr", False), ("ddp", "ddp", False),
                                 ("ilqr_jit", "ilqr", True)):
            start = time.perf_counter()
            traj = invoc.solve_forward(problem, weights, x0, method=method,
                                       ddp_options={"jit": jit})
            times[key].append(time.perf_counter() - start)
            out[key] = (traj.stats.objective, traj.stats.iterations)
    med = {k: statistics.median(v) for k, v in times.items()}
    ref = out["crocoddyl"][0]
    return {"T": T, "cost_crocoddyl": ref, "iter_crocoddyl": out["crocoddyl"][1],
            "time_crocoddyl": med["crocoddyl"],
            **{f"cost_{m}": out[m][0] for m in KEYS},
            **{f"rel_{m}": abs(out[m][0] - ref) / abs(ref) for m in KEYS},
            **{f"iter_{m}": out[m][1] for m in KEYS},
            **{f"time_{m}": med[m] for m in KEYS},
            **{f"ratio_{m}": med[m] / med["crocoddyl"] for m in KEYS},
            "compile_ilqr": compile_ilqr, "compile_ddp": compile_ddp, "compile_jit": compile_jit}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--horizons", type=int, nargs="+", default=[500])
    ap.add_argument("--figure", default=None, help="folder for bench-ddp.png / .md")
    args = ap.parse_args()
    rows = [run(T, args.repeats) for T in args.horizons]
    head = ("T", "crocoddyl cost", "rel. diff iLQR / DDP", "iters croc/iLQR/DDP",
            "croc (s)", "iLQR (s)", "DDP (s)", "iLQR jit (s)", "iLQR/croc", "DDP/croc",
            "iLQR jit/croc")
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        lines.append(
            f"| {r['T']} | {r['cost_crocoddyl']:.10g} | {r['rel_ilqr']:.1e} / {r['rel_ddp']:.1e} | "
            f"{r['iter_crocoddyl']}/{r['iter_ilqr']}/{r['iter_ddp']} | "
            f"{r['time_crocoddyl']:.4f} | {r['time_ilqr']:.4f} | {r['time_ddp']:.4f} | "
            f"{r['time_ilqr_jit']:.4f} | {r['ratio_ilqr']:.2f} | {r['ratio_ddp']:.2f} | "
            f"{r['ratio_ilqr_jit']:.2f} |")
    table = "\n".join(lines)
    print(table)
    print("compile (first solve, s): " + ", ".join(
        f"T={r['T']}: iLQR {r['compile_ilqr']:.2f}, DDP {r['compile_ddp']:.2f}, "
        f"iLQR jit {r['compile_jit']:.2f}" for r in rows))
    if args.figure:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        os.makedirs(args.figure, exist_ok=True)
        Ts = [r["T"] for r in rows]
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
        for key, label in (("crocoddyl", "crocoddyl SolverDDP"), ("ilqr", "invoc iLQR"),
                           ("ddp", "invoc DDP (2nd order)"), ("ilqr_jit", "invoc iLQR, jit")):
            ax[0].loglog(Ts, [r[f"time_{key}"] for r in rows], "o-", label=label)
        ax[0].set_xlabel("horizon T")
        ax[0].set_ylabel("solve time (s, median)")
        ax[0].legend(fontsize=8)
        for key, label in (("ilqr", "iLQR / crocoddyl"), ("ddp", "DDP / crocoddyl"),
                           ("ilqr_jit", "iLQR jit / crocoddyl")):
            ax[1].semilogx(Ts, [r[f"ratio_{key}"] for r in rows], "o-", label=label)
        ax[1].axhline(3.0, color="r", ls="--", lw=1, label="target 3x")
        ax[1].set_xlabel("horizon T")
        ax[1].set_ylabel("time ratio")
        ax[1].legend(fontsize=8)
        fig.suptitle("Unicycle (crocoddyl's ActionModelUnicycle), same process")
        fig.tight_layout()
        fig.savefig(os.path.join(args.figure, "bench-ddp.png"), dpi=120)
        with open(os.path.join(args.figure, "bench-ddp.md"), "w") as fh:
            fh.write("# DDP / iLQR against crocoddyl (benchmarks/bench_ddp.py)\n\n" + table +
                     f"\n\nMedians of {args.repeats} alternating repeats on a shared, loaded "
                     "2-core machine; compile time excluded.\n")


if __name__ == "__main__":
    main()
