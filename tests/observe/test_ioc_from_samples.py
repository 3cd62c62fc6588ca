"""Residual IOC on sampled, noisy and input-less unicycle observations (section 2.4.3).

The reference is the true weights of random unicycle trials (the generator of
section 2.3, ``invoc.systems.trials.unicycle_trial``), whose "perfect"
trajectories come from the indirect method (the Pontryagin boundary-value
problem solved to 1e-10 by ``solve_bvp``).  Parameter error is the squared distance of
unit-normalized weight vectors (the measure of ``invoc.metrics.parameter_error``,
written out here).
"""

import numpy as np
import pytest

import invoc
from invoc import solve_forward
from invoc.observe import from_samples, sample_trajectory
from invoc.systems.trials import unicycle_trial


def parameter_error(weights, true_weights):
    a = np.asarray(weights, float) / np.linalg.norm(weights)
    b = np.asarray(true_weights, float) / np.linalg.norm(true_weights)
    return float(np.sum((a - b) ** 2))


@pytest.fixture(scope="module")
def trials():
    out = []
    for seed in range(3):
        trial = unicycle_trial(np.random.default_rng(seed))
        truth = solve_forward(trial.problem, trial.weights, trial.x0, method="indirect")
        out.append((trial, truth))
    return out


def _fit_error(trial, samples, **smoothing):
    n = trial.problem.n_states
    u = samples.values[:, n:] if samples.values.shape[1] > n else None
    obs = from_samples(samples.t, samples.values[:, :n], u, problem=trial.problem,
                       **smoothing)
    res = invoc.fit(trial.problem, obs, method="residual")
    return parameter_error(res.weights, trial.weights)


def test_noisy_samples_period_one_percent(trials):
    # Issue requirement: period 0.01 tf, noise std 1e-3 on every state and
    # input sample, smoothing by GCV -> parameter error below 1e-3.  Measured
    # (3 trials x 3 noise seeds): at most 8e-7; the tighter bound guards that.
    errs = []
    for trial, truth in trials:
        for seed in range(3):
            s = sample_trajectory(truth, 0.01 * trial.problem.tf, noise_std=1e-3, seed=seed)
            errs.append(_fit_error(trial, s))
    assert max(errs) < 1e-3
    assert max(errs) < 2e-5, errs


def test_noise_free_samples_period_one_permille(trials):
    # Issue requirement: noise 0, period 0.001 tf -> below 1e-6 (measured
    # at most 5e-18).  With "auto" the
    # criterion must detect the data are noise-free and interpolate.
    for trial, truth in trials:
        s = sample_trajectory(truth, 0.001 * trial.problem.tf)
        n = trial.problem.n_states
        obs = from_samples(s.t, s.values[:, :n], s.values[:, n:], problem=trial.problem)
        assert all(c == "gcv: interpolation" for c in obs.stats.extra["criterion"])
        err = parameter_error(invoc.fit(trial.problem, obs).weights, trial.weights)
        assert err < 1e-6
        assert err < 1e-12, err


def test_missing_inputs_recovered_then_fitted(trials):
    # States only, period 0.01 tf: the inputs come from the dynamics
    # (u = x3dot).  Measured error at most 3e-8.
    for trial, truth in trials:
        s = sample_trajectory(truth, 0.01 * trial.problem.tf, channels=["x1", "x2", "x3"])
        assert _fit_error(trial, s) < 1e-6


def test_noise_scale_given_uses_ubre(trials):
    trial, truth = trials[0]
    s = sample_trajectory(truth, 0.01 * trial.problem.tf, noise_std=1e-3, seed=4)
    n = trial.problem.n_states
    obs = from_samples(s.t, s.values[:, :n], s.values[:, n:], problem=trial.problem,
                       noise_scale=1e-3)
    assert obs.stats.extra["criterion"] == ["ubre"] * 4
    err = parameter_error(invoc.fit(trial.problem, obs).weights, trial.weights)
    assert err < 2e-5
