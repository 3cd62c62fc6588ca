"""Errors-in-variables IOC on walking samples, against the Cramer-Rao bound.

The design of the issue: one optimal walk of the Mombaur et al. (2010)
weights, positions and heading sampled at 100 Hz with 1 cm / 0.01 rad
noise.  The reference is the Cramer-Rao bound of those measurements at the
true weights, computed in the test by shooting Pontryagin's state-costate
system of eqs. (4.1)-(4.4) with CVODES sensitivities
(``walk_cramer_rao``, written from the equations), not by the fit's own
standard-error code (Gauss-Newton on the collocation NLP).
"""

from __future__ import annotations

import functools
import warnings

import numpy as np

from invoc.errors import IdentifiabilityWarning
from invoc.systems.walking import (MOMBAUR_WEIGHTS, fit_walks_eiv, gate_goals, observe_walk,
                                   subject_weights, synthetic_walks, walk_cramer_rao, walking)


def test_eiv_on_positions_and_heading_within_four_cramer_rao_sd():
    problem = walking()
    walk = synthetic_walks(MOMBAUR_WEIGHTS, gate_goals(8)[2:3], problem=problem)[0]
    tr = walk.trajectory                                     # 3.3 s, 4.2 m, a 40 degree turn
    samples = observe_walk(walk, np.random.default_rng(13))  # 100 Hz, 1 cm, 0.01 rad
    cov, nominal = walk_cramer_rao(walk, MOMBAUR_WEIGHTS, samples.t, noise=(0.01, 0.01))
    sd = np.sqrt(np.diag(cov))
    # The bound is taken on the true extremal: shooting from the forward
    # solution's initial state and costate retraces the walk.
    assert np.abs(nominal - tr.state_at(samples.t)[:, :3]).max() < 1e-4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        res = fit_walks_eiv(problem, samples)
    assert res.success, res.message
    z = (res.weights[1:] - MOMBAUR_WEIGHTS[1:]) / sd
    assert np.all(np.abs(z) < 4.0), (res.weights, sd, z)
    assert res.weights[0] == 1.0
    # The fit's own (Gauss-Newton) standard errors, linearized at the
    # estimate rather than at the truth, are of the bound's size (measured:
    # equal to 3 digits on exact samples; 0.6-1.8 times it on noisy ones).
    ratio = res.standard_errors[1:] / sd
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
    assert 0.7 < res.goodness_of_fit < 1.3



@functools.lru_cache(maxsize=1)
def _table_walk():
    # Walk 0 of table-4.1's subject 0 (seed [0, 0], the draws of
    # walk_subject): a 3.6 s walk with a 45 degree turn, and the Cramer-Rao
    # standard deviations of its weights at the subject's true weights.
    rng = np.random.default_rng([0, 0])
    c = subject_weights(rng)
    goal = gate_goals(8, rng)[:1]
    problem = walking()
    walk = synthetic_walks(c, goal, problem=problem)[0]
    samples = observe_walk(walk, rng)
    cov, _ = walk_cramer_rao(walk, c, samples.t, noise=(0.01, 0.01))
    return problem, c, samples, np.sqrt(np.diag(cov))


def _fit_quietly(problem, samples, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        return fit_walks_eiv(problem, samples, **options)


def test_holding_the_weights_first_converges_where_the_one_step_solve_did_not():
    # Measured on this walk: the one-step solve (weights free from the
    # start) ran into IPOPT's iteration limit from unit weights (300
    # iterations, misfit 152) and even from the subject's true weights (100
    # iterations, misfit 1e3, every input weight at 0); with the weights
    # held first it converges from the true weights.
    problem, c, samples, sd = _table_walk()
    res = _fit_quietly(problem, samples, initial_weights=c, ipopt_options={"max_iter": 100})
    assert res.success, res.message
    held, free = res.extra["starts_tried"]
    assert "weights held: Solve_Succeeded" in held, held
    assert 0.7 < res.goodness_of_fit < 1.3
    z = (res.weights[1:] - c[1:]) / sd
    assert np.all(np.abs(z) < 4.0), (res.weights, c, sd, z)


def test_default_starts_are_ranked_by_their_held_misfit():
    # The default starts, unit weights and Mombaur's: held, the published
    # weights' extremal fits this walk far better (measured misfit 1.05
    # against 14.5), so the one full solve starts there and converges in a
    # few iterations (from unit weights it took 136 after holding and did
    # not converge in 300 without).
    problem, c, samples, sd = _table_walk()
    res = _fit_quietly(problem, samples)
    assert res.success, res.message
    held_unit, held_published, *full = res.extra["starts_tried"]
    misfit = [float(h.rsplit("objective ", 1)[1].rstrip(")")) for h in (held_unit, held_published)]
    assert misfit[1] < misfit[0], res.extra["starts_tried"]
    assert len(full) == 1 and full[0].startswith("given weights 1: Solve_Succeeded"), full
    assert 0.7 < res.goodness_of_fit < 1.3
    z = (res.weights[1:] - c[1:]) / sd
    assert np.all(np.abs(z) < 4.0), (res.weights, c, sd, z)
