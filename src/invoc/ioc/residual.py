"""The residual IOC method: weights from the violation of the necessary conditions.

Section 2.2 of the dissertation (eqs. 2.27-2.36, 2.51-2.55).  An observation
``(x, u)`` optimal for weights ``c`` has a costate ``p(t)`` with

.. math::

    r(t) = \\bar A(t) c + \\bar B(t) p(t) + \\bar C \\dot p(t) = 0,\\qquad
    \\bar A = \\begin{bmatrix}\\phi_x^T\\\\ \\phi_u^T\\end{bmatrix},\\;
    \\bar B = \\begin{bmatrix} f_x^T\\\\ f_u^T\\end{bmatrix},\\;
    \\bar C = \\begin{bmatrix} I\\\\ 0\\end{bmatrix}

(the costate equation and stationarity of ``H = c^T phi + p^T f`` in ``u``).
The method minimizes ``sum_i integral ||r_i||^2 dt`` over ``c`` and every
observation's costate ``p_i``.  The observations share only ``c``, so each
costate is eliminated on its own, leaving a k x k positive semidefinite
form per observation,

.. math::

    \\min_{p_i} \\int \\|r_i\\|^2 dt = c^T H_i c, \\qquad
    H = \\sum_i H_i,

and the weights minimize ``c^T H c`` under a normalization
(:mod:`invoc.ioc.normalize`).  No forward problem is solved.

Two solvers compute ``H_i``:

``"direct"`` (default)
    The costate is a continuous piecewise polynomial on the observation's
    sample grid, the integral a Gauss-Legendre quadrature, and the costate is
    eliminated by a banded Cholesky factorization
    (:mod:`invoc.ioc._residual_direct`).
``"riccati"``
    The dissertation's route: the generalized LQR problem (2.36) in
    ``z = [c; p]``, by integrating its Riccati differential equation
    (appendix B; :func:`invoc.riccati.solve_riccati_fgh`), then a Schur
    complement over ``p(t_0)`` (:mod:`invoc.ioc._residual_riccati`).

Boundary conditions and final time add to the residual what the
dissertation leaves out: ``p(t_f) = 0`` for a free terminal state
(transversality; Theorem 4), and ``H = c^T phi + p^T f = 0`` along the whole
observation for a free final time of a time-invariant problem (this is what
identifies a constant "time" feature).

See ``docs/residual.md`` for a worked example, the measured accuracy and
speed of both solvers, and the reasons for the defaults.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ForwardSolveError, IdentifiabilityWarning, IOCSolveError
from ..trajectory import Trajectory
from .._validate import check_n_jobs
from ._observations import check_observations
from .._blas import single_blas_thread
from .._validate import check_index, check_int, check_normalization_value, same_time
from ._residual_blocks import BlockEvaluator
from .normalize import NORMALIZATIONS, describe_direction, normalize_reduced_form
from .result import IOCResult

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["fit_residual", "reduced_forms", "SOLVERS", "DEFAULT_DEGREE", "MIN_SAMPLES",
           "IDENTIFIABILITY_RTOL", "plot_spectrum"]

SOLVERS = ("direct", "riccati")
#: Costate polynomial degree of the direct solver.  Against the Riccati
#: solver on the same observation, degree 3 is within 7e-11 (1000 samples)
#: and 3e-7 (101 samples, 5x3 LQR) in the weights; degree 2 loses 3 to 5
#: digits, degree 4 gains nothing at 1000 samples and costs 40% more
#: (docs/residual.md).
DEFAULT_DEGREE = 3
#: Fewest samples an observation may have: its cubic-spline interpolant (and
#: hence the residual's coefficients) is a genuine cubic only from 4 samples.
MIN_SAMPLES = 4
#: Eigenvalues of the normalized Hessian below this fraction of the largest
#: eigenvalue of H mark an unidentified weight combination (warned about, and
#: left at its minimum-norm value).  Exact null directions (a constant
#: feature under a fixed final time, collinear basis functions) come out
#: below 1e-18 (direct solver) and near 3e-12 (Riccati solver at its default
#: tolerances) relative; genuinely identified directions of random 5x3 LQR
#: instances sat at 2e-7 and above (30 draws), of the unicycle and elastica
#: examples at 1e-2.
IDENTIFIABILITY_RTOL = 1e-10

_FINAL_TIMES = ("fixed", "free")


# ---------------------------------------------------------------------------
# Per-observation reduction (runs in worker processes when n_jobs != 1)
# ---------------------------------------------------------------------------

def _mesh(obs: Trajectory, mesh) -> np.ndarray:
    if mesh is None or (isinstance(mesh, str) and mesh == "samples"):
        return np.asarray(obs.t, float)
    if isinstance(mesh, str) and mesh == "breaks":
        return np.asarray(obs.breaks, float)
    breaks = np.asarray(obs.breaks, float)
    uniform = np.linspace(obs.t0, obs.tf, int(mesh) + 1)[1:-1]
    # Keep the observation's own break points (its interpolants are only
    # piecewise smooth, and Gauss quadrature across a break loses its order),
    # and drop uniform points that nearly coincide with one: a sliver interval
    # would make the costate block singular in floating point.
    tol = 1e-6 * (obs.tf - obs.t0) / max(int(mesh), breaks.size)
    j = np.clip(np.searchsorted(breaks, uniform), 1, breaks.size - 1)
    gap = np.minimum(np.abs(uniform - breaks[j - 1]), np.abs(uniform - breaks[j]))
    return np.union1d(breaks, uniform[gap > tol])


def _reduce_one(evaluator, obs, settings, index):
    from numpy.linalg import LinAlgError
    try:
        if settings["solver"] == "direct":
            from ._residual_direct import reduce_direct
            breaks = _mesh(obs, settings["mesh"])
            return reduce_direct(evaluator, obs, breaks, settings["degree"], settings["points"],
                                 settings["transversality"][index], settings["eta"],
                                 refinements=settings["refinements"])
        from ._residual_riccati import reduce_riccati
        return reduce_riccati(evaluator, obs, settings["transversality"][index], settings["eta"],
                              settings["solve_ivp_kwargs"], settings["costates"])
    except LinAlgError as exc:  # before ValueError, which it subclasses
        raise IOCSolveError(
            f"observation {index}: the residual does not determine its costate (the costate "
            f"part of the residual's quadratic form is singular: {exc}); the necessary "
            "conditions along this observation leave some costate direction free") from exc
    except ValueError as exc:
        raise ValueError(f"observation {index}: {exc}") from exc
    except ForwardSolveError as exc:
        raise IOCSolveError(f"observation {index}: the residual Riccati equation could not "
                            f"be integrated: {exc} (status {exc.status!r})") from exc


def _reduce_chunk(evaluator, observations, indices, settings):
    out = []
    cpu, wall = time.process_time(), time.perf_counter()
    with single_blas_thread():
        for obs, i in zip(observations, indices):
            red = _reduce_one(evaluator, obs, settings, i)
            if not settings["costates"]:
                red.costate_map = None  # don't ship what nobody asked for
            out.append(red)
    # CPU and wall time of this chunk: their ratio shows how much of a core a
    # worker process actually got.
    return out, time.process_time() - cpu, time.perf_counter() - wall


#: Most observations per task on a Dask cluster: a chunk's data and its
#: reductions are what one worker holds at a time (about 0.3 MB of samples
#: and interpolants per 1000-sample unicycle observation).
CLUSTER_CHUNK = 25


def _reduce_chunk_remote(blob, observations, indices, settings):
    from .._dask import loads_cached
    return _reduce_chunk(loads_cached(blob), observations, indices, settings)


def _reduce_on_cluster(client, evaluator, obs_list, settings):
    """The per-observation reductions as tasks of a Dask cluster, in chunks.

    Each chunk of observations is submitted once with its data (a chunk
    lost with its worker is rerun elsewhere by the scheduler), at most two
    chunks per worker are in flight, and only the reductions come back.
    """
    import pickle

    from .._dask import check_client, map_bounded, n_workers
    check_client(client)
    workers = n_workers(client)
    M = len(obs_list)
    size = max(1, min(CLUSTER_CHUNK, -(-M // (4 * workers))))
    starts = range(0, M, size)
    blob = pickle.dumps(evaluator)
    transversality = settings["transversality"]

    def pieces():
        for a in starts:
            b = min(a + size, M)
            # Only this chunk's entries of the per-observation settings.
            local = {**settings, "transversality": {i: transversality[i] for i in range(a, b)}}
            yield blob, obs_list[a:b], range(a, b), local

    parts: list = [None] * len(starts)
    cpu = wall = 0.0
    for j, (reductions, c, w) in map_bounded(client, _reduce_chunk_remote, pieces(),
                                             window=2 * workers, name="invoc-residual"):
        parts[j] = reductions
        cpu, wall = cpu + c, wall + w
    return [r for part in parts for r in part], cpu, wall, workers


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------

def _evaluator(problem) -> BlockEvaluator:
    # Compiled once per problem (building the mapped CasADi Function costs a
    # few milliseconds, as much as a whole reduction), like the collocation
    # solver's cached NLP.
    return problem.cache(("residual", "blocks"), lambda: BlockEvaluator(problem))


def _end_mask(problem) -> np.ndarray | bool:
    """Where ``p_i(tf) = 0`` holds at an observation's end: the free terminal
    components, as True/False when all agree and a mask (n,) when they differ."""
    free = problem.terminal_free
    if free.all() or not free.any():
        return bool(free.all())
    return free.copy()


def _reaches_end(problem, obs) -> bool:
    """Whether an observation ends where the problem's horizon does (a free
    final time ends at every observation's own end)."""
    if problem.free_final_time:
        return True
    return same_time(obs.tf, problem.tf, problem.tf - problem.t0)


def _transversality(problem, obs_list, transversality) -> list:
    """Per observation: True/False, or a mask (n,) of components with ``p_i(tf) = 0``."""
    M = len(obs_list)
    if transversality is None:
        # Default from the problem; an observation that stops before the
        # horizon's end (cut short) gets none, since p = 0 holds only at tf.
        end = _end_mask(problem)
        return [end if _reaches_end(problem, o) else False for o in obs_list]
    # True means the problem's free terminal components (every component
    # when none is free, the meaning it had before per-component terminals).
    on = _end_mask(problem)
    on = True if on is False else on
    if isinstance(transversality, (bool, np.bool_)):
        return [on if transversality else False] * M
    if isinstance(transversality, Sequence) and not isinstance(transversality, str):
        if len(transversality) != M:
            raise ValueError(f"transversality has {len(transversality)} entries for {M} "
                             "observations")
        out = []
        for i, v in enumerate(transversality):
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"transversality[{i}] must be a bool, got {v!r}")
            out.append(on if v else False)
        return out
    raise ValueError("transversality must be None, a bool, or one bool per observation, "
                     f"got {transversality!r}")


def _check_samples(obs_list) -> None:
    for i, obs in enumerate(obs_list):
        if len(obs) < MIN_SAMPLES:
            raise ValueError(f"observation {i} has {len(obs)} samples; the residual method "
                             f"needs at least {MIN_SAMPLES} (a cubic interpolant)")
        for name, a in (("t", obs.t), ("x", obs.x), ("u", obs.u)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"observation {i}: {name} has non-finite values")


# ---------------------------------------------------------------------------
# Public entry points
# ---------------------------------------------------------------------------

def reduced_forms(problem: "OptimalControlProblem", observations, *, solver: str = "direct",
                  transversality=None, final_time: str | None = None,
                  hamiltonian_weight: float = 1.0, degree: int = DEFAULT_DEGREE,
                  quadrature_points: int | None = None, mesh=None, n_jobs: int | None = 1,
                  costates: bool = True, refinements: int = 1,
                  solve_ivp_kwargs: dict | None = None, client=None):
    """Each observation's reduced form ``H_i`` (and costate map), without normalizing.

    The first half of :func:`fit_residual`, exposed for callers who pool
    forms across calls (e.g. adding observations as they arrive: ``H`` is a
    sum).  Parameters as in :func:`fit_residual`.

    Returns
    -------
    reductions : list
        One per observation, with ``.H (k, k)`` and
        ``.costate_interpolant(weights)``.
    settings : dict
        The resolved options (``transversality`` per observation, ...).
    """
    obs_list = check_observations(problem, observations)
    _check_samples(obs_list)
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    if final_time is None:
        final_time = "free" if problem.free_final_time else "fixed"
    if final_time not in _FINAL_TIMES:
        raise ValueError(f"final_time must be one of {_FINAL_TIMES} or None, got "
                         f"{final_time!r}")
    degree = check_int(degree, "degree", 1)
    n_jobs = check_n_jobs(n_jobs)
    refinements = check_int(refinements, "refinements", 0)
    points = max(degree, 2) if quadrature_points is None else check_int(
        quadrature_points, "quadrature_points", 1)
    if mesh is not None and not (isinstance(mesh, str) and mesh in ("samples", "breaks")):
        mesh = check_int(mesh, "mesh", 1)
    eta = float(hamiltonian_weight)
    if not (np.isfinite(eta) and eta > 0):
        raise ValueError(f"hamiltonian_weight must be finite and positive, got "
                         f"{hamiltonian_weight!r}")
    if solve_ivp_kwargs is not None and not isinstance(solve_ivp_kwargs, dict):
        raise ValueError("solve_ivp_kwargs must be a dict")
    evaluator = _evaluator(problem)
    if final_time == "free" and not evaluator.time_invariant:
        raise ValueError("final_time='free' needs a time-invariant problem (f and phi "
                         "independent of t), where H = c^T phi + p^T f = 0 holds along the "
                         "whole optimal trajectory")
    settings = {
        "solver": solver, "transversality": _transversality(problem, obs_list, transversality),
        "final_time": final_time, "eta": eta if final_time == "free" else None,
        "degree": degree, "points": points, "mesh": mesh, "costates": bool(costates),
        "refinements": refinements, "solve_ivp_kwargs": solve_ivp_kwargs,
    }
    M = len(obs_list)
    workers = 1
    if client is not None:
        if n_jobs is not None and n_jobs != 1:
            raise ValueError("give n_jobs (local processes) or client (a Dask cluster), "
                             f"not both; got n_jobs={n_jobs!r}")
        reductions, cpu, wall, workers = _reduce_on_cluster(client, evaluator, obs_list,
                                                            settings)
        settings["workers"] = workers
        settings["cpu_time"], settings["busy_time"] = cpu, wall
        return reductions, settings
    if n_jobs is not None and n_jobs != 1 and M > 1:
        from joblib import effective_n_jobs
        workers = min(effective_n_jobs(n_jobs), M)
    if workers <= 1:
        reductions, cpu, wall = _reduce_chunk(evaluator, obs_list, range(M), settings)
    else:
        from joblib import Parallel, delayed
        # A few chunks per worker balance the load without paying the task
        # overhead per observation.
        n_chunks = min(M, 4 * workers)
        bounds = np.linspace(0, M, n_chunks + 1).astype(int)
        chunks = [(obs_list[a:b], range(a, b)) for a, b in zip(bounds[:-1], bounds[1:])
                  if b > a]
        parts = Parallel(n_jobs=workers, backend="loky")(
            delayed(_reduce_chunk)(evaluator, obs, idx, settings) for obs, idx in chunks)
        reductions = [r for part, _, _ in parts for r in part]
        cpu, wall = sum(p[1] for p in parts), sum(p[2] for p in parts)
    settings["workers"] = workers
    settings["cpu_time"], settings["busy_time"] = cpu, wall
    return reductions, settings


def fit_residual(problem: "OptimalControlProblem", observations, *, solver: str = "direct",
                 normalization: str = "first", normalization_index: int = 0,
                 normalization_value: float = 1.0, transversality=None,
                 final_time: str | None = None, hamiltonian_weight: float = 1.0,
                 degree: int = DEFAULT_DEGREE, quadrature_points: int | None = None,
                 mesh=None, n_jobs: int | None = 1, costates: bool = True,
                 refinements: int = 1, identifiability_rtol: float = IDENTIFIABILITY_RTOL,
                 solve_ivp_kwargs: dict | None = None, client=None) -> IOCResult:
    """Learn cost weights by minimizing the residual of the necessary conditions.

    Called as ``invoc.fit(problem, observations, method="residual", ...)``.

    Parameters
    ----------
    problem : OptimalControlProblem
        Dynamics and basis; an unconstrained input is assumed.
    observations : Trajectory or list of Trajectory
        Each with its own time grid (at least :data:`MIN_SAMPLES` samples)
        and boundary conditions.
    solver : {"direct", "riccati"}
        How each observation's costate is eliminated (module docstring).
        Default ``"direct"`` (measured: ``docs/measured-choices.md``).
    normalization : {"first", "unit", "nonnegative"}
        ``"first"`` (default): ``weights[normalization_index] ==
        normalization_value``.  ``"unit"``: unit Euclidean norm (smallest
        eigenvector of ``H``).  ``"nonnegative"``: ``weights >= 0`` with
        ``sum(weights) == 1`` (a QP on ``H``).  ``"fixed"`` (deprecated) is accepted for
        ``"first"``.
    normalization_index : int
        Default 0.
    normalization_value : float
        Default 1.
    transversality : None, bool or sequence of bool
        Impose ``p_i(t_f) = 0`` at an observation's end for the free
        components of ``problem.terminal`` (for every component when none
        is free).  Default (None): on every observation that reaches the
        horizon's end (``problem.tf``, or, for a free final time, its own
        end), for the free components only; never for a fixed terminal
        state.  Pass False (or one bool per observation) for observations
        that are cut short or whose end is not free.
    final_time : {"fixed", "free"} or None
        ``"free"`` adds ``H = c^T phi + p^T f = 0`` at every time, weighted by
        ``hamiltonian_weight`` (time-invariant problems only).  Default
        (None): ``"free"`` when the problem's final time is free
        (``tf="free"``), else ``"fixed"``.
    hamiltonian_weight : float
        Weight of that residual row relative to the others (default 1).
    degree : int
        Costate polynomial degree of the direct solver (default
        :data:`DEFAULT_DEGREE`).
    quadrature_points : int, optional
        Gauss-Legendre points per mesh interval (default ``max(degree, 2)``;
        measured: ``docs/measured-choices.md``).
    mesh : None, "samples", "breaks" or int
        Costate mesh of the direct solver: the observation's sample times
        (default), its interpolants' break points, or that many equal
        intervals (merged with the break points).
    n_jobs : int or None
        Worker processes for the per-observation reductions (joblib
        semantics: -1 all cores).  Default 1 (in process).
    client : distributed.Client, optional
        Run the per-observation reductions on this Dask cluster instead (in
        chunks of at most :data:`CLUSTER_CHUNK` observations, each chunk's
        data sent to one worker once; a chunk whose worker dies is rerun
        elsewhere).  Only the ``k x k`` reductions (and, with
        ``costates=True``, the costate maps) come back; the weights are the
        same as in process.  Not with ``n_jobs``.  See ``docs/scale.md``.
    costates : bool
        Return the recovered costates (default True; on a cluster, pass
        False unless you need them: each is a ``(3 N, n, k)`` array).
    refinements : int
        Correction steps of the direct solver's costate by the corrected
        semi-normal equations (default 1; measured: ``docs/measured-choices.md``).
    identifiability_rtol : float
        Relative eigenvalue threshold of the identifiability test
        (:mod:`invoc.ioc.normalize`).
    solve_ivp_kwargs : dict, optional
        Integrator options of the Riccati solver, on top of
        ``DEFAULT_RESIDUAL_IVP_OPTIONS``.

    Returns
    -------
    IOCResult
        ``weights (k,)``; ``residual`` (``c^T H c``) and
        ``residual_per_observation (M,)``; ``costates`` (list of Trajectory
        with the observation's samples and the recovered ``costate``);
        ``eigenvalues`` of ``H`` (ascending); ``condition``; ``unidentified``
        (unit weight directions the data do not determine);
        ``n_forward_solves == 0``; ``elapsed``.  ``extra`` holds ``H``,
        ``H_per_observation (M, k, k)``, ``reduced_eigenvalues``,
        ``transversality`` per observation, ``normalization_detail``,
        ``reduction_time`` (wall), ``reduction_cpu_time`` and
        ``reduction_busy_time`` (CPU and wall seconds summed over the
        per-observation work, in the workers when ``n_jobs != 1``: their
        ratio is the share of a core the workers got) and, for the Riccati
        solver, its integrator stats.

    Raises
    ------
    ValueError
        Bad input, naming the observation's index where there is one.
    IOCSolveError
        The residual does not determine an observation's costate, or the
        Riccati integration failed.

    Warns
    -----
    IdentifiabilityWarning
        When some weight combination is not determined (also in
        ``result.unidentified``).

    References
    ----------
    Section 2.2 of the dissertation; A. Keshavarz, Y. Wang, S. Boyd,
    "Imputing a convex objective function", IEEE ISIC 2011.

    Examples
    --------
    >>> import numpy as np, invoc
    >>> from invoc.systems import unicycle
    >>> problem = unicycle()
    >>> truth = np.array([1.0, 0.6, 0.3, 0.8])
    >>> obs = invoc.solve_forward(problem, truth, [1.5, -2.0, 0.7])
    >>> result = invoc.fit(problem, obs, method="residual")
    >>> bool(np.allclose(result.weights, truth, atol=1e-4)), result.n_forward_solves
    (True, 0)
    """
    start = time.perf_counter()
    normalization, normalization_index, rtol = _check_normalization(
        problem, normalization, normalization_index, normalization_value, identifiability_rtol)
    reductions, settings = reduced_forms(
        problem, observations, solver=solver, transversality=transversality,
        final_time=final_time, hamiltonian_weight=hamiltonian_weight, degree=degree,
        quadrature_points=quadrature_points, mesh=mesh, n_jobs=n_jobs, costates=costates,
        refinements=refinements, solve_ivp_kwargs=solve_ivp_kwargs, client=client)
    reduction_time = time.perf_counter() - start
    obs_list = check_observations(problem, observations)
    pooled = _pool(reductions, problem.n_basis, normalization, normalization_index,
                   normalization_value, rtol)
    message = _identifiability_message(problem, pooled, normalization, normalization_index,
                                       rtol)
    costate_trajs = (_costate_trajectories(obs_list, reductions, pooled.norm.weights,
                                           settings["points"]) if costates else None)
    extra: dict[str, Any] = {
        "H": pooled.H, "H_per_observation": pooled.Hi, "R": pooled.R,
        "reduced_eigenvalues": pooled.norm.reduced_eigenvalues,
        "normalization_detail": pooled.norm.detail, "transversality": settings["transversality"],
        "solver": solver, "workers": settings["workers"], "reduction_time": reduction_time,
        "reduction_cpu_time": settings["cpu_time"], "reduction_busy_time": settings["busy_time"],
    }
    if solver == "riccati":
        extra["riccati_stats"] = [r.stats for r in reductions]
    options = {
        "solver": solver, "normalization": normalization,
        "normalization_index": int(normalization_index),
        "normalization_value": float(normalization_value), "transversality": transversality,
        "final_time": settings["final_time"], "hamiltonian_weight": float(hamiltonian_weight),
        "degree": settings["degree"], "quadrature_points": settings["points"],
        "mesh": settings["mesh"], "n_jobs": n_jobs, "costates": bool(costates),
        "backend": "local" if client is None else "dask",
        "refinements": settings["refinements"],
        "identifiability_rtol": rtol, "solve_ivp_kwargs": solve_ivp_kwargs,
    }
    norm = pooled.norm
    return IOCResult(
        weights=norm.weights, method="residual", success=True, message=message,
        normalization=normalization, residual=pooled.residual, residual_measure="residual",
        residual_per_observation=pooled.per_observation,
        costates=costate_trajs, eigenvalues=norm.eigenvalues, condition=norm.condition,
        unidentified=list(norm.unidentified), n_forward_solves=0,
        n_failed_forward_solves=0, n_iterations=0, history=[],
        elapsed=time.perf_counter() - start, basis_names=tuple(problem.basis_names),
        options=options, extra=extra)


# ---------------------------------------------------------------------------
# The stages of fit_residual after the reductions: pool, normalize, diagnose
# ---------------------------------------------------------------------------

def _check_normalization(problem, normalization, normalization_index, normalization_value,
                         identifiability_rtol):
    """The normalization arguments, checked: ``(normalization, index, rtol)``."""
    if normalization == "fixed":
        warnings.warn("fit_residual: normalization='fixed' is deprecated, use 'first'",
                      DeprecationWarning, stacklevel=4)
        normalization = "first"
    if normalization not in NORMALIZATIONS:
        raise ValueError(f"normalization must be one of {NORMALIZATIONS}, got {normalization!r}")
    k = problem.n_basis
    normalization_index = check_index(normalization_index, "normalization_index", k)
    check_normalization_value(normalization_value)
    rtol = float(identifiability_rtol)
    if not (np.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"identifiability_rtol must be in (0, 1), got {identifiability_rtol!r}")
    return normalization, normalization_index, rtol


@dataclass
class _Pooled:
    """The observations' reduced forms pooled and normalized."""

    Hi: np.ndarray               # (M, k, k) per observation
    H: np.ndarray                # (k, k) their sum
    R: np.ndarray                # (k, k) with R^T R = H
    norm: Any                    # the normalized weights (normalize_reduced_form)
    per_observation: np.ndarray  # (M,) c^T H_i c
    residual: float              # c^T H c


def _pool(reductions, k, normalization, normalization_index, normalization_value,
          rtol) -> _Pooled:
    """The weights minimizing ``c^T H c`` under the normalization."""
    Ri = np.stack([r.R for r in reductions])                      # (M, k, k)
    Hi = np.einsum("mji,mjl->mil", Ri, Ri)
    H = Hi.sum(axis=0)
    if not np.all(np.isfinite(Ri)):
        raise IOCSolveError("the reduced quadratic form H is not finite")
    # One k x k factor of the pooled form: QR of the stacked factors, so that
    # the weights are solved at the condition number of R, not of H = R^T R.
    R = np.linalg.qr(Ri.reshape(-1, k), mode="r") if Ri.shape[0] > 1 else Ri[0]
    norm = normalize_reduced_form(R, normalization, normalization_index, normalization_value,
                                  rtol)
    per_obs = np.sum(np.einsum("mjk,k->mj", Ri, norm.weights) ** 2, axis=1)
    return _Pooled(Hi, H, R, norm, per_obs, float(per_obs.sum()))


def _identifiability_message(problem, pooled: _Pooled, normalization, normalization_index,
                             rtol) -> str:
    """The result's message; warns when some weight combination is not determined."""
    norm, R = pooled.norm, pooled.R
    message = "weights minimize the residual of the necessary conditions"
    if norm.unidentified:
        combos = "; ".join(describe_direction(v, problem.basis_names)
                           for v in norm.unidentified)
        hint = ""
        if normalization == "first":
            # The fixed weight can be scaled to its value only if some
            # minimizer of c^T H c has it nonzero.
            _, sv, Vt = np.linalg.svd(R)
            null = Vt[sv ** 2 <= rtol * sv[0] ** 2].T
            if null.shape[1] == 0:
                null = Vt[-1:].T
            if np.abs(null[normalization_index]).max() < 1e-6:
                hint = (f" The best weights have weights[{normalization_index}] = 0, so "
                        "this normalization cannot scale them: choose another "
                        "normalization_index or normalization='unit'.")
        message = (f"the observations do not determine {len(norm.unidentified)} weight "
                   f"combination(s): {combos}.{hint}")
        warnings.warn(IdentifiabilityWarning(
            f"residual IOC: {message} The weights returned are one minimizer among many "
            "(minimum norm along the undetermined directions). Typical causes: a constant "
            "feature under a fixed final time (try final_time='free' if the final time "
            "was chosen by the agent), collinear basis functions, or observations that "
            "never excite a feature."), stacklevel=4)  # the caller of invoc.fit
    return message


def _costate_trajectories(obs_list, reductions, weights, points) -> list:
    """Each observation with the costate recovered for ``weights``."""
    out = []
    for obs, red in zip(obs_list, reductions):
        interp = red.costate_interpolant(weights)
        p = np.asarray(interp(obs.t))
        breaks = np.asarray(getattr(red, "breaks", obs.breaks), float)
        if not (breaks.shape == obs.breaks.shape and np.array_equal(breaks, obs.breaks)):
            breaks = np.union1d(breaks, obs.breaks)
        out.append(Trajectory.from_interpolants(
            obs.t, obs.x, obs.u, p, obs.state_interpolant, obs.input_interpolant, interp,
            quad_points=max(obs.quad_points, points), breaks=breaks))
    return out


def plot_spectrum(result: IOCResult, ax=None):
    """Bar chart of the eigenvalues of ``H`` (log scale): the conditioning at a glance.

    Eigenvalues near the threshold ``identifiability_rtol * lambda_max`` (the
    dashed line) belong to weight combinations the data hardly determine.

    Parameters
    ----------
    result : IOCResult
        From :func:`fit_residual`.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    import matplotlib.pyplot as plt

    if result.eigenvalues is None:
        raise ValueError("result has no eigenvalues (not a residual-method result)")
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 3))
    lam = np.asarray(result.eigenvalues, float)
    top = lam.max() if lam.max() > 0 else 1.0
    floor = np.finfo(float).eps * top
    ax.bar(np.arange(lam.size), np.maximum(np.abs(lam), floor), color="tab:blue")
    ax.set_yscale("log")
    ax.axhline(result.options.get("identifiability_rtol", IDENTIFIABILITY_RTOL) * top,
               ls="--", color="tab:red", label="identifiability threshold")
    ax.set_xlabel("eigenvalue index")
    ax.set_ylabel("eigenvalue of H")
    cond = result.condition
    ax.set_title(f"residual IOC: condition {cond:.3g}" if np.isfinite(cond)
                 else "residual IOC: singular beyond the normalization")
    ax.legend(loc="lower right")
    return ax
