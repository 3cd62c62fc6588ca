"""Quick mode of the chapter-3 experiments (issue 12).

References: the true stiffnesses that generated the synthetic data: with
gravity off and no noise the errors-in-variables fit of the cable's raw
markers must return the ideal model ``(1 / 1.3, 1, 1)`` (eq. 3.11) to 1e-6;
on perfect frames the residual method recovers random stiffnesses far
better than any bi-level method (Table 3.1's pattern).
"""

import os

import numpy as np
import pytest

from invoc.experiments import run_experiment

# Deselected from the default run (pyproject.toml: -m 'not slow'): on 2 cores the
# quick table-3.1 run alone took over 7 minutes (the bi-level methods' shooting
# solves). Run them with `python3 -m pytest -m slow`.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cable(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("table32"))
    return out, run_experiment("table-3.2", out=out, quick=True, progress=False)


def test_table_3_2_quick_ideal_cable_recovers_the_ideal_model(cable):
    out, df = cable
    for name in ("table-3.2.md", "table-3.2.csv", "results.sqlite"):
        assert os.path.exists(os.path.join(out, name))
    assert (df["status"] == "ok").all(), df.loc[df["status"] != "ok", "reason"].tolist()
    ideal = df[(df["config"] == "ideal") & (df["method"] == "eiv")].iloc[0]
    np.testing.assert_allclose([ideal["c1"], ideal["c2"], ideal["c3"]], [1 / 1.3, 1.0, 1.0],
                               atol=1e-6)
    lab = df[(df["config"] == "lab") & (df["method"] == "eiv")].iloc[0]
    # Lab data: the standard errors are reported and honest about torsion.
    assert np.isfinite(lab["se1"]) and np.isfinite(lab["se3"]) and lab["se1"] > lab["se3"]
    md = open(os.path.join(out, "table-3.2.md")).read()
    assert "| published, hardware | 0.77 | 0.4 | 0.3 |" in md and "(0.532)" in md


def test_fig_3_4_quick(tmp_path):
    df = run_experiment("fig-3.4", out=str(tmp_path), quick=True, progress=False)
    assert os.path.exists(tmp_path / "fig-3.4.png")
    assert set(df["method"]) == {"residual", "eiv"}


def test_table_3_1_quick(tmp_path):
    df = run_experiment("table-3.1", out=str(tmp_path), quick=True, progress=False)
    assert (df["status"] == "ok").all(), df.loc[df["status"] != "ok", "reason"].tolist()
    md = open(tmp_path / "table-3.1.md").read()
    assert "(3.96e-05)" in md
    res = df[df["method"] == "residual"]
    assert (res["forward_problems"] == 0).all() and res["parameter_error"].max() < 1e-12
    bilevel = df[df["method"] != "residual"]
    assert (bilevel["forward_problems"] > 0).all()
    assert res["parameter_error"].max() < 1e-3 * bilevel["parameter_error"].min()
