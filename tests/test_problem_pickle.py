"""OptimalControlProblem pickles (for worker processes and Dask clusters).

Reference: the original problem.  A problem unpickled (once or twice) must
compile the same CasADi Functions (their serializations are compared byte
for byte) and give the same fits, exactly, as the problem it came from; the
dynamics and basis here are lambdas and a closure, which the standard pickle
cannot send by themselves.
"""

from __future__ import annotations

import pickle

import casadi as ca
import numpy as np
import pytest

from invoc import OptimalControlProblem, fit, solve_forward
from invoc.observe import sample_trajectory
from invoc.systems import elastica, unicycle

FUNCTIONS = ("f", "phi", "jacobians", "hamiltonian", "pontryagin")


def walker():
    gain = 0.7          # a closure over a local variable

    def dynamics(t, x, u):
        return [x[1], gain * u[0] - 0.1 * ca.sin(x[0])]
    return OptimalControlProblem(
        dynamics, lambda t, x, u: [1, u[0] ** 2, x[1] ** 2], n_states=2, n_inputs=1,
        tf="free", tf_bounds=(0.5, 5.0), terminal=["fixed", "free"],
        input_bounds=([-3.0], [3.0]), state_names=["pos", "vel"], input_names=["acc"],
        basis_names=["time", "effort", "speed"], name="walker")


def roundtrip(problem):
    return pickle.loads(pickle.dumps(problem))


@pytest.mark.parametrize("make", [unicycle, elastica, walker])
def test_unpickled_problem_compiles_the_same_functions(make):
    problem = make()
    problem.label = "kept"                 # an attribute set after construction
    problem.mapped("f", 7)                 # something in the cache (not pickled)
    once = roundtrip(problem)
    twice = roundtrip(once)
    for copy in (once, twice):
        for name in FUNCTIONS:
            assert getattr(copy, name).serialize() == getattr(problem, name).serialize(), name
        assert repr(copy) == repr(problem) and copy.label == "kept"
        assert (copy.state_names, copy.input_names, copy.basis_names) == (
            problem.state_names, problem.input_names, problem.basis_names)
        np.testing.assert_array_equal(copy.input_bounds, problem.input_bounds)
        np.testing.assert_array_equal(copy.terminal_fixed, problem.terminal_fixed)
        assert copy.tf_bounds == problem.tf_bounds and copy.cache_count("mapped") == 0
    # The traced dynamics still extend: with_basis on the copy is the original's.
    extended = once.with_basis(lambda t, x, u: [*once.basis_function(t, x, u), x[0] ** 2])
    reference = problem.with_basis(lambda t, x, u: [*problem.basis_function(t, x, u),
                                                    x[0] ** 2])
    assert extended.jacobians.serialize() == reference.jacobians.serialize()


def test_unpickled_problem_gives_identical_fits():
    problem = unicycle()
    truth = np.array([1.0, 0.6, 0.3, 0.8])
    obs = solve_forward(problem, truth, [1.5, -2.0, 0.7])
    copy = roundtrip(problem)
    a = fit(problem, obs, method="residual")
    b = fit(copy, obs, method="residual")
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.extra["H"], b.extra["H"])
    ranges = np.ptp(np.hstack([obs.x, obs.u]), axis=0)
    samples = sample_trajectory(obs, 0.25, noise_std=1e-2 * ranges, seed=4)
    a = fit(problem, samples, method="eiv")
    b = fit(copy, samples, method="eiv")
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.standard_errors, b.standard_errors)
    assert np.abs(a.weights - truth).max() < 0.2          # a real fit, not a degenerate one
