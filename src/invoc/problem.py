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

import warnings
from collections.abc import Callable, Hashable, Mapping, Sequence
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from ._cache import LRUCache
from ._validate import check_int

__all__ = ["OptimalControlProblem"]

_TERMINALS = ("free", "fixed")
_MAPPABLE = ("f", "phi", "jacobians", "hamiltonian", "pontryagin")

#: Entries :meth:`OptimalControlProblem.cache` keeps per group (least recently
#: used out first).  128 mapped Functions of every length a refined
#: ``solve_bvp`` mesh asks for, or 128 collocation meshes, are far more than
#: one fit uses and bound memory to tens of megabytes.
CACHE_SIZE = 128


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
        ``u1..um``, ``phi1..phik``.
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
    pontryagin : casadi.Function
        ``(t, x, u, p, c) -> (xdot, pdot, Hu, Huu, Hux, Hup, pdot_x, pdot_u,
        pdot_p)``.
    symbols : mapping
        The CasADi symbols and expressions the Functions are built from (see
        :attr:`symbols`), for solvers that derive further Functions.

    Notes
    -----
    The compile layer other modules build on is public and small:
    :attr:`symbols` (the traced expressions), :meth:`mapped` (a Function
    vectorized over N samples), :meth:`cache` (one bounded store for whatever
    a solver compiles for this problem) and :meth:`with_basis` (the same
    dynamics with another cost basis).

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
        n_states = check_int(n_states, "n_states", 1)
        n_inputs = check_int(n_inputs, "n_inputs", 1)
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
        f_expr = _as_column(dynamics(t, x, u), "dynamics")
        if f_expr.shape[0] != self.n_states:
            raise ValueError(f"dynamics returned {f_expr.shape[0]} components, "
                             f"expected n_states={self.n_states}")
        phi_expr = _as_column(basis(t, x, u), "basis")
        self.n_basis = int(phi_expr.shape[0])
        if isinstance(f_expr, ca.MX) or isinstance(phi_expr, ca.MX):
            raise ValueError("dynamics and basis must be built from the SX symbols they "
                             "receive (no MX expressions)")

        self.state_names = self._names(state_names, "x", self.n_states, "state_names")
        self.input_names = self._names(input_names, "u", self.n_inputs, "input_names")
        self.basis_names = self._names(basis_names, "phi", self.n_basis, "basis_names")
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
        self._compiled = LRUCache(CACHE_SIZE)
        self._symbol_table = MappingProxyType({"t": t, "x": x, "u": u, "p": p, "c": c,
                                               "f": f_expr, "phi": phi_expr})

    # ------------------------------------------------------------ compile layer
    @property
    def symbols(self) -> Mapping[str, ca.SX]:
        """The traced CasADi symbols and expressions (read-only mapping).

        Keys ``"t"`` (scalar), ``"x"`` (n), ``"u"`` (m), ``"p"`` (costate, n),
        ``"c"`` (weights, k) are the SX symbols; ``"f"`` (n) and ``"phi"`` (k)
        the dynamics and basis expressions in them.  Solvers that need a
        derived Function (a Newton step on ``H_u``, the LQ coefficients) build
        it from these and keep it with :meth:`cache`.
        """
        return self._symbol_table

    def cache(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The object compiled for this problem under ``key``, built by ``build()`` once.

        One bounded store for everything a solver compiles for the problem
        (an NLP transcription per mesh, mapped Functions per length, a block
        evaluator).  A tuple key's first element names its group (by
        convention the module, e.g. ``("collocation", mesh, options)``); each
        group keeps its :data:`CACHE_SIZE` most recently used entries, so
        keys that keep changing (a new length at every ``solve_bvp`` mesh, a
        new mesh per refinement) cannot grow memory without bound.
        """
        return self._compiled.get(key, build)

    def cache_count(self, group: Hashable) -> int:
        """Number of entries :meth:`cache` holds in ``group``."""
        return self._compiled.count(group)

    def mapped(self, name: str, n: int) -> ca.Function:
        """The Function ``name`` (``"f"``, ``"phi"``, ``"jacobians"``,
        ``"hamiltonian"``, ``"pontryagin"``) mapped over ``n`` samples.

        Built once per ``(name, n)`` and kept in :meth:`cache`: evaluating a
        1000-sample trajectory is then a single CasADi call.  Arguments are
        column-stacked: ``t (1, n)``, ``x (n_states, n)``, ...
        """
        if name not in _MAPPABLE:
            raise ValueError(f"name must be one of {_MAPPABLE}, got {name!r}")
        return self.cache(("mapped", name, int(n)), lambda: getattr(self, name).map(int(n)))

    def with_basis(self, basis: Callable, *, name: str | None = None,
                   basis_names: Sequence[str] | None = None) -> "OptimalControlProblem":
        """The same problem (dynamics, horizon, terminal condition, bounds, names)
        with the cost basis ``basis(t, x, u)`` instead.

        ``basis`` receives the same CasADi symbols as the dynamics.  To extend
        the basis rather than replace it, call the current one through
        :meth:`basis_function`: ``problem.with_basis(lambda t, x, u:
        [*problem.basis_function(t, x, u), extra])``.
        """
        return OptimalControlProblem(
            self._user_dynamics, basis, self.n_states, self.n_inputs, self.tf, t0=self.t0,
            terminal=self.terminal, input_bounds=self.input_bounds,
            state_names=self.state_names, input_names=self.input_names,
            basis_names=basis_names, name=name or self.name)

    def basis_function(self, t, x, u) -> list:
        """The user's basis ``phi(t, x, u)`` as a list of k scalar expressions."""
        expr = _as_column(self._user_basis(t, x, u), "basis")
        return [expr[i] for i in range(expr.shape[0])]

    def dynamics_function(self, t, x, u) -> list:
        """The user's dynamics ``f(t, x, u)`` as a list of n scalar expressions."""
        expr = _as_column(self._user_dynamics(t, x, u), "dynamics")
        return [expr[i] for i in range(expr.shape[0])]

    # Deprecated private spellings kept for code written before the compile
    # layer was public; they warn so that callers move to the public names.
    @property
    def _symbols(self):
        warnings.warn("OptimalControlProblem._symbols is deprecated; use .symbols",
                      DeprecationWarning, stacklevel=2)
        return self._symbol_table

    def _mapped(self, name: str, n: int) -> ca.Function:
        warnings.warn("OptimalControlProblem._mapped is deprecated; use .mapped",
                      DeprecationWarning, stacklevel=2)
        return self.mapped(name, n)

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
        c = np.asarray(weights, dtype=float)
        if c.ndim != 1 or c.shape[0] != self.n_basis:
            raise ValueError(f"{arg} must have length n_basis={self.n_basis}, "
                             f"got shape {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError(f"{arg} must be finite, got {c}")
        return c

    def check_state(self, x, arg: str) -> np.ndarray:
        """Return ``x`` as a finite float array of length n, or raise ValueError."""
        v = np.asarray(x, dtype=float)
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
    def _call_mapped(self, name: str, *columns: np.ndarray) -> list[np.ndarray]:
        n = columns[0].shape[1]
        out = self.mapped(name, n).call([ca.DM(col) for col in columns])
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
