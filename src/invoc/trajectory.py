"""State, input and costate trajectories.

A :class:`Trajectory` holds samples ``t: (N,)``, ``x: (N, n)``, ``u: (N, m)``
and optionally the costate ``p: (N, n)``, together with a continuous
interpolant of each, so that it can be evaluated (and differentiated) at any
time in ``[t0, tf]`` and integrated accurately.  Trajectories built from plain
arrays are interpolated by not-a-knot cubic splines (C2); trajectories returned
by a solver keep that solver's own piecewise polynomials (collocation
polynomials, or Hermite interpolants of matching order).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.interpolate import make_interp_spline

from ._channels import channel_names, costate_names
from ._datafile import FORMATS, ObservationFileError, read_trajectory, write_table
from ._validate import HORIZON_RTOL, check_times, check_values

if TYPE_CHECKING:  # pragma: no cover
    from .problem import OptimalControlProblem

__all__ = ["Trajectory", "SolverStats"]


@dataclass(frozen=True)
class SolverStats:
    """What a solver reports about the solve that produced a trajectory.

    Attributes
    ----------
    method : str
        ``"collocation"``, ``"indirect"`` or ``"riccati"``.
    success : bool
        Whether the solver reported convergence.
    status : str
        The solver's status string (e.g. IPOPT's ``return_status``).
    iterations : int or None
        Iterations (IPOPT iterations, BVP mesh iterations).
    wall_time : float
        Seconds spent in the solver call, building excluded.
    objective : float or None
        The optimal cost as the solver computed it.
    extra : dict
        Solver-specific details (mesh, node count, build time, ...).
    warm_start : object or None
        What the solver needs to restart from this solution when the
        trajectory is passed back as ``warm_start=`` (collocation: the
        primal-dual point of its NLP, a
        :class:`~invoc.forward.collocation.CollocationWarmStart`).  Not shown
        in ``repr`` and not compared.
    """

    method: str
    success: bool
    status: str
    iterations: int | None
    wall_time: float
    objective: float | None
    extra: dict[str, Any] = field(default_factory=dict)
    warm_start: Any = field(default=None, repr=False, compare=False)


def _spline(t: np.ndarray, values: np.ndarray):
    k = min(3, t.shape[0] - 1)
    return make_interp_spline(t, values, k=k, axis=0)


class Trajectory:
    """A state and input trajectory, optionally with its costate.

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing, finite sample times (any grid, not necessarily
        uniform), N >= 2.
    x : array_like, shape (N, n)
        States.
    u : array_like, shape (N, m)
        Inputs.
    costate : array_like, shape (N, n), optional
        Costate ``p(t)`` in the convention ``H = c^T phi + p^T f``.
    stats : SolverStats, optional
        Filled in by the solvers.

    Notes
    -----
    Between samples, arrays given here are interpolated by not-a-knot cubic
    splines, which are C2 and fourth-order accurate.  Use
    :meth:`state_at`, :meth:`input_at` and :meth:`costate_at` to evaluate
    (``nu=1`` for the derivative).
    """

    def __init__(self, t, x, u, *, costate=None, stats: SolverStats | None = None):
        t = check_times(t, "t", min_samples=2)
        N = t.shape[0]
        x = check_values(x, N, "x")
        u = check_values(u, N, "u")
        p = None if costate is None else check_values(costate, N, "costate")
        if p is not None and p.shape[1] != x.shape[1]:
            raise ValueError(f"costate must have n={x.shape[1]} columns like x, "
                             f"got {p.shape[1]}")
        self._set(t, x, u, p, _spline(t, x), _spline(t, u),
                  None if p is None else _spline(t, p), stats, quad_points=4)

    @classmethod
    def from_interpolants(cls, t, x, u, costate, x_interp, u_interp, p_interp, *,
                          stats: SolverStats | None = None, quad_points: int = 4,
                          breaks=None) -> "Trajectory":
        """A trajectory that keeps a solver's own interpolants.

        Parameters
        ----------
        t : array_like, shape (N,)
        x : array_like, shape (N, n)
        u : array_like, shape (N, m)
        costate : array_like, shape (N, n), or None
            The samples, taken as given: the solver that built them vouches
            for their shapes and finiteness (the IOC methods check
            observations again).
        x_interp, u_interp, p_interp : callable
            ``interp(t, nu) -> (len(t), dim)``, e.g. a SciPy ``PPoly`` or
            ``BSpline`` with ``axis=0``; ``p_interp`` may be None.
        stats : SolverStats, optional
        quad_points : int
            Gauss-Legendre nodes per smooth piece that integrate the
            interpolants accurately (their order).
        breaks : array_like, optional
            The times between which the interpolants are smooth (quadrature
            intervals); default ``t``.
        """
        self = cls.__new__(cls)
        self._set(np.asarray(t, float), np.asarray(x, float), np.asarray(u, float),
                  None if costate is None else np.asarray(costate, float),
                  x_interp, u_interp, p_interp, stats, quad_points, breaks)
        return self

    @classmethod
    def _from_interpolants(cls, *args, **kwargs) -> "Trajectory":
        warnings.warn("Trajectory._from_interpolants is deprecated; use "
                      "Trajectory.from_interpolants", DeprecationWarning, stacklevel=2)
        return cls.from_interpolants(*args, **kwargs)

    def _set(self, t, x, u, p, xi, ui, pi, stats, quad_points, breaks=None):
        self._t, self._x, self._u, self._p = t, x, u, p
        for a in (t, x, u, p):
            if a is not None:
                a.setflags(write=False)
        self._xi, self._ui, self._pi = xi, ui, pi
        self.stats = stats
        self._quad_points = int(quad_points)
        self._breaks = t if breaks is None else np.asarray(breaks, float)

    # --------------------------------------------------------------- samples
    @property
    def t(self) -> np.ndarray:
        """Sample times, shape (N,)."""
        return self._t

    @property
    def x(self) -> np.ndarray:
        """States at the sample times, shape (N, n)."""
        return self._x

    @property
    def u(self) -> np.ndarray:
        """Inputs at the sample times, shape (N, m)."""
        return self._u

    @property
    def costate(self) -> np.ndarray | None:
        """Costate at the sample times, shape (N, n), or None."""
        return self._p

    @property
    def n_states(self) -> int:
        return self._x.shape[1]

    @property
    def n_inputs(self) -> int:
        return self._u.shape[1]

    @property
    def t0(self) -> float:
        return float(self._t[0])

    @property
    def tf(self) -> float:
        return float(self._t[-1])

    @property
    def x0(self) -> np.ndarray:
        """Initial state ``x(t0)``."""
        return self._x[0].copy()

    @property
    def xf(self) -> np.ndarray:
        """Final state ``x(tf)``."""
        return self._x[-1].copy()

    @property
    def breaks(self) -> np.ndarray:
        """Times between which the interpolants are smooth polynomials."""
        return self._breaks

    @property
    def state_interpolant(self):
        """The state interpolant, ``interp(t, nu) -> (len(t), n)``."""
        return self._xi

    @property
    def input_interpolant(self):
        """The input interpolant, ``interp(t, nu) -> (len(t), m)``."""
        return self._ui

    @property
    def costate_interpolant(self):
        """The costate interpolant, or None."""
        return self._pi

    @property
    def quad_points(self) -> int:
        """Gauss-Legendre nodes per smooth piece used by :meth:`quadrature` by default."""
        return self._quad_points

    def __len__(self) -> int:
        return self._t.shape[0]

    def __repr__(self) -> str:
        return (f"Trajectory(N={len(self)}, n={self.n_states}, m={self.n_inputs}, "
                f"t=[{self.t0:g}, {self.tf:g}], costate={self._p is not None})")

    # ------------------------------------------------------------ evaluation
    def _eval(self, interp, tq, nu: int, what: str) -> np.ndarray:
        if interp is None:
            raise ValueError(f"this trajectory has no {what}")
        tq_arr = np.asarray(tq, dtype=float)
        scalar = tq_arr.ndim == 0
        tq_arr = np.atleast_1d(tq_arr)
        span = self.tf - self.t0
        tol = HORIZON_RTOL * span  # the tolerance to which horizons are compared
        if np.any(tq_arr < self.t0 - tol) or np.any(tq_arr > self.tf + tol):
            raise ValueError(f"times must lie in [t0, tf] = [{self.t0}, {self.tf}], got "
                             f"[{tq_arr.min()}, {tq_arr.max()}]")
        out = np.asarray(interp(np.clip(tq_arr, self.t0, self.tf), nu))
        return out[0] if scalar else out

    def state_at(self, t, nu: int = 0) -> np.ndarray:
        """State (or its ``nu``-th time derivative) at times ``t``: (len(t), n)."""
        return self._eval(self._xi, t, nu, "state")

    def input_at(self, t, nu: int = 0) -> np.ndarray:
        """Input (or its ``nu``-th derivative) at times ``t``: (len(t), m)."""
        return self._eval(self._ui, t, nu, "input")

    def costate_at(self, t, nu: int = 0) -> np.ndarray:
        """Costate (or its ``nu``-th derivative) at times ``t``: (len(t), n)."""
        return self._eval(self._pi, t, nu, "costate")

    def resample(self, t) -> "Trajectory":
        """A new trajectory from this one's values at the times ``t``."""
        t = np.asarray(t, dtype=float)
        p = None if self._p is None else self.costate_at(t)
        return Trajectory(t, self.state_at(t), self.input_at(t), costate=p)

    # ------------------------------------------------------------ quadrature
    def quadrature(self, points: int | None = None, breaks=None) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Legendre nodes and weights on each smooth piece of the trajectory.

        Parameters
        ----------
        points : int, optional
            Nodes per piece; default matches the interpolants' order.
        breaks : array_like, optional
            Extra break times to merge in (e.g. another trajectory's, when
            integrating a difference of two trajectories).

        Returns
        -------
        nodes, weights : ndarray, shape (P,)
        """
        q = self._quad_points if points is None else int(points)
        b = self._breaks
        if breaks is not None:
            extra = np.asarray(breaks, float)
            extra = extra[(extra > self.t0) & (extra < self.tf)]
            b = np.unique(np.concatenate([b, extra]))
        return gauss_legendre_nodes(b, q)

    def integrate(self, values_fn, points: int | None = None) -> np.ndarray:
        """Integrate ``values_fn(t (P,)) -> (P, ...)`` over ``[t0, tf]``."""
        nodes, weights = self.quadrature(points)
        return np.tensordot(weights, np.asarray(values_fn(nodes)), axes=(0, 0))

    def check_problem(self, problem: "OptimalControlProblem", arg: str = "trajectory") -> None:
        """Raise ValueError if the dimensions disagree with ``problem``."""
        if self.n_states != problem.n_states or self.n_inputs != problem.n_inputs:
            raise ValueError(f"{arg} has n={self.n_states} states and m={self.n_inputs} "
                             f"inputs, but the problem has n={problem.n_states}, "
                             f"m={problem.n_inputs}")

    def feature_vector(self, problem: "OptimalControlProblem",
                       points: int | None = None) -> np.ndarray:
        """The feature vector ``mu = integral phi(t, x, u) dt`` (eq. 1.6), shape (k,)."""
        self.check_problem(problem)
        nodes, weights = self.quadrature(points)
        phi = problem.eval_basis(nodes, self.state_at(nodes), self.input_at(nodes))
        return weights @ phi

    def cost(self, problem: "OptimalControlProblem", weights,
             points: int | None = None) -> float:
        """The cost ``c^T mu`` of this trajectory under ``weights``."""
        c = problem.check_weights(weights)
        return float(c @ self.feature_vector(problem, points))

    # ---------------------------------------------------------------- files
    def save(self, path: str | os.PathLike, *, state_names=None, input_names=None) -> None:
        """Write the samples to ``.npz`` (no pickle) or ``.csv``, in the observation files' layout.

        Columns ``t``, the states ``x1..xn`` (or ``state_names``), the inputs
        ``u1..um`` (or ``input_names``) and, with a costate, ``p1..pn``: the
        layout of :mod:`invoc.observe.io`, so the file is also an observation
        file.  The file is written to a temporary name and moved into place,
        so an interrupted write never leaves a half-written file.
        """
        path = os.fspath(path)
        ext = os.path.splitext(path)[1].lower()
        if ext not in FORMATS:
            raise ValueError(f"path must end in .npz or .csv, got {path!r}")
        n, m = self.n_states, self.n_inputs
        for arg, given, size in (("state_names", state_names, n), ("input_names", input_names, m)):
            if given and len(given) != size:
                raise ValueError(f"{arg} has {len(given)} names for {size} channels")
        default = channel_names(n, m)
        channels = list(default)
        names = (list(state_names) if state_names else list(default[:n])) \
            + (list(input_names) if input_names else list(default[n:]))
        values = [self._x, self._u]
        if self._p is not None:
            values.append(self._p)
            channels += costate_names(n)
            names += costate_names(n)
        write_table(path, [(self._t, np.hstack(values))], channels, names)

    @classmethod
    def load(cls, path: str | os.PathLike, n_states: int | None = None) -> "Trajectory":
        """Read a trajectory written by :meth:`save` (or any complete observation file).

        The columns are recognised by their names: ``t``, states ``x1..xn``,
        inputs ``u1..um`` and optional costates ``p1..pn``, in any order.  A
        CSV header of other names (``save(state_names=...)``) is read by
        position: ``t``, ``n_states`` states, then the inputs.  Files written
        by earlier versions of :meth:`save` (NPZ arrays ``t, x, u, costate``)
        are read too.

        Raises
        ------
        invoc.observe.ObservationFileError
            (a ``ValueError``) naming the file, and the line and column where
            there is one.
        """
        t, x, u, p = read_trajectory(path, n_states)
        try:
            return cls(t, x, u, costate=p)
        except ValueError as exc:
            raise ObservationFileError(path, str(exc)) from None


@lru_cache(maxsize=16)
def _leggauss(points: int) -> tuple[np.ndarray, np.ndarray]:
    # NumPy recomputes the rule from a companion matrix's eigenvalues on every
    # call (about 1 ms): a measurable share of a fast forward solve's checks.
    xg, wg = np.polynomial.legendre.leggauss(points)
    xg.flags.writeable = wg.flags.writeable = False
    return xg, wg


def gauss_legendre_nodes(breaks: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights with ``points`` nodes on each interval of ``breaks``."""
    xg, wg = _leggauss(int(points))
    a, b = breaks[:-1, None], breaks[1:, None]
    half = 0.5 * (b - a)
    nodes = (a + half * (xg[None, :] + 1.0)).ravel()
    weights = (half * wg[None, :]).ravel()
    return nodes, weights
