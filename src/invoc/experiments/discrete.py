"""The experiments of appendix C, and the discrete quadrotor IOC study.

``table-C.1``
    Eqs. (C.42)-(C.45): a double integrator with a quadratic cost, ``dt =
    0.01``, ``N = 500``, ``x0 = (1, 0)``, DDP from ``u = 0`` against the
    discrete Riccati recursion (C.39).  DDP converges in one iteration.
``fig-C.4``
    Eqs. (C.46)-(C.62): the double integrator with the smooth saturation
    (C.50) and the cost (C.51), ``dt = 0.01``, ``N = 1000``, ``x0 = (1, 0)``,
    for decreasing ``R`` (each solve warm-started from the previous one).  As
    ``R`` decreases the DDP solution approaches the switching curve ``x1 =
    -0.4446 x2 |x2|`` of the continuous problem with ``|u| <= 1`` (Fuller's
    problem); the figure is the phase portrait, the table the constant
    ``-x1 / (x2 |x2|)`` at the first switch and the iteration counts.
``quadrotor-discrete``
    The 13-state discrete quadrotor (:mod:`invoc.systems.discrete_quadrotor`,
    ``dt = 0.1``, ``T = 50``): the discrete residual method on exact
    discrete-optimal demonstrations (error and time), and the
    errors-in-variables method on demonstrations with noise ``1e-2`` on every
    state and input (error and standard errors), per trial.
"""

from __future__ import annotations

import os
import time

import casadi as ca
import numpy as np
import pandas as pd

from .runner import run_units, unit_seed
from .store import ResultStore

__all__ = ["table_c_1", "fig_c_4", "quadrotor_discrete", "saturated_double_integrator",
           "FULLER_CONSTANT", "TABLE_C1_PUBLISHED"]

#: The switching-curve constant of Fuller's problem (and of figure C.4).
FULLER_CONSTANT = 0.4446
#: Table C.1 as printed: (LQR, DDP).
TABLE_C1_PUBLISHED = (156.367, 156.366)


# ---------------------------------------------------------------------------
# Table C.1
# ---------------------------------------------------------------------------

def _table_c1_worker(unit: dict) -> dict:
    from ..discrete import DiscreteOptimalControlProblem
    from ..forward import solve_forward
    dt, N = unit["dt"], unit["N"]
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = np.array([[0.0], [dt]])
    Q, R, Qf = np.eye(2), 0.5, np.eye(2)
    x0 = np.array([1.0, 0.0])
    start = time.perf_counter()
    if unit["solver"] == "lqr":
        # Eq. (C.39) from P_N = 2 Qf: the cost (C.43) is x_N'Qf x_N + (1/2) sum(...),
        # i.e. (1/2) x_N'(2 Qf) x_N.
        P = 2.0 * Qf
        for _ in range(N):
            K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
            P = Q + A.T @ P @ (A - B @ K)
        cost, iterations = 0.5 * float(x0 @ P @ x0), 0
    else:
        problem = DiscreteOptimalControlProblem(
            dynamics=lambda k, x, u: ca.DM(A) @ x + ca.DM(B) @ u,
            basis=lambda k, x, u: [0.5 * ca.sumsqr(x), 0.5 * u[0] ** 2],
            terminal_basis=lambda x: [ca.sumsqr(x), 0],
            n_states=2, n_inputs=1, horizon=N, dt=dt)
        traj = solve_forward(problem, [1.0, R], x0, method="ddp")
        cost, iterations = traj.stats.objective, traj.stats.iterations
    return {"cost": cost, "iterations": iterations, "time_s": time.perf_counter() - start}


def table_c_1(out: str, *, trials: int = 1, systems=None, methods=None, jobs: int = 1,
              seed: int = 0, quick: bool = False, progress: bool = True) -> pd.DataFrame:
    """Table C.1: LQR against DDP on eqs. (C.42)-(C.45); writes table-C.1.md/.csv."""
    os.makedirs(out, exist_ok=True)
    units = [{"key": s, "solver": s, "dt": 0.01, "N": 500} for s in ("lqr", "ddp")]
    with ResultStore(os.path.join(out, "results.sqlite")) as store:
        df = run_units("table-C.1", {"dt": 0.01, "N": 500}, units, _table_c1_worker,
                       store=store, jobs=1, progress=progress)
    df.to_csv(os.path.join(out, "table-C.1.csv"), index=False)
    ok = df.set_index("solver")
    lines = ["# Table C.1: optimal costs for LQR and DDP (eqs. C.42-C.45, dt = 0.01, N = 500)",
             "",
             "| | LQR | DDP |", "| --- | --- | --- |"]
    if (df["status"] == "ok").all():
        lq, dd = ok.loc["lqr", "cost"], ok.loc["ddp", "cost"]
        lines += [f"| optimal cost, eq. (C.43) | {lq:.6f} | {dd:.6f} |",
                  f"| twice (C.43), the printed convention | {2 * lq:.3f} | {2 * dd:.3f} |",
                  f"| published | {TABLE_C1_PUBLISHED[0]} | {TABLE_C1_PUBLISHED[1]} |",
                  f"| DDP iterations | | {int(ok.loc['ddp', 'iterations'])} |",
                  "", f"Relative difference DDP - LQR: {abs(dd - lq) / lq:.1e}.",
                  "The printed values are twice the cost (C.43) as written.  The 0.001 "
                  "difference of the printed DDP value is not reproduced: DDP equals the "
                  "Riccati solution to rounding after one iteration, as section C.3.1 "
                  "proves."]
    else:
        lines.append("failed: " + "; ".join(df.loc[df["status"] != "ok", "reason"].astype(str)))
    with open(os.path.join(out, "table-C.1.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return df


# ---------------------------------------------------------------------------
# Figure C.4
# ---------------------------------------------------------------------------

def saturated_double_integrator(dt: float = 0.01, N: int = 1000, D: float = 0.5):
    """Eqs. (C.49)-(C.51): the discretized double integrator with the smooth
    saturation ``s(u)`` of (C.50); weights ``[1, R]`` on ``[x1^2/2, u^2/2]``."""
    from ..discrete import DiscreteOptimalControlProblem
    if not 0 < D < 1:
        raise ValueError(f"D must be in (0, 1), got {D!r}")

    def s(u):
        return ca.if_else(u > D, 1 - (1 - D) * ca.exp((-u + D) / (1 - D)),
                          ca.if_else(u < -D, -1 + (1 - D) * ca.exp((u + D) / (1 - D)), u))

    return DiscreteOptimalControlProblem(
        dynamics=lambda k, x, u: [x[0] + dt * x[1] + dt ** 2 / 2 * s(u[0]), x[1] + dt * s(u[0])],
        basis=lambda k, x, u: [0.5 * x[0] ** 2, 0.5 * u[0] ** 2],
        terminal_basis=lambda x: [0.5 * x[0] ** 2, 0],
        n_states=2, n_inputs=1, horizon=N, dt=dt, basis_names=("x1^2/2", "u^2/2"),
        name="saturated double integrator")


def _first_switches(x: np.ndarray, u: np.ndarray, count: int = 2) -> list[float]:
    """``-x1 / (x2 |x2|)`` where the input changes sign (the first ``count`` times)."""
    idx = np.flatnonzero(np.sign(u[1:]) != np.sign(u[:-1]))[:count] + 1
    return [float(-x[i, 0] / (x[i, 1] * abs(x[i, 1]))) for i in idx]


def _fig_c4_worker(unit: dict) -> dict:
    from ..forward import solve_forward
    problem = saturated_double_integrator(unit["dt"], unit["N"], unit["D"])
    u = None
    rows = []
    for R in unit["R"]:   # continuation: each R warm-started from the previous one
        traj = solve_forward(problem, [1.0, R], [1.0, 0.0], method="ddp", initial_inputs=u,
                             ddp_options={"max_iterations": 3000}, raise_on_failure=False)
        u = np.array(traj.u)
        sw = _first_switches(traj.x, u[:, 0])
        rows.append({"R": R, "success": bool(traj.stats.success),
                     "iterations": traj.stats.iterations, "cost": traj.stats.objective,
                     "switch_constant": sw[0] if sw else float("nan"),
                     "x1": traj.x[:, 0].tolist(), "x2": traj.x[:, 1].tolist()})
    return {"runs": rows}


def fig_c_4(out: str, *, trials: int = 1, systems=None, methods=None, jobs: int = 1,
            seed: int = 0, quick: bool = False, progress: bool = True) -> pd.DataFrame:
    """Figure C.4: phase portraits of the saturated double integrator for decreasing R."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out, exist_ok=True)
    Rs = [1.0, 1e-1, 1e-2] if quick else [1.0, 1e-1, 1e-2, 1e-3, 1e-4]
    unit = {"key": "sweep", "dt": 0.01, "N": 1000, "D": 0.5, "R": Rs}
    with ResultStore(os.path.join(out, "results.sqlite")) as store:
        raw = run_units("fig-C.4", {k: v for k, v in unit.items() if k != "key"}, [unit],
                        _fig_c4_worker, store=store, jobs=1, progress=progress)
    if raw.loc[0, "status"] != "ok":
        raise RuntimeError(f"fig-C.4 failed: {raw.loc[0, 'reason']}")
    runs = raw.loc[0, "runs"]
    df = pd.DataFrame([{k: v for k, v in r.items() if k not in ("x1", "x2")} for r in runs])
    df["status"] = "ok"
    df.to_csv(os.path.join(out, "fig-C.4.csv"), index=False)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for r in runs:
        ax.plot(r["x1"], r["x2"], lw=1.2, label=f"R = {r['R']:g}")
    v = np.linspace(-1.5, 1.5, 301)
    ax.plot(-FULLER_CONSTANT * v * np.abs(v), v, "r--", lw=1, label="x1 = -0.4446 x2|x2|")
    ax.set_xlabel("x1 (position)")
    ax.set_ylabel("x2 (velocity)")
    ax.set_xlim(-0.6, 1.1)
    ax.set_ylim(-1.6, 0.6)
    ax.legend(fontsize=8)
    ax.set_title("Fig. C.4: DDP on the saturated double integrator")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig-C.4.png"), dpi=120)
    plt.close(fig)
    lines = ["# Figure C.4: saturated double integrator (eqs. C.46-C.62), dt = 0.01, N = 1000, "
             "D = 0.5, x0 = (1, 0)", "",
             "| R | DDP iterations | cost (C.51) | -x1/(x2 abs(x2)) at the first switch |",
             "| --- | --- | --- | --- |"]
    for r in runs:
        lines.append(f"| {r['R']:g} | {r['iterations']}{'' if r['success'] else ' (failed)'} | "
                     f"{r['cost']:.6g} | {r['switch_constant']:.4f} |")
    lines += ["", f"The continuous problem's switching constant is {FULLER_CONSTANT} "
              "(Fuller's problem); the DDP solutions approach it as R decreases."]
    with open(os.path.join(out, "fig-C.4.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return df


# ---------------------------------------------------------------------------
# Discrete quadrotor IOC
# ---------------------------------------------------------------------------

#: Initial-state ranges of the demonstrations (:func:`quadrotor_initial_states`):
#: aggressive starts (tilts up to 2.5 rad, rates up to 3 rad/s).  With the mild
#: defaults (0.3 rad, 0.3 rad/s) the attitude weight's standard error at noise
#: 1e-2 is 4.9% for 3 demonstrations and 1.5% for 20; with these starts every
#: weight's is below 0.5% for 3 (docs/results/quadrotor-discrete.md).
QUADROTOR_DESIGN = {"offset": 2.0, "speed": 1.5, "tilt": 2.5, "rate": 3.0}


def _quadrotor_demonstration(problem, c, x0, hover):
    """A discrete-optimal demonstration: DDP from hover thrusts; the direct
    transcription where DDP stops at its largest regularization (some of the
    aggressive starts)."""
    from ..errors import ForwardSolveError
    from ..forward import solve_forward
    try:
        return solve_forward(problem, c, x0, method="ddp", initial_inputs=hover)
    except ForwardSolveError:
        return solve_forward(problem, c, x0, method="direct", initial_inputs=hover)


def _quadrotor_worker(unit: dict) -> dict:
    import warnings

    from ..discrete import DiscreteTrajectory
    from ..errors import IdentifiabilityWarning
    from ..forward import solve_forward
    from ..ioc import fit
    from ..systems.discrete_quadrotor import (QUADROTOR_WEIGHTS, QuadrotorParameters,
                                              discrete_quadrotor, quadrotor_initial_states)

    problem = discrete_quadrotor(dt=0.1, horizon=50)
    c = QUADROTOR_WEIGHTS
    rng = np.random.default_rng(unit_seed(unit["seed"], unit["trial"]))
    hover = np.full((50, 4), QuadrotorParameters().hover_thrust)
    x0s = quadrotor_initial_states(unit["demos"], seed=rng, **unit["design"])
    demos = [_quadrotor_demonstration(problem, c, x0, hover) for x0 in x0s]
    start = time.perf_counter()
    res = fit(problem, demos, method="residual")
    residual_time = time.perf_counter() - start
    sigma = unit["noise"]
    noisy = [DiscreteTrajectory(d.x + sigma * rng.normal(size=d.x.shape),
                                d.u + sigma * rng.normal(size=d.u.shape), dt=0.1)
             for d in demos]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        eiv = fit(problem, noisy, method="eiv", noise_levels=sigma)
        naive = fit(problem, noisy, method="residual")
    rel = lambda w: float(np.max(np.abs(w - c) / c))  # noqa: E731
    return {"residual_error": rel(res.weights), "residual_time_s": residual_time,
            "eiv_error": rel(eiv.weights), "eiv_time_s": eiv.elapsed,
            "eiv_max_se_rel": float(np.max(eiv.standard_errors / c)),
            "eiv_goodness_of_fit": eiv.goodness_of_fit,
            "residual_on_noisy_error": rel(naive.weights),
            "eiv_weights": eiv.weights.tolist(), "eiv_se": eiv.standard_errors.tolist()}


def quadrotor_discrete(out: str, *, trials: int = 5, systems=None, methods=None,
                       jobs: int = 1, seed: int = 0, quick: bool = False,
                       progress: bool = True) -> pd.DataFrame:
    """Residual and errors-in-variables IOC on the 13-state discrete quadrotor."""
    os.makedirs(out, exist_ok=True)
    demos = 2 if quick else 10
    config = {"demos": demos, "noise": 1e-2, "seed": seed, "design": QUADROTOR_DESIGN}
    units = [{"key": f"trial{i}", "trial": i, **config} for i in range(trials)]
    with ResultStore(os.path.join(out, "results.sqlite")) as store:
        df = run_units("quadrotor-discrete", config, units, _quadrotor_worker, store=store,
                       jobs=jobs, progress=progress)
    df.drop(columns=[c for c in ("eiv_weights", "eiv_se") if c in df]).to_csv(
        os.path.join(out, "quadrotor-discrete.csv"), index=False)
    ok = df[df["status"] == "ok"]
    lines = [f"# Discrete quadrotor IOC (13 states, dt = 0.1, T = 50, {demos} demonstrations "
             "per trial, noise 1e-2 on every state and input)", "",
             "| trial | residual error (exact data) | residual time (s) | EIV error (noisy) | "
             "EIV max SE / weight | EIV goodness of fit | EIV time (s) | residual error (noisy) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for _, r in ok.iterrows():
        lines.append(f"| {r['trial']} | {r['residual_error']:.1e} | {r['residual_time_s']:.3f} | "
                     f"{r['eiv_error']:.2%} | {r['eiv_max_se_rel']:.2%} | "
                     f"{r['eiv_goodness_of_fit']:.3f} | {r['eiv_time_s']:.1f} | "
                     f"{r['residual_on_noisy_error']:.2%} |")
    failed = df[df["status"] != "ok"]
    if len(failed):
        lines += ["", f"{len(failed)} trial(s) failed: " + "; ".join(failed["reason"].astype(str))]
    d = QUADROTOR_DESIGN
    lines += ["", "Errors are max over the weights of |c_hat - c| / c (normalization c[0] = 1).",
              f"Initial states: offsets up to {d['offset']:g} m, speeds up to {d['speed']:g} m/s, "
              f"tilts up to {d['tilt']:g} rad, rates up to {d['rate']:g} rad/s.",
              "Residual time: wall time of the worker's first residual fit, including the "
              "one-time compilation of the problem's derivative map; warm wall and CPU times "
              "are in benchmarks/bench_discrete_residual.py."]
    with open(os.path.join(out, "quadrotor-discrete.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return df
