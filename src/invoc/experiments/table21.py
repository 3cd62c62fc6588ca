"""Table 2.1: perfect observations, known basis, all four methods.

Each trial draws a system instance and one perfect observation (section
2.3), runs every method on it, and measures the computation time, the number
of forward problems solved, the parameter error (unit-norm convention of the
reference notes), the feature error and the trajectory error of the forward
prediction from the observation's own boundary conditions.

The run follows one :class:`~invoc.experiments.protocols.Protocol`: the
dissertation's (default) or our improved settings.  Both protocols' units
can share one output folder; ``table-2.1.md`` there shows every protocol
run into it side by side with the published means.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd

from .common import (LABELS, METHODS, SYSTEM_LABELS, SYSTEMS, count_range, draw_trial,
                     fit_and_evaluate, write_csv, write_text)
from .common import format_metric as _fmt
from .protocols import PROTOCOLS, get_protocol
from .runner import run_units
from .store import ResultStore

__all__ = ["table_2_1", "PUBLISHED", "METRICS", "summarize", "markdown_table",
           "markdown_protocols", "write_side_by_side"]

METRICS = ("computation", "cpu_time", "forward_problems", "parameter_error", "feature_error",
           "trajectory_error")
#: ``computation`` is the wall time of the fit (the published measure);
#: ``cpu_time`` the CPU time of the whole unit (fit and predictions), the
#: honest measure on a shared machine (the dissertation gives none).
METRIC_LABELS = {"computation": "computation (s)", "cpu_time": "computation, unit CPU (s)",
                 "forward_problems": "forward problems",
                 "parameter_error": "parameter error", "feature_error": "feature error",
                 "trajectory_error": "trajectory error"}

#: Table 2.1 of the dissertation (means over 50 trials, MATLAB).
PUBLISHED = {
    "lqr": {"computation": (280, 68, 117, 4), "forward_problems": (129, 28, 48, 0),
            "parameter_error": (7.03e-2, 1.71e-1, 6.99e-1, 6.35e-8),
            "feature_error": (2.30e-3, 3.07e-3, 1.15e-1, 2.81e-9),
            "trajectory_error": (1.36e-5, 1.04e-4, 2.64e-2, 1.04e-16)},
    "unicycle": {"computation": (448, 63, 280, 2), "forward_problems": (133, 20, 100, 0),
                 "parameter_error": (3.27e-2, 5.12e-1, 5.23e-1, 2.54e-5),
                 "feature_error": (3.53e-3, 1.69e-2, 1.42e-2, 1.03e-5),
                 "trajectory_error": (1.55e-5, 1.12e-3, 4.64e-3, 8.09e-10)},
    "elastica": {"computation": (428, 60, 43, 3), "forward_problems": (301, 31, 4, 0),
                 "parameter_error": (1.78e-1, 1.28e0, 1.18e0, 2.96e-7),
                 "feature_error": (6.28e-3, 9.11e-3, 2.31e-2, 3.44e-3),
                 "trajectory_error": (6.22e-4, 6.55e-4, 3.22e-3, 3.38e-4)},
}
_PUB_ORDER = ("mombaur", "abbeel", "ratliff", "residual")


def table_worker(unit: dict) -> dict:
    protocol = get_protocol(unit.get("protocol", "improved"))
    system, method = unit["system"], unit["method"]
    trial, obs = draw_trial(system, unit["seed"], unit["trial"], protocol.elastica_weights)
    return fit_and_evaluate(trial.problem, [obs], method, trial.weights,
                            quick=unit["quick"], seed=unit["seed"] * 100003 + unit["trial"],
                            system=system, options=protocol.options(method, trial.problem),
                            prediction_options=protocol.predictions(system))


#: Within a trial, methods in the order their units are started: the slowest
#: first.  Trials are started in order, so that the finished units of an
#: interrupted run are whole trials (the first trials of each system, every
#: method); the order changes no unit's result (each draws its random
#: numbers from its own indices).
_START_ORDER = ("mombaur", "ratliff", "abbeel", "residual")


def table_units(trials, systems, methods, seed, quick, protocol: str = "improved"):
    order = sorted(methods, key=lambda m: _START_ORDER.index(m) if m in _START_ORDER else 0)
    return [{"key": f"{protocol}/{s}/{m}/{i}", "system": s, "method": m, "trial": i,
             "seed": seed, "quick": quick, "protocol": protocol}
            for i in range(trials) for s in systems for m in order]


def summarize(df: pd.DataFrame) -> pd.DataFrame:
    """Mean and median of each metric by system and method, with failure counts."""
    ok = df[df["status"] == "ok"]
    rows = []
    for (system, method), g in df.groupby(["system", "method"], sort=False):
        good = ok[(ok["system"] == system) & (ok["method"] == method)]
        row = {"system": system, "method": method, "trials": len(g),
               "failed": int((g["status"] != "ok").sum())}
        for m in METRICS:
            vals = pd.to_numeric(good[m], errors="coerce") if len(good) else pd.Series([], float)
            row[f"{m}_mean"] = float(vals.mean()) if len(vals) else np.nan
            row[f"{m}_median"] = float(vals.median()) if len(vals) else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def markdown_table(summary: pd.DataFrame, methods) -> str:
    """Table 2.1's layout: ours (mean, median) beside the published mean."""
    head = "| system | metric | " + " | ".join(LABELS[m] for m in methods) + " |"
    lines = [head, "|" + " --- |" * (2 + len(methods))]
    for system in summary["system"].unique():
        sub = summary[summary["system"] == system].set_index("method")
        for metric in METRICS:
            cells = []
            for m in methods:
                if m not in sub.index:
                    cells.append("")
                    continue
                r = sub.loc[m]
                pub = PUBLISHED.get(system, {}).get(metric)
                pub_s = "" if pub is None else f" ({_fmt(pub[_PUB_ORDER.index(m)], metric)})"
                fail = f", {int(r['failed'])} failed" if metric == "computation" and r["failed"] else ""
                cells.append(f"{_fmt(r[f'{metric}_mean'], metric)} / "
                             f"{_fmt(r[f'{metric}_median'], metric)}{pub_s}{fail}")
            lines.append(f"| {SYSTEM_LABELS.get(system, system)} | {METRIC_LABELS[metric]} | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_protocols(summaries: dict, methods) -> str:
    """Both protocols side by side: per method, each protocol's mean / median, then the
    published mean.

    ``summaries``: :func:`summarize` frames by protocol name, in column order.
    """
    names = list(summaries)
    head = ["system", "metric"]
    for m in methods:
        head += [f"{LABELS[m]}, {p}" for p in names] + [f"{LABELS[m]}, published"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    systems = list(dict.fromkeys(s for summ in summaries.values() for s in summ["system"]))
    for system in systems:
        subs = {p: summ[summ["system"] == system].set_index("method")
                for p, summ in summaries.items()}
        for metric in METRICS:
            cells = []
            for m in methods:
                for p in names:
                    if m not in subs[p].index:
                        cells.append("")
                        continue
                    r = subs[p].loc[m]
                    fail = (f", {int(r['failed'])} failed" if metric == "computation"
                            and r["failed"] else "")
                    cells.append(f"{_fmt(r[f'{metric}_mean'], metric)} / "
                                 f"{_fmt(r[f'{metric}_median'], metric)}{fail}")
                pub = PUBLISHED.get(system, {}).get(metric)
                cells.append("" if pub is None else _fmt(pub[_PUB_ORDER.index(m)], metric))
            lines.append(f"| {SYSTEM_LABELS.get(system, system)} | {METRIC_LABELS[metric]} | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines)


def table_2_1(out: str, *, trials: int = 50, systems=SYSTEMS, methods=METHODS, jobs: int = 1,
              seed: int = 0, quick: bool = False, progress: bool = True,
              protocol: str = "dissertation") -> pd.DataFrame:
    """Reproduce Table 2.1 under ``protocol``; write its tables to ``out``.

    Parameters
    ----------
    out : str
        Output folder (its ``results.sqlite`` keeps every finished unit).
    trials, systems, methods, jobs, seed, quick, progress
        As every experiment (:func:`invoc.experiments.run_experiment`).
    protocol : {"dissertation", "improved"}
        See :mod:`invoc.experiments.protocols`.  Default: the dissertation's.

    Returns
    -------
    pandas.DataFrame
        One row per (system, trial, method) with the metrics.

    Notes
    -----
    Writes ``table-2.1-PROTOCOL.md`` and ``table-2.1-PROTOCOL.csv`` (per
    cell our mean / median and, in parentheses, the published mean), and
    ``table-2.1.md`` with every protocol whose CSV is in ``out`` side by
    side with the published means (:func:`markdown_protocols`), their
    summaries in ``table-2.1.csv`` (column ``protocol``).
    """
    protocol = get_protocol(protocol).name
    os.makedirs(out, exist_ok=True)
    units = table_units(trials, systems, methods, seed, quick, protocol)
    config = {"trials": trials, "systems": list(systems), "methods": list(methods),
              "seed": seed, "quick": quick, "protocol": protocol}
    with ResultStore(os.path.join(out, "results.sqlite")) as store:
        df = run_units("table-2.1", config, units, table_worker, store=store, jobs=jobs,
                       progress=progress)
    # Rows in the table's order (system, trial, method), whatever the start order.
    df = df.sort_values(["system", "trial", "method"], key=_table_order).reset_index(drop=True)
    summary = summarize(df)
    md = (f"Table 2.1 reproduced under the {protocol} protocol: mean / median over trials "
          "(published mean in parentheses).\n\n" + markdown_table(summary, list(methods)) + "\n")
    artifacts = [write_text(os.path.join(out, f"table-2.1-{protocol}.md"), md),
                 write_csv(os.path.join(out, f"table-2.1-{protocol}.csv"), summary)]
    artifacts += write_side_by_side(out, list(methods), {protocol: summary})
    df.attrs["summary"] = summary
    df.attrs["markdown"] = md
    df.attrs["artifacts"] = artifacts
    return df


def write_side_by_side(out: str, methods, summaries: dict | None = None) -> list[str]:
    """Write ``out/table-2.1.md`` and ``.csv``: every protocol run into ``out``.

    The protocols are those whose ``table-2.1-PROTOCOL.csv`` is in ``out``
    (``summaries`` overrides or adds frames by protocol name), in the order
    of :data:`~invoc.experiments.protocols.PROTOCOLS`.  Returns the paths.
    """
    summaries = dict(summaries or {})
    found = {}
    for name in PROTOCOLS:
        path = os.path.join(out, f"table-2.1-{name}.csv")
        if name in summaries:
            found[name] = summaries[name]
        elif os.path.exists(path):
            found[name] = pd.read_csv(path)
    # Protocols may have been run to different numbers of trials; say so.
    trials = ", ".join(f"{name}: {count_range(summ['trials'])} trials per system"
                       for name, summ in found.items())
    both = ("Table 2.1 reproduced: mean / median over trials under each protocol "
            f"({trials}), and the published mean.\n\n"
            + markdown_protocols(found, list(methods)) + "\n")
    frame = pd.concat([summ.assign(protocol=name) for name, summ in found.items()],
                      ignore_index=True)
    return [write_text(os.path.join(out, "table-2.1.md"), both),
            write_csv(os.path.join(out, "table-2.1.csv"), frame)]


def _table_order(col: pd.Series) -> pd.Series:
    order = {"system": SYSTEMS, "method": METHODS}.get(col.name)
    if order is None:
        return col
    return col.map(lambda v: order.index(v) if v in order else len(order))
