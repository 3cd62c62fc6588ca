"""Figures 2.5 and 2.6, the scaling study and the noise robustness of chapter 2.

Every experiment here is a list of units (one method at one sweep value on
one system) run by :func:`~invoc.experiments.runner.run_units`, so it resumes
after an interruption and gives the same numbers for any number of jobs.
Choices the text leaves open, recorded here:

* fig-2.5: the walk-through's three cost functions are those of
  :func:`invoc.systems.walkthrough_trials` (the figure's values are not in
  the text).
* fig-2.7, fig-2.8, fig-2.9: :mod:`invoc.experiments.sweeps`.
* scaling: one LQR 5x3 system and true weights (trial 0), M initial states;
  the bi-level methods are run up to M = 10 (their cost is M forward solves
  per iteration).
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd

from ..systems import perfect_observation, walkthrough_trials
from ._plotting import log_axes as _log_axes
from ._plotting import pyplot as _pyplot
from ._plotting import run_in as _run
from ._plotting import save_png as _save
from .common import COLORS, LABELS, SYSTEM_LABELS, draw_trial, fit_and_evaluate, write_text
from .runner import unit_seed

__all__ = ["fig_2_5", "fig_2_6", "scaling", "noise_robustness"]

ITERATIVE = ("mombaur", "abbeel", "ratliff")


def _ok(df):
    return df[df["status"] == "ok"] if "status" in df else df


# ----------------------------------------------------------------- fig 2.5
def _walkthrough_worker(unit):
    trial = walkthrough_trials()[unit["cost"]]
    obs = perfect_observation(trial)
    rec = fit_and_evaluate(trial.problem, [obs], unit["method"], trial.weights,
                           quick=unit["quick"], seed=unit["seed"] + unit["cost"],
                           system="walkthrough")
    from ..metrics import predict
    pred = predict(trial.problem, rec["weights"], obs, forward_options={"method": "riccati"})
    t = np.linspace(obs.t0, obs.tf, 101)
    rec["observed_x"] = obs.state_at(t).tolist()
    rec["predicted_x"] = pred.state_at(t).tolist()
    return rec


def fig_2_5(out, *, trials, systems, methods, jobs, seed, quick, progress):
    """The walk-through: three observations (fig. 2.4) and each method's result (fig. 2.5)."""
    n_costs = len(walkthrough_trials())
    units = [{"key": f"{j}/{m}", "cost": j, "method": m, "seed": seed, "quick": quick}
             for j in range(n_costs) for m in methods]
    df = _run("fig-2.5", out, {"methods": list(methods), "seed": seed, "quick": quick},
              units, _walkthrough_worker, jobs, progress)
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(methods) + 1, figsize=(3.8 * (len(methods) + 1), 3.6))
    ok = _ok(df)
    for j, color in zip(range(n_costs), ("tab:red", "tab:green", "tab:blue")):
        rows = ok[ok["cost"] == j]
        if rows.empty:
            continue
        xo = np.asarray(rows.iloc[0]["observed_x"])
        axes[0].plot(xo[:, 0], xo[:, 1], color=color, label=f"cost {j + 1}")
        for a, method in enumerate(methods, start=1):
            r = rows[rows["method"] == method]
            if r.empty:
                continue
            xp = np.asarray(r.iloc[0]["predicted_x"])
            axes[a].plot(xo[:, 0], xo[:, 1], color=color, lw=3, alpha=0.35)
            axes[a].plot(xp[:, 0], xp[:, 1], "--", color=COLORS[method])
            axes[a].set_title(f"{LABELS[method]}: {int(r.iloc[0]['forward_problems'])} "
                              "forward solves", fontsize=9)
    axes[0].plot([xo[0, 0]], [xo[0, 1]], "o", color="green")
    axes[0].set_title("observations (fig. 2.4)")
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.set_xlabel("x1 (position)")
        ax.set_ylabel("x2 (velocity)")
        ax.grid(alpha=0.3)
    fig.suptitle("Walk-through (eqs. 2.41-2.47): observed (thick) and predicted (dashed)")
    fig.tight_layout()
    _save(fig, out, "fig-2.5", df)
    plt.close(fig)
    lines = ["| cost | method | true weights | learned weights (c1 = 1) | forward solves |"
             " trajectory error |", "|" + " --- |" * 6]
    for _, r in ok.iterrows():
        w = np.asarray(r["weights"], float)
        w = w / w[0] if w[0] != 0 else w
        lines.append(f"| {r['cost'] + 1} | {LABELS[r['method']]} | "
                     f"{np.array2string(np.asarray(r['true_weights']), precision=3)} | "
                     f"{np.array2string(w, precision=4)} | {r['forward_problems']} | "
                     f"{r['trajectory_error']:.2e} |")
    md = "\n".join(lines) + "\n"
    write_text(os.path.join(out, "fig-2.5.md"), md)
    df.attrs["markdown"] = md
    return df


# ----------------------------------------------------------------- fig 2.6
def fig_2_6(out, *, trials, systems, methods, jobs, seed, quick, progress):
    """Convergence histories of the iterative methods over all Table 2.1 trials.

    Runs the same units as ``table-2.1`` with the same configuration, so a
    finished ``table-2.1`` run in the same folder is read back, not redone.
    """
    from .table21 import table_2_1
    iterative = [m for m in methods if m in ITERATIVE]
    df = table_2_1(out, trials=trials, systems=systems, methods=methods, jobs=jobs,
                   seed=seed, quick=quick, progress=progress)
    plt = _pyplot()
    fig, axes = plt.subplots(len(systems), max(len(iterative), 1),
                             figsize=(4 * max(len(iterative), 1), 3 * len(systems)),
                             squeeze=False)
    measure = {"mombaur": "trajectory error", "abbeel": "margin", "ratliff": "feature error"}
    ok = _ok(df)
    for i, system in enumerate(systems):
        for j, method in enumerate(iterative):
            ax = axes[i, j]
            for _, r in ok[(ok["system"] == system) & (ok["method"] == method)].iterrows():
                h = np.array([v if v is not None else np.nan for v in r["history"]], float)
                h = np.where(h > 0, h, np.nan)
                if np.isfinite(h).any():
                    ax.semilogy(np.arange(1, len(h) + 1), h, color=COLORS[method], alpha=0.5)
            ax.set_title(f"{SYSTEM_LABELS[system]}: {LABELS[method]}", fontsize=9)
            ax.set_xlabel("iteration")
            ax.set_ylabel(measure[method])
            ax.grid(alpha=0.3)
    fig.tight_layout()
    df.attrs["artifacts"] = []
    _save(fig, out, "fig-2.6", df)
    plt.close(fig)
    df.attrs.pop("markdown", None)
    return df


# ----------------------------------------------------------------- scaling
def _scaling_worker(unit):
    import time

    from ..forward import solve_forward
    trial, _ = draw_trial("lqr", unit["seed"], 0)
    r = np.random.default_rng(unit_seed(unit["seed"], 10))
    x0s = r.normal(0.0, np.sqrt(5.0), (unit["M"], trial.problem.n_states))
    obs = [solve_forward(trial.problem, trial.weights, x0, method="riccati") for x0 in x0s]
    start = time.perf_counter()
    rec = fit_and_evaluate(trial.problem, obs, unit["method"], trial.weights,
                           quick=unit["quick"], seed=unit["seed"], system="lqr",
                           evaluate_on=obs[:1])
    rec["wall"] = time.perf_counter() - start
    return rec


def scaling(out, *, trials, systems, methods, jobs, seed, quick, progress):
    """Fit time against the number of pooled observations M, per method (section 2.4.4)."""
    Ms = [1, 2, 4] if quick else [1, 2, 5, 10, 30, 100, 300]
    units = [{"key": f"{m}/{M}", "method": m, "M": M, "seed": seed, "quick": quick}
             for m in methods for M in Ms if m == "residual" or M <= 10]
    config = {"methods": list(methods), "Ms": Ms, "seed": seed, "quick": quick}
    df = _run("scaling", out, config, units, _scaling_worker, jobs, progress)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ok = _ok(df)
    for method in methods:
        sub = ok[ok["method"] == method].sort_values("M")
        if sub.empty:
            continue
        ax.loglog(sub["M"], sub["computation"], "o-", color=COLORS[method], label=LABELS[method])
    Mref = np.array([min(Ms), max(Ms)], float)
    res = ok[ok["method"] == "residual"].sort_values("M")
    if not res.empty:
        base = float(res["computation"].iloc[-1]) / Mref[-1]
        ax.loglog(Mref, base * Mref, "k:", label="linear growth")
    ax.set_xlabel("number of observations M")
    ax.set_ylabel("fit time (s)")
    _log_axes(ax)
    ax.legend(fontsize=8)
    ax.set_title("Scaling with the number of observations (LQR 5x3)")
    fig.tight_layout()
    _save(fig, out, "scaling", df)
    plt.close(fig)
    return df


# ------------------------------------------------------- noise robustness
NOISE_METHODS = ("residual", "eiv", "eiv_positions", "mombaur", "abbeel", "ratliff")


def _noise_worker(unit):
    import time

    from ..ioc import fit
    from ..metrics import parameter_error
    from ..observe import from_samples, sample_trajectory
    trial, obs = draw_trial("unicycle", unit["seed"], unit["trial"])
    problem = trial.problem
    ranges = np.ptp(np.hstack([obs.x, obs.u]), axis=0)
    smp = sample_trajectory(obs, 0.01 * (obs.tf - obs.t0), noise_std=unit["noise"] * ranges,
                            seed=unit_seed(unit["seed"], 11, unit["trial"],
                                           int(round(1e9 * unit["noise"]))))
    method = unit["method"]
    if method in ("eiv", "eiv_positions"):
        data = smp if method == "eiv" else sample_trajectory(
            obs, 0.01 * (obs.tf - obs.t0), channels=["x1", "x2"],
            noise_std=unit["noise"] * ranges[:2],
            seed=unit_seed(unit["seed"], 11, unit["trial"], int(round(1e9 * unit["noise"]))))
        start = time.perf_counter()
        res = fit(problem, data, method="eiv")
        return {"computation": time.perf_counter() - start,
                "parameter_error": parameter_error(res.weights, trial.weights, "unit"),
                "parameter_error_first": parameter_error(res.weights, trial.weights, "first"),
                "goodness_of_fit": res.goodness_of_fit, "success": bool(res.success),
                "forward_problems": 0}
    rebuilt = from_samples(smp.t, smp.values[:, :3], smp.values[:, 3:], problem=problem)
    return fit_and_evaluate(problem, [rebuilt], method, trial.weights, quick=unit["quick"],
                            seed=unit["seed"] + unit["trial"], system="unicycle",
                            evaluate_on=[obs])


def noise_robustness(out, *, trials, systems, methods, jobs, seed, quick, progress):
    """Parameter error against noise for the residual, errors-in-variables and bi-level methods.

    Unicycle, samples every 1% of tf with Gaussian noise of standard deviation
    ``noise`` times each channel's range; the residual and bi-level methods
    learn from smoothing-spline reconstructions, the errors-in-variables
    method from the raw samples (all channels, and positions only).
    """
    noises = [0.0, 1e-3, 1e-2] if quick else [0.0, 1e-3, 1e-2, 5e-2]
    units = [{"key": f"{m}/{v:g}/{i}", "method": m, "noise": float(v), "trial": i,
              "seed": seed, "quick": quick}
             for m in methods for v in noises for i in range(trials)]
    config = {"methods": list(methods), "noises": noises, "trials": trials, "seed": seed,
              "quick": quick}
    df = _run("noise-robustness", out, config, units, _noise_worker, jobs, progress)
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    ok = _ok(df)
    floor = 1e-3 * min(v for v in noises if v > 0)
    for method in methods:
        sub = ok[ok["method"] == method]
        if sub.empty:
            continue
        x = sub.groupby("noise").mean(numeric_only=True)
        xs = np.where(x.index > 0, x.index, floor)
        style = "s--" if method == "eiv_positions" else "o-"
        axes[0].loglog(xs, x["parameter_error"], style, color=COLORS[method],
                       label=LABELS[method])
        axes[1].loglog(xs, x["computation"], style, color=COLORS[method], label=LABELS[method])
    axes[0].set_ylabel("parameter error (unit-norm weights)")
    axes[1].set_ylabel("fit time per observation (s)")
    for ax in axes:
        ax.set_xlabel(f"noise std / channel range (0 plotted at {floor:g})")
        _log_axes(ax)
    axes[0].legend(fontsize=8)
    fig.suptitle("Noise robustness on the unicycle (samples every 1% of tf)")
    fig.tight_layout()
    _save(fig, out, "noise-robustness", df)
    plt.close(fig)
    lines = ["| method | noise | parameter error (mean) | time (s) | trials | failed |",
             "| --- | --- | --- | --- | --- | --- |"]
    for (method, noise), g in df.groupby(["method", "noise"], sort=False):
        good = g[g["status"] == "ok"]
        pe = pd.to_numeric(good["parameter_error"], errors="coerce").mean()
        tm = pd.to_numeric(good["computation"], errors="coerce").mean()
        lines.append(f"| {LABELS[method]} | {noise:g} | {pe:.2e} | {tm:.3g} | {len(g)} | "
                     f"{int((g['status'] != 'ok').sum())} |")
    md = "\n".join(lines) + "\n"
    write_text(os.path.join(out, "noise-robustness.md"), md)
    df.attrs["markdown"] = md
    return df
