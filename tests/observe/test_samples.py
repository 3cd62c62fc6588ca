"""Partial raw samples (invoc.observe.samples)."""

import numpy as np
import pytest

from invoc import Samples, solve_forward
from invoc.observe import sample_trajectory
from invoc.systems import unicycle


def test_accessors_and_columns():
    t = np.linspace(0, 1, 6)
    vals = np.arange(18.0).reshape(6, 3)
    s = Samples(t, vals, ["x3", "u1", "x1"])
    np.testing.assert_array_equal(s.channel("u1"), vals[:, 1])
    cols = s.columns("x", 3)
    np.testing.assert_array_equal(cols[:, 0], vals[:, 2])
    assert np.all(np.isnan(cols[:, 1]))
    np.testing.assert_array_equal(cols[:, 2], vals[:, 0])
    assert s.missing_channels(unicycle()) == ["x2"]
    assert s.has("x3") and not s.has("x2")
    with pytest.raises(ValueError, match="no channel 'x2'"):
        s.channel("x2")
    with pytest.raises(ValueError):
        s.values[0, 0] = 1.0  # read-only


@pytest.mark.parametrize("t, values, channels, match", [
    ([0, 1, 1], np.zeros((3, 1)), ["x1"], "duplicate time stamp"),
    ([0, 2, 1], np.zeros((3, 1)), ["x1"], "not increasing"),
    ([0, 1, 2], np.zeros((2, 1)), ["x1"], "N=3 rows"),
    ([0, 1, 2], np.zeros((3, 2)), ["x1"], "1 names but values has 2 columns"),
    ([0, 1, 2], np.zeros((3, 2)), ["x1", "x1"], "'x1' appears twice"),
    ([0, 1, 2], np.zeros((3, 1)), ["y1"], "not of the form"),
    ([0, 1, 2], np.zeros((3, 1)), ["x0"], "not of the form"),
    ([0, 1, 2], [[0.0], [np.inf], [1.0]], ["u1"], "non-finite value at sample 1, channel 'u1'"),
    ([0, np.nan, 2], np.zeros((3, 1)), ["x1"], "non-finite value at sample 1"),
])
def test_validation(t, values, channels, match):
    with pytest.raises(ValueError, match=match):
        Samples(t, values, channels)


def test_check_problem_and_to_trajectory():
    problem = unicycle()
    with pytest.raises(ValueError, match="only 1 inputs"):
        Samples([0, 1], [[0.0], [1.0]], ["u2"]).check_problem(problem)
    truth = solve_forward(problem, [0.5, 0.8, 0.3, 0.6], [1.0, -1.5, 0.7])
    full = sample_trajectory(truth, 0.05)
    grid = np.linspace(0, 10, 777)
    a = full.to_trajectory(problem, smoothing=0)
    assert np.max(np.abs(a.state_at(grid) - truth.state_at(grid))) < 1e-5
    assert "input_recovery" not in a.stats.extra
    # inputs not measured: recovered from x3dot
    states = sample_trajectory(truth, 0.05, channels=["x2", "x1", "x3"])
    b = states.to_trajectory(problem, smoothing=0)
    assert "input_recovery" in b.stats.extra
    assert np.max(np.abs(b.input_at(grid) - truth.input_at(grid))) < 1e-4
    np.testing.assert_allclose(b.state_at(grid), a.state_at(grid), atol=1e-14)
    with pytest.raises(ValueError, match=r"lack state channel\(s\) \['x3'\]"):
        sample_trajectory(truth, 0.05, channels=["x1", "x2"]).to_trajectory(problem)
