"""The optimal control problem class of eq. (1.1).

An :class:`OptimalControlProblem` states, once and symbolically, the problem

.. math::

    \\min_{x, u} \\int_{t_0}^{t_f} c^T \\phi(t, x, u)\\, dt
    \\quad \\text{s.t.} \\quad \\dot x = f(t, x, u),\\;
    x(t_0) = x_0,\\; x(t_f) = x_f \\text{ (fixed) or free}

with known dynamics ``f`` and basis functions ``phi`` and weights ``c`` that
are either given (forward problem) or learned (inverse problem).  The user's
Python callables are traced once with CasADi symbols and compiled into CasADi
Functions together with every derivative the solvers need; evaluation along a
trajectory of ``N`` samples is then one vectorized call (``Function.map``).

Shape notation used throughout: ``t: (N,)``, ``x: (N, n)``, ``u: (N, m)``,
``phi: (N, k)``, Jacobians ``fx: (N, n, n)``, ``fu: (N, n, m)``,
``phix: (N, k, n)``, ``phiu: (N, k, m)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from ._validate import as_float_array, check_channel_names

__all__ = ["OptimalControlProblem"]

_TERMINALS = ("free", "fixed")


def _as_column(expr: Any, what: str) -> ca.SX:
    """Turn a user's return value (CasADi vector or list of scalars) into a column."""
    if isinstance(expr, (list, tuple)):
        if len(expr) == 0:
            raise ValueError(f"{what} returned an empty list")
        try:
            expr = ca.vertcat(*expr)
        except Exception as exc:  # CasADi raises NotImplementedError / RuntimeError
            raise ValueError(f"{what} returned a list that is not made of scalar "
                             f"expressions: {exc}") from exc
    elif isinstance(expr, (int, float, np.ndarray)):
        expr = ca.SX(np.atleast_1d(np.asarray(expr, dtype=float)))
    if not isinstance(expr, (ca.SX, ca.MX, ca.DM)):
        raise ValueError(f"{what} must return a CasADi expression or a list of scalar "
                         f"expressions, got {type(expr).__name__}")
    expr = ca.SX(expr) if isinstance(expr, ca.DM) else expr
    if expr.shape[1] != 1:
        if expr.shape[0] == 1:
            expr = expr.T
        else:
            raise ValueError(f"{what} must return a vector, got shape {expr.shape}")
    return expr


def _trace(fn: Callable, what: str, t, x, u):
    """Call a user's ``fn(t, x, u)`` on CasADi symbols; its errors become ValueError."""
    try:
        return fn(t, x, u)
    except Exception as exc:
        # CasADi reports x[5] on a 3-vector as an assertion deep in slice.cpp.
        detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else ""
        raise ValueError(f"{what}(t, x, u) raised {type(exc).__name__} while invoc traced it "
                         f"with symbols t (scalar), x ({x.shape[0]} states: x[0]..x["
                         f"{x.shape[0] - 1}]) and u ({u.shape[0]} inputs: u[0]..u["
                         f"{u.shape[0] - 1}]): {detail}") from exc


class OptimalControlProblem:
    """An optimal control problem with cost ``c^T phi(t, x, u)`` (eq. 1.1).

    Parameters
    ----------
    dynamics : callable
        ``f(t, x, u)`` receiving CasADi symbols (``t`` scalar, ``x`` an
        n-vector, ``u`` an m-vector) and returning the state derivative as a
        CasADi vector expression or a list of n scalar expressions.
    basis : callable
        ``phi(t, x, u)`` with the same arguments, returning the k basis
        functions (features).  May depend on ``t``.
    n_states, n_inputs : int
        Dimensions n and m.
    tf : float
        Final time (fixed).
    t0 : float, optional
        Initial time, default 0.
    terminal : {"free", "fixed"}
        Whether the final state is free (costate ``p(tf) = 0``) or fixed to a
        given ``xf``.
    input_bounds : (array_like, array_like), optional
        Lower and upper bounds on ``u`` (``-inf``/``inf`` allowed).  Honoured
        by the collocation solver; the indirect solver and the residual IOC
        method assume an unconstrained input.
    state_names, input_names, basis_names : sequence of str, optional
        Names used in files, tables and plots.  Defaults ``x1..xn``,
        ``u1..um``, ``phi1..phik``.  State and input names are column names
        of observation files, so they must be distinct across states and
        inputs, non-empty, without surrounding whitespace or control
        characters, not ``t`` or ``trajectory`` and not starting with ``#``
        (ValueError otherwise).
    name : str, optional
        A label for messages.

    Attributes
    ----------
    n_basis : int
        Number of basis functions k.
    f, phi : casadi.Function
        ``(t, x, u) -> f`` and ``(t, x, u) -> phi``.
    jacobians : casadi.Function
        ``(t, x, u) -> (fx, fu, phix, phiu)``.
    hamiltonian : casadi.Function
        ``(t, x, u, p, c) -> H = c^T phi + p^T f``.

    Examples
    --------
    The kinematic unicycle of eq. (2.48) with ``Q, R`` diagonal:

    >>> import casadi as ca
    >>> from invoc import OptimalControlProblem
    >>> problem = OptimalControlProblem(
    ...     dynamics=lambda t, x, u: [ca.cos(x[2]), ca.sin(x[2]), u[0]],
    ...     basis=lambda t, x, u: [x[0]**2, x[1]**2, x[2]**2, u[0]**2],
    ...     n_states=3, n_inputs=1, tf=10.0, terminal="free")
    >>> problem.n_basis
    4
    """

    def __init__(self, dynamics: Callable, basis: Callable, n_states: int, n_inputs: int,
                 tf: float, *, t0: float = 0.0, terminal: str = "free",
                 input_bounds: tuple[Sequence[float], Sequence[float]] | None = None,
                 state_names: Sequence[str] | None = None,
                 input_names: Sequence[str] | None = None,
                 basis_names: Sequence[str] | None = None,
                 name: str | None = None):
        if not callable(dynamics):
            raise ValueError("dynamics must be callable as f(t, x, u)")
        if not callable(basis):
            raise ValueError("basis must be callable as phi(t, x, u)")
        for arg, val in (("n_states", n_states), ("n_inputs", n_inputs)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
                raise ValueError(f"{arg} must be a positive integer, got {val!r}")
        t0, tf = float(t0), float(tf)
        if not (np.isfinite(t0) and np.isfinite(tf)):
            raise ValueError(f"t0 and tf must be finite, got t0={t0}, tf={tf}")
        if not tf > t0:
            raise ValueError(f"tf must be greater than t0, got t0={t0}, tf={tf}")
        if terminal not in _TERMINALS:
            raise ValueError(f"terminal must be one of {_TERMINALS}, got {terminal!r}")

        self.n_states = int(n_states)
        self.n_inputs = int(n_inputs)
        self.t0 = t0
        self.tf = tf
        self.terminal = terminal
        self.name = name or "problem"
        self._user_dynamics = dynamics
        self._user_basis = basis

        t = ca.SX.sym("t")
        x = ca.SX.sym("x", self.n_states)
        u = ca.SX.sym("u", self.n_inputs)
        f_expr = _as_column(_trace(dynamics, "dynamics", t, x, u), "dynamics")
        if f_expr.shape[0] != self.n_states:
            raise ValueError(f"dynamics returned {f_expr.shape[0]} components, "
                             f"expected n_states={self.n_states}")
        phi_expr = _as_column(_trace(basis, "basis", t, x, u), "basis")
        self.n_basis = int(phi_expr.shape[0])
        if isinstance(f_expr, ca.MX) or isinstance(phi_expr, ca.MX):
            raise ValueError("dynamics and basis must be built from the SX symbols they "
                             "receive (no MX expressions)")

        self.state_names = self._names(state_names, "x", self.n_states, "state_names")
        self.input_names = self._names(input_names, "u", self.n_inputs, "input_names")
        self.basis_names = self._names(basis_names, "phi", self.n_basis, "basis_names")
        check_channel_names(self.state_names, self.input_names)
        self.input_bounds = self._bounds(input_bounds)

        p = ca.SX.sym("p", self.n_states)
        c = ca.SX.sym("c", self.n_basis)
        try:
            self.f = ca.Function("f", [t, x, u], [f_expr], ["t", "x", "u"], ["f"])
            self.phi = ca.Function("phi", [t, x, u], [phi_expr], ["t", "x", "u"], ["phi"])
        except RuntimeError as exc:
            raise ValueError("dynamics and basis may depend only on their arguments "
                             f"(t, x, u): {exc}") from exc
        self.jacobians = ca.Function(
            "jacobians", [t, x, u],
            [ca.jacobian(f_expr, x), ca.jacobian(f_expr, u),
             ca.jacobian(phi_expr, x), ca.jacobian(phi_expr, u)],
            ["t", "x", "u"], ["fx", "fu", "phix", "phiu"])
        H = ca.dot(c, phi_expr) + ca.dot(p, f_expr)
        Hx, Hu = ca.gradient(H, x), ca.gradient(H, u)
        self.hamiltonian = ca.Function("H", [t, x, u, p, c], [H],
                                       ["t", "x", "u", "p", "c"], ["H"])
        # The Pontryagin system and its derivatives, for the indirect solver and
        # the second-order (conjugate point) test.
        self.pontryagin = ca.Function(
            "pontryagin", [t, x, u, p, c],
            [f_expr, -Hx, Hu, ca.jacobian(Hu, u), ca.jacobian(Hu, x), ca.jacobian(Hu, p),
             ca.jacobian(-Hx, x), ca.jacobian(-Hx, u), ca.jacobian(-Hx, p)],
            ["t", "x", "u", "p", "c"],
            ["xdot", "pdot", "Hu", "Huu", "Hux", "Hup", "pdot_x", "pdot_u", "pdot_p"])
        self._map_cache: dict[tuple[str, int], ca.Function] = {}
        self._symbols = {"t": t, "x": x, "u": u, "p": p, "c": c,
                         "f": f_expr, "phi": phi_expr}

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _names(names, prefix, count, arg):
        if names is None:
            return tuple(f"{prefix}{i + 1}" for i in range(count))
        names = tuple(str(s) for s in names)
        if len(names) != count:
            raise ValueError(f"{arg} has {len(names)} entries, expected {count}")
        if len(set(names)) != count:
            raise ValueError(f"{arg} must be distinct, got {names}")
        return names

    def _bounds(self, bounds):
        m = self.n_inputs
        if bounds is None:
            return np.full(m, -np.inf), np.full(m, np.inf)
        try:
            lb, ub = bounds
        except (TypeError, ValueError):
            raise ValueError("input_bounds must be a pair (lower, upper)") from None
        lb = np.broadcast_to(np.asarray(lb, dtype=float), (m,)).copy()
        ub = np.broadcast_to(np.asarray(ub, dtype=float), (m,)).copy()
        if np.any(np.isnan(lb)) or np.any(np.isnan(ub)) or np.any(lb > ub):
            raise ValueError(f"input_bounds must satisfy lower <= upper, got {lb}, {ub}")
        return lb, ub

    @property
    def has_input_bounds(self) -> bool:
        lb, ub = self.input_bounds
        return bool(np.any(np.isfinite(lb)) or np.any(np.isfinite(ub)))

    def __repr__(self) -> str:
        return (f"OptimalControlProblem(name={self.name!r}, n_states={self.n_states}, "
                f"n_inputs={self.n_inputs}, n_basis={self.n_basis}, t0={self.t0}, "
                f"tf={self.tf}, terminal={self.terminal!r})")

    # ------------------------------------------------------------- validation
    def check_weights(self, weights, arg: str = "weights") -> np.ndarray:
        """Return ``weights`` as a float array of length k, or raise ValueError."""
        c = as_float_array(weights, arg)
        if c.ndim != 1 or c.shape[0] != self.n_basis:
            raise ValueError(f"{arg} must have length n_basis={self.n_basis}, "
                             f"got shape {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError(f"{arg} must be finite, got {c}")
        return c

    def check_state(self, x, arg: str) -> np.ndarray:
        """Return ``x`` as a finite float array of length n, or raise ValueError."""
        v = as_float_array(x, arg)
        if v.ndim != 1 or v.shape[0] != self.n_states:
            raise ValueError(f"{arg} must have length n_states={self.n_states}, "
                             f"got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{arg} must be finite, got {v}")
        return v

    def check_boundary(self, x0, xf) -> tuple[np.ndarray, np.ndarray | None]:
        """Validated ``(x0, xf)``: ``xf`` required for a fixed, None for a free endpoint."""
        x0 = self.check_state(x0, "x0")
        if self.terminal == "fixed":
            if xf is None:
                raise ValueError("xf is required when problem.terminal == 'fixed'")
            return x0, self.check_state(xf, "xf")
        if xf is not None:
            raise ValueError("xf must be None when problem.terminal == 'free' "
                             "(the final state is free)")
        return x0, None

    # ------------------------------------------------------ vectorized evaluation
    def _mapped(self, name: str, n: int) -> ca.Function:
        # One mapped Function per (function, length), built once: evaluating a
        # 1000-sample trajectory is then a single CasADi call.
        # Bounded, least recently used first out: solve_bvp asks for a new
        # length at every mesh it tries.
        key = (name, n)
        fn = self._map_cache.pop(key, None)
        if fn is None:
            fn = getattr(self, name).map(n)
        self._map_cache[key] = fn
        while len(self._map_cache) > 128:
            self._map_cache.pop(next(iter(self._map_cache)))
        return fn

    def _call_mapped(self, name: str, *columns: np.ndarray) -> list[np.ndarray]:
        n = columns[0].shape[1]
        out = self._mapped(name, n).call([ca.DM(col) for col in columns])
        return [np.asarray(o) for o in out]

    def _stack_args(self, t, x, u):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x = np.asarray(x, dtype=float).reshape(t.shape[0], self.n_states)
        u = np.asarray(u, dtype=float).reshape(t.shape[0], self.n_inputs)
        return t[None, :], x.T, u.T

    def eval_dynamics(self, t, x, u) -> np.ndarray:
        """``f`` along samples: ``t (N,), x (N, n), u (N, m) -> (N, n)``."""
        (out,) = self._call_mapped("f", *self._stack_args(t, x, u))
        return out.T

    def eval_basis(self, t, x, u) -> np.ndarray:
        """``phi`` along samples: ``t (N,), x (N, n), u (N, m) -> (N, k)``."""
        (out,) = self._call_mapped("phi", *self._stack_args(t, x, u))
        return out.T

    def eval_jacobians(self, t, x, u) -> dict[str, np.ndarray]:
        """Jacobians along samples.

        Returns a dict with ``fx (N, n, n)``, ``fu (N, n, m)``,
        ``phix (N, k, n)``, ``phiu (N, k, m)``.
        """
        args = self._stack_args(t, x, u)
        N = args[0].shape[1]
        outs = self._call_mapped("jacobians", *args)
        names = ("fx", "fu", "phix", "phiu")
        return {name: _unstack(o, N) for name, o in zip(names, outs)}

    def eval_pontryagin(self, t, x, u, p, weights) -> dict[str, np.ndarray]:
        """Pontryagin quantities along samples, each with a leading axis N.

        Keys: ``xdot (N, n)``, ``pdot (N, n)``, ``Hu (N, m)``, ``Huu (N, m, m)``,
        ``Hux (N, m, n)``, ``Hup (N, m, n)``, ``pdot_x (N, n, n)``,
        ``pdot_u (N, n, m)``, ``pdot_p (N, n, n)``.
        """
        tt, xx, uu = self._stack_args(t, x, u)
        N = tt.shape[1]
        pp = np.asarray(p, dtype=float).reshape(N, self.n_states).T
        cc = np.repeat(np.asarray(weights, dtype=float).reshape(-1, 1), N, axis=1)
        outs = self._call_mapped("pontryagin", tt, xx, uu, pp, cc)
        names = self.pontryagin.name_out()
        res = {}
        for name, o in zip(names, outs):
            res[name] = o.T if name in ("xdot", "pdot", "Hu") else _unstack(o, N)
        return res


def _unstack(hcat: np.ndarray, N: int) -> np.ndarray:
    """``[M_0 | M_1 | ... ]`` of shape ``(r, N*c)`` -> array ``(N, r, c)``."""
    r, nc = hcat.shape
    return hcat.reshape(r, N, nc // N).transpose(1, 0, 2)
