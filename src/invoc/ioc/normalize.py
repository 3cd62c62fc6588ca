"""Weights from a reduced quadratic form ``c^T H c``, and what the form leaves undetermined.

The form is passed as a factor ``R`` with ``H = R^T R`` (``c^T H c =
|R c|^2``).

The residual method ends with a symmetric positive semidefinite ``H`` (k x k)
whose minimizer ``c = 0`` is trivial: a cost is only defined up to a positive
factor, so one constraint on ``c`` (a *normalization*) is added before
minimizing.  The three offered here:

``"first"``
    ``c[index] = value`` (default ``c[0] = 1``, the dissertation's choice):
    with ``o`` the other indices, ``c_o`` is the least-squares solution of
    ``R_o c_o = -R_j value`` (that is, ``c_o = -H_oo^{-1} H_oj value``).
``"unit"``
    ``||c|| = 1``: the eigenvector of the smallest eigenvalue of ``H`` (the
    last right singular vector of ``R``), with the sign that makes
    ``sum(c) >= 0``.
``"nonnegative"``
    ``c >= 0`` and ``sum(c) = 1``: a k-variable convex QP (cvxpy with
    Clarabel), polished by solving the KKT system on the support exactly.

Identifiability.  Whatever the normalization, the weights are determined
when the Hessian of ``c^T H c`` restricted to the normalization's tangent
space (``H_oo``; the eigenvalue gaps ``lambda_i - lambda_1``; the reduced
Hessian on the free face of the simplex) is nonsingular.  Its eigenvalues
below ``rtol * lambda_max(H)`` give the *unidentified* directions: weight
combinations that can change without changing the residual beyond
``rtol`` relative.  ``condition`` is ``lambda_max(H)`` over the smallest of
those eigenvalues.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import check_index, check_normalization_value

__all__ = ["NORMALIZATIONS", "NormalizedWeights", "normalize_reduced_form", "factor_of",
           "describe_direction"]

NORMALIZATIONS = ("first", "unit", "nonnegative")


@dataclass
class NormalizedWeights:
    """Weights minimizing ``c^T H c`` under a normalization, with diagnostics.

    Attributes
    ----------
    weights : ndarray, shape (k,)
    normalization : str
    detail : str
        The constraint in words, e.g. ``"weights[0] = 1"``.
    eigenvalues : ndarray, shape (k,)
        Eigenvalues of ``H``, ascending.
    reduced_eigenvalues : ndarray
        Eigenvalues of the Hessian on the normalization's tangent space.
    condition : float
        ``lambda_max(H) / min(reduced_eigenvalues)`` (inf when singular).
    unidentified : list of ndarray, shape (k,)
        Unit directions the form does not determine.
    """

    weights: np.ndarray
    normalization: str
    detail: str
    eigenvalues: np.ndarray
    reduced_eigenvalues: np.ndarray
    condition: float
    unidentified: list = field(default_factory=list)


def factor_of(H: np.ndarray) -> np.ndarray:
    """A square factor ``R`` with ``R^T R = H`` for symmetric PSD ``H``.

    From the eigen-decomposition, rounding-level negative eigenvalues clipped
    to zero.
    """
    lam, V = np.linalg.eigh(0.5 * (H + H.T))
    return np.sqrt(np.clip(lam, 0.0, None))[:, None] * V.T


def _oriented(v: np.ndarray) -> np.ndarray:
    v = v / np.linalg.norm(v)
    # A direction is defined up to sign: make its largest entry positive.
    return -v if v[np.argmax(np.abs(v))] < 0 else v


def _reduced(RZ: np.ndarray, Z: np.ndarray, scale: float, rtol: float):
    """Singular values of ``R Z`` (the Hessian on the span of ``Z``, squared).

    Returns the reduced eigenvalues (ascending, scaled by ``1/scale``), the
    unidentified directions ``Z v`` and the condition figure.
    """
    if Z.shape[1] == 0:
        return np.zeros(0), [], 1.0
    _, sv, Vt = np.linalg.svd(RZ, full_matrices=True)
    sv = np.concatenate([sv, np.zeros(Z.shape[1] - sv.size)])
    order = np.argsort(sv)
    mu = sv[order] ** 2 / scale
    dirs = [_oriented(Z @ Vt[i]) for i in order[mu <= rtol]]
    cond = np.inf if mu[0] <= 0 else 1.0 / mu[0]
    return mu, dirs, cond


def _nonnegative_qp(Hs: np.ndarray) -> np.ndarray:
    """``min c^T Hs c`` s.t. ``c >= 0``, ``sum(c) = 1``, polished on the support."""
    import cvxpy as cp

    k = Hs.shape[0]
    # Clip tiny negative eigenvalues from rounding so the form is PSD for cvxpy.
    lam, V = np.linalg.eigh(0.5 * (Hs + Hs.T))
    Hpsd = (V * np.clip(lam, 0.0, None)) @ V.T
    c = cp.Variable(k)
    prob = cp.Problem(cp.Minimize(cp.quad_form(c, cp.psd_wrap(Hpsd))),
                      [c >= 0, cp.sum(c) == 1])
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-14, tol_gap_rel=1e-14, tol_feas=1e-14)
    if prob.status not in ("optimal", "optimal_inaccurate") or c.value is None:
        from ..errors import IOCSolveError
        raise IOCSolveError(f"the nonnegative-weights QP failed: cvxpy status {prob.status!r}")
    x = np.clip(np.asarray(c.value, float), 0.0, None)
    x /= x.sum()
    # Polish: on the support S the KKT conditions are linear,
    # [2 H_SS 1; 1^T 0] [c_S; mu] = [0; 1].  Keep the polished point only if it
    # is feasible and not worse than the interior-point solution.
    S = np.flatnonzero(x > 1e-9 * x.max())
    KKT = np.zeros((S.size + 1, S.size + 1))
    KKT[:-1, :-1] = 2.0 * Hpsd[np.ix_(S, S)]
    KKT[:-1, -1] = 1.0
    KKT[-1, :-1] = 1.0
    rhs = np.zeros(S.size + 1)
    rhs[-1] = 1.0
    sol = np.linalg.lstsq(KKT, rhs, rcond=None)[0]
    y = np.zeros(k)
    y[S] = sol[:-1]
    if np.all(y >= 0) and abs(y.sum() - 1.0) < 1e-12 and y @ Hpsd @ y <= x @ Hpsd @ x + 1e-15:
        return y
    return x


def normalize_reduced_form(R: np.ndarray, normalization: str = "first", index: int = 0,
                           value: float = 1.0, rtol: float = 1e-10) -> NormalizedWeights:
    """Minimize ``c^T H c = |R c|^2`` under a normalization and analyse identifiability.

    Parameters
    ----------
    R : ndarray, shape (r, k)
        A factor of the reduced form, ``H = R^T R`` (any number of rows; see
        :func:`factor_of` to get one from ``H``).  Working on the factor
        solves for the weights at the condition number of ``R`` rather than
        of ``H``, its square.
    normalization : {"first", "unit", "nonnegative"}
        See the module docstring (``"fixed"`` is accepted for ``"first"``).
    index : int
        The fixed weight of ``"first"``.
    value : float
        Its value (nonzero).
    rtol : float
        Eigenvalues of the reduced Hessian below ``rtol * lambda_max(H)`` mark
        unidentified directions.

    Returns
    -------
    NormalizedWeights

    Raises
    ------
    ValueError
        Unknown normalization, index out of range, zero or non-finite value.

    Examples
    --------
    >>> R = np.array([[1.0, -1.0]])      # H = R^T R has the null vector (1, 1)
    >>> normalize_reduced_form(R).weights
    array([1., 1.])
    """
    R = np.atleast_2d(np.asarray(R, dtype=float))
    k = R.shape[1]
    if normalization == "fixed":
        normalization = "first"
    if normalization not in NORMALIZATIONS:
        raise ValueError(f"normalization must be one of {NORMALIZATIONS}, got {normalization!r}")
    index = check_index(index, "normalization_index", k)
    value = check_normalization_value(value)
    if not np.all(np.isfinite(R)):
        raise ValueError("the reduced form is not finite")
    _, sv, Vt = np.linalg.svd(R, full_matrices=True)
    sv = np.concatenate([sv, np.zeros(k - sv.size)])
    order = np.argsort(sv)
    lam = sv[order] ** 2
    V = Vt[order].T                                   # eigenvectors of H, ascending
    scale = float(lam[-1]) if lam[-1] > 0 else 1.0    # all zero: nothing determined

    if normalization == "first":
        j = int(index)
        o = np.array([i for i in range(k) if i != j], dtype=int)
        Z = np.zeros((k, o.size))
        Z[o, np.arange(o.size)] = 1.0
        mu, dirs, cond = _reduced(R[:, o], Z, scale, rtol)
        c = np.zeros(k)
        c[j] = value
        if o.size:
            U, so, Vo = np.linalg.svd(R[:, o], full_matrices=False)
            keep = so ** 2 > rtol * scale
            # Truncated least squares: the minimum-norm minimizer along the
            # directions the data leave free.
            rhs = -R[:, j] * value
            c[o] = Vo[keep].T @ ((U[:, keep].T @ rhs) / so[keep])
        detail = f"weights[{j}] = {value:g}"
    elif normalization == "unit":
        c = V[:, 0].copy()
        if c.sum() < 0:
            c = -c
        mu = (lam[1:] - lam[0]) / scale
        dirs = [_oriented(V[:, i + 1]) for i in np.flatnonzero(mu <= rtol)]
        cond = np.inf if mu.size == 0 or mu[0] <= 0 else 1.0 / mu[0]
        detail = "||weights|| = 1"
    else:
        c = _nonnegative_qp((R.T @ R) / scale)
        free = np.flatnonzero(c > 1e-12)
        # Tangent space of the face: zero on the active bounds, zero sum.
        if free.size > 1:
            E = np.zeros((k, free.size))
            E[free, np.arange(free.size)] = 1.0
            ones = np.ones((free.size, 1)) / np.sqrt(free.size)
            Q, _ = np.linalg.qr(np.hstack([ones, np.eye(free.size)]))
            Z = E @ Q[:, 1:free.size]
        else:
            Z = np.zeros((k, 0))
        mu, dirs, cond = _reduced(R @ Z, Z, scale, rtol)
        detail = "weights >= 0, sum(weights) = 1"
    return NormalizedWeights(weights=c, normalization=normalization, detail=detail,
                             eigenvalues=lam, reduced_eigenvalues=mu * scale,
                             condition=float(cond), unidentified=dirs)


def describe_direction(direction: np.ndarray, names, tol: float = 1e-3) -> str:
    """A weight direction in words, e.g. ``"0.707*c[1] (x2^2) - 0.707*c[3] (u1^2)"``."""
    terms = []
    for i in np.flatnonzero(np.abs(direction) > tol * np.abs(direction).max()):
        a = direction[i]
        sign = "-" if a < 0 else "+"
        terms.append((sign, f"{abs(a):.3g}*c[{i}] ({names[i]})"))
    if not terms:
        return "0"
    text = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    for sign, term in terms[1:]:
        text += f" {sign} {term}"
    return text
