"""``fit(..., method="residual", client=...)`` against the in-process fit.

Reference: the same observations fitted in this process (the per-observation
reductions are the same computation wherever they run, and the pooled form
is combined in the caller in observation order, so the weights must agree to
rounding, 1e-12).  The cluster is a loopback ``LocalCluster`` of two worker
threads (``processes=False``): what is tested here is the mapping of chunks,
their order and their failures, not process start-up (the experiment tests
use worker processes).
"""

from __future__ import annotations

import numpy as np
import pytest
from _residual_cases import lqr_case

pytest.importorskip("distributed")

from invoc import Trajectory, fit
from invoc._dask import local_client
from invoc.ioc import residual


@pytest.fixture(scope="module")
def client():
    with local_client(2, processes=False) as cl:
        yield cl


@pytest.fixture(scope="module")
def lqr7():
    trial, obs = lqr_case(seed=5, count=7)
    # Different lengths and grids, one observation cut short (no transversality).
    obs = [Trajectory(np.linspace(o.t0, o.tf, 60 + 13 * i), o.state_at(
        np.linspace(o.t0, o.tf, 60 + 13 * i)), o.input_at(np.linspace(o.t0, o.tf, 60 + 13 * i)))
        for i, o in enumerate(obs)]
    return trial, obs


def test_cluster_fit_matches_in_process(client, lqr7, monkeypatch):
    trial, obs = lqr7
    local = fit(trial.problem, obs, method="residual")
    # Chunks of two observations: four tasks, the last one short.
    monkeypatch.setattr(residual, "CLUSTER_CHUNK", 2)
    dist = fit(trial.problem, obs, method="residual", client=client)
    assert dist.extra["workers"] == 2 and dist.options["backend"] == "dask"
    np.testing.assert_allclose(dist.weights, local.weights, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dist.extra["H_per_observation"],
                               local.extra["H_per_observation"], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(dist.residual_per_observation, local.residual_per_observation,
                               rtol=1e-10, atol=1e-18)
    for a, b in zip(dist.costates, local.costates):
        np.testing.assert_allclose(a.costate, b.costate, rtol=1e-12, atol=1e-13)
    # Per-observation options travel with their chunk.
    tv = [True, False, True, True, False, True, False]
    a = fit(trial.problem, obs, method="residual", client=client, transversality=tv,
            costates=False)
    b = fit(trial.problem, obs, method="residual", transversality=tv, costates=False)
    np.testing.assert_allclose(a.weights, b.weights, rtol=0, atol=1e-12)
    assert a.costates is None


def test_cluster_errors_name_the_observation(client, lqr7, monkeypatch):
    trial, obs = lqr7
    monkeypatch.setattr(residual, "CLUSTER_CHUNK", 2)
    # Observation 5 (in the third chunk) crosses x1 = 0, where the basis
    # sqrt(x1) has no derivative: the worker's error comes back with the
    # observation's index in the whole list.
    import casadi as ca
    from invoc import OptimalControlProblem
    problem = OptimalControlProblem(
        dynamics=lambda t, x, u: [x[1], u[0]],
        basis=lambda t, x, u: [ca.sqrt(x[0]), u[0] ** 2],
        n_states=2, n_inputs=1, tf=1.0, terminal="free")
    t = np.linspace(0, 1, 30)
    good = Trajectory(t, np.column_stack([1 + t, np.ones_like(t)]), np.zeros((30, 1)))
    bad = Trajectory(t, np.column_stack([t - 0.5, np.ones_like(t)]), np.zeros((30, 1)))
    with pytest.raises(ValueError, match="observation 5: dphi/dx, dphi/du is not finite"):
        fit(problem, [good] * 5 + [bad, good], method="residual", client=client)


def test_cluster_arguments_are_checked(client, lqr7):
    trial, obs = lqr7
    with pytest.raises(ValueError, match="n_jobs .* or client"):
        fit(trial.problem, obs, method="residual", client=client, n_jobs=2)
    with pytest.raises(TypeError, match="dask.distributed.Client"):
        fit(trial.problem, obs, method="residual", client="tcp://127.0.0.1:8786")
