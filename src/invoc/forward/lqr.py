"""Exact solvers of linear-quadratic problems: the generalized LQR of appendix B.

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

Discrete time (appendix B.1, eqs. B.2-B.11): :func:`solve_discrete_riccati`.

Linear-quadratic optimal control problems (dynamics affine and ``c^T phi``
quadratic in ``(x, u)``) are recognised symbolically by
:func:`lq_from_problem` and solved exactly by :func:`solve_lq_problem`, which
``solve_forward(..., method="riccati")`` calls.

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
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import make_interp_spline

from .._cache import LRUCache
from .._validate import SOLVE_IVP_RESERVED, check_int, check_options
from ..errors import ForwardSolveError
from ..trajectory import SolverStats, Trajectory

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = [
    "RiccatiSolution",
    "DiscreteRiccatiSolution",
    "LinearQuadraticForm",
    "solve_riccati",
    "solve_riccati_fgh",
    "solve_discrete_riccati",
    "lq_from_problem",
    "solve_lq_problem",
    "DEFAULT_RICCATI_IVP_OPTIONS",
    "STIFFNESS_THRESHOLD",
    "DOP853_STEP_FACTOR",
]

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


# ---------------------------------------------------------------------------
# Coefficients: constant arrays or callables of t
# ---------------------------------------------------------------------------

class _CoefficientBundle:
    """All coefficients ``(A, B, Q, R, S, q, r, w, c0)`` of a problem as functions of t.

    ``at(t)`` evaluates them at one time (the hot path of the Riccati
    right-hand side: no validation, constants returned as stored);
    ``many(ts)`` at an array of times, each with a leading axis N (constants
    broadcast).  Subclasses share one evaluation of their sources per time.
    """

    names = ("A", "B", "Q", "R", "S", "q", "r", "w", "c0")
    constant: bool  # every coefficient constant
    R_constant: bool

    def at(self, t: float) -> tuple:  # pragma: no cover - interface
        raise NotImplementedError

    def many(self, ts: np.ndarray) -> tuple:  # pragma: no cover - interface
        raise NotImplementedError


class _SeparateCoefficients(_CoefficientBundle):
    """One constant or callable per coefficient (the arguments of solve_riccati)."""

    def __init__(self, entries: list, shapes: list[tuple[int, ...]]):
        # entries[i] is an ndarray (constant) or a callable returning one of shapes[i]
        self.entries = entries
        self.shapes = shapes
        self.callables = [i for i, e in enumerate(entries) if callable(e)]
        self.constant = not self.callables
        self.R_constant = not callable(entries[3])
        self._values = list(entries)

    def at(self, t):
        vals = self._values
        for i in self.callables:
            vals[i] = self.entries[i](t)
        return tuple(vals)

    def many(self, ts):
        N = ts.shape[0]
        out = []
        for e, shape in zip(self.entries, self.shapes):
            if callable(e):
                # A user callable accepts one time: one call per sample is all
                # that can be done with it.
                out.append(np.stack([np.asarray(e(float(s)), dtype=float).reshape(shape)
                                     for s in ts]) if N else np.empty((0,) + shape))
            else:
                out.append(np.broadcast_to(e, (N,) + shape))
        return tuple(out)


class _FGHCoefficients(_CoefficientBundle):
    """Coefficients of ``||F z + G v + h||^2`` with ``F, G, h`` evaluated once per time."""

    def __init__(self, A, B, F, G, h, shapes):
        self.A, self.B, self.F, self.G, self.h = A, B, F, G, h
        self.shapes = shapes  # shapes of A, B, F, G, h
        self.AB_callable = (callable(A), callable(B))
        self.FGh_callable = callable(F) or callable(G) or callable(h)
        self.constant = not (any(self.AB_callable) or self.FGh_callable)
        self.R_constant = not callable(G)
        n = shapes[0][0]
        self._w = np.zeros(n)
        if not self.FGh_callable:
            self._cost = self._products(F, G, h)

    @staticmethod
    def _products(F, G, h):
        return (F.T @ F, G.T @ G, F.T @ G, F.T @ h, G.T @ h, float(h @ h))

    def at(self, t):
        A = self.A(t) if self.AB_callable[0] else self.A
        B = self.B(t) if self.AB_callable[1] else self.B
        if self.FGh_callable:
            F = self.F(t) if callable(self.F) else self.F
            G = self.G(t) if callable(self.G) else self.G
            h = self.h(t) if callable(self.h) else self.h
            Q, R, S, q, r, c0 = self._products(F, G, h)
        else:
            Q, R, S, q, r, c0 = self._cost
        return A, B, Q, R, S, q, r, self._w, c0

    def many(self, ts):
        N = ts.shape[0]

        def sample(e, shape):
            if callable(e):
                return np.stack([np.asarray(e(float(s)), dtype=float).reshape(shape)
                                 for s in ts])
            return np.broadcast_to(e, (N,) + shape)

        A, B, F, G, h = (sample(e, s) for e, s in
                         zip((self.A, self.B, self.F, self.G, self.h), self.shapes))
        FT, GT = np.swapaxes(F, 1, 2), np.swapaxes(G, 1, 2)
        return (A, B, FT @ F, GT @ G, FT @ G, np.einsum("npi,np->ni", F, h),
                np.einsum("npj,np->nj", G, h), np.zeros((N, A.shape[1])),
                np.einsum("np,np->n", h, h))


class _CasadiCoefficients(_CoefficientBundle):
    """Coefficients from one CasADi Function of t (built by :func:`lq_from_problem`)."""

    def __init__(self, fn: ca.Function, constants: dict[str, np.ndarray], shapes):
        self.fn = fn                    # t -> the time-varying coefficients, in order
        self.varying = list(fn.name_out()) if fn is not None else []
        self.constants = constants      # name -> ndarray for the constant ones
        self.shapes = shapes            # name -> shape
        self.constant = not self.varying
        self.R_constant = "R" not in self.varying
        self._last_t = None
        self._last = self._assemble({}) if self.constant else None
        # One mapped Function per length; the Riccati integrator asks for
        # many lengths, so the least recently used are dropped.
        self._maps = LRUCache(32)

    def _assemble(self, varying_values: dict) -> tuple:
        return tuple(varying_values[nm] if nm in varying_values else self.constants[nm]
                     for nm in self.names)

    def at(self, t):
        if not self.constant and t != self._last_t:
            outs = self.fn.call([ca.DM(t)]) if self.varying else []
            vals = {nm: np.asarray(o, dtype=float).reshape(self.shapes[nm])
                    for nm, o in zip(self.varying, outs)}
            if "c0" in vals:
                vals["c0"] = float(vals["c0"])
            self._last = self._assemble(vals)
            self._last_t = t
        return self._last

    def many(self, ts):
        N = ts.shape[0]
        vals = {}
        if self.varying and N:
            fmap = self._maps.get(("many", N), lambda: self.fn.map(N))
            outs = fmap.call([ca.DM(ts[None, :])])
            for nm, o in zip(self.varying, outs):
                shape = self.shapes[nm]
                a = np.asarray(o, dtype=float)
                # Mapped outputs are horizontally stacked, column-major blocks.
                if len(shape) == 0:
                    vals[nm] = a.reshape(N)
                elif len(shape) == 1:
                    vals[nm] = a.reshape(shape[0], N).T
                else:
                    vals[nm] = a.reshape(shape[0], N, shape[1]).transpose(1, 0, 2)
        out = []
        for nm in self.names:
            if nm in vals:
                out.append(vals[nm])
            else:
                shape = self.shapes[nm]
                out.append(np.broadcast_to(self.constants[nm], (N,) + shape))
        return tuple(out)


# ---------------------------------------------------------------------------
# Validation helpers
# ---------------------------------------------------------------------------

def _check_tspan(tspan) -> tuple[float, float]:
    try:
        t0, tf = (float(v) for v in tspan)
    except (TypeError, ValueError):
        raise ValueError(f"tspan must be a pair (t0, tf) of numbers, got {tspan!r}") from None
    if not (math.isfinite(t0) and math.isfinite(tf)) or not tf > t0:
        raise ValueError(f"tspan must be finite with tf > t0, got ({t0}, {tf})")
    return t0, tf


def _as_array(value, shape: tuple[int, ...], name: str, where: str = "") -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != shape:
        if a.size == 1 and all(s == 1 for s in shape):
            a = a.reshape(shape)
        else:
            raise ValueError(f"{name}{where} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}{where} must be finite")
    return a


def _probe(value, name: str, t_probe: np.ndarray) -> tuple[list[np.ndarray], bool]:
    """Evaluate a constant or callable at the probe times.

    Returns the values as float arrays, and whether the callable's own return
    values are float64 ndarrays (usable without conversion)."""
    if callable(value):
        vals = []
        for s in t_probe:
            try:
                raw = value(float(s))
                vals.append(np.asarray(raw, dtype=float))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{name}(t) failed or did not return an array at "
                                 f"t={s}: {exc}") from exc
        return vals, isinstance(raw, np.ndarray) and raw.dtype == np.float64
    try:
        return [np.asarray(value, dtype=float)], True
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array or a callable of t: {exc}") from exc


def _coefficient(value, shape, name, t_probe, *, symmetric=False):
    """Validate one coefficient (at the probe times when callable) and return the
    stored form: an ndarray, or a callable returning arrays of ``shape`` without
    further checks (a scalar-returning callable for a 1x1 shape is wrapped)."""
    vals, plain = _probe(value, name, t_probe)
    checked = []
    for s, v in zip(t_probe if callable(value) else [None], vals):
        where = "" if s is None else f"({s:g})"
        a = _as_array(v, shape, name, where)
        tol = 1e-12 * max(1.0, np.abs(a).max())
        if symmetric and not np.allclose(a, a.T, rtol=1e-10, atol=tol):
            raise ValueError(f"{name}{where} must be symmetric")
        checked.append(a)
    if not callable(value):
        return checked[0]
    if vals[0].shape != shape or not plain:
        # lists, integer arrays or a scalar for a 1x1 shape: convert on each call
        fn = value
        return lambda t: np.asarray(fn(t), dtype=float).reshape(shape)
    return value


def _check_positive_definite(Rs, ts, what: str) -> None:
    for s, R in zip(ts, Rs):
        Rsym = 0.5 * (R + R.T)
        ev = np.linalg.eigvalsh(Rsym)
        scale = max(1.0, float(np.abs(ev).max()))
        if not ev.min() > 1e-13 * scale:
            at = "" if s is None else f" at t={s:g}"
            raise ValueError(f"{what} must be positive definite (eq. B.24){at}: smallest "
                             f"eigenvalue {ev.min():.3e}")


def _probe_times(t0: float, tf: float, count: int = 11) -> np.ndarray:
    return np.linspace(t0, tf, count)


def _ivp_options(solve_ivp_kwargs: dict | None) -> dict:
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
    _ode: Any = field(repr=False)
    _coefs: _CoefficientBundle = field(repr=False)
    _Rinv: np.ndarray | None = field(repr=False, default=None)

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
        y = self._ode(ts).T                      # (N, n^2 + n + 1)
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
        y = self._ode(s)
        n = self.n_states
        P = y[: n * n].reshape(n, n)
        return 0.5 * (P + P.T), y[n * n: n * n + n], float(y[-1])

    def _gains_scalar(self, s: float):
        P, d, _ = self._y_scalar(s)
        _, B, _, R, S, _, r, _, _ = self._coefs.at(s)
        M = np.column_stack([S.T + B.T @ P, r + B.T @ d])
        sol = self._Rinv @ M if self._Rinv is not None else np.linalg.solve(R, M)
        return -sol[:, :-1], -sol[:, -1]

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
        _, B, _, R, S, _, r, _, _ = self._coefs.many(ts)
        BT = np.swapaxes(B, 1, 2)
        M = np.swapaxes(S, 1, 2) + BT @ P                       # (N, m, n)
        v = r + np.einsum("nji,nj->ni", B, d)                    # (N, m)
        if self._Rinv is not None:
            K = -self._Rinv @ M
            kff = -v @ self._Rinv.T
        else:
            K = -np.linalg.solve(R, M)
            kff = -np.linalg.solve(R, v[:, :, None])[:, :, 0]
        return K, kff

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


def _riccati_rhs_and_jac(coefs: _CoefficientBundle, n: int, m: int, Rinv):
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
        if Rinv is not None:
            K = -(Rinv @ PBS.T)
            kff = -(Rinv @ v)
        else:
            sol = np.linalg.solve(R, np.column_stack([PBS.T, v]))
            K, kff = -sol[:, :n], -sol[:, n]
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


def _stiffness(coefs: _CoefficientBundle, t0: float, tf: float, n: int, m: int,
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


def _solve_riccati_core(t0: float, tf: float, coefs: _CoefficientBundle, n: int, m: int,
                        P_final: np.ndarray, d_final: np.ndarray, c_final: float,
                        solve_ivp_kwargs: dict | None) -> RiccatiSolution:
    opts = _ivp_options(solve_ivp_kwargs)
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
        max_step=float(kwargs.get("max_step", np.inf)), _ode=res.sol, _coefs=coefs,
        _Rinv=Rinv)


def _terminal(P_final, d_final, c_final, n):
    P_f = np.zeros((n, n)) if P_final is None else _as_array(P_final, (n, n), "P_final")
    if not np.allclose(P_f, P_f.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(P_f).max())):
        raise ValueError("P_final must be symmetric")
    d_f = np.zeros(n) if d_final is None else _as_array(d_final, (n,), "d_final")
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
    t0, tf = _check_tspan(tspan)
    n, m = _dims(A, B, t0)
    ts = _probe_times(t0, tf)
    shapes = [(n, n), (n, m), (n, n), (m, m), (n, m), (n,), (m,), (n,), ()]
    raw = [A, B, Q, R, S, q, r, drift, const]
    names = ["A", "B", "Q", "R", "S", "q", "r", "drift", "const"]
    entries = []
    for value, shape, name in zip(raw, shapes, names):
        if value is None:
            entries.append(np.zeros(shape) if shape else 0.0)
            continue
        e = _coefficient(value, shape, name, ts, symmetric=name in ("Q", "R"))
        if name == "const" and not callable(e):
            e = float(e)
        elif name == "const":
            fn = e
            e = (lambda t, fn=fn: float(np.asarray(fn(t), dtype=float).reshape(())))
        entries.append(e)
    if callable(entries[3]):
        _check_positive_definite([np.asarray(entries[3](s), float) for s in ts], ts, "R")
    else:
        _check_positive_definite([entries[3]], [None], "R")
    P_f, d_f, c_f = _terminal(P_final, d_final, c_final, n)
    coefs = _SeparateCoefficients(entries, shapes)
    return _solve_riccati_core(t0, tf, coefs, n, m, P_f, d_f, c_f, solve_ivp_kwargs)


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
    t0, tf = _check_tspan(tspan)
    n, m = _dims(A, B, t0)
    ts = _probe_times(t0, tf)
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
            out.append(_coefficient(value, shape, name, ts))
    A_, B_, F_, G_, h_ = out
    Gs = [np.asarray(G_(s), float) for s in ts] if callable(G_) else [G_]
    _check_positive_definite([g.T @ g for g in Gs], ts if callable(G_) else [None], "G^T G")
    P_f, d_f, c_f = _terminal(P_final, d_final, c_final, n)
    coefs = _FGHCoefficients(A_, B_, F_, G_, h_, shapes)
    return _solve_riccati_core(t0, tf, coefs, n, m, P_f, d_f, c_f, solve_ivp_kwargs)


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
        z0 = _as_array(z0, (self.P.shape[1],), "z0")
        return float(z0 @ self.P[0] @ z0 + 2.0 * self.d[0] @ z0 + self.c[0])

    def simulate(self, z0) -> tuple[np.ndarray, np.ndarray]:
        """The optimal trajectory from ``z0``: ``z: (N+1, n)``, ``v: (N, m)``."""
        n = self.P.shape[1]
        z = np.empty((self.N + 1, n))
        v = np.empty((self.N, self.K.shape[1]))
        z[0] = _as_array(z0, (n,), "z0")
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


# ---------------------------------------------------------------------------
# Linear-quadratic optimal control problems
# ---------------------------------------------------------------------------

@dataclass
class LinearQuadraticForm:
    """An optimal control problem written in the standard LQ form.

    ``xdot = A x + B u + drift`` and running cost
    ``x^T Q x + u^T R u + 2 x^T S u + 2 q^T x + 2 r^T u + const``.  Each
    coefficient is an ndarray (constant) or a callable ``t -> ndarray``.

    Attributes
    ----------
    A : (n, n)
    B : (n, m)
    drift : (n,)
    Q : (n, n)
    R : (m, m)
    S : (n, m)
    q : (n,)
    r : (m,)
    const : float
    time_varying : tuple of str
        Names of the coefficients that depend on t.
    """

    A: Coefficient
    B: Coefficient
    drift: Coefficient
    Q: Coefficient
    R: Coefficient
    S: Coefficient
    q: Coefficient
    r: Coefficient
    const: float | Callable[[float], float]
    time_varying: tuple[str, ...] = ()
    _bundle: _CasadiCoefficients | None = field(default=None, repr=False)

    def as_dict(self) -> dict[str, Any]:
        """The coefficients by name (keyword arguments of :func:`solve_riccati`)."""
        return {"A": self.A, "B": self.B, "Q": self.Q, "R": self.R, "S": self.S,
                "q": self.q, "r": self.r, "drift": self.drift, "const": self.const}


def _named(prefix: str, names, idx) -> str:
    return ", ".join(f"{prefix}[{i}] ({names[i]})" for i in idx)


def lq_from_problem(problem: "OptimalControlProblem", weights) -> LinearQuadraticForm:
    """Recognise a linear-quadratic problem and return its standard LQ form.

    The dynamics must be affine in ``(x, u)`` and the running cost
    ``c^T phi(t, x, u)`` quadratic in ``(x, u)``, both possibly depending
    on ``t``.  The test is symbolic (CasADi): the Jacobian of ``f`` and the
    Hessian of ``c^T phi`` with respect to ``(x, u)`` must not depend on
    ``(x, u)``.  Basis functions with zero weight are ignored.

    Parameters
    ----------
    problem : OptimalControlProblem
    weights : array_like (k,)

    Returns
    -------
    LinearQuadraticForm
        ``A = df/dx``, ``B = df/du``, ``drift = f(t, 0, 0)``, ``Q, S, R`` the
        blocks of half the Hessian, ``q, r`` half the gradient at ``(0, 0)``,
        ``const = c^T phi(t, 0, 0)``.  Coefficients that depend on ``t``
        are callables of ``t`` sharing one compiled CasADi Function.

    Raises
    ------
    ValueError
        Naming the dynamics components or basis functions that are not
        affine/quadratic, or saying that ``R`` is not positive definite
        (checked at 11 times when it varies with t).

    Examples
    --------
    >>> from invoc.systems import linear_quadratic
    >>> lq = lq_from_problem(linear_quadratic([[0.0]], [[1.0]]), [2.0, 3.0])
    >>> lq.Q, lq.R
    (array([[2.]]), array([[3.]]))
    """
    c = problem.check_weights(weights)
    sym = problem.symbols
    t, x, u = sym["t"], sym["x"], sym["u"]
    f, phi = sym["f"], sym["phi"]
    n, m = problem.n_states, problem.n_inputs
    xu = ca.vertcat(x, u)

    J = ca.jacobian(f, xu)
    bad = [i for i in range(n) if ca.depends_on(J[i, :], xu)]
    if bad:
        raise ValueError(f"the dynamics are not affine in (x, u): component(s) "
                         f"{_named('f', problem.state_names, bad)} are nonlinear")

    active = [j for j in range(problem.n_basis) if c[j] != 0.0]
    bad = [j for j in active if ca.depends_on(ca.hessian(phi[j], xu)[0], xu)]
    if bad:
        raise ValueError(f"the cost c^T phi is not quadratic in (x, u): basis "
                         f"function(s) {_named('phi', problem.basis_names, bad)} with "
                         "nonzero weight are not quadratic")
    L = ca.SX(0.0)
    for j in active:
        L = L + float(c[j]) * phi[j]
    H, grad = ca.hessian(L, xu)
    zero = [ca.SX.zeros(n), ca.SX.zeros(m)]
    grad0, L0, f0 = ca.substitute([grad, L, f], [x, u], zero)
    exprs = {
        "A": J[:, :n], "B": J[:, n:], "w": f0,
        "Q": 0.5 * H[:n, :n], "R": 0.5 * H[n:, n:], "S": 0.5 * H[:n, n:],
        "q": 0.5 * grad0[:n], "r": 0.5 * grad0[n:], "c0": L0,
    }
    shapes = {"A": (n, n), "B": (n, m), "w": (n,), "Q": (n, n), "R": (m, m),
              "S": (n, m), "q": (n,), "r": (m,), "c0": ()}
    varying = [nm for nm in _CoefficientBundle.names if ca.depends_on(exprs[nm], t)]
    constants = {}
    everything = ca.Function("lq_all", [t], [ca.densify(exprs[nm]) for nm in
                                             _CoefficientBundle.names],
                             ["t"], list(_CoefficientBundle.names))
    vals0 = everything.call([ca.DM(problem.t0)])
    for nm, v in zip(_CoefficientBundle.names, vals0):
        if nm not in varying:
            a = np.asarray(v, dtype=float).reshape(shapes[nm])
            constants[nm] = float(a) if nm == "c0" else a
    fn = None
    if varying:
        fn = ca.Function("lq_varying", [t], [ca.densify(exprs[nm]) for nm in varying],
                         ["t"], varying)
    bundle = _CasadiCoefficients(fn, constants, shapes)

    ts = _probe_times(problem.t0, problem.tf)
    Rs = bundle.many(ts)[3] if "R" in varying else [constants["R"]]
    _check_positive_definite(list(Rs), list(ts) if "R" in varying else [None],
                             "R (the input Hessian of c^T phi / 2)")
    if not all(np.all(np.isfinite(v)) for v in bundle.many(ts)):
        raise ValueError("the LQ coefficients are not finite on [t0, tf]")

    def coefficient(nm):
        if nm not in varying:
            return constants[nm]
        i = _CoefficientBundle.names.index(nm)
        return lambda s, i=i: bundle.at(float(s))[i]

    return LinearQuadraticForm(
        A=coefficient("A"), B=coefficient("B"), drift=coefficient("w"),
        Q=coefficient("Q"), R=coefficient("R"), S=coefficient("S"), q=coefficient("q"),
        r=coefficient("r"), const=coefficient("c0"),
        time_varying=tuple({"w": "drift", "c0": "const"}.get(nm, nm) for nm in varying),
        _bundle=bundle)


def _sample_times(grid: np.ndarray, steps: np.ndarray, t0: float, t_end: float) -> np.ndarray:
    """Sorted union of the uniform ``grid`` and the integrators' ``steps`` in
    ``[t0, t_end]``, ending at ``t_end``.

    Step times closer than a tenth of the grid spacing to a grid point are
    dropped: a nearly coincident pair would make a sliver interval and an
    ill-conditioned spline (interval length ratios stay below ~10; between
    themselves, consecutive steps change size gradually).
    """
    h = grid[1] - grid[0]
    grid = grid[grid < t_end - 0.1 * h]
    steps = np.unique(steps[(steps > t0) & (steps < t_end)])
    both = np.concatenate([grid, [t_end]])
    i = np.clip(np.searchsorted(both, steps), 1, both.size - 1)
    gap = np.minimum(steps - both[i - 1], both[i] - steps)
    return np.unique(np.concatenate([both, steps[gap > 0.1 * h]]))


def solve_lq_problem(problem: "OptimalControlProblem", weights, x0, *,
                     solve_ivp_kwargs: dict | None = None, raise_on_failure: bool = True,
                     n_samples: int = 2001) -> Trajectory:
    """Solve a linear-quadratic optimal control problem exactly (free final state).

    The Riccati equation is integrated backward (:func:`solve_riccati`
    semantics, from :func:`lq_from_problem`'s form), then the closed loop
    ``xdot = (A + B K) x + B kff + drift`` forward from ``x0`` with the same
    integrator settings; ``u = K x + kff`` and the costate
    ``p = 2 (P x + d)`` (convention ``H = c^T phi + p^T f``).

    Parameters
    ----------
    problem : OptimalControlProblem
        Linear-quadratic for ``weights``, free final state, no input bounds.
    weights : array_like (k,)
    x0 : array_like (n,)
    solve_ivp_kwargs : dict, optional
        Options of both integrations (see :func:`solve_riccati`).
    raise_on_failure : bool
        If the forward integration fails, raise
        :class:`~invoc.errors.ForwardSolveError` (True, default) or return
        the trajectory up to the failure time with ``stats.success == False``.
        A failed backward Riccati integration always raises: no policy exists
        on the whole horizon to build a trajectory from.
    n_samples : int
        Equally spaced samples on ``[t0, tf]`` (default 2001); the steps of
        both integrations are added to them.  The state, input and costate
        are interpolated through all samples by quintic splines.

    Returns
    -------
    Trajectory
        ``t: (N,)`` (``N >= n_samples``), ``x``, ``u``, ``costate``; ``stats.method ==
        "riccati"``, ``stats.objective = x0^T P(t0) x0 + 2 d(t0)^T x0 +
        c(t0)``, ``stats.extra`` with the integrators' details.

    Raises
    ------
    ValueError
        The problem is not linear-quadratic, has a fixed final state or input
        bounds, or a bad argument.
    ForwardSolveError
        An integration failed.

    Notes
    -----
    The samples are the uniform grid plus the step times of both
    integrations, so the quintic splines also resolve boundary layers of
    stiff problems, where the steps crowd.  Measured errors off the samples
    (tests): ``xdot = u``, cost ``x^2 + u^2`` over 4 s, state and input within
    1e-11 of the closed form; the same with cost ``x^2 + 1e-6 u^2`` over 5 s
    (a layer of width 1e-3 at ``t0``, Radau), 2e-13 relative.

    Examples
    --------
    >>> from invoc.systems import double_integrator
    >>> traj = solve_lq_problem(double_integrator(), [1.0, 1.0, 1.0], [1.0, 0.0])
    >>> traj.stats.method, traj.stats.success
    ('riccati', True)
    """
    if problem.terminal == "fixed":
        raise ValueError("method='riccati' solves free-final-state problems only "
                         "(p(tf) = 0, P(tf) = 0); this problem has terminal='fixed'. "
                         "Use method='collocation' or 'indirect'.")
    if problem.has_input_bounds:
        raise ValueError("method='riccati' cannot honour input_bounds (the Riccati "
                         "solution assumes an unconstrained input)")
    n_samples = check_int(n_samples, "n_samples", 6)
    c = problem.check_weights(weights)
    x0 = problem.check_state(x0, "x0")
    lq = lq_from_problem(problem, c)
    n, m = problem.n_states, problem.n_inputs
    t0, tf = problem.t0, problem.tf
    coefs = lq._bundle
    zero_n = np.zeros((n, n))
    ric = _solve_riccati_core(t0, tf, coefs, n, m, zero_n, np.zeros(n), 0.0, solve_ivp_kwargs)

    opts = _ivp_options(solve_ivp_kwargs)
    method = opts.pop("method")
    if method == "auto":
        method = ric.method
        if np.isfinite(ric.max_step) and "max_step" not in opts:
            # The closed loop's eigenvalues are within half the Riccati rate:
            # the same cap keeps DOP853's dense output (the samples) accurate.
            opts["max_step"] = ric.max_step
    Rinv = ric._Rinv
    nn = n * n
    ode = ric._ode

    def closed_loop(t, xv):
        A, B, _, R, S, _, r, w, _ = coefs.at(t)
        y = ode(t)
        P = y[:nn].reshape(n, n)
        P = 0.5 * (P + P.T)
        d = y[nn: nn + n]
        M = S.T + B.T @ P
        v = r + B.T @ d
        if Rinv is not None:
            u = -(Rinv @ (M @ xv + v))
        else:
            u = -np.linalg.solve(R, M @ xv + v)
        return A @ xv + B @ u + w

    def closed_loop_jac(t, xv):
        A, B, _, R, S, _, r, _, _ = coefs.at(t)
        y = ode(t)
        P = y[:nn].reshape(n, n)
        M = S.T + B.T @ (0.5 * (P + P.T))
        K = -(Rinv @ M) if Rinv is not None else -np.linalg.solve(R, M)
        return A + B @ K

    kwargs = dict(opts)
    if method in ("Radau", "BDF", "LSODA"):
        kwargs["jac"] = closed_loop_jac
    start = time.perf_counter()
    try:
        with np.errstate(over="raise", invalid="raise"):
            fwd = solve_ivp(closed_loop, (t0, tf), x0, method=method, dense_output=True,
                            **kwargs)
        fwd_ok, fwd_msg = bool(fwd.success), str(fwd.message)
    except (FloatingPointError, np.linalg.LinAlgError) as exc:
        fwd, fwd_ok, fwd_msg = None, False, str(exc)
    wall = time.perf_counter() - start + ric.wall_time

    t = None
    if fwd is not None and fwd.sol is not None and fwd.t.size >= 2:
        t_end = float(fwd.t[-1])
        # Samples: the uniform grid plus both integrators' own step times, so
        # that boundary layers of stiff problems (where the steps crowd) are
        # resolved by the interpolating splines too.
        t = _sample_times(np.linspace(t0, tf, int(n_samples)),
                          np.concatenate([fwd.t, ric._ode.ts]), t0, t_end)
        if t.size < 6:
            t = None
    if not fwd_ok and (raise_on_failure or t is None):
        raise ForwardSolveError(f"closed-loop integration ({method}) failed: {fwd_msg}",
                                status=fwd_msg, iterations=None if fwd is None else
                                int(fwd.t.size), method="riccati")
    X = fwd.sol(t).T
    X[0] = x0
    P, d, cc = ric._y(t)
    K, kff = ric._gains(t)
    U = np.einsum("nij,nj->ni", K, X) + kff
    p = 2.0 * (np.einsum("nij,nj->ni", P, X) + d)
    objective = float(x0 @ P[0] @ x0 + 2.0 * d[0] @ x0 + cc[0])
    stats = SolverStats(
        method="riccati", success=fwd_ok, status=fwd_msg if not fwd_ok else "success",
        iterations=None, wall_time=wall, objective=objective,
        extra={"riccati_method": ric.method, "riccati_nfev": ric.nfev,
               "riccati_steps": ric.n_steps, "stiffness": ric.stiffness,
               "forward_nfev": None if fwd is None else int(fwd.nfev),
               "n_samples": int(t.size), "time_varying": lq.time_varying,
               "riccati": ric})
    xi = make_interp_spline(t, X, k=5, axis=0)
    ui = make_interp_spline(t, U, k=5, axis=0)
    pi = make_interp_spline(t, p, k=5, axis=0)
    return Trajectory.from_interpolants(t, X, U, p, xi, ui, pi, stats=stats, quad_points=4)
