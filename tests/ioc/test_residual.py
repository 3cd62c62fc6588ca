"""The residual IOC method, ``invoc.fit(..., method="residual")``.

Every observation here is a perfect one from an independent generator (see
``_residual_cases``): the exact Riccati solution for LQR problems, the
indirect (BVP) solver for the unicycle, the Pontryagin equations integrated
by ``solve_ivp`` for the elastica, the matrix exponential for the
fixed-endpoint double integrator.  The reference weights are the ones that
generated the observation.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from _residual_cases import (elastica_observation, lqr_case, sq_err,
                             time_weighted_double_integrator)

from invoc import IdentifiabilityWarning, IOCSolveError, OptimalControlProblem, Trajectory
from invoc import fit, solve_forward
from invoc.ioc.residual import plot_spectrum
from invoc.systems import double_integrator, unicycle
from invoc.systems.trials import walkthrough_trials

ELASTICA_WEIGHTS = np.array([1.0, 0.3, 0.5, 0.2, 0.7])
ELASTICA_P0 = np.array([1.0, -0.5, 2.0])


@pytest.fixture(scope="module")
def lqr10():
    return lqr_case(seed=3, count=10)


@pytest.fixture(scope="module")
def unicycle_obs():
    problem = unicycle()
    weights = np.array([1.0, 0.6, 0.3, 0.8])
    obs = solve_forward(problem, weights, [1.5, -2.0, 0.7], method="indirect")
    return problem, weights, obs


def test_lqr_one_observation(lqr10):
    trial, obs = lqr10
    res = fit(trial.problem, obs[0], method="residual")
    assert res.weights.shape == (8,)
    assert res.weights[0] == 1.0
    assert sq_err(res.weights, trial.weights) <= 1e-10
    assert res.n_forward_solves == 0
    assert res.method == "residual" and res.success
    assert res.residual_per_observation.shape == (1,)


def test_lqr_ten_observations_pooled(lqr10):
    trial, obs = lqr10
    res = fit(trial.problem, obs, method="residual")
    assert sq_err(res.weights, trial.weights) <= 1e-10
    assert res.residual_per_observation.shape == (10,)
    # The pooled form is the sum of the per-observation forms (eq. 2.52-2.55).
    Hi = res.extra["H_per_observation"]
    np.testing.assert_allclose(Hi.sum(axis=0), res.extra["H"], rtol=0, atol=1e-14)
    assert res.residual == pytest.approx(res.residual_per_observation.sum(), rel=1e-12)
    assert len(res.costates) == 10


def test_lqr_costates_match_riccati(lqr10):
    """The recovered costate is the Riccati solution's ``p = 2 P x`` (scaled)."""
    trial, obs = lqr10
    res = fit(trial.problem, obs[:2], method="residual")
    for o, rec in zip(obs[:2], res.costates):
        truth = o.costate / trial.weights[0]
        np.testing.assert_allclose(rec.costate, truth, atol=1e-6 * np.abs(truth).max())
        np.testing.assert_allclose(rec.costate_at(np.array([3.3])), o.costate_at(
            np.array([3.3])) / trial.weights[0], atol=1e-6 * np.abs(truth).max())
        # The costate trajectory carries the observation itself.
        np.testing.assert_array_equal(rec.x, o.x)


def test_unicycle(unicycle_obs):
    problem, weights, obs = unicycle_obs
    res = fit(problem, obs, method="residual")
    assert sq_err(res.weights, weights) <= 1e-8
    # Transversality was imposed (free end, observation reaches tf) and holds.
    assert res.extra["transversality"] == [True]
    assert np.abs(res.costates[0].costate[-1]).max() <= 1e-15
    np.testing.assert_allclose(res.costates[0].costate, obs.costate / weights[0], atol=1e-6)


def test_unicycle_from_samples(unicycle_obs):
    """An observation given as 1000 samples (cubic splines), as a user would have it."""
    problem, weights, obs = unicycle_obs
    t = np.linspace(0.0, 10.0, 1000)
    sampled = Trajectory(t, obs.state_at(t), obs.input_at(t))
    assert sq_err(fit(problem, sampled, method="residual").weights, weights) <= 1e-8


def test_elastica_fixed_endpoint():
    problem, obs = elastica_observation(ELASTICA_WEIGHTS, ELASTICA_P0)
    res = fit(problem, obs, method="residual")
    assert res.extra["transversality"] == [False]   # fixed end: p(tf) free
    assert sq_err(res.weights, ELASTICA_WEIGHTS) <= 1e-8
    np.testing.assert_allclose(res.costates[0].costate, obs.costate, atol=1e-6)


def test_walkthrough_three_costs():
    """Eqs. 2.41-2.47 (figure 2.4): three costs, one shared initial state."""
    trials = walkthrough_trials()
    assert len(trials) == 3
    assert len({tuple(t.x0) for t in trials}) == 1
    for trial in trials:
        obs = solve_forward(trial.problem, trial.weights, trial.x0, method="riccati")
        res = fit(trial.problem, obs, method="residual")
        assert sq_err(res.weights, trial.weights) <= 1e-10, trial.weights


def test_walkthrough_residual_matrix_is_eq_2_47():
    """F(t) = [Abar Bbar] and G = Cbar of eq. (2.47) for the double integrator."""
    from invoc.ioc._residual_blocks import BlockEvaluator
    problem = double_integrator()
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 10, 7)
    x = rng.normal(size=(7, 2))
    u = rng.normal(size=(7, 1))
    abar, bbar, _, _ = BlockEvaluator(problem)(t, x, u)
    for j in range(7):
        x1, x2, uu = x[j, 0], x[j, 1], u[j, 0]
        F = np.array([[2 * x1, 0, 0, 0, 0], [0, 2 * x2, 0, 1, 0], [0, 0, 2 * uu, 0, 1]])
        np.testing.assert_array_equal(np.hstack([abar[j], bbar[j]]), F)


def test_noise_grows_error_monotonically(unicycle_obs):
    problem, weights, obs = unicycle_obs
    t = np.linspace(0.0, 10.0, 501)
    x, u = obs.state_at(t), obs.input_at(t)
    levels = [1e-6, 1e-5, 1e-4, 1e-3]
    means = []
    for sigma in levels:
        errs = []
        for seed in range(4):
            rng = np.random.default_rng(seed)
            noisy = Trajectory(t, x + sigma * rng.normal(size=x.shape),
                               u + sigma * rng.normal(size=u.shape))
            with warnings.catch_warnings():
                warnings.simplefilter("error", IdentifiabilityWarning)
                w = fit(problem, noisy, method="residual", costates=False).weights
            assert np.all(np.isfinite(w))
            errs.append(sq_err(w, weights))
        means.append(np.mean(errs))
    assert all(np.isfinite(means))
    assert all(a < b for a, b in zip(means, means[1:])), means
    assert means[0] > 0


def test_constant_feature_needs_free_final_time():
    problem, obs, weights = time_weighted_double_integrator()
    norm = dict(normalization_index=3, normalization_value=weights[3])
    with pytest.warns(IdentifiabilityWarning, match=r"c\[0\] \(1\)"):
        res = fit(problem, obs, method="residual", **norm)
    assert len(res.unidentified) == 1
    np.testing.assert_allclose(np.abs(res.unidentified[0]), [1, 0, 0, 0], atol=1e-9)
    assert res.condition == np.inf or res.condition > 1e12
    # The other weights are still recovered.
    np.testing.assert_allclose(res.weights[1:], weights[1:], atol=1e-6)

    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        free = fit(problem, obs, method="residual", final_time="free", **norm)
    assert free.unidentified == []
    assert np.sum((free.weights - weights) ** 2) <= 1e-8


def test_free_final_time_requires_time_invariance():
    problem, obs = elastica_observation(ELASTICA_WEIGHTS, ELASTICA_P0, samples=51)
    with pytest.raises(ValueError, match="time-invariant"):
        fit(problem, obs, method="residual", final_time="free")


def test_collinear_basis_functions_warn(unicycle_obs):
    _, weights, obs = unicycle_obs
    import casadi as ca
    problem = OptimalControlProblem(
        dynamics=lambda t, x, u: [ca.cos(x[2]), ca.sin(x[2]), u[0]],
        basis=lambda t, x, u: [x[0] ** 2, x[1] ** 2, x[2] ** 2, u[0] ** 2, 2 * x[1] ** 2],
        n_states=3, n_inputs=1, tf=10.0, terminal="free")
    with pytest.warns(IdentifiabilityWarning, match="phi5"):
        res = fit(problem, obs, method="residual")
    assert len(res.unidentified) == 1
    v = res.unidentified[0]
    expected = np.array([0, 2, 0, 0, -1]) / np.sqrt(5)
    assert min(np.abs(v - expected).max(), np.abs(v + expected).max()) < 1e-6
    # Along the identified directions the weights are right: x2^2 and the
    # collinear 2 x2^2 share the true weight 0.6.
    w = res.weights
    np.testing.assert_allclose([w[0], w[2], w[3], w[1] + 2 * w[4]],
                               [1.0, 0.3, 0.8, 0.6], atol=1e-6)


def test_normalizations(lqr10):
    trial, obs = lqr10
    truth = trial.weights
    unit = fit(trial.problem, obs[:3], method="residual", normalization="unit")
    np.testing.assert_allclose(unit.weights, truth / np.linalg.norm(truth), atol=1e-7)
    assert np.linalg.norm(unit.weights) == pytest.approx(1.0, abs=1e-14)
    nonneg = fit(trial.problem, obs[:3], method="residual", normalization="nonnegative")
    np.testing.assert_allclose(nonneg.weights, truth / truth.sum(), atol=1e-7)
    assert np.all(nonneg.weights >= 0) and nonneg.weights.sum() == pytest.approx(1.0)
    idx = fit(trial.problem, obs[:3], method="residual", normalization_index=5,
              normalization_value=2.0)
    np.testing.assert_allclose(idx.weights, 2.0 * truth / truth[5], atol=1e-6)
    assert idx.weights[5] == 2.0


def test_diagnostics(unicycle_obs):
    problem, weights, obs = unicycle_obs
    res = fit(problem, [obs, obs], method="residual")
    lam = res.eigenvalues
    assert lam.shape == (4,) and np.all(np.diff(lam) >= 0)
    # H is twice one observation's form; its smallest eigenvalue is ~0 (exact data).
    np.testing.assert_allclose(res.extra["H"], 2 * res.extra["H_per_observation"][0],
                               rtol=1e-14, atol=0)
    assert lam[0] < 1e-9 * lam[-1]
    # condition = lambda_max / smallest eigenvalue of H restricted to weights[0] = 1.
    H = res.extra["H"]
    assert res.condition == pytest.approx(lam[-1] / np.linalg.eigvalsh(H[1:, 1:])[0],
                                          rel=1e-9)
    assert res.residual >= 0 and res.residual < 1e-9 * lam[-1]
    assert res.unidentified == [] and res.elapsed > 0
    assert res.basis_names == problem.basis_names


def test_plot_spectrum(unicycle_obs):
    import matplotlib
    matplotlib.use("Agg")
    problem, _, obs = unicycle_obs
    res = fit(problem, obs, method="residual", costates=False)
    ax = plot_spectrum(res)
    heights = [p.get_height() for p in ax.patches]
    floor = np.finfo(float).eps * res.eigenvalues[-1]
    np.testing.assert_allclose(heights, np.maximum(np.abs(res.eigenvalues), floor))


def test_parallel_matches_serial(lqr10):
    trial, obs = lqr10
    serial = fit(trial.problem, obs[:4], method="residual")
    par = fit(trial.problem, obs[:4], method="residual", n_jobs=2)
    assert par.extra["workers"] == 2
    np.testing.assert_allclose(par.extra["H_per_observation"],
                               serial.extra["H_per_observation"], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(par.weights, serial.weights, rtol=1e-12)
    np.testing.assert_allclose(par.costates[3].costate, serial.costates[3].costate,
                               rtol=1e-12, atol=1e-13)


def test_transversality_option(unicycle_obs):
    """A cut-short observation gets no ``p(tf) = 0`` and is still fitted right."""
    problem, weights, obs = unicycle_obs
    t = np.linspace(0.0, 6.0, 600)
    cut = Trajectory(t, obs.state_at(t), obs.input_at(t))
    res = fit(problem, cut, method="residual")
    assert res.extra["transversality"] == [False]
    assert sq_err(res.weights, weights) <= 1e-8
    # Forcing p(tf) = 0 on it is wrong information and shows as a large residual.
    forced = fit(problem, cut, method="residual", transversality=True)
    assert sq_err(forced.weights, weights) > 1e-4
    assert forced.residual > 1e6 * max(res.residual, 1e-30)


@settings(max_examples=10, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 5), m=st.integers(1, 3))
def test_property_random_stable_lqr(seed, n, m):
    """Random stable LQR instances (section 2.3 distributions) recover their weights.

    The observation is the exact Riccati solution (2001 samples, quintic
    splines); cubic splines through 201 samples of it already carry
    interpolation errors that cost up to 3e-8 in the weights.
    """
    from invoc.systems.trials import lqr_trial
    trial = lqr_trial(np.random.default_rng(seed), n, m)
    obs = solve_forward(trial.problem, trial.weights, trial.x0, method="riccati")
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        res = fit(trial.problem, obs, method="residual", normalization="unit", costates=False)
    truth = trial.weights / np.linalg.norm(trial.weights)
    assert np.sum((res.weights - truth) ** 2) <= 1e-10


def test_mesh_options(unicycle_obs):
    """Other costate meshes solve the same continuous problem."""
    problem, weights, exact = unicycle_obs
    coll = solve_forward(problem, weights, [1.5, -2.0, 0.7])      # 20 pieces of degree 6
    ref = fit(problem, coll, method="residual")
    assert sq_err(ref.weights, weights) <= 1e-10
    # Only the interpolants' 21 break points, with a degree to match them.
    coarse = fit(problem, coll, method="residual", mesh="breaks", degree=8)
    assert np.abs(coarse.weights - ref.weights).max() <= 1e-7
    # 50 equal intervals merged with the break points.
    uniform = fit(problem, coll, method="residual", mesh=50, degree=5)
    assert np.abs(uniform.weights - ref.weights).max() <= 1e-7
    assert np.all(np.isin(coll.breaks, uniform.costates[0].breaks))
    lean = fit(problem, coll, method="residual", costates=False)
    assert lean.costates is None
    np.testing.assert_allclose(lean.weights, ref.weights, rtol=1e-12)


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------

def test_bad_dimensions_name_the_observation(unicycle_obs):
    problem, _, obs = unicycle_obs
    t = np.linspace(0, 10, 20)
    wrong = Trajectory(t, np.zeros((20, 2)), np.zeros((20, 1)))
    with pytest.raises(ValueError, match="observation 1"):
        fit(problem, [obs, wrong], method="residual")


def test_too_few_samples(unicycle_obs):
    problem, _, obs = unicycle_obs
    t = np.linspace(0, 10, 3)
    short = Trajectory(t, obs.state_at(t), obs.input_at(t))
    with pytest.raises(ValueError, match="observation 2 has 3 samples"):
        fit(problem, [obs, obs, short], method="residual")


def test_non_finite_values(unicycle_obs):
    problem, _, obs = unicycle_obs
    x = obs.x.copy()
    x[5, 1] = np.nan
    # A trajectory built around the array checks (as a solver's are) still
    # cannot slip a NaN through.
    bad = Trajectory.from_interpolants(obs.t, x, obs.u, None, obs.state_interpolant,
                                       obs.input_interpolant, None)
    with pytest.raises(ValueError, match="observation 1: x has non-finite"):
        fit(problem, [obs, bad], method="residual")
    # Basis functions that are not finite along the observation.
    import casadi as ca
    sqrt_problem = OptimalControlProblem(
        dynamics=lambda t, x, u: [ca.cos(x[2]), ca.sin(x[2]), u[0]],
        basis=lambda t, x, u: [ca.sqrt(x[0]), u[0] ** 2],
        n_states=3, n_inputs=1, tf=10.0, terminal="free")
    with pytest.raises(ValueError, match=r"observation 0: dphi/dx, dphi/du is not finite"):
        fit(sqrt_problem, obs, method="residual")


def test_bad_options(unicycle_obs):
    problem, _, obs = unicycle_obs
    with pytest.raises(ValueError, match="normalization_index"):
        fit(problem, obs, method="residual", normalization_index=4)
    with pytest.raises(ValueError, match="normalization_index"):
        fit(problem, obs, method="residual", normalization_index=-1)
    with pytest.raises(ValueError, match="normalization must be"):
        fit(problem, obs, method="residual", normalization="l1")
    with pytest.raises(ValueError, match="normalization_value"):
        fit(problem, obs, method="residual", normalization_value=0.0)
    with pytest.raises(ValueError, match="solver"):
        fit(problem, obs, method="residual", solver="magic")
    with pytest.raises(ValueError, match="final_time"):
        fit(problem, obs, method="residual", final_time="open")
    with pytest.raises(ValueError, match="transversality has 1 entries for 2"):
        fit(problem, [obs, obs], method="residual", transversality=[True])
    with pytest.raises(ValueError, match="degree"):
        fit(problem, obs, method="residual", degree=0)
    with pytest.raises(TypeError):
        fit(problem, obs, method="residual", no_such_option=1)


def test_undetermined_costate_raises(unicycle_obs):
    """A straight-line unicycle run never turns: sin/cos x3 constant, the costate's
    (p1, p2) direction along the heading is left free by the residual."""
    problem, _, _ = unicycle_obs
    t = np.linspace(0, 10, 50)
    x = np.column_stack([t, np.zeros_like(t), np.zeros_like(t)])
    line = Trajectory(t, x, np.zeros((50, 1)))
    with pytest.raises(IOCSolveError, match="observation 0"):
        fit(problem, line, method="residual", transversality=False)
