"""Quick mode of the appendix-C experiments: artifacts exist, numbers are right.

References: the discrete Riccati recursion (C.39) inside table-C.1, and the
switching constant 0.4446 of the continuous problem (Fuller's problem) that
figure C.4's DDP solutions approach as R decreases.
"""

import os

import numpy as np

from invoc.experiments import run_experiment
from invoc.experiments.discrete import FULLER_CONSTANT


def test_table_c1(tmp_path):
    out = str(tmp_path)
    df = run_experiment("table-C.1", out=out, quick=True, progress=False)
    assert (df["status"] == "ok").all()
    costs = df.set_index("solver")["cost"]
    assert abs(costs["ddp"] - costs["lqr"]) <= 1e-12 * costs["lqr"]
    assert int(df.set_index("solver").loc["ddp", "iterations"]) == 1
    assert abs(2 * costs["lqr"] - 156.367) < 1e-3
    assert "156.367" in open(os.path.join(out, "table-C.1.md")).read()


def test_fig_c4_quick_approaches_the_switching_curve(tmp_path):
    out = str(tmp_path)
    df = run_experiment("fig-C.4", out=out, quick=True, progress=False)
    assert os.path.exists(os.path.join(out, "fig-C.4.png"))
    assert df["success"].all()
    const = df.sort_values("R", ascending=False)["switch_constant"].to_numpy()
    assert np.all(np.diff(const) < 0) and np.all(const > FULLER_CONSTANT)
    # Resumable: a second run reads the stored unit back.
    again = run_experiment("fig-C.4", out=out, quick=True, progress=False)
    np.testing.assert_allclose(again["switch_constant"], df["switch_constant"], rtol=0)


def test_quadrotor_discrete_quick(tmp_path):
    # Two demonstrations: the residual method exact on exact data; the
    # errors-in-variables estimate on noisy copies within four of its own
    # standard errors and much closer than the residual method on them.
    out = str(tmp_path)
    df = run_experiment("quadrotor-discrete", out=out, quick=True, progress=False)
    assert os.path.exists(os.path.join(out, "quadrotor-discrete.md"))
    row = df.iloc[0]
    assert row["status"] == "ok", row.get("reason")
    assert row["residual_error"] < 1e-8
    assert row["eiv_error"] < 4 * row["eiv_max_se_rel"]
    assert 0.5 < row["eiv_goodness_of_fit"] < 1.5
    assert row["eiv_error"] < 0.5 * row["residual_on_noisy_error"]
