"""Forward solver timings against a plain CasADi ``Opti`` transcription.

For the unicycle (eq. 2.48) and a random stable 5x3 LQR (eq. 2.40) this
prints the first-solve time (NLP build included), the repeated-solve time
with new weights (cached NLP, warm start from the previous solution), and
the same two figures for the same Legendre-Gauss-Radau discretization written
directly with ``casadi.Opti`` (weights as ``opti.parameter``, warm start by
``opti.set_initial`` from the previous solution), measured in the same run, the repeated solves of the two alternating.  The
ratio ours/baseline is the figure to watch.

Run:  python benchmarks/bench_forward.py [--repeats 20]
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np

from invoc import solve_forward
from invoc.forward.collocation import DEFAULT_IPOPT_OPTIONS, _radau_tables
from invoc.systems import linear_quadratic, unicycle


def opti_baseline(problem, x0, intervals=30, degree=8):
    """The LGR transcription of ``problem`` written directly with Opti."""
    n, m, k = problem.n_states, problem.n_inputs, problem.n_basis
    tau, C, w = _radau_tables(degree)
    h = (problem.tf - problem.t0) / intervals
    opti = ca.Opti()
    c = opti.parameter(k)
    X = opti.variable(n, intervals * degree + 1)
    U = opti.variable(m, intervals * degree)
    J = 0
    for i in range(intervals):
        for j in range(degree):
            col = i * degree + j
            t = problem.t0 + h * (i + tau[j])
            xdot = sum(C[r, j] * X[:, i * degree + r] for r in range(degree + 1)) / h
            opti.subject_to(xdot == problem.f(t, X[:, col + 1], U[:, col]))
            J += h * w[j] * ca.dot(c, problem.phi(t, X[:, col + 1], U[:, col]))
    opti.subject_to(X[:, 0] == x0)
    opti.minimize(J)
    opti.solver("ipopt", {"print_time": False, "expand": True}, dict(DEFAULT_IPOPT_OPTIONS))
    return opti, c, X, U


def time_both(problem, weight_sets, x0, repeats):
    """First solves, then repeated solves alternating invoc and Opti per weight set.

    Alternating puts both solvers under the same background load, which on
    a shared machine moves more than the difference being measured.
    """
    start = time.perf_counter()
    traj = solve_forward(problem, weight_sets[0], x0)
    first_ours = time.perf_counter() - start
    start = time.perf_counter()
    opti, c, X, U = opti_baseline(problem, x0)
    opti.set_value(c, weight_sets[0])
    sol = opti.solve()
    first_opti = time.perf_counter() - start
    t_ours, t_opti, it_ours, it_opti = [], [], [], []
    for wts in weight_sets[1:repeats + 1]:
        start = time.perf_counter()
        traj = solve_forward(problem, wts, x0, warm_start=traj)
        t_ours.append(time.perf_counter() - start)
        it_ours.append(traj.stats.iterations)
        start = time.perf_counter()
        opti.set_initial(X, sol.value(X))
        opti.set_initial(U, sol.value(U))
        opti.set_value(c, wts)
        sol = opti.solve()
        t_opti.append(time.perf_counter() - start)
        it_opti.append(sol.stats()["iter_count"])
    ours = (first_ours, float(np.median(t_ours)), float(np.mean(it_ours)), traj.stats.objective)
    base = (first_opti, float(np.median(t_opti)), float(np.mean(it_opti)),
            float(sol.value(opti.f)))
    return ours, base


def random_lqr(rng, n=5, m=3):
    while True:
        A = rng.normal(size=(n, n))
        A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
        B = rng.normal(size=(n, m))
        ctrb = np.hstack([np.linalg.matrix_power(A, i) @ B for i in range(n)])
        if np.linalg.matrix_rank(ctrb, tol=1e-8) == n:
            return A, B


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    A, B = random_lqr(rng)
    cases = [
        ("unicycle", unicycle(), 4, 3, np.array([1.5, -2.0, 0.7])),
        ("lqr 5x3", linear_quadratic(A, B), 8, 5, rng.normal(0, np.sqrt(5), 5)),
    ]
    print(f"{'problem':10s} {'solver':9s} {'first (ms)':>11s} {'repeat (ms)':>12s} "
          f"{'iters':>6s} {'cost':>16s}")
    for name, problem, k, n, x0 in cases:
        wsets = [np.concatenate([rng.uniform(0, 1, n), rng.uniform(0.05, 1, k - n)])
                 for _ in range(args.repeats + 1)]
        ours, base = time_both(problem, wsets, x0, args.repeats)
        for label, r in (("invoc", ours), ("Opti", base)):
            print(f"{name:10s} {label:9s} {1e3 * r[0]:11.1f} {1e3 * r[1]:12.2f} "
                  f"{r[2]:6.1f} {r[3]:16.10g}")
        print(f"{name:10s} {'ratio':9s} {ours[0] / base[0]:11.2f} {ours[1] / base[1]:12.2f}"
              "   (invoc / Opti)")


if __name__ == "__main__":
    main()
