"""The residual IOC method for discrete-time problems.

The discrete analogue of section 2.2.  An observation ``x_0..x_T, u_0..u_{T-1}``
optimal for weights ``c`` under ``x_{k+1} = F(k, x_k, u_k)`` has multipliers
``lambda_1..lambda_T`` of the dynamics with (discrete Pontryagin conditions of
``H_k = c^T phi_k + lambda_{k+1}^T F_k``)

.. math::

    r^u_k = \\phi_{u,k}^T c + F_{u,k}^T \\lambda_{k+1} = 0 \\quad (0 \\le k < T),\\qquad
    r^x_k = \\phi_{x,k}^T c + F_{x,k}^T \\lambda_{k+1} - \\lambda_k = 0 \\quad (1 \\le k < T),

and, for a free final state, the transversality condition
``r^T = \\phi_{T,x}^T c - \\lambda_T = 0`` from the terminal basis (``lambda_0``
is free: ``x_0`` is given).  The method minimizes ``sum ||r||^2`` over ``c``
and every observation's multipliers: a sparse linear least-squares problem,
one block-bidiagonal block per observation sharing ``c``.

Each observation's multipliers are eliminated by a backward sweep of small
QR factorizations (a square-root information form of the discrete Riccati
recursion, appendix B.1): at stage ``k`` the rows gathered so far, in
``(lambda_{k+1}, c)``, are stacked with the stage's rows in
``(lambda_{k+1}, lambda_k, c)``, and the QR factor's first ``n`` rows (the
pivots of ``lambda_{k+1}``) are set aside; the rest carries on in
``(lambda_k, c)``.  What is left at stage 0 is a factor ``R_i`` with
``min_lambda sum ||r||^2 = ||R_i c||^2``; orthogonal transformations only, so
the weights are solved at the condition number of ``R`` (not of ``R^T R``),
in time linear in the horizon and in the number of observations.  The
multipliers follow by forward substitution through the set-aside rows.

The weights minimize ``||R c||^2`` (``R`` the QR factor of the stacked
``R_i``) under the normalization, with the identifiability diagnostics of
the continuous method (:mod:`invoc.ioc.normalize`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import IdentifiabilityWarning, IOCSolveError
from .._validate import check_index, check_normalization_value
from .normalize import NORMALIZATIONS, describe_direction, normalize_reduced_form
from .result import IOCResult
from .residual import IDENTIFIABILITY_RTOL

__all__ = ["fit_discrete_residual", "reduce_discrete", "reduce_discrete_batch", "DiscreteReduction",
           "check_discrete_observations", "check_discrete_arguments"]


def check_discrete_observations(problem, observations) -> list:
    """``observations`` as a non-empty list of DiscreteTrajectory matching ``problem``."""
    from ..discrete import DiscreteTrajectory
    if isinstance(observations, DiscreteTrajectory):
        observations = [observations]
    if not isinstance(observations, Sequence) or isinstance(observations, (str, bytes)):
        raise ValueError("observations must be a DiscreteTrajectory or a list of them")
    if len(observations) == 0:
        raise ValueError("observations is empty")
    for i, obs in enumerate(observations):
        if not isinstance(obs, DiscreteTrajectory):
            raise ValueError(f"observation {i} is a {type(obs).__name__}, not a "
                             "DiscreteTrajectory (a discrete-time problem needs x (T+1, n) "
                             "and u (T, m))")
        obs.check_problem(problem, f"observation {i}")
    return list(observations)


def check_discrete_arguments(problem, observations, normalization_index, normalization_value,
                             transversality, per_observation: bool = True):
    """The arguments both discrete methods take, checked before any work.

    Returns ``(observations, normalization_index, normalization_value,
    transversality)``: the observations as a list, the index and value of the
    fixed weight, and whether ``lambda_T = c^T d phi_T/dx`` is imposed, per
    observation (a list) or, with ``per_observation=False``, for all (a bool;
    a sequence is then refused).
    """
    obs_list = check_discrete_observations(problem, observations)
    M = len(obs_list)
    normalization_index = check_index(normalization_index, "normalization_index",
                                      problem.n_basis)
    value = check_normalization_value(normalization_value)
    if transversality is None:
        trans = [problem.terminal == "free"] * M
    elif isinstance(transversality, (bool, np.bool_)):
        trans = [bool(transversality)] * M
    elif not per_observation:
        raise ValueError(f"transversality must be None or a bool, got {transversality!r}")
    else:
        trans = [bool(t) for t in transversality]
        if len(trans) != M:
            raise ValueError(f"transversality has {len(trans)} entries for {M} observations")
    if any(trans) and problem.terminal == "fixed":
        raise ValueError("transversality cannot be imposed on a fixed final state")
    return obs_list, normalization_index, value, (trans if per_observation else trans[0])


@dataclass
class DiscreteReduction:
    """One observation's reduced form and what recovers its multipliers.

    ``R (r, k)`` with ``min_lambda sum ||r||^2 = ||R c||^2``; ``pivots`` holds
    per stage ``k`` the rows ``(R11, R12, R13)`` with ``R11 lambda_{k+1} +
    R12 lambda_k + R13 c`` minimized to zero.
    """

    R: np.ndarray
    pivots: list
    phix0: np.ndarray
    Fx0: np.ndarray

    def costates(self, c: np.ndarray) -> np.ndarray:
        """Multipliers ``lambda (T+1, n)`` at weights ``c`` (``lambda_0`` by the recursion)."""
        T = len(self.pivots)
        n = self.Fx0.shape[0]
        lam = np.empty((T + 1, n))
        for k in range(T):    # forward substitution: sequential by nature
            R11, R12, R13 = self.pivots[k]
            rhs = R13 @ c + (R12 @ lam[k] if k > 0 else 0.0)
            lam[k + 1] = -np.linalg.solve(R11, rhs)
        lam[0] = self.phix0.T @ c + self.Fx0.T @ lam[1]
        return lam


def reduce_discrete(problem, obs, transversality: bool) -> DiscreteReduction:
    """Eliminate one observation's multipliers (module docstring)."""
    n, k = problem.n_states, problem.n_basis
    T = problem.horizon
    d = problem.eval_derivatives(obs.x, obs.u)
    Fx, Fu, phix, phiu = d["Fx"], d["Fu"], d["phix"], d["phiu"]
    # Rows gathered so far, in the columns (lambda_{k+1}, c).
    if transversality:
        acc = np.hstack([-np.eye(n), d["phiTx"].T])
    else:
        acc = np.zeros((0, n + k))
    scale = max(1.0, float(np.max(np.abs(acc))) if acc.size else 1.0,
                float(np.max(np.abs(Fx))), float(np.max(np.abs(Fu))))
    pivots = [None] * T
    for s in range(T - 1, -1, -1):   # dynamic programming: sequential by nature
        if s > 0:   # columns (lambda_{s+1}, lambda_s, c)
            top = np.hstack([acc[:, :n], np.zeros((acc.shape[0], n)), acc[:, n:]])
            stat = np.hstack([Fu[s].T, np.zeros((Fu.shape[2], n)), phiu[s].T])
            cost = np.hstack([Fx[s].T, -np.eye(n), phix[s].T])
            M = np.vstack([top, stat, cost])
        else:       # lambda_0 is free: no costate row, columns (lambda_1, c)
            M = np.vstack([acc, np.hstack([Fu[0].T, phiu[0].T])])
        if M.shape[0] < n:
            raise np.linalg.LinAlgError(f"stage {s}: fewer residual rows than multipliers")
        R = np.linalg.qr(M, mode="r")
        R11 = R[:n, :n]
        piv = np.abs(np.diag(R11))
        if piv.min() <= 1e-13 * scale * max(1.0, piv.max()):
            raise np.linalg.LinAlgError(
                f"stage {s}: the residual does not determine lambda_{s + 1} (smallest pivot "
                f"{piv.min():.2e})")
        if s > 0:
            pivots[s] = (R11, R[:n, n:2 * n], R[:n, 2 * n:])
        else:
            pivots[s] = (R11, np.zeros((n, n)), R[:n, n:])
        acc = R[n:, n:]
    Rc = acc[:, :] if acc.shape[0] else np.zeros((1, k))
    return DiscreteReduction(R=Rc, pivots=pivots, phix0=phix[0], Fx0=Fx[0])


class _StageFailure(np.linalg.LinAlgError):
    def __init__(self, index: int, message: str):
        super().__init__(message)
        self.index = index


def reduce_discrete_batch(problem, observations, transversality: bool) -> list:
    """:func:`reduce_discrete` for several observations at once.

    The same backward sweep, each stage's QR factorizations batched over the
    observations (one stacked ``numpy.linalg.qr`` per stage instead of one
    per stage and observation); :func:`reduce_discrete` is its slow twin.
    Raises ``np.linalg.LinAlgError`` with ``.index`` the failing observation.
    """
    n, m, k, T = problem.n_states, problem.n_inputs, problem.n_basis, problem.horizon
    B = len(observations)
    ds = [problem.eval_derivatives(o.x, o.u) for o in observations]
    tr = lambda a: np.swapaxes(a, -1, -2)   # noqa: E731
    FxT = tr(np.stack([d["Fx"] for d in ds]))       # (B, T, n, n)
    FuT = tr(np.stack([d["Fu"] for d in ds]))       # (B, T, m, n)
    phixT = tr(np.stack([d["phix"] for d in ds]))   # (B, T, n, k)
    phiuT = tr(np.stack([d["phiu"] for d in ds]))   # (B, T, m, k)
    if transversality:
        acc = np.concatenate([np.broadcast_to(-np.eye(n), (B, n, n)),
                              np.stack([d["phiTx"].T for d in ds])], axis=2)
    else:
        acc = np.zeros((B, 0, n + k))
    scale = np.maximum.reduce([np.ones(B), np.abs(acc).max(axis=(1, 2), initial=0.0),
                               np.abs(FxT).max(axis=(1, 2, 3)), np.abs(FuT).max(axis=(1, 2, 3))])
    P11, P12, P13 = np.empty((B, T, n, n)), np.zeros((B, T, n, n)), np.empty((B, T, n, k))
    minus_eye = np.broadcast_to(-np.eye(n), (B, n, n))
    for s in range(T - 1, -1, -1):   # dynamic programming: sequential along the horizon
        r = acc.shape[1]
        if s > 0:   # columns (lambda_{s+1}, lambda_s, c)
            Ms = np.concatenate([
                np.concatenate([acc[:, :, :n], np.zeros((B, r, n)), acc[:, :, n:]], axis=2),
                np.concatenate([FuT[:, s], np.zeros((B, m, n)), phiuT[:, s]], axis=2),
                np.concatenate([FxT[:, s], minus_eye, phixT[:, s]], axis=2)], axis=1)
        else:       # lambda_0 is free: columns (lambda_1, c)
            Ms = np.concatenate([acc, np.concatenate([FuT[:, 0], phiuT[:, 0]], axis=2)], axis=1)
        if Ms.shape[1] < n:
            raise _StageFailure(0, f"stage {s}: fewer residual rows than multipliers")
        R = np.linalg.qr(Ms, mode="r")
        piv = np.abs(np.diagonal(R[:, :n, :n], axis1=1, axis2=2))
        bad = piv.min(axis=1) <= 1e-13 * scale * np.maximum(1.0, piv.max(axis=1))
        if bad.any():
            i = int(np.argmax(bad))
            raise _StageFailure(i, f"stage {s}: the residual does not determine "
                                   f"lambda_{s + 1} (smallest pivot {piv[i].min():.2e})")
        P11[:, s] = R[:, :n, :n]
        if s > 0:
            P12[:, s] = R[:, :n, n:2 * n]
            P13[:, s] = R[:, :n, 2 * n:]
        else:
            P13[:, s] = R[:, :n, n:]
        acc = R[:, n:, n:]
    out = []
    for i, d in enumerate(ds):
        Rc = acc[i] if acc.shape[1] else np.zeros((1, k))
        pivots = [(P11[i, s], P12[i, s], P13[i, s]) for s in range(T)]
        out.append(DiscreteReduction(R=Rc, pivots=pivots, phix0=d["phix"][0], Fx0=d["Fx"][0]))
    return out


def _costates_batch(reductions, c: np.ndarray) -> np.ndarray:
    """:meth:`DiscreteReduction.costates` of several observations, ``(M, T+1, n)``:
    the forward substitution batched over the observations."""
    P11, P12, P13 = (np.array([[p[j] for p in r.pivots] for r in reductions]) for j in range(3))
    M, T, n = P11.shape[0], P11.shape[1], P11.shape[2]
    lam = np.zeros((M, T + 1, n))
    for s in range(T):    # forward substitution: sequential along the horizon
        rhs = P13[:, s] @ c + np.einsum("bij,bj->bi", P12[:, s], lam[:, s])
        lam[:, s + 1] = -np.linalg.solve(P11[:, s], rhs[..., None])[..., 0]
    phix0 = np.array([r.phix0 for r in reductions])
    Fx0 = np.array([r.Fx0 for r in reductions])
    lam[:, 0] = phix0.transpose(0, 2, 1) @ c + np.einsum("bji,bj->bi", Fx0, lam[:, 1])
    return lam


def fit_discrete_residual(problem, observations, *, normalization: str = "first",
                          normalization_index: int = 0, normalization_value: float = 1.0,
                          transversality=None, costates: bool = True,
                          identifiability_rtol: float = IDENTIFIABILITY_RTOL) -> IOCResult:
    """Learn the weights of a discrete problem from the residual of its necessary conditions.

    Called as ``invoc.fit(problem, observations, method="residual", ...)`` with a
    :class:`~invoc.discrete.DiscreteOptimalControlProblem`.

    Parameters
    ----------
    problem : DiscreteOptimalControlProblem
        Inputs assumed unconstrained along the observations.
    observations : DiscreteTrajectory or list of DiscreteTrajectory
    normalization, normalization_index, normalization_value
        As for the continuous residual method (:mod:`invoc.ioc.normalize`).
    transversality : None, bool or sequence of bool
        Impose ``lambda_T = c^T d phi_T/dx`` (default: when
        ``problem.terminal == "free"``; never for a fixed final state, whose
        ``lambda_T`` is free).
    costates : bool
        Return the multipliers (as DiscreteTrajectory ``costate``).
    identifiability_rtol : float

    Returns
    -------
    IOCResult
        ``weights``, ``residual`` (``|R c|^2``), ``residual_per_observation``,
        ``costates``, ``eigenvalues``, ``condition``, ``unidentified``;
        ``extra`` holds ``H``, ``R`` and ``transversality``.

    Raises
    ------
    ValueError
        Bad input (naming the observation).
    IOCSolveError
        An observation's multipliers are not determined by the residual.

    Warns
    -----
    IdentifiabilityWarning
    """
    from ..discrete import DiscreteTrajectory

    start = time.perf_counter()
    if normalization == "fixed":
        normalization = "first"
    if normalization not in NORMALIZATIONS:
        raise ValueError(f"normalization must be one of {NORMALIZATIONS}, got {normalization!r}")
    obs_list, normalization_index, _, trans = check_discrete_arguments(
        problem, observations, normalization_index, normalization_value, transversality)
    M, k = len(obs_list), problem.n_basis
    reductions = [None] * M
    for flag in (True, False):    # one batch per transversality setting
        idx = [i for i in range(M) if trans[i] == flag]
        if not idx:
            continue
        try:
            batch = reduce_discrete_batch(problem, [obs_list[i] for i in idx], flag)
        except _StageFailure as exc:
            raise IOCSolveError(f"observation {idx[exc.index]}: {exc}") from exc
        for i, red in zip(idx, batch):
            reductions[i] = red
    Ri = [r.R for r in reductions]
    stacked = np.vstack(Ri)
    if not np.all(np.isfinite(stacked)):
        raise IOCSolveError("the reduced form is not finite (non-finite derivatives along "
                            "an observation)")
    R = np.linalg.qr(stacked, mode="r") if stacked.shape[0] > k else stacked
    rtol = float(identifiability_rtol)
    norm = normalize_reduced_form(R, normalization, normalization_index, normalization_value,
                                  rtol)
    c = norm.weights
    per_obs = np.array([float(np.sum((r @ c) ** 2)) for r in Ri])
    message = "weights minimize the residual of the discrete necessary conditions"
    if norm.unidentified:
        combos = "; ".join(describe_direction(v, problem.basis_names) for v in norm.unidentified)
        message = (f"the observations do not determine {len(norm.unidentified)} weight "
                   f"combination(s): {combos}")
        warnings.warn(IdentifiabilityWarning(
            f"discrete residual IOC: {message}. The weights returned are one minimizer among "
            "many (minimum norm along the undetermined directions)."), stacklevel=3)
    costate_trajs = None
    if costates:
        lams = _costates_batch(reductions, c)
        costate_trajs = [DiscreteTrajectory(o.x, o.u, costate=lam, dt=o.dt, t0=o.t0)
                         for o, lam in zip(obs_list, lams)]
    return IOCResult(
        weights=c, method="residual", success=True, message=message,
        normalization=normalization, residual=float(per_obs.sum()),
        residual_per_observation=per_obs, costates=costate_trajs,
        eigenvalues=norm.eigenvalues, condition=norm.condition,
        unidentified=list(norm.unidentified), elapsed=time.perf_counter() - start,
        basis_names=tuple(problem.basis_names),
        options={"normalization": normalization, "normalization_index": int(normalization_index),
                 "normalization_value": float(normalization_value),
                 "transversality": transversality, "costates": bool(costates),
                 "identifiability_rtol": rtol},
        extra={"H": R.T @ R, "R": R, "transversality": trans, "discrete": True,
               "normalization_detail": norm.detail,
               "reduced_eigenvalues": norm.reduced_eigenvalues})
