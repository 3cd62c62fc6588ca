"""Trajectory: validation, interpolation, quadrature, files.

References: closed-form signals (polynomials, sines) whose values,
derivatives and integrals are known exactly.
"""

import numpy as np
import pytest

from invoc import Trajectory, solve_forward
from invoc.systems import unicycle


def _sine_traj(N=201, nonuniform=False):
    t = np.linspace(0, 2, N)
    if nonuniform:
        t = 2 * (t / 2) ** 1.5
    x = np.column_stack([np.sin(t), np.cos(t), t ** 2])
    u = np.exp(-t)[:, None]
    return Trajectory(t, x, u)


def test_interpolation_accuracy_and_derivatives():
    tr = _sine_traj(nonuniform=True)
    tq = np.linspace(0, 2, 777)
    np.testing.assert_allclose(tr.state_at(tq)[:, 0], np.sin(tq), atol=1e-7)
    np.testing.assert_allclose(tr.state_at(tq, nu=1)[:, 0], np.cos(tq), atol=1e-5)
    np.testing.assert_allclose(tr.state_at(tq)[:, 2], tq ** 2, atol=1e-12)  # cubic is exact
    assert tr.input_at(0.5).shape == (1,)


def test_feature_vector_matches_closed_form():
    # phi = [x1^2, x2^2, x3^2, u^2] along the sine trajectory: integrals on [0, 2].
    problem = unicycle(tf=2.0)
    tr = _sine_traj(N=401)
    mu = tr.feature_vector(problem)
    exact = np.array([1 - np.sin(4) / 4, 1 + np.sin(4) / 4, 32 / 5, (1 - np.exp(-4)) / 2])
    np.testing.assert_allclose(mu, exact, rtol=1e-9)
    assert tr.cost(problem, [1, 2, 3, 4]) == pytest.approx(exact @ [1, 2, 3, 4], rel=1e-9)


@pytest.mark.parametrize("ext", [".npz", ".csv"])
def test_round_trip(tmp_path, ext):
    problem = unicycle()
    traj = solve_forward(problem, [0.5, 0.8, 0.3, 0.6], [1.5, -2.0, 0.7])
    path = tmp_path / f"obs{ext}"
    traj.save(path)
    back = Trajectory.load(path)
    np.testing.assert_array_equal(back.t, traj.t)
    np.testing.assert_array_equal(back.x, traj.x)
    np.testing.assert_array_equal(back.u, traj.u)
    np.testing.assert_array_equal(back.costate, traj.costate)
    assert not (tmp_path / f"obs{ext}.tmp").exists()


def test_bad_input():
    t = np.linspace(0, 1, 5)
    x = np.zeros((5, 2))
    u = np.zeros((5, 1))
    with pytest.raises(ValueError, match="strictly increasing"):
        Trajectory(t[::-1], x, u)
    with pytest.raises(ValueError, match="at least 2"):
        Trajectory([0.0], [[0.0]], [[0.0]])
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="x has a non-finite value at sample 3, channel 1"):
        Trajectory(t, bad, u)
    with pytest.raises(ValueError, match="u must have shape"):
        Trajectory(t, x, np.zeros((4, 1)))
    tr = Trajectory(t, x, u)
    with pytest.raises(ValueError, match="must lie in"):
        tr.state_at(1.5)
    with pytest.raises(ValueError, match="no costate"):
        tr.costate_at(0.5)
    with pytest.raises(ValueError, match=".npz or .csv"):
        tr.save("obs.txt")


def test_csv_errors_name_line_and_column(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("t,x1,u1\n0,1,2\n1,abc,3\n")
    with pytest.raises(ValueError, match=r"line 3, column 'x1': not a number"):
        Trajectory.load(path)
