"""The four example systems of chapter 2 (section 2.3.2)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..problem import OptimalControlProblem

__all__ = ["double_integrator", "linear_quadratic", "unicycle", "elastica",
           "elastica_fourier_basis"]


def _quadratic_basis(n: int, m: int):
    """Basis ``[x_1^2 .. x_n^2, u_1^2 .. u_m^2]``: weights are diag(Q), diag(R)."""
    def basis(t, x, u):
        return [x[i] ** 2 for i in range(n)] + [u[j] ** 2 for j in range(m)]
    names = [f"x{i + 1}^2" for i in range(n)] + [f"u{j + 1}^2" for j in range(m)]
    return basis, names


def linear_quadratic(A, B, tf: float = 10.0, *, terminal: str = "free") -> OptimalControlProblem:
    """Linear dynamics ``xdot = A x + B u`` with the diagonal quadratic basis (eq. 2.40).

    The weights are ``[diag(Q), diag(R)]``, so ``k = n + m``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be square, got shape {A.shape}")
    if B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise ValueError(f"B must have {A.shape[0]} rows, got shape {B.shape}")
    n, m = B.shape
    Ad, Bd = ca.DM(A), ca.DM(B)
    basis, names = _quadratic_basis(n, m)
    return OptimalControlProblem(
        dynamics=lambda t, x, u: ca.mtimes(Ad, x) + ca.mtimes(Bd, u),
        basis=basis, n_states=n, n_inputs=m, tf=tf, terminal=terminal,
        basis_names=names, name=f"lqr{n}x{m}")


def double_integrator(tf: float = 10.0) -> OptimalControlProblem:
    """The two-dimensional walk-through of eqs. (2.41)-(2.42), free endpoint."""
    problem = linear_quadratic([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], tf)
    problem.name = "double_integrator"
    return problem


def unicycle(tf: float = 10.0, *, speed: float = 1.0) -> OptimalControlProblem:
    """Quadratic regulation of the kinematic unicycle (eq. 2.48), free endpoint.

    ``xdot = [s cos x3, s sin x3, u]`` with speed ``s`` (1 nominally; section
    2.4.3 perturbs it), basis ``[x1^2, x2^2, x3^2, u^2]``.
    """
    s = float(speed)
    basis, names = _quadratic_basis(3, 1)
    return OptimalControlProblem(
        dynamics=lambda t, x, u: [s * ca.cos(x[2]), s * ca.sin(x[2]), u[0]],
        basis=basis, n_states=3, n_inputs=1, tf=tf, terminal="free",
        state_names=["x1", "x2", "x3"], input_names=["u1"], basis_names=names,
        name="unicycle")


def elastica_fourier_basis(k: int = 5):
    """The Fourier basis ``sigma(t)`` of eq. (2.50) for ``k`` odd, on [0, 1].

    ``[1, 1 + sin 2 pi t, ..., 1 + sin (k-1)/2 2 pi t, 1 + cos 2 pi t, ...]``;
    each term lies in [0, 2].
    """
    if k < 1 or k % 2 == 0:
        raise ValueError(f"k must be a positive odd integer, got {k}")
    h = (k - 1) // 2

    def sigma(t):
        return ([1.0 + 0 * t] + [1 + ca.sin(2 * np.pi * j * t) for j in range(1, h + 1)]
                + [1 + ca.cos(2 * np.pi * j * t) for j in range(1, h + 1)])
    names = (["1"] + [f"1+sin({2 * j}pi t)" for j in range(1, h + 1)]
             + [f"1+cos({2 * j}pi t)" for j in range(1, h + 1)])
    return sigma, names


def elastica(k: int = 5, *, length: float = 1.0) -> OptimalControlProblem:
    """The planar elastica of eq. (2.49): fixed endpoint, cost ``c^T sigma(t) u^2``.

    State ``(x1, x2)`` position and ``x3`` tangent angle, input ``u`` the
    curvature ``dx3/dt``, along the arc length ``t in [0, L]`` with the
    Fourier ``sigma`` of eq. (2.50).  ``length`` L is the rod's physical
    length: the horizon is ``tf = L`` with ``xdot = [cos x3, sin x3, u]``,
    and the stiffness profile ``c^T sigma(t)`` stays attached to the arc
    length (period 1), so a longer rod is more rod, not the unit rod
    traversed faster.  The nominal rod has unit length; section 2.4.3
    perturbs it to ``1 + eps``
    (:func:`invoc.systems.perturbations.normalized_arc_length` turns its
    shape into an observation of the nominal model, which cannot reproduce
    it exactly).
    """
    sigma, names = elastica_fourier_basis(k)
    L = float(length)
    if not (np.isfinite(L) and L > 0):
        raise ValueError(f"length must be positive and finite, got {length}")
    return OptimalControlProblem(
        dynamics=lambda t, x, u: [ca.cos(x[2]), ca.sin(x[2]), u[0]],
        basis=lambda t, x, u: [s * u[0] ** 2 for s in sigma(t)],
        n_states=3, n_inputs=1, tf=L, terminal="fixed",
        state_names=["x1", "x2", "x3"], input_names=["u1"],
        basis_names=[f"({nm}) u^2" for nm in names], name="elastica")
