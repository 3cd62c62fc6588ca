"""Forward optimal-control solvers: given weights ``c``, find the optimal trajectory.

One entry point, :func:`solve_forward`, with ``method=``:

``"collocation"`` (default)
    Legendre-Gauss-Radau pseudospectral collocation solved by IPOPT
    (:mod:`invoc.forward.collocation`).  Any problem; cached NLP; costate from
    the multipliers.
``"indirect"``
    The Pontryagin two-point boundary value problem solved by
    :func:`scipy.integrate.solve_bvp`, seeded by collocation; near machine
    precision (:mod:`invoc.forward.indirect`).
``"riccati"``
    The exact solution of a linear-quadratic problem by the Riccati
    differential equation (:mod:`invoc.forward.lqr`).

For a :class:`~invoc.discrete.DiscreteOptimalControlProblem` the methods are
``"ddp"`` (default), ``"ilqr"`` (:mod:`invoc.forward.ddp`) and ``"direct"``
(:mod:`invoc.forward.direct_discrete`).
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

from .._interrupt import interruptible
from .._validate import check_ipopt_options, check_positive
from ..errors import ForwardSolveError
from ..trajectory import Trajectory
from .checks import DYNAMICS_TOL, check_dynamics
from .collocation import DEFAULT_IPOPT_OPTIONS, Mesh, solve_collocation
from .indirect import integrate_extremal, solve_indirect
from .second_order import SecondOrderCheck, check_second_order
from .lqr import (DiscreteRiccatiSolution, LinearQuadraticForm, RiccatiSolution,
                  lq_from_problem, solve_discrete_riccati, solve_lq_problem, solve_riccati,
                  solve_riccati_fgh)

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["solve_forward", "Mesh", "DEFAULT_IPOPT_OPTIONS", "solve_indirect",
           "integrate_extremal", "check_second_order", "SecondOrderCheck"]
__all__ += ["solve_riccati", "solve_riccati_fgh", "solve_discrete_riccati", "lq_from_problem",
            "solve_lq_problem", "RiccatiSolution", "DiscreteRiccatiSolution",
            "LinearQuadraticForm"]

METHODS = ("collocation", "indirect", "riccati")
#: Methods for discrete-time problems.
DISCRETE_METHODS = ("ddp", "ilqr", "direct")


def solve_forward(problem: "OptimalControlProblem", weights, x0, xf=None, *,
                  method: str | None = None, intervals=30, degree: int = 8,
                  refine: bool = False, refine_tol: float = 1e-7, max_refinements: int = 6,
                  warm_start: Trajectory | None = None, ipopt_options: dict | None = None,
                  bvp_tol: float = 1e-10, max_nodes: int = 100_000,
                  solve_bvp_kwargs: dict | None = None, solve_ivp_kwargs: dict | None = None,
                  dynamics_tol: float = DYNAMICS_TOL,
                  raise_on_failure: bool = True, initial_inputs=None,
                  ddp_options: dict | None = None) -> Trajectory:
    """Solve the forward optimal control problem (1.1) for given weights.

    Parameters
    ----------
    problem : OptimalControlProblem
        The problem; ``problem.terminal`` says whether ``xf`` is imposed.
    weights : array_like, shape (k,)
        Cost weights ``c``.
    x0 : array_like, shape (n,)
        Initial state.
    xf : array_like, shape (n,), optional
        Final state; required when some component of ``problem.terminal`` is
        ``"fixed"`` (the entries of free components are ignored and may be
        NaN), None when every component is free.
    method : {"collocation", "indirect", "riccati"} or {"ddp", "ilqr", "direct"}
        See the module docstring.  Default ``"collocation"`` for a continuous
        problem, ``"ddp"`` for a discrete one.
    intervals : int or sequence of float
        Collocation mesh: number of equal intervals, or boundaries as
        fractions of the horizon.  Default 30.
    degree : int
        Collocation points per interval, 1 to 9.  Default 8.  With the default
        mesh the relative cost error on random unicycle trials of eq. (2.48)
        was at most 3e-11 (20 x 6 reached 7.6e-9 on the same trials and
        4.6e-7 on one with a small input weight).  Fast closed-loop modes
        (some random LQR instances of eq. 2.40) need 40 x 9 for states
        accurate to 1e-6, or ``refine=True``.
    refine : bool
        Refine the mesh by splitting intervals whose dynamics defect between
        the collocation points exceeds ``refine_tol`` (relative), re-solving
        warm-started, at most ``max_refinements`` times.
    warm_start : Trajectory, optional
        Initial guess.  A trajectory returned by a previous collocation solve
        on the same mesh also supplies its multipliers.
    ipopt_options : dict, optional
        Passed to IPOPT, on top of :data:`DEFAULT_IPOPT_OPTIONS`.
    bvp_tol, max_nodes, solve_bvp_kwargs
        Options of the indirect method (``solve_bvp``'s ``tol``, ``max_nodes``
        and any further keyword arguments).
    solve_ivp_kwargs : dict, optional
        Options of the Riccati integration (``rtol``, ``atol``, ``method``...).
    dynamics_tol : float
        Tolerance of the post-solve check of every continuous-time method
        (:func:`invoc.forward.checks.dynamics_defect`): on the pieces between
        consecutive nodes of the returned trajectory, the integral form of
        the dynamics is checked at quadrature points no solver imposed, and
        the states may drift from a solution of ``xdot = f`` (driven by the
        trajectory's own input) by at most ``dynamics_tol`` of their size.
        A solve that fails the check is a failed solve, whatever the solver
        reported.  Default :data:`~invoc.forward.checks.DYNAMICS_TOL`
        (6e-2); the defect is recorded in ``stats.extra["dynamics_defect"]``.
    initial_inputs : array_like (T, m), optional
        Discrete problems: the nominal inputs the iterations start from.
    ddp_options : dict, optional
        Discrete problems, ``"ddp"``/``"ilqr"``: keys of
        :data:`invoc.forward.ddp.DEFAULT_DDP_OPTIONS`.
    raise_on_failure : bool
        If True (default) a solve that does not converge, does not meet the
        mesh tolerance of ``refine=True`` or fails the dynamics check raises
        :class:`~invoc.errors.ForwardSolveError`; if False the trajectory is
        returned with ``stats.success == False`` and the reason in
        ``stats.status``.

    Returns
    -------
    Trajectory (DiscreteTrajectory for a discrete problem)
        With ``costate`` and ``stats`` (:class:`~invoc.trajectory.SolverStats`).
        For a free final time (``problem.tf_bounds``) ``traj.t[-1]`` is the
        optimal final time; the collocation solve starts from the middle of
        ``tf_bounds`` unless ``warm_start`` gives another horizon.

    Raises
    ------
    ValueError
        Bad input, detected before any solver runs.
    ForwardSolveError
        The solver did not converge, or its solution fails the dynamics check
        (unless ``raise_on_failure=False``).
    KeyboardInterrupt
        Ctrl-C during the solve (IPOPT would otherwise report it as a failure).

    Examples
    --------
    >>> from invoc.systems import unicycle
    >>> problem = unicycle()
    >>> traj = solve_forward(problem, [1.0, 1.0, 1.0, 1.0], [1.0, -1.0, 0.5])
    >>> traj.stats.success
    True
    """
    from ..discrete import DiscreteOptimalControlProblem
    if isinstance(problem, DiscreteOptimalControlProblem):
        return _solve_discrete(problem, weights, x0, xf, method or "ddp", warm_start,
                               ipopt_options, initial_inputs, ddp_options, raise_on_failure)
    method = method or "collocation"
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if initial_inputs is not None or ddp_options is not None:
        raise ValueError("initial_inputs and ddp_options apply to discrete-time problems only")
    c = problem.check_weights(weights)
    x0, xf = problem.check_boundary(x0, xf)
    if warm_start is not None:
        if not isinstance(warm_start, Trajectory):
            raise ValueError("warm_start must be a Trajectory")
        warm_start.check_problem(problem, "warm_start")
    dynamics_tol = check_positive(dynamics_tol, "dynamics_tol")
    if not np.any(c):
        warnings.warn("all weights are zero: the cost is zero for every trajectory, so the "
                      "solution returned is arbitrary (whatever the solver met first)",
                      UserWarning, stacklevel=2)
    opts = check_ipopt_options(ipopt_options, DEFAULT_IPOPT_OPTIONS)
    with interruptible():
        traj = _solve(problem, c, x0, xf, method, intervals, degree, refine, refine_tol,
                      max_refinements, warm_start, opts, bvp_tol, max_nodes, solve_bvp_kwargs,
                      solve_ivp_kwargs, raise_on_failure)
    s = traj.stats
    if raise_on_failure and not s.success:
        # Only refine=True gets here: the solvers raise on their own failures.
        raise ForwardSolveError(f"{s.method}: {s.status}", status=s.status,
                                iterations=s.iterations, method=s.method, trajectory=traj)
    return check_dynamics(problem, traj, dynamics_tol, raise_on_failure)


def _solve(problem, c, x0, xf, method, intervals, degree, refine, refine_tol, max_refinements,
           warm_start, opts, bvp_tol, max_nodes, solve_bvp_kwargs, solve_ivp_kwargs,
           raise_on_failure) -> Trajectory:
    if method == "riccati":
        if problem.free_final_time or problem.terminal not in ("free", "fixed"):
            raise ValueError("method='riccati' needs a fixed final time and a terminal state "
                             "that is free or fixed as a whole; use 'collocation' or "
                             "'indirect'")
        from .lqr import solve_lq_problem
        return solve_lq_problem(problem, c, x0, solve_ivp_kwargs=solve_ivp_kwargs,
                                raise_on_failure=raise_on_failure)

    mesh = Mesh.make(intervals, degree)
    traj = solve_collocation(problem, c, x0, xf, mesh=mesh, ipopt_options=opts,
                             warm_start=warm_start, raise_on_failure=raise_on_failure)
    if refine:
        from .mesh_refinement import refine_collocation
        traj = refine_collocation(problem, c, x0, xf, traj, mesh=mesh, ipopt_options=opts,
                                  tol=refine_tol, max_refinements=max_refinements,
                                  raise_on_failure=raise_on_failure)
    if method == "collocation":
        return traj
    from .indirect import solve_indirect
    return solve_indirect(problem, c, x0, xf, seed=traj, tol=bvp_tol, max_nodes=max_nodes,
                          solve_bvp_kwargs=solve_bvp_kwargs, raise_on_failure=raise_on_failure)


def _solve_discrete(problem, weights, x0, xf, method, warm_start, ipopt_options,
                    initial_inputs, ddp_options, raise_on_failure):
    if method not in DISCRETE_METHODS:
        raise ValueError(f"method must be one of {DISCRETE_METHODS} for a discrete-time "
                         f"problem, got {method!r}")
    if warm_start is not None:
        from ..discrete import DiscreteTrajectory
        if not isinstance(warm_start, DiscreteTrajectory):
            raise ValueError("warm_start must be a DiscreteTrajectory for a discrete problem")
        warm_start.check_problem(problem, "warm_start")
    if method == "direct":
        if ddp_options is not None:
            raise ValueError("ddp_options apply to method='ddp' or 'ilqr', not 'direct'")
        from .direct_discrete import solve_direct_discrete
        return solve_direct_discrete(problem, weights, x0, xf, initial_inputs=initial_inputs,
                                     warm_start=warm_start, ipopt_options=ipopt_options,
                                     raise_on_failure=raise_on_failure)
    if ipopt_options is not None:
        raise ValueError(f"ipopt_options apply to method='direct', not {method!r}")
    from .ddp import solve_ddp
    if warm_start is not None and initial_inputs is None:
        initial_inputs = warm_start.u
    return solve_ddp(problem, weights, x0, xf, method=method, initial_inputs=initial_inputs,
                     ddp_options=ddp_options, raise_on_failure=raise_on_failure)
