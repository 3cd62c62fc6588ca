"""Run experiment units in parallel processes, resumably.

Each unit is a JSON-serializable dict (its parameters) plus a key; a worker
function turns it into a record of metrics.  Units already in the store for
the same configuration are read back, not recomputed; the rest run in joblib
processes and are written to the store as each finishes.  Every unit draws
its random numbers from a seed derived from the experiment seed and the
unit's own indices, never from the order of execution, so results do not
depend on ``jobs``.

Backends: ``"local"`` (joblib processes on this machine) and ``"dask"``
(a :mod:`dask.distributed` cluster: the scheduler at ``scheduler``, or a
:class:`~distributed.LocalCluster` of ``jobs`` worker processes started for
the run).  With either, the store is written by this process only, as each
unit's result arrives; a Dask worker that dies loses only the units it was
running, which the scheduler reruns on another worker.  :func:`backend`
sets the backend for every :func:`run_units` call inside it (an experiment
may run several), sharing one cluster.
"""

from __future__ import annotations

import contextvars
import time
import traceback
from collections.abc import Callable
from contextlib import contextmanager, nullcontext
from typing import Any

import pandas as pd

from .._interrupt import interruptible
from .store import ResultStore, config_hash

__all__ = ["run_units", "unit_seed", "backend", "BACKENDS", "LostUnitsError"]

BACKENDS = ("local", "dask")


class LostUnitsError(RuntimeError):
    """Units whose Dask workers kept dying (``.keys``); every other unit is in the store."""

    def __init__(self, message: str, keys: list[str]):
        super().__init__(message)
        self.keys = list(keys)


#: The active backend: ("local" | "dask", dask Client or None).
_BACKEND: contextvars.ContextVar = contextvars.ContextVar("invoc_backend",
                                                          default=("local", None))


@contextmanager
def backend(name: str = "local", *, scheduler: str | None = None, jobs: int = 1, client=None):
    """Run the :func:`run_units` calls inside on ``name``'s workers.

    Parameters
    ----------
    name : {"local", "dask"}
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); without
        one (and without ``client``), a loopback ``LocalCluster`` of ``jobs``
        worker processes is started and closed on exit.
    jobs : int
        Worker processes of that LocalCluster (ignored with ``scheduler``).
    client : distributed.Client, optional
        An existing client to use (not closed on exit).
    """
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    with _backend_client(name, scheduler, jobs, client) as cl:
        token = _BACKEND.set((name, cl))
        try:
            yield cl
        finally:
            _BACKEND.reset(token)


def _backend_client(name: str, scheduler: str | None, jobs: int, client):
    """The context that provides :func:`backend`'s client (None for ``"local"``)."""
    if name == "local":
        if scheduler is not None or client is not None:
            raise ValueError("scheduler and client need backend='dask'")
        return nullcontext(None)
    from .._dask import check_client, local_client
    if client is not None:
        check_client(client)
        return nullcontext(client)          # the caller's: not closed on exit
    if scheduler is not None:
        from distributed import Client
        try:
            return Client(scheduler, timeout="30s")
        except OSError as exc:
            raise ValueError(f"cannot reach the Dask scheduler at {scheduler!r}: {exc}") from exc
    return local_client(max(1, int(jobs)))


def unit_seed(seed: int, *indices: int) -> list[int]:
    """Entropy for ``numpy.random.default_rng``: the experiment seed and the unit's indices."""
    return [int(seed), *(int(i) for i in indices)]


def _run_one(worker: Callable[[dict], dict], unit: dict) -> dict:
    # Wall time and CPU time of this process (its solver threads included):
    # on a loaded machine the CPU time is the honest measure of the work.
    start, cpu = time.perf_counter(), time.process_time()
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
    record.setdefault("cpu_time", time.process_time() - cpu)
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
        Worker processes of the local backend; 1 runs in this process.
        (With the Dask backend the cluster's workers run the units.)
    progress : bool
        Show a tqdm progress bar.

    Raises
    ------
    LostUnitsError
        Dask backend only: some units were lost with their workers more
        often than the scheduler retries (``distributed.scheduler.allowed-failures``);
        every other unit is stored, and rerunning runs just those.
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
    kind, client = _BACKEND.get()
    lost: list[str] = []
    try:
        if kind == "dask" and todo:
            from .._dask import map_bounded, n_workers
            # Units are small dicts: many in flight keep every worker busy.
            window = 4 * n_workers(client)
            stream = map_bounded(client, _run_one, ((worker, u) for u in todo),
                                 window=window, name=experiment,
                                 on_lost=lambda i, exc: lost.append(todo[i]["key"]))
            results = (rec for _, rec in stream)
        elif jobs == 1 or len(todo) <= 1:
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
    if lost:
        raise LostUnitsError(f"{experiment}: {len(lost)} unit(s) lost with their Dask workers "
                             f"(each worker running them died): {', '.join(lost[:10])}"
                             f"{' ...' if len(lost) > 10 else ''}; the other units are stored, "
                             "rerun the same command to run these", lost)
    return pd.DataFrame([done[k] for k in keys])
