"""Quick mode of table-5.1 (chapter 5): the whole chain runs, its numbers are sane, and an
interrupted run resumes unit by unit to the same table."""

import json
import os
import sqlite3

import numpy as np
import pytest

from invoc.experiments import run_experiment
from invoc.experiments import table51


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """One uninterrupted quick run from the command line (jobs 1): the reference table."""
    from invoc.cli import main
    out = str(tmp_path_factory.mktemp("t51") / "uninterrupted")
    assert main(["experiment", "table-5.1", "--quick", "--no-progress", "--out", out]) == 0
    return out


def test_table_5_1_quick_from_cli(quick_run):
    out = quick_run
    for name in ("table-5.1.md", "table-5.1.csv", "table-5.1.json", "fig-5.2.png",
                 "fig-5.3.png", "fig-5.4.png", "fig-5.5.png", "fig-5.6.png"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    summary = json.load(open(os.path.join(out, "table-5.1.json")))
    # The refined time-optimal schedule is faster than switching-time optimization's and the
    # costate fit certifies it; ILC reduces the terminal error.
    assert summary["T_refined"] < summary["T_sto"]
    assert summary["certified"] is True
    e = np.asarray(summary["ilc_error_norms"])
    assert e[-1] < e[0]
    md = open(os.path.join(out, "table-5.1.md")).read()
    assert "(0.49)" in md and "(0.21)" in md and "| x_f error (m)" in md
    assert "Weakly or not determined by one maneuver:" in md and "`(y-yg)^2`" in md
    assert "## Flight time" in md and "about 0.25 s" in md
    # Flight times with the envelope each flight used (thrust around hover), and the
    # time-optimal flight under the learned flight's envelope.
    ft = summary["flight_times"]
    for name in ("new", "time-optimal", "intent"):
        assert ft[name]["peak_thrust"] > 1.0 > ft[name]["min_thrust"] > 0.0, name
    assert summary["matched_bounds"]["status"] == "ok"
    assert 0.3 < summary["matched_bounds"]["refined_T"] < 3.0


def _units(path):
    with sqlite3.connect(path) as con:
        return dict(con.execute("SELECT unit, finished_at FROM units"))


def test_table_5_1_interrupted_run_resumes_to_the_same_table(quick_run, tmp_path, monkeypatch):
    # Start from the reference store with the later stages lost (as if the run had been
    # stopped after the IOC), interrupt it again in the middle of the Table 5.1 flights,
    # then resume with two processes: the table must be the uninterrupted one.
    out = str(tmp_path / "resumed")
    os.makedirs(out)
    store = os.path.join(out, "results.sqlite")
    with sqlite3.connect(os.path.join(quick_run, "results.sqlite")) as src, \
            sqlite3.connect(store) as dst:
        src.backup(dst)
    with sqlite3.connect(store) as con:
        con.execute("DELETE FROM units WHERE unit LIKE 'exemplar/%' OR unit LIKE 'flight/%' "
                    "OR unit = 'plan/matched'")
    kept = _units(store)
    assert "ioc" in kept and not any(k.startswith("flight/") for k in kept)

    real = table51._WORKERS["flight"]

    def interrupted(unit):
        if unit["key"] == "flight/new/1":
            raise KeyboardInterrupt
        return real(unit)

    monkeypatch.setitem(table51._WORKERS, "flight", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_experiment("table-5.1", out=out, quick=True, progress=False)
    stopped = _units(store)
    assert "exemplar/0" in stopped and "flight/new/0" in stopped
    assert "flight/new/1" not in stopped and "flight/time-optimal/0" not in stopped
    assert not os.path.exists(os.path.join(out, "table-5.1.md"))    # nothing half-done

    monkeypatch.setitem(table51._WORKERS, "flight", real)
    run_experiment("table-5.1", out=out, quick=True, progress=False, jobs=2)
    resumed = _units(store)
    # Units finished before are read back, not recomputed; the rest ran.
    assert all(resumed[k] == v for k, v in stopped.items())
    assert set(resumed) == set(_units(os.path.join(quick_run, "results.sqlite")))
    for name in ("table-5.1.md", "table-5.1.csv"):
        assert (open(os.path.join(out, name)).read()
                == open(os.path.join(quick_run, name)).read()), name


def test_table_5_1_rejects_chapter_2_systems(tmp_path):
    with pytest.raises(ValueError, match="quadrotor"):
        run_experiment("table-5.1", out=str(tmp_path), systems=["lqr"], quick=True)


def test_eiv_comparison_ideal_record_within_standard_errors_pilot_shows_mismatch(tmp_path):
    """Both cases of eiv_comparison (a simulated demonstration and two EIV fits, about
    12 s on an idle core).  The ideal record
    (the pilot's intended optimal flight of the hidden weights, recorded like mocap) is
    explained at the noise level and the weights the longitudinal manoeuvre determines lie
    within 3 standard errors of the hidden ones; the flown record is not optimal for any
    weights of the class (misfit many times the noise)."""
    from invoc.systems.quadrotor import BASIS_NAMES
    from invoc.systems.quadrotor.demonstrations import PILOT_WEIGHTS
    cases = table51.eiv_comparison(str(tmp_path), seed=0)
    a, b = cases["ideal"], cases["pilot"]
    assert a["success"] and 0.7 < a["goodness_of_fit"] < 1.4, a["goodness_of_fit"]
    for name in ("(z-zg)^2", "vx^2", "vz^2", "theta^2", "u2^2", "(u4-mg)^2"):
        j = BASIS_NAMES.index(name)
        z = (a["weights"][j] - PILOT_WEIGHTS[j]) / a["standard_errors"][j]
        assert abs(z) < 3, (name, z)
    assert b["success"] and b["goodness_of_fit"] > 5
    md = open(os.path.join(tmp_path, "table-5.1-eiv.md")).read()
    assert "| `u2^2` | 200 |" in md
    assert json.load(open(os.path.join(tmp_path, "table-5.1-eiv.json")))["seed"] == 0
