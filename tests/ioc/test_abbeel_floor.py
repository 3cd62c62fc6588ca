"""Abbeel-Ng's weight floor (``fit_abbeel(weight_floor=)``).

The cone program with the floor is checked against its closed form on a
two-weight problem; the fit on a Table 2.1 LQR trial whose first max-margin
weights zero an input (so that their forward problem has no minimizer) is
checked against the true weights, and its first candidate's feature vector
against an independent Riccati/DOP853 solution (``_bilevel_helpers``).
"""

from __future__ import annotations

import numpy as np
import pytest
from _bilevel_helpers import lqr_observation, random_lqr

from invoc import fit
from invoc.experiments.common import draw_trial
from invoc.experiments.protocols import DISSERTATION, IMPROVED, INNER_LOOP_FORWARD
from invoc.ioc.abbeel import WEIGHT_FLOOR, max_margin
from invoc.systems import linear_quadratic


def _parameter_error(c, c_true) -> float:
    return float(np.sum((c / np.linalg.norm(c) - c_true / np.linalg.norm(c_true)) ** 2))


@pytest.mark.parametrize("floor", [0.0, 0.05, 0.3])
def test_cone_program_floor_closed_form(floor):
    # max c1 - c2 over ||c|| <= 1, c >= 0, c2 >= floor * c1: the floor is
    # active, c = (1, floor) / sqrt(1 + floor^2), margin (1 - floor) / sqrt(1 + floor^2).
    c, m, status = max_margin(np.zeros(2), np.array([[1.0, -1.0]]), True, {}, floor)
    assert status == "optimal"
    root = np.sqrt(1 + floor ** 2)
    np.testing.assert_allclose(c, [1 / root, floor / root], atol=1e-6)
    assert m == pytest.approx((1 - floor) / root, abs=1e-6)


@pytest.fixture(scope="module")
def stopped_trial():
    """Table 2.1's LQR trial 1 (improved protocol) fitted without and with the floor.

    Without a floor its first max-margin weights put zero weight on the
    third input; that forward solve fails the dynamics check on the
    10-interval collocation mesh and the method stops after 3 forward solves
    (the committed 50-trial run of e5f4904 did so on 33 of 50 trials).  The
    inner solves are pinned to that mesh: the protocols now solve the LQR's
    exactly (``EXACT_LQ_FORWARD``), but the floor is for every forward
    solver that discretizes.
    """
    trial, obs = draw_trial("lqr", 0, 1)
    opts = {"seed": 1, **IMPROVED.options("abbeel", trial.problem),
            "forward_options": dict(INNER_LOOP_FORWARD)}
    old = fit(trial.problem, obs, method="abbeel", weight_floor=0.0, **opts)
    new = fit(trial.problem, obs, method="abbeel", **opts)
    return trial, old, new


def test_floor_lets_the_method_go_on(stopped_trial):
    trial, old, new = stopped_trial
    assert not old.success and old.n_forward_solves <= 3
    assert "forward solve for c^(1) failed" in old.message
    assert old.history[1]["weights"][-1] < 1e-6       # a (numerically) zero input weight
    assert new.success, new.message
    assert new.n_failed_forward_solves == 0 and new.n_forward_solves > 10
    err_old = _parameter_error(old.weights, trial.weights)
    err_new = _parameter_error(new.weights, trial.weights)
    assert err_old > 0.1 and err_new < 0.1 * err_old


def test_first_candidate_matches_an_independent_solution(stopped_trial):
    trial, _, new = stopped_trial
    c1 = new.extra["candidate_weights"][1]
    A, B = trial.extra["A"], trial.extra["B"]
    ref = lqr_observation(A, B, c1, trial.x0, tf=trial.problem.tf)
    np.testing.assert_allclose(new.extra["feature_vectors"][1],
                               ref.feature_vector(trial.problem), rtol=1e-3)


def test_floor_is_honoured(stopped_trial):
    _, old, new = stopped_trial
    assert new.options["weight_floor"] == WEIGHT_FLOOR == 1e-2
    assert old.options["weight_floor"] == 0.0
    for rec in new.history[1:]:
        c = rec["weights"]
        assert c.min() >= WEIGHT_FLOOR * c.max() * (1 - 1e-9)
    # A user's floor, on another system; the projection variant too.
    A, B, c_true, x0 = random_lqr(np.random.default_rng(3))
    problem = linear_quadratic(A, B)
    obs = lqr_observation(A, B, c_true, x0)
    for variant in ("max_margin", "projection"):
        res = fit(problem, obs, method="abbeel", variant=variant, weight_floor=0.2,
                  max_iterations=4)
        assert res.options["weight_floor"] == 0.2
        for rec in res.history[1:]:
            c = rec["weights"]
            assert c.min() >= 0.2 * c.max() * (1 - 1e-9), (variant, c)


def test_floor_option_is_checked():
    trial, obs = draw_trial("lqr", 0, 1)
    for bad, match in [(-0.1, "weight_floor must be nonnegative"),
                       (1.0, "weight_floor must be below 1"),
                       ("a", "weight_floor must be a number")]:
        with pytest.raises(ValueError, match=match):
            fit(trial.problem, obs, method="abbeel", weight_floor=bad)
    with pytest.raises(ValueError, match="needs nonnegative=True"):
        fit(trial.problem, obs, method="abbeel", nonnegative=False, weight_floor=0.01)


def test_dissertation_protocol_has_no_floor():
    # The dissertation's Abbeel-Ng: (2.6) as written, c unconstrained.
    assert DISSERTATION.method_options["abbeel"] == {"nonnegative": False,
                                                     "forward_warm_start": "none"}
    assert "weight_floor" not in IMPROVED.method_options.get("abbeel", {})
    A, B, c_true, x0 = random_lqr(np.random.default_rng(3))
    problem = linear_quadratic(A, B)
    obs = lqr_observation(A, B, c_true, x0)
    res = fit(problem, obs, method="abbeel", max_iterations=1,
              **DISSERTATION.options("abbeel", problem))
    assert res.options["nonnegative"] is False and res.options["weight_floor"] == 0.0
    # Its first cone program is (2.6) without c >= 0: here the free optimum
    # has a negative weight, which neither c >= 0 nor a floor would allow.
    assert np.min(res.history[1]["weights"]) < 0
