"""The resumable runner: nothing lost, nothing recomputed, independent of jobs.

The reference for "resumed" is an uninterrupted run of the same units in a
fresh store; the reference for "deterministic" is the same run with another
number of processes.
"""

import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from invoc.experiments.runner import run_units, unit_seed
from invoc.experiments.store import ResultStore

CALLS_FILE = "calls.log"


def _toy_worker(unit):
    # Record every call, so that the tests can tell recomputed units apart.
    with open(unit["log"], "a") as fh:
        fh.write(unit["key"] + "\n")
    if unit["i"] == 3:
        raise RuntimeError("forward solve did not converge")
    rng = np.random.default_rng(unit_seed(unit["seed"], unit["i"]))
    return {"value": float(rng.normal())}


def _units(tmp_path, n=6):
    return [{"key": f"u{i}", "i": i, "seed": 5, "log": str(tmp_path / CALLS_FILE)}
            for i in range(n)]


def test_failed_units_are_recorded_and_resume_reads_back(tmp_path):
    store = ResultStore(tmp_path / "a" / "results.sqlite")
    df = run_units("toy", {"n": 6}, _units(tmp_path), _toy_worker, store=store,
                   progress=False)
    assert list(df["status"]) == ["ok", "ok", "ok", "failed", "ok", "ok"]
    assert "did not converge" in df.loc[3, "reason"]
    assert (tmp_path / CALLS_FILE).read_text().count("\n") == 6
    again = run_units("toy", {"n": 6}, _units(tmp_path), _toy_worker, store=store,
                      progress=False)
    assert (tmp_path / CALLS_FILE).read_text().count("\n") == 6      # nothing recomputed
    pd.testing.assert_frame_equal(df[["key", "status", "value"]],
                                  again[["key", "status", "value"]])
    # Another configuration is another set of units.
    run_units("toy", {"n": 7}, _units(tmp_path), _toy_worker, store=store, progress=False)
    assert (tmp_path / CALLS_FILE).read_text().count("\n") == 12
    store.close()


def test_results_do_not_depend_on_jobs(tmp_path):
    with ResultStore(tmp_path / "one.sqlite") as s1, ResultStore(tmp_path / "two.sqlite") as s2:
        a = run_units("toy", {}, _units(tmp_path), _toy_worker, store=s1, jobs=1, progress=False)
        b = run_units("toy", {}, _units(tmp_path), _toy_worker, store=s2, jobs=2, progress=False)
    pd.testing.assert_frame_equal(a[["key", "status", "value"]], b[["key", "status", "value"]])


def test_duplicate_keys_rejected(tmp_path):
    units = _units(tmp_path, 2)
    units[1]["key"] = units[0]["key"]
    with ResultStore(tmp_path / "s.sqlite") as store, pytest.raises(ValueError, match="unique"):
        run_units("toy", {}, units, _toy_worker, store=store, progress=False)


def _table(out):
    with open(os.path.join(out, "table-2.1.md")) as fh:
        return fh.read()


def _rows(out):
    path = os.path.join(out, "results.sqlite")
    if not os.path.exists(path):
        return 0
    con = sqlite3.connect(path, timeout=30)
    try:
        return con.execute("SELECT COUNT(*) FROM units").fetchone()[0]
    except sqlite3.OperationalError:      # the store is being created
        return 0
    finally:
        con.close()


def test_killed_experiment_resumes_to_the_same_table(tmp_path):
    cmd = [sys.executable, "-m", "invoc", "experiment", "table-2.1", "--quick", "--trials", "3",
           "--systems", "lqr", "unicycle", "--methods", "residual", "--no-progress"]
    ref = str(tmp_path / "ref")
    subprocess.run(cmd + ["--out", ref], check=True, capture_output=True, timeout=600)
    out = str(tmp_path / "run")
    proc = subprocess.Popen(cmd + ["--out", out], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline:
        if _rows(out) >= 2:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = _rows(out)
    assert 2 <= done < 6, "the kill should land mid-run"
    assert not os.path.exists(os.path.join(out, "table-2.1.md"))
    subprocess.run(cmd + ["--out", out], check=True, capture_output=True, timeout=600)
    assert _rows(out) == 6
    # Timings differ between runs; everything else in the table must not.
    strip = lambda md: [line.split("|")[1:3] + line.split("|")[3:] for line in md.splitlines()
                        if "computation" not in line]
    assert strip(_table(out)) == strip(_table(ref))
