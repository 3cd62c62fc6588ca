"""One vocabulary across the IOC methods (docs/vocabulary.md), enforced.

Every method takes the shared option names; the old spellings still work and
warn; the result names what its ``residual`` and ``history`` progress are.
"""

from __future__ import annotations

import inspect
import pathlib

import numpy as np
import pytest

from invoc import fit, solve_forward
from invoc.forward import solve_indirect
from invoc.ioc import METHODS
from invoc.ioc.abbeel import fit_abbeel
from invoc.ioc.eiv import fit_eiv
from invoc.ioc.mombaur import fit_mombaur
from invoc.ioc.ratliff import fit_ratliff
from invoc.ioc.residual import fit_residual
from invoc.systems import double_integrator

FUNCTIONS = {"residual": fit_residual, "eiv": fit_eiv, "mombaur": fit_mombaur,
             "abbeel": fit_abbeel, "ratliff": fit_ratliff}
DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "vocabulary.md"


def _observation(problem, weights=(1.0, 1.0, 1.0)):
    return solve_forward(problem, list(weights), [1.0, 0.0], method="riccati")


def test_every_method_is_listed_and_takes_the_shared_names():
    assert set(FUNCTIONS) == set(METHODS)
    for name, fn in FUNCTIONS.items():
        params = inspect.signature(fn).parameters
        assert {"normalization", "normalization_index"} <= set(params), name
    for name in ("mombaur", "abbeel", "ratliff"):
        params = inspect.signature(FUNCTIONS[name]).parameters
        assert {"seed", "tol", "forward_warm_start",
                "forward_options"} <= set(params), name
    # fit's docstring names every method, and the vocabulary page every option.
    assert all(f'"{m}"' in fit.__doc__ for m in METHODS)
    text = DOC.read_text()
    for option in ("normalization_index", "forward_warm_start", "residual_measure",
                   "progress", "warm_start"):
        assert f"`{option}`" in text


@pytest.mark.parametrize("call, new", [
    (lambda p, o: fit_mombaur(p, o, fixed_index=0, simplex_step=-1.0), "normalization_index"),
    (lambda p, o: fit_mombaur(p, o, warm_start="none", simplex_step=-1.0), "forward_warm_start"),
    (lambda p, o: fit_abbeel(p, o, margin_tol=1e-3, max_iterations=0), "tol"),
    (lambda p, o: fit_abbeel(p, o, warm_start="none", max_iterations=0), "forward_warm_start"),
    (lambda p, o: fit_ratliff(p, o, warm_start="none", initial_weights=[0, 0, 0]), "forward_warm_start"),
])
def test_old_spellings_warn_and_still_apply(call, new):
    problem = double_integrator()
    obs = _observation(problem)
    # The bad option after the renamed one stops the fit before any solve.
    with pytest.warns(DeprecationWarning, match=f"use {new}="), pytest.raises(ValueError):
        call(problem, obs)


def test_old_and_new_spelling_together_is_an_error():
    problem = double_integrator()
    with pytest.warns(DeprecationWarning), pytest.raises(TypeError, match="give tol= only"):
        fit_abbeel(problem, _observation(problem), margin_tol=1e-3, tol=1e-2)


def test_solve_indirect_seed_is_now_warm_start():
    problem = double_integrator()
    with pytest.warns(DeprecationWarning, match="use warm_start="), \
            pytest.raises(ValueError, match="warm_start must be a Trajectory"):
        solve_indirect(problem, [1.0, 1.0, 1.0], [1.0, 0.0], seed=np.zeros(3))


def test_residual_fixed_normalization_warns_and_equals_first():
    problem = double_integrator()
    obs = _observation(problem, (1.0, 2.0, 0.5))
    new = fit(problem, obs, method="residual", normalization="first")
    with pytest.warns(DeprecationWarning, match="'fixed' is deprecated"):
        old = fit(problem, obs, method="residual", normalization="fixed")
    np.testing.assert_array_equal(old.weights, new.weights)
    # The exact weights of the observation (Riccati solution), first weight 1.
    np.testing.assert_allclose(new.weights, [1.0, 2.0, 0.5], rtol=1e-5)
    assert new.normalization == "first" and new.residual_measure == "residual"
    assert new.history == []


def test_bilevel_history_has_one_progress_key():
    problem = double_integrator()
    obs = _observation(problem, (1.0, 2.0, 0.5))
    res = fit(problem, obs, method="abbeel", max_iterations=2, seed=1,
              forward_options={"method": "riccati"})
    assert res.residual_measure == "feature_error"
    assert res.extra["progress_measure"] == "margin"
    assert len(res.history) >= 2
    for entry in res.history:
        assert {"iteration", "weights", "n_forward_solves", "progress"} <= set(entry)
        np.testing.assert_equal(entry["progress"], entry["margin"])
