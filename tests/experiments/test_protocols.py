"""The two protocols of Table 2.1 (invoc.experiments.protocols), held to what they promise.

Under the dissertation's protocol the bi-level methods' forward solves and
the predictions start from the solver's neutral guess, never from the
observation; Mombaur's search is fminsearch's (5% simplex, standard
Nelder-Mead coefficients, checked against the coefficients' own formulas);
a unit whose forward solves all fail stops and is recorded as failed.
"""

from __future__ import annotations

import numpy as np
import pytest

import invoc.forward
import invoc.ioc._bilevel as bilevel
from invoc import fit
from invoc.experiments.common import fit_and_evaluate
from invoc.experiments.protocols import (DISSERTATION, EXACT_LQ_FORWARD, IMPROVED,
                                        INNER_LOOP_FORWARD, get_protocol, has_exact_forward)
from invoc.experiments.runner import run_units
from invoc.experiments.store import ResultStore
from invoc.ioc.mombaur import fminsearch_simplex
from invoc.ioc.ratliff import loss_augmented_problem
from invoc.systems import TRIAL_GENERATORS, double_integrator, perfect_observation, unicycle_trial

CAPS = {"mombaur": {"max_evaluations": 6}, "abbeel": {"max_iterations": 2},
        "ratliff": {"max_iterations": 2}}


@pytest.fixture(scope="module")
def unicycle():
    trial = unicycle_trial(np.random.default_rng(3))
    return trial, perfect_observation(trial)


def _spy(monkeypatch, module, calls):
    real = module.solve_forward

    def spy(*args, **kwargs):
        calls.append(kwargs.get("warm_start"))
        return real(*args, **kwargs)
    monkeypatch.setattr(module, "solve_forward", spy)


@pytest.mark.parametrize("method", ["mombaur", "abbeel", "ratliff"])
def test_dissertation_forward_solves_get_nothing_from_the_observation(monkeypatch, unicycle,
                                                                      method):
    trial, obs = unicycle
    inner, outer = [], []
    _spy(monkeypatch, bilevel, inner)           # the method's forward solves
    _spy(monkeypatch, invoc.forward, outer)     # the predictions (metrics.predict)
    opts = {**DISSERTATION.options(method, trial.problem), **CAPS[method], "seed": 1}
    fit_and_evaluate(trial.problem, [obs], method, trial.weights, quick=True, seed=1,
                     system="unicycle", options=opts,
                     prediction_options=DISSERTATION.predictions("unicycle"))
    assert inner and all(w is None for w in inner), method
    assert outer and all(w is None for w in outer), method
    # The improved protocol does warm-start from the observation: the spies see it.
    inner.clear()
    fit(trial.problem, [obs], method=method, seed=1, **CAPS[method])
    assert inner[0] is obs


def test_dissertation_draws_the_elastica_weights_as_the_text_says():
    ours = TRIAL_GENERATORS["elastica"](np.random.default_rng(5))
    text = TRIAL_GENERATORS["elastica"](np.random.default_rng(5), weight_draw="divide_by_first")
    raw = np.random.default_rng(5).uniform(0.0, 1.0, 5)     # the same first draws
    np.testing.assert_allclose(text.weights, raw / raw[0], rtol=1e-15)
    np.testing.assert_allclose(ours.weights, np.r_[1.0, raw[1:]], rtol=1e-15)
    assert get_protocol("dissertation").elastica_weights == "divide_by_first"
    assert IMPROVED.elastica_weights == "first_one"


def test_dissertation_ratliff_loss_rises_to_one_on_state_and_input(unicycle):
    trial, _ = unicycle
    opts = DISSERTATION.options("ratliff", trial.problem)
    assert opts["loss_channels"] == "state_input"
    assert opts["loss_weight"] * (trial.problem.tf - trial.problem.t0) == pytest.approx(1.0)


def test_dissertation_mombaur_is_fminsearch():
    """5% simplex around c0, then standard Nelder-Mead steps (rho 1, chi 2, psi 0.5).

    With three searched weights SciPy's adaptive coefficients (chi = 5/3,
    psi = 7/12) differ from the standard ones, so the check can fail.
    """
    problem = double_integrator()
    c_true = np.array([1.0, 0.5, 2.0])
    obs = invoc.solve_forward(problem, c_true, [1.0, 0.0], method="riccati")
    c0 = np.array([1.0, 1.0, 1.0])
    opts = DISSERTATION.options("mombaur", problem)
    res = fit(problem, [obs], method="mombaur", initial_weights=c0, max_evaluations=8, **opts)
    ev = res.extra["evaluations"]
    simplex = np.array([e["weights"] for e in ev[:4]])
    np.testing.assert_allclose(simplex, fminsearch_simplex(c0), rtol=0, atol=0)
    np.testing.assert_allclose(simplex[1:] - c0, 0.05 * np.eye(3), atol=1e-15)
    assert fminsearch_simplex([0.0, 2.0])[1, 0] == 0.00025
    f = np.array([e["trajectory_error"] for e in ev[:4]])
    order = np.argsort(f, kind="stable")
    x, f = simplex[order], f[order]
    xbar = x[:-1].mean(axis=0)
    xr = 2 * xbar - x[-1]                             # reflection, rho = 1
    np.testing.assert_allclose(ev[4]["weights"], xr, rtol=1e-14)
    fr = ev[4]["trajectory_error"]
    if fr < f[0]:
        expected = 3 * xbar - 2 * x[-1]               # expansion, chi = 2
    elif fr < f[-2]:
        # Reflection accepted: the next point is the next iteration's reflection.
        x2 = np.vstack([x[:-1], xr])
        f2 = np.append(f[:-1], fr)
        x2 = x2[np.argsort(f2, kind="stable")]
        expected = 2 * x2[:-1].mean(axis=0) - x2[-1]
    elif fr < f[-1]:
        expected = 1.5 * xbar - 0.5 * x[-1]           # outside contraction, psi = 0.5
    else:
        expected = 0.5 * xbar + 0.5 * x[-1]           # inside contraction
    np.testing.assert_allclose(ev[5]["weights"], expected, rtol=1e-14)
    assert res.options["adaptive"] is False and res.options["parametrization"] == "weights"


def _failing_unit(unit):
    # Every forward solve fails: IPOPT may take no iteration.
    problem = double_integrator()
    obs = invoc.solve_forward(problem, [1.0, 0.5, 2.0], [1.0, 0.0], method="riccati")
    # The path a Table 2.1 unit takes (fit, then the row): a fit without a
    # single successful forward solve is not a row.
    return fit_and_evaluate(problem, [obs], "mombaur", [1.0, 0.5, 2.0], quick=True, seed=0,
                            system="lqr", options={"forward_options": {
                                "method": "collocation", "ipopt_options": {"max_iter": 0}}})


def test_unit_whose_forward_solves_all_fail_stops_and_is_recorded_failed(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        df = run_units("failing", {}, [{"key": "u"}], _failing_unit, store=store,
                       progress=False)
    row = df.iloc[0]
    assert row["status"] == "failed"
    # The search stops after the initial simplex (3 vertices, one solve each)
    # instead of spending its 400 evaluations on failing solves.
    assert "IOCSolveError" in row["reason"] and "initial simplex" in row["reason"]
    assert "(3 failed solves" in row["reason"]
    assert "Maximum_Iterations_Exceeded" in row["reason"]
    assert row["cpu_time"] >= 0 and row["elapsed"] >= 0


@pytest.mark.parametrize("system", ["lqr", "unicycle", "elastica"])
def test_inner_loop_mesh_is_accurate(system):
    """The bi-level methods' coarser inner mesh (INNER_LOOP_FORWARD) ranks weights as the
    exact forward solution does: on the first trials of each system, at the true and at
    perturbed weights, its solutions agree with an independent solver's (the indirect
    method's boundary-value solve; the Riccati solution for the LQR) to a trajectory error
    below 1e-6, a hundredth of Mombaur's TolFun."""
    from invoc.experiments.common import draw_trial
    from invoc.ioc._bilevel import boundary_of
    from invoc.metrics import trajectory_error
    reference = "riccati" if system == "lqr" else "indirect"
    for index in range(2):
        trial, obs = draw_trial(system, 0, index, "divide_by_first")
        problem = trial.problem
        xf = boundary_of(problem, obs)
        rng = np.random.default_rng(index)
        for c in (trial.weights, trial.weights * rng.uniform(0.7, 1.3, problem.n_basis)):
            exact = invoc.forward.solve_forward(problem, c, obs.x0, xf, method=reference,
                                                raise_on_failure=True)
            coarse = invoc.forward.solve_forward(problem, c, obs.x0, xf,
                                                 raise_on_failure=True, **INNER_LOOP_FORWARD)
            assert trajectory_error(coarse, exact) < 1e-6, (system, index, c)
    for protocol in (DISSERTATION, IMPROVED):
        for method in ("mombaur", "abbeel", "ratliff"):
            inner = protocol.options(method, problem)["forward_options"]
            if system == "lqr" and method != "ratliff":
                assert inner == EXACT_LQ_FORWARD         # exact (next test)
            else:
                assert inner["intervals"] == INNER_LOOP_FORWARD["intervals"]
        assert "forward_options" not in protocol.options("residual", problem)


def test_lqr_inner_forward_problems_are_solved_exactly(monkeypatch):
    """Mombaur's and Abbeel and Ng's inner forward problems on the LQR go to the closed form
    (no initial guess given, under either protocol), whose trajectories agree with the
    Riccati ODE's to 1e-9 relative; Abbeel and Ng's first candidate under the dissertation
    protocol (negative weights: no minimizer) is a recorded failed forward solve."""
    from invoc.experiments.common import draw_trial
    from invoc.metrics import trajectory_error
    trial, obs = draw_trial("lqr", 0, 0, "divide_by_first")
    problem = trial.problem
    assert has_exact_forward(problem)
    calls = []
    real = bilevel.solve_forward

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return real(*args, **kwargs)
    monkeypatch.setattr(bilevel, "solve_forward", spy)
    for protocol in (DISSERTATION, IMPROVED):
        calls.clear()
        opts = {**protocol.options("mombaur", problem), **CAPS["mombaur"], "seed": 0}
        res = fit(problem, [obs], method="mombaur", **opts)
        assert res.n_forward_solves == len(calls) > 0
        assert all(k["method"] == "riccati" and "warm_start" not in k
                   and "stall_iterations" not in k for k in calls)
    exact = invoc.forward.solve_forward(problem, trial.weights * 1.3, obs.x0,
                                        **EXACT_LQ_FORWARD)
    ode = invoc.forward.solve_forward(problem, trial.weights * 1.3, obs.x0, method="riccati",
                                      algorithm="ode")
    assert exact.stats.extra["riccati_method"] == "eigen"
    t = np.linspace(problem.t0, problem.tf, 501)
    for signal in ("state_at", "input_at"):
        ref = getattr(ode, signal)(t)
        np.testing.assert_allclose(getattr(exact, signal)(t), ref, rtol=0,
                                   atol=1e-9 * np.abs(ref).max())
    assert trajectory_error(exact, obs) == pytest.approx(trajectory_error(ode, obs), rel=1e-9)
    res = fit(problem, [obs], method="abbeel", seed=0,
              **DISSERTATION.options("abbeel", problem))
    assert res.n_failed_forward_solves == 1 and res.n_forward_solves == 2
    assert "no minimizer" in res.extra["failures"][0]["status"]
    assert np.any(res.extra["failures"][0]["weights"] < 0)
    # Ratliff's loss-augmented problem is not linear-quadratic: it stays on collocation.
    assert not has_exact_forward(loss_augmented_problem(problem, obs, channels="state_input"))
    assert DISSERTATION.options("ratliff", problem)["forward_options"] == INNER_LOOP_FORWARD
