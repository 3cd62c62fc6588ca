"""The optimal control problem class of eq. (1.1).

An :class:`OptimalControlProblem` states, once and symbolically, the problem

.. math::

    \\min_{x, u} \\int_{t_0}^{t_f} c^T \\phi(t, x, u)\\, dt
    \\quad \\text{s.t.} \\quad \\dot x = f(t, x, u),\\;
    x(t_0) = x_0,\\; x_i(t_f) = x_{f,i} \\text{ for the fixed components } i

with known dynamics ``f`` and basis functions ``phi`` and weights ``c`` that
are either given (forward problem) or learned (inverse problem).  Each
component of the final state is either fixed to a given value or free, and the
final time ``t_f`` is either given or free within bounds (chosen optimally).  The user's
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
from ._casadi_buffers import BufferedFunction, buffered_per_thread
from ._validate import (as_float_array, check_channel_names, check_input_bounds, check_int,
                        check_names, same_time)

__all__ = ["OptimalControlProblem"]

_TERMINALS = ("free", "fixed")
_MAPPABLE = ("f", "phi", "jacobians", "hamiltonian", "pontryagin")

#: Entries :meth:`OptimalControlProblem.cache` keeps per group (least recently
#: used out first).  128 mapped Functions of every length a refined
#: ``solve_bvp`` mesh asks for, or 128 collocation meshes, are far more than
#: one fit uses and bound memory to tens of megabytes.
CACHE_SIZE = 128
FREE = "free"


def _terminal_spec(terminal, n: int) -> tuple[Any, np.ndarray]:
    """``terminal`` as given -> (canonical form, fixed mask (n,) bool).

    The canonical form is ``"free"`` or ``"fixed"`` when every component
    agrees, else a tuple of n such words.
    """
    if isinstance(terminal, str):
        if terminal not in _TERMINALS:
            raise ValueError(f"terminal must be 'free', 'fixed' or a sequence of n_states={n} "
                             f"of those words, got {terminal!r}")
        return terminal, np.full(n, terminal == "fixed")
    try:
        words = list(terminal)
    except TypeError:
        raise ValueError(f"terminal must be 'free', 'fixed' or a sequence of n_states={n} "
                         f"of those words, got {terminal!r}") from None
    if len(words) != n:
        raise ValueError(f"terminal has {len(words)} entries, expected one per state "
                         f"(n_states={n})")
    for i, w in enumerate(words):
        if not isinstance(w, str) or w not in _TERMINALS:
            raise ValueError(f"terminal[{i}] must be 'free' or 'fixed', got {w!r}")
    mask = np.array([w == "fixed" for w in words])
    if mask.all() or not mask.any():
        return words[0], mask
    return tuple(words), mask


def _final_time_spec(t0: float, tf, tf_bounds) -> tuple[float | None, tuple | None]:
    """``(tf, tf_bounds)`` validated: a number and None, or None and ``(lo, hi)``."""
    if isinstance(tf, str):
        if tf != FREE:
            raise ValueError(f"tf must be a number or 'free', got {tf!r}")
        if tf_bounds is None:
            raise ValueError("tf='free' needs tf_bounds=(lo, hi), the interval in which "
                             "the final time is chosen")
        try:
            lo, hi = (float(v) for v in tf_bounds)
        except (TypeError, ValueError):
            raise ValueError(f"tf_bounds must be a pair of numbers (lo, hi), got "
                             f"{tf_bounds!r}") from None
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(f"tf_bounds must be finite, got ({lo}, {hi})")
        if not t0 < lo < hi:
            raise ValueError(f"tf_bounds must satisfy t0 < lo < hi, got t0={t0}, "
                             f"tf_bounds=({lo}, {hi})")
        return None, (lo, hi)
    if tf_bounds is not None:
        raise ValueError("tf_bounds is only for tf='free' (the final time is given)")
    if isinstance(tf, bool):
        raise ValueError(f"tf must be a number or 'free', got {tf!r}")
    try:
        tf = float(tf)
    except (TypeError, ValueError):
        raise ValueError(f"tf must be a number or 'free', got {tf!r}") from None
    if not np.isfinite(tf):
        raise ValueError(f"t0 and tf must be finite, got t0={t0}, tf={tf}")
    if not tf > t0:
        raise ValueError(f"tf must be greater than t0, got t0={t0}, tf={tf}")
    return tf, None


def as_column(expr: Any, what: str) -> ca.SX:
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
    tf : float or "free"
        Final time: a number (given), or ``"free"``: chosen optimally in
        ``tf_bounds`` (then ``H(tf) = 0``, and ``H = 0`` along the whole
        trajectory when ``f`` and ``phi`` do not depend on ``t``).
    t0 : float, optional
        Initial time, default 0.
    terminal : "free", "fixed" or sequence of n of these
        Per state component: fixed to the given ``xf[i]`` at ``tf``, or free
        (costate ``p_i(tf) = 0``).  The single words mean every component.
    tf_bounds : (float, float), optional
        ``(lo, hi)`` with ``t0 < lo < hi``; required with ``tf="free"``,
        forbidden otherwise.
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
    terminal : str or tuple of str
        ``"free"``, ``"fixed"``, or one word per component when they differ.
    terminal_fixed : ndarray of bool, shape (n,)
        Which final-state components are fixed.
    tf : float or None
        The final time, None when it is free.
    tf_bounds : (float, float) or None
        Bounds of a free final time.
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

    A free final time, with the final position fixed and the velocity free:

    >>> walker = OptimalControlProblem(
    ...     dynamics=lambda t, x, u: [x[1], u[0]],
    ...     basis=lambda t, x, u: [1, u[0]**2],
    ...     n_states=2, n_inputs=1, tf="free", tf_bounds=(0.1, 10.0),
    ...     terminal=["fixed", "free"])
    >>> walker.free_final_time, walker.terminal
    (True, ('fixed', 'free'))
    """

    def __init__(self, dynamics: Callable, basis: Callable, n_states: int, n_inputs: int,
                 tf: float | str, *, t0: float = 0.0, terminal="free",
                 tf_bounds: tuple[float, float] | None = None,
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
        t0 = float(t0)
        if not np.isfinite(t0):
            raise ValueError(f"t0 and tf must be finite, got t0={t0}, tf={tf}")
        tf, tf_bounds = _final_time_spec(t0, tf, tf_bounds)
        terminal, fixed_mask = _terminal_spec(terminal, int(n_states))
        fixed_mask.setflags(write=False)

        self.n_states = int(n_states)
        self.n_inputs = int(n_inputs)
        self.t0 = t0
        self.tf = tf
        self.tf_bounds = tf_bounds
        self.terminal = terminal
        self.terminal_fixed = fixed_mask
        self.name = name or "problem"
        self._user_dynamics = dynamics
        self._user_basis = basis

        t = ca.SX.sym("t")
        x = ca.SX.sym("x", self.n_states)
        u = ca.SX.sym("u", self.n_inputs)
        f_expr = as_column(_trace(dynamics, "dynamics", t, x, u), "dynamics")
        if f_expr.shape[0] != self.n_states:
            raise ValueError(f"dynamics returned {f_expr.shape[0]} components, "
                             f"expected n_states={self.n_states}")
        phi_expr = as_column(_trace(basis, "basis", t, x, u), "basis")
        self.n_basis = int(phi_expr.shape[0])
        if isinstance(f_expr, ca.MX) or isinstance(phi_expr, ca.MX):
            raise ValueError("dynamics and basis must be built from the SX symbols they "
                             "receive (no MX expressions)")

        self.state_names = check_names(state_names, "x", self.n_states, "state_names")
        self.input_names = check_names(input_names, "u", self.n_inputs, "input_names")
        self.basis_names = check_names(basis_names, "phi", self.n_basis, "basis_names")
        check_channel_names(self.state_names, self.input_names)
        self.input_bounds = check_input_bounds(input_bounds, self.n_inputs)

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

    def cache(self, key: Hashable, build: Callable[[], Any], *, size: int | None = None) -> Any:
        """The object compiled for this problem under ``key``, built by ``build()`` once.

        One bounded store for everything a solver compiles for the problem
        (an NLP transcription per mesh, mapped Functions per length, a block
        evaluator).  A tuple key's first element names its group (by
        convention the module, e.g. ``("collocation", mesh, options)``); each
        group keeps its :data:`CACHE_SIZE` most recently used entries, so
        keys that keep changing (a new length at every ``solve_bvp`` mesh, a
        new mesh per refinement) cannot grow memory without bound; ``size``
        bounds a group of large entries more tightly.
        """
        return self._compiled.get(key, build, size)

    def cache_count(self, group: Hashable) -> int:
        """Number of entries :meth:`cache` holds in ``group``."""
        return self._compiled.count(group)

    def clear_cache(self, group: Hashable | None = None) -> None:
        """Drop what :meth:`cache` holds (all of it, or one group): the next
        solve builds afresh."""
        self._compiled.clear(group)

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
        free = self.tf is None
        return OptimalControlProblem(
            self._user_dynamics, basis, self.n_states, self.n_inputs,
            "free" if free else self.tf, t0=self.t0, terminal=self.terminal,
            tf_bounds=self.tf_bounds if free else None, input_bounds=self.input_bounds,
            state_names=self.state_names, input_names=self.input_names,
            basis_names=basis_names, name=name or self.name)

    def basis_function(self, t, x, u) -> list:
        """The user's basis ``phi(t, x, u)`` as a list of k scalar expressions."""
        expr = as_column(self._user_basis(t, x, u), "basis")
        return [expr[i] for i in range(expr.shape[0])]

    def dynamics_function(self, t, x, u) -> list:
        """The user's dynamics ``f(t, x, u)`` as a list of n scalar expressions."""
        expr = as_column(self._user_dynamics(t, x, u), "dynamics")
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

    # ----------------------------------------------------------------- pickling
    def __getstate__(self) -> dict:
        """The problem's definition, without its compiled layer.

        CasADi's SX expressions do not pickle, and the user's callables are
        often lambdas, which the standard pickle cannot send.  So a pickle
        holds the constructor's arguments with the dynamics and basis as
        CasADi-serialized Functions (:class:`_TracedCallable`), plus any
        attribute set on the instance after construction; unpickling traces
        those Functions again (a few milliseconds) and the caches start
        empty, refilled on first use.  The Functions, their derivatives and
        hence every result are the same as the original problem's.
        """
        free = self.tf is None
        definition = {
            "dynamics": _TracedCallable.of(self._user_dynamics, self.f),
            "basis": _TracedCallable.of(self._user_basis, self.phi),
            "n_states": self.n_states, "n_inputs": self.n_inputs,
            "tf": FREE if free else self.tf, "t0": self.t0, "terminal": self.terminal,
            "tf_bounds": self.tf_bounds if free else None,
            "input_bounds": self.input_bounds, "state_names": self.state_names,
            "input_names": self.input_names, "basis_names": self.basis_names,
            "name": self.name}
        extra = {key: value for key, value in self.__dict__.items()
                 if key not in _CONSTRUCTED}
        return {"definition": definition, "extra": extra}

    def __setstate__(self, state: dict) -> None:
        self.__init__(**state["definition"])
        self.__dict__.update(state["extra"])

    # ------------------------------------------------------------------ helpers

    @property
    def free_final_time(self) -> bool:
        """True when the final time is chosen optimally (``tf="free"``)."""
        return self.tf is None

    @property
    def terminal_free(self) -> np.ndarray:
        """Which final-state components are free, shape (n,) bool (``p_i(tf) = 0``)."""
        return ~self.terminal_fixed

    @property
    def time_invariant(self) -> bool:
        """True when neither ``f`` nor ``phi`` depends on ``t`` (then ``H`` is constant)."""
        s = self.symbols
        return not (ca.depends_on(s["f"], s["t"]) or ca.depends_on(s["phi"], s["t"]))

    @property
    def has_input_bounds(self) -> bool:
        lb, ub = self.input_bounds
        return bool(np.any(np.isfinite(lb)) or np.any(np.isfinite(ub)))

    def __repr__(self) -> str:
        return (f"OptimalControlProblem(name={self.name!r}, n_states={self.n_states}, "
                f"n_inputs={self.n_inputs}, n_basis={self.n_basis}, t0={self.t0}, "
                f"tf={'free' if self.tf is None else self.tf}"
                + (f", tf_bounds={self.tf_bounds}" if self.tf is None else "")
                + f", terminal={self.terminal!r})")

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
        """Validated ``(x0, xf)``.

        ``xf`` is required when some final-state component is fixed and must
        be None when all are free.  With a per-component terminal condition
        ``xf`` has length n and only its fixed components are read (the
        others may be NaN); they come back as NaN.
        """
        x0 = self.check_state(x0, "x0")
        if self.terminal == "fixed":
            if xf is None:
                raise ValueError("xf is required when problem.terminal == 'fixed'")
            return x0, self.check_state(xf, "xf")
        if self.terminal == "free":
            if xf is not None:
                raise ValueError("xf must be None when problem.terminal == 'free' "
                                 "(the final state is free)")
            return x0, None
        if xf is None:
            fixed = [self.state_names[i] for i in np.flatnonzero(self.terminal_fixed)]
            raise ValueError(f"xf is required: the final value of {', '.join(fixed)} is fixed "
                             f"(problem.terminal = {self.terminal})")
        v = np.array(xf, dtype=float)
        if v.ndim != 1 or v.shape[0] != self.n_states:
            raise ValueError(f"xf must have length n_states={self.n_states} (entries of "
                             f"free components are ignored), got shape {v.shape}")
        bad = self.terminal_fixed & ~np.isfinite(v)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"xf[{i}] ({self.state_names[i]}, a fixed final component) "
                             f"must be finite, got {v[i]}")
        v[~self.terminal_fixed] = np.nan
        return x0, v

    def horizon_of(self, traj, arg: str = "trajectory") -> tuple[float, float]:
        """The horizon ``(t0, tf)`` an observation or solution must span.

        For a fixed final time, the problem's (``traj`` must span it; raises
        ValueError otherwise); for a free final time, the trajectory's own end
        (which must lie in ``tf_bounds``).
        """
        t0, tf = float(traj.t[0]), float(traj.t[-1])
        if self.tf is None:
            lo, hi = self.tf_bounds
            span = hi - self.t0
            # IPOPT honours bounds up to a relative 1e-8 relaxation.
            if not same_time(t0, self.t0, span) or not (lo - 1e-7 * span <= tf
                                                        <= hi + 1e-7 * span):
                raise ValueError(f"{arg} spans [{t0}, {tf}], but the problem starts at "
                                 f"t0={self.t0} and its free final time lies in "
                                 f"tf_bounds={self.tf_bounds}")
            return self.t0, tf
        span = self.tf - self.t0
        if not (same_time(t0, self.t0, span) and same_time(tf, self.tf, span)):
            raise ValueError(f"{arg} spans [{t0:.10g}, {tf:.10g}], but the problem's horizon "
                             f"is [{self.t0:.10g}, {self.tf:.10g}]")
        return self.t0, self.tf

    # ------------------------------------------------------ vectorized evaluation
    def _call_mapped(self, name: str, *columns: np.ndarray) -> list[np.ndarray]:
        """``mapped(name, n)`` at ``columns`` (each ``(dim, n)``): ``(rows, n)`` arrays."""
        n = int(columns[0].shape[1])
        fn = self.mapped(name, n)
        buffered = buffered_per_thread(self.cache, ("mapped_buffered", name, n), fn)
        if not buffered.dense_out:
            return call_dm(fn, columns)
        return call_buffered(buffered, columns)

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


def call_dm(fn: ca.Function, columns) -> list[np.ndarray]:
    """``fn`` at dense ``columns`` through CasADi DMs; dense ``(rows, cols)`` results."""
    # C-contiguous input takes CasADi's fast conversion path (a transposed
    # view was 5-10 times slower: most of the time of a 1000-sample call).
    out = fn.call([ca.DM(np.ascontiguousarray(col, dtype=float)) for col in columns])
    return [np.asarray(o) for o in out]


def call_buffered(buffered: BufferedFunction, columns) -> list[np.ndarray]:
    """:func:`call_dm` through CasADi's buffer interface (no DM conversions).

    The buffers are column-major, the memory of the transposed arrays.  The
    results are copied into the C-ordered layout :func:`call_dm` returns, so
    that every computation downstream sees the same arrays (a different
    layout can change the order of a BLAS or pairwise reduction, hence its
    last bits).  Measured: 0.4 ms less per call on the 320-sample dynamics
    check of a forward solve on Table 2.1's systems (0.46 against 0.07 ms on
    the unicycle).
    """
    out = buffered(*(np.asarray(col, dtype=float).T for col in columns))
    return [np.ascontiguousarray(res.reshape(cols, rows).T)
            for res, (rows, cols) in zip(out, buffered.shapes_out)]


class _TracedCallable:
    """A user's ``f(t, x, u)`` as the CasADi Function it was traced into; it pickles.

    Called with CasADi symbols it returns the same expression graph the
    user's callable built (a Function called on SX inlines its algorithm),
    so a problem rebuilt from it compiles the same Functions.
    """

    __slots__ = ("function",)

    def __init__(self, function: ca.Function):
        self.function = function

    @classmethod
    def of(cls, user: Callable, function: ca.Function) -> "_TracedCallable":
        # A problem unpickled once and pickled again keeps the first wrapper.
        return user if isinstance(user, cls) else cls(function)

    def __call__(self, t, x, u):
        return self.function(t, x, u)

    def __getstate__(self):
        return self.function.serialize()

    def __setstate__(self, blob):
        self.function = ca.Function.deserialize(blob)


#: Attributes :meth:`OptimalControlProblem.__init__` sets (rebuilt on
#: unpickling); any other instance attribute travels in the pickle as it is.
_CONSTRUCTED = frozenset({
    "n_states", "n_inputs", "t0", "tf", "tf_bounds", "terminal", "terminal_fixed", "name",
    "_user_dynamics", "_user_basis", "n_basis", "state_names", "input_names", "basis_names",
    "input_bounds", "f", "phi", "jacobians", "hamiltonian", "pontryagin", "_compiled",
    "_symbol_table"})


def _unstack(hcat: np.ndarray, N: int) -> np.ndarray:
    """``[M_0 | M_1 | ... ]`` of shape ``(r, N*c)`` -> array ``(N, r, c)``."""
    r, nc = hcat.shape
    return hcat.reshape(r, N, nc // N).transpose(1, 0, 2)
