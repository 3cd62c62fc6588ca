"""Direct policy search (section 5.2.4): a PD outer loop fitted to optimal flights.

The policy class is the time-invariant PD law of eq. (5.13) on the point
mass model (5.12): ``a_i = -K_i (q_i - q_goal,i) - K_{i+3} v_i`` for the
three axes and ``psi'' = -K_8 (psi - psi_goal) - K_9 psi'`` for the heading.
Along a full-state trajectory the left-hand sides are known (eq. 5.14): the
accelerations ``v' = f_v(x, u)`` of the model and ``psi''`` by the chain rule
through the Euler rates, so every sample gives equations linear in the
gains, solved by least squares over all samples of all flights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .control import PDPolicy
from .model import NOMINAL, QuadrotorParameters, dynamics

__all__ = ["PolicyFit", "fit_pd_policy", "yaw_rate_and_acceleration"]


def yaw_rate_and_acceleration(x: np.ndarray, u: np.ndarray,
                              params: QuadrotorParameters = NOMINAL):
    """``psi'`` and ``psi''`` along samples ``x (N, 12), u (N, 4)`` (exact, no differencing)."""
    xd = dynamics(x, u, params)
    phi, th, q, r = x[:, 6], x[:, 7], x[:, 10], x[:, 11]
    sf, cf, ct = np.sin(phi), np.cos(phi), np.cos(th)
    g = (sf * q + cf * r) / ct
    gd = ((cf * q - sf * r) / ct * xd[:, 6] + g * np.tan(th) * xd[:, 7]
          + sf / ct * xd[:, 10] + cf / ct * xd[:, 11])
    return g, gd


@dataclass
class PolicyFit:
    """The fitted policy and how well it explains the flights.

    Attributes
    ----------
    policy : PDPolicy
        Gains ``K1..K9`` (``K7`` is not in eq. 5.13 and stays 0).
    r_squared : (4,) ndarray
        Fraction of the variance of ``a_x, a_y, a_z, psi''`` the law explains.
    samples : int
    """

    policy: PDPolicy
    r_squared: np.ndarray
    samples: int


def fit_pd_policy(trajectories, goal, goal_yaw: float = 0.0, *, samples: int = 200,
                  params: QuadrotorParameters = NOMINAL) -> PolicyFit:
    """Gains of eq. (5.13) by least squares on full-state flights (eq. 5.14).

    Parameters
    ----------
    trajectories : list of Trajectory
        Full-state flights (exemplars and reconstructed demonstrations), all to
        the same goal.
    goal : (3,) array_like
    goal_yaw : float
    samples : int
        Equally spaced samples per flight.
    params : QuadrotorParameters
        The model whose accelerations ``f_v(x, u)`` are used.

    Returns
    -------
    PolicyFit
    """
    goal = np.asarray(goal, float).reshape(3)
    if not trajectories:
        raise ValueError("trajectories is empty")
    X, U = [], []
    for i, tr in enumerate(trajectories):
        if tr.n_states != 12 or tr.n_inputs != 4:
            raise ValueError(f"trajectory {i} is not a quadrotor flight (12 states, 4 inputs)")
        t = np.linspace(tr.t0, tr.tf, samples)
        X.append(tr.state_at(t))
        U.append(tr.input_at(t))
    X, U = np.vstack(X), np.vstack(U)
    acc = dynamics(X, U, params)[:, 3:6]
    K = np.zeros(9)
    r2 = np.zeros(4)
    for i in range(3):
        A = np.column_stack([-(X[:, i] - goal[i]), -X[:, 3 + i]])
        K[i], K[3 + i] = np.linalg.lstsq(A, acc[:, i], rcond=None)[0]
        r2[i] = _r2(A @ np.array([K[i], K[3 + i]]), acc[:, i])
    psid, psidd = yaw_rate_and_acceleration(X, U, params)
    A = np.column_stack([-(X[:, 8] - goal_yaw), -psid])
    K[7], K[8] = np.linalg.lstsq(A, psidd, rcond=None)[0]
    r2[3] = _r2(A @ K[7:9], psidd)
    return PolicyFit(PDPolicy(K, goal, goal_yaw), r2, X.shape[0])


def _r2(pred, y):
    ss = np.sum((y - y.mean()) ** 2)
    return float(1 - np.sum((y - pred) ** 2) / ss) if ss > 0 else float("nan")
