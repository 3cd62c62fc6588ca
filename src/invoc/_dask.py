"""Independent units of work on a Dask cluster (``dask.distributed``).

Two kinds of work in invoc are a map over independent pieces followed by a
small combination on the caller's side: an experiment sweep (each unit a
dict of parameters, each result one row of a table) and a pooled fit over
many observations (each chunk of observations reduced to ``k x k`` forms
that the caller sums).  Both go through :func:`map_bounded`, which

* submits each piece once, with its data in the task (so that a piece's
  data travels to one worker once, and again only if that worker dies
  before finishing it);
* keeps at most ``window`` pieces in flight, so that neither the scheduler
  nor the workers ever hold more than a bounded number of pieces, however
  many there are;
* yields results to the caller as they finish (the caller writes its store,
  sums its forms): workers never write files;
* relies on the scheduler's own failure handling: a piece whose worker dies
  is rerun on another worker (up to ``distributed.scheduler.allowed-failures``
  times, default 3, after which :class:`distributed.KilledWorker` is raised
  for that piece alone).

:func:`local_client` starts a :class:`distributed.LocalCluster` of worker
processes on the loopback interface, one thread each (invoc's solvers use
one BLAS thread; the parallelism is across processes).

Dask is an optional dependency (``pip install invoc[dask]``); this module
imports it only when called.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["map_bounded", "local_client", "check_client", "n_workers", "loads_cached"]


def _distributed():
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - the extra is installed in CI
        raise ImportError("the Dask backend needs dask.distributed: pip install "
                          "'invoc[dask]' (or dask[distributed])") from exc
    return distributed


def check_client(client) -> Any:
    """Return ``client`` if it is a :class:`distributed.Client`, else raise TypeError."""
    distributed = _distributed()
    if not isinstance(client, distributed.Client):
        raise TypeError(f"client must be a dask.distributed.Client, got "
                        f"{type(client).__name__}")
    if client.status not in ("running", "connecting", "newly-created"):
        raise ValueError(f"client is not connected (status {client.status!r})")
    return client


def n_workers(client) -> int:
    """Number of workers the scheduler knows now (at least 1)."""
    return max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))


@contextmanager
def local_client(workers: int = 2, *, processes: bool = True):
    """A :class:`distributed.Client` on a new loopback :class:`distributed.LocalCluster`.

    Parameters
    ----------
    workers : int
        Worker processes (threads with ``processes=False``), one thread each.
    processes : bool
        Worker processes (default) or threads of this process.
    """
    distributed = _distributed()
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    # Worker processes talk TCP on the loopback interface only; threads use
    # the in-process transport.
    where = {"host": "127.0.0.1"} if processes else {}
    cluster = distributed.LocalCluster(
        n_workers=int(workers), threads_per_worker=1, processes=processes,
        dashboard_address=None, silence_logs=40, **where)
    try:
        with distributed.Client(cluster) as client:
            yield client
    finally:
        cluster.close()


def map_bounded(client, fn: Callable, pieces: Iterable[tuple], *, window: int,
                name: str = "invoc", retries: int = 0,
                on_lost: Callable[[int, BaseException], None] | None = None
                ) -> Iterator[tuple[int, Any]]:
    """Run ``fn(*args)`` for each ``args`` of ``pieces`` on the cluster; yield ``(index, result)``.

    Results come in the order they finish.  At most ``window`` pieces are in
    flight at a time.  An exception raised by ``fn`` is raised here (the
    pieces still in flight are cancelled).  A piece lost with its workers
    (:class:`distributed.KilledWorker`, after the scheduler's own retries) is
    passed to ``on_lost(index, exc)`` and skipped when ``on_lost`` is given,
    else raised.

    Parameters
    ----------
    client : distributed.Client
    fn : callable
        A module-level function (pickled by reference).
    pieces : iterable of tuple
        The arguments of each call; consumed lazily.
    window : int
        Most pieces submitted and not yet yielded.
    name : str
        Prefix of the task keys (shown on the dashboard).
    retries : int
        Extra attempts of a piece whose ``fn`` raised (Dask's ``retries``;
        a dead worker is handled by the scheduler regardless).
    """
    distributed = _distributed()
    window = max(1, int(window))
    source = iter(enumerate(pieces))
    token = uuid.uuid4().hex[:8]
    pending: dict = {}
    done = distributed.as_completed()

    def submit_next() -> bool:
        try:
            index, args = next(source)
        except StopIteration:
            return False
        fut = client.submit(fn, *args, key=f"{name}-{token}-{index}", pure=False,
                            retries=retries)
        pending[fut] = index
        done.add(fut)
        return True

    try:
        for _ in range(window):
            if not submit_next():
                break
        for fut in done:
            index = pending.pop(fut)
            try:
                result = fut.result()
            except distributed.KilledWorker as exc:
                if on_lost is None:
                    raise
                on_lost(index, exc)
                result = None
            else:
                yield index, result
            finally:
                fut.release()
            submit_next()
    finally:
        if pending:
            client.cancel(list(pending))


_LOADED: dict = {}


def loads_cached(blob: bytes) -> Any:
    """``pickle.loads(blob)``, once per blob and worker thread.

    For what a task carries pickled and a worker would otherwise rebuild for
    every task: a residual block evaluator (its mapped CasADi Functions), a
    problem (its compiled layer and the solvers cached on it).  One copy per
    thread, since CasADi evaluation buffers and IPOPT instances must not be
    shared between threads; at most 16 kept.
    """
    import hashlib
    import pickle
    import threading
    key = (hashlib.sha1(blob).hexdigest(), threading.get_ident())
    obj = _LOADED.get(key)
    if obj is None:
        if len(_LOADED) >= 16:
            _LOADED.clear()
        obj = _LOADED[key] = pickle.loads(blob)
    return obj
