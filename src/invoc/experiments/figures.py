"""Figures 2.5-2.9 and the scaling study of chapter 2.

Every experiment here is a list of units (one method at one sweep value on
one system) run by :func:`~invoc.experiments.runner.run_units`, so it resumes
after an interruption and gives the same numbers for any number of jobs.
Choices the text leaves open, recorded here:

* fig-2.5: the walk-through's three cost functions are those of
  :func:`invoc.systems.walkthrough_trials` (the figure's values are not in
  the text).
* fig-2.7: one boundary condition per system (trial 0 of the seed); ``d``
  has a uniformly random direction and norm ``||d||`` swept; LQR and
  unicycle use the Fourier basis (2.39) with frequencies 1 and 2 on each
  component of ``[x; u]``; the elastica adds the next two orders of its own
  basis (2.50).  Perturbed observations come from collocation on a 40 x 9
  mesh (relative cost accuracy about 1e-10, which floors the errors at the
  smallest perturbations, as the forward solver did in the dissertation).
* fig-2.8: LQR ``A + A_p`` with ``A_p`` N(0,1) scaled to spectral radius
  ``eps``; unicycle speed and elastica length ``1 + eps`` with
  ``eps ~ U(0, delta)``; ``delta`` swept.
* fig-2.9: (a) exact samples at period ``h`` rebuilt by interpolating cubic
  splines; (b) period 1% of tf, Gaussian noise with standard deviation
  ``sigma`` times each channel's range, rebuilt by smoothing splines with
  the smoothing chosen by generalized cross-validation.
* scaling: one LQR 5x3 system and true weights (trial 0), M initial states;
  the bi-level methods are run up to M = 10 (their cost is M forward solves
  per iteration).
"""

from __future__ import annotations

import os
from functools import lru_cache

import numpy as np
import pandas as pd

from ..systems import perfect_observation, walkthrough_trials
from .common import COLORS, LABELS, SYSTEM_LABELS, draw_trial, fit_and_evaluate
from .runner import run_units, unit_seed
from .store import ResultStore

__all__ = ["fig_2_5", "fig_2_6", "fig_2_7", "fig_2_8", "fig_2_9", "scaling"]

ITERATIVE = ("mombaur", "abbeel", "ratliff")

#: Caps on the bi-level methods in the fig-2.7 and fig-2.9 sweeps: Mombaur's
#: search on noisy elastica observations, where many forward solves fail
#: (each failure spending IPOPT's full iteration budget), ran for more than
#: ten minutes per unit; 300 evaluations and 200 IPOPT iterations per forward
#: solve bound it without changing the converged results elsewhere.
SWEEP_CAPS = {"mombaur": {"max_evaluations": 300}}
SWEEP_FORWARD = {"ipopt_options": {"max_iter": 200}}


def _sweep_options(method: str, quick: bool) -> dict:
    if method == "residual":
        return {}
    caps = {} if quick else SWEEP_CAPS.get(method, {})    # quick mode's caps are smaller
    return {**caps, "forward_options": SWEEP_FORWARD}


def _pyplot():
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover
        raise ImportError("the figures need matplotlib: pip install 'invoc[plot]'") from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _log_axes(ax):
    """Grid, and no minor tick labels (they collide on short log ranges)."""
    from matplotlib.ticker import NullFormatter
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.grid(True, which="both", alpha=0.3)


def _run(name, out, config, units, worker, jobs, progress):
    os.makedirs(out, exist_ok=True)
    with ResultStore(os.path.join(out, "results.sqlite")) as store:
        return run_units(name, config, units, worker, store=store, jobs=jobs, progress=progress)


def _save(fig, out, name, df):
    path = os.path.join(out, f"{name}.png")
    fig.savefig(path, dpi=130, bbox_inches="tight")
    df.attrs.setdefault("artifacts", []).append(path)
    return path


def _ok(df):
    return df[df["status"] == "ok"] if "status" in df else df


def _sweep_plot(df, out, name, param, xlabel, metrics, systems, methods, title):
    """One column per system, one row per metric, one line per method (log-log)."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(metrics), len(systems), figsize=(4.2 * len(systems),
                                                                  3.3 * len(metrics)),
                             squeeze=False)
    ok = _ok(df)
    for j, system in enumerate(systems):
        for i, (metric, label) in enumerate(metrics):
            ax = axes[i, j]
            for method in methods:
                sub = ok[(ok["system"] == system) & (ok["method"] == method)]
                if sub.empty:
                    continue
                g = sub.groupby(param)[metric].mean()
                g = g[np.isfinite(g) & (g > 0)]
                ax.loglog(g.index, g.values, "o-", color=COLORS[method], label=LABELS[method])
            ax.set_xlabel(xlabel)
            ax.set_ylabel(label)
            _log_axes(ax)
            if i == 0:
                ax.set_title(SYSTEM_LABELS.get(system, system))
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, out, name, df)
    plt.close(fig)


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
    with open(os.path.join(out, "fig-2.5.md"), "w") as fh:
        fh.write(md)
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


# ----------------------------------------------------------------- fig 2.7
@lru_cache(maxsize=16)
def _perturbed_observation(system, seed, magnitude):
    from ..forward import solve_forward
    from ..systems.perturbations import (elastica_higher_order_terms,
                                         fourier_perturbation_basis, random_perturbation,
                                         with_perturbed_cost)
    trial, nominal = draw_trial(system, seed, 0)
    p = trial.problem
    if system == "elastica":
        rho, size = elastica_higher_order_terms(p.n_basis)
    else:
        rho, size = fourier_perturbation_basis(p.n_states, p.n_inputs)
    d = random_perturbation(np.random.default_rng(unit_seed(seed, 7, size)), size, magnitude)
    true_problem = with_perturbed_cost(p, rho)
    w = np.concatenate([trial.weights, d])
    xf = trial.xf if p.terminal == "fixed" else None
    # The direct method on a fine mesh, not the indirect one: with 17-33
    # basis functions the BVP of the perturbed LQR needed meshes that took up
    # to 6 minutes per observation, and large perturbations of the terms in
    # u make H non-convex in u, where the indirect method cannot eliminate u.
    obs = solve_forward(true_problem, w, trial.x0, xf, intervals=40, degree=9,
                        warm_start=nominal)
    kind = "collocation 40x9"
    return trial, obs, kind


def _perturbation_worker(unit):
    trial, obs, kind = _perturbed_observation(unit["system"], unit["seed"], unit["magnitude"])
    rec = fit_and_evaluate(trial.problem, [obs], unit["method"], trial.weights,
                           quick=unit["quick"], seed=unit["seed"], system=unit["system"],
                           options=_sweep_options(unit["method"], unit["quick"]))
    rec["observation"] = kind
    return rec


def _grid(quick, full, fast):
    return list(fast if quick else full)


def fig_2_7(out, *, trials, systems, methods, jobs, seed, quick, progress):
    """Feature and trajectory error against the perturbation size ``||d||`` (fig. 2.7)."""
    mags = _grid(quick, np.logspace(-4, 0, 5), [1e-3, 1e-1])
    units = [{"key": f"{s}/{m}/{v:.3e}", "system": s, "method": m, "magnitude": float(v),
              "seed": seed, "quick": quick} for s in systems for v in mags for m in methods]
    config = {"systems": list(systems), "methods": list(methods), "mags": mags, "seed": seed,
              "quick": quick, "caps": [SWEEP_CAPS, SWEEP_FORWARD]}
    df = _run("fig-2.7", out, config, units, _perturbation_worker, jobs, progress)
    _sweep_plot(df, out, "fig-2.7", "magnitude", "perturbation ||d||",
                [("feature_error", "feature error"), ("trajectory_error", "trajectory error")],
                systems, methods, "Perturbed cost (eqs. 2.38-2.39)")
    return df


# ----------------------------------------------------------------- fig 2.8
def _inaccurate_observation(system, seed, delta):
    from ..forward import solve_forward
    from ..systems import elastica, linear_quadratic, unicycle
    trial, nominal = draw_trial(system, seed, 0)
    r = np.random.default_rng(unit_seed(seed, 8, int(round(1e6 * delta))))
    if system == "lqr":
        Ap = r.normal(size=trial.extra["A"].shape)
        Ap *= delta / np.max(np.abs(np.linalg.eigvals(Ap)))
        true = linear_quadratic(trial.extra["A"] + Ap, trial.extra["B"], trial.problem.tf)
        return trial, solve_forward(true, trial.weights, trial.x0, method="riccati")
    eps = delta * r.uniform()
    if system == "unicycle":
        true = unicycle(trial.problem.tf, speed=1.0 + eps)
        xf = None
    else:
        true = elastica(trial.problem.n_basis, length=1.0 + eps)
        xf = trial.xf
    seed_traj = solve_forward(true, trial.weights, trial.x0, xf, warm_start=nominal)
    return trial, solve_forward(true, trial.weights, trial.x0, xf, method="indirect",
                                warm_start=seed_traj)


def _dynamics_worker(unit):
    trial, obs = _inaccurate_observation(unit["system"], unit["seed"], unit["delta"])
    return fit_and_evaluate(trial.problem, [obs], unit["method"], trial.weights,
                            quick=unit["quick"], seed=unit["seed"], system=unit["system"])


def fig_2_8(out, *, trials, systems, methods, jobs, seed, quick, progress):
    """Trajectory prediction error under inaccurate dynamics (fig. 2.8)."""
    deltas = _grid(quick, np.logspace(-4, -1, 4), [1e-3, 1e-1])
    units = [{"key": f"{s}/{m}/{v:.3e}", "system": s, "method": m, "delta": float(v),
              "seed": seed, "quick": quick} for s in systems for v in deltas for m in methods]
    config = {"systems": list(systems), "methods": list(methods), "deltas": deltas,
              "seed": seed, "quick": quick}
    df = _run("fig-2.8", out, config, units, _dynamics_worker, jobs, progress)
    _sweep_plot(df, out, "fig-2.8", "delta", "model perturbation size",
                [("trajectory_error", "trajectory error"), ("parameter_error", "parameter error")],
                systems, methods, "Inaccurate dynamics (section 2.4.3)")
    return df


# ----------------------------------------------------------------- fig 2.9
def _sampled_worker(unit):
    from ..observe import from_samples, sample_trajectory
    trial, obs = draw_trial(unit["system"], unit["seed"], 0)
    span = obs.tf - obs.t0
    if unit["mode"] == "period":
        smp = sample_trajectory(obs, unit["value"] * span)
        smoothing = 0.0
    else:
        ranges = np.ptp(np.hstack([obs.x, obs.u]), axis=0)
        smp = sample_trajectory(obs, 0.01 * span, noise_std=unit["value"] * ranges,
                                seed=unit_seed(unit["seed"], 9, int(round(1e9 * unit["value"]))))
        smoothing = "auto"
    n = trial.problem.n_states
    rebuilt = from_samples(smp.t, smp.values[:, :n], smp.values[:, n:], problem=trial.problem,
                           smoothing=smoothing)
    return fit_and_evaluate(trial.problem, [rebuilt], unit["method"], trial.weights,
                            quick=unit["quick"], seed=unit["seed"], system=unit["system"],
                            evaluate_on=[obs], options=_sweep_options(unit["method"], unit["quick"]))


def fig_2_9(out, *, trials, systems, methods, jobs, seed, quick, progress):
    """Parameter error against sample period (a) and noise level (b) (fig. 2.9)."""
    periods = _grid(quick, [0.001, 0.0025, 0.01, 0.025], [0.002, 0.02])
    noises = _grid(quick, [1e-4, 1e-3, 1e-2, 5e-2], [1e-4, 1e-2])
    units = []
    for s in systems:
        for m in methods:
            units += [{"key": f"{s}/{m}/period/{v:g}", "system": s, "method": m,
                       "mode": "period", "value": float(v), "seed": seed, "quick": quick}
                      for v in periods]
            units += [{"key": f"{s}/{m}/noise/{v:g}", "system": s, "method": m,
                       "mode": "noise", "value": float(v), "seed": seed, "quick": quick}
                      for v in noises]
    config = {"systems": list(systems), "methods": list(methods), "periods": periods,
              "noises": noises, "seed": seed, "quick": quick,
              "caps": [SWEEP_CAPS, SWEEP_FORWARD]}
    df = _run("fig-2.9", out, config, units, _sampled_worker, jobs, progress)
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(systems), figsize=(4.2 * len(systems), 6.6), squeeze=False)
    ok = _ok(df)
    for j, system in enumerate(systems):
        for i, (mode, xlabel) in enumerate((("period", "sample period / tf"),
                                            ("noise", "noise std / channel range"))):
            ax = axes[i, j]
            for method in methods:
                sub = ok[(ok["system"] == system) & (ok["method"] == method) & (ok["mode"] == mode)]
                if sub.empty:
                    continue
                g = sub.groupby("value")["parameter_error"].mean()
                g = g[g > 0]
                ax.loglog(g.index, g.values, "o-", color=COLORS[method], label=LABELS[method])
            ax.set_xlabel(xlabel)
            ax.set_ylabel("parameter error")
            _log_axes(ax)
            ax.set_title(f"{SYSTEM_LABELS[system]}: ({'ab'[i]}) {mode}", fontsize=9)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Sampled (a) and noisy sampled (b) observations, cubic splines (fig. 2.9)")
    fig.tight_layout()
    _save(fig, out, "fig-2.9", df)
    plt.close(fig)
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
    with open(os.path.join(out, "noise-robustness.md"), "w") as fh:
        fh.write(md)
    df.attrs["markdown"] = md
    return df
