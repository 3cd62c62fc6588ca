"""Perturbed systems of sections 2.3.1 and 2.4.3.

* :func:`fourier_perturbation_basis` and :func:`with_perturbed_cost`: the
  true cost ``c^T phi + d^T rho`` of eq. (2.38) with the multivariate
  Fourier basis of eq. (2.39) on ``z = [x; u]``.  Each ``a^i`` has a single
  nonzero element (a frequency 1..``max_frequency`` on one component of z),
  so ``rho = [1, 1 + cos(2 pi a z_j), 1 + sin(2 pi a z_j), ...]`` with
  ``1 + 2 (n + m) max_frequency`` terms, each in [0, 2] (the text's [0, 1]
  is a misprint).
* For the elastica the text perturbs "by including higher order terms" of
  its own Fourier basis: :func:`elastica_higher_order_terms`.
* Section 2.4.3's inaccurate elastica is a longer rod: the true rod has
  length ``1 + eps`` (:func:`invoc.systems.elastica` with ``length=1 + eps``,
  horizon ``tf = 1 + eps``, the stiffness profile along the physical arc
  length), held between the nominal rod's boundary conditions, and observed
  as the nominal model sees it, by normalized arc length on [0, 1]
  (:func:`rescale_arc_length`).  A speed factor ``1 + eps`` on the unit
  horizon would be the same shape only if the stiffness profile stretched
  with the rod; it then satisfies the unit rod's necessary conditions with
  scaled costates, so the residual method would not see the perturbation.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..problem import OptimalControlProblem
from ..trajectory import Trajectory

__all__ = ["fourier_perturbation_basis", "elastica_higher_order_terms", "with_perturbed_cost",
           "random_perturbation", "rescale_arc_length"]


def fourier_perturbation_basis(n: int, m: int, max_frequency: int = 2):
    """``rho(t, x, u)`` of eq. (2.39) and its size ``l``."""
    def rho(t, x, u):
        z = ca.vertcat(x, u)
        out = [1.0 + 0 * t]
        for j in range(n + m):
            for a in range(1, max_frequency + 1):
                out += [1 + ca.cos(2 * np.pi * a * z[j]), 1 + ca.sin(2 * np.pi * a * z[j])]
        return out
    return rho, 1 + 2 * (n + m) * max_frequency


def elastica_higher_order_terms(k: int = 5, extra: int = 2):
    """The terms of the Fourier basis (2.50) beyond order ``(k-1)/2``, times ``u^2``."""
    h = (k - 1) // 2

    def rho(t, x, u):
        out = []
        for j in range(h + 1, h + extra + 1):
            out += [(1 + ca.sin(2 * np.pi * j * t)) * u[0] ** 2,
                    (1 + ca.cos(2 * np.pi * j * t)) * u[0] ** 2]
        return out
    return rho, 2 * extra


def with_perturbed_cost(problem: OptimalControlProblem, rho) -> OptimalControlProblem:
    """A copy of ``problem`` whose basis is ``[phi; rho]`` (weights ``[c; d]``)."""
    def basis(t, x, u):
        return [*problem.basis_function(t, x, u), *_as_list(rho(t, x, u))]
    return problem.with_basis(basis, name=f"{problem.name}+perturbation")


def _as_list(expr):
    if isinstance(expr, (list, tuple)):
        return list(expr)
    return [expr[i] for i in range(expr.shape[0])]


def random_perturbation(rng: np.random.Generator, size: int, magnitude: float) -> np.ndarray:
    """Perturbation weights ``d`` with a uniformly random direction and ``||d|| = magnitude``."""
    d = rng.normal(size=size)
    return magnitude * d / np.linalg.norm(d)


def rescale_arc_length(traj: Trajectory, length: float) -> Trajectory:
    """A rod's shape reparametrized by arc length on ``[0, length]``.

    ``traj`` is a planar rod's state ``(x1, x2, x3)`` and curvature ``u`` on
    ``[0, L]``; the result is the same curve on ``[0, length]``:
    ``x(s) = X(s L / length)`` and ``u(s) = (L / length) U(s L / length)``,
    so that ``dx3/ds = u`` still holds (``dx1/ds, dx2/ds`` become
    ``(L / length) [cos x3, sin x3]``).  ``length=1`` gives the observation
    of a rod of length L in normalized arc length, as the nominal unit-rod
    model sees it; the costate is dropped (it belongs to the other model).

    Parameters
    ----------
    traj : Trajectory
        Starting at arc length 0, with ``x3`` the tangent angle and ``u``
        its derivative (:func:`invoc.systems.elastica`).
    length : float
        The new horizon, positive.

    Returns
    -------
    Trajectory
        Sampled at ``traj``'s own nodes and their midpoints, mapped.
    """
    length = float(length)
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"length must be positive and finite, got {length}")
    if traj.n_states != 3 or traj.n_inputs != 1:
        raise ValueError(f"traj must be a planar rod (3 states, 1 input), got "
                         f"n={traj.n_states}, m={traj.n_inputs}")
    if traj.t[0] != 0.0:
        raise ValueError(f"traj must start at arc length 0, got {traj.t[0]}")
    scale = traj.t[-1] / length
    mids = 0.5 * (traj.t[1:] + traj.t[:-1])
    t = np.sort(np.concatenate([traj.t, mids]))
    return Trajectory(t / scale, traj.state_at(t), scale * traj.input_at(t))
