"""The rod as an inverse optimal control problem, and its ambient-coordinate twin."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ...problem import OptimalControlProblem

__all__ = ["RodProblem", "problem", "ambient_problem", "ambient_trajectory"]


class RodProblem:
    """The Kirchhoff rod of eq. (3.2): basis ``(u1^2, u2^2, u3^2)``, both ends fixed.

    Learned by ``invoc.fit(problem, observations, method=...)`` with the
    methods of :mod:`invoc.systems.rod` (``"residual"``, ``"eiv"``,
    ``"mombaur"``, ``"abbeel"``, ``"ratliff"``): the geometric (SE(3))
    versions of the chapter-2 methods, forward problems solved by shooting.

    Attributes
    ----------
    n_basis : int
        3.
    basis_names : tuple of str
    steps : int
        Magnus steps of the forward integrations.
    ioc_methods : dict
        ``method -> "module:function"``, read by :func:`invoc.fit`.
    ioc_profilers : dict
        ``method -> "module:function"`` building the profile re-fits of
        :func:`invoc.ioc.profile_intervals`.
    """

    n_basis = 3
    basis_names = ("u1^2", "u2^2", "u3^2")
    name = "kirchhoff_rod"
    terminal = "fixed"
    ioc_methods = {
        "residual": "invoc.systems.rod._ioc:fit_residual",
        "eiv": "invoc.systems.rod._eiv:fit_eiv",
        "mombaur": "invoc.systems.rod._prior:fit_mombaur",
        "abbeel": "invoc.systems.rod._prior:fit_abbeel",
        "ratliff": "invoc.systems.rod._prior:fit_ratliff",
    }
    ioc_profilers = {"eiv": "invoc.systems.rod._eiv:eiv_profiler"}

    def __init__(self, steps: int | None = None):
        from ._shape import DEFAULT_STEPS
        self.steps = DEFAULT_STEPS if steps is None else int(steps)
        if self.steps < 10:
            raise ValueError(f"steps must be an integer >= 10, got {steps!r}")

    def check_weights(self, weights, arg: str = "weights") -> np.ndarray:
        c = np.asarray(weights, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"{arg} must be three finite stiffnesses, got {weights!r}")
        return c

    def feature_vector(self, obs) -> np.ndarray:
        """``integral (u1^2, u2^2, u3^2) ds`` of an observation or shape (trapezoid)."""
        return np.trapezoid(np.asarray(obs.u) ** 2, np.asarray(obs.s), axis=0)

    def ambient(self) -> OptimalControlProblem:
        """The same problem in the 12 ambient coordinates ``(R (row-major), p)``; see
        :func:`ambient_problem`."""
        return ambient_problem()

    def __repr__(self) -> str:
        return f"RodProblem(steps={self.steps})"


def problem(steps: int | None = None) -> RodProblem:
    """The Kirchhoff elastic rod of chapter 3 (eq. 3.2), unit length, ``q(0) = I``."""
    return RodProblem(steps)


def ambient_problem() -> OptimalControlProblem:
    """The rod as a generic :class:`~invoc.OptimalControlProblem` with a 12-entry state.

    State ``x = (R11, R12, ..., R33, p1, p2, p3)``, input ``u``, dynamics
    ``R' = R hat(u)``, ``p' = R e1``, basis ``(u1^2, u2^2, u3^2) / 2``, fixed
    final state, ``s in [0, 1]``.  The slow, obviously correct twin of the
    geometric methods (its costate has six directions, the gradients of the
    invariants ``R^T R``, that the necessary conditions leave free).
    """
    def dynamics(t, x, u):
        R = ca.reshape(x[:9], 3, 3).T           # row-major
        W = ca.vertcat(ca.horzcat(0, -u[2], u[1]), ca.horzcat(u[2], 0, -u[0]),
                       ca.horzcat(-u[1], u[0], 0))
        dR = ca.mtimes(R, W)
        return ca.vertcat(ca.reshape(dR.T, 9, 1), R[:, 0])

    return OptimalControlProblem(
        dynamics=dynamics, basis=lambda t, x, u: [0.5 * u[0] ** 2, 0.5 * u[1] ** 2,
                                                  0.5 * u[2] ** 2],
        n_states=12, n_inputs=3, tf=1.0, terminal="fixed",
        state_names=[f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)] + ["p1", "p2", "p3"],
        input_names=["u1", "u2", "u3"], basis_names=["u1^2/2", "u2^2/2", "u3^2/2"],
        name="kirchhoff_rod_ambient")


def ambient_trajectory(obs):
    """A rod observation or shape as a :class:`~invoc.Trajectory` of :func:`ambient_problem`."""
    from ...trajectory import Trajectory
    x = np.hstack([np.asarray(obs.R).reshape(-1, 9), np.asarray(obs.p)])
    return Trajectory(obs.s, x, obs.u)
