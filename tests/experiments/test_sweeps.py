"""Figures 2.7-2.9 as averages over trials (issue 11).

The statistics are recomputed here from the stored per-trial records with
plain NumPy, independently of :func:`invoc.experiments.sweeps.sweep_summary`;
the elastica's length perturbation is checked against the nominal
observation, which the perturbation must move by O(eps).
"""

import os

import numpy as np
import pandas as pd
import pytest

from invoc.experiments import run_experiment
from invoc.experiments.common import draw_trial
from invoc.experiments.sweeps import inaccurate_observation
from invoc.experiments.store import ResultStore


@pytest.fixture(scope="module")
def fig29(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("fig29"))
    df = run_experiment("fig-2.9", out=out, quick=True, trials=3, systems=["lqr"],
                        methods=["residual", "residual_free"], progress=False)
    return out, df


def test_quick_sweep_averages_over_the_requested_trials(fig29):
    out, df = fig29
    assert (df["status"] == "ok").all(), df.loc[df["status"] != "ok", "reason"].tolist()
    summary = df.attrs["summary"]
    # 2 modes x 2 values x 2 methods, each point with its 3 trials
    assert len(summary) == 8
    assert (summary["trials"] == 3).all() and (summary["parameter_error_n"] == 3).all()
    for _, row in summary.iterrows():
        sel = df[(df["mode"] == row["mode"]) & (df["method"] == row["method"])
                 & (df["value"] == row["value"])]
        values = sel["parameter_error"].to_numpy(float)
        assert sorted(sel["trial"]) == [0, 1, 2]
        assert len(np.unique(values)) == 3          # three different trials, not one repeated
        assert row["parameter_error_mean"] == pytest.approx(values.mean(), rel=1e-12)
        assert row["parameter_error_median"] == pytest.approx(np.median(values), rel=1e-12)
        assert row["parameter_error_min"] == values.min()
        assert row["parameter_error_max"] == values.max()
    for name in ("fig-2.9.png", "fig-2.9.md", "fig-2.9.csv"):
        assert os.path.getsize(os.path.join(out, name)) > 0
    csv = pd.read_csv(os.path.join(out, "fig-2.9.csv"))
    assert np.allclose(csv["parameter_error_mean"], summary["parameter_error_mean"], rtol=1e-12)
    md = open(os.path.join(out, "fig-2.9.md")).read()
    assert "Residual, z(tf) free (eq. 2.34)" in md and "| LQR | noise |" in md


def test_transversality_helps_on_noisy_free_end_observations(fig29):
    # The same spline, with and without p(tf) = 0: imposing a true condition
    # of the free-end problem cannot make the fit of exact data worse, and on
    # the period sweep both are fits of nearly exact observations.
    _, df = fig29
    s = df.attrs["summary"].set_index(["mode", "method", "value"])["parameter_error_mean"]
    for value in (0.002, 0.02):
        assert s[("period", "residual", value)] <= 1.01 * s[("period", "residual_free", value)]


def _finish_times(store):
    import sqlite3
    with sqlite3.connect(store.path) as con:
        return dict(con.execute("SELECT unit, finished_at FROM units").fetchall())


def test_more_trials_reuse_the_finished_ones(fig29, tmp_path):
    out, df = fig29
    with ResultStore(os.path.join(out, "results.sqlite")) as store:
        before = _finish_times(store)
    more = run_experiment("fig-2.9", out=out, quick=True, trials=4, systems=["lqr"],
                          methods=["residual"], progress=False)
    with ResultStore(os.path.join(out, "results.sqlite")) as store:
        after = _finish_times(store)
    assert all(after[k] == v for k, v in before.items())       # none recomputed
    assert len(after) == len(before) + 4                         # trial 3 at 4 points
    assert (more.attrs["summary"]["trials"] == 4).all()


def test_elastica_length_perturbation_is_a_longer_rod():
    _, nominal = draw_trial("elastica", 0, 0)
    s = np.linspace(0.0, 1.0, 401)
    ratios = []
    for delta in (1e-4, 1e-3):
        trial, true, obs, eps = inaccurate_observation("elastica", 0, delta, 0)
        assert 0 < eps < delta
        assert true.tf == pytest.approx(1.0 + eps, rel=0, abs=1e-15)   # the horizon, not a speed
        assert obs.t[0] == 0.0 and obs.t[-1] == pytest.approx(1.0, abs=1e-12)
        # The observation's ends are the nominal clamps, and it is the longer
        # rod seen in normalized arc length: |d(x1, x2)/ds| = 1 + eps, which
        # the unit-speed model cannot reproduce.
        assert np.allclose(obs.x[[0, -1]], [trial.x0, trial.xf], atol=1e-8)
        speed = np.hypot(*obs.state_at(s, nu=1)[:, :2].T)
        assert np.allclose(speed, 1.0 + eps, rtol=1e-5)
        gap = np.max(np.abs(obs.state_at(s) - nominal.state_at(s)))
        ratios.append(gap / eps)
    # O(eps): a clamped rod answers a length change with a shape change of
    # about 35 eps on this trial (measured 34.5 at eps = 1e-4, 35.1 at 1e-5);
    # O(eps) means the ratio stays put over a decade of eps.
    assert 5 < ratios[0] < 100
    assert ratios[1] == pytest.approx(ratios[0], rel=0.25)


def test_figure_files_are_written_atomically(tmp_path, monkeypatch):
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from invoc.experiments._plotting import save_png
    path = tmp_path / "fig-x.png"
    path.write_bytes(b"the good figure")

    def broken(self, fh, **kwargs):
        fh.write(b"\x89PNG half")
        raise KeyboardInterrupt    # interrupted in the middle of the write

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(KeyboardInterrupt):
        save_png(Figure(), str(tmp_path), "fig-x", pd.DataFrame())
    assert path.read_bytes() == b"the good figure"
    assert sorted(os.listdir(tmp_path)) == ["fig-x.png"]       # no temporary left behind
    monkeypatch.undo()
    save_png(Figure(), str(tmp_path), "fig-x", pd.DataFrame())
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_a_stopped_run_is_drawn_from_its_store(fig29, tmp_path):
    from invoc.experiments.sweeps import render_stored
    out, df = fig29
    drawn = render_stored("fig-2.9", out, systems=["lqr"], methods=["residual"], quick=True)
    assert set(drawn["method"]) == {"residual"} and drawn["trial"].nunique() >= 3
    # the units read back are the fixture's own, not recomputed ones
    key = ["mode", "value", "trial"]
    both = drawn.merge(df[df["method"] == "residual"], on=key, suffixes=("", "_run"))
    assert len(both) == 12 and (both["parameter_error"] == both["parameter_error_run"]).all()
    summary = drawn.attrs["summary"]
    assert (summary["trials"] == drawn.groupby(["mode", "value"]).size().to_numpy()).all()
    assert os.path.getsize(os.path.join(out, "fig-2.9.md")) > 0
    with pytest.raises(ValueError, match="no finished unit"):
        render_stored("fig-2.9", out, systems=["elastica"], methods=["residual"], quick=True)
    with pytest.raises(ValueError, match="does not exist"):
        render_stored("fig-2.8", str(tmp_path), systems=["lqr"], methods=["residual"])
