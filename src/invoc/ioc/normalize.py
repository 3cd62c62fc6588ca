"""Weights from a reduced quadratic form ``c^T H c``, and what the form leaves undetermined.

The residual method ends with a symmetric positive semidefinite ``H`` (k x k)
whose minimizer ``c = 0`` is trivial: a cost is only defined up to a positive
factor, so one constraint on ``c`` (a *normalization*) is added before
minimizing.  The three offered here:

``"first"``
    ``c[index] = value`` (default ``c[0] = 1``, the dissertation's choice).
    With ``o`` the other indices, ``c_o = -H_oo^+ H_oj value``.
``"unit"``
    ``||c|| = 1``: the eigenvector of the smallest eigenvalue of ``H``, with
    the sign that makes ``sum(c) >= 0``.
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

__all__ = ["NORMALIZATIONS", "NormalizedWeights", "normalize_reduced_form",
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


def _null_directions(Hs_red: np.ndarray, basis: np.ndarray, rtol: float):
    """Eigen-analysis of a reduced (scaled) Hessian ``Z^T Hs Z``; directions ``Z u``."""
    if Hs_red.shape[0] == 0:
        return np.zeros(0), [], np.inf
    mu, U = np.linalg.eigh(0.5 * (Hs_red + Hs_red.T))
    dirs = []
    for i in np.flatnonzero(mu <= rtol):
        v = basis @ U[:, i]
        v = v / np.linalg.norm(v)
        # A direction is defined up to sign: make its largest entry positive.
        if v[np.argmax(np.abs(v))] < 0:
            v = -v
        dirs.append(v)
    smallest = float(mu[0])
    condition = np.inf if smallest <= 0 else 1.0 / smallest
    return mu, dirs, condition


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
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-14, tol_gap_rel=1e-14,
               tol_feas=1e-14)
    if prob.status not in ("optimal", "optimal_inaccurate") or c.value is None:
        from ..errors import IOCSolveError
        raise IOCSolveError(f"the nonnegative-weights QP failed: cvxpy status {prob.status!r}")
    x = np.clip(np.asarray(c.value, float), 0.0, None)
    x /= x.sum()
    # Polish: on the support S the KKT conditions are linear,
    # [2 H_SS 1; 1^T 0] [c_S; mu] = [0; 1].  Keep the polished point only if it
    # is feasible and no better-than-rounding decrease is possible outside S.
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


def normalize_reduced_form(H: np.ndarray, normalization: str = "first", index: int = 0,
                           value: float = 1.0, rtol: float = 1e-8) -> NormalizedWeights:
    """Minimize ``c^T H c`` under a normalization and analyse identifiability.

    Parameters
    ----------
    H : ndarray, shape (k, k)
        Symmetric positive semidefinite reduced form.
    normalization : {"first", "unit", "nonnegative"}
        See the module docstring.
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
    >>> H = np.array([[1.0, -1.0], [-1.0, 1.0]])      # null vector (1, 1)
    >>> normalize_reduced_form(H).weights
    array([1., 1.])
    """
    H = np.asarray(H, dtype=float)
    k = H.shape[0]
    if normalization == "fixed":
        normalization = "first"
    if normalization not in NORMALIZATIONS:
        raise ValueError(f"normalization must be one of {NORMALIZATIONS}, got {normalization!r}")
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < k:
        raise ValueError(f"normalization_index must be an integer in [0, {k}), got {index!r}")
    value = float(value)
    if not np.isfinite(value) or value == 0.0:
        raise ValueError(f"normalization_value must be finite and nonzero, got {value!r}")
    Hsym = 0.5 * (H + H.T)
    lam, V = np.linalg.eigh(Hsym)
    scale = float(lam[-1])
    if not scale > 0.0:
        # Nothing is determined: every direction is free.
        scale = 1.0
    Hs = Hsym / scale

    if normalization == "first":
        j = int(index)
        o = np.array([i for i in range(k) if i != j], dtype=int)
        Hoo = Hs[np.ix_(o, o)]
        basis = np.zeros((k, o.size))
        basis[o, np.arange(o.size)] = 1.0
        mu, dirs, cond = _null_directions(Hoo, basis, rtol)
        c = np.zeros(k)
        c[j] = value
        if o.size:
            mu_, U = np.linalg.eigh(0.5 * (Hoo + Hoo.T))
            keep = mu_ > rtol
            # Truncated pseudo-inverse: the minimum-norm minimizer along the
            # directions the data leave free.
            rhs = -Hs[o, j] * value
            c[o] = U[:, keep] @ ((U[:, keep].T @ rhs) / mu_[keep])
        detail = f"weights[{j}] = {value:g}"
    elif normalization == "unit":
        c = V[:, 0].copy()
        if c.sum() < 0:
            c = -c
        gaps = (lam[1:] - lam[0]) / scale
        dirs = []
        for i in np.flatnonzero(gaps <= rtol):
            v = V[:, i + 1].copy()
            if v[np.argmax(np.abs(v))] < 0:
                v = -v
            dirs.append(v)
        mu = gaps
        cond = np.inf if gaps.size == 0 or gaps[0] <= 0 else 1.0 / gaps[0]
        detail = "||weights|| = 1"
    else:
        c = _nonnegative_qp(Hs)
        free = np.flatnonzero(c > 1e-12)
        # Tangent space of the face: zero on active bounds, zero sum.
        if free.size > 1:
            E = np.zeros((k, free.size))
            E[free, np.arange(free.size)] = 1.0
            ones = np.ones((free.size, 1)) / np.sqrt(free.size)
            Q, _ = np.linalg.qr(np.hstack([ones, np.eye(free.size)]))
            Z = E @ Q[:, 1:free.size]
        else:
            Z = np.zeros((k, 0))
        mu, dirs, cond = _null_directions(Z.T @ Hs @ Z, Z, rtol)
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
