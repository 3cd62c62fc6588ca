"""The continuous-time Riccati equation of appendix B.2 (generalized LQR).

Continuous time (appendix B.2, eqs. B.12-B.22), in the *standard form*

.. math::

    \\min_{x, u} \\int_{t_0}^{t_f} x^T Q x + u^T R u + 2 x^T S u + 2 q^T x
    + 2 r^T u + c_0 \\, dt \\; + x(t_f)^T P_f x(t_f) + 2 d_f^T x(t_f) + c_f
    \\quad \\text{s.t.} \\quad \\dot x = A x + B u + w,\\; x(t_0) = x_0,

every coefficient constant or a function of ``t``.  The value function is
``V(t, x) = x^T P(t) x + 2 d(t)^T x + c(t)`` and the optimal input
``u = K(t) x + k_ff(t)`` with

.. math::

    K = -R^{-1}(S^T + B^T P), \\qquad k_{ff} = -R^{-1}(r + B^T d),

    -\\dot P = Q + P A + A^T P + (P B + S) K,

    -\\dot d = q + A^T d + P w + (P B + S) k_{ff},

    -\\dot c = c_0 + 2 d^T w + (r + B^T d)^T k_{ff},

from ``P(t_f) = P_f``, ``d(t_f) = d_f``, ``c(t_f) = c_f`` (zero in appendix B).
With ``Q = F^T F, R = G^T G, S = F^T G, q = F^T h, r = G^T h, c_0 = h^T h``
these are eqs. (B.19)-(B.22) for the cost ``||F z + G v + h||^2`` of (B.1)
(:func:`solve_riccati_fgh`), which is the residual IOC problem (2.34)-(2.36)
with ``A = 0``, ``B = [0; I]``.

Notes
-----
Costate convention.  With ``H = c^T phi + p^T f`` (the one used throughout
invoc) the costate is the gradient of the value function,
``p = dV/dx = 2 (P x + d)``.  Eq. (B.32) writes ``p = P z + d``, which is the
costate of the Hamiltonian ``||F z + G v + h||^2 + 2 p^T (A z + B v)``; under
the Hamiltonian (B.23) as printed the factor 2 is needed.

Integrator.  The Riccati equation is integrated backward by
:func:`scipy.integrate.solve_ivp` with ``rtol = atol = 1e-12`` and dense
output.  The default ``method="auto"`` picks DOP853 (eighth order, with a
seventh-order dense output that keeps ``P(t)`` between steps as accurate as
at the steps) unless the problem is stiff, and Radau with the exact Jacobian
of the Riccati right-hand side otherwise.  The Riccati Jacobian's eigenvalues
are ``-(lambda_i + lambda_j)`` for the closed-loop eigenvalues ``lambda`` of
``A + B K``, which near steady state are the stable eigenvalues of the
problem's Hamiltonian matrix; stiffness is estimated as twice that radius times the
horizon (at ``t_f``, or the largest over 5 times for time-varying
problems).  Above :data:`STIFFNESS_THRESHOLD` an explicit method needs more
steps for stability than for accuracy.  Below it, DOP853's step is capped at
``DOP853_STEP_FACTOR / rate`` (``rate = 2 max |eig(H)|``): near steady state
its error control alone lets the step grow to the edge of the stability
interval, where the steps stay accurate but the dense output between them
does not.  Radau's dense output is
of lower order than its steps, so on stiff problems ``P(t)`` between steps
can be less accurate than at the steps (``max_step`` in ``solve_ivp_kwargs``
bounds the step size).  The Jacobian given to Radau is the exact derivative
of the symmetrized right-hand side: without the symmetrization, Newton's
matrix is wrong on the skew-symmetric part of ``P`` and, on a stiff 5-state
problem, Radau took 200 times more steps.  Override the choice with
``solve_ivp_kwargs={"method": ...}``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from .._validate import SOLVE_IVP_RESERVED, check_options
from ..errors import ForwardSolveError
from .coefficients import (CoefficientBundle, FGHCoefficients, SeparateCoefficients, as_array,
                           check_positive_definite, check_tspan, coefficient, probe_times)

__all__ = ["RiccatiSolution", "solve_riccati", "solve_riccati_fgh", "solve_riccati_coefficients",
           "lq_gain", "riccati_ivp_options", "DEFAULT_RICCATI_IVP_OPTIONS",
           "STIFFNESS_THRESHOLD", "DOP853_STEP_FACTOR", "Coefficient"]

#: Options of :func:`scipy.integrate.solve_ivp` used unless overridden through
#: ``solve_ivp_kwargs=``.  ``method="auto"`` is resolved by invoc (DOP853, or
#: Radau with the exact Jacobian for stiff problems, see the module notes).
DEFAULT_RICCATI_IVP_OPTIONS: dict[str, Any] = {"method": "auto", "rtol": 1e-12, "atol": 1e-12}

#: ``method="auto"`` switches to Radau when the stiffness estimate
#: ``2 max |eig(H)| (tf - t0)`` (``H`` the Hamiltonian matrix) exceeds this.
#: Measured on a random 5-state, 3-input LQR over 30 s (2-core machine):
#: at an estimate of 1.2e3 DOP853 took 0.15 s and Radau 0.58 s, at 1.1e4
#: DOP853 0.83 s and Radau 0.48 s, at 1.1e6 Radau 0.37 s (DOP853 98 s).
STIFFNESS_THRESHOLD = 5000.0

#: With ``method="auto"`` choosing DOP853, ``max_step = DOP853_STEP_FACTOR / rate``
#: with ``rate = 2 max |eig(H)|`` the largest Riccati Jacobian eigenvalue
#: (estimate).  On a random 5-state LQR with rate 19, factors 2-6 all gave
#: 1.4e-11 in P between steps (3.1e-12 at the steps), no cap 1.9e-8; 3 costs
#: 33% more right-hand-side evaluations than no cap.
DOP853_STEP_FACTOR = 3.0

#: Largest state dimension for which Radau gets the exact dense Jacobian of
#: size ``(n^2 + n + 1)^2``; above it Radau approximates it by finite
#: differences like any other solve_ivp problem (slow, but still correct).
_MAX_DENSE_JACOBIAN_N = 24

#: solve_ivp arguments the Riccati integration sets (it supplies its own
#: Jacobian, and reads the dense output).
_RESERVED_IVP_KEYS = SOLVE_IVP_RESERVED + ("jac",)


def riccati_ivp_options(solve_ivp_kwargs: dict | None) -> dict:
    opts = dict(DEFAULT_RICCATI_IVP_OPTIONS)
    opts.update(check_options(solve_ivp_kwargs, _RESERVED_IVP_KEYS, "solve_ivp_kwargs"))
    return opts


# ---------------------------------------------------------------------------
# Continuous-time Riccati solution
# ---------------------------------------------------------------------------

@dataclass
class RiccatiSolution:
    """The solution of a continuous-time generalized LQR problem on ``[t0, tf]``.

    Evaluate with an array of times ``t: (N,)`` (results with a leading axis
    N) or a scalar time (results without it).

    Attributes
    ----------
    t0, tf : float
        Horizon.
    n_states, n_inputs : int
        Dimensions n and m.
    method : str
        The solve_ivp method used (``"DOP853"``, ``"Radau"``, ...).
    nfev, njev, nlu : int
        solve_ivp's counts of right-hand side and Jacobian evaluations and LU
        decompositions.
    n_steps : int
        Accepted integration steps.
    wall_time : float
        Seconds spent in solve_ivp.
    message : str
        solve_ivp's message.
    stiffness : float
        The stiffness estimate ``2 max |eig(H)| (tf - t0)`` used by
        ``method="auto"`` (nan when a method was given).
    max_step : float
        The step-size cap of the integration (inf if none).
    dense_output : scipy.integrate.OdeSolution
        ``y(t) = [vec P(t); d(t); c(t)]`` (``P`` row-major, before
        symmetrization), for callers that evaluate it inside their own
        integration (the closed loop of :func:`invoc.forward.lqr.solve_lq_problem`).
    coefficients : CoefficientBundle
        The problem's coefficients.
    R_inverse : ndarray (m, m) or None
        ``R^{-1}`` when ``R`` is constant (from its Cholesky factor), else None.

    Examples
    --------
    ``xdot = u`` with cost ``x^2 + u^2`` has ``P(t) = tanh(tf - t)``:

    >>> sol = solve_riccati((0.0, 2.0), [[0.0]], [[1.0]], [[1.0]], [[1.0]])
    >>> round(float(sol.P(0.0)[0, 0]), 10) == round(float(np.tanh(2.0)), 10)
    True
    """

    t0: float
    tf: float
    n_states: int
    n_inputs: int
    method: str
    nfev: int
    njev: int
    nlu: int
    n_steps: int
    wall_time: float
    message: str
    stiffness: float
    max_step: float
    dense_output: Any = field(repr=False)
    coefficients: CoefficientBundle = field(repr=False)
    R_inverse: np.ndarray | None = field(repr=False, default=None)

    def _times(self, t):
        ts = np.asarray(t, dtype=float)
        scalar = ts.ndim == 0
        ts = np.atleast_1d(ts)
        if ts.ndim != 1:
            raise ValueError(f"t must be a scalar or a 1-D array, got shape {ts.shape}")
        span = self.tf - self.t0
        if np.any(ts < self.t0 - 1e-12 * span) or np.any(ts > self.tf + 1e-12 * span):
            raise ValueError(f"t must lie in [t0, tf] = [{self.t0}, {self.tf}]")
        return np.clip(ts, self.t0, self.tf), scalar

    def _y(self, ts):
        y = self.dense_output(ts).T                      # (N, n^2 + n + 1)
        n = self.n_states
        P = y[:, : n * n].reshape(-1, n, n)
        P = 0.5 * (P + np.swapaxes(P, 1, 2))
        return P, y[:, n * n: n * n + n], y[:, -1]

    def _scalar_time(self, t) -> float:
        s = float(t)
        span = self.tf - self.t0
        if not (self.t0 - 1e-12 * span <= s <= self.tf + 1e-12 * span):
            raise ValueError(f"t must lie in [t0, tf] = [{self.t0}, {self.tf}]")
        return min(max(s, self.t0), self.tf)

    def _y_scalar(self, s: float):
        # One time: the callers integrating along a solution (e.g. a costate
        # sweep) evaluate here once per right-hand side, so skip the array path.
        y = self.dense_output(s)
        n = self.n_states
        P = y[: n * n].reshape(n, n)
        return 0.5 * (P + P.T), y[n * n: n * n + n], float(y[-1])

    def _gains_scalar(self, s: float):
        P, d, _ = self._y_scalar(s)
        _, B, _, R, S, _, r, _, _ = self.coefficients.at(s)
        return lq_gain(S.T + B.T @ P, r + B.T @ d, R, self.R_inverse)

    def P(self, t) -> np.ndarray:
        """``P(t)``: (N, n, n), symmetric."""
        if np.ndim(t) == 0:
            return self._y_scalar(self._scalar_time(t))[0]
        ts, _ = self._times(t)
        return self._y(ts)[0]

    def d(self, t) -> np.ndarray:
        """``d(t)``: (N, n)."""
        if np.ndim(t) == 0:
            return self._y_scalar(self._scalar_time(t))[1]
        ts, _ = self._times(t)
        return self._y(ts)[1]

    def c(self, t) -> np.ndarray:
        """``c(t)``: (N,)."""
        if np.ndim(t) == 0:
            return self._y_scalar(self._scalar_time(t))[2]
        ts, _ = self._times(t)
        return self._y(ts)[2]

    def _gains(self, ts):
        P, d, _ = self._y(ts)
        _, B, _, R, S, _, r, _, _ = self.coefficients.many(ts)
        BT = np.swapaxes(B, 1, 2)
        M = np.swapaxes(S, 1, 2) + BT @ P                       # (N, m, n)
        v = r + np.einsum("nji,nj->ni", B, d)                    # (N, m)
        return lq_gain(M, v, R, self.R_inverse)

    def K(self, t) -> np.ndarray:
        """Feedback gain ``K(t) = -R^{-1}(S^T + B^T P)``: (N, m, n)."""
        return self.gains(t)[0]

    def kff(self, t) -> np.ndarray:
        """Feedforward ``k_ff(t) = -R^{-1}(r + B^T d)``: (N, m)."""
        return self.gains(t)[1]

    def gains(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(K(t), k_ff(t))`` in one evaluation."""
        if np.ndim(t) == 0:
            return self._gains_scalar(self._scalar_time(t))
        ts, _ = self._times(t)
        return self._gains(ts)

    def values(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(P(t), d(t), c(t))`` in one evaluation, for times ``t: (N,)``."""
        ts, _ = self._times(t)
        return self._y(ts)

    def value(self, t, x) -> np.ndarray | float:
        """Optimal cost-to-go ``V(t, x) = x^T P x + 2 d^T x + c``.

        ``t`` scalar with ``x: (n,)`` gives a float; ``t: (N,)`` with
        ``x: (N, n)`` gives ``(N,)``.
        """
        if np.ndim(t) == 0:
            P, d, c = self._y_scalar(self._scalar_time(t))
            x = np.asarray(x, dtype=float).reshape(self.n_states)
            return float(x @ P @ x + 2.0 * d @ x + c)
        ts, _ = self._times(t)
        x = np.asarray(x, dtype=float).reshape(ts.shape[0], self.n_states)
        P, d, c = self._y(ts)
        return np.einsum("ni,nij,nj->n", x, P, x) + 2.0 * np.einsum("ni,ni->n", d, x) + c


def lq_gain(M: np.ndarray, v: np.ndarray, R: np.ndarray,
            R_inverse: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The LQ gains ``K = -R^{-1} M`` and ``k_ff = -R^{-1} v`` (appendix B.2).

    With ``M = S^T + B^T P`` and ``v = r + B^T d`` the optimal input is
    ``u = K x + k_ff``.  One time (``M: (m, n)``, ``v: (m,)``) or a batch
    (``M: (N, m, n)``, ``v: (N, m)``, ``R: (m, m)`` or ``(N, m, m)``).
    ``R_inverse`` (a constant ``R``'s inverse, from its Cholesky factor)
    replaces the solves by products.
    """
    if v.ndim == 1:
        if R_inverse is not None:
            return -(R_inverse @ M), -(R_inverse @ v)
        sol = np.linalg.solve(R, np.column_stack([M, v]))
        return -sol[:, :-1], -sol[:, -1]
    if R_inverse is not None:
        return -R_inverse @ M, -v @ R_inverse.T
    return -np.linalg.solve(R, M), -np.linalg.solve(R, v[:, :, None])[:, :, 0]


def _riccati_rhs_and_jac(coefs: CoefficientBundle, n: int, m: int, Rinv):
    nn = n * n
    eye = np.eye(n)
    # transpose[i * n + j] = j * n + i: the permutation vec(P) -> vec(P^T).
    transpose = np.arange(nn).reshape(n, n).T.ravel()

    def parts(t, y):
        A, B, Q, R, S, q, r, w, c0 = coefs.at(t)
        P = y[:nn].reshape(n, n)
        P = 0.5 * (P + P.T)
        d = y[nn: nn + n]
        PBS = P @ B + S                               # (n, m)
        v = r + B.T @ d                               # (m,)
        K, kff = lq_gain(PBS.T, v, R, Rinv)
        return A, B, Q, S, q, w, c0, P, d, PBS, v, K, kff

    def rhs(t, y):
        A, B, Q, S, q, w, c0, P, d, PBS, v, K, kff = parts(t, y)
        PA = P @ A
        Pdot = -(Q + PA + PA.T + PBS @ K)
        dot = np.empty(nn + n + 1)
        dot[:nn] = (0.5 * (Pdot + Pdot.T)).ravel()
        dot[nn: nn + n] = -(q + A.T @ d + P @ w + PBS @ kff)
        dot[-1] = -(c0 + 2.0 * (d @ w) + v @ kff)
        return dot

    def jac(t, y):
        # Derivative of the right-hand side at symmetric P (see the module
        # notes): dPdot = -(dP Acl + Acl^T dP) with Acl = A + B K, and so on.
        A, B, Q, S, q, w, c0, P, d, PBS, v, K, kff = parts(t, y)
        AclT = (A + B @ K).T
        g = w + B @ kff
        J = np.zeros((nn + n + 1, nn + n + 1))
        # Row-major vec: vec(dP M) = (I kron M^T) vec(dP), vec(M dP) = (M kron I) vec(dP).
        # The right-hand side symmetrizes P first: compose with that projection
        # so that Newton's matrix is the true Jacobian (zero on skew parts).
        L = -(np.kron(eye, AclT) + np.kron(AclT, eye))
        J[:nn, :nn] = 0.5 * (L + L[:, transpose])
        M = -np.kron(eye, g[None, :])
        J[nn: nn + n, :nn] = 0.5 * (M + M[:, transpose])
        J[nn: nn + n, nn: nn + n] = -AclT
        J[-1, nn: nn + n] = -2.0 * g
        return J

    return rhs, jac


def _stiffness(coefs: CoefficientBundle, t0: float, tf: float, n: int, m: int,
               Rinv) -> float:
    """``2 max |eig(H)| (tf - t0)`` for the Hamiltonian matrix ``H`` of the problem.

    ``H = [[Abar, -B R^-1 B^T], [-Qbar, -Abar^T]]`` with ``Abar = A - B R^-1 S^T``,
    ``Qbar = Q - S R^-1 S^T``.  The closed-loop matrix ``A + B K`` of the
    Riccati solution has its eigenvalues within the spectral radius of ``H``
    near steady state (they are the stable eigenvalues of ``H``), and the
    Riccati Jacobian's eigenvalues are sums of two of them.  Evaluated at
    ``tf`` for constant problems, at 5 times for time-varying ones.
    """
    probe = [tf] if coefs.constant else np.linspace(t0, tf, 5)
    rate = 0.0
    for s in probe:
        A, B, Q, R, S, *_ = coefs.at(float(s))
        Ri = Rinv if Rinv is not None else np.linalg.inv(R)
        Abar = A - B @ Ri @ S.T
        H = np.block([[Abar, -B @ Ri @ B.T], [-(Q - S @ Ri @ S.T), -Abar.T]])
        rate = max(rate, float(np.abs(np.linalg.eigvals(H)).max()))
    return 2.0 * rate * (tf - t0)


def solve_riccati_coefficients(t0: float, tf: float, coefs: CoefficientBundle, n: int, m: int,
                        P_final: np.ndarray, d_final: np.ndarray, c_final: float,
                        solve_ivp_kwargs: dict | None) -> RiccatiSolution:
    opts = riccati_ivp_options(solve_ivp_kwargs)
    Rinv = None
    if coefs.R_constant:
        R = coefs.at(t0)[3]
        # R is checked positive definite: its Cholesky inverse is accurate.
        L = np.linalg.cholesky(0.5 * (R + R.T))
        Linv = np.linalg.solve(L, np.eye(m))
        Rinv = Linv.T @ Linv
    rhs, jac = _riccati_rhs_and_jac(coefs, n, m, Rinv)
    y_final = np.concatenate([0.5 * (P_final + P_final.T).ravel(), d_final, [c_final]])
    method = opts.pop("method")
    stiffness = float("nan")
    if method == "auto":
        stiffness = _stiffness(coefs, t0, tf, n, m, Rinv)
        method = ("Radau" if stiffness > STIFFNESS_THRESHOLD and n <= _MAX_DENSE_JACOBIAN_N
                  else "DOP853")
        rate = stiffness / (tf - t0)
        if method == "DOP853" and "max_step" not in opts and rate > 0:
            # Keep h * |eigenvalue| inside DOP853's stability interval: beyond it
            # the steps stay accurate (decayed modes) but the dense output between
            # them does not (measured: P between steps off by 1e-8 at h*rate = 13).
            opts["max_step"] = DOP853_STEP_FACTOR / rate
    kwargs = dict(opts)
    if method in ("Radau", "BDF", "LSODA") and n <= _MAX_DENSE_JACOBIAN_N:
        kwargs["jac"] = jac
    start = time.perf_counter()
    try:
        with np.errstate(over="raise", invalid="raise"):
            res = solve_ivp(rhs, (tf, t0), y_final, method=method, dense_output=True, **kwargs)
    except (FloatingPointError, np.linalg.LinAlgError) as exc:
        raise ForwardSolveError(f"Riccati integration failed: {exc}", status=str(exc),
                                method="riccati") from exc
    wall = time.perf_counter() - start
    if not res.success or not np.all(np.isfinite(res.y[:, -1])):
        t_stop = float(res.t[-1]) if res.t.size else tf
        raise ForwardSolveError(
            f"Riccati integration ({method}) failed at t={t_stop:g} (integrating back "
            f"from tf={tf:g} to t0={t0:g}): {res.message}. A finite escape time "
            "usually means the cost is not convex (Q - S R^-1 S^T not positive "
            "semidefinite, eq. B.25).", status=str(res.message), iterations=int(res.t.size),
            method="riccati")
    return RiccatiSolution(
        t0=t0, tf=tf, n_states=n, n_inputs=m, method=method, nfev=int(res.nfev),
        njev=int(res.njev), nlu=int(res.nlu), n_steps=int(res.t.size - 1), wall_time=wall,
        message=str(res.message), stiffness=stiffness,
        max_step=float(kwargs.get("max_step", np.inf)), dense_output=res.sol,
        coefficients=coefs, R_inverse=Rinv)


def _terminal(P_final, d_final, c_final, n):
    P_f = np.zeros((n, n)) if P_final is None else as_array(P_final, (n, n), "P_final")
    if not np.allclose(P_f, P_f.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(P_f).max())):
        raise ValueError("P_final must be symmetric")
    d_f = np.zeros(n) if d_final is None else as_array(d_final, (n,), "d_final")
    try:
        c_f = float(c_final)
    except (TypeError, ValueError):
        raise ValueError(f"c_final must be a number, got {c_final!r}") from None
    if not math.isfinite(c_f):
        raise ValueError("c_final must be finite")
    return P_f, d_f, c_f


def _dims(A, B, t0):
    A0 = np.asarray(A(t0) if callable(A) else A, dtype=float)
    if A0.ndim == 0:
        A0 = A0.reshape(1, 1)
    if A0.ndim != 2 or A0.shape[0] != A0.shape[1]:
        raise ValueError(f"A must be a square matrix (n, n), got shape {A0.shape}")
    n = A0.shape[0]
    B0 = np.asarray(B(t0) if callable(B) else B, dtype=float)
    if B0.ndim == 0 and n == 1:
        B0 = B0.reshape(1, 1)
    if B0.ndim != 2 or B0.shape[0] != n:
        raise ValueError(f"B must have shape (n, m) with n={n} rows, got {B0.shape}")
    return n, B0.shape[1]


Coefficient = np.ndarray | Callable[[float], np.ndarray]


def solve_riccati(tspan, A, B, Q, R, S=None, q=None, r=None, *, drift=None, const=None,
                  P_final=None, d_final=None, c_final: float = 0.0,
                  solve_ivp_kwargs: dict | None = None) -> RiccatiSolution:
    """Solve the continuous-time generalized LQR problem in standard form.

    Minimize ``integral x^T Q x + u^T R u + 2 x^T S u + 2 q^T x + 2 r^T u + const
    dt + x(tf)^T P_final x(tf) + 2 d_final^T x(tf) + c_final`` subject to
    ``xdot = A x + B u + drift`` (appendix B.2 and the module docstring).

    Parameters
    ----------
    tspan : (float, float)
        ``(t0, tf)``, ``tf > t0``.
    A : array_like (n, n) or callable
        Each coefficient is an array or a callable ``t -> array`` (time
        varying).  Callables are checked (shape, finiteness, symmetry, R
        positive definite) at 11 equally spaced times once, never again
        inside the integration.
    B : array_like (n, m) or callable
    Q : array_like (n, n) or callable
        Symmetric.
    R : array_like (m, m) or callable
        Symmetric positive definite.
    S : array_like (n, m) or callable, optional
        Cross weight; default 0.
    q : array_like (n,) or callable, optional
        Linear state weight; default 0.
    r : array_like (m,) or callable, optional
        Linear input weight; default 0.
    drift : array_like (n,) or callable, optional
        Affine term ``w`` of the dynamics; default 0.
    const : float or callable, optional
        Constant running cost ``c0``; default 0.
    P_final : array_like (n, n), optional
        Terminal weight, symmetric; default 0 (appendix B).
    d_final : array_like (n,), optional
        Terminal linear weight; default 0.
    c_final : float
        Terminal constant; default 0.
    solve_ivp_kwargs : dict, optional
        Passed to :func:`scipy.integrate.solve_ivp` on top of
        :data:`DEFAULT_RICCATI_IVP_OPTIONS` (``rtol``, ``atol``, ``method``,
        ``max_step``, ...).

    Returns
    -------
    RiccatiSolution
        ``P(t), d(t), c(t), K(t), kff(t), value(t, x)`` and integrator stats.

    Raises
    ------
    ValueError
        Bad shapes, non-finite, non-symmetric ``Q``/``R``/``P_final``, or
        ``R`` not positive definite.
    ForwardSolveError
        The integration failed (e.g. finite escape time of a non-convex
        problem); ``status`` holds solve_ivp's message.

    Notes
    -----
    ``P`` is integrated as a full ``n x n`` matrix and symmetrized at every
    right-hand side evaluation and on output.  See the module notes for the
    choice of integrator.

    References
    ----------
    Appendix B.2 of the dissertation, eqs. (B.12)-(B.22); B. D. O. Anderson,
    J. B. Moore, *Optimal Control: Linear Quadratic Methods*, 1990, ch. 2-3.

    Examples
    --------
    >>> sol = solve_riccati((0.0, 20.0), [[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]],
    ...                     np.eye(2), [[1.0]])
    >>> sol.K(0.0).shape
    (1, 2)
    """
    t0, tf = check_tspan(tspan)
    n, m = _dims(A, B, t0)
    ts = probe_times(t0, tf)
    shapes = [(n, n), (n, m), (n, n), (m, m), (n, m), (n,), (m,), (n,), ()]
    raw = [A, B, Q, R, S, q, r, drift, const]
    names = ["A", "B", "Q", "R", "S", "q", "r", "drift", "const"]
    entries = []
    for value, shape, name in zip(raw, shapes, names):
        if value is None:
            entries.append(np.zeros(shape) if shape else 0.0)
            continue
        e = coefficient(value, shape, name, ts, symmetric=name in ("Q", "R"))
        if name == "const" and not callable(e):
            e = float(e)
        elif name == "const":
            fn = e
            e = (lambda t, fn=fn: float(np.asarray(fn(t), dtype=float).reshape(())))
        entries.append(e)
    if callable(entries[3]):
        check_positive_definite([np.asarray(entries[3](s), float) for s in ts], ts, "R")
    else:
        check_positive_definite([entries[3]], [None], "R")
    P_f, d_f, c_f = _terminal(P_final, d_final, c_final, n)
    coefs = SeparateCoefficients(entries, shapes)
    return solve_riccati_coefficients(t0, tf, coefs, n, m, P_f, d_f, c_f, solve_ivp_kwargs)


def solve_riccati_fgh(tspan, A, B, F, G, h=None, *, P_final=None, d_final=None,
                      c_final: float = 0.0,
                      solve_ivp_kwargs: dict | None = None) -> RiccatiSolution:
    """Solve ``min integral ||F z + G v + h||^2 dt`` s.t. ``zdot = A z + B v`` (eq. B.1).

    Converted to the standard form of :func:`solve_riccati` by ``Q = F^T F,
    R = G^T G, S = F^T G, q = F^T h, r = G^T h, const = h^T h``; ``F, G, h``
    are evaluated once per time and shared by all six products.

    Parameters
    ----------
    tspan : (float, float)
        ``(t0, tf)``.
    A : array_like (n, n) or callable
    B : array_like (n, m) or callable
    F : array_like (p, n) or callable
        Residual matrix acting on the state (``p`` residual rows).
    G : array_like (p, m) or callable
        Residual matrix acting on the input; ``G^T G`` must be positive
        definite (eq. B.24).
    h : array_like (p,) or callable, optional
        Residual offset; default 0.
    P_final, d_final, c_final, solve_ivp_kwargs
        As in :func:`solve_riccati`.

    Returns
    -------
    RiccatiSolution

    Raises
    ------
    ValueError
        Bad shapes or ``G^T G`` not positive definite (checked at 11 times
        when ``G`` is a callable).
    ForwardSolveError
        The integration failed.

    Notes
    -----
    The residual IOC method (eqs. 2.34-2.36) is this problem with ``A = 0``,
    ``B = [0; I]`` and ``F(t), G(t)`` built from the observation.  Callables
    are validated once (at 11 times); inside the integration each call's
    return value is used as it is, so they should return float arrays of the
    documented shapes.

    Examples
    --------
    >>> sol = solve_riccati_fgh((0.0, 1.0), [[0.0]], [[1.0]], [[1.0], [0.0]], [[0.0], [1.0]])
    >>> bool(abs(sol.P(0.0)[0, 0] - np.tanh(1.0)) < 1e-10)
    True
    """
    t0, tf = check_tspan(tspan)
    n, m = _dims(A, B, t0)
    ts = probe_times(t0, tf)
    F0 = np.asarray(F(t0) if callable(F) else F, dtype=float)
    if F0.ndim != 2 or F0.shape[1] != n:
        raise ValueError(f"F must have shape (p, n) with n={n} columns, got {F0.shape}")
    p = F0.shape[0]
    shapes = [(n, n), (n, m), (p, n), (p, m), (p,)]
    out = []
    for value, shape, name in zip((A, B, F, G, h), shapes, ("A", "B", "F", "G", "h")):
        if value is None:
            out.append(np.zeros(shape))
        else:
            out.append(coefficient(value, shape, name, ts))
    A_, B_, F_, G_, h_ = out
    Gs = [np.asarray(G_(s), float) for s in ts] if callable(G_) else [G_]
    check_positive_definite([g.T @ g for g in Gs], ts if callable(G_) else [None], "G^T G")
    P_f, d_f, c_f = _terminal(P_final, d_final, c_final, n)
    coefs = FGHCoefficients(A_, B_, F_, G_, h_, shapes)
    return solve_riccati_coefficients(t0, tf, coefs, n, m, P_f, d_f, c_f, solve_ivp_kwargs)
