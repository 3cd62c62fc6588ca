"""What the experiments share: systems, methods, colours, trial units, one file writer."""

from __future__ import annotations

import os
from functools import lru_cache

import numpy as np

from .._files import atomic_write
from ..errors import IOCSolveError
from ..systems import TRIAL_GENERATORS, perfect_observation
from .protocols import IMPROVED
from .runner import unit_seed

__all__ = ["SYSTEMS", "METHODS", "COLORS", "LABELS", "SYSTEM_IDS", "draw_trial",
           "method_options", "fit_and_evaluate", "write_text", "write_csv", "format_metric"]


def write_text(path: str | os.PathLike, text: str) -> str:
    """Write ``text`` to ``path`` atomically (all or nothing); return the path.

    Every experiment writes its Markdown (and other text) outputs through
    this, so that an interrupted run never leaves a half-written file.
    """
    with atomic_write(path, "w") as fh:
        fh.write(text)
    return os.fspath(path)


def write_csv(path: str | os.PathLike, frame, *, index: bool = False) -> str:
    """Write a pandas DataFrame as CSV to ``path`` atomically; return the path."""
    with atomic_write(path, "w") as fh:
        frame.to_csv(fh, index=index)
    return os.fspath(path)


#: Metrics shown as counts and as seconds in the tables; every other one as an error.
COUNT_METRICS = ("forward_problems", "shooting_runs")
SECONDS_METRICS = ("computation", "computation_s", "cpu_time")


def format_metric(value, metric: str) -> str:
    """One table cell: counts as integers, times to 3 digits, errors as ``1.23e-04``."""
    if value is None or not np.isfinite(value):
        return "n/a"
    if metric in COUNT_METRICS:
        return f"{value:.0f}"
    if metric in SECONDS_METRICS:
        return f"{value:.3g}"
    return f"{value:.2e}"

def count_range(counts) -> str:
    """``"10"``, or ``"2 to 10"`` where the counts (trials per point or cell) differ."""
    lo, hi = int(np.min(counts)), int(np.max(counts))
    return f"{lo}" if lo == hi else f"{lo} to {hi}"


SYSTEMS = ("lqr", "unicycle", "elastica")
METHODS = ("mombaur", "abbeel", "ratliff", "residual")
#: The dissertation's colours (fig. 2.7 caption), used by every figure.
COLORS = {"mombaur": "tab:blue", "abbeel": "tab:green", "ratliff": "tab:red",
          "residual": "magenta", "eiv": "tab:orange", "eiv_positions": "tab:brown"}
LABELS = {"mombaur": "Mombaur", "abbeel": "Abbeel", "ratliff": "Ratliff",
          "residual": "Residual (new)", "eiv": "Errors-in-variables",
          "eiv_positions": "Errors-in-variables, positions only"}
SYSTEM_LABELS = {"lqr": "LQR", "unicycle": "Unicycle", "elastica": "Elastica"}
#: Stable indices: a trial's random numbers depend on (seed, system, trial) only.
SYSTEM_IDS = {"lqr": 0, "unicycle": 1, "elastica": 2, "walkthrough": 3}


@lru_cache(maxsize=32)
def draw_trial(system: str, seed: int, index: int, elastica_weights: str = "first_one"):
    """The ``index``-th random trial of ``system`` and its perfect observation.

    ``elastica_weights``: how the elastica's true weights are drawn (see
    :func:`invoc.systems.elastica_trial`; ignored for the other systems).
    Cached per process: the units of one trial (one per method) share it.
    """
    rng = np.random.default_rng(unit_seed(seed, SYSTEM_IDS[system], index))
    extra = {"weight_draw": elastica_weights} if system == "elastica" else {}
    trial = TRIAL_GENERATORS[system](rng, **extra)
    return trial, perfect_observation(trial)


def method_options(method: str, *, quick: bool, seed: int) -> dict:
    """Options of each method in the experiments.

    The bi-level methods get a seeded random initial guess and their own
    default termination rules (the dissertation's), with smaller iteration
    caps in quick mode; the residual method needs none.
    """
    if method == "residual":
        return {}
    opts: dict = {"seed": int(seed)}
    if not quick:
        return opts          # the methods' own defaults (the dissertation's rules)
    if method == "mombaur":
        opts["max_evaluations"] = 150
    elif method in ("abbeel", "ratliff"):
        opts["max_iterations"] = 10
    return opts


#: How predictions are solved by default (the improved protocol's): the most
#: exact forward method for each system, so that the trajectory and feature
#: errors measure the learned weights and not the forward solver's
#: discretization.
PREDICTION_OPTIONS = IMPROVED.prediction_options


def fit_and_evaluate(problem, observations, method: str, true_weights, *, quick: bool,
                     seed: int, system: str, evaluate_on=None,
                     options: dict | None = None,
                     prediction_options: dict | None = None) -> dict:
    """Run one method and measure it as Table 2.1 does.

    ``options`` go to :func:`invoc.fit` on top of :func:`method_options`;
    ``prediction_options`` are the ``forward_options`` of the predictions
    (default :data:`PREDICTION_OPTIONS` of ``system``).

    Returns a flat record: ``computation`` (s), ``forward_problems``,
    ``parameter_error`` (unit-norm convention), ``parameter_error_first``,
    ``feature_error``, ``trajectory_error``, ``success``, the learned
    ``weights`` and the method's ``history`` of progress measures.
    """
    from ..ioc import fit
    opts = method_options(method, quick=quick, seed=seed)
    opts.update(options or {})
    res = fit(problem, observations, method=method, **opts)
    if not res.success and res.n_forward_solves and \
            res.n_failed_forward_solves == res.n_forward_solves:
        # No forward solve succeeded: the weights are the initial guess, and
        # the row's errors would describe that, not the method.  The runner
        # records the unit as failed with this reason.
        raise IOCSolveError(f"{method}: {res.message}")
    # The row is IOCResult.summary's (one builder of Table 2.1's figures),
    # under the column names the stored experiment records have always used.
    row = res.summary(true_weights, problem=problem, observations=evaluate_on or observations,
                      forward_options=(PREDICTION_OPTIONS[system] if prediction_options is None
                                       else prediction_options))
    return {
        "computation": row["computation_s"], "forward_problems": row["forward_problems"],
        "failed_forward_problems": row["failed_forward_problems"],
        "iterations": row["iterations"], "success": row["success"],
        "message": res.message, "weights": np.asarray(res.weights).tolist(),
        "true_weights": np.asarray(true_weights).tolist(),
        "history": [_progress(h) for h in res.history],
        "feature_error": row["feature_error"], "trajectory_error": row["trajectory_error"],
        "n_failed_predictions": row["failed_predictions"],
        "parameter_error": row["parameter_error"],
        "parameter_error_first": row["parameter_error_first"],
    }


def _progress(entry: dict) -> float | None:
    """The progress measure of one history entry (``IOCResult.history``)."""
    value = entry.get("progress")
    return None if value is None else float(value)
