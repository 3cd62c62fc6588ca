"""The Dask backend of the experiment runner against the local backend.

References: the same units run by the local backend in a fresh store (the
runner's results depend only on the units' own seeds, never on where or in
which order they ran).  The cluster is a loopback ``LocalCluster`` of two
worker processes, started once for the module; a worker is killed with
SIGKILL (a real process death, as when a cluster node fails), not asked to
leave.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import time

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("distributed")

from invoc._dask import local_client
from invoc.cli import main
from invoc.experiments import run_experiment
from invoc.experiments.runner import LostUnitsError, backend, run_units, unit_seed
from invoc.experiments.store import ResultStore


def _slow_worker(unit):
    # The log shows every start of a unit: a unit whose worker was killed
    # while running it starts twice.
    with open(unit["log"], "a") as fh:
        fh.write(unit["key"] + "\n")
    time.sleep(unit["sleep"])
    rng = np.random.default_rng(unit_seed(unit["seed"], unit["i"]))
    return {"value": float(rng.normal()), "pid": 0}


def _units(tmp_path, n, sleep):
    return [{"key": f"u{i}", "i": i, "seed": 11, "sleep": sleep,
             "log": str(tmp_path / "starts.log")} for i in range(n)]


@pytest.fixture(scope="module")
def client():
    with local_client(2) as cl:
        cl.wait_for_workers(2, timeout=120)
        yield cl


class _KillingStore(ResultStore):
    """Kills (SIGKILL) a worker that is running a unit when the first unit arrives."""

    def __init__(self, path, client):
        super().__init__(path)
        self.client, self.killed = client, None

    def put(self, *args, **kwargs):
        super().put(*args, **kwargs)
        if self.killed is None:
            busy = [w for w, keys in self.client.processing().items() if keys]
            assert busy, "no unit in flight to lose"
            pid = self.client.run(os.getpid, workers=[busy[0]])[busy[0]]
            os.kill(pid, signal.SIGKILL)
            self.killed = pid


def test_killed_worker_loses_only_its_unit(tmp_path, client):
    units = _units(tmp_path, 8, 0.25)
    with ResultStore(tmp_path / "local.sqlite") as store:
        local = run_units("toy", {}, [dict(u, log=str(tmp_path / "l.log")) for u in units],
                          _slow_worker, store=store, progress=False)
    with _KillingStore(tmp_path / "dask.sqlite", client) as store, backend("dask", client=client):
        dist = run_units("toy", {}, units, _slow_worker, store=store, progress=False)
        assert store.killed is not None
    starts = (tmp_path / "starts.log").read_text().split()
    # The unit that was running on the killed worker ran again elsewhere;
    # no finished unit was recomputed.
    assert len(starts) > len(units) and set(starts) == {u["key"] for u in units}
    assert len(starts) - len(set(starts)) <= 1 + 1   # at most the units it held
    assert (dist["status"] == "ok").all()
    pd.testing.assert_frame_equal(dist[["key", "status", "value"]],
                                  local[["key", "status", "value"]])
    # And the store has every unit: a rerun recomputes nothing.
    with ResultStore(tmp_path / "dask.sqlite") as store, backend("dask", client=client):
        again = run_units("toy", {}, units, _slow_worker, store=store, progress=False)
    assert len((tmp_path / "starts.log").read_text().split()) == len(starts)
    pd.testing.assert_frame_equal(again[["key", "value"]], dist[["key", "value"]])


def test_table_2_1_same_on_dask_and_local(tmp_path, client):
    opts = dict(quick=True, systems=["lqr"], methods=["residual"],
                trials=2, progress=False)
    local = run_experiment("table-2.1", out=str(tmp_path / "local"), jobs=1, **opts)
    # Through the command line, with the scheduler's address as a cluster user
    # would give it.
    address = client.scheduler.address
    rc = main(["experiment", "table-2.1", "--quick", "--systems", "lqr",
               "--methods", "residual", "--trials", "2", "--no-progress",
               "--backend", "dask", "--scheduler", address, "--out", str(tmp_path / "dask")])
    assert rc == 0
    # Count the rows with sqlite3 itself, not through the store under test.
    con = sqlite3.connect(tmp_path / "dask" / "results.sqlite")
    try:
        rows = con.execute("SELECT COUNT(*) FROM units").fetchone()[0]
    finally:
        con.close()
    assert rows == len(local)
    dist = run_experiment("table-2.1", out=str(tmp_path / "dask"), backend="dask",
                          client=client, **opts)   # read back from the store
    assert (local["status"] == "ok").all()
    cols = [c for c in local.columns if c not in ("elapsed", "traceback")]
    numeric = local[cols].select_dtypes("number").columns
    pd.testing.assert_frame_equal(dist[cols].drop(columns=numeric), local[cols].drop(
        columns=numeric))
    # Forward-solve results agree to rounding of the same computation; the
    # timing columns are the only ones that may differ.
    timing = [c for c in numeric if "time" in c or c == "computation"]
    for c in numeric:
        if c in timing:
            continue
        np.testing.assert_allclose(dist[c].to_numpy(float), local[c].to_numpy(float),
                                   rtol=1e-12, atol=1e-14, err_msg=c)
    md_local = open(tmp_path / "local" / "table-2.1.md").read()
    assert md_local.count("|") > 10


def test_backend_arguments_are_checked(tmp_path):
    with pytest.raises(ValueError, match="backend must be one of"):
        run_experiment("table-2.1", out=str(tmp_path), backend="spark", quick=True)
    assert main(["experiment", "table-2.1", "--quick", "--scheduler", "tcp://127.0.0.1:1",
                 "--out", str(tmp_path)]) == 2
    with pytest.raises(TypeError, match="dask.distributed.Client"):
        with backend("dask", client="tcp://127.0.0.1:1"):
            pass


def test_lost_units_are_reported_not_stored(tmp_path, client, monkeypatch):
    """A unit that kills every worker it runs on is lost after the scheduler's
    retries: reported by key, the other units stored."""
    client.wait_for_workers(2, timeout=120)
    scheduler = client.cluster.scheduler          # in this process (LocalCluster)
    monkeypatch.setattr(scheduler, "allowed_failures", 0)
    if True:
        units = _units(tmp_path, 3, 0.0)
        units[1]["sleep"] = "exit"
        with ResultStore(tmp_path / "lost.sqlite") as store, \
                backend("dask", client=client):
            with pytest.raises(LostUnitsError, match="u1") as err:
                run_units("toy", {}, units, _exiting_worker, store=store, progress=False)
            # u1 is lost; a unit queued on the same worker when it died may be
            # lost with it; every other unit is stored.
            stored = set(store.finished("toy", _chash()))
            assert "u1" in err.value.keys and "u1" not in stored
            assert stored | set(err.value.keys) == {"u0", "u1", "u2"}
    client.wait_for_workers(2, timeout=120)


def _exiting_worker(unit):
    if unit["sleep"] == "exit":
        os._exit(1)
    return _slow_worker(unit)


def _chash():
    from invoc.experiments.store import config_hash
    return config_hash({"experiment": "toy"})
