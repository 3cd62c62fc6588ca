"""Test helpers for the bi-level IOC methods.

Exact free-endpoint LQR solutions in plain NumPy/SciPy (the tests' reference
observations), the walk-through of eqs. (2.41)-(2.44), and a counting
stand-in for the forward solver.

For ``xdot = A x + B u`` and cost ``integral x^T Q x + u^T R u dt`` with
``x(tf)`` free, the optimal input is ``u = -R^{-1} B^T P(t) x`` where ``P``
solves the Riccati differential equation
``-Pdot = A^T P + P A - P B R^{-1} B^T P + Q``, ``P(tf) = 0``.  Both the
Riccati equation and the closed loop are integrated by DOP853 at
``rtol = atol = 1e-12`` and sampled densely, so the resulting observation is
independent of invoc's forward solvers and accurate to about 1e-10.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from invoc import ForwardSolveError, Trajectory
from invoc.ioc import _bilevel
from invoc.systems import lqr_trial


def lqr_observation(A, B, weights, x0, tf=10.0, samples=501) -> Trajectory:
    """The optimal trajectory for diagonal weights ``[diag Q, diag R]``."""
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, m = B.shape
    w = np.asarray(weights, float)
    Q, R = np.diag(w[:n]), np.diag(w[n:])
    Rinv = np.linalg.inv(R)

    def riccati(t, p):
        P = p.reshape(n, n)
        dP = -(A.T @ P + P @ A - P @ B @ Rinv @ B.T @ P + Q)
        return dP.ravel()

    ric = solve_ivp(riccati, (tf, 0.0), np.zeros(n * n), method="DOP853",
                    rtol=1e-12, atol=1e-12, dense_output=True)
    assert ric.success, ric.message

    def gain(t):
        return Rinv @ B.T @ ric.sol(t).reshape(n, n)

    def closed_loop(t, x):
        return (A - B @ gain(t)) @ x

    t = np.linspace(0.0, tf, samples)
    sim = solve_ivp(closed_loop, (0.0, tf), np.asarray(x0, float), method="DOP853",
                    rtol=1e-12, atol=1e-12, t_eval=t)
    assert sim.success, sim.message
    x = sim.y.T
    u = np.array([-gain(ti) @ xi for ti, xi in zip(t, x)])
    return Trajectory(t, x, u)


def random_lqr(rng, n=5, m=3):
    """A stable controllable random instance of eq. (2.40): ``invoc.systems.lqr_trial``."""
    trial = lqr_trial(rng, n, m)
    return trial.extra["A"], trial.extra["B"], trial.weights, trial.x0


def walkthrough():
    """The double integrator of eqs. (2.41)-(2.44) with three cost functions.

    Figure 2.4's cost functions are not legible in the text; these three share
    the initial state and reach different final states, as there.
    """
    A = [[0.0, 1.0], [0.0, 0.0]]
    B = [[0.0], [1.0]]
    x0 = np.array([-2.0, 1.0])
    costs = [np.array([1.0, 0.5, 0.5]), np.array([1.0, 2.0, 0.25]),
             np.array([1.0, 0.2, 2.0])]
    return A, B, x0, costs


class CountingSolver:
    """Stands in for ``solve_forward`` inside invoc.ioc._bilevel: counts the calls.

    ``fail_on`` holds call numbers (1-based) that raise ForwardSolveError
    instead of solving, to force failures; ``fail_if`` is a predicate on the
    weights that does the same.
    """

    def __init__(self, real, fail_on=(), fail_if=None):
        self.real = real
        self.fail_on = set(fail_on)
        self.fail_if = fail_if
        self.calls = 0
        self.failed = 0
        self.weights = []

    def __call__(self, problem, weights, *args, **kwargs):
        self.calls += 1
        self.weights.append(np.array(weights, float))
        if self.calls in self.fail_on or (self.fail_if is not None and self.fail_if(weights)):
            self.failed += 1
            raise ForwardSolveError("forced failure", status="Forced_Failure",
                                    method="test")
        return self.real(problem, weights, *args, **kwargs)


def install_counter(monkeypatch, **kwargs) -> CountingSolver:
    """Replace the forward solve the bi-level methods call by a CountingSolver."""
    counter = CountingSolver(_bilevel.solve_forward, **kwargs)
    monkeypatch.setattr(_bilevel, "solve_forward", counter)
    return counter


def walkthrough_case():
    """The walk-through problem, its three exact observations and their costs."""
    from invoc.systems import double_integrator
    A, B, x0, costs = walkthrough()
    return double_integrator(), [lqr_observation(A, B, c, x0) for c in costs], costs


def fit_each_counted(problem, observations, method: str, **options):
    """One fit per observation, each with its forward solves counted: [(result, calls)]."""
    import pytest

    from invoc import fit
    fits = []
    with pytest.MonkeyPatch.context() as mp:
        for obs in observations:
            counter = install_counter(mp)
            fits.append((fit(problem, obs, method=method, **options), counter.calls))
    return fits
