"""Discrete-time optimal control problems and trajectories (appendices C and D).

A :class:`DiscreteOptimalControlProblem` states

.. math::

    \\min_{u_0..u_{T-1}} \\sum_{k=0}^{T-1} c^T \\phi(k, x_k, u_k) + c^T \\phi_T(x_T)
    \\quad\\text{s.t.}\\quad x_{k+1} = F(k, x_k, u_k),\\; x_0 \\text{ given},\\;
    x_T \\text{ free (default) or fixed}

with the stage basis ``phi`` and the terminal basis ``phi_T`` sharing the
weights ``c`` (a feature without a terminal part has a zero there).  The
user's callables are traced once with CasADi symbols, as for the continuous
:class:`~invoc.problem.OptimalControlProblem`; the solvers
(:mod:`invoc.forward.ddp`, :mod:`invoc.forward.direct_discrete`) and the IOC
methods (:mod:`invoc.ioc.discrete_residual`, :mod:`invoc.ioc.discrete_eiv`)
compile what they need from the stored symbols.

A :class:`DiscreteTrajectory` holds ``x: (T+1, n)``, ``u: (T, m)`` and
optionally the costate ``lambda: (T+1, n)`` in the convention of the discrete
Hamiltonian ``H_k = c^T phi(k, x_k, u_k) + lambda_{k+1}^T F(k, x_k, u_k)``, so
that ``lambda_k = dH_k/dx_k`` and ``dH_k/du_k = 0`` along an unconstrained
optimum (the discrete Pontryagin conditions), and ``lambda_T = c^T d phi_T/dx``
for a free final state.

:func:`discretize` turns a continuous problem into a discrete one (explicit
Euler or classical Runge-Kutta with the input held over each step), so that
the system zoo serves both.

Stage-varying known data (a reference to track, a time-varying load) enter
through ``parameters``, an array ``(T+1, q)`` whose row ``k`` the callables
receive as a fourth argument.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from .problem import OptimalControlProblem, as_column
from .trajectory import SolverStats
from ._validate import check_input_bounds, check_names

__all__ = ["DiscreteOptimalControlProblem", "DiscreteTrajectory", "discretize", "SCHEMES"]

_TERMINALS = ("free", "fixed")
#: Discretization schemes of :func:`discretize`.
SCHEMES = ("euler", "rk4")


class DiscreteOptimalControlProblem:
    """A discrete-time optimal control problem with cost ``c^T (sum_k phi_k + phi_T)``.

    Parameters
    ----------
    dynamics : callable
        ``F(k, x, u)`` (or ``F(k, x, u, p)`` with ``parameters``) receiving
        CasADi symbols (``k`` a scalar stage index, ``x`` an n-vector, ``u``
        an m-vector) and returning the next state ``x_{k+1}``.
    basis : callable
        ``phi(k, x, u)`` (or with ``p``): the k stage features.
    n_states, n_inputs : int
        Dimensions n and m.
    horizon : int
        Number of stages T (inputs ``u_0..u_{T-1}``, states ``x_0..x_T``).
    terminal_basis : callable, optional
        ``phi_T(x)`` (or ``phi_T(x, p)``): the terminal features, of the same
        length as ``basis`` and weighted by the same ``c``; zero where a
        feature has no terminal part.  Default: no terminal cost.
    terminal : {"free", "fixed"}
        Whether ``x_T`` is free (default) or fixed to a given ``xf``.
    input_bounds : (array_like, array_like), optional
        Box ``lb <= u_k <= ub`` (``+-inf`` allowed); honoured by every forward
        solver (box-DDP for ``"ddp"``/``"ilqr"``).  The IOC methods assume
        the bounds inactive along the observations.
    dt : float, optional
        Sampling period; only used for time stamps (``DiscreteTrajectory.t``)
        and by :func:`discretize`.
    t0 : float
        Time of stage 0 (time stamps only).
    parameters : array_like (T+1, q), optional
        Known stage data; row ``k`` is passed to the callables of stage ``k``,
        row ``T`` to ``terminal_basis``.
    state_names, input_names, basis_names : sequence of str, optional
    name : str, optional

    Attributes
    ----------
    n_basis : int
    F, phi : casadi.Function
        ``(k, x, u, p) -> x_next`` and ``(k, x, u, p) -> phi``.
    phi_T : casadi.Function
        ``(x, p) -> phi_T``.

    Examples
    --------
    A double integrator with a quadratic cost:

    >>> from invoc import DiscreteOptimalControlProblem
    >>> dt = 0.1
    >>> problem = DiscreteOptimalControlProblem(
    ...     dynamics=lambda k, x, u: [x[0] + dt * x[1], x[1] + dt * u[0]],
    ...     basis=lambda k, x, u: [x[0]**2, x[1]**2, u[0]**2],
    ...     terminal_basis=lambda x: [x[0]**2, x[1]**2, 0],
    ...     n_states=2, n_inputs=1, horizon=50)
    >>> problem.n_basis
    3
    """

    def __init__(self, dynamics: Callable, basis: Callable, n_states: int, n_inputs: int,
                 horizon: int, *, terminal_basis: Callable | None = None,
                 terminal: str = "free",
                 input_bounds: tuple[Sequence[float], Sequence[float]] | None = None,
                 dt: float | None = None, t0: float = 0.0, parameters=None,
                 state_names: Sequence[str] | None = None,
                 input_names: Sequence[str] | None = None,
                 basis_names: Sequence[str] | None = None, name: str | None = None):
        if not callable(dynamics):
            raise ValueError("dynamics must be callable as F(k, x, u)")
        if not callable(basis):
            raise ValueError("basis must be callable as phi(k, x, u)")
        if terminal_basis is not None and not callable(terminal_basis):
            raise ValueError("terminal_basis must be callable as phi_T(x) (or None)")
        for arg, val in (("n_states", n_states), ("n_inputs", n_inputs), ("horizon", horizon)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
                raise ValueError(f"{arg} must be a positive integer, got {val!r}")
        if terminal not in _TERMINALS:
            raise ValueError(f"terminal must be one of {_TERMINALS}, got {terminal!r}")
        if dt is not None:
            dt = float(dt)
            if not (np.isfinite(dt) and dt > 0):
                raise ValueError(f"dt must be positive and finite, got {dt!r}")
        self.n_states, self.n_inputs, self.horizon = int(n_states), int(n_inputs), int(horizon)
        self.terminal = terminal
        self.dt = dt
        self.t0 = float(t0)
        self.name = name or "discrete problem"
        T = self.horizon

        if parameters is None:
            self.parameters = np.zeros((T + 1, 0))
        else:
            par = np.asarray(parameters, dtype=float)
            if par.ndim == 1:
                par = par[:, None]
            if par.ndim != 2 or par.shape[0] != T + 1:
                raise ValueError(f"parameters must have shape (horizon + 1, q) = ({T + 1}, q), "
                                 f"got {np.shape(parameters)}")
            if not np.all(np.isfinite(par)):
                raise ValueError("parameters must be finite")
            self.parameters = par
        with_p = parameters is not None
        q = self.parameters.shape[1]

        k = ca.SX.sym("k")
        x = ca.SX.sym("x", self.n_states)
        u = ca.SX.sym("u", self.n_inputs)
        p = ca.SX.sym("p", q)
        extra = (p,) if with_p else ()
        F_expr = as_column(dynamics(k, x, u, *extra), "dynamics")
        if F_expr.shape[0] != self.n_states:
            raise ValueError(f"dynamics returned {F_expr.shape[0]} components, "
                             f"expected n_states={self.n_states}")
        phi_expr = as_column(basis(k, x, u, *extra), "basis")
        self.n_basis = int(phi_expr.shape[0])
        if terminal_basis is None:
            phiT_expr = ca.SX.zeros(self.n_basis, 1)
        else:
            phiT_expr = as_column(terminal_basis(x, *extra), "terminal_basis")
            if phiT_expr.shape[0] != self.n_basis:
                raise ValueError(f"terminal_basis returned {phiT_expr.shape[0]} features, "
                                 f"basis returned {self.n_basis}: they must have the same "
                                 "length (0 where a feature has no terminal part)")
        if any(isinstance(e, ca.MX) for e in (F_expr, phi_expr, phiT_expr)):
            raise ValueError("dynamics and bases must be built from the SX symbols they "
                             "receive (no MX expressions)")
        self.has_terminal_basis = terminal_basis is not None
        self.state_names = check_names(state_names, "x", self.n_states, "state_names")
        self.input_names = check_names(input_names, "u", self.n_inputs, "input_names")
        self.basis_names = check_names(basis_names, "phi", self.n_basis, "basis_names")
        self.input_bounds = check_input_bounds(input_bounds, self.n_inputs)
        try:
            self.F = ca.Function("F", [k, x, u, p], [F_expr], ["k", "x", "u", "p"], ["x_next"])
            self.phi = ca.Function("phi", [k, x, u, p], [phi_expr], ["k", "x", "u", "p"],
                                   ["phi"])
            self.phi_T = ca.Function("phi_T", [x, p], [phiT_expr], ["x", "p"], ["phi_T"])
        except RuntimeError as exc:
            raise ValueError("dynamics and bases may depend only on their arguments "
                             f"(k, x, u{', p' if with_p else ''}): {exc}") from exc
        self.symbols = {"k": k, "x": x, "u": u, "p": p, "F": F_expr, "phi": phi_expr,
                        "phi_T": phiT_expr}
        self._cache: dict[Any, Any] = {}

    # ------------------------------------------------------------------ helpers
    @property
    def has_input_bounds(self) -> bool:
        lb, ub = self.input_bounds
        return bool(np.any(np.isfinite(lb)) or np.any(np.isfinite(ub)))

    @property
    def stages(self) -> np.ndarray:
        """Stage indices ``0..T-1`` as floats, shape ``(T,)``."""
        return np.arange(self.horizon, dtype=float)

    def cache(self, key, build: Callable[[], Any]):
        """The compiled object stored under ``key``, built by ``build()`` on first use."""
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    def __repr__(self) -> str:
        return (f"DiscreteOptimalControlProblem(name={self.name!r}, n_states={self.n_states}, "
                f"n_inputs={self.n_inputs}, n_basis={self.n_basis}, horizon={self.horizon}, "
                f"terminal={self.terminal!r})")

    check_weights = OptimalControlProblem.check_weights
    check_state = OptimalControlProblem.check_state
    check_boundary = OptimalControlProblem.check_boundary

    def check_inputs(self, u, arg: str = "u") -> np.ndarray:
        """Return ``u`` as a finite ``(T, m)`` float array, or raise ValueError."""
        a = np.asarray(u, dtype=float)
        if a.ndim == 1 and self.n_inputs == 1:
            a = a[:, None]
        if a.shape != (self.horizon, self.n_inputs):
            raise ValueError(f"{arg} must have shape (horizon, n_inputs) = "
                             f"({self.horizon}, {self.n_inputs}), got {np.shape(u)}")
        if not np.all(np.isfinite(a)):
            i, j = np.argwhere(~np.isfinite(a))[0]
            raise ValueError(f"{arg} has a non-finite value at stage {i}, input {j}")
        return a

    # ------------------------------------------------------ vectorized evaluation
    def _mapped(self, name: str) -> ca.Function:
        return self.cache(("map", name), lambda: getattr(self, name).map(self.horizon))

    def _stage_args(self, x, u):
        T = self.horizon
        x = np.asarray(x, dtype=float).reshape(-1, self.n_states)
        u = np.asarray(u, dtype=float).reshape(T, self.n_inputs)
        return [self.stages[None, :], x[:T].T, u.T, self.parameters[:T].T]

    def rollout(self, x0, u) -> np.ndarray:
        """States ``x (T+1, n)`` from ``x0`` under the inputs ``u (T, m)``."""
        x0 = self.check_state(x0, "x0")
        u = self.check_inputs(u)

        def build():
            xk, kk = self.symbols["x"], ca.SX.sym("k")
            uu, pp = ca.SX.sym("u", self.n_inputs), ca.SX.sym("p", self.parameters.shape[1])
            step = ca.Function("step", [xk, kk, uu, pp], [self.F(kk, xk, uu, pp)])
            return step.mapaccum("rollout", self.horizon)

        roll = self.cache("rollout", build)
        xs = np.asarray(roll(x0, self.stages[None, :], u.T, self.parameters[:-1].T))
        return np.vstack([x0, xs.T])

    def eval_dynamics(self, x, u) -> np.ndarray:
        """``F(k, x_k, u_k)`` for ``k < T``: ``x (T or T+1, n), u (T, m) -> (T, n)``."""
        return np.asarray(self._mapped("F").call(self._stage_args(x, u))[0]).T

    def eval_basis(self, x, u) -> np.ndarray:
        """Stage features ``phi (T, k)``."""
        return np.asarray(self._mapped("phi").call(self._stage_args(x, u))[0]).T

    def eval_terminal_basis(self, xT) -> np.ndarray:
        """Terminal features ``phi_T (k,)``."""
        return np.asarray(self.phi_T(np.asarray(xT, float), self.parameters[-1])).ravel()

    def features(self, x, u) -> np.ndarray:
        """The feature vector ``mu = sum_k phi_k + phi_T`` of a trajectory, ``(k,)``."""
        return self.eval_basis(x, u).sum(axis=0) + self.eval_terminal_basis(np.asarray(x)[-1])

    def cost(self, weights, x, u) -> float:
        """``c^T mu`` of a trajectory."""
        return float(self.check_weights(weights) @ self.features(x, u))

    def derivatives(self) -> ca.Function:
        """``(k, x, u, p) -> (Fx, Fu, phix, phiu)`` (one stage; use ``.map``)."""
        def build():
            s = self.symbols
            return ca.Function("derivatives", [s["k"], s["x"], s["u"], s["p"]],
                               [ca.jacobian(s["F"], s["x"]), ca.jacobian(s["F"], s["u"]),
                                ca.jacobian(s["phi"], s["x"]), ca.jacobian(s["phi"], s["u"])],
                               ["k", "x", "u", "p"], ["Fx", "Fu", "phix", "phiu"])
        return self.cache("derivatives", build)

    def eval_derivatives(self, x, u) -> dict[str, np.ndarray]:
        """Jacobians along the horizon: ``Fx (T, n, n)``, ``Fu (T, n, m)``,
        ``phix (T, k, n)``, ``phiu (T, k, m)``, ``phiTx (k, n)``."""
        fn = self.cache(("map", "derivatives"), lambda: self.derivatives().map(self.horizon))
        outs = fn.call(self._stage_args(x, u))
        T = self.horizon
        res = {name: _unstack(np.asarray(o), T)
               for name, o in zip(("Fx", "Fu", "phix", "phiu"), outs)}

        def build():
            s = self.symbols
            return ca.Function("phiTx", [s["x"], s["p"]], [ca.jacobian(s["phi_T"], s["x"])])
        res["phiTx"] = np.asarray(self.cache("phiTx", build)(np.asarray(x)[-1],
                                                             self.parameters[-1]))
        return res

    def costates(self, weights, x, u, lam_T=None) -> np.ndarray:
        """The costates ``lambda (T+1, n)`` of a trajectory by the backward recursion.

        ``lambda_T = lam_T`` (default ``c^T d phi_T/dx``, the free-endpoint
        transversality condition) and ``lambda_k = c^T phi_x + F_x^T
        lambda_{k+1}``.
        """
        c = self.check_weights(weights)
        d = self.eval_derivatives(x, u)
        lam = np.empty((self.horizon + 1, self.n_states))
        lam[-1] = c @ d["phiTx"] if lam_T is None else lam_T
        gx = np.einsum("j,kjn->kn", c, d["phix"])
        for k in range(self.horizon - 1, -1, -1):   # a recursion: sequential by nature
            lam[k] = gx[k] + d["Fx"][k].T @ lam[k + 1]
        return lam


def _unstack(hcat: np.ndarray, N: int) -> np.ndarray:
    r, nc = hcat.shape
    return hcat.reshape(r, N, nc // N).transpose(1, 0, 2)


class DiscreteTrajectory:
    """States ``x (T+1, n)`` and inputs ``u (T, m)`` of a discrete-time system.

    Parameters
    ----------
    x : array_like, shape (T+1, n)
    u : array_like, shape (T, m)
    costate : array_like, shape (T+1, n), optional
        ``lambda_k`` in the convention of the module docstring.
    stats : SolverStats, optional
        Filled in by the solvers (``stats.objective`` is the optimal cost).
    dt, t0 : float, optional
        Sampling period and initial time, for :attr:`t`.
    """

    def __init__(self, x, u, *, costate=None, stats: SolverStats | None = None,
                 dt: float | None = None, t0: float = 0.0):
        x = np.array(x, dtype=float)
        u = np.array(u, dtype=float)
        if x.ndim == 1:
            x = x[:, None]
        if u.ndim == 1:
            u = u[:, None]
        if x.ndim != 2 or x.shape[0] < 2:
            raise ValueError(f"x must have shape (T+1, n) with T >= 1, got {x.shape}")
        T = x.shape[0] - 1
        if u.ndim != 2 or u.shape[0] != T:
            raise ValueError(f"u must have shape (T, m) with T = len(x) - 1 = {T}, "
                             f"got {u.shape}")
        for arg, a in (("x", x), ("u", u)):
            if not np.all(np.isfinite(a)):
                i, j = np.argwhere(~np.isfinite(a))[0]
                raise ValueError(f"{arg} has a non-finite value at stage {i}, channel {j}")
        if costate is not None:
            costate = np.array(costate, dtype=float).reshape(T + 1, x.shape[1])
        if dt is not None and not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        self._x, self._u, self._costate = x, u, costate
        self.stats = stats
        self.dt, self.t0 = (None if dt is None else float(dt)), float(t0)
        for a in (self._x, self._u) + (() if costate is None else (costate,)):
            a.setflags(write=False)

    x = property(lambda self: self._x, doc="States, ``(T+1, n)``.")
    u = property(lambda self: self._u, doc="Inputs, ``(T, m)``.")
    costate = property(lambda self: self._costate, doc="Costates ``(T+1, n)`` or None.")
    horizon = property(lambda self: self._u.shape[0], doc="Number of stages T.")
    n_states = property(lambda self: self._x.shape[1])
    n_inputs = property(lambda self: self._u.shape[1])
    x0 = property(lambda self: self._x[0].copy())
    xf = property(lambda self: self._x[-1].copy())

    @property
    def t(self) -> np.ndarray:
        """Time stamps of the states, ``t0 + k dt`` (stage indices without ``dt``)."""
        return self.t0 + (self.dt if self.dt is not None else 1.0) * np.arange(self.horizon + 1)

    def check_problem(self, problem: DiscreteOptimalControlProblem, what: str = "trajectory"):
        """Raise ValueError unless the shapes match ``problem``."""
        if (self.horizon, self.n_states, self.n_inputs) != (
                problem.horizon, problem.n_states, problem.n_inputs):
            raise ValueError(
                f"{what} has horizon {self.horizon}, {self.n_states} states and "
                f"{self.n_inputs} inputs; the problem has horizon {problem.horizon}, "
                f"{problem.n_states} states and {problem.n_inputs} inputs")

    def __repr__(self) -> str:
        s = "" if self.stats is None else f", method={self.stats.method!r}"
        return (f"DiscreteTrajectory(horizon={self.horizon}, n_states={self.n_states}, "
                f"n_inputs={self.n_inputs}{s})")


def discretize(problem: OptimalControlProblem, steps: int, *, scheme: str = "rk4",
               substeps: int = 1) -> DiscreteOptimalControlProblem:
    """A discrete-time version of a continuous problem, input held over each step.

    Parameters
    ----------
    problem : OptimalControlProblem
        The continuous problem on ``[t0, tf]``.
    steps : int
        Number of stages T; ``dt = (tf - t0) / T``.
    scheme : {"rk4", "euler"}
        ``"euler"``: ``x_{k+1} = x_k + dt f(t_k, x_k, u_k)`` and stage
        features ``dt phi(t_k, x_k, u_k)``.  ``"rk4"`` (default): the
        classical Runge-Kutta step of the state augmented by the running
        features, so the stage features are the RK4 quadrature of
        ``integral phi dt`` over the step (fourth-order accurate).
    substeps : int
        Integrator steps per stage (default 1).

    Returns
    -------
    DiscreteOptimalControlProblem
        With ``dt`` set, ``terminal`` and ``input_bounds`` copied and no
        terminal cost (the continuous problems of the library have none).

    Examples
    --------
    >>> from invoc.systems import unicycle
    >>> problem = discretize(unicycle(), 100, scheme="rk4")
    >>> problem.horizon, problem.dt
    (100, 0.1)
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    for arg, val in (("steps", steps), ("substeps", substeps)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
            raise ValueError(f"{arg} must be a positive integer, got {val!r}")
    dt = (problem.tf - problem.t0) / steps
    h = dt / substeps
    f, phi, t0 = problem.f, problem.phi, problem.t0

    def aug(t, x, u):
        return f(t, x, u), phi(t, x, u)

    def step(k, x, u):
        t = t0 + k * dt
        cost = ca.SX.zeros(problem.n_basis, 1)
        for _ in range(substeps):
            if scheme == "euler":
                dx, dc = aug(t, x, u)
                x, cost = x + h * dx, cost + h * dc
            else:
                k1x, k1c = aug(t, x, u)
                k2x, k2c = aug(t + h / 2, x + h / 2 * k1x, u)
                k3x, k3c = aug(t + h / 2, x + h / 2 * k2x, u)
                k4x, k4c = aug(t + h, x + h * k3x, u)
                x = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
                cost = cost + h / 6 * (k1c + 2 * k2c + 2 * k3c + k4c)
            t = t + h
        return x, cost

    return DiscreteOptimalControlProblem(
        dynamics=lambda k, x, u: step(k, x, u)[0],
        basis=lambda k, x, u: step(k, x, u)[1],
        n_states=problem.n_states, n_inputs=problem.n_inputs, horizon=int(steps),
        terminal=problem.terminal,
        input_bounds=problem.input_bounds if problem.has_input_bounds else None,
        dt=dt, t0=problem.t0, state_names=problem.state_names,
        input_names=problem.input_names, basis_names=problem.basis_names,
        name=f"{problem.name} ({scheme}, dt={dt:g})")
