"""The chapter-3 experiments: Table 3.1 (simulation) and Tables 3.2-3.3, fig. 3.4 (lab-like cable).

``table-3.1``
    Random stiffnesses and stable equilibria, one perfect observation each
    (frames at 201 arc lengths, ``u`` from the frames), all four methods;
    mean / median over trials beside the published means.
``table-3.2``
    The lab-like synthetic steel cable (:mod:`invoc.systems.rod._cable`):
    a few gripper placements observed by sparse noisy markers under gravity.
    Table 3.2 (errors per method, prior methods and the residual method on
    the spline reconstruction, the errors-in-variables fit on the raw
    markers), Table 3.3 (learned stiffnesses against the ideal model, with
    standard errors), the ablation (gravity, noise, sparsity switched off
    one at a time, and all together) and the precision a number of markers
    and frames buys (standard errors of the EIV fit).
``fig-3.4``
    Markers, reconstructed rod and predicted rod in 3-D.
"""

from __future__ import annotations

import os
import time
import zlib
from functools import lru_cache

import numpy as np
import pandas as pd

from .._files import atomic_write
from ..metrics import parameter_error
from .common import format_metric, write_csv, write_text
from .runner import run_units, unit_seed
from .store import ResultStore

__all__ = ["table_3_1", "table_3_2", "fig_3_4", "ROD_METHODS", "PUBLISHED_3_1",
           "PUBLISHED_3_2", "ABLATION"]

ROD_METHODS = ("mombaur", "abbeel", "ratliff", "residual")
#: Table 3.1 of the dissertation (means over 50 trials).
PUBLISHED_3_1 = {
    "computation_s": (95, 9, 15, 1), "forward_problems": (71, 5, 10, 0),
    "parameter_error": (3.38e-2, 8.92e-1, 9.71e-1, 3.96e-5),
    "feature_error": (6.77e-7, 6.24e-3, 4.48e-3, 4.87e-7),
    "trajectory_error": (1.94e-5, 7.95e-3, 8.82e-3, 6.14e-6),
}
#: Table 3.2 (hardware, averaged over two observations).
PUBLISHED_3_2 = {
    "computation_s": (424, 132, 93, 1), "forward_problems": (26, 15, 13, 0),
    "feature_error": (0.521, 0.618, 0.715, 0.532),
    "trajectory_error": (11.4, 12.3, 13.6, 12.5),
}
METRIC_LABELS = {"computation_s": "computation (s)", "cpu_time": "CPU time (s)",
                 "forward_problems": "forward problems",
                 "shooting_runs": "shooting runs (with retries)",
                 "parameter_error": "parameter error", "feature_error": "feature error",
                 "trajectory_error": "trajectory error"}
LABELS = {"mombaur": "Mombaur", "abbeel": "Abbeel", "ratliff": "Ratliff",
          "residual": "Residual (new)", "eiv": "Errors-in-variables (raw markers)"}
_ROD = 7     # system id of the rod in the seeds


def _caps(quick: bool) -> dict:
    """The bi-level methods' caps: Mombaur's evaluations, Abbeel's and Ratliff's iterations.

    The full runs' caps are near the published averages (Table 3.1: 71, 5
    and 10 forward problems), so that the shooting solves fit on a shared
    machine; quick mode only exercises each method.
    """
    return ({"mombaur": 20, "abbeel": 4, "ratliff": 4} if quick
            else {"mombaur": 60, "abbeel": 30, "ratliff": 30})


#: What the tables count (part of the stored configurations: units counted
#: otherwise are not reused).
_COUNTS = "forward problems per candidate and observation; shooting runs with retries"


def _caps_note(methods, quick: bool, caps=None) -> str:
    caps = _caps(quick) if caps is None else caps
    parts = [f"{LABELS[m]} {caps[m]} {'evaluations' if m == 'mombaur' else 'iterations'}"
             for m in methods if m in caps]
    if not parts:
        return ""
    return (" Caps: " + ", ".join(parts) + ". A forward problem is one candidate stiffness "
            "at one observation's placement (Mombaur's: at most its evaluation cap per "
            "observation); a shooting run is one Newton solve of it, a failed run "
            "retried once from the last solution.")


def _options(method: str, quick: bool, seed: int, caps=None) -> dict:
    if method in ("residual", "eiv"):
        return {}
    opts = {"seed": int(seed)}
    cap = (_caps(quick) if caps is None else caps)[method]
    opts["max_evaluations" if method == "mombaur" else "max_iterations"] = cap
    return opts


# ----------------------------------------------------------------------------- Table 3.1

def draw_rod_trial(seed: int, index: int):
    """Random stiffnesses ``U[0.3, 1.5]^3`` and a stable equilibrium (``a`` in [-4, 4]^6)."""
    from ..systems.rod._cable import random_placement
    from ..systems.rod import observation, solve_shape
    rng = np.random.default_rng(unit_seed(seed, _ROD, index))
    c = rng.uniform(0.3, 1.5, 3)
    a, _ = random_placement(rng, c)
    sh = solve_shape(c, a, np.linspace(0.0, 1.0, 201))
    return c, a, observation(sh.s, sh.R, sh.p)


def _prediction_errors(c, observations):
    from ..systems.rod._prior import feature_error, predict, trajectory_error
    from ..errors import ForwardSolveError
    fe, te, unstable = [], [], 0
    for o in observations:
        try:
            pred, stable = predict(c, o)
        except (ValueError, ForwardSolveError):
            # No prediction: a learned stiffness <= 0, or no shape at the placement.
            return float("nan"), float("nan"), unstable
        unstable += int(not stable)
        fe.append(feature_error(pred, o))
        te.append(trajectory_error(pred, o))
    return float(np.mean(fe)), float(np.mean(te)), unstable


def table31_worker(unit: dict) -> dict:
    import invoc
    from ..systems import rod
    c, a, obs = draw_rod_trial(unit["seed"], unit["trial"])
    start, cpu = time.perf_counter(), time.process_time()
    r = invoc.fit(rod.problem(), obs, method=unit["method"], normalization_index=1,
                  **_options(unit["method"], unit["quick"], unit["seed"] + unit["trial"]))
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    fe, te, unstable = _prediction_errors(r.weights, [obs])
    return {"computation_s": elapsed, "cpu_time": cpu, "forward_problems": r.n_forward_solves,
            "shooting_runs": r.extra.get("n_shooting_runs", 0),
            "parameter_error": parameter_error(r.weights, c, "unit"),
            "parameter_error_c2": float(np.sum((r.weights - c / c[1]) ** 2)),
            "feature_error": fe, "trajectory_error": te, "unstable_predictions": unstable,
            "success": bool(r.success), "weights": [float(w) for w in r.weights],
            "true_weights": [float(w) for w in c]}


def _write_tables(out: str, name: str, df: pd.DataFrame, md: str) -> pd.DataFrame:
    """Write ``name``.md and ``name``.csv (without tracebacks) atomically; keep md on df."""
    df.attrs["artifacts"] = [
        write_text(os.path.join(out, f"{name}.md"), md),
        write_csv(os.path.join(out, f"{name}.csv"),
                  df.drop(columns=["traceback"], errors="ignore"))]
    df.attrs["markdown"] = md
    return df


def _method_table(df, methods, published, metrics, title):
    ok = df[df["status"] == "ok"]
    lines = [title, "", "| metric | " + " | ".join(LABELS[m] for m in methods) + " |",
             "|" + " --- |" * (1 + len(methods))]
    for metric in metrics:
        cells = []
        for m in methods:
            g = pd.to_numeric(ok[ok["method"] == m][metric], errors="coerce")
            pub = published.get(metric)
            pub_s = (f" ({format_metric(pub[ROD_METHODS.index(m)], metric)})"
                     if pub is not None and m in ROD_METHODS else "")
            failed = int((df[df["method"] == m]["status"] != "ok").sum())
            fail_s = f", {failed} failed" if failed and metric == metrics[0] else ""
            cells.append((f"{format_metric(g.mean(), metric)} / {format_metric(g.median(), metric)}"
                          if len(g) else "n/a") + pub_s + fail_s)
        lines.append(f"| {METRIC_LABELS[metric]} | " + " | ".join(cells) + " |")
    # A learned stiffness whose prediction cannot be solved (shooting fails, or
    # c <= 0) has no feature or trajectory error: say how many means leave out.
    missing = {m: int(pd.to_numeric(ok[ok["method"] == m].get("trajectory_error"),
                                    errors="coerce").isna().sum()) for m in methods}
    missing = {m: n for m, n in missing.items() if n}
    if missing and "trajectory_error" in metrics:
        lines += ["", "No prediction (shooting for the learned stiffnesses failed, or a "
                  "stiffness <= 0), left out of the feature and trajectory errors: "
                  + ", ".join(f"{LABELS[m]} {n}" for m, n in missing.items()) + "."]
    return "\n".join(lines) + "\n"


def table_3_1(out: str, *, trials: int = 50, systems=None, methods=ROD_METHODS, jobs: int = 1,
              seed: int = 0, quick: bool = False, progress: bool = True) -> pd.DataFrame:
    """Reproduce Table 3.1: perfect observations, known basis, all four methods."""
    os.makedirs(out, exist_ok=True)
    methods = [m for m in ROD_METHODS if m in methods]
    units = [{"key": f"{t}:{m}", "trial": t, "method": m, "seed": seed, "quick": quick}
             for t in range(trials) for m in methods]
    # A unit's result depends on its trial, method, seed and the caps only, so
    # neither the number of trials nor the methods are part of the stored
    # configuration: a larger run reuses a smaller one's units.
    config = {"seed": seed, "quick": quick, "caps": _caps(quick), "counts": _COUNTS}
    with ResultStore(os.path.join(out, "results.sqlite")) as store:
        df = run_units("table-3.1", config, units, table31_worker, store=store, jobs=jobs,
                       progress=progress)
    md = _method_table(df, methods, PUBLISHED_3_1, list(METRIC_LABELS),
                       f"Table 3.1 reproduced (elastic rod, {trials} trials): mean / median, "
                       "published mean in parentheses." + _caps_note(methods, quick))
    return _write_tables(out, "table-3.1", df, md)


# ----------------------------------------------------------------------------- Table 3.2

#: The ablation: which sources of error each configuration keeps.
ABLATION = {
    "lab": {},
    "no gravity": {"gravity": 0.0},
    "no noise": {"sigma_p": 0.0, "sigma_R": 0.0},
    "dense": {"dense": True},
    "ideal": {"gravity": 0.0, "sigma_p": 0.0, "sigma_R": 0.0, "dense": True},
}
#: Sparse, noise-only data: markers x frames for the precision table.
PRECISION = [(6, (0.0, 1.0)), (12, (0.0, 1.0)), (12, (0.0, 1 / 3, 2 / 3, 1.0)),
             (24, (0.0, 1 / 3, 2 / 3, 1.0)), (24, (0.0, 0.2, 0.4, 0.6, 0.8, 1.0))]


#: The design table: markers x frames x placements, standard errors at the truth.
DESIGN_FRAMES = {2: (0.0, 1.0), 4: (0.0, 1 / 3, 2 / 3, 1.0), 6: (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)}
DESIGN = [(n, f, p) for p in (1, 2, 4) for f in DESIGN_FRAMES for n in (6, 12, 24, 48)]


def design_worker(unit: dict) -> dict:
    """Standard errors the EIV fit would report at the truth for one layout (no fit)."""
    from ..systems.rod._cable import CABLE_STIFFNESS, CableSetup, random_placement
    from ..systems.rod._eiv import design_standard_errors
    n, nf, placements = unit["markers"], unit["frames"], unit["placements"]
    setup = CableSetup()
    # The placements of the cable experiments (same random streams), unloaded.
    costates = [random_placement(np.random.default_rng(unit_seed(unit["seed"], _ROD, 100 + i)),
                                 CABLE_STIFFNESS)[0] for i in range(placements)]
    se = design_standard_errors(CABLE_STIFFNESS, costates, np.linspace(1.0 / n, 1.0, n),
                                np.array(DESIGN_FRAMES[nf]),
                                {"position": setup.sigma_p, "orientation": setup.sigma_R})
    return {"se1": float(se[0]), "se3": float(se[2]), "sigma_p": setup.sigma_p,
            "sigma_R": setup.sigma_R}


@lru_cache(maxsize=8)
def _cable_trials(config_name: str, seed: int, placements: int, precision_index=None):
    """The held cables of a configuration (cached per process: its units share them)."""
    from ..systems.rod._cable import CableSetup, cable_trial
    if precision_index is not None:
        n, fs = PRECISION[precision_index]
        setup = CableSetup(gravity=0.0, n_markers=n, frame_s=fs)
    else:
        setup = CableSetup(**ABLATION[config_name])
    # The same placements (rng) in every configuration, fresh noise per configuration.
    # (crc32, not hash(): str hashes change from process to process.)
    tag = zlib.crc32(config_name.encode()) % 1000
    return [cable_trial(np.random.default_rng(unit_seed(seed, _ROD, 100 + i)), setup,
                        noise_rng=np.random.default_rng(unit_seed(seed, _ROD, 200 + i, tag)))
            for i in range(placements)]


def _smoothing(trial):
    """Interpolate exact data, smooth (GCV) noisy data."""
    return 0.0 if trial.setup.sigma_p == 0 else "gcv"


def table32_worker(unit: dict) -> dict:
    if unit["method"] == "design":
        return design_worker(unit)
    import invoc
    from ..systems import rod
    from ..systems.rod._cable import CABLE_STIFFNESS
    trials = _cable_trials(unit["config"], unit["seed"], unit["placements"],
                           unit.get("precision_index"))
    problem = rod.problem()
    start, cpu = time.perf_counter(), time.process_time()
    if unit["method"] == "eiv":
        r = invoc.fit(problem, [t.markers for t in trials], method="eiv", normalization_index=1)
    else:
        recon = [rod.reconstruct(t.markers, smoothing=_smoothing(t)) for t in trials]
        r = invoc.fit(problem, recon, method=unit["method"], normalization_index=1,
                      **_options(unit["method"], unit["quick"], unit["seed"],
                                 _caps_32(unit["quick"])))
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    recon = [rod.reconstruct(t.markers, smoothing=_smoothing(t)) for t in trials]
    fe, te, unstable = _prediction_errors(r.weights, recon)
    truth_obs = [rod.observation(t.truth.s, t.truth.R, t.truth.p, t.truth.u) for t in trials]
    _, te_truth, _ = _prediction_errors(r.weights, truth_obs)
    se = r.standard_errors if r.standard_errors is not None else np.full(3, np.nan)
    profile = (_profile_columns(problem, [t.markers for t in trials], r, unit["quick"])
               if unit["method"] == "eiv" and "precision_index" in unit else {})
    return {**profile, "computation_s": elapsed, "cpu_time": cpu,
            "forward_problems": r.n_forward_solves,
            "shooting_runs": r.extra.get("n_shooting_runs", 0), "feature_error": fe,
            "trajectory_error": te, "trajectory_error_truth": te_truth,
            "unstable_predictions": unstable, "success": bool(r.success),
            "c1": float(r.weights[0]), "c2": float(r.weights[1]), "c3": float(r.weights[2]),
            "se1": float(se[0]), "se3": float(se[2]),
            "stiffness_error": float(np.linalg.norm(r.weights - CABLE_STIFFNESS)),
            "goodness_of_fit": r.goodness_of_fit}


def _profile_columns(problem, markers, r, quick: bool) -> dict:
    """Profile-likelihood intervals (95%) of a precision fit's c1 and c3, as table columns.

    Quick mode: the bending stiffness only, up to its first crossings
    (``scan=0``), a smoke test of the path; the torsion's profile on sparse
    layouts reaches the stiff ends of the search range and costs a minute.
    """
    from ..ioc import profile_intervals
    from ..systems.rod._cable import CABLE_STIFFNESS
    cpu = time.process_time()
    intervals = (profile_intervals(problem, markers, r, weights=[2], scan=0.0) if quick
                 else profile_intervals(problem, markers, r))
    row = {"profile_cpu_time": time.process_time() - cpu}
    for j in (1, 3):
        row.update({f"lower{j}": np.nan, f"upper{j}": np.nan, f"bounded{j}": "",
                    f"status{j}": "not profiled"})
    for p in intervals:
        if p.status == "fixed":
            continue
        j = p.index + 1
        row.update({f"lower{j}": p.lower, f"upper{j}": p.upper,
                    f"bounded{j}": f"{int(p.lower_bounded)}{int(p.upper_bounded)}",
                    f"status{j}": p.status, f"width_ratio{j}": p.width_ratio,
                    f"covers{j}": bool(p.lower <= CABLE_STIFFNESS[p.index] <= p.upper),
                    f"profile_fits{j}": int(len(p.points) - 1)})
    return row


def _caps_32(quick: bool) -> dict:
    """Table 3.2's caps: about the published forward-problem counts (26, 15, 13) per placement."""
    return ({"mombaur": 10, "abbeel": 3, "ratliff": 3} if quick
            else {"mombaur": 30, "abbeel": 15, "ratliff": 15})


def table_3_2(out: str, *, trials: int = 2, systems=None, methods=None, jobs: int = 1,
              seed: int = 0, quick: bool = False, progress: bool = True) -> pd.DataFrame:
    """Tables 3.2 and 3.3 on the lab-like cable, the ablation and the precision table.

    ``trials`` is the number of gripper placements (observations) pooled in
    each fit (the dissertation's hardware table averages two).  Full mode:
    every method on the lab data (Tables 3.2 and 3.3; the prior methods
    capped as :func:`_caps_32` says, stated in the table), the residual and
    errors-in-variables methods in every ablation configuration, and the
    errors-in-variables precision against markers and frames, with the
    profile-likelihood intervals of the same fits.
    Quick mode: one placement, the lab and ideal configurations with the
    residual and errors-in-variables methods only, and the sparsest precision
    configuration with interior frames, its profile for the bending
    stiffness only (the prior methods on the rod are exercised by
    ``table-3.1 --quick``).
    """
    os.makedirs(out, exist_ok=True)
    all_methods = ("mombaur", "abbeel", "ratliff", "residual", "eiv")
    methods = [m for m in all_methods if methods is None or m in methods]
    if quick:
        methods = [m for m in methods if m in ("residual", "eiv")]
    configs = ["lab", "ideal"] if quick else list(ABLATION)

    def unit(cfg, m, **extra):
        return {"key": f"{cfg}:{m}", "config": cfg, "method": m, "seed": seed,
                "placements": trials, "quick": quick, **extra}
    # The cheap units first (residual, EIV, the precision table), the prior
    # methods' shooting-bound units last: an interrupted run has the ablation.
    units = [unit(cfg, m) for cfg in configs for m in methods if m in ("residual", "eiv")]
    if "eiv" in methods:
        # Quick: the first layout with interior frames (the end-frame-only ones
        # send the fit down the zero-torsion valley, slow and uninformative).
        # With their profile-likelihood intervals (each profile point a
        # re-fit): the honest uncertainty where the standard error is not (the
        # end-frame-only layouts' torsion).
        for i in ((2,) if quick else range(len(PRECISION))):
            units.append(unit(f"precision{i}", "eiv", precision_index=i, placements=1))
    if "eiv" in methods:
        for n, nf, p in (DESIGN[:1] if quick else DESIGN):
            units.append({"key": f"design:{n}:{nf}:{p}", "config": "design", "method": "design",
                          "seed": seed, "markers": n, "frames": nf, "placements": p,
                          "quick": quick})
    units += [unit("lab", m) for m in methods if m not in ("residual", "eiv")]
    # As in table-3.1, a unit depends on its configuration, method, seed,
    # placements and caps only: the stored configuration leaves the list of
    # methods out, so a run with more methods reuses a smaller one's units.
    config = {"placements": trials, "seed": seed, "quick": quick, "caps": _caps_32(quick),
              "counts": _COUNTS, "precision": "with profile intervals"}
    with ResultStore(os.path.join(out, "results.sqlite")) as store:
        df = run_units("table-3.2", config, units, table32_worker, store=store, jobs=jobs,
                       progress=progress)
    md = _table32_markdown(df, methods, trials, quick)
    return _write_tables(out, "table-3.2", df, md)


def _table32_markdown(df, methods, placements, quick=False):
    from ..systems.rod._cable import CableSetup
    lab = df[df["config"] == "lab"]
    t2 = _method_table(lab, methods, PUBLISHED_3_2,
                       ["computation_s", "cpu_time", "forward_problems", "shooting_runs",
                        "feature_error", "trajectory_error"],
                       f"Table 3.2 reproduced on the lab-like cable ({CableSetup().label()}; "
                       f"{placements} placement{'s' if placements != 1 else ''} pooled in "
                       "one fit; errors of the prediction at each placement against the "
                       "spline reconstruction, as the hardware allowed; published in "
                       "parentheses)."
                       + _caps_note(methods, quick, _caps_32(quick)))
    lines = ["", "Table 3.3: learned stiffnesses (normalized c2 = 1; in brackets scaled to "
             "c1 = 0.77 as the published row; +- one standard error where the method gives "
             "one).", "", "| | c1 | c2 | c3 |", "| --- | --- | --- | --- |",
             "| theoretical model (eq. 3.11) | 0.77 | 1 | 1 |",
             "| published, hardware | 0.77 | 0.4 | 0.3 |"]
    ok = df[df["status"] == "ok"]

    def cell(r, j):
        v = r[f"c{j}"]
        se = r.get(f"se{j}", np.nan) if j != 2 else np.nan
        s = f"{v:.3f}" + (f" +- {se:.2g}" if np.isfinite(se) else "")
        return s
    for _, r in ok[ok["config"] == "lab"].iterrows():
        k = 0.77 / r["c1"] if r["c1"] > 0 else np.nan
        lines.append(f"| {LABELS[r['method']]} | {cell(r, 1)} | 1 [{k:.2f}] | {cell(r, 3)} "
                     f"[{k * r['c3']:.2f}] |")
    lines += ["", "Ablation: each source of error switched off in turn (residual method on "
              "the spline reconstruction; errors-in-variables on the raw markers). "
              "Stiffness error is |c - (0.77, 1, 1)|.", "",
              "| configuration | method | c1 | c3 | stiffness error | trajectory error "
              "(vs truth) | goodness of fit |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for cfg in ABLATION:
        for m in ("residual", "eiv"):
            g = ok[(ok["config"] == cfg) & (ok["method"] == m)]
            if not len(g):
                continue
            r = g.iloc[0]
            gof = r.get("goodness_of_fit")
            gof_s = f"{gof:.3g}" if gof is not None and np.isfinite(gof) else ""
            lines.append(f"| {cfg} | {m} | {cell(r, 1)} | {cell(r, 3)} | "
                         f"{r['stiffness_error']:.2e} | {r['trajectory_error_truth']:.2e} | "
                         f"{gof_s} |")
    prec = ok[ok["config"].str.startswith("precision") & (ok["method"] == "eiv")]
    if len(prec):
        lines += ["", "Precision the data buy (errors-in-variables, one placement, noise "
                  "only: no gravity): standard errors of the learned torsion and bending "
                  "stiffnesses.", "", "| markers | frames at | c1 | c3 |",
                  "| --- | --- | --- | --- |"]
        for _, r in prec.sort_values("config").iterrows():
            n, fs = PRECISION[int(r["precision_index"])]
            lines.append(f"| {n} | {', '.join(f'{v:.2g}' for v in fs)} | {cell(r, 1)} | "
                         f"{cell(r, 3)} |")
    prof = prec[prec["status3"].fillna("not profiled") != "not profiled"] \
        if "status3" in prec else prec.iloc[:0]
    if len(prof):
        lines += ["", "Profile-likelihood intervals (95%) of the same precision fits "
                  "(`invoc.ioc.profile_intervals`: the misfit re-fitted with the stiffness "
                  "held, within chi2_1(0.95) = 3.84 of the optimum; no linearization) beside "
                  "the Gauss-Newton interval c -+ 1.96 s.e.; 'unbounded' where the profile "
                  "stays inside up to the search bound c / c2 = e^+-5; the flag is the "
                  "profile's (`determined` / `poorly determined`).", "",
                  "| markers | frames at | c1 | profile c1 | GN c1 | c1 flag | c3 | profile c3 "
                  "| GN c3 | c3 flag | CPU s |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        prof = prof.assign(cpu_time=prof["cpu_time"] + prof["profile_cpu_time"])

        def interval(r, j):
            if not r[f"bounded{j}"]:
                return "-"
            lo = f"{r[f'lower{j}']:.3g}" if r[f"bounded{j}"][0] == "1" else "unbounded"
            hi = f"{r[f'upper{j}']:.3g}" if r[f"bounded{j}"][1] == "1" else "unbounded"
            return f"[{lo}, {hi}]"

        def gn(r, j):
            c, se = r[f"c{j}"], r[f"se{j}"]
            return f"[{c - 1.96 * se:.3g}, {c + 1.96 * se:.3g}]"
        for _, r in prof.sort_values("config").iterrows():
            n, fs = PRECISION[int(r["precision_index"])]
            cells = []
            for j in (1, 3):
                cells += [f"{r[f'c{j}']:.3f}", interval(r, j), gn(r, j), r[f"status{j}"]]
            lines.append(f"| {n} | {', '.join(f'{v:.2g}' for v in fs)} | "
                         + " | ".join(cells) + f" | {r['cpu_time']:.0f} |")
    design = ok[ok["method"] == "design"]
    if len(design):
        lines += ["", "Precision a layout buys (no fit: the errors-in-variables standard errors "
                  "evaluated at the true stiffnesses and shapes, i.e. the inverse Fisher "
                  f"information; noise {design['sigma_p'].iloc[0]:g} rod lengths and "
                  f"{design['sigma_R'].iloc[0]:g} rad, the errors scale linearly with it; "
                  "markers evenly spaced, frames at the arc lengths given; no gravity).", "",
                  "| placements | frames | markers | s.e. c1 (torsion) | s.e. c3 (bending) |",
                  "| --- | --- | --- | --- | --- |"]
        for _, r in design.sort_values(["placements", "frames", "markers"]).iterrows():
            fs = ", ".join(f"{v:.2g}" for v in DESIGN_FRAMES[int(r["frames"])])
            lines.append(f"| {int(r['placements'])} | {fs} | {int(r['markers'])} | "
                         f"{r['se1']:.3f} | {r['se3']:.3f} |")
    failed = df[df["status"] != "ok"]
    if len(failed):
        lines += ["", "Failed units: " + "; ".join(f"{k}: {v}" for k, v in
                                                   zip(failed["key"], failed["reason"]))]
    return t2 + "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- fig. 3.4

def fig_3_4(out: str, *, trials: int = 1, systems=None, methods=None, jobs: int = 1,
            seed: int = 0, quick: bool = False, progress: bool = True) -> pd.DataFrame:
    """Fig. 3.4: markers, reconstructed rod and the rod predicted by the learned stiffnesses."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import invoc
    from ..errors import ForwardSolveError
    from ..systems import rod
    from ..systems.rod._prior import predict
    os.makedirs(out, exist_ok=True)
    trial = _cable_trials("lab", seed, 1)[0]
    recon = rod.reconstruct(trial.markers)
    rows = []
    preds = {}
    for m in ("residual", "eiv"):
        data = recon if m == "residual" else trial.markers
        r = invoc.fit(rod.problem(), data, method=m, normalization_index=1)
        try:
            preds[m] = predict(r.weights, recon)[0]
            status = "ok"
        except (ValueError, ForwardSolveError) as exc:   # e.g. a negative stiffness
            status = f"no prediction: {exc}"
        rows.append({"method": m, "c1": r.weights[0], "c3": r.weights[2], "status": status})
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    mk = trial.markers
    ax.scatter(*mk.positions.T, color="k", s=14, label="markers")
    ax.plot(*recon.p.T, color="tab:blue", lw=2, label="reconstruction (splines)")
    ax.plot(*trial.truth.p.T, color="0.6", ls=":", label="true cable (with gravity)")
    colors = {"residual": "tab:red", "eiv": "tab:orange"}
    for m, sh in preds.items():
        ax.plot(*sh.p.T, color=colors[m], ls="--",
                label=f"predicted, {'residual' if m == 'residual' else 'errors-in-variables'}")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title("Fig. 3.4: lab-like cable, markers, reconstruction, prediction", fontsize=9)
    fig.tight_layout()
    with atomic_write(os.path.join(out, "fig-3.4.png"), "wb") as fh:
        fig.savefig(fh, format="png", dpi=130)
    plt.close(fig)
    df = pd.DataFrame(rows)
    write_csv(os.path.join(out, "fig-3.4.csv"), df)
    return df
