"""Errors-in-variables IOC: estimate trajectories, costates and weights together.

The residual method needs every state and input along a continuous
trajectory.  Measured data are samples, noisy, of some channels only.  This
method makes the necessary conditions of optimality *constraints* and the
distance to the data the *objective* (the KKT-constraint form of IOC):

.. math::

    \\min_{c,\\, x_i, u_i, p_i} \\frac{1}{R} \\sum_i \\sum_{s, j}
        \\Big(\\frac{y_{i,j}(t_s) - [x_i; u_i]_j(t_s)}{\\sigma_j}\\Big)^2
    \\quad\\text{s.t.}\\quad
    \\dot x_i = f,\\; \\dot p_i = -H_x,\\; H_u = 0,\\;
    \\text{transversality},\\; \\text{normalization of } c

with ``H = c^T phi + p^T f``, every trajectory and costate discretized by
Legendre-Gauss-Radau collocation (the forward solver's scheme) and the
samples matched through the collocation polynomials.  ``R`` is the number of
measured values and ``sigma_j`` the noise level of channel ``j``, so the
objective is a mean squared normalized residual: about 1 when the model
explains the data (the goodness-of-fit statistic), and IPOPT's tolerances
mean the same thing for any data scale.  The initial state is unknown like
every other value.  One sparse NLP, exact derivatives, IPOPT through CasADi.

Initialization needs no unobserved truth: (1) a dynamics-constrained fit of
each observation on a coarse mesh (the same objective, plus a tiny input
regularization chosen by the discrepancy principle, subject only to
``xdot = f``) reconstructs the missing channels where the dynamics determine
them; (2) the residual method on those
fits gives starting weights and costates; (3) the full problem from that
start.  If the residual start fails, does not converge, or converges with a
misfit above the noise level (goodness of fit above :data:`ACCEPT_FIT`), the
problem is solved again from unit weights and zero costates and the
converged solution of least misfit is kept; ``extra["start"]`` and
``extra["starts_tried"]`` say what happened.

References
----------
L. Peters, D. Fridovich-Keil, V. Rubies-Royo, C. Tomlin, C. Stachniss,
"Inferring objectives in continuous dynamic games from noise-corrupted
partial state observations", RSS 2021.

T. Gasser, L. Sroka, C. Jennen-Steinmetz, "Residual variance and residual
pattern in nonlinear regression", Biometrika 73(3), 1986; P. Hall, J. Kay,
D. Titterington, "Asymptotically optimal difference-based estimation of
variance in nonparametric regression", Biometrika 77(3), 1990 (the noise
estimate used when noise levels are not given).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from ..errors import IdentifiabilityWarning, IOCSolveError
from .._blas import apply_solver_threads
from .._channels import channel_names
from .._interrupt import solve_nlp
from .._validate import (HORIZON_RTOL, check_index, check_ipopt_options,
                         check_normalization_value)
from ..forward.collocation import DEFAULT_IPOPT_OPTIONS, LGRGrid, Mesh
from ..trajectory import SolverStats, Trajectory
from ._uncertainty import WeightCovariance, constrained_least_squares_covariance
from .result import IOCResult

__all__ = ["fit_eiv", "estimate_noise_levels", "ACCEPT_FIT"]

#: A converged solution whose goodness of fit is at most this is accepted
#: without trying further starts (the statistic is about 1 at the noise level).
ACCEPT_FIT = 1.5


@dataclass
class _Data:
    """One observation as measured values of some channels of ``[x; u]``."""

    t: np.ndarray          # (S,)
    values: np.ndarray     # (S, q)
    channels: np.ndarray   # (q,) indices into [x (0..n-1); u (n..n+m-1)]
    names: tuple


def _as_data(problem, obs, i: int) -> _Data:
    n, m = problem.n_states, problem.n_inputs
    names = channel_names(n, m)
    if isinstance(obs, Trajectory):
        obs.check_problem(problem, f"observation {i}")
        return _Data(obs.t, np.hstack([obs.x, obs.u]), np.arange(n + m), names)
    if hasattr(obs, "channels") and hasattr(obs, "values"):
        obs.check_problem(problem, f"observation {i}")
        idx = np.array([names.index(ch) for ch in obs.channels])
        return _Data(np.asarray(obs.t, float), np.asarray(obs.values, float), idx,
                     tuple(obs.channels))
    raise ValueError(f"observation {i} is a {type(obs).__name__}, not a Trajectory or Samples")


def estimate_noise_levels(t, values, order: int = 6) -> np.ndarray:
    """Difference-based noise standard deviation per column.

    For every window of ``order + 1`` consecutive samples, the unit vector
    ``d`` orthogonal to all polynomials of degree below ``order`` at the
    window's times gives a pseudo-residual ``d . y`` whose variance is the
    noise variance, whatever the (smooth) signal, up to a term of order
    ``h^order y^(order)``: the irregular-grid form of the difference-based
    estimators of Gasser et al. (1986) and Hall, Kay & Titterington (1990).
    ``t: (S,)``, ``values: (S, q)`` -> ``(q,)``.
    """
    t = np.asarray(t, float)
    y = np.asarray(values, float)
    S = t.shape[0]
    if S < order + 1:
        raise ValueError(f"at least {order + 1} samples are needed to estimate a noise level, "
                         f"got {S}")
    idx = np.arange(S - order)[:, None] + np.arange(order + 1)[None, :]
    tw = t[idx]
    s = (tw - tw[:, :1]) / (tw[:, -1:] - tw[:, :1])           # local times in [0, 1]
    V = s[:, :, None] ** np.arange(order)[None, None, :]       # (W, order+1, order)
    # The null vector of V^T is the last left singular vector of V.
    U, _, _ = np.linalg.svd(V, full_matrices=True)
    d = U[:, :, -1]                                            # (W, order+1), unit norm
    e = np.einsum("wj,wjq->wq", d, y[idx])
    return np.sqrt(np.mean(e ** 2, axis=0))


def _noise_levels(problem, data: list[_Data], noise_levels) -> np.ndarray:
    """Per-channel sigma of every channel of [x; u], shape (n + m,)."""
    nc = problem.n_states + problem.n_inputs
    if noise_levels is not None:
        try:
            sig = np.asarray(noise_levels, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"noise_levels must be a positive number or one per channel "
                            f"({nc} = n_states + n_inputs), got {noise_levels!r}") from None
        if sig.ndim > 1 or sig.size not in (1, nc):
            raise ValueError(f"noise_levels must be one positive number or {nc} of them (one "
                             f"per state and input channel, in the order "
                             f"{list(problem.state_names) + list(problem.input_names)}), got "
                             f"shape {sig.shape}")
        sig = np.broadcast_to(sig.reshape(-1), (nc,)).copy()
        if np.any(~np.isfinite(sig)) or np.any(sig <= 0):
            raise ValueError(f"noise_levels must be positive and finite, got {sig}")
        return sig
    # Pool the estimates of all observations measuring a channel; floor them
    # at 1e-4 of the channel's spread so that noise-free data stay well scaled
    # (below that IPOPT's restoration phase failed on noise-free LQR data).
    acc = np.zeros(nc)
    cnt = np.zeros(nc)
    spread = np.zeros(nc)
    for d in data:
        est = estimate_noise_levels(d.t, d.values)
        acc[d.channels] += est ** 2 * len(d.t)
        cnt[d.channels] += len(d.t)
        spread[d.channels] = np.maximum(spread[d.channels], np.std(d.values, axis=0))
    sig = np.sqrt(acc / np.maximum(cnt, 1))
    floor = 1e-4 * np.where(spread > 0, spread, 1.0)
    return np.maximum(sig, floor)


class _Block:
    """The collocation variables of one observation and their constraints."""

    def __init__(self, problem, grid: LGRGrid, data: _Data, c, *,
                 transversality, free_final_time: bool, optimality: bool,
                 input_reg: float):
        n, m, Nc = problem.n_states, problem.n_inputs, grid.Nc
        # Only the structure of `data` (sample times, channels) enters: the
        # values are parameters, so a cached block holds no data of its own.
        self.grid = grid
        self.X = ca.MX.sym("X", n, Nc + 1)
        self.U = ca.MX.sym("U", m, Nc)
        self.P = ca.MX.sym("P", n, Nc + 1) if optimality else None
        T = ca.DM(grid.t_colloc).T
        Xc = self.X[:, 1:]
        g = [ca.vec(grid.dynamics_defects(problem, self.X, self.U, T))]
        if optimality:
            Pc = self.P[:, 1:]
            out = problem.mapped("pontryagin", Nc)(T, Xc, self.U, Pc, c)
            pdot, Hu = out[1], out[2]
            g.append(ca.vec(ca.mtimes(self.P, grid.D) - pdot))
            g.append(ca.vec(Hu))
            ends = np.flatnonzero(np.broadcast_to(np.asarray(transversality, bool), (n,)))
            if ends.size:        # p_i(tf) = 0 for the components with a free end
                g.append(self.P[ends.tolist(), -1])
            if free_final_time:
                # H(tf) = 0, the free-time condition.  Along the trajectory H
                # is then constant up to the discretization (time-invariant
                # problems): imposing H = 0 at every point as well would
                # over-determine the discrete system.
                g.append(problem.hamiltonian(T[-1], Xc[:, -1], self.U[:, -1], Pc[:, -1], c))
        self.g = ca.vertcat(*g)
        Ex, Eu = grid.interpolation_matrices(data.t)
        model = ca.vertcat(ca.mtimes(self.X, Ex.T), ca.mtimes(self.U, Eu.T))   # (n+m, S)
        rows = [int(j) for j in data.channels]
        # The measured values and the channels' inverse noise levels are
        # parameters of the NLP, not constants: one solver then serves any
        # data at the same sample times and channels (_cached_solver).
        self.Y = ca.MX.sym("Y", len(rows), len(data.t))
        self.inv_sigma = ca.MX.sym("inv_sigma", len(rows))
        resid = ca.mtimes(ca.diag(self.inv_sigma), model[rows, :] - self.Y)
        self.params = [ca.vec(self.Y), self.inv_sigma]
        self.resid = ca.vec(resid)      # normalized misfit: unit noise variance per entry
        self.sq = ca.sumsqr(resid)
        self.n_values = data.values.size
        self.reg = input_reg * ca.sumsqr(self.U) / max(Nc * m, 1)
        self.vars = [ca.vec(self.X), ca.vec(self.U)] + ([ca.vec(self.P)] if optimality else [])

    @staticmethod
    def param_values(data: _Data, sigma: np.ndarray) -> np.ndarray:
        """Values of :attr:`params` for ``data`` (``vec`` is column-major: sample by sample)."""
        return np.concatenate([data.values.ravel(), 1.0 / sigma[data.channels]])

    def unpack(self, w, n, m):
        X, U, rest = self.grid.unpack(w, n, m)
        return X, U, rest.reshape(self.grid.Nc + 1, n) if self.P is not None else None

    def size(self, n, m):
        Nc = self.grid.Nc
        return n * (Nc + 1) + m * Nc + (n * (Nc + 1) if self.P is not None else 0)


def _initial_block_guess(grid: LGRGrid, data: _Data, n: int, m: int):
    """Observed channels interpolated linearly to the nodes; the others zero."""
    X = np.zeros((grid.Nc + 1, n))
    U = np.zeros((grid.Nc, m))
    for col, ch in enumerate(data.channels):
        if ch < n:
            X[:, ch] = np.interp(grid.t_nodes, data.t, data.values[:, col])
        else:
            U[:, ch - n] = np.interp(grid.t_colloc, data.t, data.values[:, col])
    return X, U


#: NLPs kept per problem (each with its IPOPT instance): a repeated fit of
#: new data at the same sample times and channels reuses them.
SOLVER_CACHE_SIZE = 16


def _structure_key(grid: LGRGrid, data: _Data) -> tuple:
    """What an NLP depends on besides the data values: mesh, sample times, channels."""
    import hashlib
    digest = hashlib.sha1(np.ascontiguousarray(data.t, float).tobytes()).hexdigest()
    return (grid.Ni, grid.d, hashlib.sha1(np.asarray(grid.edges, float).tobytes()).hexdigest(),
            digest,
            tuple(int(c) for c in data.channels))


def _cached_solver(problem, key, build):
    """``build()``'s value for ``key``, built once per problem (least recently used kept).

    Returns the cached value and whether it was built now.
    """
    built = []

    def build_once():
        built.append(True)
        return build()
    return problem.cache(("eiv", key), build_once, size=SOLVER_CACHE_SIZE), bool(built)


@lru_cache(maxsize=64)
def _grid(t0: float, tf: float, intervals: int, degree: int) -> LGRGrid:
    # Building the Radau tables costs about 0.1 s; the grid is read-only.
    return LGRGrid(t0, tf, Mesh.make(intervals, degree))


def _csc(J: ca.DM):
    import scipy.sparse as sp
    rows, cols = J.sparsity().get_triplet()
    return sp.csc_matrix((np.asarray(J.nonzeros(), float), (rows, cols)), shape=J.shape)


def _nlpsol(what, nlp, ipopt_options):
    apply_solver_threads()
    return ca.nlpsol(what, "ipopt", nlp,
                     {"expand": True, "print_time": False, "ipopt": ipopt_options})


def _options_key(options: dict) -> tuple:
    return tuple(sorted((str(k), repr(v)) for k, v in options.items()))


def fit_eiv(problem, observations, *, noise_levels=None, intervals: int | None = None,
            degree: int = 6, normalization: str = "first", normalization_index: int = 0,
            normalization_value: float = 1.0, nonnegative: bool = False, transversality: bool | None = None,
            final_time: str | None = None, initial_weights=None, initial_trajectories=None,
            initial_costates: str = "residual", hold_weights_first: bool = False,
            input_regularization: float = 1e-8, ipopt_options: dict | None = None,
            raise_on_failure: bool = True, client=None, profile: bool = False) -> IOCResult:
    """Errors-in-variables IOC on samples of some or all channels.

    Parameters
    ----------
    problem : OptimalControlProblem
    observations : Trajectory, Samples, or a list of them
        Each observation is matched through its samples only (a Trajectory's
        own sample times and all its channels; a Samples' channels).  All
        share the weights; each has its own trajectory and costate on
        ``[problem.t0, problem.tf]``.
    noise_levels : float or array_like (n + m,), optional
        Standard deviation of each channel's noise, in the order
        ``x1..xn, u1..um``.  Default: estimated from the data by a
        difference-based estimator (:func:`estimate_noise_levels`), floored at
        1e-4 of the channel's spread.
    intervals : int, optional
        Collocation intervals per observation; default
        ``clip(samples / 4, 10, 200)``, so nodes lie near the samples.
    degree : int
        Collocation points per interval (default 6; measured:
        ``docs/measured-choices.md``).
    normalization : {"first"}
        The residual method's ``"first"``: ``c[normalization_index] =
        normalization_value`` (default ``c[0] = 1``, the dissertation's).  The
        other normalizations are not offered: the fixed weight is what makes
        the estimate's covariance well defined.
    normalization_index, normalization_value
        The weight fixed and its value.
    nonnegative : bool
        Constrain ``c >= 0``.
    transversality : bool, optional
        Impose ``p_i(tf) = 0`` on the free components of
        ``problem.terminal`` (on every component when none is free); default
        when some component is free.
    final_time : {"fixed", "free"} or None
        ``"free"`` imposes ``H(tf) = 0`` on each trajectory (for a
        time-invariant problem ``H`` is then zero along all of it, as the
        residual method's option of the same name imposes).
        Default (None): ``"free"`` for a problem with ``tf="free"``.  Then
        each observation's horizon ends at its last sample (the time the
        walker, say, reached the goal), which must lie in ``tf_bounds``.
    initial_weights : array_like (k,) or (s, k), optional
        Start from these weights instead of the residual method's; with
        several rows, from each in turn until one converges at the noise
        level (with ``hold_weights_first``, in the order of their held
        misfits).
    initial_trajectories : Trajectory or list of them, optional
        One full-state trajectory per observation (e.g. a reconstruction
        from the measured channels by differential flatness) to start from
        instead of the dynamics-constrained initialization fit (1).  The
        residual method on them gives the starting weights and costates
        (unless ``initial_weights`` is given).  Systems with many unmeasured
        states converge from a good reconstruction in a few dozen iterations
        where the fit from the measured channels alone (unmeasured states and
        inputs starting at zero) may not converge at all.
    initial_costates : {"residual", "zero"}
        Costates that go with given or unit starting weights: ``"residual"``
        (default) the residual method's least-squares costates for those
        weights along the initialization fits, which satisfy ``H_u = 0`` as
        well as the fits allow (from zero costates IPOPT drifted to a
        degenerate extremal on noisy walking samples); ``"zero"`` zero
        costates, for starts where the initialization trajectories fit the
        necessary conditions poorly for those weights (measured on a
        quadrotor's flatness reconstruction: the residual costates for unit
        weights led IPOPT to a restoration failure, zero costates converged).
        The residual method's own start always has its own costates.
    hold_weights_first : bool
        Solve the full problem from each start in two steps: first with the
        weights held at the start's values (the trajectories, inputs and
        costates settle on extremals of that cost that fit the samples as
        well as it allows: a point that satisfies every constraint), then
        with the weights free from there.  Default False.  The start's
        trajectories satisfy the necessary conditions only in least squares,
        and from such an infeasible start IPOPT's first steps can leave for a
        degenerate extremal: measured on a noisy 3.6 s walk
        (:mod:`invoc.systems.walking`, positions and heading at 100 Hz), the
        one-step solve from unit weights hit 300 iterations (misfit 152) and
        from the true weights 150 (misfit 1100); with the weights held first
        both converged at the noise level (8 + 136 and 26 + 6 iterations).  The
        held step costs 5-26 iterations on walks where the one-step solve
        converges, with the same estimate.  Every start is held before any
        full solve, and the full solves begin with the start whose held
        misfit is least (the held misfit says how near a start is: 14.5 for
        unit weights, 0.98 for the true weights on that walk).
    input_regularization : float
        Smallest weight of ``mean(u^2)`` in the initialization fit (1) only
        (not in the final problem).  The weight is raised from it until the
        fit's misfit reaches the noise level (the discrepancy principle; the
        values used are in ``extra["initialization_regularization"]``), so
        that the fit smooths the noise instead of interpolating it.
    ipopt_options : dict, optional
        Passed to IPOPT for the final problem, on top of the forward solver's
        defaults (the initialization fits use the defaults).
    raise_on_failure : bool
        Raise :class:`~invoc.errors.IOCSolveError` if IPOPT does not converge
        (default); otherwise return with ``success=False``.
    client : distributed.Client, optional
        Run the initialization fits (1), one task per observation, on this
        Dask cluster; the problem travels pickled, once per task, and each
        worker keeps its own solver cache.  The full problem (3) couples all
        observations through ``c`` and is solved in this process, as are the
        residual start (2) and diagnostics (milliseconds per observation).
        The weights are those of the local fit (the tests hold them within
        1e-12).  See ``docs/scale.md``.
    profile : bool
        Also compute each free weight's profile-likelihood interval and
        identifiability flag (:func:`invoc.ioc.profile.profile_intervals`,
        95%), stored in ``extra["profile_intervals"]``: the honest
        uncertainty where the standard errors' linearization is not valid.
        Each profile point is a re-solve of the NLP with that weight held
        (a few dozen per weight); default False.

    Returns
    -------
    IOCResult
        With the residual method's identifiability diagnostics evaluated at
        the estimated trajectories (``eigenvalues``, ``condition``,
        ``unidentified``, and an ``IdentifiabilityWarning`` when some weight
        combination is not determined), ``trajectories`` (the estimated, denoised and completed
        trajectories with their costates), ``noise_levels`` (by channel
        name), ``goodness_of_fit`` (mean squared normalized residual at the
        solution; about 1 when the model explains the data),
        ``standard_errors`` and ``covariance`` of the weights (Gauss-Newton,
        from the curvature of the misfit under the constraints and the
        normalization, :mod:`invoc.ioc._uncertainty`; 0 for the fixed
        weight, NaN with ``extra["standard_errors_message"]`` saying why when
        undetermined), ``extra["start"]`` (which initialization was used),
        ``extra["decision_vector"]`` (the NLP's solution, the warm start of
        the profile re-fits) and, with ``profile``,
        ``extra["profile_intervals"]``.
    """
    start_time = time.perf_counter()
    if client is not None:
        from .._dask import check_client
        check_client(client)
    inputs = _check_inputs(problem, observations, normalization, normalization_index,
                           normalization_value, transversality, final_time)
    sigma = _noise_levels(problem, inputs.data, noise_levels)
    # A solve that has not converged in 200 iterations is going astray (it
    # converges in 5-40 from a good start); the next start is a better use of
    # the time.
    opts = check_ipopt_options(ipopt_options, dict(DEFAULT_IPOPT_OPTIONS, max_iter=200))
    grids = _grids(problem, inputs, intervals, degree)
    init = _initialization(problem, inputs, grids, sigma, initial_trajectories,
                           input_regularization, raise_on_failure, client)
    if initial_costates not in ("residual", "zero"):
        raise ValueError(f"initial_costates must be 'residual' or 'zero', got {initial_costates!r}")
    starts = _starts(problem, inputs, grids, init.fits, initial_weights, normalization_value,
                     initial_costates)
    solution = _solve(problem, inputs, grids, sigma, opts, init.fits, starts, nonnegative,
                      normalization_value, raise_on_failure, hold_weights_first)
    options = dict(noise_levels=noise_levels, intervals=intervals, degree=degree,
                   normalization=normalization, normalization_index=inputs.normalization_index,
                   normalization_value=normalization_value,
                   nonnegative=nonnegative, transversality=inputs.transversality,
                   final_time=inputs.final_time, ipopt_options=ipopt_options)
    result = _build_result(problem, inputs, sigma, init, solution, options, start_time)
    if profile:
        from .profile import profile_intervals
        result.extra["profile_intervals"] = profile_intervals(problem, observations, result)
        result.elapsed = time.perf_counter() - start_time
    return result


# ---------------------------------------------------------------------------
# The stages of fit_eiv: check the input, initialize, solve, build the result
# ---------------------------------------------------------------------------

@dataclass
class _Inputs:
    """The arguments of :func:`fit_eiv` checked, with their defaults resolved."""

    data: list            # one _Data per observation
    ends: list            # each observation's final time
    normalization_index: int
    final_time: str       # "fixed" or "free"
    transversality: bool
    end_mask: np.ndarray  # (n,) components with p_i(tf) = 0

    @property
    def free_final_time(self) -> bool:
        return self.final_time == "free"


def _check_inputs(problem, observations, normalization, normalization_index,
                  normalization_value, transversality, final_time) -> _Inputs:
    if isinstance(observations, (list, tuple)):
        obs_list = list(observations)
    else:
        obs_list = [observations]
    if not obs_list:
        raise ValueError("observations is empty")
    n, k = problem.n_states, problem.n_basis
    if normalization != "first":
        raise ValueError(f"normalization must be 'first' for method='eiv', got "
                         f"{normalization!r}")
    normalization_index = check_index(normalization_index, "normalization_index", k)
    check_normalization_value(normalization_value)
    if final_time is None:
        final_time = "free" if problem.free_final_time else "fixed"
    if final_time not in ("fixed", "free"):
        raise ValueError(f"final_time must be 'fixed', 'free' or None, got {final_time!r}")
    free_end = problem.terminal_free
    if transversality is None:
        transversality = bool(free_end.any())
    # Where p_i(tf) = 0: the free components (every one when none is free).
    end_mask = (free_end if free_end.any() else np.ones(n, bool)) if transversality \
        else np.zeros(n, bool)
    data = [_as_data(problem, obs, i) for i, obs in enumerate(obs_list)]
    ends = []
    for i, d in enumerate(data):
        if len(d.t) < 8:
            raise ValueError(f"observation {i} has {len(d.t)} samples; at least 8 are needed")
        if problem.free_final_time:
            # Each observation ends where its samples end.
            lo, hi = problem.tf_bounds
            span = hi - problem.t0
            if d.t[0] < problem.t0 - 1e-9 * span or not lo <= d.t[-1] <= hi:
                raise ValueError(f"observation {i} spans [{d.t[0]}, {d.t[-1]}]: with a free "
                                 f"final time it must start at or after t0={problem.t0} and "
                                 f"end (its final time) in tf_bounds={problem.tf_bounds}")
            ends.append(float(d.t[-1]))
            continue
        span = problem.tf - problem.t0
        if d.t[0] < problem.t0 - HORIZON_RTOL * span or d.t[-1] > problem.tf + HORIZON_RTOL * span:
            raise ValueError(f"observation {i} has samples outside the horizon "
                             f"[{problem.t0}, {problem.tf}]")
        ends.append(problem.tf)
    return _Inputs(data, ends, normalization_index, final_time, transversality, end_mask)


def _grids(problem, inputs: _Inputs, intervals, degree) -> list:
    """The collocation grid of each observation (nodes near its samples)."""
    grids = []
    for d, tf in zip(inputs.data, inputs.ends):
        Ni = intervals if intervals is not None else int(np.clip(-(-len(d.t) // 4), 10, 200))
        grids.append(_grid(float(problem.t0), float(tf), Ni, int(degree)))
    return grids


@dataclass
class _Initialization:
    """Stage (1): each observation's trajectory on its final grid."""

    fits: list       # per observation: X at the nodes, U at the collocation points, U at the nodes
    failures: list   # messages of initialization fits that did not converge
    built: list      # per initialization NLP: whether it was built now (not cached)
    regularization: list = field(default_factory=list)   # per fit: the discrepancy principle's


def _initialization(problem, inputs: _Inputs, grids, sigma, initial_trajectories,
                    input_regularization, raise_on_failure, client=None) -> _Initialization:
    """Stage (1): the given trajectories, or a dynamics-constrained fit of each observation.

    The fit completes the unmeasured channels.  It runs on a coarse mesh
    (about one interval per 12 samples) with the input regularization of the
    discrepancy principle (:func:`_discrepancy_fit`): with the input free,
    the fit would interpolate the noise and give the residual method a
    wiggly start.  The fits are independent, so with a Dask ``client``
    they run as one task per observation on its workers.
    """
    data = inputs.data
    fits, init_failures, built = [], [], []
    if initial_trajectories is not None:
        guesses = (list(initial_trajectories)
                   if isinstance(initial_trajectories, (list, tuple)) else [initial_trajectories])
        if len(guesses) != len(data):
            raise ValueError(f"initial_trajectories has {len(guesses)} trajectories for "
                             f"{len(data)} observations")
        for i, (grid, tr) in enumerate(zip(grids, guesses)):
            if not isinstance(tr, Trajectory):
                raise ValueError(f"initial_trajectories[{i}] is a {type(tr).__name__}, "
                                 f"not a Trajectory")
            tr.check_problem(problem, f"initial_trajectories[{i}]")
            fits.append((tr.state_at(grid.t_nodes), tr.input_at(grid.t_colloc),
                         tr.input_at(grid.t_nodes)))
        return _Initialization(fits, init_failures, built)
    pieces = [(float(problem.t0), grid.t_nodes, grid.t_colloc, grid.d, d, sigma,
               float(input_regularization), i) for i, (grid, d) in enumerate(zip(grids, data))]
    if client is None:
        outcomes = (_initialization_fit(problem, *args) for args in pieces)
    else:
        outcomes = _initialization_on_cluster(client, problem, pieces)
    regularization = []
    for fit, failure, fresh, lam in outcomes:
        if failure is not None:
            if raise_on_failure:
                raise IOCSolveError(failure)
            init_failures.append(failure)
        fits.append(fit)
        built.append(fresh)
        regularization.append(lam)
    return _Initialization(fits, init_failures, built, regularization)


#: The initialization fit's input regularization is raised until the fit's
#: misfit reaches the noise level (goodness of fit DISCREPANCY_TARGET), by
#: factors of 10 and then bisection to within a factor of 2, at most this high.
DISCREPANCY_TARGET = 1.0
_MAX_REGULARIZATION = 1e8


def _discrepancy_fit(solver, misfit, w0, pvals, lam0: float):
    """The dynamics-constrained fit of stage (1), smoothed by the discrepancy principle.

    With the inputs nearly free (``lam0``) the fit interpolates the noise:
    its misfit drops below the noise level and the unmeasured channels (the
    velocities and inputs behind positions) come out wild, which gives the
    residual start weights near zero on every input term (measured on noisy
    walking samples: velocities wrong by 7 m/s, starting weights ``[1, 0, 0,
    0, 0]``).  Morozov's discrepancy principle chooses the regularization
    ``lam`` of ``mean(u^2)`` at which the misfit equals the noise level
    (goodness of fit 1): the smoothest dynamics-constrained trajectory that
    the data allow.  ``lam`` is an NLP parameter, so the search reuses one
    solver, each solve warm-started from the previous one.

    Returns the solution and IPOPT stats at the largest ``lam`` tried whose
    misfit is at most :data:`DISCREPANCY_TARGET` (or at ``lam0`` when even
    that one's misfit is above it), and that ``lam``.
    """
    def solve(lam, x0):
        sol, st = solve_nlp(solver, x0=x0, p=np.append(pvals, lam), lbg=0.0, ubg=0.0)
        w = np.asarray(sol["x"]).ravel()
        value = float(misfit(w, pvals)) if st.get("success", False) else np.inf
        return sol, st, w, value

    best = solve(lam0, w0)
    if not best[1].get("success", False) or best[3] >= DISCREPANCY_TARGET:
        return best[0], best[1], lam0
    lo, hi, lam = lam0, None, lam0
    while hi is None or hi / lo > 2.0:
        lam = lam * 10.0 if hi is None else np.sqrt(lo * hi)
        if lam > _MAX_REGULARIZATION:
            break
        trial = solve(lam, best[2])
        if trial[3] <= DISCREPANCY_TARGET:
            lo, best = lam, trial
        else:
            hi = lam
    return best[0], best[1], lo



def _initialization_fit(problem, t0, t_nodes, t_colloc, degree, d: _Data, sigma,
                        input_regularization, i):
    """One observation's initialization fit on its coarse mesh, resampled to its grid.

    Returns ``((X at t_nodes, U at t_colloc, U at t_nodes), failure message
    or None, whether the NLP was built now, the input regularization used)``.
    """
    n, m = problem.n_states, problem.n_inputs
    coarse = _grid(t0, float(t_nodes[-1]), int(np.clip(len(d.t) // 12, 4, 50)), degree)

    def build_fit():
        lam = ca.MX.sym("lam")       # the input regularization, a parameter
        blk = _Block(problem, coarse, d, None, transversality=False,
                     free_final_time=False, optimality=False, input_reg=lam)
        nlp = {"x": ca.vertcat(*blk.vars), "p": ca.vertcat(*blk.params, lam),
               "f": blk.sq / blk.n_values + blk.reg, "g": blk.g}
        misfit = ca.Function("eiv_fit_misfit", [nlp["x"], ca.vertcat(*blk.params)],
                             [blk.sq / blk.n_values])
        return blk, _nlpsol("eiv_fit", nlp, dict(DEFAULT_IPOPT_OPTIONS)), misfit

    (blk, fit_solver, misfit), fresh = _cached_solver(
        problem, ("fit", _structure_key(coarse, d)), build_fit)
    X0, U0 = _initial_block_guess(coarse, d, n, m)
    w0 = np.concatenate([X0.ravel(), U0.ravel()])
    sol, st, lam = _discrepancy_fit(fit_solver, misfit, w0, _Block.param_values(d, sigma),
                                    float(input_regularization))
    failure = None
    if not st.get("success", False):
        failure = (f"the initialization fit of observation {i} did not converge: "
                   f"IPOPT status {st.get('return_status')!r}")
    X, U, _ = blk.unpack(np.asarray(sol["x"]).ravel(), n, m)
    x_pp, u_pp = coarse.piecewise(X, "state"), coarse.piecewise(U, "radau")
    return (x_pp(t_nodes), u_pp(t_colloc), u_pp(t_nodes)), failure, fresh, lam


def _initialization_fit_remote(blob: bytes, *args):
    from .._dask import loads_cached
    return _initialization_fit(loads_cached(blob), *args)


def _initialization_on_cluster(client, problem, pieces):
    """The initialization fits as tasks of a Dask cluster, yielded in observation order."""
    import pickle

    from .._dask import check_client, map_bounded, n_workers
    check_client(client)
    blob = pickle.dumps(problem)
    results: dict = {}
    nxt = 0
    for i, out in map_bounded(client, _initialization_fit_remote,
                              ((blob, *args) for args in pieces),
                              window=2 * n_workers(client), name="invoc-eiv-init"):
        results[i] = out
        while nxt in results:          # in order, so that the first failure raised is the
            yield results.pop(nxt)     # lowest-numbered observation's, as in process
            nxt += 1


def _costate_start(problem, trajs, grids, transversality: bool, final_time: str,
                   zero: bool = False):
    """``costates_for(c)``: per observation, the starting costate at the nodes for weights ``c``.

    The residual method's least-squares costate of each fit for ``c``
    (:func:`~invoc.ioc.residual.reduced_forms`); zero costates where the
    fits do not determine one, or everywhere with ``zero``.
    """
    from .residual import reduced_forms
    # Computed on the first call (most fits never need them); None: zeros.
    reductions = [None] if zero else []

    def costates_for(c):
        if not reductions:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", IdentifiabilityWarning)
                    reductions.append(reduced_forms(problem, trajs,
                                                    transversality=transversality,
                                                    final_time=final_time)[0])
            except (IOCSolveError, ValueError, np.linalg.LinAlgError):
                reductions.append(None)
        if reductions[0] is None:
            return [np.zeros((g.Nc + 1, problem.n_states)) for g in grids]
        return [np.asarray(r.costate_interpolant(np.asarray(c, float))(g.t_nodes))
                for r, g in zip(reductions[0], grids)]
    return costates_for


def _starts(problem, inputs: _Inputs, grids, fits, initial_weights,
            normalization_value, initial_costates: str = "residual") -> list:
    """Stage (2): starting weights and costates, in the order they are tried.

    The residual method's on the fits, then, if the solve from it fails,
    unit weights.  Each start is ``(kind, c0, P0s)`` (``P0s`` may be a callable
    giving them).  Given or unit weights
    start with the costates that fit the necessary conditions best along the
    fits for those weights (the residual method's costate map,
    :func:`_costate_start`): zero costates violate ``H_u = 0`` by the whole
    input term, and from them IPOPT drifted to the degenerate extremal with
    every input weight near zero on noisy walking samples.
    """
    k = problem.n_basis
    trajs = [Trajectory(g.t_nodes, X, Un) for g, (X, _, Un) in zip(grids, fits)]
    costates_for = _costate_start(problem, trajs, grids, bool(inputs.end_mask.any()),
                                  inputs.final_time, zero=initial_costates == "zero")
    unit = np.ones(k) * normalization_value
    if initial_weights is not None:
        rows = np.asarray(initial_weights, float)
        if rows.ndim == 1:
            c_given = problem.check_weights(rows, "initial_weights")
            return [("given weights", c_given, costates_for(c_given))]
        if rows.ndim != 2 or rows.shape[0] == 0:
            raise ValueError(f"initial_weights must have shape (k,) or (starts, k), got "
                             f"{rows.shape}")
        checked = [problem.check_weights(r, f"initial_weights[{i}]") for i, r in enumerate(rows)]
        return [(f"given weights {i}", c, lambda c=c: costates_for(c))   # only if tried
                for i, c in enumerate(checked)]
    starts = []
    try:
        from .residual import fit_residual
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", IdentifiabilityWarning)
            res = fit_residual(problem, trajs, normalization="first",
                               normalization_index=inputs.normalization_index,
                               normalization_value=normalization_value,
                               transversality=bool(inputs.end_mask.any()),
                               final_time=inputs.final_time)
        if not np.all(np.isfinite(res.weights)):
            raise IOCSolveError("non-finite starting weights")
        starts.append(("residual", np.asarray(res.weights, float),
                       [cs.costate_at(g.t_nodes) for g, cs in zip(grids, res.costates)]))
        fallback = "fallback (unit weights): the solve from the residual start did not " \
                   "converge"
    except Exception as exc:
        fallback = f"fallback (unit weights): residual start failed: {exc}"
    starts.append((fallback, unit, lambda: costates_for(unit)))   # only if tried
    return starts


@dataclass
class _Solution:
    """Stage (3): the full problem's best solution and what produced it."""

    success: bool
    sol: dict        # IPOPT's solution (x, f, ...)
    stats: dict      # IPOPT's stats
    start: str       # kind of the start it came from
    c0: np.ndarray   # the starting weights
    tried: list      # one line per start tried
    blocks: list     # the _Block of each observation
    jac: object      # Function (w, params) -> Jacobians of misfit and constraints
    pvals: np.ndarray
    cached: bool     # whether the NLP came from the problem's cache


def _full_nlp(problem, inputs: _Inputs, grids, opts):
    """The full errors-in-variables NLP, built once per structure and cached on the problem.

    Its key is everything it depends on besides the data values (meshes,
    sample times, channels, conditions, IPOPT options).  Returns
    ``((blocks, w, params, g, solver, jac, misfit), fresh)``: ``jac`` gives
    the Jacobians of the normalized residuals and of the constraints (for
    the weights' covariance), ``misfit`` the objective, both functions of
    ``(w, params)``.
    """
    k = problem.n_basis
    data, end_mask = inputs.data, inputs.end_mask

    def build_full():
        c = ca.MX.sym("c", k)
        blocks = [_Block(problem, g, d, c, transversality=end_mask,
                         free_final_time=inputs.free_final_time, optimality=True, input_reg=0.0)
                  for g, d in zip(grids, data)]
        J = sum(b.sq for b in blocks) / sum(b.n_values for b in blocks)
        g_all = ca.vertcat(*[b.g for b in blocks])
        w = ca.vertcat(c, *[v for b in blocks for v in b.vars])
        params = ca.vertcat(*[v for b in blocks for v in b.params])
        solver = _nlpsol("eiv", {"x": w, "p": params, "f": J, "g": g_all}, opts)
        resid = ca.vertcat(*[b.resid for b in blocks])
        jac = ca.Function("eiv_jacobians", [w, params],
                          [ca.jacobian(resid, w), ca.jacobian(g_all, w)])
        misfit = ca.Function("eiv_misfit", [w, params], [J])
        try:
            jac, misfit = jac.expand(), misfit.expand()
        except RuntimeError:     # not expandable (MX-only nodes): keep MX
            pass
        return blocks, w, params, g_all, solver, jac, misfit

    full_key = ("eiv", tuple(_structure_key(g, d) for g, d in zip(grids, data)),
                tuple(bool(v) for v in end_mask), bool(inputs.free_final_time),
                _options_key(opts))
    return _cached_solver(problem, full_key, build_full)


def _variable_bounds(nw: int, k: int, index: int, value: float, nonnegative: bool):
    """Bounds of the NLP's ``nw`` variables (the ``k`` weights first): the
    normalized weight held at ``value``, the weights ``>= 0`` with ``nonnegative``."""
    lbx = np.full(nw, -np.inf)
    ubx = np.full(nw, np.inf)
    if nonnegative:
        lbx[:k] = 0.0
    lbx[index] = ubx[index] = value
    return lbx, ubx


def _solve(problem, inputs: _Inputs, grids, sigma, opts, fits, starts, nonnegative,
           normalization_value, raise_on_failure, hold_weights_first=False) -> _Solution:
    """Stage (3): the full errors-in-variables problem, from each start in turn.

    Built once per structure (meshes, sample times, channels, conditions,
    IPOPT options) and cached on the problem with the data as parameters,
    solved from each start until one converges at the noise level.  With
    ``hold_weights_first`` each start is first made feasible by the same
    NLP with the weights held at the start (their bounds set equal), so no
    second NLP is built.
    """
    k = problem.n_basis
    data, index = inputs.data, inputs.normalization_index
    (blocks, w, params, g_all, solver, jac, _), fresh = _full_nlp(problem, inputs, grids, opts)
    pvals = np.concatenate([_Block.param_values(d, sigma) for d in data])
    lbx, ubx = _variable_bounds(w.shape[0], k, index, normalization_value, nonnegative)
    tried, best = [], None

    def prepared(start):
        start_kind, c0, P0s = start
        P0s = P0s() if callable(P0s) else P0s
        c0 = np.maximum(c0, 0.0) if nonnegative else np.asarray(c0, float).copy()
        c0[index] = normalization_value
        w0 = np.concatenate([c0] + [np.concatenate([X.ravel(), U.ravel(), P.ravel()])
                                    for (X, U, _), P in zip(fits, P0s)])
        return start_kind, c0, w0

    if hold_weights_first:
        # Every start held first; the full solves then begin with the start
        # whose held extremals fit the samples best (unconverged holds last).
        held = []
        for i, start in enumerate(starts):
            start_kind, c0, w0 = prepared(start)
            w0, misfit = _held_start(solver, w0, pvals, lbx, ubx, c0, k, start_kind, tried)
            held.append((misfit, i, start_kind, c0, w0))
        queue = [(kind, c0, w0) for _, _, kind, c0, w0 in sorted(held, key=lambda h: h[:2])]
    else:
        queue = (prepared(start) for start in starts)
    for start_kind, c0, w0 in queue:
        sol, st = solve_nlp(solver, x0=w0, p=pvals, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
        ok = bool(st.get("success", False))
        tried.append(f"{start_kind.split(':')[0]}: {st.get('return_status')} "
                     f"({st.get('iter_count')} iterations, objective {float(sol['f']):.3g})")
        # Keep the converged solution of least misfit; one whose misfit is
        # already at the noise level (goodness of fit <= ACCEPT_FIT) ends the search.
        if best is None or (ok and (not best[0] or float(sol["f"]) < float(best[1]["f"]))):
            best = (ok, sol, st, start_kind, c0)
        if ok and float(sol["f"]) <= ACCEPT_FIT:
            break
    success, sol, st, start_kind, c0 = best
    if not success and raise_on_failure:
        raise IOCSolveError(f"errors-in-variables IOC did not converge from any start: IPOPT "
                            f"status {st.get('return_status', 'unknown')!r}; tried "
                            f"{'; '.join(tried)}")
    return _Solution(success, sol, st, start_kind, c0, tried, blocks, jac, pvals, not fresh)


def _held_start(solver, w0, pvals, lbx, ubx, c0, k, start_kind, tried):
    """The start ``w0`` moved onto the constraints with the weights held at ``c0``.

    Returns ``(w, misfit)``: the held solve's solution and misfit when it
    converged, else ``w0`` unchanged (the full solve is then tried from the
    start as given) and an infinite misfit.
    """
    lb, ub = lbx.copy(), ubx.copy()
    lb[:k] = ub[:k] = c0
    sol, st = solve_nlp(solver, x0=w0, p=pvals, lbx=lb, ubx=ub, lbg=0.0, ubg=0.0)
    ok = bool(st.get("success", False))
    tried.append(f"{start_kind.split(':')[0]} with the weights held: {st.get('return_status')} "
                 f"({st.get('iter_count')} iterations, objective {float(sol['f']):.3g})")
    return (np.asarray(sol["x"], float).ravel(), float(sol["f"])) if ok else (w0, np.inf)


def _build_result(problem, inputs: _Inputs, sigma, init: _Initialization, solution: _Solution,
                  options: dict, start_time: float) -> IOCResult:
    """The estimated trajectories, their misfit, the weights' covariance and diagnostics."""
    n, m, k = problem.n_states, problem.n_inputs, problem.n_basis
    index = inputs.normalization_index
    sol, st, success = solution.sol, solution.stats, solution.success
    status = st.get("return_status", "unknown")
    wopt = np.asarray(sol["x"]).ravel()
    weights = wopt[:k].copy()
    trajectories, per_obs, off = [], [], k
    for b, d in zip(solution.blocks, inputs.data):
        size = b.size(n, m)
        X, U, P = b.unpack(wopt[off: off + size], n, m)
        off += size
        g = b.grid
        x_pp, u_pp, p_pp = g.piecewise(X, "state"), g.piecewise(U, "radau"), g.piecewise(P, "state")
        t = g.t_nodes
        stats = SolverStats("eiv", success, status, int(st.get("iter_count", -1)), 0.0, None,
                            {"mesh_intervals": g.Ni, "degree": g.d})
        trajectories.append(Trajectory.from_interpolants(
            t, X, np.vstack([u_pp(t[:1]), U]), P, x_pp, u_pp, p_pp, stats=stats,
            quad_points=g.d + 1, breaks=g.edges))
        Ex, Eu = g.interpolation_matrices(d.t)
        model = np.hstack([np.asarray(Ex) @ X, np.asarray(Eu) @ U])[:, d.channels]
        per_obs.append(float(np.sum(((model - d.values) / sigma[d.channels]) ** 2)
                             / b.n_values))
    gof = float(sol["f"])
    fixed = [index]
    if options["nonnegative"]:    # a weight at its bound 0 is held there, like the normalized one
        fixed += [j for j in range(k) if j != index and weights[j] <= 1e-9]
    try:
        Jr, Jg = solution.jac(wopt, solution.pvals)
        unc = constrained_least_squares_covariance(_csc(Jr), _csc(Jg), fixed, range(k))
    except RuntimeError as exc:
        unc = WeightCovariance(np.full((k, k), np.nan), np.full(k, np.nan),
                               f"the Jacobians could not be evaluated: {exc}")
    diag = _identifiability(problem, trajectories, index, options["normalization_value"],
                            bool(inputs.end_mask.any()), inputs.final_time)
    names = channel_names(n, m)
    measured = sorted({int(ch) for d in inputs.data for ch in d.channels})
    return IOCResult(
        weights=weights, method="eiv", success=success,
        message=f"IPOPT: {status}", normalization="first",
        residual=gof, residual_measure="goodness_of_fit", residual_per_observation=np.array(per_obs), costates=trajectories,
        eigenvalues=diag.eigenvalues, condition=diag.condition,
        unidentified=list(diag.unidentified),
        n_forward_solves=0, n_iterations=int(st.get("iter_count", -1)),
        elapsed=time.perf_counter() - start_time, basis_names=tuple(problem.basis_names),
        trajectories=trajectories,
        noise_levels={names[j]: float(sigma[j]) for j in measured},
        goodness_of_fit=gof, standard_errors=unc.standard_errors, covariance=unc.covariance,
        options=options,
        extra={"normalization_detail": f"c[{index}] = {options['normalization_value']:g}",
               "start": solution.start, "initial_weights": solution.c0,
               "starts_tried": solution.tried,
               "solver_cached": solution.cached,
               "initialization_solvers_cached": int(sum(not b for b in init.built)),
               "initialization_failures": init.failures,
               "initialization_regularization": init.regularization,
               "standard_errors_message": unc.message, "decision_vector": wopt.copy()})


def _identifiability(problem, trajectories, index, value, transversality, final_time):
    """The residual method's diagnostics (spectrum of H) at the estimated trajectories.

    At the solution the estimated trajectories satisfy the necessary
    conditions, so the quadratic form ``H`` of the residual method on them
    tells which weight combinations the estimate pins down.  Its warning is
    re-issued as this method's.
    """
    from types import SimpleNamespace

    from .residual import fit_residual
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", IdentifiabilityWarning)
        try:
            res = fit_residual(problem, trajectories, normalization="first",
                               normalization_index=index, normalization_value=value,
                               transversality=transversality, final_time=final_time,
                               costates=False)
        except IOCSolveError as exc:
            # The estimate stands on its own (its standard errors come from
            # the EIV problem); only this diagnostic is unavailable.
            res = None
            message = str(exc)
    if res is None:
        warnings.warn(IdentifiabilityWarning(
            f"errors-in-variables IOC: the residual method's identifiability diagnostics "
            f"could not be evaluated at the estimated trajectories: {message}"), stacklevel=4)
        k = problem.n_basis
        return SimpleNamespace(eigenvalues=np.full(k, np.nan), condition=np.nan,
                               unidentified=())
    if any(issubclass(w.category, IdentifiabilityWarning) for w in caught):
        warnings.warn(IdentifiabilityWarning(
            f"errors-in-variables IOC: at the estimated trajectories {res.message}"),
            stacklevel=4)    # the caller of invoc.fit
    return res


class _EIVProfiler:
    """The errors-in-variables NLP with one weight held: :class:`invoc.ioc.profile.Profiler`.

    Rebuilt from the problem, the observations and the result's options (the
    NLP itself comes from the problem's cache); the result's solution is the
    first warm start, and the misfit there must be the result's (else the
    observations are not the ones fitted).
    """

    def __init__(self, problem, observations, result):
        o = result.options
        inputs = _check_inputs(problem, observations, "first", o["normalization_index"],
                               o["normalization_value"], o["transversality"], o["final_time"])
        sigma = _noise_levels(problem, inputs.data, o["noise_levels"])
        grids = _grids(problem, inputs, o["intervals"], o["degree"])
        opts = check_ipopt_options(o.get("ipopt_options"),
                                   dict(DEFAULT_IPOPT_OPTIONS, max_iter=200))
        (blocks, w, _, _, self.solver, _, misfit), _ = _full_nlp(problem, inputs, grids, opts)
        self.pvals = np.concatenate([_Block.param_values(d, sigma) for d in inputs.data])
        wopt = result.extra.get("decision_vector")
        if wopt is None or np.size(wopt) != w.shape[0]:
            raise ValueError("result has no errors-in-variables solution for these "
                             "observations (extra['decision_vector'] missing or of another "
                             "size): profile the result of fit_eiv on them")
        self.n_values = sum(b.n_values for b in blocks)
        f0 = float(misfit(wopt, self.pvals))
        if not np.isclose(f0, result.goodness_of_fit, rtol=1e-6, atol=1e-12):
            raise ValueError(f"observations: the misfit at the result's solution is {f0:.6g}, "
                             f"not the fit's {result.goodness_of_fit:.6g}; profile the "
                             "observations the result was fitted on")
        self.f0 = f0
        index = inputs.normalization_index
        self.lbx, self.ubx = _variable_bounds(w.shape[0], problem.n_basis, index,
                                              o["normalization_value"], o["nonnegative"])
        self.weights = np.asarray(result.weights, float).copy()
        self.fixed = (index,)
        self.names = tuple(problem.basis_names)
        self.standard_errors = np.asarray(result.standard_errors, float)
        span = 100.0 * np.maximum(np.abs(self.weights), abs(o["normalization_value"]))
        self.limits = np.column_stack([self.weights - span, self.weights + span])
        if o["nonnegative"]:
            self.limits[:, 0] = np.maximum(self.limits[:, 0], 0.0)
        self.warm = np.asarray(wopt, float)

    def misfit(self, j, value, warm):
        lb, ub = self.lbx.copy(), self.ubx.copy()
        lb[j] = ub[j] = value
        x0 = np.asarray(warm, float).copy()
        x0[j] = value
        sol, st = solve_nlp(self.solver, x0=x0, p=self.pvals, lbx=lb, ubx=ub, lbg=0.0, ubg=0.0)
        if not st.get("success", False):
            return np.inf, None
        # The objective is the mean over the measured values: S = R * f.
        return self.n_values * (float(sol["f"]) - self.f0), np.asarray(sol["x"], float).ravel()


def eiv_profiler(problem, observations, result) -> _EIVProfiler:
    """The profiler of :func:`invoc.ioc.profile.profile_intervals` for a :func:`fit_eiv` result."""
    return _EIVProfiler(problem, observations, result)
