"""The coefficients of a linear-quadratic problem as functions of time.

A Riccati right-hand side evaluates ``(A, B, Q, R, S, q, r, w, c0)`` at every
step; a :class:`CoefficientBundle` delivers them for one time (``at``, the
hot path: no validation) or for many (``many``, with a leading axis N).
Three sources: one constant or callable per coefficient
(:class:`SeparateCoefficients`, the arguments of
:func:`~invoc.riccati.solve_riccati`), the residual form ``||F z + G v + h||^2``
(:class:`FGHCoefficients`, :func:`~invoc.riccati.solve_riccati_fgh`), and one
CasADi Function of t (:class:`CasadiCoefficients`,
:func:`~invoc.forward.lqr.lq_from_problem`).  The helpers below validate user
coefficients once, at probe times.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .._cache import LRUCache

__all__ = ["CoefficientBundle", "SeparateCoefficients", "FGHCoefficients",
           "CasadiCoefficients", "check_tspan", "as_array", "probe", "coefficient",
           "check_positive_definite", "probe_times"]


# ---------------------------------------------------------------------------
# Coefficients: constant arrays or callables of t
# ---------------------------------------------------------------------------

class CoefficientBundle:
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


class SeparateCoefficients(CoefficientBundle):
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


class FGHCoefficients(CoefficientBundle):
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


class CasadiCoefficients(CoefficientBundle):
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

def check_tspan(tspan) -> tuple[float, float]:
    try:
        t0, tf = (float(v) for v in tspan)
    except (TypeError, ValueError):
        raise ValueError(f"tspan must be a pair (t0, tf) of numbers, got {tspan!r}") from None
    if not (math.isfinite(t0) and math.isfinite(tf)) or not tf > t0:
        raise ValueError(f"tspan must be finite with tf > t0, got ({t0}, {tf})")
    return t0, tf


def as_array(value, shape: tuple[int, ...], name: str, where: str = "") -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != shape:
        if a.size == 1 and all(s == 1 for s in shape):
            a = a.reshape(shape)
        else:
            raise ValueError(f"{name}{where} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}{where} must be finite")
    return a


def probe(value, name: str, t_probe: np.ndarray) -> tuple[list[np.ndarray], bool]:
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


def coefficient(value, shape, name, t_probe, *, symmetric=False):
    """Validate one coefficient (at the probe times when callable) and return the
    stored form: an ndarray, or a callable returning arrays of ``shape`` without
    further checks (a scalar-returning callable for a 1x1 shape is wrapped)."""
    vals, plain = probe(value, name, t_probe)
    checked = []
    for s, v in zip(t_probe if callable(value) else [None], vals):
        where = "" if s is None else f"({s:g})"
        a = as_array(v, shape, name, where)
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


def check_positive_definite(Rs, ts, what: str) -> None:
    for s, R in zip(ts, Rs):
        Rsym = 0.5 * (R + R.T)
        ev = np.linalg.eigvalsh(Rsym)
        scale = max(1.0, float(np.abs(ev).max()))
        if not ev.min() > 1e-13 * scale:
            at = "" if s is None else f" at t={s:g}"
            raise ValueError(f"{what} must be positive definite (eq. B.24){at}: smallest "
                             f"eigenvalue {ev.min():.3e}")


def probe_times(t0: float, tf: float, count: int = 11) -> np.ndarray:
    return np.linspace(t0, tf, count)
