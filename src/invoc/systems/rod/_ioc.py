"""The residual method on SE(3): stiffnesses from the necessary conditions of eq. (3.4).

Along an equilibrium the spatial wrench is constant, so the costate is
determined by its initial value ``a = (M0, F)`` and the observed frames:
``f(s) = R^T F`` and ``m(s) = R^T (M0 + F x p)`` solve the Lie-Poisson
equations for the observed ``u`` exactly (the first integrals of eq. 3.4).
What is left of the necessary conditions is stationarity, ``m_i = c_i u_i``:

.. math::

    r(s) = c \\odot u(s) - R(s)^T M_0 + R(s)^T \\hat p(s) F = 0,

linear in ``(c, a)``.  As in section 2.2, the method minimizes
``sum_i integral |r_i|^2 ds`` over the stiffnesses and every observation's
costate: the costates are eliminated exactly (a QR projection per
observation), leaving a 3x3 form ``c^T H c`` that is minimized under the
normalization (default ``c2 = 1``, the bending stiffness) with the
identifiability analysis of :mod:`invoc.ioc.normalize`.  No forward problem
is solved, and no derivative of ``u`` is needed.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from ...errors import IdentifiabilityWarning
from ...ioc.normalize import describe_direction, normalize_reduced_form
from ...ioc.result import IOCResult
from ._observe import RodMarkers, RodObservation
from ._se3 import hat3

__all__ = ["fit_residual", "residual_blocks", "costate_for", "as_observations"]


def as_observations(observations, kinds=(RodObservation,), method="residual") -> list:
    """The observations as a non-empty list of rod observations, checked."""
    if isinstance(observations, (RodObservation, RodMarkers)):
        observations = [observations]
    try:
        obs = list(observations)
    except TypeError:
        raise ValueError("observations must be a rod observation or a list of them") from None
    if not obs:
        raise ValueError("observations is empty")
    for i, o in enumerate(obs):
        if isinstance(o, RodMarkers) and RodMarkers not in kinds:
            raise ValueError(
                f"observation {i} is sparse markers: the {method} method needs frames along "
                "the whole rod; reconstruct them first (invoc.systems.rod.reconstruct) or "
                "use method='eiv', which fits the markers directly")
        if not isinstance(o, kinds):
            raise ValueError(f"observation {i} is a {type(o).__name__}, not a rod observation "
                             "(invoc.systems.rod.observation or markers)")
    return obs


def residual_blocks(obs: RodObservation) -> tuple[np.ndarray, np.ndarray]:
    """Weighted residual matrices ``(A_c (3N, 3), A_a (3N, 6))``: ``r = A_c c + A_a a``.

    Rows are scaled by the square roots of trapezoid weights, so
    ``|A_c c + A_a a|^2`` approximates ``integral |r|^2 ds``.
    """
    s, R, p, u = obs.s, obs.R, obs.p, obs.u
    N = s.size
    h = np.diff(s)
    w = np.zeros(N)
    w[:-1] += h / 2
    w[1:] += h / 2
    sw = np.sqrt(w)[:, None, None]
    Ac = np.zeros((N, 3, 3))
    Ac[:, [0, 1, 2], [0, 1, 2]] = u
    RT = np.transpose(R, (0, 2, 1))
    Aa = np.concatenate([-RT, RT @ hat3(p)], axis=2)
    return (sw * Ac).reshape(3 * N, 3), (sw * Aa).reshape(3 * N, 6)


def costate_for(obs: RodObservation, c) -> np.ndarray:
    """The initial costate ``a`` that best explains ``obs`` for stiffnesses ``c``."""
    Ac, Aa = residual_blocks(obs)
    return np.linalg.lstsq(Aa, -Ac @ np.asarray(c, float), rcond=None)[0]


def fit_residual(problem, observations, *, normalization: str = "first",
                 normalization_index: int = 1, normalization_value: float = 1.0,
                 identifiability_rtol: float = 1e-10) -> IOCResult:
    """Learn the rod's stiffnesses by the residual method (section 2.2 on SE(3)).

    Called as ``invoc.fit(rod.problem(), observations, method="residual")``.

    Parameters
    ----------
    problem : RodProblem
    observations : RodObservation or list of RodObservation
        Frames along the rod (:func:`invoc.systems.rod.observation`); each has
        its own end placement and costate.
    normalization : {"first", "unit", "nonnegative"}
        As :func:`invoc.ioc.residual.fit_residual`; ``"first"`` fixes
        ``c[normalization_index] = normalization_value``.
    normalization_index : int
        Default 1: the bending stiffness ``c2 = 1`` (eq. 3.8's normalization).
    normalization_value : float
    identifiability_rtol : float

    Returns
    -------
    IOCResult
        ``weights (3,)``, ``residual`` (``c^T H c``), ``eigenvalues``,
        ``condition``, ``unidentified``; ``extra["initial_costates"]`` the
        estimated ``a_i = mu_i(0)`` per observation, ``extra["H"]``.
    """
    start = time.perf_counter()
    obs = as_observations(observations)
    k = 3
    if isinstance(normalization_index, bool) or normalization_index not in range(k):
        raise ValueError(f"normalization_index must be 0, 1 or 2, got {normalization_index!r}")
    factors, blocks = [], []
    for i, o in enumerate(obs):
        Ac, Aa = residual_blocks(o)
        Q, _ = np.linalg.qr(Aa)
        Pc = Ac - Q @ (Q.T @ Ac)
        factors.append(np.linalg.qr(Pc, mode="r"))
        blocks.append((Ac, Aa))
    Rstack = np.vstack(factors)
    Rf = np.linalg.qr(Rstack, mode="r") if len(factors) > 1 else factors[0]
    norm = normalize_reduced_form(Rf, normalization, int(normalization_index),
                                  float(normalization_value), float(identifiability_rtol))
    c = norm.weights
    per_obs = np.array([float(np.sum((F @ c) ** 2)) for F in factors])
    a = [np.linalg.lstsq(Aa, -Ac @ c, rcond=None)[0] for Ac, Aa in blocks]
    message = "stiffnesses minimize the residual of the necessary conditions (eq. 3.4)"
    if norm.unidentified:
        combos = "; ".join(describe_direction(v, RodProblemNames) for v in norm.unidentified)
        message = f"the observations do not determine: {combos}"
        warnings.warn(IdentifiabilityWarning(f"rod residual IOC: {message} (a rod bent in "
                                             "one plane only, or never twisted, "
                                             "determines no stiffness of the others)"),
                      stacklevel=3)
    return IOCResult(
        weights=c, method="residual", success=True, message=message,
        normalization=normalization if normalization != "first" else
        f"c[{normalization_index}] = {normalization_value:g}",
        residual=float(per_obs.sum()), residual_per_observation=per_obs,
        eigenvalues=norm.eigenvalues, condition=norm.condition,
        unidentified=list(norm.unidentified), n_forward_solves=0,
        elapsed=time.perf_counter() - start, basis_names=RodProblemNames,
        options={"normalization": normalization, "normalization_index": normalization_index,
                 "normalization_value": normalization_value},
        extra={"initial_costates": a, "H": Rf.T @ Rf})


RodProblemNames = ("u1^2", "u2^2", "u3^2")
