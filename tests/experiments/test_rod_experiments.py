"""Quick mode of the chapter-3 experiments (issue 12), run by the default suite.

References, independent of the experiments' code: the true stiffnesses that
generated the synthetic data (random ones for Table 3.1, the ideal model
``(1 / 1.3, 1, 1)`` of eq. 3.11 for the cable) and the generating shapes
themselves (Table 3.1's observation is the exact equilibrium, so a correct
stiffness predicts it to integration accuracy).
"""

import os

import numpy as np
import pytest

from invoc.experiments import run_experiment
from invoc.experiments.rod import PUBLISHED_3_1, ROD_METHODS


def _written(out, *names):
    for name in names:
        path = os.path.join(out, name)
        assert os.path.getsize(path) > 0, path


def _all_ok(df):
    assert (df["status"] == "ok").all(), df.loc[df["status"] != "ok", ["key", "reason"]]


def test_table_3_1_quick(tmp_path):
    df = run_experiment("table-3.1", out=str(tmp_path), quick=True, progress=False)
    _written(tmp_path, "table-3.1.md", "table-3.1.csv", "results.sqlite")
    _all_ok(df)
    assert sorted(df["method"]) == sorted(ROD_METHODS)          # one trial, every method
    res = df[df["method"] == "residual"].iloc[0]
    # The residual method on perfect frames: the generating stiffnesses to 1e-12 with no
    # forward problem, and their prediction (shooting) reproduces the observation.
    assert res["forward_problems"] == 0 and res["parameter_error"] < 1e-12
    assert res["trajectory_error"] < 1e-12
    np.testing.assert_allclose(np.array(res["weights"]) * res["true_weights"][1],
                               res["true_weights"], atol=1e-10)
    bilevel = df[df["method"] != "residual"]
    assert (bilevel["forward_problems"] > 0).all()
    # One forward problem per candidate (one observation): Mombaur's count is bounded
    # by its evaluation cap itself; the shooting runs add the retries.
    mombaur = df[df["method"] == "mombaur"].iloc[0]
    assert 0 < mombaur["forward_problems"] <= 20
    assert (bilevel["shooting_runs"] >= bilevel["forward_problems"]).all()
    assert (bilevel["shooting_runs"] <= 2 * bilevel["forward_problems"]).all()
    assert res["parameter_error"] < 1e-3 * bilevel["parameter_error"].min()
    md = (tmp_path / "table-3.1.md").read_text()
    for metric in ("parameter_error", "feature_error"):
        assert f"({PUBLISHED_3_1[metric][3]:.2e})" in md          # published beside ours
    assert "Caps: Mombaur 20 evaluations" in md
    for label in ("Mombaur", "Abbeel", "Ratliff", "Residual (new)"):
        assert f" {label} |" in md.splitlines()[2]


@pytest.fixture(scope="module")
def cable(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("table32"))
    return out, run_experiment("table-3.2", out=out, quick=True, progress=False)


def test_table_3_2_quick_ideal_cable_recovers_the_ideal_model(cable):
    out, df = cable
    _written(out, "table-3.2.md", "table-3.2.csv", "results.sqlite")
    _all_ok(df)
    # Quick mode as documented: residual and EIV on the lab and ideal data, one precision unit.
    assert set(df["key"]) == {"lab:residual", "lab:eiv", "ideal:residual", "ideal:eiv",
                              "precision2:eiv", "design:6:2:1"}
    ideal = df[df["key"] == "ideal:eiv"].iloc[0]
    np.testing.assert_allclose([ideal["c1"], ideal["c2"], ideal["c3"]], [1 / 1.3, 1.0, 1.0],
                               atol=1e-6)
    # Dense exact frames through the interpolating splines: close, not exact.
    ideal_res = df[df["key"] == "ideal:residual"].iloc[0]
    np.testing.assert_allclose([ideal_res["c1"], ideal_res["c3"]], [1 / 1.3, 1.0], atol=2e-2)
    for key in ("lab:eiv", "precision2:eiv"):
        r = df[df["key"] == key].iloc[0]
        assert np.isfinite(r["se1"]) and np.isfinite(r["se3"]) and r["se3"] > 0
    # The precision unit's profile: quick mode profiles the bending stiffness
    # only, locally (scan=0).
    prof = df[df["key"] == "precision2:eiv"].iloc[0]
    assert prof["status1"] == "not profiled"
    assert prof["lower3"] < prof["c3"] < prof["upper3"] and prof["bounded3"] == "11"
    assert prof["status3"] in ("determined", "poorly determined")
    md = open(os.path.join(out, "table-3.2.md")).read()
    assert "Profile-likelihood intervals (95%)" in md and f"| {prof['c3']:.3f} | [" in md
    assert "| published, hardware | 0.77 | 0.4 | 0.3 |" in md and "(5.32e-01)" in md
    assert "| 12 | 0, 0.33, 0.67, 1 |" in md                     # the precision table's row
    # The design table: one placement, end frames, 6 markers; at the truth the standard
    # errors are positive and torsion (seen only through the two frames) the worse one.
    design = df[df["key"] == "design:6:2:1"].iloc[0]
    assert 0 < design["se3"] < design["se1"]
    assert f"| 1 | 0, 1 | 6 | {design['se1']:.3f} | {design['se3']:.3f} |" in md


def test_fig_3_4_quick(tmp_path):
    df = run_experiment("fig-3.4", out=str(tmp_path), quick=True, progress=False)
    _written(tmp_path, "fig-3.4.png", "fig-3.4.csv")
    assert set(df["method"]) == {"residual", "eiv"}
    eiv = df[df["method"] == "eiv"].iloc[0]
    assert eiv["status"] == "ok" and eiv["c1"] > 0 and abs(eiv["c3"] - 1.0) < 0.2
