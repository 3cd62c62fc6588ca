"""SE(3) in the 6-vector form ``xi = (omega, v)`` and a group-preserving integrator.

``q = [[R, p], [0, 1]]``, ``hat(xi) = [[omega^, v], [0, 0]]``; the Lie bracket
is ``[xi1, xi2] = (w1 x w2, w1 x v2 - w2 x v1)`` and ``ad_xi = [[w^, 0], [v^, w^]]``.
Every function takes a leading batch axis: ``xi: (N, 6)``, ``q: (N, 4, 4)``.

The integrator solves ``q' = q hat(xi(s))`` by the sixth-order Magnus
method on three Gauss-Legendre nodes per step (Blanes, Casas and Ros), each
step an exact group element ``exp(Omega)``, and the steps multiplied by a
parallel prefix product (no Python loop over samples): ``q`` stays in SE(3)
to rounding error.

References
----------
S. Blanes, F. Casas, J. Ros, "Improved high order integrators based on the
Magnus expansion", BIT 40(3), 2000.  A. Iserles, H. Munthe-Kaas, S. Norsett,
A. Zanna, "Lie-group methods", Acta Numerica 9, 2000.
"""

from __future__ import annotations

import numpy as np

__all__ = ["hat3", "bracket", "ad", "exp_se3", "log_se3", "magnus6_steps", "prefix_product",
           "GAUSS3"]

#: Gauss-Legendre nodes of the sixth-order Magnus step, on [0, 1].
GAUSS3 = np.array([0.5 - np.sqrt(15.0) / 10.0, 0.5, 0.5 + np.sqrt(15.0) / 10.0])


def hat3(w: np.ndarray) -> np.ndarray:
    """Skew matrices of vectors ``w: (..., 3) -> (..., 3, 3)``."""
    w = np.asarray(w, float)
    z = np.zeros(w.shape[:-1])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1),
                     np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def bracket(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Lie bracket of se(3) 6-vectors, ``(..., 6)``."""
    wa, va, wb, vb = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    return np.concatenate([np.cross(wa, wb), np.cross(wa, vb) - np.cross(wb, va)], -1)


def ad(xi: np.ndarray) -> np.ndarray:
    """``ad_xi`` as 6x6 matrices, ``(..., 6) -> (..., 6, 6)``."""
    W, V = hat3(xi[..., :3]), hat3(xi[..., 3:])
    Z = np.zeros_like(W)
    return np.concatenate([np.concatenate([W, Z], -1), np.concatenate([V, W], -1)], -2)


def _coefficients(theta: np.ndarray):
    """``sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3`` with series near 0."""
    small = theta < 1e-3
    t = np.where(small, 1.0, theta)
    t2 = theta ** 2
    A = np.where(small, 1 - t2 / 6 + t2 ** 2 / 120, np.sin(t) / t)
    B = np.where(small, 0.5 - t2 / 24 + t2 ** 2 / 720, (1 - np.cos(t)) / t ** 2)
    C = np.where(small, 1.0 / 6 - t2 / 120 + t2 ** 2 / 5040, (t - np.sin(t)) / t ** 3)
    return A, B, C


def exp_se3(xi: np.ndarray) -> np.ndarray:
    """Exponential map ``(N, 6) -> (N, 4, 4)`` (Rodrigues' formula and its integral)."""
    xi = np.atleast_2d(np.asarray(xi, float))
    w, v = xi[:, :3], xi[:, 3:]
    theta = np.linalg.norm(w, axis=1)
    A, B, C = _coefficients(theta)
    W = hat3(w)
    W2 = W @ W
    eye = np.eye(3)[None]
    R = eye + A[:, None, None] * W + B[:, None, None] * W2
    V = eye + B[:, None, None] * W + C[:, None, None] * W2
    q = np.zeros((xi.shape[0], 4, 4))
    q[:, :3, :3] = R
    q[:, :3, 3] = np.einsum("nij,nj->ni", V, v)
    q[:, 3, 3] = 1.0
    return q


def log_se3(q: np.ndarray) -> np.ndarray:
    """Logarithm ``(N, 4, 4) -> (N, 6)`` (rotation angle below pi)."""
    from scipy.spatial.transform import Rotation
    q = np.asarray(q, float).reshape(-1, 4, 4)
    w = Rotation.from_matrix(q[:, :3, :3]).as_rotvec()
    theta = np.linalg.norm(w, axis=1)
    A, B, _ = _coefficients(theta)
    small = theta < 1e-3
    t = np.where(small, 1.0, theta)
    # V^{-1} = I - W/2 + (1 - A / (2 B)) / theta^2 W^2
    D = np.where(small, 1.0 / 12 + theta ** 2 / 720, (1 - A / (2 * B)) / t ** 2)
    W = hat3(w)
    Vinv = np.eye(3)[None] - 0.5 * W + D[:, None, None] * (W @ W)
    v = np.einsum("nij,nj->ni", Vinv, q[:, :3, 3])
    return np.concatenate([w, v], 1)


def magnus6_steps(xi_nodes: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Sixth-order Magnus increments ``Omega_k`` from ``xi`` at the Gauss nodes.

    Parameters
    ----------
    xi_nodes : ndarray, shape (N, 3, 6)
        ``xi`` at ``s_k + GAUSS3 * h_k`` for each step k.
    h : ndarray, shape (N,)
        Step lengths.

    Returns
    -------
    ndarray, shape (N, 6)
    """
    # The classical formula is for Y' = A(s) Y; q' = q A is Y = q^{-1} with
    # Y' = -A Y, so Omega_q = -Omega(-A) (the single brackets change sign).
    A1, A2, A3 = (-h[:, None] * xi_nodes[:, j] for j in range(3))
    a1 = A2
    a2 = np.sqrt(15.0) / 3.0 * (A3 - A1)
    a3 = 10.0 / 3.0 * (A3 - 2.0 * A2 + A1)
    C1 = bracket(a1, a2)
    C2 = -bracket(a1, 2.0 * a3 + C1) / 60.0
    return -(a1 + a3 / 12.0 + bracket(-20.0 * a1 - a3 + C1, a2 + C2) / 240.0)


def prefix_product(E: np.ndarray) -> np.ndarray:
    """``q_0 = I, q_{k+1} = q_k E_k``: all N + 1 partial products, ``(N+1, 4, 4)``.

    Hillis-Steele scan: ``log2 N`` batched matrix products.
    """
    N = E.shape[0]
    P = np.concatenate([np.eye(4)[None], E], 0)
    shift = 1
    while shift <= N:
        P = np.concatenate([P[:shift], P[:-shift] @ P[shift:]], 0)
        shift *= 2
    return P
