"""``fit(..., method="eiv", client=...)`` against the in-process fit.

Reference: the same samples fitted in this process.  On the cluster the
initialization fits run as tasks on an unpickled copy of the problem (the
same NLPs from the same starts), the full problem in the client, so the
weights must agree to 1e-12.  The cluster is a loopback LocalCluster of two
worker threads; the problem still travels pickled (each task carries it as
bytes, unpickled once per worker thread).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("distributed")

from invoc import Trajectory, fit, solve_forward
from invoc._dask import local_client
from invoc.observe import sample_trajectory
from invoc.systems import unicycle

TRUTH = np.array([1.0, 0.6, 0.3, 0.8])


@pytest.fixture(scope="module")
def client():
    with local_client(2, processes=False) as cl:
        yield cl


def test_cluster_fit_matches_in_process(client):
    problem = unicycle()
    obs = [solve_forward(problem, TRUTH, x0) for x0 in ([1.5, -2.0, 0.7], [-1.0, 1.0, -0.4])]
    ranges = np.ptp(np.hstack([obs[0].x, obs[0].u]), axis=0)
    samples = [sample_trajectory(o, 0.25, noise_std=1e-2 * ranges, seed=i)
               for i, o in enumerate(obs)]
    samples[1] = sample_trajectory(obs[1], 0.25, channels=["x1", "x2", "u1"],
                                   noise_std=1e-2 * ranges[[0, 1, 3]], seed=7)
    local = fit(problem, samples, method="eiv")
    remote = unicycle()              # a fresh problem: nothing cached in this process
    dist = fit(remote, samples, method="eiv", client=client)
    np.testing.assert_allclose(dist.weights, local.weights, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dist.standard_errors, local.standard_errors, rtol=1e-10,
                               atol=1e-14)
    assert dist.goodness_of_fit == pytest.approx(local.goodness_of_fit, rel=1e-12)
    assert dist.extra["start"] == local.extra["start"]
    for a, b in zip(dist.trajectories, local.trajectories):
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-10)
    # The initialization NLPs (one per observation) were built on the workers;
    # the client built the full problem only.
    assert problem.cache_count("eiv") == 3 and remote.cache_count("eiv") == 1
    assert np.abs(dist.weights - TRUTH).max() < 0.2


def test_client_must_be_a_dask_client():
    problem = unicycle()
    t = np.linspace(0.0, 10.0, 21)
    samples = Trajectory(t, np.column_stack([t, np.sin(t), np.cos(t)]), np.sin(t)[:, None])
    with pytest.raises(TypeError, match="client must be a dask.distributed.Client"):
        fit(problem, samples, method="eiv", client="tcp://127.0.0.1:8786")
