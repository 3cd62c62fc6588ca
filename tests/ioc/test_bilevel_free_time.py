"""The three bi-level methods with a free final time and a partly free terminal state.

Reference: observations are collocation solutions of the double integrator
``x'' = u`` from rest to x = D with free final velocity and free final time
(closed form in tests/forward/test_free_time.py); each method's forward
solves choose their own final time, and a prediction is compared with the
observation in normalized time (``invoc.metrics.on_observed_time``).
"""

import numpy as np
import pytest

import invoc
from invoc import OptimalControlProblem, solve_forward
from invoc.metrics import evaluate, on_observed_time

TRUTH = np.array([1.0, 0.5])


@pytest.fixture(scope="module")
def setting():
    problem = OptimalControlProblem(lambda t, x, u: [x[1], u[0]],
                                    lambda t, x, u: [1, u[0] ** 2], 2, 1, tf="free",
                                    tf_bounds=(0.2, 20.0), terminal=["fixed", "free"])
    obs = [solve_forward(problem, TRUTH, [0.0, 0.0], [3.0, np.nan])]
    return problem, obs


def test_mombaur_recovers_the_time_weight(setting):
    problem, obs = setting
    res = invoc.fit(problem, obs, method="mombaur", initial_weights=[1.0, 1.0],
                    max_evaluations=40, xatol=1e-6, fatol=1e-14)
    np.testing.assert_allclose(res.weights, TRUTH, atol=2e-3)
    # Its forward solves ended at their own optimal final times.
    assert res.n_forward_solves >= 10


@pytest.mark.parametrize("method, options", [
    ("abbeel", {}),
    ("ratliff", {"max_iterations": 8}),
])
def test_max_margin_methods_improve_on_their_start(setting, method, options):
    problem, obs = setting
    start = np.array([1.0, 2.0])
    res = invoc.fit(problem, obs, method=method, initial_weights=start, **options)
    before = evaluate(problem, start, obs, TRUTH)
    after = evaluate(problem, res.weights, obs, TRUTH)
    assert after["n_failed_predictions"] == 0
    assert after["feature_error"] < 0.5 * before["feature_error"]


def test_normalized_time_comparison():
    problem = OptimalControlProblem(lambda t, x, u: [x[1], u[0]],
                                    lambda t, x, u: [1, u[0] ** 2], 2, 1, tf="free",
                                    tf_bounds=(0.2, 20.0), terminal="fixed")
    a = solve_forward(problem, [1.0, 1.0], [0, 0], [3.0, 0.0])
    b = solve_forward(problem, [4.0, 1.0], [0, 0], [3.0, 0.0])     # faster: T is sqrt(2) less
    on = on_observed_time(b, a)
    assert on.tf == a.tf and on.t0 == a.t0
    s = np.linspace(0, 1, 7)
    # Positions at equal fractions of the horizon agree (the same rest-to-rest
    # cubic, scaled in time), velocities scale with the durations' ratio.
    np.testing.assert_allclose(on.state_at(s * a.tf)[:, 0], b.state_at(s * b.tf)[:, 0],
                               atol=1e-12)
    np.testing.assert_allclose(on.state_at(s * a.tf)[:, 0], a.state_at(s * a.tf)[:, 0],
                               atol=1e-8)
