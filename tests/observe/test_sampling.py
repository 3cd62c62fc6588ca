"""Sampling and noise utilities (invoc.observe.sampling)."""

import numpy as np
import pytest

from invoc import Samples, Trajectory
from invoc.observe import add_noise, sample_times, sample_trajectory


def _poly_traj():
    # cubic polynomials are reproduced exactly by the trajectory's cubic splines
    t = np.linspace(0.0, 2.0, 9)
    return Trajectory(t, np.column_stack([t ** 3, 1 - t]), (t ** 2)[:, None])


def test_sampled_values_are_the_trajectory_at_the_period():
    traj = _poly_traj()
    s = sample_trajectory(traj, 0.1)
    np.testing.assert_allclose(s.t, np.arange(21) * 0.1, atol=1e-15)
    np.testing.assert_allclose(s.values, np.column_stack([s.t ** 3, 1 - s.t, s.t ** 2]),
                               atol=1e-12)
    assert s.channels == ("x1", "x2", "u1")
    s2 = sample_trajectory(traj, times=[0.0, 0.3, 1.7], channels=["u1"])
    np.testing.assert_allclose(s2.values[:, 0], [0.0, 0.09, 2.89], atol=1e-12)


def test_noise_is_seeded_with_per_channel_std():
    traj = _poly_traj()
    exact = sample_trajectory(traj, 2.0 / 20000)
    a = sample_trajectory(traj, 2.0 / 20000, noise_std=[1e-3, 0.0, 2e-2], seed=7)
    b = sample_trajectory(traj, 2.0 / 20000, noise_std=[1e-3, 0.0, 2e-2], seed=7)
    c = sample_trajectory(traj, 2.0 / 20000, noise_std=[1e-3, 0.0, 2e-2], seed=8)
    np.testing.assert_array_equal(a.values, b.values)
    assert not np.array_equal(a.values, c.values)
    noise = a.values - exact.values
    # 20001 draws: the sample std is within 3% of the true one (5 sigma ~ 2.5%)
    np.testing.assert_allclose(noise.std(axis=0)[[0, 2]], [1e-3, 2e-2], rtol=0.03)
    assert np.all(noise[:, 1] == 0)
    assert abs(noise[:, 0].mean()) < 5 * 1e-3 / np.sqrt(20001)
    d = add_noise(exact, {"x2": 0.5}, seed=1)
    assert np.all(d.values[:, [0, 2]] == exact.values[:, [0, 2]])
    assert 0.45 < (d.values[:, 1] - exact.values[:, 1]).std() < 0.55


@pytest.mark.parametrize("call, match", [
    (lambda tr: sample_trajectory(tr, 0.3), "does not divide"),
    (lambda tr: sample_trajectory(tr, -1.0), "positive"),
    (lambda tr: sample_trajectory(tr), "exactly one of"),
    (lambda tr: sample_trajectory(tr, 0.5, channels=["x3"]), "does not exist"),
    (lambda tr: sample_trajectory(tr, 0.5, noise_std=[1, 2]), "one entry per channel"),
    (lambda tr: sample_trajectory(tr, 0.5, noise_std=-1.0), ">= 0"),
    (lambda tr: add_noise(sample_trajectory(tr, 0.5), {"u7": 1.0}), "not sampled"),
    (lambda tr: add_noise(tr, 1.0), "must be a Samples"),
])
def test_bad_arguments(call, match):
    with pytest.raises(ValueError, match=match):
        call(_poly_traj())


def test_sample_times():
    np.testing.assert_allclose(sample_times(0.0, 10.0, 0.1), np.linspace(0, 10, 101))
    assert isinstance(add_noise(Samples([0.0, 1.0], [[1.0], [2.0]], ["x1"]), 0.0), Samples)
