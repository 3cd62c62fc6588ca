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

from .._validate import check_int
from ..errors import ForwardSolveError
from ..riccati import (DEFAULT_RICCATI_IVP_OPTIONS, DOP853_STEP_FACTOR, STIFFNESS_THRESHOLD,
                       DiscreteRiccatiSolution, RiccatiSolution, lq_gain, solve_discrete_riccati,
                       solve_riccati, solve_riccati_fgh)
from ..riccati.coefficients import (CasadiCoefficients, CoefficientBundle,
                                    check_positive_definite, probe_times)
from ..riccati.continuous import Coefficient, riccati_ivp_options, solve_riccati_coefficients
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
    sym = problem.symbols
    t, x, u = sym["t"], sym["x"], sym["u"]
    f, phi = sym["f"], sym["phi"]
    n, m = problem.n_states, problem.n_inputs
    xu = ca.vertcat(x, u)

    J = ca.jacobian(f, xu)
    bad = [i for i in range(n) if ca.depends_on(J[i, :], xu)]
    if bad:
        raise ValueError(f"the dynamics are not affine in (x, u): component(s) "
                         f"{_named('f', problem.state_names, bad)} are nonlinear")

    active = [j for j in range(problem.n_basis) if c[j] != 0.0]
    bad = [j for j in active if ca.depends_on(ca.hessian(phi[j], xu)[0], xu)]
    if bad:
        raise ValueError(f"the cost c^T phi is not quadratic in (x, u): basis "
                         f"function(s) {_named('phi', problem.basis_names, bad)} with "
                         "nonzero weight are not quadratic")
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


def solve_lq_problem(problem: "OptimalControlProblem", weights, x0, *,
                     solve_ivp_kwargs: dict | None = None, raise_on_failure: bool = True,
                     n_samples: int = 2001) -> Trajectory:
    """Solve a linear-quadratic optimal control problem exactly (free final state).

    The Riccati equation is integrated backward (:func:`solve_riccati`
    semantics, from :func:`lq_from_problem`'s form), then the closed loop
    ``xdot = (A + B K) x + B kff + drift`` forward from ``x0`` with the same
    integrator settings; ``u = K x + kff`` and the costate
    ``p = 2 (P x + d)`` (convention ``H = c^T phi + p^T f``).

    Parameters
    ----------
    problem : OptimalControlProblem
        Linear-quadratic for ``weights``, free final state, no input bounds.
    weights : array_like (k,)
    x0 : array_like (n,)
    solve_ivp_kwargs : dict, optional
        Options of both integrations (see :func:`solve_riccati`).
    raise_on_failure : bool
        If the forward integration fails, raise
        :class:`~invoc.errors.ForwardSolveError` (True, default) or return
        the trajectory up to the failure time with ``stats.success == False``.
        A failed backward Riccati integration always raises: no policy exists
        on the whole horizon to build a trajectory from.
    n_samples : int
        Equally spaced samples on ``[t0, tf]`` (default 2001); the steps of
        both integrations are added to them.  The state, input and costate
        are interpolated through all samples by quintic splines.

    Returns
    -------
    Trajectory
        ``t: (N,)`` (``N >= n_samples``), ``x``, ``u``, ``costate``; ``stats.method ==
        "riccati"``, ``stats.objective = x0^T P(t0) x0 + 2 d(t0)^T x0 +
        c(t0)``, ``stats.extra`` with the integrators' details.

    Raises
    ------
    ValueError
        The problem is not linear-quadratic, has a fixed final state or input
        bounds, or a bad argument.
    ForwardSolveError
        An integration failed.

    Notes
    -----
    The samples are the uniform grid plus the step times of both
    integrations, so the quintic splines also resolve boundary layers of
    stiff problems, where the steps crowd.  Measured errors off the samples
    (tests): ``xdot = u``, cost ``x^2 + u^2`` over 4 s, state and input within
    1e-11 of the closed form; the same with cost ``x^2 + 1e-6 u^2`` over 5 s
    (a layer of width 1e-3 at ``t0``, Radau), 2e-13 relative.

    Examples
    --------
    >>> from invoc.systems import double_integrator
    >>> traj = solve_lq_problem(double_integrator(), [1.0, 1.0, 1.0], [1.0, 0.0])
    >>> traj.stats.method, traj.stats.success
    ('riccati', True)
    """
    if problem.terminal == "fixed":
        raise ValueError("method='riccati' solves free-final-state problems only "
                         "(p(tf) = 0, P(tf) = 0); this problem has terminal='fixed'. "
                         "Use method='collocation' or 'indirect'.")
    if problem.has_input_bounds:
        raise ValueError("method='riccati' cannot honour input_bounds (the Riccati "
                         "solution assumes an unconstrained input)")
    n_samples = check_int(n_samples, "n_samples", 6)
    c = problem.check_weights(weights)
    x0 = problem.check_state(x0, "x0")
    lq = lq_from_problem(problem, c)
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
