"""The residual method with a free final time and per-component transversality.

References: observations are extremals from the indirect solver (Pontryagin's
boundary value problem, tolerance 1e-8), so the true weights make the residual
vanish; the Riccati solver of the residual (the dissertation's route, appendix
B) is an independent twin of the direct solver.
"""

import numpy as np
import pytest

import invoc
from invoc import OptimalControlProblem, solve_forward
from invoc.systems.walking import MOMBAUR_WEIGHTS, walking


@pytest.fixture(scope="module")
def walks():
    problem = walking()
    starts = [[-3.0, -1.0, 0.3, 0, 0, 0], [-4.0, 1.5, -0.8, 0, 0, 0]]
    obs = [solve_forward(problem, MOMBAUR_WEIGHTS, x0, xf=np.zeros(6), method="indirect",
                         bvp_tol=1e-8) for x0 in starts]
    return problem, obs


def test_recovers_all_five_walking_weights(walks):
    problem, obs = walks
    for o in obs:        # each walk alone, and pooled
        res = invoc.fit(problem, o, method="residual")
        assert res.weights[0] == 1.0
        np.testing.assert_allclose(res.weights, MOMBAUR_WEIGHTS, rtol=0, atol=1e-8)
    res = invoc.fit(problem, obs, method="residual")
    np.testing.assert_allclose(res.weights, MOMBAUR_WEIGHTS, rtol=0, atol=1e-8)
    assert res.options["final_time"] == "free"
    np.testing.assert_array_equal(res.extra["transversality"][0],
                                  [False, False, False, True, True, True])
    # The recovered costate is the solver's: p(tf) = 0 on the free velocities.
    np.testing.assert_allclose(res.costates[0].costate, obs[0].costate, rtol=0,
                               atol=1e-6 * np.abs(obs[0].costate).max())


def test_time_weight_needs_the_hamiltonian_rows(walks):
    """Without H = 0 (final_time='fixed') the constant feature is not identified."""
    problem, obs = walks
    with pytest.warns(invoc.IdentifiabilityWarning):
        invoc.fit(problem, obs[0], method="residual", final_time="fixed",
                  normalization_index=1, normalization_value=MOMBAUR_WEIGHTS[1])


def test_riccati_twin_with_partial_transversality():
    problem = OptimalControlProblem(lambda t, x, u: [x[1], u[0]],
                                    lambda t, x, u: [1, u[0] ** 2, x[1] ** 2], 2, 1,
                                    tf="free", tf_bounds=(0.2, 20.0),
                                    terminal=["fixed", "free"])
    truth = np.array([1.0, 0.5, 0.3])
    obs = [solve_forward(problem, truth, [0.0, 0.0], [D, np.nan], method="indirect")
           for D in (2.0, 3.0)]
    direct = invoc.fit(problem, obs, method="residual")
    riccati = invoc.fit(problem, obs, method="residual", solver="riccati")
    np.testing.assert_allclose(direct.weights, truth, atol=1e-8)
    np.testing.assert_allclose(riccati.weights, truth, atol=1e-7)
    np.testing.assert_allclose(riccati.costates[0].costate, direct.costates[0].costate,
                               atol=1e-6)
