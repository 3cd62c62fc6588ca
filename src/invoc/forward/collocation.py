"""Legendre-Gauss-Radau orthogonal collocation (the direct method of GPOPS-II).

The horizon is split into mesh intervals; on each the state is a polynomial of
degree ``d`` through the interval's start and its ``d`` Radau points (the last
of which is the interval's end), and the dynamics are imposed at the Radau
points.  The cost is integrated by the Radau quadrature, exact for
polynomials of degree ``2d - 2``.  The resulting NLP is solved by IPOPT
through CasADi with exact second derivatives.

The NLP is built once per problem, mesh and IPOPT options and kept in the
problem's bounded :meth:`~invoc.OptimalControlProblem.cache`, with the weights
as NLP *parameters* and the boundary conditions as variable bounds: a new solve with new weights or boundary conditions rebuilds
nothing, which is what the bi-level IOC methods need.

The costate is recovered from the multipliers ``lambda_ij`` of the defect
constraints ``(X D)_ij / h_i - f_ij = 0``: stationarity of the Lagrangian
matches the discretized costate equation when
``p(t_ij) = -lambda_ij / (h_i w_j)`` (Garg et al. 2010, the costate mapping
theorem of the Radau pseudospectral method).

A free final time (``problem.tf == None``, bounds ``problem.tf_bounds``) is
one more NLP variable ``T``: the mesh is laid out on ``[0, 1]`` and mapped
to ``[t0, T]``, the defects read ``(X D_s)_ij / (T - t0) - f(t_ij(T), ...)``
and the cost ``(T - t0) sum_ij w_ij c^T phi_ij``, so that the defect
multipliers keep the costate mapping above with the quadrature weights
``h_i w_j`` of the solved horizon.  The optimality condition for ``T`` is then
the discrete form of ``H(tf) = 0``.

References
----------
D. Garg, M. Patterson, W. Hager, A. Rao, D. Benson, G. Huntington, "A
unified framework for the numerical solution of optimal control problems
using pseudospectral methods", Automatica 46(11), 2010.

M. Patterson, A. Rao, "GPOPS-II: A MATLAB software for solving multiple-phase
optimal control problems using hp-adaptive Gaussian quadrature collocation
methods and sparse nonlinear programming", ACM TOMS 41(1), 2014.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from scipy.interpolate import PPoly

from .._casadi_buffers import BufferedFunction
from ..errors import ForwardSolveError
from ..trajectory import SolverStats, Trajectory
from .._blas import apply_solver_threads
from .._interrupt import interruptible
from .._validate import check_int
from ._stall import StallMonitor

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["Mesh", "LGRGrid", "solve_collocation", "DEFAULT_IPOPT_OPTIONS"]

#: IPOPT options used unless the caller overrides them (``ipopt_options=``).
#: ``tol`` is tight enough for a relative cost accuracy of 1e-8 on the
#: problems of chapter 2; ``mu_strategy=adaptive`` roughly halves the
#: iteration count on them.
DEFAULT_IPOPT_OPTIONS = {
    "tol": 1e-10,
    "acceptable_tol": 1e-8,
    "max_iter": 1000,
    "mu_strategy": "adaptive",
    "print_level": 0,
    "sb": "yes",
}


@dataclass(frozen=True)
class Mesh:
    """A collocation mesh: interval boundaries as fractions of the horizon, and a degree.

    Build one with :meth:`Mesh.make`.

    Attributes
    ----------
    fractions : tuple of float
        The increasing interval boundaries as fractions of ``[t0, tf]``, from 0 to 1.
    degree : int
        Number of Radau collocation points per interval (the state polynomial's
        degree).
    """

    fractions: tuple[float, ...]
    degree: int

    @classmethod
    def make(cls, intervals=30, degree: int = 8) -> "Mesh":
        """A validated mesh.

        Parameters
        ----------
        intervals : int or sequence of float
            Number of equal intervals, or the increasing interval boundaries as
            fractions of ``[t0, tf]`` from 0 to 1.
        degree : int
            Number of Radau collocation points per interval, 1 to 9.

        Returns
        -------
        Mesh
        """
        if isinstance(intervals, (int, np.integer)) and not isinstance(intervals, bool):
            return _uniform_mesh(check_int(intervals, "intervals", 1),
                                 check_int(degree, "degree", 1, 9))
        fr = np.asarray(intervals, dtype=float)
        if (fr.ndim != 1 or fr.shape[0] < 2 or fr[0] != 0.0 or fr[-1] != 1.0
                or np.any(np.diff(fr) <= 0)):
            raise ValueError("intervals must be an int or increasing fractions from 0 to 1")
        # CasADi tabulates Radau points up to degree 9.
        return cls(tuple(float(v) for v in fr), check_int(degree, "degree", 1, 9))

    @property
    def n_intervals(self) -> int:
        return len(self.fractions) - 1


@lru_cache(maxsize=64)
def _uniform_mesh(intervals: int, degree: int) -> Mesh:
    # Every forward solve names its mesh (``intervals=10``): made once.
    fr = np.linspace(0.0, 1.0, intervals + 1)
    return Mesh(tuple(float(v) for v in fr), degree)


@lru_cache(maxsize=None)
def _radau_tables(d: int):
    """Radau points ``tau (d,)``, the differentiation matrix ``C (d+1, d)`` and
    the quadrature weights ``w (d,)`` on [0, 1] (read-only; computed once per
    degree: a free final time builds a grid per solve)."""
    tau = np.asarray(ca.collocation_points(d, "radau"), dtype=float)
    nodes = np.concatenate([[0.0], tau])
    C = np.empty((d + 1, d))
    for r in range(d + 1):
        coef = np.poly1d([1.0])
        for s in range(d + 1):
            if s != r:
                coef *= np.poly1d([1.0, -nodes[s]]) / (nodes[r] - nodes[s])
        C[r] = np.polyder(coef)(tau)
    # Weights of the d-point Radau rule: integrate the Lagrange basis through tau.
    w = np.empty(d)
    for j in range(d):
        coef = np.poly1d([1.0])
        for s in range(d):
            if s != j:
                coef *= np.poly1d([1.0, -tau[s]]) / (tau[j] - tau[s])
        P = np.polyint(coef)
        w[j] = P(1.0) - P(0.0)
    for a in (tau, C, w):
        a.setflags(write=False)
    return tau, C, w


class LGRGrid:
    """The geometry of an LGR mesh on ``[t0, tf]``: nodes, differentiation, quadrature.

    Node ``0`` is ``t0``; interval ``i`` owns nodes ``i*d + 1 .. i*d + d`` (its
    Radau points, the last being its right end) and shares node ``i*d`` with
    the previous interval.  A state-like polynomial has values at all
    ``Nc + 1`` nodes (degree ``d`` per interval); an input-like one at the
    ``Nc = Ni * d`` Radau points (degree ``d - 1``).

    Attributes
    ----------
    t_nodes : (Nc + 1,)   t_colloc : (Nc,)   edges : (Ni + 1,)   h : (Ni,)
    D : casadi.DM, (Nc + 1, Nc)
        ``X @ D`` is the derivative of the state polynomials at the Radau points.
    quad_w : (Nc,)
        Radau quadrature weights on ``[t0, tf]``.
    """

    def __init__(self, t0: float, tf: float, mesh: Mesh):
        d, Ni = mesh.degree, mesh.n_intervals
        tau, C, w = _radau_tables(d)
        edges = t0 + (tf - t0) * np.asarray(mesh.fractions)
        h = np.diff(edges)
        tc = (edges[:-1, None] + h[:, None] * tau[None, :]).ravel()
        self.t_nodes = np.concatenate([[t0], tc])
        self.t_colloc = tc
        self.edges, self.h, self.tau, self.w, self.C = edges, h, tau, w, C
        self.d, self.Ni, self.Nc = d, Ni, Ni * d
        rows = (np.arange(Ni)[:, None, None] * d + np.arange(d + 1)[None, :, None])
        cols = (np.arange(Ni)[:, None, None] * d + np.arange(d)[None, None, :])
        rows, cols = np.broadcast_arrays(rows, cols)
        vals = C[None, :, :] / h[:, None, None]
        self.D = ca.DM.triplet(rows.ravel().tolist(), cols.ravel().tolist(),
                               ca.DM(vals.ravel()), self.Nc + 1, self.Nc)
        self.quad_w = (h[:, None] * w[None, :]).ravel()
        self._piecewise_cache: dict = {}

    def dynamics_defects(self, problem: "OptimalControlProblem", X, U, T=None, duration=None):
        """The collocation constraints ``X D / duration - f(T, X_c, U)``, ``(n, Nc)``.

        ``X (n, Nc + 1)`` and ``U (m, Nc)`` are CasADi symbols of the node
        values; ``T (1, Nc)`` the collocation times (default the grid's) and
        ``duration`` the horizon length when the grid is laid out on
        ``[0, 1]`` (a free final time).  The forward transcription and the
        errors-in-variables method impose the dynamics with these same rows.
        """
        Nc = self.Nc
        T = ca.DM(self.t_colloc).T if T is None else T
        slope = ca.mtimes(X, self.D)
        if duration is not None:
            slope = slope / duration
        return slope - problem.mapped("f", Nc)(T, X[:, 1:], U)

    def unpack(self, w: np.ndarray, n: int, m: int):
        """``(X (Nc+1, n), U (Nc, m), rest)`` from a variable vector that starts
        with ``[vec(X); vec(U)]`` (CasADi's ``vec`` is column-major)."""
        Nc = self.Nc
        X = w[: n * (Nc + 1)].reshape(Nc + 1, n)
        U = w[n * (Nc + 1): n * (Nc + 1) + m * Nc].reshape(Nc, m)
        return X, U, w[n * (Nc + 1) + m * Nc:]

    def interpolation_matrices(self, t) -> tuple[ca.DM, ca.DM]:
        """Sparse ``(S, Nc+1)`` and ``(S, Nc)`` matrices giving the state-like and
        input-like polynomials at the times ``t (S,)`` from their node values."""
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.edges, t, side="right") - 1, 0, self.Ni - 1)
        s = (t - self.edges[i]) / self.h[i]
        d = self.d
        nodes_x = np.concatenate([[0.0], self.tau])
        Lx = _lagrange_weights(nodes_x, s)                   # (S, d+1)
        Lu = _lagrange_weights(self.tau, s)                  # (S, d)
        S = t.shape[0]
        rx = np.repeat(np.arange(S), d + 1)
        cx = (i[:, None] * d + np.arange(d + 1)[None, :]).ravel()
        ru = np.repeat(np.arange(S), d)
        cu = (i[:, None] * d + np.arange(d)[None, :]).ravel()
        Ex = ca.DM.triplet(rx.tolist(), cx.tolist(), ca.DM(Lx.ravel()), S, self.Nc + 1)
        Eu = ca.DM.triplet(ru.tolist(), cu.tolist(), ca.DM(Lu.ravel()), S, self.Nc)
        return Ex, Eu

    def piecewise(self, values_at: np.ndarray, kind: str) -> PPoly:
        """Per-interval interpolating polynomials as one PPoly (axis 0 = time).

        ``kind="state"``: values ``(Nc + 1, dim)`` at all nodes (degree d);
        ``"radau"``: values ``(Nc, dim)`` at the Radau points (degree d-1).
        """
        idx, V, scale = self._piecewise_tables(kind)
        vals = values_at[idx]                            # (Ni, q, dim)
        coef_tau = np.linalg.solve(V[None], vals)        # (Ni, q, dim), highest power first
        coef = coef_tau * scale[:, :, None]
        # The checks of PPoly's constructor hold by construction (increasing
        # edges, one coefficient block per interval); its C-ordered copy of
        # the coefficients is made here.
        return PPoly.construct_fast(np.ascontiguousarray(coef.transpose(1, 0, 2)), self.edges)

    def _piecewise_tables(self, kind: str):
        """The node indices ``(Ni, q)``, Vandermonde matrix ``(q, q)`` in the local
        coordinate and the power scaling ``(Ni, q)`` of :meth:`piecewise`: the same
        for every solve on this grid, computed once."""
        tables = self._piecewise_cache
        if kind not in tables:
            d, Ni = self.d, self.Ni
            if kind == "state":
                loc = np.concatenate([[0.0], self.tau])
                idx = np.arange(Ni)[:, None] * d + np.arange(d + 1)[None, :]
            else:
                loc = self.tau
                idx = np.arange(Ni)[:, None] * d + np.arange(d)[None, :]
            V = np.vander(loc, increasing=False)            # in tau in [0, 1]
            q = loc.shape[0]
            powers = np.arange(q - 1, -1, -1)
            scale = self.h[:, None] ** (-powers[None, :])    # tau = s / h
            for a in (idx, V, scale):
                a.setflags(write=False)
            tables[kind] = (idx, V, scale)
        return tables[kind]


def _lagrange_weights(nodes: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Lagrange basis through ``nodes (q,)`` evaluated at ``s (S,)``: ``(S, q)``."""
    diff = s[:, None] - nodes[None, :]
    out = np.ones((s.shape[0], nodes.shape[0]))
    for r in range(nodes.shape[0]):
        for j in range(nodes.shape[0]):
            if j != r:
                out[:, r] *= diff[:, j] / (nodes[r] - nodes[j])
    return out


class _Transcription:
    """The LGR NLP of one problem on one mesh, built once and reused."""

    def __init__(self, problem: "OptimalControlProblem", mesh: Mesh, ipopt_options: dict,
                 monitored: bool = False):
        start = time.perf_counter()
        n, m, k = problem.n_states, problem.n_inputs, problem.n_basis
        self.mesh = mesh
        self.free_tf = problem.tf is None
        t0 = problem.t0
        # A free horizon is laid out on [0, 1] and scaled by the variable T.
        grid = self.grid = LGRGrid(0.0 if self.free_tf else t0,
                                   1.0 if self.free_tf else problem.tf, mesh)
        self.t_nodes, self.t_colloc = grid.t_nodes, grid.t_colloc
        self.edges, self.quad_w = grid.edges, grid.quad_w
        self.n, self.m, self.k, self.d, self.Ni = n, m, k, grid.d, grid.Ni
        Nc = self.Nc = grid.Nc

        X = ca.MX.sym("X", n, Nc + 1)
        U = ca.MX.sym("U", m, Nc)
        c = ca.MX.sym("c", k)
        variables = [ca.vec(X), ca.vec(U)]
        if self.free_tf:
            Tf = ca.MX.sym("T")
            variables.append(Tf)
            T = t0 + (Tf - t0) * ca.DM(grid.t_colloc).T
            defect = grid.dynamics_defects(problem, X, U, T, Tf - t0)
            scale = Tf - t0
        else:
            T = ca.DM(grid.t_colloc).T
            defect = grid.dynamics_defects(problem, X, U, T)
            scale = 1.0
        Phi = problem.mapped("phi", Nc)(T, X[:, 1:], U)
        J = scale * ca.mtimes(ca.mtimes(c.T, Phi), ca.DM(grid.quad_w))
        nlp = {"x": ca.vertcat(*variables), "p": c, "f": J, "g": ca.vec(defect)}
        opts = {"expand": True, "print_time": False, "ipopt": dict(ipopt_options)}
        # The monitor is kept on the transcription: CasADi holds only a
        # reference to the callback.
        self.monitor = StallMonitor(n * Nc) if monitored else None
        if monitored:
            opts["iteration_callback"] = self.monitor
        apply_solver_threads()
        try:
            self.solver = ca.nlpsol("lgr", "ipopt", nlp, opts)
        except RuntimeError as exc:
            if "IPOPT option" not in str(exc):
                raise
            # CasADi checks the option names when it builds the solver.
            raise ValueError(f"ipopt_options: {str(exc).splitlines()[-1].split(': ', 1)[-1]}"
                             ) from None
        self.nx = n * (Nc + 1) + m * Nc + (1 if self.free_tf else 0)
        self.ng = n * Nc
        # What the solver takes for an input a solve does not give.
        self.default_in = {name: self.solver.default_in(i)
                           for i, name in enumerate(ca.nlpsol_in())}
        self._buffered: dict[int, BufferedFunction] = {}
        self.build_time = time.perf_counter() - start

    def solve(self, args: dict) -> tuple[dict, dict]:
        """IPOPT from ``args`` (nlpsol's inputs by name, missing ones at their
        defaults); ``(solution, stats)``, each output a flat array of its
        nonzeros.

        Through CasADi's buffer interface: the same call as
        ``solver(**args)`` (the same doubles in and out), without the
        conversion of each argument and result to and from a DM (measured
        0.3 to 0.4 ms of a 6 ms LQR and a 9 ms elastica solve).
        """
        # The buffers hold a call's arguments and results: one per thread.
        buffered = self._buffered.get(threading.get_ident())
        if buffered is None:
            buffered = self._buffered.setdefault(threading.get_ident(),
                                                 BufferedFunction(self.solver))
        inputs = [args.get(name, self.default_in[name]) for name in ca.nlpsol_in()]
        with interruptible():
            out = buffered(*inputs)
            stats = buffered.stats()
        # The result buffers are overwritten by the next solve.
        return {name: res.copy() for name, res in zip(ca.nlpsol_out(), out)}, stats

    def unpack(self, w: np.ndarray):
        """``(X (Nc+1, n), U (Nc, m), tf)`` from the NLP variables."""
        X, U, rest = self.grid.unpack(w, self.n, self.m)
        return X, U, float(rest[-1]) if self.free_tf else None

    def bounds(self, problem, x0, xf):
        n, m, Nc = self.n, self.m, self.Nc
        lbX = np.full((Nc + 1, n), -np.inf)
        ubX = np.full((Nc + 1, n), np.inf)
        lbX[0] = ubX[0] = x0
        if xf is not None:
            fixed = problem.terminal_fixed
            lbX[-1, fixed] = ubX[-1, fixed] = xf[fixed]
        lbu, ubu = problem.input_bounds
        lbU = np.broadcast_to(lbu, (Nc, m))
        ubU = np.broadcast_to(ubu, (Nc, m))
        lb, ub = [lbX.ravel(), lbU.ravel()], [ubX.ravel(), ubU.ravel()]
        if self.free_tf:
            lb.append([problem.tf_bounds[0]])
            ub.append([problem.tf_bounds[1]])
        return np.concatenate(lb), np.concatenate(ub)

    def guess(self, problem, x0, xf, warm_start):
        if self.free_tf:
            lo, hi = problem.tf_bounds
            tf = float(np.clip(warm_start.tf, lo, hi)) if warm_start is not None \
                else 0.5 * (lo + hi)
            t_nodes = problem.t0 + (tf - problem.t0) * self.t_nodes
            t_colloc = problem.t0 + (tf - problem.t0) * self.t_colloc
        else:
            tf, t_nodes, t_colloc = problem.tf, self.t_nodes, self.t_colloc
        if warm_start is not None:
            # For a free final time, a warm start of another horizon is
            # stretched onto the guessed one.
            stretch = ((warm_start.tf - warm_start.t0) / (tf - problem.t0) if self.free_tf
                       else 1.0)
            ts = warm_start.t0 + (t_nodes - problem.t0) * stretch
            tc = warm_start.t0 + (t_colloc - problem.t0) * stretch
            X = warm_start.state_at(np.clip(ts, warm_start.t0, warm_start.tf))
            U = warm_start.input_at(np.clip(tc, warm_start.t0, warm_start.tf))
        else:
            s = ((t_nodes - problem.t0) / (tf - problem.t0))[:, None]
            end = x0 if xf is None else np.where(np.isfinite(xf), xf, x0)
            X = x0[None, :] + s * (end - x0)[None, :]
            lbu, ubu = problem.input_bounds
            U = np.broadcast_to(np.clip(0.0, lbu, ubu), (self.Nc, self.m))
        parts = [np.asarray(X).ravel(), np.asarray(U).ravel()]
        if self.free_tf:
            parts.append([tf])
        return np.concatenate(parts)

    def grid_for(self, problem, tf: float | None) -> LGRGrid:
        """The grid in time of a solution (for a free final time, on ``[t0, tf]``)."""
        return LGRGrid(problem.t0, tf, self.mesh) if self.free_tf else self.grid

    def piecewise(self, values_at, kind: str) -> PPoly:
        return self.grid.piecewise(values_at, kind)


@dataclass(frozen=True)
class CollocationWarmStart:
    """The primal-dual point of a collocation solve, to restart IPOPT from.

    Kept in the returned trajectory's ``stats.warm_start``; a later solve on the
    same transcription (same problem, mesh and IPOPT options) given that
    trajectory as ``warm_start`` starts from these values and multipliers.
    """

    transcription: "_Transcription"
    primal: np.ndarray
    bound_multipliers: np.ndarray
    constraint_multipliers: np.ndarray

    def __reduce__(self):
        # It restarts only this process's solver object (solve_collocation
        # checks the identity), which holds buffers that do not pickle: a
        # trajectory sent to another process carries no warm start.
        return (_no_warm_start, ())


def _no_warm_start() -> None:
    return None


def get_transcription(problem, mesh: Mesh, ipopt_options: dict,
                      monitored: bool = False) -> tuple["_Transcription", bool]:
    """The cached NLP of ``problem`` on ``mesh`` and whether it was built by this call.

    ``monitored``: the NLP with a :class:`StallMonitor` as IPOPT's iteration
    callback (a separate cache entry: the callback costs a Python call per
    iteration, which solves that never stop early should not pay).
    """
    key = ("collocation", mesh, tuple(sorted((k, repr(v)) for k, v in ipopt_options.items())))
    if monitored:
        key = key + ("stall_monitor",)
    built = []

    def build():
        built.append(True)
        return _Transcription(problem, mesh, ipopt_options, monitored)
    return problem.cache(key, build), bool(built)


def solve_collocation(problem: "OptimalControlProblem", weights: np.ndarray, x0: np.ndarray,
                      xf: np.ndarray | None, *, mesh: Mesh, ipopt_options: dict,
                      warm_start: Trajectory | None, raise_on_failure: bool,
                      stall_iterations: int | None = None,
                      objective_floor: float | None = None) -> Trajectory:
    """Solve the forward problem by LGR collocation; see :func:`invoc.solve_forward`.

    ``stall_iterations``: stop IPOPT after that many consecutive iterations
    without progress, ``objective_floor``: after 50 consecutive iterates whose
    objective is below it (:class:`~invoc.forward._stall.StallMonitor`); the
    solve then fails with status :data:`~invoc.forward._stall.STALL_STATUS`
    or :data:`~invoc.forward._stall.UNBOUNDED_STATUS`.
    """
    monitored = stall_iterations is not None or objective_floor is not None
    tr, fresh = get_transcription(problem, mesh, ipopt_options, monitored)
    if tr.monitor is not None:
        tr.monitor.reset(stall_iterations, objective_floor)
    lbx, ubx = tr.bounds(problem, x0, xf)
    args = {"x0": tr.guess(problem, x0, xf, warm_start), "p": weights,
            "lbx": lbx, "ubx": ubx, "lbg": 0.0, "ubg": 0.0}
    raw = None if warm_start is None or warm_start.stats is None else warm_start.stats.warm_start
    if isinstance(raw, CollocationWarmStart) and raw.transcription is tr:
        # Same transcription: start from the previous primal-dual point.
        args["x0"], args["lam_x0"] = raw.primal, raw.bound_multipliers
        args["lam_g0"] = raw.constraint_multipliers
    start = time.perf_counter()
    sol, st = tr.solve(args)
    wall = time.perf_counter() - start
    status = st.get("return_status", "unknown")
    success = bool(st.get("success", False))
    if tr.monitor is not None and tr.monitor.stopped:
        status = tr.monitor.status
    w = sol["x"]
    lam_g = sol["lam_g"]
    X, U, tf = tr.unpack(w)
    grid = tr.grid_for(problem, tf)
    # Defect multipliers, column-major (n, Nc) -> costate at Radau points.
    lam = lam_g.reshape(tr.Nc, tr.n)
    P = -lam / grid.quad_w[:, None]
    x_pp = grid.piecewise(X, "state")
    u_pp = grid.piecewise(U, "radau")
    # Costate and input polynomials live on the Radau points; their values at
    # t0 come from the first interval's polynomial.
    p_pp = grid.piecewise(P, "radau")
    t = grid.t_nodes
    u_nodes = np.vstack([u_pp(t[:1]), U])
    p_nodes = np.vstack([p_pp(t[:1]), P])
    stats = SolverStats(
        method="collocation", success=success, status=status,
        iterations=int(st.get("iter_count", -1)), wall_time=wall,
        objective=float(sol["f"][0]),
        extra={"mesh_intervals": tr.Ni, "degree": tr.d, "n_variables": tr.nx,
               "build_time": tr.build_time if fresh else 0.0, "cached": not fresh,
               "warm_started": warm_start is not None, "free_final_time": tr.free_tf,
               "longest_stall": tr.monitor.longest if tr.monitor is not None else None},
        warm_start=CollocationWarmStart(tr, w, sol["lam_x"], lam_g))
    traj = Trajectory.from_interpolants(t, X, u_nodes, p_nodes, x_pp, u_pp, p_pp,
                                        stats=stats, quad_points=tr.d + 1, breaks=grid.edges)
    if not success and raise_on_failure:
        raise ForwardSolveError(
            f"collocation did not converge: IPOPT status {status!r} after "
            f"{stats.iterations} iterations", status=status, iterations=stats.iterations,
            method="collocation", trajectory=traj)
    return traj
