"""The dissertation's solver of the residual problem (solver ``"riccati"``).

Eq. (2.34)-(2.36): with ``z = [c; p]`` and ``v = pdot``, the residual
``F(t) z + G v`` with ``F = [Abar, Bbar]``, ``G = Cbar = [I; 0]`` and the
dynamics ``zdot = A z + B v``, ``A = 0``, ``B = [0; I]`` form the generalized
LQR problem of appendix B, solved by integrating its Riccati differential
equation (:func:`invoc.riccati.solve_riccati_fgh`) for each observation
on its own (the block structure of eqs. 2.52-2.55: the observations share
only ``c``, so their Riccati equations decouple and the pooled value is the
sum of theirs).

Fixed terminal state (``p(t_f)`` free, the dissertation's setting): the
Riccati equation runs backward from ``P(t_f) = 0`` and the value of an
initial ``z_0 = [c; p_0]`` is ``z_0^T P(t_0) z_0``; minimizing over ``p_0``
(a Schur complement) leaves ``c^T H_i c`` with

.. math::

    H_i = P_{cc} - P_{cp} P_{pp}^{-1} P_{pc}  \\quad \\text{at } t_0.

Transversality ``p(t_f) = 0`` is a condition at the *end*, which the
cost-to-go of (2.36) cannot impose exactly.  The same problem is then solved
in reversed time ``s = t_0 + t_f - t`` (``F(s) = F(t_0 + t_f - s)``,
``G -> -G`` because ``dp/ds = -dp/dt``): its value function is the cost
*to come* to ``z(t_f)``, and ``H_i`` is its ``c, c`` block, ``p(t_f) = 0``
leaving nothing to eliminate.  When only some components have
``p_i(t_f) = 0`` (a per-component terminal condition), the others are
eliminated from that value by the same Schur complement.

The costate for given weights follows the closed loop ``v = K z``: with
``p = M c``, ``M`` solves the linear matrix ODE ``M' = K_c + K_p M`` from
``M(t_0) = -P_{pp}^{-1} P_{pc}`` (forward) or ``M = 0`` at ``t_f``
(reversed).

Every right-hand side evaluation of the Riccati equation evaluates the
observation's interpolants and the problem's Jacobians at one time, so this
solver is far slower than the direct transcription; it is kept as the
dissertation's method and as an independent check of the direct solver.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import make_interp_spline

from ..riccati import solve_riccati_fgh
from ._residual_blocks import BlockEvaluator
from .normalize import factor_of

__all__ = ["RiccatiReduction", "reduce_riccati", "DEFAULT_RESIDUAL_IVP_OPTIONS"]

#: solve_ivp options of the residual Riccati equation unless overridden with
#: ``solve_ivp_kwargs=``.  The weights come out of a Schur complement of
#: ``P(t0)`` (or of a block of it) that nearly vanishes for exact data, so
#: they lose digits to the integration error: on random 5x3 LQR instances
#: rtol 1e-10 left differences up to 2e-8 from the direct solver, 1e-11 up to
#: 3e-9, 1e-12 below 5e-10, at about 1.7 times the right-hand side
#: evaluations of 1e-10.
DEFAULT_RESIDUAL_IVP_OPTIONS = {"method": "DOP853", "rtol": 1e-12, "atol": 1e-14}


@dataclass
class RiccatiReduction:
    """The reduced form of one observation from its Riccati solution.

    Attributes
    ----------
    R : ndarray, shape (k, k)
        Factor of ``H_i = R^T R`` (from the eigen-decomposition of the
        Riccati solution's ``H_i``, rounding-level negative eigenvalues
        clipped to zero).
    costate_map : ndarray, shape (N, n, k) or None
        ``p(t_j) = costate_map[j] @ c`` at the observation's sample times.
    t : ndarray, shape (N,)
        Those sample times.
    stats : dict
        Integrator figures (method, right-hand side evaluations, steps, time).
    """

    R: np.ndarray
    costate_map: np.ndarray | None
    t: np.ndarray
    stats: dict = field(default_factory=dict)

    @property
    def H(self) -> np.ndarray:
        """``H_i = R^T R``, shape (k, k)."""
        return self.R.T @ self.R

    def costate_interpolant(self, weights: np.ndarray):
        """Cubic spline through the costate samples for ``weights`` (axis 0 = time)."""
        P = self.costate_map @ weights
        return make_interp_spline(self.t, P, k=min(3, self.t.shape[0] - 1), axis=0)


def reduce_riccati(evaluator: BlockEvaluator, obs, transversality: bool,
                   hamiltonian_weight: float | None, solve_ivp_kwargs: dict | None,
                   costates: bool) -> RiccatiReduction:
    """Eliminate one observation's costate by the Riccati equation of (2.36).

    Parameters
    ----------
    evaluator : BlockEvaluator
    obs : Trajectory
    transversality : bool or ndarray of bool, shape (n,)
        Impose ``p(t_f) = 0`` (reversed-time solve), or ``p_i(t_f) = 0``
        where the mask is True.
    hamiltonian_weight : float or None
        Weight of the free-final-time row ``H = phi^T c + f^T p``; None: no row.
    solve_ivp_kwargs : dict or None
        On top of :data:`DEFAULT_RESIDUAL_IVP_OPTIONS`.
    costates : bool
        Also integrate the costate map ``M(t)``.

    Raises
    ------
    invoc.errors.ForwardSolveError
        The Riccati integration failed (raised by ``solve_riccati_fgh``).
    numpy.linalg.LinAlgError
        ``P_pp(t_0)`` is singular (the costate is not determined).
    """
    n, m, k = evaluator.n, evaluator.m, evaluator.k
    nz = k + n
    t0, tf = obs.t0, obs.tf
    rows = n + m + (1 if hamiltonian_weight is not None else 0)
    eta = 0.0 if hamiltonian_weight is None else float(hamiltonian_weight)
    mask = np.broadcast_to(np.asarray(transversality, bool), (n,))
    reverse = bool(mask.any())
    xi, ui = obs.state_at, obs.input_at
    Fbuf = np.zeros((rows, nz))

    def F(s):
        t = (t0 + tf - s) if reverse else s
        abar, bbar, phi, f = evaluator.at(t, xi(t), ui(t))
        Fbuf[: n + m, :k] = abar
        Fbuf[: n + m, k:] = bbar
        if rows > n + m:
            Fbuf[-1, :k] = eta * phi
            Fbuf[-1, k:] = eta * f
        return Fbuf.copy()

    G = np.zeros((rows, n))
    G[:n] = np.eye(n)
    if reverse:
        G = -G
    A = np.zeros((nz, nz))
    B = np.zeros((nz, n))
    B[k:] = np.eye(n)
    opts = dict(DEFAULT_RESIDUAL_IVP_OPTIONS)
    opts.update(solve_ivp_kwargs or {})
    start = time.perf_counter()
    sol = solve_riccati_fgh((t0, tf), A, B, F, G, solve_ivp_kwargs=opts)
    P0 = sol.P(t0)
    # The costate components to eliminate: all of them at t0 (forward), or
    # at tf (reversed) those without p_i(tf) = 0.
    q = np.flatnonzero(~mask) if reverse else np.arange(n)
    Pcc, Pcp, Ppp = P0[:k, :k], P0[:k, k + q], P0[np.ix_(k + q, k + q)]
    M0 = np.zeros((n, k))
    if q.size == 0:
        H = Pcc.copy()
    else:
        Lp = np.linalg.cholesky(0.5 * (Ppp + Ppp.T))
        W = np.linalg.solve(Lp, Pcp.T)                   # Lp^{-1} P_pc
        H = Pcc - W.T @ W
        M0[q] = -np.linalg.solve(Lp.T, W)                # -P_pp^{-1} P_pc
    H = 0.5 * (H + H.T)
    stats = {"method": sol.method, "nfev": sol.nfev, "n_steps": sol.n_steps,
             "riccati_time": sol.wall_time, "reversed": reverse}

    cmap = None
    if costates:
        s_samples = (t0 + tf - obs.t[::-1]) if reverse else obs.t

        def rhs(s, y):
            K = sol.K(s)                                  # (n, nz): v = K z
            Mm = y.reshape(n, k)
            return (K[:, :k] + K[:, k:] @ Mm).ravel()

        ivp = {kk: v for kk, v in opts.items() if kk in ("method", "rtol", "atol")}
        res = solve_ivp(rhs, (t0, tf), M0.ravel(), t_eval=np.clip(s_samples, t0, tf), **ivp)
        if not res.success:
            from ..errors import IOCSolveError
            raise IOCSolveError(f"costate integration failed: {res.message}")
        Ms = res.y.T.reshape(-1, n, k)
        cmap = Ms[::-1].copy() if reverse else Ms
        stats["costate_nfev"] = int(res.nfev)
    stats["wall_time"] = time.perf_counter() - start
    stats["min_eigenvalue"] = float(np.linalg.eigvalsh(H)[0])
    return RiccatiReduction(R=factor_of(H), costate_map=cmap, t=np.asarray(obs.t, float),
                            stats=stats)
