"""The option contract: every public entry point refuses an option it does not take.

``fit(method=..., **options)`` and ``solve_forward(method=..., **options)``
forward their options to the chosen method; an unknown option, or one that
belongs to another method, raises TypeError before any work is done.  Every
other public function takes explicit keywords only (no ``**kwargs`` that could
swallow a typo), which the signature check below holds to.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import invoc
import invoc.forward
import invoc.ioc
import invoc.metrics
import invoc.observe
import invoc.systems
from invoc import Trajectory, fit, solve_forward
from invoc.forward import OPTIONS, check_forward_options
from invoc.metrics import evaluate, predict
from invoc.systems import double_integrator

#: Public callables that take ``**options`` on purpose and check them.
FORWARDING = {"solve_forward", "fit"}


def _observation(problem) -> Trajectory:
    # Any trajectory on the horizon: the checks under test run before a solve.
    t = np.linspace(problem.t0, problem.tf, 21)
    return Trajectory(t, np.c_[np.cos(t), -np.sin(t)], -np.cos(t)[:, None])


@pytest.mark.parametrize("method", invoc.forward.METHODS)
def test_solve_forward_refuses_an_unknown_option(method):
    problem = double_integrator()
    with pytest.raises(TypeError, match=r"unexpected option\(s\) \['intervalls'\]"):
        solve_forward(problem, [1.0, 1.0, 1.0], [1.0, 0.0], method=method, intervalls=10)
    assert problem.cache_count("collocation") == 0   # nothing was built


@pytest.mark.parametrize("method, option, value", [
    ("riccati", "intervals", 10),             # a mesh option without a mesh
    ("riccati", "refine", True),
    ("riccati", "ipopt_options", {"max_iter": 3}),
    ("riccati", "warm_start", None),
    ("collocation", "bvp_tol", 1e-6),          # an indirect option
    ("collocation", "solve_ivp_kwargs", {}),   # a riccati option
    ("indirect", "n_samples", 11),
])
def test_solve_forward_refuses_another_methods_option(method, option, value):
    problem = double_integrator()
    with pytest.raises(TypeError, match=rf"method={method!r}.*\['{option}'\].*options of"):
        solve_forward(problem, [1.0, 1.0, 1.0], [1.0, 0.0], method=method, **{option: value})
    assert problem.cache_count("collocation") == 0


def test_solve_forward_options_table_matches_the_solvers():
    # The indirect method seeds its BVP by collocation, so it takes every
    # collocation option; raise_on_failure is common to all.
    assert OPTIONS["collocation"] < OPTIONS["indirect"]
    assert all("raise_on_failure" in opts for opts in OPTIONS.values())
    assert OPTIONS["riccati"] == {"solve_ivp_kwargs", "n_samples", "algorithm",
                                  "raise_on_failure"}
    with pytest.raises(ValueError, match="method must be one of"):
        check_forward_options("shooting", {})


def test_bogus_ipopt_option_is_a_clear_error():
    with pytest.raises(ValueError, match="ipopt_options: No such IPOPT option: bogus_option"):
        solve_forward(double_integrator(), [1.0, 1.0, 1.0], [1.0, 0.0],
                      ipopt_options={"bogus_option": 1})


@pytest.mark.parametrize("method", sorted(invoc.ioc.METHODS))
def test_fit_refuses_an_unknown_option(method):
    problem = double_integrator()
    with pytest.raises(TypeError, match="normalisation"):
        fit(problem, _observation(problem), method=method, normalisation="unit")


@pytest.mark.parametrize("method", ["mombaur", "abbeel", "ratliff"])
def test_bilevel_forward_options_are_checked_before_any_solve(method, monkeypatch):
    import invoc.ioc._bilevel as bilevel

    def no_solve(*args, **kwargs):  # pragma: no cover - reached only on failure
        raise AssertionError("a forward solve ran before the options were checked")
    monkeypatch.setattr(bilevel, "solve_forward", no_solve)
    problem = double_integrator()
    with pytest.raises(TypeError, match=r"method='riccati'.*\['intervals'\]"):
        fit(problem, _observation(problem), method=method,
            forward_options={"method": "riccati", "intervals": 10})


def test_predict_and_evaluate_check_forward_options():
    problem = double_integrator()
    obs = _observation(problem)
    with pytest.raises(TypeError, match=r"\['degree'\]"):
        predict(problem, [1.0, 1.0, 1.0], obs, forward_options={"method": "riccati",
                                                                 "degree": 5})
    with pytest.raises(TypeError, match=r"\['tol'\]"):
        evaluate(problem, [1.0, 1.0, 1.0], [obs], forward_options={"tol": 1e-3})


def _public_callables():
    seen = set()
    for module in (invoc, invoc.forward, invoc.ioc, invoc.metrics, invoc.observe,
                   invoc.systems):
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isclass(obj):
                obj = obj.__init__
            if inspect.isfunction(obj) and obj not in seen:
                seen.add(obj)
                yield f"{module.__name__}.{name}", obj


def test_no_other_public_function_swallows_keywords():
    swallowing = [name for name, fn in _public_callables()
                  if name.rsplit(".", 1)[1] not in FORWARDING
                  and any(p.kind is p.VAR_KEYWORD
                          for p in inspect.signature(fn).parameters.values())]
    assert swallowing == []
