"""Linear-quadratic optimal control problems, solved exactly: ``method="riccati"``.

Linear-quadratic optimal control problems (dynamics affine and ``c^T phi``
quadratic in ``(x, u)``) are recognised symbolically by
:func:`lq_from_problem` and solved exactly by :func:`solve_lq_problem`, which
``solve_forward(..., method="riccati")`` calls.

The Riccati mathematics (continuous and discrete, appendix B) lives in
:mod:`invoc.riccati`; this module recognises an LQ problem in an
:class:`~invoc.OptimalControlProblem`, integrates the Riccati equation for it
and then the closed loop.  The names of :mod:`invoc.riccati` are re-exported
here for code written before the split.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import make_interp_spline

from .._blas import single_blas_thread
from .._validate import check_int
from ..errors import ForwardSolveError
from ..riccati import (DEFAULT_RICCATI_IVP_OPTIONS, DOP853_STEP_FACTOR, STIFFNESS_THRESHOLD,
                       DiscreteRiccatiSolution, RiccatiSolution, lq_gain, solve_discrete_riccati,
                       solve_riccati, solve_riccati_fgh)
from ..riccati.coefficients import (CasadiCoefficients, CoefficientBundle,
                                    check_positive_definite, probe_times)
from ..riccati.continuous import Coefficient, riccati_ivp_options, solve_riccati_coefficients
from ..riccati.hamiltonian import (ClosedFormSignal, ClosedFormUnavailable, conjugate_point,
                                   convexity_margin, sample_times, solve_lti_lq)
from ..trajectory import SolverStats, Trajectory

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = [
    "LinearQuadraticForm",
    "lq_from_problem",
    "solve_lq_problem",
    # re-exported from invoc.riccati
    "RiccatiSolution",
    "DiscreteRiccatiSolution",
    "solve_riccati",
    "solve_riccati_fgh",
    "solve_discrete_riccati",
    "DEFAULT_RICCATI_IVP_OPTIONS",
    "STIFFNESS_THRESHOLD",
    "DOP853_STEP_FACTOR",
]


# ---------------------------------------------------------------------------
# Linear-quadratic optimal control problems
# ---------------------------------------------------------------------------

@dataclass
class LinearQuadraticForm:
    """An optimal control problem written in the standard LQ form.

    ``xdot = A x + B u + drift`` and running cost
    ``x^T Q x + u^T R u + 2 x^T S u + 2 q^T x + 2 r^T u + const``.  Each
    coefficient is an ndarray (constant) or a callable ``t -> ndarray``.

    Attributes
    ----------
    A : (n, n)
    B : (n, m)
    drift : (n,)
    Q : (n, n)
    R : (m, m)
    S : (n, m)
    q : (n,)
    r : (m,)
    const : float
    time_varying : tuple of str
        Names of the coefficients that depend on t.
    """

    A: Coefficient
    B: Coefficient
    drift: Coefficient
    Q: Coefficient
    R: Coefficient
    S: Coefficient
    q: Coefficient
    r: Coefficient
    const: float | Callable[[float], float]
    time_varying: tuple[str, ...] = ()
    coefficients: CasadiCoefficients | None = field(default=None, repr=False)

    def as_dict(self) -> dict[str, Any]:
        """The coefficients by name (keyword arguments of :func:`solve_riccati`)."""
        return {"A": self.A, "B": self.B, "Q": self.Q, "R": self.R, "S": self.S,
                "q": self.q, "r": self.r, "drift": self.drift, "const": self.const}


def _named(prefix: str, names, idx) -> str:
    return ", ".join(f"{prefix}[{i}] ({names[i]})" for i in idx)


def lq_from_problem(problem: "OptimalControlProblem", weights) -> LinearQuadraticForm:
    """Recognise a linear-quadratic problem and return its standard LQ form.

    The dynamics must be affine in ``(x, u)`` and the running cost
    ``c^T phi(t, x, u)`` quadratic in ``(x, u)``, both possibly depending
    on ``t``.  The test is symbolic (CasADi): the Jacobian of ``f`` and the
    Hessian of ``c^T phi`` with respect to ``(x, u)`` must not depend on
    ``(x, u)``.  Basis functions with zero weight are ignored.

    Parameters
    ----------
    problem : OptimalControlProblem
    weights : array_like (k,)

    Returns
    -------
    LinearQuadraticForm
        ``A = df/dx``, ``B = df/du``, ``drift = f(t, 0, 0)``, ``Q, S, R`` the
        blocks of half the Hessian, ``q, r`` half the gradient at ``(0, 0)``,
        ``const = c^T phi(t, 0, 0)``.  Coefficients that depend on ``t``
        are callables of ``t`` sharing one compiled CasADi Function.

    Raises
    ------
    ValueError
        Naming the dynamics components or basis functions that are not
        affine/quadratic, or saying that ``R`` is not positive definite
        (checked at 11 times when it varies with t).

    Examples
    --------
    >>> from invoc.systems import linear_quadratic
    >>> lq = lq_from_problem(linear_quadratic([[0.0]], [[1.0]]), [2.0, 3.0])
    >>> lq.Q, lq.R
    (array([[2.]]), array([[3.]]))
    """
    c = problem.check_weights(weights)
    return _lq_form(problem, c, check_R=True)


def _lq_structure(problem: "OptimalControlProblem") -> dict:
    """What :func:`lq_from_problem` needs of ``problem`` whatever the weights, built once.

    The coefficients are linear in the weights, so one CasADi Function
    ``(t, c) -> (A, B, Q, R, S, q, r, w, c0)`` over the quadratic basis
    functions serves every weight vector whose coefficients are constant;
    which coefficient of which basis function depends on ``t`` is recorded
    (the symbolic work costs about 4 ms per call, the Function call 0.05 ms).
    """
    sym = problem.symbols
    t, x, u = sym["t"], sym["x"], sym["u"]
    f, phi = sym["f"], sym["phi"]
    n, m, k = problem.n_states, problem.n_inputs, problem.n_basis
    xu = ca.vertcat(x, u)
    J = ca.jacobian(f, xu)
    f_bad = [i for i in range(n) if ca.depends_on(J[i, :], xu)]
    quadratic = [j for j in range(k) if not ca.depends_on(ca.hessian(phi[j], xu)[0], xu)]
    c = ca.SX.sym("c", k)
    L = ca.SX(0.0)
    for j in quadratic:
        L = L + c[j] * phi[j]
    H, grad = ca.hessian(L, xu)
    zero = [ca.SX.zeros(n), ca.SX.zeros(m)]
    grad0, L0, f0 = ca.substitute([grad, L, f], [x, u], zero)
    exprs = {"A": J[:, :n], "B": J[:, n:], "w": f0,
             "Q": 0.5 * H[:n, :n], "R": 0.5 * H[n:, n:], "S": 0.5 * H[:n, n:],
             "q": 0.5 * grad0[:n], "r": 0.5 * grad0[n:], "c0": L0}
    dynamics_varying = {nm for nm in ("A", "B", "w") if ca.depends_on(exprs[nm], t)}
    # basis_varying[j]: the cost coefficients that basis function j makes depend on t.
    basis_varying: dict[int, set] = {j: set() for j in quadratic}
    for nm in ("Q", "R", "S", "q", "r", "c0"):
        Jc = ca.jacobian(ca.vec(exprs[nm]), c)
        for j in quadratic:
            if ca.depends_on(Jc[:, j], t):
                basis_varying[j].add(nm)
    # Nonlinear dynamics leave (x, u) in A, B: no Function (lq_from_problem refuses them).
    fn = None if f_bad else ca.Function("lq_coefficients", [t, c],
                                        [ca.densify(exprs[nm]) for nm in
                                         CoefficientBundle.names])
    return {"f_bad": f_bad, "quadratic": set(quadratic), "dynamics_varying": dynamics_varying,
            "basis_varying": basis_varying, "function": fn}


_SHAPES = {"A": lambda n, m: (n, n), "B": lambda n, m: (n, m), "w": lambda n, m: (n,),
           "Q": lambda n, m: (n, n), "R": lambda n, m: (m, m), "S": lambda n, m: (n, m),
           "q": lambda n, m: (n,), "r": lambda n, m: (m,), "c0": lambda n, m: ()}


def _lq_form(problem: "OptimalControlProblem", c: np.ndarray, *,
             check_R: bool) -> LinearQuadraticForm:
    """:func:`lq_from_problem` for checked weights; ``check_R=False`` leaves the
    positive definiteness of ``R`` to the caller."""
    st = problem.cache(("lqr", "structure"), lambda: _lq_structure(problem))
    if st["f_bad"]:
        raise ValueError(f"the dynamics are not affine in (x, u): component(s) "
                         f"{_named('f', problem.state_names, st['f_bad'])} are nonlinear")
    active = [j for j in range(problem.n_basis) if c[j] != 0.0]
    bad = [j for j in active if j not in st["quadratic"]]
    if bad:
        raise ValueError(f"the cost c^T phi is not quadratic in (x, u): basis "
                         f"function(s) {_named('phi', problem.basis_names, bad)} with "
                         "nonzero weight are not quadratic")
    if st["dynamics_varying"] or any(st["basis_varying"][j] for j in active):
        return _lq_form_symbolic(problem, c, check_R=check_R)
    n, m = problem.n_states, problem.n_inputs
    shapes = {nm: _SHAPES[nm](n, m) for nm in CoefficientBundle.names}
    vals = st["function"].call([ca.DM(problem.t0), ca.DM(c)])
    constants = {}
    for nm, v in zip(CoefficientBundle.names, vals):
        a = np.asarray(v, dtype=float).reshape(shapes[nm])
        constants[nm] = float(a) if nm == "c0" else a
    if check_R:
        check_positive_definite([constants["R"]], [None], "R (the input Hessian of c^T phi / 2)")
    if not all(np.all(np.isfinite(v)) for v in constants.values()):
        raise ValueError("the LQ coefficients are not finite on [t0, tf]")
    return LinearQuadraticForm(
        A=constants["A"], B=constants["B"], drift=constants["w"], Q=constants["Q"],
        R=constants["R"], S=constants["S"], q=constants["q"], r=constants["r"],
        const=constants["c0"], time_varying=(),
        coefficients=CasadiCoefficients(None, constants, shapes))


def _lq_form_symbolic(problem: "OptimalControlProblem", c: np.ndarray, *,
                      check_R: bool) -> LinearQuadraticForm:
    """The LQ form built symbolically for these weights (time-varying coefficients)."""
    sym = problem.symbols
    t, x, u = sym["t"], sym["x"], sym["u"]
    f, phi = sym["f"], sym["phi"]
    n, m = problem.n_states, problem.n_inputs
    xu = ca.vertcat(x, u)

    # _lq_form has checked that f is affine and the active phi_j quadratic.
    J = ca.jacobian(f, xu)
    active = [j for j in range(problem.n_basis) if c[j] != 0.0]
    L = ca.SX(0.0)
    for j in active:
        L = L + float(c[j]) * phi[j]
    H, grad = ca.hessian(L, xu)
    zero = [ca.SX.zeros(n), ca.SX.zeros(m)]
    grad0, L0, f0 = ca.substitute([grad, L, f], [x, u], zero)
    exprs = {
        "A": J[:, :n], "B": J[:, n:], "w": f0,
        "Q": 0.5 * H[:n, :n], "R": 0.5 * H[n:, n:], "S": 0.5 * H[:n, n:],
        "q": 0.5 * grad0[:n], "r": 0.5 * grad0[n:], "c0": L0,
    }
    shapes = {"A": (n, n), "B": (n, m), "w": (n,), "Q": (n, n), "R": (m, m),
              "S": (n, m), "q": (n,), "r": (m,), "c0": ()}
    varying = [nm for nm in CoefficientBundle.names if ca.depends_on(exprs[nm], t)]
    constants = {}
    everything = ca.Function("lq_all", [t], [ca.densify(exprs[nm]) for nm in
                                             CoefficientBundle.names],
                             ["t"], list(CoefficientBundle.names))
    vals0 = everything.call([ca.DM(problem.t0)])
    for nm, v in zip(CoefficientBundle.names, vals0):
        if nm not in varying:
            a = np.asarray(v, dtype=float).reshape(shapes[nm])
            constants[nm] = float(a) if nm == "c0" else a
    fn = None
    if varying:
        fn = ca.Function("lq_varying", [t], [ca.densify(exprs[nm]) for nm in varying],
                         ["t"], varying)
    bundle = CasadiCoefficients(fn, constants, shapes)

    ts = probe_times(problem.t0, problem.tf)
    Rs = bundle.many(ts)[3] if "R" in varying else [constants["R"]]
    if check_R:
        check_positive_definite(list(Rs), list(ts) if "R" in varying else [None],
                                "R (the input Hessian of c^T phi / 2)")
    if not all(np.all(np.isfinite(v)) for v in bundle.many(ts)):
        raise ValueError("the LQ coefficients are not finite on [t0, tf]")

    def coefficient(nm):
        if nm not in varying:
            return constants[nm]
        i = CoefficientBundle.names.index(nm)
        return lambda s, i=i: bundle.at(float(s))[i]

    return LinearQuadraticForm(
        A=coefficient("A"), B=coefficient("B"), drift=coefficient("w"),
        Q=coefficient("Q"), R=coefficient("R"), S=coefficient("S"), q=coefficient("q"),
        r=coefficient("r"), const=coefficient("c0"),
        time_varying=tuple({"w": "drift", "c0": "const"}.get(nm, nm) for nm in varying),
        coefficients=bundle)


def _sample_times(grid: np.ndarray, steps: np.ndarray, t0: float, t_end: float) -> np.ndarray:
    """Sorted union of the uniform ``grid`` and the integrators' ``steps`` in
    ``[t0, t_end]``, ending at ``t_end``.

    Step times closer than a tenth of the grid spacing to a grid point are
    dropped: a nearly coincident pair would make a sliver interval and an
    ill-conditioned spline (interval length ratios stay below ~10; between
    themselves, consecutive steps change size gradually).
    """
    h = grid[1] - grid[0]
    grid = grid[grid < t_end - 0.1 * h]
    steps = np.unique(steps[(steps > t0) & (steps < t_end)])
    both = np.concatenate([grid, [t_end]])
    i = np.clip(np.searchsorted(both, steps), 1, both.size - 1)
    gap = np.minimum(steps - both[i - 1], both[i] - steps)
    return np.unique(np.concatenate([both, steps[gap > 0.1 * h]]))


#: ``algorithm=`` of :func:`solve_lq_problem`.
LQ_ALGORITHMS = ("auto", "eigen", "ode")

#: The closed form's trajectories are exact at every time; their samples only
#: set the pieces of its quadrature (``EIGEN_QUAD_POINTS`` Gauss nodes each,
#: for the features, costs and errors): pieces at most
#: ``EIGEN_PIECE_SPACING / |lambda|`` long for every mode that has not decayed.
#: Measured: the 8-point rule integrates ``e^{-2 |lambda| t}`` (a squared mode)
#: over a piece with ``|lambda| h = 2`` to 4e-14 relative (1.9e-9 with 6 points).
EIGEN_QUAD_POINTS = 8
EIGEN_PIECE_SPACING = 2.0


def solve_lq_problem(problem: "OptimalControlProblem", weights, x0, *,
                     solve_ivp_kwargs: dict | None = None, raise_on_failure: bool = True,
                     n_samples: int = 2001, xf=None, algorithm: str = "auto") -> Trajectory:
    """Solve a linear-quadratic optimal control problem exactly.

    Two algorithms (``algorithm=``):

    ``"eigen"``
        For constant coefficients: the two-point boundary value problem of
        Pontryagin's conditions in closed form, from the eigendecomposition of
        the Hamiltonian matrix, each mode normalized at the end of the horizon
        where it is largest so that only decaying exponentials appear
        (Vaughan 1969; :mod:`invoc.riccati.hamiltonian`).  Exact to rounding on
        any horizon, with the affine terms (drift, ``q``, ``r``) and the cross
        term ``S``, and with a final state free, fixed, or fixed in some
        components (``p_i(tf) = 0`` for the free ones).
    ``"ode"``
        The Riccati equation integrated backward (:func:`solve_riccati`
        semantics), then the closed loop ``xdot = (A + B K) x + B kff +
        drift`` forward from ``x0`` with the same integrator settings;
        ``u = K x + kff``, costate ``p = 2 (P x + d)``.  Any coefficients
        (time-varying too), free final state only.
    ``"auto"`` (default)
        ``"eigen"`` when it applies, else ``"ode"``: the closed form is used
        when every coefficient is constant, the Hamiltonian's eigenvector
        matrix has a condition number at most
        :data:`~invoc.riccati.hamiltonian.MAX_EIGENVECTOR_CONDITION` (it is
        not defective) and the closed form's relative residual is at most
        :data:`~invoc.riccati.hamiltonian.MAX_RESIDUAL`, and the extremal is
        the minimizer: the running cost is jointly convex (``[[Q, S], [S^T,
        R]]`` positive semidefinite), or no point of ``[t0, tf)`` is
        conjugate to ``tf`` under the terminal conditions (free, fixed or
        mixed final state; :func:`~invoc.riccati.hamiltonian.conjugate_point`;
        a conjugate point is a failed solve,
        :class:`~invoc.errors.ForwardSolveError`, as the ODE's escape is).
        Otherwise the Riccati ODE runs, which follows
        time-varying coefficients; for a final state fixed
        in some component, which the ODE cannot impose, the solve fails
        instead.  ``stats.extra["riccati_method"]`` says which ran
        (``"eigen"``, or the ODE integrator's name) and, after a fallback,
        ``stats.extra["eigen_skipped"]`` why.

    Parameters
    ----------
    problem : OptimalControlProblem
        Linear-quadratic for ``weights``, fixed final time, no input bounds.
    weights : array_like (k,)
    x0 : array_like (n,)
    solve_ivp_kwargs : dict, optional
        Options of both integrations of ``"ode"`` (see :func:`solve_riccati`).
    raise_on_failure : bool
        If the forward integration fails, raise
        :class:`~invoc.errors.ForwardSolveError` (True, default) or return
        the trajectory up to the failure time with ``stats.success == False``.
        A failed backward Riccati integration, a closed form that cannot be
        formed for a fixed final state, and weights without a minimizer
        (``R`` not positive definite) always raise: there is no trajectory
        to return.
    n_samples : int
        Equally spaced samples on ``[t0, tf]`` (default 2001).  ``"ode"``
        adds the steps of both integrations, and interpolates the state,
        input and costate through all samples by quintic splines.
        ``"eigen"`` returns the closed form itself as the trajectory's
        interpolants (exact at every time, derivatives included); its
        samples are the pieces of the trajectory's quadrature
        (:data:`EIGEN_QUAD_POINTS` Gauss nodes each), and graded samples are
        added near the ends of the horizon where a fast mode needs pieces
        shorter than :data:`EIGEN_PIECE_SPACING` ``/ |lambda|``.
    xf : array_like (n,), optional
        The final state where ``problem.terminal`` fixes components (the
        entries of free components are ignored); None when all are free.
    algorithm : {"auto", "eigen", "ode"}

    Returns
    -------
    Trajectory
        ``t: (N,)`` (``N >= n_samples``), ``x``, ``u``, ``costate``; ``stats.method ==
        "riccati"``, ``stats.objective`` the optimal cost (``x0^T P(t0) x0 +
        2 d(t0)^T x0 + c(t0)`` for ``"ode"``; the same value from the
        extremal for ``"eigen"``), ``stats.extra`` with the algorithm's
        details.

    Raises
    ------
    ValueError
        The problem is not linear-quadratic, has a free final time or input
        bounds, ``algorithm="ode"`` (or a fallback to it) for a final state
        fixed in some component, ``algorithm="eigen"`` for time-varying
        coefficients, or a bad argument.
    ForwardSolveError
        ``R`` (the input Hessian of ``c^T phi / 2``) is not positive
        definite, so the weights have no minimizer; a nonconvex cost has a
        conjugate point (unbounded below); an integration failed;
        the closed form is not available and no fallback applies.

    Notes
    -----
    The ``"ode"`` samples are the uniform grid plus the step times of both
    integrations, so the quintic splines also resolve boundary layers of
    stiff problems, where the steps crowd; ``"eigen"`` grades its added
    samples by the modes' own rates.  Measured errors off the samples
    (tests): ``xdot = u``, cost ``x^2 + u^2`` over 4 s, state and input within
    1e-11 of the closed form; the same with cost ``x^2 + 1e-6 u^2`` over 5 s
    (a layer of width 1e-3 at ``t0``), 2e-13 relative.  CPU per solve on
    Table 2.1's LQR (5 states, 3 inputs, 10 s): ``"eigen"`` with 2001 samples
    about 2 ms, ``"ode"`` about 170 ms.

    References
    ----------
    D. R. Vaughan, "A negative exponential solution for the matrix Riccati
    equation", IEEE Transactions on Automatic Control 14(1), 72-75, 1969.

    Examples
    --------
    >>> from invoc.systems import double_integrator
    >>> traj = solve_lq_problem(double_integrator(), [1.0, 1.0, 1.0], [1.0, 0.0])
    >>> traj.stats.method, traj.stats.success, traj.stats.extra["riccati_method"]
    ('riccati', True, 'eigen')
    """
    if algorithm not in LQ_ALGORITHMS:
        raise ValueError(f"algorithm must be one of {LQ_ALGORITHMS}, got {algorithm!r}")
    if problem.free_final_time:
        raise ValueError("method='riccati' needs a fixed final time; use 'collocation' or "
                         "'indirect'")
    if problem.has_input_bounds:
        raise ValueError("method='riccati' cannot honour input_bounds (the Riccati "
                         "solution assumes an unconstrained input)")
    n_samples = check_int(n_samples, "n_samples", 6)
    riccati_ivp_options(solve_ivp_kwargs)        # bad options fail whichever path runs
    c = problem.check_weights(weights)
    x0, xf = problem.check_boundary(x0, xf)
    all_free = not problem.terminal_fixed.any()
    if algorithm == "ode" and not all_free:
        raise ValueError(_ODE_FREE_ONLY.format(problem.terminal))
    lq = _lq_form(problem, c, check_R=False)
    _check_minimizer_exists(lq, problem)
    skipped = None
    if algorithm != "ode":
        try:
            return _solve_eigen(problem, lq, x0, xf, n_samples, forced=algorithm == "eigen")
        except ClosedFormUnavailable as exc:
            skipped = str(exc)
            if algorithm == "eigen" or not all_free:
                if lq.time_varying:
                    raise ValueError(f"{exc}; use method='collocation' or 'indirect'"
                                     ) from None
                raise ForwardSolveError(
                    f"riccati: the closed form is not available ({exc}) and the Riccati "
                    f"ODE solves free-final-state problems only (terminal="
                    f"{problem.terminal!r})", status=f"closed form unavailable: {exc}",
                    method="riccati") from None
    traj = _solve_ode(problem, lq, x0, solve_ivp_kwargs, raise_on_failure, n_samples)
    if skipped is not None:
        traj.stats.extra["eigen_skipped"] = skipped
    return traj


_ODE_FREE_ONLY = ("the Riccati ODE solves free-final-state problems only (p(tf) = 0, "
                  "P(tf) = 0); this problem has terminal={!r}.  Use algorithm='eigen' "
                  "(constant coefficients), method='collocation' or 'indirect'.")


def _check_minimizer_exists(lq: LinearQuadraticForm, problem: "OptimalControlProblem") -> None:
    """``R`` positive definite, or :class:`ForwardSolveError`: without it the
    input enters the cost without a positive definite quadratic term and the
    weights have no minimizer (the bi-level IOC methods count such a
    candidate as a failed forward solve, as they do IPOPT's divergence)."""
    varying = "R" in lq.time_varying
    ts = probe_times(problem.t0, problem.tf)
    Rs = [lq.R(float(s)) for s in ts] if varying else [lq.R]
    try:
        check_positive_definite(Rs, list(ts) if varying else [None],
                                "R (the input Hessian of c^T phi / 2)")
    except ValueError as exc:
        raise ForwardSolveError(f"riccati: no minimizer for these weights: {exc}",
                                status=f"no minimizer: {exc}", method="riccati") from None


def _solve_eigen(problem, lq: LinearQuadraticForm, x0, xf, n_samples: int, *,
                 forced: bool) -> Trajectory:
    """The closed form (``algorithm="eigen"``); ClosedFormUnavailable when it does not apply."""
    if lq.time_varying:
        raise ClosedFormUnavailable("time-varying coefficient(s) " + ", ".join(lq.time_varying))
    margin = convexity_margin(lq.Q, lq.R, lq.S)
    convex = margin >= -1e-12
    start = time.perf_counter()
    with single_blas_thread():
        # Small dense products (N x 2n): a second BLAS thread only synchronises
        # (measured: 8 ms instead of 0.9 ms for 1001 samples of a 5-state LQR).
        return _eigen_trajectory(problem, lq, x0, xf, n_samples, margin, start,
                                 check_conjugate=not convex and not forced)


def _eigen_trajectory(problem, lq: LinearQuadraticForm, x0, xf, n_samples: int,
                      margin: float, start: float, check_conjugate: bool) -> Trajectory:
    t0, tf = problem.t0, problem.tf
    sol = solve_lti_lq(lq.A, lq.B, lq.Q, lq.R, lq.S, lq.q, lq.r, lq.drift, lq.const, t0, tf,
                       x0, problem.terminal_fixed, xf)
    conjugate = None
    if check_conjugate:
        # Not convex: the extremal is the minimizer exactly when no point of
        # [t0, tf) is conjugate to tf (Jacobi's condition; with a free final state,
        # when the Riccati solution exists on the whole horizon).
        conjugate = conjugate_point(sol, problem.terminal_fixed)
        if conjugate is not None:
            raise ForwardSolveError(
                f"riccati: the cost is not convex and has a conjugate point at t = "
                f"{conjugate:.6g} (Jacobi's condition fails): unbounded below",
                status=f"conjugate point at t = {conjugate:.6g} (unbounded below)",
                method="riccati")
    t = sample_times(sol.eigenvalues, t0, tf, n_samples, EIGEN_PIECE_SPACING,
                     2.0 * EIGEN_QUAD_POINTS)
    X, U, p = sol.state_input_costate(t)
    X[0] = x0
    fixed = problem.terminal_fixed
    if fixed.any():
        X[-1, fixed] = xf[fixed]
    wall = time.perf_counter() - start
    stats = SolverStats(
        method="riccati", success=True, status="success", iterations=None, wall_time=wall,
        objective=sol.objective,
        extra={"riccati_method": "eigen", "n_samples": int(t.size), "time_varying": (),
               "eigenvalues": sol.eigenvalues,
               "eigenvector_condition": sol.eigenvector_condition,
               "boundary_condition": sol.boundary_condition, "convexity_margin": margin,
               "conjugate_point_checked": check_conjugate,
               "hamiltonian": sol})
    return Trajectory.from_interpolants(t, X, U, p, *ClosedFormSignal.triple(sol), stats=stats,
                                        quad_points=EIGEN_QUAD_POINTS)


def _solve_ode(problem, lq: LinearQuadraticForm, x0, solve_ivp_kwargs, raise_on_failure: bool,
               n_samples: int) -> Trajectory:
    """The Riccati ODE and the closed loop (``algorithm="ode"``)."""
    n, m = problem.n_states, problem.n_inputs
    t0, tf = problem.t0, problem.tf
    coefs = lq.coefficients
    zero_n = np.zeros((n, n))
    ric = solve_riccati_coefficients(t0, tf, coefs, n, m, zero_n, np.zeros(n), 0.0, solve_ivp_kwargs)

    opts = riccati_ivp_options(solve_ivp_kwargs)
    method = opts.pop("method")
    if method == "auto":
        method = ric.method
        if np.isfinite(ric.max_step) and "max_step" not in opts:
            # The closed loop's eigenvalues are within half the Riccati rate:
            # the same cap keeps DOP853's dense output (the samples) accurate.
            opts["max_step"] = ric.max_step
    Rinv = ric.R_inverse
    nn = n * n
    ode = ric.dense_output

    def closed_loop(t, xv):
        A, B, _, R, S, _, r, w, _ = coefs.at(t)
        y = ode(t)
        P = y[:nn].reshape(n, n)
        P = 0.5 * (P + P.T)
        d = y[nn: nn + n]
        M = S.T + B.T @ P
        v = r + B.T @ d
        # u = K x + k_ff = -R^{-1} (M x + v): one solve of the summed right side.
        _, u = lq_gain(M, M @ xv + v, R, Rinv)
        return A @ xv + B @ u + w

    def closed_loop_jac(t, xv):
        A, B, _, R, S, _, r, _, _ = coefs.at(t)
        y = ode(t)
        P = y[:nn].reshape(n, n)
        M = S.T + B.T @ (0.5 * (P + P.T))
        K, _ = lq_gain(M, np.zeros(M.shape[0]), R, Rinv)
        return A + B @ K

    kwargs = dict(opts)
    if method in ("Radau", "BDF", "LSODA"):
        kwargs["jac"] = closed_loop_jac
    start = time.perf_counter()
    try:
        with np.errstate(over="raise", invalid="raise"):
            fwd = solve_ivp(closed_loop, (t0, tf), x0, method=method, dense_output=True,
                            **kwargs)
        fwd_ok, fwd_msg = bool(fwd.success), str(fwd.message)
    except (FloatingPointError, np.linalg.LinAlgError) as exc:
        fwd, fwd_ok, fwd_msg = None, False, str(exc)
    wall = time.perf_counter() - start + ric.wall_time

    t = None
    if fwd is not None and fwd.sol is not None and fwd.t.size >= 2:
        t_end = float(fwd.t[-1])
        # Samples: the uniform grid plus both integrators' own step times, so
        # that boundary layers of stiff problems (where the steps crowd) are
        # resolved by the interpolating splines too.
        t = _sample_times(np.linspace(t0, tf, int(n_samples)),
                          np.concatenate([fwd.t, ric.dense_output.ts]), t0, t_end)
        if t.size < 6:
            t = None
    if not fwd_ok and (raise_on_failure or t is None):
        raise ForwardSolveError(f"closed-loop integration ({method}) failed: {fwd_msg}",
                                status=fwd_msg, iterations=None if fwd is None else
                                int(fwd.t.size), method="riccati")
    X = fwd.sol(t).T
    X[0] = x0
    P, d, cc = ric.values(t)
    K, kff = ric.gains(t)
    U = np.einsum("nij,nj->ni", K, X) + kff
    p = 2.0 * (np.einsum("nij,nj->ni", P, X) + d)
    objective = float(x0 @ P[0] @ x0 + 2.0 * d[0] @ x0 + cc[0])
    stats = SolverStats(
        method="riccati", success=fwd_ok, status=fwd_msg if not fwd_ok else "success",
        iterations=None, wall_time=wall, objective=objective,
        extra={"riccati_method": ric.method, "riccati_nfev": ric.nfev,
               "riccati_steps": ric.n_steps, "stiffness": ric.stiffness,
               "forward_nfev": None if fwd is None else int(fwd.nfev),
               "n_samples": int(t.size), "time_varying": lq.time_varying,
               "riccati": ric})
    xi = make_interp_spline(t, X, k=5, axis=0)
    ui = make_interp_spline(t, U, k=5, axis=0)
    pi = make_interp_spline(t, p, k=5, axis=0)
    return Trajectory.from_interpolants(t, X, U, p, xi, ui, pi, stats=stats, quad_points=4)
