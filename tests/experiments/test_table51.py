"""Quick mode of table-5.1 (chapter 5): the whole chain runs and its numbers are sane."""

import json
import os

import numpy as np

from invoc.experiments import run_experiment


def test_table_5_1_quick_from_cli(tmp_path):
    from invoc.cli import main
    out = str(tmp_path / "t51")
    assert main(["experiment", "table-5.1", "--quick", "--no-progress", "--out", out]) == 0
    for name in ("table-5.1.md", "table-5.1.csv", "table-5.1.json", "fig-5.2.png",
                 "fig-5.3.png", "fig-5.4.png", "fig-5.5.png", "fig-5.6.png"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    summary = json.load(open(os.path.join(out, "table-5.1.json")))
    # The refined time-optimal schedule is faster than switching-time optimization's and the
    # costate fit certifies it; ILC reduces the terminal error.
    assert summary["T_refined"] < summary["T_sto"]
    assert "certified: True" in " ".join(summary["log"])
    e = np.asarray(summary["ilc_error_norms"])
    assert e[-1] < e[0]
    md = open(os.path.join(out, "table-5.1.md")).read()
    assert "(0.49)" in md and "(0.21)" in md and "| x_f error (m) |" in md
    assert "Weakly or not determined by one maneuver:" in md and "`(y-yg)^2`" in md


def test_table_5_1_rejects_chapter_2_systems(tmp_path):
    import pytest
    with pytest.raises(ValueError, match="quadrotor"):
        run_experiment("table-5.1", out=str(tmp_path), systems=["lqr"], quick=True)
