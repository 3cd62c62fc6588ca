"""Table 4.1 and figs. 4.2 / 4.3: walking paths of synthetic subjects.

The motion-capture data of chapter 4 are not public, so each trial is a
synthetic subject (:mod:`invoc.systems.walking`): weights drawn around those
of Mombaur et al. (2010), walks from rest at a fixed start to gates at
varied positions and orientations (fig. 4.1), sampled at 100 Hz with 1 cm /
0.01 rad noise on positions and heading only.  Every method learns

* per trajectory: one fit per walk, that walk predicted from its own start
  and goal (fig. 4.2), and
* pooled: one fit on all of the subject's walks, every walk predicted with
  it (fig. 4.3),

and the errors of Table 4.1 are measured against the noise-free walks:
computation (s), forward problems, feature error ``||mu_pred - mu_true||^2``
and trajectory error ``integral ||[x; u]_pred - [x; u]_true||^2 dt`` in
normalized time (the prediction's final time is its own).  The residual and
the bi-level methods see smoothed, completed trajectories
(:func:`~invoc.systems.walking.walk_from_samples`); the errors-in-variables
method sees the raw position and heading samples (started from those smoothed
walks, :func:`~invoc.systems.walking.fit_walks_eiv`).  A held-back walk (the
subject's last) is predicted by every per-trajectory fit and by the pooled
fit of the others: ``heldout_error`` (the claim of figs. 4.2 vs 4.3).
"""

from __future__ import annotations

import os
import time
import warnings

import numpy as np
import pandas as pd

from ..errors import ForwardSolveError, IdentifiabilityWarning, InvocError
from ..metrics import on_observed_time, trajectory_error
from .runner import run_units, unit_seed
from .store import ResultStore

__all__ = ["table_4_1", "PUBLISHED", "WALK_METHODS", "walk_subject"]

WALK_METHODS = ("mombaur", "abbeel", "ratliff", "residual", "eiv")
LABELS = {"mombaur": "Mombaur", "abbeel": "Abbeel", "ratliff": "Ratliff", "residual": "New",
          "eiv": "EIV (positions, heading)"}
#: Table 4.1 of the dissertation (human walking data, 8 trajectories of one subject).
PUBLISHED = {"computation": (138, 64, 41, 2), "forward_problems": (58, 31, 27, 0),
             "feature_error": (0.186, 0.109, 0.853, 0.716),
             "trajectory_error": (0.135, 0.102, 0.761, 0.358)}
_PUB_ORDER = ("mombaur", "abbeel", "ratliff", "residual")
METRICS = ("computation", "forward_problems", "feature_error", "trajectory_error",
           "heldout_error")


def walk_subject(seed, walks: int, *, noise: bool = True):
    """A synthetic subject: weights, walks (noise-free) and their noisy samples."""
    from ..systems.walking import (gate_goals, observe_walk, subject_weights,
                                   synthetic_walks, walking)
    rng = np.random.default_rng(seed)
    problem = walking()
    c = subject_weights(rng)
    goals = gate_goals(walks, rng)
    truth = synthetic_walks(c, goals, problem=problem)
    samples = [observe_walk(w, rng, position_noise=0.01 if noise else 0.0,
                            heading_noise=0.01 if noise else 0.0) for w in truth]
    return problem, c, truth, samples


def _options(method: str, quick: bool) -> dict:
    # Caps that keep a walking fit to minutes; the bi-level methods' forward
    # solves are the free-time collocation NLP of the walking model.
    if method == "mombaur":
        return {"max_evaluations": 30 if quick else 150, "initial_weights": np.ones(5)}
    if method == "abbeel":
        return {"max_iterations": 5 if quick else 15, "initial_weights": np.ones(5)}
    if method == "ratliff":
        return {"max_iterations": 5 if quick else 15, "initial_weights": np.ones(5)}
    return {}


def _fit(problem, method, smoothed, samples, quick):
    from ..ioc import fit
    data = samples if method == "eiv" else smoothed
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        if method == "eiv":
            # The walking start (smoothed walks, unit weights, a mesh sized
            # to the walks, c >= 0): see systems.walking.fit_walks_eiv.
            from ..systems.walking import fit_walks_eiv
            res = fit_walks_eiv(problem, data)
        else:
            res = fit(problem, data, method=method, **_options(method, quick))
        if method == "residual" and np.any(res.weights <= 0):
            # On noisy walks a weight can come out negative, which makes the
            # forward problem unbounded: refit with nonnegative weights.
            res = fit(problem, data, method=method, normalization="nonnegative")
            res.weights = res.weights / res.weights[0]
    return res, time.perf_counter() - start


def _predict(problem, weights, walk):
    from ..forward import solve_forward
    return solve_forward(problem, weights, walk.trajectory.x0, xf=np.zeros(6),
                         warm_start=walk.trajectory)


def _errors(problem, weights, walks):
    feats, trajs = [], []
    for w in walks:
        try:
            pred = _predict(problem, weights, w)
        except ForwardSolveError:
            feats.append(np.nan)      # counted as a failed prediction
            trajs.append(np.nan)
            continue
        d = pred.feature_vector(problem) - w.trajectory.feature_vector(problem)
        feats.append(float(d @ d))
        trajs.append(trajectory_error(on_observed_time(pred, w.trajectory), w.trajectory))
    return float(np.nanmean(feats)), float(np.nanmean(trajs)), feats, trajs


def walk_worker(unit: dict) -> dict:
    """One (subject, method, mode) unit: fits, errors, and the paths for the figures."""
    from ..systems.walking import walk_from_samples
    problem, c, truth, samples = walk_subject(unit_seed(unit["seed"], unit["subject"]),
                                              unit["walks"])
    smoothed = [walk_from_samples(s.t, s.values[:, :2], s.values[:, 2]) for s in samples]
    method, quick = unit["method"], unit["quick"]
    train = slice(0, len(truth) - 1)           # the last walk is held back
    held = truth[-1]
    paths = []
    try:
        if unit["mode"] == "pooled":
            res, wall = _fit(problem, method, smoothed[train], samples[train], quick)
            fe, te, _, _ = _errors(problem, res.weights, truth[train])
            paths = []
            for w in truth:
                try:
                    p = _predict(problem, res.weights, w)
                    paths.append(p.state_at(np.linspace(0, p.tf, 60))[:, :2].tolist())
                except ForwardSolveError:
                    paths.append([])
            _, he, _, _ = _errors(problem, res.weights, [held])
            weights = [res.weights.tolist()]
            nfs = res.n_forward_solves
        else:
            fes, tes, hes, wall, nfs, weights = [], [], [], 0.0, 0, []
            for i in range(len(truth) - 1):
                res, w_time = _fit(problem, method, smoothed[i], samples[i], quick)
                wall += w_time
                nfs += res.n_forward_solves
                weights.append(res.weights.tolist())
                fe, te, _, _ = _errors(problem, res.weights, [truth[i]])
                fes.append(fe)
                tes.append(te)
                try:
                    p = _predict(problem, res.weights, truth[i])
                    paths.append(p.state_at(np.linspace(0, p.tf, 60))[:, :2].tolist())
                except ForwardSolveError:
                    paths.append([])
                try:
                    hes.append(_errors(problem, res.weights, [held])[1])
                except ForwardSolveError:
                    hes.append(np.nan)
            n = len(truth) - 1
            fe, te, he = float(np.nanmean(fes)), float(np.nanmean(tes)), float(np.nanmean(hes))
            wall, nfs = wall / n, nfs / n
    except (InvocError, ValueError) as exc:
        return {"status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
    return {"computation": wall, "forward_problems": nfs, "feature_error": fe,
            "trajectory_error": te, "heldout_error": he, "weights": weights,
            "true_weights": c.tolist(), "paths": paths,
            "observed": [w.trajectory.state_at(np.linspace(0, w.trajectory.tf, 60))[:, :2]
                         .tolist() for w in truth]}


def table_4_1(out: str, *, trials: int, systems=None, methods=WALK_METHODS, jobs: int = 1,
              seed: int = 0, quick: bool = False, progress: bool = True) -> pd.DataFrame:
    """Run (or resume) the walking study; writes table-4.1.md/.csv and figs. 4.2/4.3."""
    os.makedirs(out, exist_ok=True)
    walks = 3 if quick else 8
    units = [{"key": f"{s}/{m}/{mode}", "subject": s, "method": m, "mode": mode,
              "walks": walks, "seed": seed, "quick": quick}
             for s in range(trials) for m in methods for mode in ("single", "pooled")]
    store = ResultStore(os.path.join(out, "results.sqlite"))
    df = run_units("table-4.1", {"walks": walks, "quick": quick, "trials": trials}, units,
                   walk_worker, store=store, jobs=jobs, progress=progress)
    table = _summary(df, methods)
    md = _markdown(table, methods, trials, walks)
    csv_path = os.path.join(out, "table-4.1.csv")
    table.to_csv(csv_path)
    md_path = os.path.join(out, "table-4.1.md")
    with open(md_path, "w", encoding="utf-8") as fh:
        fh.write(md)
    artifacts = [csv_path, md_path] + _figures(df, methods, out)
    df.attrs["markdown"] = md
    df.attrs["artifacts"] = artifacts
    return df


def _summary(df: pd.DataFrame, methods) -> pd.DataFrame:
    rows = {}
    for m in methods:
        for mode in ("single", "pooled"):
            sel = df[(df["method"] == m) & (df["mode"] == mode)]
            ok = sel[sel["status"] == "ok"]
            rows[(m, mode)] = {k: float(np.nanmean(ok[k])) if len(ok) else np.nan
                               for k in METRICS} | {"failed": int(len(sel) - len(ok))}
    return pd.DataFrame.from_dict(rows, orient="index")


def _markdown(table: pd.DataFrame, methods, trials: int, walks: int) -> str:
    head = "| metric | mode | " + " | ".join(LABELS[m] for m in methods) + " |"
    lines = [f"Synthetic subjects: {trials}, walks per subject: {walks} (the last held back); "
             "means over subjects.", "", head, "|" + " --- |" * (len(methods) + 2)]
    for metric in METRICS:
        for mode in ("single", "pooled"):
            vals = [table.loc[(m, mode), metric] for m in methods]
            lines.append(f"| {metric} | {mode} | " + " | ".join(f"{v:.3g}" for v in vals) + " |")
    lines += ["", "Published (Table 4.1, human walking data, per-trajectory fits):", "",
              "| metric | " + " | ".join(LABELS[m] for m in _PUB_ORDER) + " |",
              "|" + " --- |" * 5]
    for metric, vals in PUBLISHED.items():
        lines.append(f"| {metric} | " + " | ".join(f"{v:g}" for v in vals) + " |")
    fails = int(table["failed"].sum())
    lines += ["", f"Failed units: {fails}."]
    return "\n".join(lines) + "\n"


def _figures(df: pd.DataFrame, methods, out: str) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..systems.walking import from_goal_frame
    written = []
    method = "residual" if "residual" in methods else methods[0]
    for mode, name, title in (("single", "fig-4.2", "per-trajectory fits"),
                              ("pooled", "fig-4.3", "one pooled fit")):
        sel = df[(df["method"] == method) & (df["mode"] == mode) & (df["status"] == "ok")]
        if not len(sel):
            continue
        row = sel.iloc[0]
        from ..systems.walking import gate_goals, subject_weights  # noqa: F401 (same draw)
        rng = np.random.default_rng(unit_seed(int(row["seed"]), int(row["subject"])))
        subject_weights(rng)
        goals = gate_goals(int(row["walks"]), rng)
        fig, ax = plt.subplots(figsize=(6, 5))
        for i, obs in enumerate(row["observed"]):
            g = goals[i]
            w = from_goal_frame(np.column_stack([np.asarray(obs), np.zeros(len(obs))]), g)
            ax.plot(w[:, 0], w[:, 1], color="tab:blue", lw=1.5,
                    label="observed" if i == 0 else None)
            if i < len(row["paths"]) and len(row["paths"][i]):
                p = from_goal_frame(np.column_stack([np.asarray(row["paths"][i]),
                                                     np.zeros(len(row["paths"][i]))]), g)
                ax.plot(p[:, 0], p[:, 1], "--", color="tab:red", lw=1.5,
                        label="predicted" if i == 0 else None)
            ax.plot(*w[0, :2], "o", color="tab:green", ms=5)
            ax.plot(*w[-1, :2], "o", color="tab:red", ms=5)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"{LABELS[method]}: {title} (synthetic subject)")
        ax.legend(loc="best")
        path = os.path.join(out, f"{name}.png")
        fig.savefig(path, dpi=120, bbox_inches="tight")
        plt.close(fig)
        written.append(path)
    return written
