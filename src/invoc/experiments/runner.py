"""Run experiment units in parallel processes, resumably.

Each unit is a JSON-serializable dict (its parameters) plus a key; a worker
function turns it into a record of metrics.  Units already in the store for
the same configuration are read back, not recomputed; the rest run in joblib
processes and are written to the store as each finishes.  Every unit draws
its random numbers from a seed derived from the experiment seed and the
unit's own indices, never from the order of execution, so results do not
depend on ``jobs``.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from typing import Any

import pandas as pd

from .._interrupt import interruptible
from .store import ResultStore, config_hash

__all__ = ["run_units", "unit_seed"]


def unit_seed(seed: int, *indices: int) -> list[int]:
    """Entropy for ``numpy.random.default_rng``: the experiment seed and the unit's indices."""
    return [int(seed), *(int(i) for i in indices)]


def _run_one(worker: Callable[[dict], dict], unit: dict) -> dict:
    start = time.perf_counter()
    try:
        # An interrupt stops the run and stores nothing for this unit; it is
        # never recorded as a failure (CasADi would turn it into one).
        with interruptible():
            record = dict(worker(unit))
        record.setdefault("status", "ok")
    except Exception as exc:  # a failed unit is recorded with its reason, never dropped
        record = {"status": "failed", "reason": f"{type(exc).__name__}: {exc}",
                  "traceback": traceback.format_exc(limit=5)}
    record.setdefault("elapsed", time.perf_counter() - start)
    return {**unit, **record}


def run_units(experiment: str, config: dict[str, Any], units: list[dict],
              worker: Callable[[dict], dict], *, store: ResultStore, jobs: int = 1,
              progress: bool = True) -> pd.DataFrame:
    """Run (or read back) every unit and return one row per unit.

    Parameters
    ----------
    experiment : str
        Experiment name.
    config : dict
        Everything the results depend on (not ``jobs``); hashed to key the store.
    units : list of dict
        Each with a unique ``"key"`` and the worker's parameters.
    worker : callable
        A module-level function ``unit -> record dict`` (picklable for joblib).
    store : ResultStore
    jobs : int
        Worker processes; 1 runs in this process.
    progress : bool
        Show a tqdm progress bar.
    """
    keys = [u["key"] for u in units]
    if len(set(keys)) != len(keys):
        raise ValueError("unit keys must be unique")
    chash = config_hash({"experiment": experiment, **config})
    done = store.finished(experiment, chash)
    todo = [u for u in units if u["key"] not in done]
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(units), initial=len(units) - len(todo), desc=experiment,
                   unit="unit", leave=False)
    try:
        if jobs == 1 or len(todo) <= 1:
            results = (_run_one(worker, u) for u in todo)
        else:
            from joblib import Parallel, delayed
            results = Parallel(n_jobs=jobs, return_as="generator_unordered")(
                delayed(_run_one)(worker, u) for u in todo)
        for rec in results:
            store.put(experiment, chash, rec["key"], rec)
            done[rec["key"]] = rec
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return pd.DataFrame([done[k] for k in keys])
