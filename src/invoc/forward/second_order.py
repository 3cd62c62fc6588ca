"""Second-order conditions along an extremal: Legendre and conjugate points.

An extremal (a solution of the Pontryagin equations, e.g. from
:func:`~invoc.forward.indirect.solve_indirect` or
:func:`~invoc.forward.indirect.integrate_extremal`) is a local minimum when
the strengthened Legendre condition ``H_uu > 0`` holds along it and it has no
conjugate point (Jacobi's condition); the observations of the elastica
experiment are kept only if they pass this test (REFERENCE.md).

The test uses the Jacobi (variational) equations of the Pontryagin system
with the input eliminated by ``H_u = 0``, ``u = u(t, x, p)``:

.. math::

    \\begin{bmatrix} \\delta\\dot x \\\\ \\delta\\dot p \\end{bmatrix}
    = \\frac{\\partial F}{\\partial y}(t, x(t), p(t))
      \\begin{bmatrix} \\delta x \\\\ \\delta p \\end{bmatrix},
    \\qquad
    \\frac{\\partial F}{\\partial y} =
    \\begin{bmatrix} f_x & 0 \\\\ -H_{xx} & -f_x^T \\end{bmatrix}
    - \\begin{bmatrix} f_u \\\\ -H_{xu} \\end{bmatrix}
      H_{uu}^{-1} [H_{ux},\\, f_u^T],

integrated as ``n`` columns at once (an ``(2n, n)`` matrix solution).

Fixed endpoint
    ``delta x(t0) = 0, delta p(t0) = I``: the columns of ``delta x(t)`` are
    the derivatives of the exponential map ``p(t0) -> x(t)``.  A conjugate
    point is a ``t`` in ``(t0, tf]`` with ``det delta x(t) = 0``: a
    one-parameter family of extremals from ``x0`` refocuses there, and an
    extremal reaching past its first conjugate point is not a local minimum.
Free endpoint
    ``delta x(tf) = I, delta p(tf) = 0``, integrated backward: ``delta p
    delta x^{-1}`` is then the solution ``S(t) = d^2 V / dx^2`` of the
    Riccati equation of the accessory problem (``S = 2 P`` in the
    convention ``p = 2 P x`` of the LQR), and a conjugate point is a ``t`` in
    ``[t0, tf)`` with ``det delta x(t) = 0``: a finite escape of ``S``.

The test function sampled on ``n_check`` times is the scale-free determinant

.. math::

    D(t) = \\frac{\\det \\delta x(t)}{\\prod_j \\lVert \\delta x_{:, j}(t)\\rVert},
    \\qquad |D| \\le 1 \\text{ (Hadamard)},

which does not overflow or underflow as the columns grow or shrink.  Its sign
changes bracket the conjugate points, which are then located by Brent's
method on the integrator's dense output.  Samples with ``|D|`` below
``det_floor`` are left out of the sign comparison: at a fixed endpoint all
columns start out along the few directions ``f_u`` reaches, so ``D`` starts
at 0 and stays near round-off for a short while.  Conjugate points of even
multiplicity (``D`` touching 0 without changing sign) are non-generic and
not detected.

References
----------
A. E. Bryson, Y.-C. Ho, *Applied Optimal Control*, Hemisphere, 1975,
section 6.3 (the Jacobi / no-conjugate-point condition, its Riccati form).

T. Bretl, Z. McCarthy, "Quasi-static manipulation of a Kirchhoff elastic rod
based on a geometric analysis of equilibrium configurations", International
Journal of Robotics Research 33(1), 2014 (the determinant test along
extremals from the initial costate, used for the elastica and the rod).

Yu. L. Sachkov, "Conjugate points in the Euler elastic problem", Journal of
Dynamical and Control Systems 14(3), 2008 (inflectional elasticae lose
optimality after a conjugate point; non-inflectional ones have none).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ..errors import ForwardSolveError
from ..trajectory import Trajectory
from .._validate import SOLVE_IVP_RESERVED, check_horizon, check_int, check_options
from .indirect import InputEliminationError, eliminate_input

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["SecondOrderCheck", "check_second_order", "jacobi_test_function"]

#: Defaults of the Jacobi integration.  ``atol`` is tiny because ``delta x``
#: starts at 0 (fixed endpoint) and its small early values decide the sign of D.
DEFAULT_JACOBI_IVP = {"method": "DOP853", "rtol": 1e-10, "atol": 1e-14}


@dataclass(frozen=True)
class SecondOrderCheck:
    """The outcome of :func:`check_second_order`.

    Attributes
    ----------
    is_local_minimum : bool
        ``legendre`` holds and no conjugate point was found (and the test was
        conclusive).
    legendre : bool
        ``H_uu > 0`` (positive definite) at every checked time.
    conjugate_times : ndarray, shape (r,)
        Conjugate points found, ascending.  Fixed endpoint: in ``(t0, tf]``,
        the first one is ``conjugate_times[0]``; free endpoint: in
        ``[t0, tf)``, the first one met integrating backward from ``tf`` is
        ``conjugate_times[-1]``.
    min_eig_Huu : float
        Smallest eigenvalue of ``H_uu`` over the checked times.
    times : ndarray, shape (n_check,)
        Where the test function was sampled.
    test_function : ndarray, shape (n_check,)
        The normalized determinant ``D(t)`` (NaN where not computed).
    terminal : str
        ``"fixed"`` or ``"free"``: which test was run.
    message : str
        The conclusion in words.
    """

    is_local_minimum: bool
    legendre: bool
    conjugate_times: np.ndarray
    min_eig_Huu: float
    times: np.ndarray
    test_function: np.ndarray
    terminal: str
    message: str


def jacobi_test_function(dx: np.ndarray) -> np.ndarray:
    """The normalized determinant ``det(dx) / prod_j ||dx[:, j]||``.

    Parameters
    ----------
    dx : ndarray, shape (N, n, n)

    Returns
    -------
    ndarray, shape (N,)
        In ``[-1, 1]``; 0 where a column vanishes.
    """
    norms = np.prod(np.linalg.norm(dx, axis=1), axis=1)
    det = np.linalg.det(dx)
    with np.errstate(invalid="ignore", divide="ignore"):
        D = np.where(norms > 0, det / np.where(norms > 0, norms, 1.0), 0.0)
    return D


def check_second_order(problem: "OptimalControlProblem", weights, trajectory: Trajectory, *,
                       n_check: int = 2000, det_floor: float = 1e-10,
                       solve_ivp_kwargs: dict | None = None) -> SecondOrderCheck:
    """Test an extremal for the Legendre and Jacobi (no conjugate point) conditions.

    Parameters
    ----------
    problem : OptimalControlProblem
        Without input bounds; ``problem.terminal`` selects the test.
    weights : array_like, shape (k,)
        Cost weights ``c``.
    trajectory : Trajectory
        The extremal, with a costate: its state and costate interpolants give
        ``x(t), p(t)``, its input is Newton's start for ``H_u = 0``.
    n_check : int
        Number of times (equally spaced, ``t0`` excluded for a fixed
        endpoint, ``tf`` excluded for a free one) where ``H_uu`` and ``D``
        are sampled and sign changes of ``D`` are looked for.  Default 2000.
    det_floor : float
        Samples with ``|D| < det_floor`` are ignored when comparing signs.
    solve_ivp_kwargs : dict, optional
        Options of the Jacobi integration on top of
        :data:`DEFAULT_JACOBI_IVP` (DOP853, ``rtol=1e-10, atol=1e-14``).

    Returns
    -------
    SecondOrderCheck

    Raises
    ------
    ValueError
        Bad input (no costate, dimensions or horizon not the problem's).
    ForwardSolveError
        The Jacobi integration failed (``method="second_order"``).

    Notes
    -----
    See the module docstring for the equations and references.  If ``H_uu``
    is singular somewhere the input cannot be eliminated and the Jacobi
    equations are not defined: ``legendre`` is False and no determinant is
    computed.  If ``H_uu`` is invertible but not positive definite the
    determinant is still computed (for plots), but the extremal is not a
    minimum whatever it shows.  The test is inconclusive, and reported as not
    a minimum, if ``|D|`` never exceeds ``det_floor`` (``delta x`` never
    gets full rank: an abnormal or uncontrollable extremal).

    Examples
    --------
    >>> import numpy as np
    >>> from invoc.systems import elastica
    >>> from invoc.forward import integrate_extremal
    >>> problem, c = elastica(), [1, 0.3, 0.5, 0.2, 0.4]
    >>> ext = integrate_extremal(problem, c, np.zeros(3), [1.0, -2.0, 1.5])
    >>> check_second_order(problem, c, ext).is_local_minimum
    True
    """
    c = problem.check_weights(weights)
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"trajectory must be a Trajectory, got {type(trajectory).__name__}")
    trajectory.check_problem(problem)
    if trajectory.costate is None:
        raise ValueError("trajectory must carry a costate (an extremal from "
                         "solve_indirect, integrate_extremal or collocation)")
    check_horizon(problem, trajectory, "trajectory")
    if problem.has_input_bounds:
        raise ValueError("check_second_order assumes an unconstrained input, but the "
                         "problem has input_bounds")
    n_check = check_int(n_check, "n_check", 2)
    det_floor = float(det_floor)
    if not (np.isfinite(det_floor) and 0 <= det_floor < 1):
        raise ValueError(f"det_floor must lie in [0, 1), got {det_floor}")
    opts = dict(DEFAULT_JACOBI_IVP)
    opts.update(check_options(solve_ivp_kwargs, SOLVE_IVP_RESERVED, "solve_ivp_kwargs"))

    n = problem.n_states
    t0, tf = problem.t0, problem.tf
    fixed = problem.terminal == "fixed"
    grid = np.linspace(t0, tf, int(n_check) + 1)
    times = grid[1:] if fixed else grid[:-1]
    nan = np.full(times.shape, np.nan)

    # Legendre: H_uu along the whole extremal, t0 and tf included.
    try:
        el = eliminate_input(problem, c, grid, trajectory.state_at(grid),
                             trajectory.costate_at(grid), trajectory.input_at(grid),
                             require="nonsingular")
    except InputEliminationError as exc:
        return SecondOrderCheck(False, False, np.empty(0), float("nan"), times, nan,
                                problem.terminal,
                                f"the input cannot be eliminated ({exc}); the Jacobi "
                                "equations are not defined")
    min_eig = float(np.min(el.min_eig_Huu))
    legendre = min_eig > 0

    def jacobi(t, z):
        tt = np.array([t])
        A = eliminate_input(problem, c, tt, trajectory.state_at(tt), trajectory.costate_at(tt),
                            trajectory.input_at(tt), jacobian=True, require="nonsingular").A
        return (A[0] @ z.reshape(2 * n, n)).ravel()

    Z0 = np.vstack([np.zeros((n, n)), np.eye(n)]) if fixed else \
        np.vstack([np.eye(n), np.zeros((n, n))])
    span = (t0, tf) if fixed else (tf, t0)
    try:
        sol = solve_ivp(jacobi, span, Z0.ravel(), dense_output=True, **opts)
    except InputEliminationError as exc:
        return SecondOrderCheck(False, False, np.empty(0), min_eig, times, nan,
                                problem.terminal,
                                f"the input cannot be eliminated along the extremal ({exc})")
    if not sol.success:
        raise ForwardSolveError(f"check_second_order: the Jacobi integration failed: "
                                f"{sol.message}", status=str(sol.message),
                                method="second_order")

    def D_at(ts):
        Z = sol.sol(np.atleast_1d(ts)).T.reshape(-1, 2 * n, n)
        return jacobi_test_function(Z[:, :n, :])

    D = D_at(times)
    keep = np.flatnonzero(np.abs(D) > det_floor)
    roots = []
    if keep.size:
        s = np.sign(D[keep])
        for i in np.flatnonzero(s[:-1] != s[1:]):
            a, b = times[keep[i]], times[keep[i + 1]]
            roots.append(brentq(lambda tt: D_at(tt)[0], a, b, xtol=1e-14 * (tf - t0),
                                rtol=4 * np.finfo(float).eps))
    conj = np.sort(np.asarray(roots, dtype=float))
    conclusive = keep.size > 0
    where = "(t0, tf]" if fixed else "[t0, tf)"
    if not legendre:
        msg = (f"the strengthened Legendre condition fails: min eig H_uu = {min_eig:.3e}")
    elif not conclusive:
        msg = (f"inconclusive: |D| never exceeds det_floor = {det_floor:g} (delta x never "
               "gets full rank)")
    elif conj.size:
        first = conj[0] if fixed else conj[-1]
        msg = (f"{conj.size} conjugate point(s) in {where}, the first at t = {first:.10g}: "
               "not a local minimum")
    else:
        msg = f"H_uu > 0 and no conjugate point in {where}: a local minimum"
    return SecondOrderCheck(
        is_local_minimum=bool(legendre and conclusive and conj.size == 0),
        legendre=bool(legendre), conjugate_times=conj, min_eig_Huu=min_eig, times=times,
        test_function=D, terminal=problem.terminal, message=msg)
