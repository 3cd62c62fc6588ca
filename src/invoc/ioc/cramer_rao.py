"""The Cramer-Rao bound of sampled extremals, by shooting.

How precisely can samples of an optimal trajectory determine the weights?
An extremal is the solution of Pontryagin's state-costate ODE ``z = (x,
p)``, ``zdot = F(z, theta)`` (the input eliminated by ``H_u = 0``) from an
unknown ``z(t0)``, with ``theta`` the weights not fixed by the
normalization; it meets end conditions ``g(z(tf), theta) = 0``
(transversality, ``H(tf) = 0`` for a free final time).  The samples are
``y_s = C z(t_s) + e_s``, ``e_s ~ N(0, diag(sigma^2))``.  The Fisher
information of ``(theta, z(t0))`` is ``J^T Sigma^-1 J`` with ``J`` the
samples' sensitivities (CVODES forward sensitivities through CasADi), and
the bound under the end conditions is ``U (U^T I U)^-1 U^T`` with ``U`` a
basis of the null space of their Jacobian.  Every unbiased estimator from
these samples, errors-in-variables IOC included, has at least this
covariance; it is computed here independently of any estimator (the
errors-in-variables method's own standard errors come from its collocation
NLP, :mod:`invoc.ioc._uncertainty`).

Independent observations add their information on ``theta``: ``M`` walks
like one have a bound ``1 / sqrt(M)`` times one walk's
(:func:`pooled_covariance`).

References
----------
P. Stoica, B. C. Ng, "On the Cramer-Rao bound under parametric
constraints", IEEE Signal Processing Letters 5(7), 1998.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

__all__ = ["shooting_bound", "pooled_covariance"]


def shooting_bound(rhs: Callable, ends: Callable, n_z: int, n_theta: int, theta, z0, t,
                   observed: Sequence[int], sigma):
    """Cramer-Rao covariance of ``theta`` from samples of an extremal.

    Parameters
    ----------
    rhs, ends : callables ``(z: SX (n_z,), theta: SX (n_theta,)) -> SX``
        The state-costate ODE's right-hand side and the end conditions at
        ``t[-1]``.
    n_z, n_theta : int
    theta : array_like (n_theta,)
        The free weights at which the bound is taken.
    z0 : array_like (n_z,)
        State and costate of the extremal at ``t[0]``.
    t : array_like (S,)
        Sample times, increasing; the first is the extremal's start.
    observed : sequence of int
        Indices into ``z`` of the measured channels.
    sigma : array_like (len(observed),)
        Their noise standard deviations.

    Returns
    -------
    covariance : ndarray (n_theta, n_theta)
    nominal : ndarray (S, len(observed))
        The noise-free samples of the extremal shot from ``z0`` (compare with
        the trajectory the bound is meant for).
    """
    t = np.asarray(t, float)
    z = ca.SX.sym("z", n_z)
    th = ca.SX.sym("th", n_theta)
    F = ca.integrator("F", "cvodes", {"x": z, "p": th, "ode": rhs(z, th)}, float(t[0]),
                      [float(v) for v in t[1:]], {"abstol": 1e-12, "reltol": 1e-12})
    G = ca.Function("g", [z, th], [ends(z, th)])
    z0s, ths = ca.MX.sym("z0", n_z), ca.MX.sym("th", n_theta)
    path = ca.horzcat(z0s, F(x0=z0s, p=ths)["xf"])            # (n_z, S)
    y = ca.vec(path[list(observed), :])
    g = G(path[:, -1], ths)
    params = ca.vertcat(ths, z0s)
    fun = ca.Function("sens", [ths, z0s], [y, ca.jacobian(y, params), ca.jacobian(g, params)])
    y0, Jy, Jg = (np.asarray(v) for v in fun(np.asarray(theta, float), np.asarray(z0, float)))
    Jw = Jy / np.tile(np.asarray(sigma, float), len(t))[:, None]
    info = Jw.T @ Jw
    if Jg.size:
        _, _, Vt = np.linalg.svd(Jg)
        U = Vt[Jg.shape[0]:].T                                 # null space of the end conditions
    else:
        U = np.eye(info.shape[0])
    cov = U @ np.linalg.solve(U.T @ info @ U, U.T)
    return cov[:n_theta, :n_theta], y0.reshape(len(t), len(observed))


def pooled_covariance(covariances) -> np.ndarray:
    """The bound of independent observations together: ``(sum_i C_i^-1)^-1``."""
    return np.linalg.inv(sum(np.linalg.inv(np.asarray(c, float)) for c in covariances))
