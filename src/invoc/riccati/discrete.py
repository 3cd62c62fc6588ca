"""The discrete-time Riccati recursion of appendix B.1 (eqs. B.2-B.11)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validate import check_int
from .coefficients import as_array

__all__ = ["DiscreteRiccatiSolution", "solve_discrete_riccati"]


# ---------------------------------------------------------------------------
# Discrete time
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class DiscreteRiccatiSolution:
    """Solution of the discrete generalized LQR problem (B.2).

    Attributes
    ----------
    P : ndarray (N+1, n, n)
    d : ndarray (N+1, n)
    c : ndarray (N+1,)
        Value function ``V_k(z) = z^T P_k z + 2 d_k^T z + c_k``; ``P_N = 0``,
        ``d_N = 0``, ``c_N = 0``.
    K : ndarray (N, m, n)
    kff : ndarray (N, m)
        Optimal input ``v_k = K_k z_k + kff_k``.
    A : ndarray (N, n, n)
    B : ndarray (N, n, m)
        The dynamics, kept for :meth:`simulate`.
    """

    P: np.ndarray
    d: np.ndarray
    c: np.ndarray
    K: np.ndarray
    kff: np.ndarray
    A: np.ndarray = field(repr=False)
    B: np.ndarray = field(repr=False)

    @property
    def N(self) -> int:
        return self.K.shape[0]

    def value(self, z0) -> float:
        """Optimal cost from ``z_0 = z0``: ``z0^T P_0 z0 + 2 d_0^T z0 + c_0``."""
        z0 = as_array(z0, (self.P.shape[1],), "z0")
        return float(z0 @ self.P[0] @ z0 + 2.0 * self.d[0] @ z0 + self.c[0])

    def simulate(self, z0) -> tuple[np.ndarray, np.ndarray]:
        """The optimal trajectory from ``z0``: ``z: (N+1, n)``, ``v: (N, m)``."""
        n = self.P.shape[1]
        z = np.empty((self.N + 1, n))
        v = np.empty((self.N, self.K.shape[1]))
        z[0] = as_array(z0, (n,), "z0")
        for k in range(self.N):  # the recursion itself: sequential by nature
            v[k] = self.K[k] @ z[k] + self.kff[k]
            z[k + 1] = self.A[k] @ z[k] + self.B[k] @ v[k]
        return z, v


def _stage_arrays(arrays: dict[str, Any], N: int | None):
    """Broadcast constant / time-varying stage arrays to a common leading N."""
    base_ndim = {"A": 2, "B": 2, "F": 2, "G": 2, "h": 1}
    lengths = {}
    arrs = {}
    for name, a in arrays.items():
        a = np.asarray(a, dtype=float)
        if a.ndim == base_ndim[name] + 1:
            lengths[name] = a.shape[0]
        elif a.ndim != base_ndim[name]:
            raise ValueError(f"{name} must have {base_ndim[name]} dimensions (constant) or "
                             f"{base_ndim[name] + 1} (leading axis N), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite")
        arrs[name] = a
    if N is not None:
        lengths = {**lengths, "N": check_int(N, "N", 1)}
    if not lengths:
        raise ValueError("N is required when A, B, F, G and h are all constant")
    if len(set(lengths.values())) != 1:
        raise ValueError(f"inconsistent horizon lengths: {lengths}")
    NN = next(iter(lengths.values()))
    for name, a in arrs.items():
        if a.ndim == base_ndim[name]:
            arrs[name] = np.broadcast_to(a, (NN,) + a.shape)
    return arrs, NN


def solve_discrete_riccati(A, B, F, G, h=None, *, N: int | None = None) -> DiscreteRiccatiSolution:
    """Solve ``min sum_{k<N} ||F_k z_k + G_k v_k + h_k||^2`` s.t. ``z_{k+1} = A_k z_k + B_k v_k``.

    Dynamic programming backward from ``P_N = 0, d_N = 0, c_N = 0``
    (appendix B.1, eqs. B.2-B.11).

    Parameters
    ----------
    A : array_like (N, n, n) or (n, n)
        Time-varying (leading axis N) or constant.
    B : array_like (N, n, m) or (n, m)
    F : array_like (N, p, n) or (p, n)
    G : array_like (N, p, m) or (p, m)
    h : array_like (N, p) or (p,), optional
        Default 0.
    N : int, optional
        Horizon; required when every array is constant, else checked.

    Returns
    -------
    DiscreteRiccatiSolution
        ``P (N+1, n, n), d (N+1, n), c (N+1,), K (N, m, n), kff (N, m)``
        and :meth:`~DiscreteRiccatiSolution.simulate`.

    Raises
    ------
    ValueError
        Bad shapes, inconsistent N, or ``G_k^T G_k + B_k^T P_{k+1} B_k`` not
        positive definite at some stage (named).

    Notes
    -----
    With ``Ruu = G^T G + B^T P' B``, ``Sxu = F^T G + A^T P' B``,
    ``ru = G^T h + B^T d'`` (primes: stage k+1):

    ``K = -Ruu^{-1} Sxu^T``, ``kff = -Ruu^{-1} ru`` (eq. B.8),

    ``P = F^T F + A^T P' A + Sxu K``,
    ``d = F^T h + A^T d' + Sxu kff``,
    ``c = h^T h + c' + ru^T kff``.

    Expanded, ``P = (F + G K)^T (F + G K) + (A + B K)^T P' (A + B K)``,
    ``d = (F + G K)^T (G kff + h) + (A + B K)^T (P' B kff + d')`` and
    ``c = ||G kff + h||^2 + kff^T B^T P' B kff + 2 d'^T B kff + c'``.
    Eqs. (B.9)-(B.11) as printed differ from this derivation (checked here
    against a dense least-squares solution): in (B.9) the cross terms are
    ``F^T G K + K^T G^T F`` and ``A^T P' B K + K^T B^T P' A``, not
    ``2 F^T G K`` and ``2 A^T B K`` (not symmetric, and ``P'`` is missing); in
    (B.10) the term ``A^T B q`` should be ``A^T P' B q`` and the terms
    ``A^T d' + K^T B^T d'`` are missing; in (B.11) the term ``2 d'^T B q``
    is missing.

    Examples
    --------
    >>> sol = solve_discrete_riccati([[1.0]], [[1.0]], [[1.0], [0.0]], [[0.0], [1.0]], N=3)
    >>> sol.P.shape, sol.K.shape
    ((4, 1, 1), (3, 1, 1))
    """
    raw = {"A": A, "B": B, "F": F, "G": G}
    if h is not None:
        raw["h"] = h
    arrs, N = _stage_arrays(raw, N)
    A_, B_, F_, G_ = arrs["A"], arrs["B"], arrs["F"], arrs["G"]
    n = A_.shape[1]
    if A_.shape[1:] != (n, n):
        raise ValueError(f"A must be square, got stage shape {A_.shape[1:]}")
    if B_.shape[1] != n:
        raise ValueError(f"B must have n={n} rows, got stage shape {B_.shape[1:]}")
    m = B_.shape[2]
    if F_.shape[2] != n:
        raise ValueError(f"F must have n={n} columns, got stage shape {F_.shape[1:]}")
    p = F_.shape[1]
    if G_.shape[1:] != (p, m):
        raise ValueError(f"G must have stage shape ({p}, {m}), got {G_.shape[1:]}")
    h_ = arrs.get("h")
    if h_ is None:
        h_ = np.zeros((N, p))
    elif h_.shape[1:] != (p,):
        raise ValueError(f"h must have stage shape ({p},), got {h_.shape[1:]}")

    P = np.zeros((N + 1, n, n))
    d = np.zeros((N + 1, n))
    c = np.zeros(N + 1)
    K = np.empty((N, m, n))
    kff = np.empty((N, m))
    for k in range(N - 1, -1, -1):  # dynamic programming: sequential by nature
        Ak, Bk, Fk, Gk, hk = A_[k], B_[k], F_[k], G_[k], h_[k]
        Pn, dn = P[k + 1], d[k + 1]
        PB = Pn @ Bk
        Ruu = Gk.T @ Gk + Bk.T @ PB
        Sxu = Fk.T @ Gk + Ak.T @ PB
        ru = Gk.T @ hk + Bk.T @ dn
        try:
            L = np.linalg.cholesky(0.5 * (Ruu + Ruu.T))
        except np.linalg.LinAlgError:
            raise ValueError(f"G^T G + B^T P B is not positive definite at stage k={k} "
                             "(eq. B.24)") from None
        sol = np.linalg.solve(L.T, np.linalg.solve(L, np.column_stack([Sxu.T, ru])))
        K[k], kff[k] = -sol[:, :n], -sol[:, n]
        Pk = Fk.T @ Fk + Ak.T @ Pn @ Ak + Sxu @ K[k]
        P[k] = 0.5 * (Pk + Pk.T)
        d[k] = Fk.T @ hk + Ak.T @ dn + Sxu @ kff[k]
        c[k] = hk @ hk + c[k + 1] + ru @ kff[k]
    return DiscreteRiccatiSolution(P=P, d=d, c=c, K=K, kff=kff, A=np.asarray(A_),
                                   B=np.asarray(B_))
