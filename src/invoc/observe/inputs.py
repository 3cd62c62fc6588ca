"""Inputs that were not observed, recovered from the states and the dynamics.

When only the states are measured, the inputs are often still determined:
the unicycle's ``u = x3dot``, a walking model's accelerations.  At each time
the input is the least-squares solution of the dynamics residual,

.. math::

    u(t) = \\arg\\min_u \\; \\| \\dot x(t) - f(t, x(t), u) \\|^2,

solved here by Gauss-Newton with step halving, all sample times at once (one
vectorized evaluation of ``f`` and ``df/du`` per iteration, batched SVDs for
the steps).  The inputs are determined only where ``df/du (n, m)`` has full
column rank m; where it does not, :func:`recover_inputs` raises instead of
returning an arbitrary minimizer.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InvocError

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["recover_inputs", "InputRecoveryError"]


class InputRecoveryError(InvocError):
    """Gauss-Newton on the dynamics residual did not converge.

    Attributes
    ----------
    status : str
        Why it stopped.
    iterations : int
        Iterations performed.
    worst_sample : int
        Index of the sample time with the largest last step.
    """

    def __init__(self, message: str, *, status: str, iterations: int, worst_sample: int):
        super().__init__(message)
        self.status = status
        self.iterations = iterations
        self.worst_sample = worst_sample


def _svd_solve(J: np.ndarray, r: np.ndarray):
    """Batched least squares ``min ||J d - r||`` via SVD: ``J (N, n, q)``, ``r (N, n)``."""
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    # Zero singular values are reported (rank test) before any step is used;
    # dividing by inf keeps this pass free of warnings.
    coef = np.einsum("nij,ni->nj", U, r) / np.where(s > 0, s, np.inf)
    return np.einsum("nji,nj->ni", Vt, coef), s


def recover_inputs(problem: "OptimalControlProblem", t, x, xdot, *,
                   fixed_inputs: Mapping[int, np.ndarray] | None = None, u_guess=None,
                   tol: float = 1e-12, max_iter: int = 50, rank_tol: float = 1e-8,
                   return_info: bool = False):
    """Least-squares inputs from states and their derivatives.

    Parameters
    ----------
    problem : OptimalControlProblem
        Supplies ``f`` and ``df/du``.
    t : array_like, shape (N,)
        Times.
    x, xdot : array_like, shape (N, n)
        States and their time derivatives (e.g. of a smoothing spline).
    fixed_inputs : mapping int -> array (N,), optional
        Inputs that are known (observed), by zero-based index; only the
        others are solved for.
    u_guess : array_like, shape (N, m), optional
        Starting point for the unknown inputs; default zero.
    tol : float
        Convergence: every sample's step satisfies
        ``||du||_inf <= tol * (1 + ||u||_inf)``.  Default 1e-12.
    max_iter : int
        Gauss-Newton iterations at most.  Default 50.
    rank_tol : float
        ``df/du`` (restricted to the unknown inputs) counts as rank deficient
        at a sample where its smallest singular value is below ``rank_tol``
        times the largest singular value over all samples.  Default 1e-8.
    return_info : bool
        Also return a dict of diagnostics.

    Returns
    -------
    u : ndarray, shape (N, m)
        The inputs (known ones copied from ``fixed_inputs``).
    info : dict, only if ``return_info``
        ``iterations``; ``residual_rms (n,)``: RMS over time of
        ``xdot - f(t, x, u)`` per state; ``residual_max``: its largest
        absolute value; ``min_singular_value``: the smallest singular value
        of ``df/du`` seen at the solution.

    Raises
    ------
    ValueError
        Bad shapes or non-finite values, or ``df/du`` rank deficient at some
        sample (the dynamics do not determine the inputs there); the message
        names the sample and time.
    InputRecoveryError
        Gauss-Newton did not converge within ``max_iter``.

    Notes
    -----
    For dynamics affine in the inputs (``f = a(t, x) + b(t, x) u``) one step
    from any start is exact; the result is then the ordinary least-squares
    solution of ``b u = xdot - a``.  The residual left at the solution
    measures how far the samples are from satisfying the dynamics (noise,
    smoothing, or a wrong model).

    Examples
    --------
    The unicycle's turn rate is the heading's derivative:

    >>> import numpy as np
    >>> from invoc.systems import unicycle
    >>> t = np.linspace(0.0, 10.0, 5)
    >>> x = np.column_stack([np.zeros(5), np.zeros(5), 0.1 * t])
    >>> xdot = np.column_stack([np.cos(0.1 * t), np.sin(0.1 * t), np.full(5, 0.1)])
    >>> recover_inputs(unicycle(), t, x, xdot)[:, 0].round(12)
    array([0.1, 0.1, 0.1, 0.1, 0.1])
    """
    n, m = problem.n_states, problem.n_inputs
    t = np.atleast_1d(np.asarray(t, dtype=float))
    N = t.shape[0]
    x = np.asarray(x, dtype=float)
    xdot = np.asarray(xdot, dtype=float)
    for arg, a in (("x", x), ("xdot", xdot)):
        if a.shape != (N, n):
            raise ValueError(f"{arg} must have shape (N, n) = ({N}, {n}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{arg} has non-finite values")
    fixed = dict(fixed_inputs or {})
    u = np.zeros((N, m))
    for j, col in fixed.items():
        if not (0 <= int(j) < m):
            raise ValueError(f"fixed_inputs has index {j}, but the problem has {m} inputs")
        col = np.asarray(col, dtype=float)
        if col.shape != (N,) or not np.all(np.isfinite(col)):
            raise ValueError(f"fixed_inputs[{j}] must be a finite array of shape ({N},)")
        u[:, int(j)] = col
    free = np.array([j for j in range(m) if j not in fixed], dtype=int)
    if u_guess is not None:
        g = np.asarray(u_guess, dtype=float)
        if g.shape != (N, m) or not np.all(np.isfinite(g)):
            raise ValueError(f"u_guess must be a finite array of shape ({N}, {m})")
        u[:, free] = g[:, free]
    if free.size == 0:
        r = xdot - problem.eval_dynamics(t, x, u)
        info = {"iterations": 0, "residual_rms": np.sqrt(np.mean(r ** 2, axis=0)),
                "residual_max": float(np.max(np.abs(r))), "min_singular_value": np.nan}
        return (u, info) if return_info else u

    r = xdot - problem.eval_dynamics(t, x, u)
    cost = np.sum(r ** 2, axis=1)
    scale = None
    names = problem.input_names
    for it in range(1, max_iter + 1):
        fu = problem.eval_jacobians(t, x, u)["fu"][:, :, free]
        step, s = _svd_solve(fu, r)
        if scale is None:
            scale = float(np.max(s[:, 0])) if s.size else 0.0
            deficient = s[:, -1] <= rank_tol * scale if scale > 0 else np.ones(N, bool)
            if n < free.size:
                deficient[:] = True
            if np.any(deficient):
                i = int(np.argmax(deficient))
                rank = int(np.sum(s[i] > rank_tol * scale)) if scale > 0 else 0
                which = [names[j] for j in free]
                raise ValueError(
                    f"the dynamics do not determine the inputs {which}: df/du has rank "
                    f"{rank} < {free.size} at sample {i} (t={t[i]:.6g})"
                    + (f" and {int(deficient.sum()) - 1} other samples"
                       if deficient.sum() > 1 else "")
                    + "; they cannot be recovered from the states, so observe them")
        # Step halving per sample where the full step does not reduce the residual.
        alpha = np.ones(N)
        active = np.ones(N, bool)
        u_new = u.copy()
        for _ in range(30):
            u_try = u.copy()
            u_try[:, free] += alpha[:, None] * step
            r_try = xdot - problem.eval_dynamics(t, x, u_try)
            c_try = np.sum(r_try ** 2, axis=1)
            ok = active & (c_try <= cost * (1 + 1e-12) + 1e-300)
            u_new[ok] = u_try[ok]
            r[ok] = r_try[ok]
            cost[ok] = c_try[ok]
            active &= ~ok
            if not np.any(active):
                break
            alpha[active] *= 0.5
        taken = np.abs((u_new - u)[:, free]).max(axis=1)
        full = np.abs(step).max(axis=1)
        u = u_new
        small = full <= tol * (1.0 + np.abs(u[:, free]).max(axis=1))
        # A sample whose step was fully rejected cannot be improved along the
        # Gauss-Newton direction: it sits at a (local) least-squares point.
        if np.all(small | (taken == 0)):
            fu_end = problem.eval_jacobians(t, x, u)["fu"][:, :, free]
            s_end = np.linalg.svd(fu_end, compute_uv=False)
            low = s_end[:, -1] <= rank_tol * scale
            if np.any(low):
                i = int(np.argmax(low))
                raise ValueError(
                    f"the dynamics do not determine the inputs {[names[j] for j in free]} "
                    f"at the least-squares solution: df/du is rank deficient at sample {i} "
                    f"(t={t[i]:.6g}); they cannot be recovered from the states there")
            info = {"iterations": it, "residual_rms": np.sqrt(np.mean(r ** 2, axis=0)),
                    "residual_max": float(np.max(np.abs(r))),
                    "min_singular_value": float(s_end[:, -1].min())}
            return (u, info) if return_info else u
    worst = int(np.argmax(full))
    raise InputRecoveryError(
        f"input recovery did not converge in {max_iter} Gauss-Newton iterations; "
        f"largest remaining step {full[worst]:.3g} at sample {worst} (t={t[worst]:.6g})",
        status="max_iter", iterations=max_iter, worst_sample=worst)
