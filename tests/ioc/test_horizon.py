"""Every IOC method checks every observation's horizon (issue 17, defect 4).

A trajectory on [1000, 1010] for a problem on [0, 10] was fitted by the
residual method as if it lay on [0, 10]: wrong weights for a time-varying
problem, reported with ``success=True``.
"""

import casadi as ca
import numpy as np
import pytest

from invoc import OptimalControlProblem, Trajectory, fit, solve_forward
from invoc.observe import Samples


@pytest.fixture(scope="module")
def shifted():
    # Time-varying basis: the weights depend on where the observation lies in time.
    problem = OptimalControlProblem(lambda t, x, u: [u[0]],
                                    lambda t, x, u: [x[0] ** 2, (1 + t) * u[0] ** 2],
                                    1, 1, 10.0)
    traj = solve_forward(problem, [1.0, 0.5], [1.0], method="indirect")
    t = np.linspace(0.0, 10.0, 201)
    moved = Trajectory(t + 1000.0, traj.state_at(t), traj.input_at(t))
    return problem, moved


@pytest.mark.parametrize("method", ["residual", "mombaur", "abbeel", "ratliff", "eiv"])
def test_observation_outside_the_horizon_is_refused(shifted, method):
    problem, moved = shifted
    with pytest.raises(ValueError, match=r"observation 0 .*horizon"):
        fit(problem, moved, method=method)


def test_samples_outside_the_horizon_are_refused_by_eiv(shifted):
    problem, moved = shifted
    samples = Samples(moved.t, moved.x, ("x1",))
    with pytest.raises(ValueError, match="horizon"):
        fit(problem, samples, method="eiv")


def test_part_of_the_horizon_is_still_accepted_where_the_method_supports_it(shifted):
    problem, moved = shifted
    t = np.linspace(0.0, 6.0, 121)
    part = Trajectory(t, moved.state_at(t + 1000.0), moved.input_at(t + 1000.0))
    res = fit(problem, part, method="residual")
    assert res.success and res.extra["transversality"] == [False]
