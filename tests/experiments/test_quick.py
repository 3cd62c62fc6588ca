"""Quick mode of the chapter-2 experiments: artifacts exist, numbers are sane.

Sane, on perfect observations with the known basis: the residual method
learns the weights to near machine precision with no forward solve, far
better than any bi-level method (Table 2.1's pattern); on sampled data its
error grows with the sample period and with the noise (fig. 2.9's pattern).
"""

import os

import numpy as np
import pytest

from invoc.experiments import run_experiment


@pytest.fixture(scope="module", params=["dissertation", "improved"])
def table(request, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("table"))
    # One trial of each system under the dissertation's protocol (its cold
    # starts make the quick run about twice as long as the improved one's).
    trials = 1 if request.param == "dissertation" else None
    return out, run_experiment("table-2.1", out=out, quick=True, progress=False,
                               protocol=request.param, trials=trials)


def test_table_2_1_quick(table):
    out, df = table
    protocol = df["protocol"].iloc[0]
    for name in ("table-2.1.md", "table-2.1.csv", f"table-2.1-{protocol}.md",
                 f"table-2.1-{protocol}.csv", "results.sqlite"):
        assert os.path.exists(os.path.join(out, name))
    assert (df["protocol"] == protocol).all()
    assert (df["status"] == "ok").all(), df.loc[df["status"] != "ok", "reason"].tolist()
    md = open(os.path.join(out, f"table-2.1-{protocol}.md")).read()
    assert "(6.35e-08)" in md and "| Elastica | trajectory error |" in md
    both = open(os.path.join(out, "table-2.1.md")).read()
    assert f"Mombaur, {protocol}" in both and "Mombaur, published" in both
    assert "| 6.35e-08 |" in both       # the residual method's published LQR parameter error
    assert f"{protocol}: {df['trial'].nunique()} trials per system" in both
    assert (df["cpu_time"] > 0).all()
    res = df[df["method"] == "residual"]
    assert (res["forward_problems"] == 0).all()
    assert res["parameter_error"].max() < 1e-12
    for system in ("lqr", "unicycle", "elastica"):
        sub = df[df["system"] == system]
        bilevel = sub[sub["method"] != "residual"]
        assert (bilevel["forward_problems"] > 0).all()
        assert res[res["system"] == system]["parameter_error"].max() < \
            1e-3 * bilevel["parameter_error"].min()


def test_fig_2_9_quick(tmp_path):
    out = str(tmp_path)
    df = run_experiment("fig-2.9", out=out, quick=True, methods=["residual"],
                        systems=["lqr", "unicycle"], progress=False)
    assert os.path.exists(os.path.join(out, "fig-2.9.png"))
    assert (df["status"] == "ok").all()
    means = df.groupby(["system", "mode", "value"])["parameter_error"].mean()
    for system in ("lqr", "unicycle"):
        for mode in ("period", "noise"):
            err = means[(system, mode)].sort_index().to_numpy()
            assert np.all(np.isfinite(err)) and err[0] < err[-1]
    # At noise 1e-4 of the range every trial is learned closely; at 1e-2 some
    # trials are not (LQR trial 1: 0.16), which is why the figure averages.
    low = df[(df["mode"] == "noise") & (df["value"] == 1e-4)]
    assert low["parameter_error"].max() < 1e-6


def test_unknown_names_rejected(tmp_path):
    with pytest.raises(ValueError, match="unknown experiment"):
        run_experiment("table-9", out=str(tmp_path))
    with pytest.raises(ValueError, match="unknown method"):
        run_experiment("table-2.1", out=str(tmp_path), methods=["eiv"])
