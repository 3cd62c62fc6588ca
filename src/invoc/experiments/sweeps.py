"""Figures 2.7-2.9: each method's error against a perturbation's size, over trials.

Each figure is a sweep: one unit per (system, method, sweep value, trial),
run by :func:`~invoc.experiments.runner.run_units`, so it resumes after an
interruption, gives the same numbers for any ``--jobs``, and more trials can
be added to a finished run (the configuration does not include the number of
trials, systems or methods: a unit's result depends on its own parameters
only).  The curves are the **mean** over a point's trials (the dissertation
plots "average error", fig. 2.8's caption), the shaded band the **minimum to
maximum** over the same trials; the tables written beside each figure
(``NAME.md``, ``NAME.csv``) give, per point, the trials, the failed ones,
and the mean, median, minimum and maximum, so every sentence about a figure
can be checked against its numbers.  Failed units (a forward solve or a fit
that raised) are counted there and left out of the statistics.

Choices the text leaves open, recorded here:

* fig-2.7: one boundary condition per system (trial 0 of the seed), as the
  text says ("one particular set of boundary conditions"); a trial is one
  perturbation direction ``d``, uniformly random, with ``||d||`` swept (the
  same direction at every ``||d||``).  LQR and unicycle use the Fourier
  basis (2.39) with frequencies 1 and 2 on each component of ``[x; u]``; the
  elastica adds the next two orders of its own basis (2.50).  Perturbed
  observations come from collocation on a 40 x 9 mesh (relative cost
  accuracy about 1e-10, which floors the errors at the smallest
  perturbations, as the forward solver did in the dissertation).
* fig-2.8: a trial is a Table 2.1 trial (system, true weights, boundary
  conditions) with its own model error: LQR ``A + A_p`` with ``A_p`` N(0,1)
  scaled to spectral radius ``delta``; unicycle speed ``1 + eps``; elastica
  a rod of length ``1 + eps`` (horizon ``1 + eps``, the stiffness profile
  along the physical arc length) between the nominal rod's clamps, observed
  in normalized arc length (:func:`invoc.systems.perturbations.rescale_arc_length`);
  ``eps ~ U(0, delta)``, ``delta`` swept.
* fig-2.9: a trial is a Table 2.1 trial and, in (b), its own noise draw.
  (a) exact samples at period ``h`` rebuilt by interpolating cubic splines;
  (b) period 1% of tf, Gaussian noise with standard deviation ``sigma``
  times each channel's range, rebuilt by smoothing splines with the
  smoothing chosen by generalized cross-validation.  ``residual_free`` is
  the residual method without ``p(tf) = 0`` (the dissertation's problem
  2.34 leaves ``z(tf)`` free; imposing it is our addition), run on the
  free-endpoint systems only.
* The bi-level methods' forward solves stop after :data:`SWEEP_FORWARD`'s
  IPOPT iterations (counted as failed) in all three figures; Mombaur's
  evaluations are capped by :data:`SWEEP_CAPS` in fig-2.7 and fig-2.9, not
  in fig-2.8; the results README states where the cap sets a floor.
"""

from __future__ import annotations

import os
from functools import lru_cache

import numpy as np
import pandas as pd

from .protocols import INNER_LOOP_FORWARD
from .common import (COLORS, LABELS, SYSTEM_LABELS, count_range, draw_trial, fit_and_evaluate,
                     write_csv, write_text)
from ._plotting import log_axes as _log_axes
from ._plotting import pyplot as _pyplot
from ._plotting import run_in as _run
from ._plotting import save_png as _save
from .runner import unit_seed

__all__ = ["fig_2_7", "fig_2_8", "fig_2_9", "sweep_summary", "render_stored", "SWEEP_CAPS", "SWEEP_FORWARD",
           "SWEEP_METHODS", "STATISTICS"]

#: Caps on the bi-level methods in the fig-2.7 and fig-2.9 sweeps: Mombaur's
#: search on noisy elastica observations, where many forward solves fail
#: (each failure spending IPOPT's full iteration budget), ran for more than
#: ten minutes per unit; 300 evaluations and 200 IPOPT iterations per forward
#: solve bound it.  Where the cap sets a floor (Mombaur's LQR searches need
#: about 800 evaluations, Table 2.1) the results README says so under the figure.
SWEEP_CAPS = {"mombaur": {"max_evaluations": 300}}
SWEEP_FORWARD = {"ipopt_options": {"max_iter": 200}, **INNER_LOOP_FORWARD}

#: Variants of a method plotted as their own curve: name -> (method, options).
VARIANTS = {"residual_free": ("residual", {"transversality": False})}
SWEEP_METHODS = ("mombaur", "abbeel", "ratliff", "residual", "residual_free")
_LABELS = {**LABELS, "residual_free": "Residual, z(tf) free (eq. 2.34)"}
_COLORS = {**COLORS, "residual_free": "magenta"}
_STYLES = {"residual_free": "s--"}
#: The per-point statistics of the tables; the curves are the mean, the band min to max.
STATISTICS = ("mean", "median", "min", "max")


def _options(method: str, quick: bool, capped: bool) -> dict:
    """IPOPT's iteration cap for every bi-level forward solve; the evaluation cap if ``capped``."""
    if method == "residual":
        return {}
    caps = SWEEP_CAPS.get(method, {}) if capped and not quick else {}   # quick: smaller caps
    return {**caps, "forward_options": SWEEP_FORWARD}


def _fit(unit, trial, observations, *, capped, evaluate_on=None):
    """One method (or variant) on one unit's observations, measured as Table 2.1 does."""
    method, extra = VARIANTS.get(unit["method"], (unit["method"], {}))
    options = {**_options(method, unit["quick"], capped), **extra}
    rec = fit_and_evaluate(trial.problem, observations, method, trial.weights,
                           quick=unit["quick"], seed=unit["seed"] * 100003 + unit["trial"],
                           system=unit["system"], evaluate_on=evaluate_on, options=options)
    return rec


def _units(systems, methods, values, trials, seed, quick, **fields):
    """Every (system, method, value, trial) unit; ``fields`` are added to each.

    Trial-major: an interrupted run has about as many trials at every point
    (so a shorter ``trials`` reads a complete figure back), and the methods
    of one trial and value are adjacent, so that a worker process computes
    their shared observation once (the workers cache it).
    """
    return [{"key": f"{s}/{m}/{v:.6e}/{i}", "system": s, "method": m, "value": float(v),
             "trial": i, "seed": seed, "quick": quick, **fields}
            for i in range(trials) for s in systems for v in values for m in methods
            if not (m in VARIANTS and s == "elastica")]    # fixed end: nothing to leave free


# ----------------------------------------------------------- statistics
def sweep_summary(df: pd.DataFrame, metrics, by=()) -> pd.DataFrame:
    """Per system, ``by`` columns, method and sweep value: trials and the statistics.

    Returns one row per point with ``trials`` (units), ``failed`` (units
    that raised), and for each metric ``{metric}_n`` (finite values among
    the finished units: a failed prediction gives none),
    ``{metric}_{stat}`` for each of :data:`STATISTICS` and
    ``{metric}_trial0``, trial 0's value alone (so that methods with
    different numbers of finished trials can be compared on one trial).
    """
    keys = ["system", *by, "method", "value"]
    rows = []
    for point, g in df.groupby(keys, sort=False):
        ok = g[g["status"] == "ok"] if "status" in g else g
        row = dict(zip(keys, point))
        row["trials"] = len(g)
        row["failed"] = len(g) - len(ok)
        for metric in metrics:
            v = pd.to_numeric(ok[metric], errors="coerce") if metric in ok else pd.Series([])
            v = v[np.isfinite(v)].to_numpy(float)
            row[f"{metric}_n"] = len(v)
            for stat in STATISTICS:
                row[f"{metric}_{stat}"] = float(getattr(np, stat)(v)) if len(v) else np.nan
            # Trial 0 alone: the trial every method has first (units run trial-major).
            first = ok[ok["trial"] == 0][metric] if "trial" in ok and metric in ok else []
            first = pd.to_numeric(pd.Series(first), errors="coerce")
            row[f"{metric}_trial0"] = float(first.iloc[0]) if len(first) else np.nan
        rows.append(row)
    out = pd.DataFrame(rows)
    # Systems and methods in the order the units list them, values increasing.
    order = {c: {v: i for i, v in enumerate(pd.unique(df[c]))} for c in ("system", "method")}
    rank = [out[c].map(order[c]) for c in ("system", "method")]
    out = out.assign(_s=rank[0], _m=rank[1])
    return (out.sort_values(["_s", *by, "_m", "value"], kind="stable")
            .drop(columns=["_s", "_m"]).reset_index(drop=True))


def _band(ax, sub, metric, method):
    """The mean (line) and the min-max band of ``method`` on one axis (log-log)."""
    sub = sub.sort_values("value")
    x = sub["value"].to_numpy(float)
    mean, lo, hi = (sub[f"{metric}_{s}"].to_numpy(float) for s in ("mean", "min", "max"))
    good = np.isfinite(mean) & (mean > 0)
    if not good.any():
        return
    lo_n, hi_n = int(sub["trials"].min()), int(sub["trials"].max())
    n = f"{lo_n}" if lo_n == hi_n else f"{lo_n}-{hi_n}"
    ax.loglog(x[good], mean[good], _STYLES.get(method, "o-"), color=_COLORS[method],
              label=f"{_LABELS[method]}, {n} trial{'s' if hi_n > 1 else ''}", ms=4)
    positive = mean[good][mean[good] > 0]
    floor = 1e-3 * positive.min()
    ax.fill_between(x[good], np.maximum(lo[good], floor), hi[good], color=_COLORS[method],
                    alpha=0.12, lw=0)


def _write_tables(summary: pd.DataFrame, out: str, name: str, metrics, xlabel: str,
                  caption: str, by=()) -> str:
    """``name``.csv (every column) and ``name``.md (one table per metric), atomically."""
    write_csv(os.path.join(out, f"{name}.csv"), summary)
    lines = [f"# {name}: the numbers of the figure", "", caption, ""]
    for metric, label in metrics:
        lines += [f"## {label}", "",
                  "| system | " + "".join(f"{b} | " for b in by) + f"method | {xlabel} | "
                  "trials | failed | mean | median | min | max | trial 0 |",
                  "|" + " --- |" * (10 + len(by))]
        for _, r in summary.iterrows():
            stats = " | ".join(f"{r[f'{metric}_{s}']:.2e}" if np.isfinite(r[f"{metric}_{s}"])
                               else "n/a" for s in (*STATISTICS, "trial0"))
            missing = r["trials"] - r["failed"] - r[f"{metric}_n"]
            failed = f"{r['failed']}" + (f" (+{missing} without a value)" if missing else "")
            lines.append(f"| {SYSTEM_LABELS.get(r['system'], r['system'])} | "
                         + "".join(f"{r[b]} | " for b in by)
                         + f"{_LABELS[r['method']]} | {r['value']:.3g} | {r['trials']} | "
                         f"{failed} | {stats} |")
        lines.append("")
    md = "\n".join(lines)
    write_text(os.path.join(out, f"{name}.md"), md)
    return md


def _finish(df, out, name, metrics, xlabel, title, systems, methods, caption):
    """Summary, the figure (one column per system, one row per metric) and its tables."""
    summary = sweep_summary(df, [m for m, _ in metrics])
    plt = _pyplot()
    fig, axes = plt.subplots(len(metrics), len(systems),
                             figsize=(4.2 * len(systems), 3.3 * len(metrics)), squeeze=False)
    for j, system in enumerate(systems):
        for i, (metric, label) in enumerate(metrics):
            ax = axes[i, j]
            for method in methods:
                sub = summary[(summary["system"] == system) & (summary["method"] == method)]
                if not sub.empty:
                    _band(ax, sub, metric, method)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f"{label} (mean, min-max)")
            _log_axes(ax)
            if i == 0:
                ax.set_title(SYSTEM_LABELS.get(system, system))
                ax.legend(fontsize=6.5)
    fig.suptitle(title)
    fig.tight_layout()
    df.attrs["artifacts"] = [os.path.join(out, f"{name}.{ext}") for ext in ("md", "csv")]
    _save(fig, out, name, df)
    plt.close(fig)
    df.attrs["markdown"] = _write_tables(summary, out, name, metrics, xlabel, caption)
    df.attrs["summary"] = summary
    return df


def _caption(df, what):
    trials = df.groupby(["system", "method", "value"])["trial"].nunique()
    return (f"{what} Mean, median, minimum and maximum over each point's trials "
            f"({count_range(trials)} per point; failed units counted, not averaged), "
            "and trial 0 alone. The figure's curves are the means, its bands minimum to maximum.")


# ----------------------------------------------------------------- fig 2.7
@lru_cache(maxsize=64)
def _perturbed_observation(system, seed, magnitude, index):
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
    d = random_perturbation(np.random.default_rng(unit_seed(seed, 7, size, index)), size,
                            magnitude)
    true_problem = with_perturbed_cost(p, rho)
    w = np.concatenate([trial.weights, d])
    xf = trial.xf if p.terminal == "fixed" else None
    # The direct method on a fine mesh, not the indirect one: with 17-33
    # basis functions the BVP of the perturbed LQR needed meshes that took up
    # to 6 minutes per observation, and large perturbations of the terms in
    # u make H non-convex in u, where the indirect method cannot eliminate u.
    obs = solve_forward(true_problem, w, trial.x0, xf, intervals=40, degree=9,
                        warm_start=nominal)
    return trial, obs


def _perturbation_worker(unit):
    trial, obs = _perturbed_observation(unit["system"], unit["seed"], unit["value"],
                                        unit["trial"])
    return _fit(unit, trial, [obs], capped=True)


def _grid(quick, full, fast):
    return [float(v) for v in (fast if quick else full)]


FIG_2_7_METRICS = [("feature_error", "feature error"), ("trajectory_error", "trajectory error")]


def _config_2_7(seed, quick):
    mags = _grid(quick, np.logspace(-4, 0, 5), [1e-3, 1e-1])
    return {"mags": mags, "seed": seed, "quick": quick, "caps": [SWEEP_CAPS, SWEEP_FORWARD],
            "trial": "perturbation direction at trial 0's boundary condition"}


def _render_2_7(df, out, systems, methods):
    return _finish(df, out, "fig-2.7", FIG_2_7_METRICS, "perturbation ||d||",
                   "Perturbed cost (eqs. 2.38-2.39): mean and min-max over trials",
                   systems, methods, _caption(df, "Fig. 2.7: one boundary condition per "
                                              "system, one random direction of d per trial."))


def fig_2_7(out, *, trials, systems, methods, jobs, seed, quick, progress):
    """Feature and trajectory error against the perturbation size ``||d||`` (fig. 2.7)."""
    config = _config_2_7(seed, quick)
    units = _units(systems, methods, config["mags"], trials, seed, quick)
    df = _run("fig-2.7", out, config, units, _perturbation_worker, jobs, progress)
    return _render_2_7(df, out, systems, methods)


# ----------------------------------------------------------------- fig 2.8
@lru_cache(maxsize=16)
def inaccurate_observation(system: str, seed: int, delta: float, index: int):
    """Trial ``index`` observed through the true system of section 2.4.3.

    Returns ``(trial, true_problem, observation, eps)``: the nominal trial
    (what the IOC methods are given), the perturbed problem the observation
    was solved on, the observation (on the nominal horizon) and the drawn
    perturbation (``eps``, or the spectral radius of ``A_p`` for the LQR).
    """
    from ..forward import solve_forward
    from ..systems import elastica, linear_quadratic, unicycle
    from ..systems.perturbations import rescale_arc_length
    trial, nominal = draw_trial(system, seed, index)
    r = np.random.default_rng(unit_seed(seed, 8, index, int(round(1e6 * delta))))
    if system == "lqr":
        Ap = r.normal(size=trial.extra["A"].shape)
        Ap *= delta / np.max(np.abs(np.linalg.eigvals(Ap)))
        true = linear_quadratic(trial.extra["A"] + Ap, trial.extra["B"], trial.problem.tf)
        return trial, true, solve_forward(true, trial.weights, trial.x0, method="riccati"), delta
    eps = float(delta * r.uniform())
    if system == "unicycle":
        true = unicycle(trial.problem.tf, speed=1.0 + eps)
        seed_traj = solve_forward(true, trial.weights, trial.x0, warm_start=nominal)
        obs = solve_forward(true, trial.weights, trial.x0, method="indirect",
                            warm_start=seed_traj)
        return trial, true, obs, eps
    # A rod of length 1 + eps between the nominal rod's clamps, seeded with the
    # nominal shape stretched to that length, observed in normalized arc length.
    true = elastica(trial.problem.n_basis, length=1.0 + eps)
    stretched = rescale_arc_length(nominal, 1.0 + eps)
    seed_traj = solve_forward(true, trial.weights, trial.x0, trial.xf, warm_start=stretched)
    rod = solve_forward(true, trial.weights, trial.x0, trial.xf, method="indirect",
                        warm_start=seed_traj)
    return trial, true, rescale_arc_length(rod, 1.0), eps


def _dynamics_worker(unit):
    trial, _, obs, eps = inaccurate_observation(unit["system"], unit["seed"], unit["value"],
                                                unit["trial"])
    rec = _fit(unit, trial, [obs], capped=False)
    rec["eps"] = eps
    return rec


FIG_2_8_METRICS = [("trajectory_error", "trajectory error"),
                   ("parameter_error", "parameter error")]


def _config_2_8(seed, quick):
    deltas = _grid(quick, np.logspace(-4, -1, 4), [1e-3, 1e-1])
    return {"deltas": deltas, "seed": seed, "quick": quick, "forward": SWEEP_FORWARD,
            "models": "A + A_p; speed 1 + eps; rod length (horizon) 1 + eps"}


def _render_2_8(df, out, systems, methods):
    return _finish(df, out, "fig-2.8", FIG_2_8_METRICS, "model perturbation size delta",
                   "Inaccurate dynamics (section 2.4.3): mean and min-max over trials",
                   systems, methods, _caption(df, "Fig. 2.8: one Table 2.1 trial and one "
                                              "model error eps ~ U(0, delta) per trial."))


def fig_2_8(out, *, trials, systems, methods, jobs, seed, quick, progress):
    """Trajectory prediction and parameter error under inaccurate dynamics (fig. 2.8)."""
    config = _config_2_8(seed, quick)
    units = _units(systems, methods, config["deltas"], trials, seed, quick)
    df = _run("fig-2.8", out, config, units, _dynamics_worker, jobs, progress)
    return _render_2_8(df, out, systems, methods)


# ----------------------------------------------------------------- fig 2.9
def _sampled_worker(unit):
    from ..observe import from_samples, sample_trajectory
    trial, obs = draw_trial(unit["system"], unit["seed"], unit["trial"])
    span = obs.tf - obs.t0
    if unit["mode"] == "period":
        smp = sample_trajectory(obs, unit["value"] * span)
        smoothing = 0.0
    else:
        ranges = np.ptp(np.hstack([obs.x, obs.u]), axis=0)
        smp = sample_trajectory(obs, 0.01 * span, noise_std=unit["value"] * ranges,
                                seed=unit_seed(unit["seed"], 9, unit["trial"],
                                               int(round(1e9 * unit["value"]))))
        smoothing = "auto"
    n = trial.problem.n_states
    rebuilt = from_samples(smp.t, smp.values[:, :n], smp.values[:, n:], problem=trial.problem,
                           smoothing=smoothing)
    return _fit(unit, trial, [rebuilt], capped=True, evaluate_on=[obs])


FIG_2_9_PANELS = (("period", "sample period / tf"), ("noise", "noise std / channel range"))


def _config_2_9(seed, quick):
    return {"periods": _grid(quick, [0.001, 0.0025, 0.01, 0.025], [0.002, 0.02]),
            "noises": _grid(quick, [1e-4, 1e-3, 1e-2, 5e-2], [1e-4, 1e-2]), "seed": seed,
            "quick": quick, "caps": [SWEEP_CAPS, SWEEP_FORWARD]}


def fig_2_9(out, *, trials, systems, methods, jobs, seed, quick, progress):
    """Parameter error against sample period (a) and noise level (b) (fig. 2.9)."""
    config = _config_2_9(seed, quick)
    units = []
    for mode, values in (("period", config["periods"]), ("noise", config["noises"])):
        for u in _units(systems, methods, values, trials, seed, quick, mode=mode):
            units.append({**u, "key": f"{mode}/{u['key']}"})
    units.sort(key=lambda u: u["trial"])       # trial-major over both panels (stable)
    df = _run("fig-2.9", out, config, units, _sampled_worker, jobs, progress)
    return _render_2_9(df, out, systems, methods)


def _render_2_9(df, out, systems, methods):
    summary = sweep_summary(df, ["parameter_error"], by=("mode",))
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(systems), figsize=(4.2 * len(systems), 6.6), squeeze=False)
    for j, system in enumerate(systems):
        for i, (mode, xlabel) in enumerate(FIG_2_9_PANELS):
            ax = axes[i, j]
            for method in methods:
                sub = summary[(summary["system"] == system) & (summary["method"] == method)
                              & (summary["mode"] == mode)]
                if not sub.empty:
                    _band(ax, sub, "parameter_error", method)
            ax.set_xlabel(xlabel)
            ax.set_ylabel("parameter error (mean, min-max)")
            _log_axes(ax)
            ax.set_title(f"{SYSTEM_LABELS[system]}: ({'ab'[i]}) {mode}", fontsize=9)
            if i == 0:
                ax.legend(fontsize=6.5)
    fig.suptitle("Sampled (a) and noisy sampled (b) observations, cubic splines (fig. 2.9)")
    fig.tight_layout()
    df.attrs["artifacts"] = [os.path.join(out, f"fig-2.9.{ext}") for ext in ("md", "csv")]
    _save(fig, out, "fig-2.9", df)
    plt.close(fig)
    df.attrs["markdown"] = _write_tables(
        summary, out, "fig-2.9", [("parameter_error", "parameter error")], "value",
        _caption(df, "Fig. 2.9: one Table 2.1 trial (and noise draw) per trial; value is "
                 "the sample period / tf (period) or the noise std / channel range (noise, "
                 "period 1% of tf)."), by=("mode",))
    df.attrs["summary"] = summary
    return df


# ------------------------------------------------------ partial runs
_SWEEPS = {"fig-2.7": (_config_2_7, _render_2_7), "fig-2.8": (_config_2_8, _render_2_8),
           "fig-2.9": (_config_2_9, _render_2_9)}


def render_stored(name: str, out: str, *, systems, methods, seed: int = 0,
                  quick: bool = False, trials: int | None = None,
                  to: str | None = None) -> pd.DataFrame:
    """Draw ``name``'s figure and tables from the units already in ``out``, computing none.

    For a run that is still going or was stopped: every point shows the
    trials it has (the tables count them), and rerunning the experiment's
    command finishes the rest.

    Parameters
    ----------
    name : {"fig-2.7", "fig-2.8", "fig-2.9"}
    out : str
        The run's output folder (its ``results.sqlite``).
    systems, methods : sequence of str
        What to draw (units of others are left out).
    seed, quick : as the run was started.
    trials : int, optional
        Only trials ``0 .. trials - 1`` (default: every stored trial).
    to : str, optional
        Folder for the figure and tables (default ``out``).

    Raises
    ------
    ValueError
        Unknown ``name``, or no finished unit of it in ``out`` for these settings.
    """
    from .store import ResultStore, config_hash
    if name not in _SWEEPS:
        raise ValueError(f"name must be one of {sorted(_SWEEPS)}, got {name!r}")
    config, render = _SWEEPS[name]
    path = os.path.join(out, "results.sqlite")
    if not os.path.exists(path):
        raise ValueError(f"{path} does not exist: nothing to draw")
    with ResultStore(path) as store:
        done = store.finished(name, config_hash({"experiment": name, **config(seed, quick)}))
    rows = [r for r in done.values() if r["system"] in systems and r["method"] in methods
            and (trials is None or r["trial"] < trials)]
    if not rows:
        raise ValueError(f"{path} holds no finished unit of {name} for systems {list(systems)}, "
                         f"methods {list(methods)}, seed {seed}, quick={quick}")
    order = {(s, m): i for i, (s, m) in enumerate((s, m) for s in systems for m in methods)}
    df = pd.DataFrame(sorted(rows, key=lambda r: (order[(r["system"], r["method"])],
                                                 r.get("mode", ""), r["value"], r["trial"])))
    if to is not None:
        os.makedirs(to, exist_ok=True)
    return render(df, to or out, list(systems), list(methods))
