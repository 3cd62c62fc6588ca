"""Covariance of estimated weights from the curvature of a constrained least-squares misfit.

The errors-in-variables estimate solves

.. math::

    \\min_w \\tfrac12 \\|r(w)\\|^2 \\quad \\text{s.t.} \\quad g(w) = 0,\\; w_F = \\text{fixed}

with ``r`` the data misfit normalized by the noise levels (unit variance per
entry) and ``g`` the necessary conditions of optimality.  Linearizing ``r``
and ``g`` at the solution ``w*`` (Gauss-Newton: the curvature of ``g``
weighted by its multipliers, which are of the order of the residuals, is
dropped), a perturbation ``e`` of the data moves the solution by
``dw = -N (N^T J^T J N)^{-1} N^T J^T e`` where ``N`` spans the null space of
the constraint Jacobian ``[G; E_F]``.  With ``Cov(e) = I`` the covariance of
``w`` is ``N (N^T J^T J N)^{-1} N^T``, which is also the leading block of the
inverse of the KKT matrix

.. math::

    K = \\begin{bmatrix} J^T J & A^T \\\\ A & 0 \\end{bmatrix},\\qquad
    A = \\begin{bmatrix} G \\\\ E_F \\end{bmatrix}.

Only the rows of the wanted variables (the weights) are needed, so ``K`` is
factorized once (sparse LU) and solved for that many right-hand sides.  The
fixed (normalization) weight gets variance 0.

References
----------
G. A. F. Seber, C. J. Wild, *Nonlinear Regression*, Wiley 1989, sections 2.1
and 3.4 (asymptotic covariance of constrained least squares).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

__all__ = ["WeightCovariance", "constrained_least_squares_covariance", "sparse_jacobian"]


@dataclass
class WeightCovariance:
    """Covariance of the wanted variables and how it was obtained.

    Attributes
    ----------
    covariance : ndarray, shape (k, k)
        NaN where the linearized problem does not determine the variables.
    standard_errors : ndarray, shape (k,)
        Square roots of the diagonal (0 for fixed variables, NaN where
        undetermined).
    message : str
        Empty when the computation succeeded, otherwise why it is NaN.
    """

    covariance: np.ndarray
    standard_errors: np.ndarray
    message: str = ""


def sparse_jacobian(expr, w, w_value: np.ndarray) -> sp.csc_matrix:
    """The Jacobian of a CasADi expression ``expr(w)`` at ``w_value``, as SciPy sparse."""
    fn = ca.Function("misfit_jacobian", [w], [ca.jacobian(expr, w)])
    try:
        fn = fn.expand()
    except RuntimeError:     # not expandable (contains MX-only nodes): keep MX
        pass
    J = fn(ca.DM(w_value))
    rows, cols = J.sparsity().get_triplet()
    return sp.csc_matrix((np.asarray(J.nonzeros(), float), (rows, cols)), shape=J.shape)


def constrained_least_squares_covariance(J: sp.spmatrix, G: sp.spmatrix, fixed, wanted,
                                         *, rcond: float = 1e-6) -> WeightCovariance:
    """Gauss-Newton covariance of ``w[wanted]`` for ``min |r|^2 s.t. g = 0, w[fixed] fixed``.

    Parameters
    ----------
    J : sparse matrix, shape (R, W)
        Jacobian of the normalized residuals (unit noise variance per entry).
    G : sparse matrix, shape (ng, W)
        Jacobian of the equality constraints.
    fixed : sequence of int
        Variables held fixed by their bounds (normalization, active bounds).
    wanted : sequence of int
        Variables whose covariance is returned (k of them).
    rcond : float
        A solution whose KKT residual exceeds ``rcond`` relative to the
        right-hand side marks a singular (undetermined) problem.

    Returns
    -------
    WeightCovariance
    """
    J = sp.csc_matrix(J)
    G = sp.csc_matrix(G)
    W = J.shape[1]
    fixed = np.asarray(list(fixed), dtype=int)
    wanted = np.asarray(list(wanted), dtype=int)
    k = wanted.size
    E = sp.csc_matrix((np.ones(fixed.size), (np.arange(fixed.size), fixed)),
                      shape=(fixed.size, W))
    A = sp.vstack([G, E]).tocsc()
    JTJ = (J.T @ J).tocsc()
    # Scale rows and columns to unit diagonal where possible: the blocks of
    # K differ by many orders of magnitude (1/sigma^2 against O(1) constraints).
    K = sp.bmat([[JTJ, A.T], [A, None]]).tocsc()
    d = np.sqrt(np.abs(K.diagonal()))
    row_norm = np.sqrt(np.asarray(K.multiply(K).sum(axis=1)).ravel())
    d = np.where(d > 0, d, row_norm)
    d = np.where(d > 0, d, 1.0)
    Dinv = sp.diags(1.0 / d)
    Ks = (Dinv @ K @ Dinv).tocsc()
    B = np.zeros((K.shape[0], k))
    B[wanted, np.arange(k)] = 1.0
    nan = WeightCovariance(np.full((k, k), np.nan), np.full(k, np.nan))
    try:
        lu = splu(Ks)
        Xs = lu.solve(B / d[:, None])
    except RuntimeError as exc:      # SuperLU: "Factor is exactly singular"
        nan.message = f"the linearized problem does not determine the estimate: {exc}"
        return nan
    X = Xs / d[:, None]
    if not np.all(np.isfinite(X)) or np.linalg.norm(K @ X - B) > rcond * np.linalg.norm(B):
        nan.message = "the linearized problem does not determine the estimate (singular KKT)"
        return nan
    cov = X[wanted, :]
    cov = 0.5 * (cov + cov.T)
    var = np.diag(cov).copy()
    fixed_set = set(fixed.tolist())
    for j, idx in enumerate(wanted):
        if idx in fixed_set:
            var[j] = 0.0
            cov[j, :] = cov[:, j] = 0.0
    if np.any(var < -1e-12 * max(1.0, np.abs(var).max())):
        nan.message = "the Gauss-Newton covariance is not positive semidefinite"
        return nan
    return WeightCovariance(cov, np.sqrt(np.maximum(var, 0.0)))


def weight_covariance(w, residuals, constraints, w_value: np.ndarray, fixed, k: int
                      ) -> WeightCovariance:
    """Covariance of the first ``k`` entries of ``w`` (the weights) at a solution.

    ``residuals`` and ``constraints`` are CasADi expressions in the decision
    vector ``w``: the normalized misfit (unit noise variance per entry) and
    the equality constraints ``g(w) = 0``; ``fixed`` lists the entries held
    by their bounds.  See :func:`constrained_least_squares_covariance`.
    """
    try:
        J = sparse_jacobian(residuals, w, w_value)
        G = sparse_jacobian(constraints, w, w_value)
    except RuntimeError as exc:
        return WeightCovariance(np.full((k, k), np.nan), np.full(k, np.nan),
                                f"the Jacobians could not be evaluated: {exc}")
    return constrained_least_squares_covariance(J, G, fixed, range(k))
