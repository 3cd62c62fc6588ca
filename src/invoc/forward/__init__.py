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
    The exact solution of a linear-quadratic problem: in closed form from the
    Hamiltonian matrix's eigenvectors when the coefficients are constant,
    else by the Riccati differential equation (:mod:`invoc.forward.lqr`).

For a :class:`~invoc.discrete.DiscreteOptimalControlProblem` the methods are
``"ddp"`` (default), ``"ilqr"`` (:mod:`invoc.forward.ddp`) and ``"direct"``
(:mod:`invoc.forward.direct_discrete`).
"""

from __future__ import annotations

import inspect
import warnings
from typing import TYPE_CHECKING

import numpy as np

from .._interrupt import interruptible
from .._validate import check_finite_float, check_int, check_ipopt_options, check_positive
from ..discrete import DiscreteOptimalControlProblem, DiscreteTrajectory
from ..errors import ForwardSolveError
from ..trajectory import Trajectory
from .checks import DYNAMICS_TOL, check_dynamics
from .collocation import DEFAULT_IPOPT_OPTIONS, Mesh, solve_collocation
from .indirect import integrate_extremal, solve_indirect
from .ddp import solve_ddp
from .direct_discrete import solve_direct_discrete
from .mesh_refinement import refine_collocation
from .second_order import SecondOrderCheck, check_second_order
from .lqr import (DiscreteRiccatiSolution, LinearQuadraticForm, RiccatiSolution,
                  lq_from_problem, solve_discrete_riccati, solve_lq_problem, solve_riccati,
                  solve_riccati_fgh)

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["solve_forward", "OPTIONS", "check_forward_options", "default_method", "Mesh",
           "DEFAULT_IPOPT_OPTIONS", "solve_indirect", "integrate_extremal", "check_second_order",
           "SecondOrderCheck"]
__all__ += ["solve_riccati", "solve_riccati_fgh", "solve_discrete_riccati", "lq_from_problem",
            "solve_lq_problem", "RiccatiSolution", "DiscreteRiccatiSolution",
            "LinearQuadraticForm"]

METHODS = ("collocation", "indirect", "riccati")
#: Methods for discrete-time problems.
DISCRETE_METHODS = ("ddp", "ilqr", "direct")


# ----------------------------------------------------------------------------
# One function per method: its keyword arguments are that method's options.
# ----------------------------------------------------------------------------
def _collocation(problem, c, x0, xf, *, intervals=30, degree: int = 8, refine: bool = False,
                 refine_tol: float = 1e-7, max_refinements: int = 6,
                 warm_start: Trajectory | None = None, ipopt_options: dict | None = None,
                 stall_iterations: int | None = None, objective_floor: float | None = None,
                 raise_on_failure: bool = True) -> Trajectory:
    if stall_iterations is not None:
        stall_iterations = check_int(stall_iterations, "stall_iterations", 1)
    if objective_floor is not None:
        objective_floor = check_finite_float(objective_floor, "objective_floor")
    if warm_start is not None:
        if not isinstance(warm_start, Trajectory):
            raise ValueError("warm_start must be a Trajectory")
        warm_start.check_problem(problem, "warm_start")
    if ipopt_options is not None and not isinstance(ipopt_options, dict):
        raise ValueError(f"ipopt_options must be a dict, got {type(ipopt_options).__name__}")
    opts = check_ipopt_options(ipopt_options, DEFAULT_IPOPT_OPTIONS)
    mesh = Mesh.make(intervals, degree)
    traj = solve_collocation(problem, c, x0, xf, mesh=mesh, ipopt_options=opts,
                             warm_start=warm_start, raise_on_failure=raise_on_failure,
                             stall_iterations=stall_iterations,
                             objective_floor=objective_floor)
    if refine:
        traj = refine_collocation(problem, c, x0, xf, traj, mesh=mesh, ipopt_options=opts,
                                  tol=refine_tol, max_refinements=max_refinements,
                                  raise_on_failure=raise_on_failure)
    return traj


def _indirect(problem, c, x0, xf, *, bvp_tol: float = 1e-10, max_nodes: int = 100_000,
              solve_bvp_kwargs: dict | None = None, raise_on_failure: bool = True,
              **collocation_options) -> Trajectory:
    # The collocation solve that seeds the BVP takes the collocation options.
    seed = _collocation(problem, c, x0, xf, raise_on_failure=raise_on_failure,
                        **collocation_options)
    return solve_indirect(problem, c, x0, xf, warm_start=seed, tol=bvp_tol, max_nodes=max_nodes,
                          solve_bvp_kwargs=solve_bvp_kwargs, raise_on_failure=raise_on_failure)


def _riccati(problem, c, x0, xf, *, solve_ivp_kwargs: dict | None = None,
             n_samples: int = 2001, algorithm: str = "auto",
             raise_on_failure: bool = True) -> Trajectory:
    return solve_lq_problem(problem, c, x0, xf=xf, solve_ivp_kwargs=solve_ivp_kwargs,
                            n_samples=n_samples, algorithm=algorithm,
                            raise_on_failure=raise_on_failure)


def _discrete_warm_start(problem, warm_start):
    if warm_start is not None:
        if not isinstance(warm_start, DiscreteTrajectory):
            raise ValueError("warm_start must be a DiscreteTrajectory for a discrete problem")
        warm_start.check_problem(problem, "warm_start")


def _ddp(problem, weights, x0, xf, *, initial_inputs=None, warm_start=None,
         ddp_options: dict | None = None, raise_on_failure: bool = True, _method="ddp"):
    _discrete_warm_start(problem, warm_start)
    if warm_start is not None and initial_inputs is None:
        initial_inputs = warm_start.u
    return solve_ddp(problem, weights, x0, xf, method=_method, initial_inputs=initial_inputs,
                     ddp_options=ddp_options, raise_on_failure=raise_on_failure)


def _ilqr(problem, weights, x0, xf, *, initial_inputs=None, warm_start=None,
          ddp_options: dict | None = None, raise_on_failure: bool = True):
    return _ddp(problem, weights, x0, xf, initial_inputs=initial_inputs, warm_start=warm_start,
                ddp_options=ddp_options, raise_on_failure=raise_on_failure, _method="ilqr")


def _direct(problem, weights, x0, xf, *, initial_inputs=None, warm_start=None,
            ipopt_options: dict | None = None, raise_on_failure: bool = True):
    _discrete_warm_start(problem, warm_start)
    return solve_direct_discrete(problem, weights, x0, xf, initial_inputs=initial_inputs,
                                 warm_start=warm_start, ipopt_options=ipopt_options,
                                 raise_on_failure=raise_on_failure)


def _keywords(fn) -> tuple[str, ...]:
    return tuple(name for name, prm in inspect.signature(fn).parameters.items()
                 if prm.kind is prm.KEYWORD_ONLY and not name.startswith("_"))


_SOLVERS = {"collocation": _collocation, "indirect": _indirect, "riccati": _riccati,
            "ddp": _ddp, "ilqr": _ilqr, "direct": _direct}

#: The options each method accepts (``solve_forward(..., method=m, **options)``).
#: Callers that pass an option to whichever method a user chose (a warm start,
#: say) ask here first: ``"warm_start" in OPTIONS[method]``.
OPTIONS: dict[str, frozenset[str]] = {
    "collocation": frozenset(_keywords(_collocation)),
    "indirect": frozenset(_keywords(_indirect) + _keywords(_collocation)),
    "riccati": frozenset(_keywords(_riccati)),
    "ddp": frozenset(_keywords(_ddp)),
    "ilqr": frozenset(_keywords(_ilqr)),
    "direct": frozenset(_keywords(_direct)),
}


def default_method(problem) -> str:
    """The method ``solve_forward`` uses when none is given: ``"collocation"``,
    or ``"ddp"`` for a discrete-time problem."""
    return "ddp" if isinstance(problem, DiscreteOptimalControlProblem) else "collocation"


def check_forward_options(method: str, options: dict) -> None:
    """Raise TypeError if ``options`` holds a keyword ``method`` does not take.

    Raises ValueError for an unknown ``method``.  This is the check
    :func:`solve_forward` makes; callers that store forward options for later
    (the bi-level IOC methods, :func:`invoc.metrics.predict`) make it up
    front so that a typo fails before any work is done.
    """
    if method not in OPTIONS:
        raise ValueError(f"method must be one of {METHODS} (continuous) or "
                         f"{DISCRETE_METHODS} (discrete), got {method!r}")
    unknown = sorted(set(options) - OPTIONS[method])
    if unknown:
        others = [m for m in OPTIONS if m != method and set(unknown) <= OPTIONS[m]]
        hint = f" (they are options of method={others[0]!r})" if others else ""
        raise TypeError(f"solve_forward(method={method!r}) got unexpected option(s) "
                        f"{unknown}{hint}; its options are {sorted(OPTIONS[method])}")


def solve_forward(problem: "OptimalControlProblem", weights, x0, xf=None, *,
                  method: str | None = None, **options) -> Trajectory:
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
    **options
        The chosen method's options (listed in :data:`OPTIONS`); an option
        the method does not take raises TypeError, like :func:`invoc.fit`.

        ``"collocation"``:

        intervals : int or sequence of float
            Collocation mesh: number of equal intervals, or boundaries as
            fractions of the horizon.  Default 30.
        degree : int
            Collocation points per interval, 1 to 9.  Default 8 (how the
            default mesh was chosen: ``docs/measured-choices.md``).  Fast
            closed-loop modes need a finer mesh or ``refine=True``.
        refine : bool
            Refine the mesh by splitting intervals whose dynamics defect
            between the collocation points exceeds ``refine_tol`` (relative,
            default 1e-7), re-solving warm-started, at most
            ``max_refinements`` (default 6) times.
        warm_start : Trajectory, optional
            Initial guess.  A trajectory returned by a previous collocation
            solve on the same mesh also supplies its multipliers (kept in its
            ``stats.warm_start``).
        ipopt_options : dict, optional
            Passed to IPOPT, on top of :data:`DEFAULT_IPOPT_OPTIONS`.
        stall_iterations : int, optional
            Stop IPOPT, and fail with status ``"Stalled (no progress)"``,
            after that many consecutive iterations in which neither the
            constraint violation halved nor the objective decreased
            (relative 1e-9) against their best values so far.  Default:
            never (IPOPT's own ``max_iter``).  The bi-level IOC methods use
            it to give up early on a forward solve that cycles.
        objective_floor : float, optional
            Stop IPOPT, and fail with status ``"Objective below floor
            (unbounded below)"``, after 50 consecutive iterates whose
            objective is below this value.  Default: no floor.  The bi-level
            IOC methods use it to give up early on candidate weights whose
            forward problem is unbounded below.

        ``"indirect"``: every collocation option (for the collocation solve
        that seeds the boundary value problem), and

        bvp_tol, max_nodes, solve_bvp_kwargs
            ``solve_bvp``'s ``tol`` (default 1e-10), ``max_nodes`` (default
            100000) and any further keyword arguments.

        ``"riccati"``:

        algorithm : {"auto", "eigen", "ode"}
            ``"eigen"``: the closed form of a problem with constant
            coefficients, from the Hamiltonian matrix's eigenvectors (any
            terminal condition, exact on any horizon); ``"ode"``: the
            Riccati differential equation (time-varying coefficients, free
            final state); ``"auto"`` (default): the closed form where it
            applies (constant coefficients, a well-conditioned eigenbasis;
            a nonconvex cost after the conjugate-point test, a conjugate
            point failing the solve), else the ODE (see
            :func:`~invoc.forward.lqr.solve_lq_problem`).
        solve_ivp_kwargs : dict, optional
            Options of the Riccati integration (``rtol``, ``atol``,
            ``method``...).
        n_samples : int
            Equally spaced samples of the returned trajectory (default
            2001), to which the integrators' steps or, for the closed form,
            graded samples in the boundary layers of fast modes are added.

        Discrete problems, ``"ddp"``, ``"ilqr"`` and ``"direct"``:

        initial_inputs : array_like (T, m), optional
            The nominal inputs the iterations start from.
        warm_start : DiscreteTrajectory, optional
            Its inputs are the nominal inputs (unless ``initial_inputs``);
            ``"direct"`` starts from the whole trajectory.
        ddp_options : dict, optional
            ``"ddp"``/``"ilqr"``: keys of
            :data:`invoc.forward.ddp.DEFAULT_DDP_OPTIONS`.
        ipopt_options : dict, optional
            ``"direct"``: passed to IPOPT.

        Continuous-time methods (``"collocation"``, ``"indirect"``,
        ``"riccati"``):

        dynamics_tol : float
            Tolerance of the post-solve check
            (:func:`invoc.forward.checks.dynamics_defect`): on the pieces
            between consecutive nodes of the returned trajectory, the integral
            form of the dynamics is checked at quadrature points no solver
            imposed, and the states may drift from a solution of
            ``xdot = f`` (driven by the trajectory's own input) by at most
            ``dynamics_tol`` of their size.  A solve that fails the check is a
            failed solve, whatever the solver reported.  Default
            :data:`~invoc.forward.checks.DYNAMICS_TOL` (6e-2); the defect is
            recorded in ``stats.extra["dynamics_defect"]``.

        Every method:

        raise_on_failure : bool
            If True (default) a solve that does not converge, does not meet
            the mesh tolerance of ``refine=True`` or fails the dynamics check
            raises :class:`~invoc.errors.ForwardSolveError`; if False the
            trajectory is returned with ``stats.success == False`` and the
            reason in ``stats.status``.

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
    TypeError
        An option the chosen method does not take.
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
    if method is None:
        method = default_method(problem)
    dynamics_tol = DYNAMICS_TOL
    if method in METHODS and "dynamics_tol" in options:
        dynamics_tol = check_positive(options.pop("dynamics_tol"), "dynamics_tol")
    check_forward_options(method, options)
    if method in DISCRETE_METHODS:
        if not isinstance(problem, DiscreteOptimalControlProblem):
            raise ValueError(f"method={method!r} is for discrete-time problems; this one is "
                             f"continuous (methods {METHODS})")
        # The discrete solvers check weights and boundary values themselves.
        return _SOLVERS[method](problem, weights, x0, xf, **options)
    if isinstance(problem, DiscreteOptimalControlProblem):
        raise ValueError(f"method must be one of {DISCRETE_METHODS} for a discrete-time "
                         f"problem, got {method!r}")
    c = problem.check_weights(weights)
    x0, xf = problem.check_boundary(x0, xf)
    if not np.any(c):
        warnings.warn("all weights are zero: the cost is zero for every trajectory, so the "
                      "solution returned is arbitrary (whatever the solver met first)",
                      UserWarning, stacklevel=2)
    raise_on_failure = options.get("raise_on_failure", True)
    with interruptible():
        traj = _SOLVERS[method](problem, c, x0, xf, **options)
    s = traj.stats
    if raise_on_failure and not s.success:
        # Only refine=True gets here: the solvers raise on their own failures.
        raise ForwardSolveError(f"{s.method}: {s.status}", status=s.status,
                                iterations=s.iterations, method=s.method, trajectory=traj)
    return check_dynamics(problem, traj, dynamics_tol, raise_on_failure)
