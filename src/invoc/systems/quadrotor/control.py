"""The hierarchical controller of appendix A.1.

Outer loop (A.11-A.17), at 50-100 Hz: a position controller gives desired
world-frame accelerations ``a`` (an LQR on the double integrator ``x'' = a``
per axis, eqs. A.11-A.12, or the learned PD policy of eq. 5.13), mapped to
attitude set points and thrust by the hover linearization of eq. (A.14):

.. math::

    \\phi^* = (-\\sin\\psi\\, a_x + \\cos\\psi\\, a_y) / g, \\qquad
    \\theta^* = (-\\cos\\psi\\, a_x - \\sin\\psi\\, a_y) / g, \\qquad
    u_4 = m (g - a_z) / (\\cos\\phi \\cos\\theta).

(Eq. A.15 prints the matrix with its rows exchanged and a sign lost; the
expressions above are the inverse of the linearized A.14 in the frame of
:mod:`.model`: accelerating along ``+x`` needs ``theta < 0``.  The thrust
divides by the tilt, the usual extension of A.16-A.17's ``m g - m a_z`` that
keeps altitude during aggressive manoeuvres.)  Set points are clipped to a
tilt limit.

Inner loop (A.18-A.20), at 1 kHz: three independent LQRs on
``J_i eta_i'' = u_i`` (roll, pitch, yaw) around hover, with optional rate
set points; mixing to rotor speeds ``sigma = sqrt(W^{-1} u)`` (A.21).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_are

from .model import NOMINAL, QuadrotorParameters, mixing_matrix

__all__ = ["lqr_gain", "double_integrator_gains", "PositionLQR", "PDPolicy",
           "OpenLoopAttitude", "HierarchicalController", "attitude_setpoints"]


def lqr_gain(A, B, Q, R) -> np.ndarray:
    """Continuous-time LQR gain ``K = R^{-1} B^T P`` (``u = -K x``)."""
    A, B, Q, R = (np.atleast_2d(np.asarray(v, float)) for v in (A, B, Q, R))
    P = solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


def double_integrator_gains(q_position: float, q_rate: float, r: float,
                            b: float = 1.0) -> np.ndarray:
    """LQR gains ``(k_p, k_d)`` of ``x'' = b u`` with ``Q = diag(q_position, q_rate)``, ``R = r``."""
    return lqr_gain([[0, 1], [0, 0]], [[0], [b]], np.diag([q_position, q_rate]), [[r]])[0]


class PositionLQR:
    """Outer-loop LQR (A.11) tracking a reference, with feedforward acceleration.

    Parameters
    ----------
    reference : callable or (3,) array_like
        ``reference(t) -> (position (3,), velocity (3,), acceleration (3,), yaw)``,
        or a goal position (hover there, yaw 0).
    Q_horizontal, Q_vertical : (2,) weights on (position, velocity) error
    R : float
        Weight on the acceleration.
    integral_gains : (3,) float
        Integral action on the position error, 1/s^3 (default on altitude
        only: a model with the wrong mass or rotor constant otherwise hovers
        too low).  The integrator restarts when time goes backwards (a new
        flight).
    goal_yaw : float
        Heading when ``reference`` is a goal.

    Notes
    -----
    Default weights give ``k_p = 4 /s^2, k_d = 3.5 /s`` horizontally (damping
    0.87, 2 rad/s), ``k_p = 6, k_d = 4`` vertically.
    """

    def __init__(self, reference, *, Q_horizontal=(16.0, 4.0), Q_vertical=(36.0, 4.0),
                 R: float = 1.0, integral_gains=(0.0, 0.0, 3.0), goal_yaw: float = 0.0):
        kh = double_integrator_gains(*Q_horizontal, R)
        kv = double_integrator_gains(*Q_vertical, R)
        #: The 3 x 6 gain of eq. (A.11): ``a = a_ref - K [q - q_ref; v - v_ref]``.
        self.K = np.zeros((3, 6))
        for i, k in zip(range(3), (kh, kh, kv)):
            self.K[i, i], self.K[i, 3 + i] = k
        if callable(reference):
            self.reference = reference
        else:
            goal = np.asarray(reference, float).reshape(3)
            zero = np.zeros(3)
            self.reference = lambda t: (goal, zero, zero, goal_yaw)
        self.integral_gains = np.asarray(integral_gains, float).reshape(3)
        self._integral, self._last_t = None, None

    def __call__(self, t: float, x: np.ndarray):
        q, v, a, yaw = self.reference(t)
        err = np.hstack([x[:, :3] - q, x[:, 3:6] - v])
        if self._last_t is None or t <= self._last_t or self._integral.shape != x[:, :3].shape:
            self._integral = np.zeros_like(x[:, :3])
        else:
            self._integral = self._integral + (t - self._last_t) * err[:, :3]
        self._last_t = t
        return (a - err @ self.K.T - self.integral_gains * self._integral,
                np.broadcast_to(yaw, x.shape[:1]))


class PDPolicy:
    """The time-invariant PD outer loop of eq. (5.13) with gains ``K1..K9``.

    ``a_i = -K_i (q_i - q_goal,i) - K_{i+3} v_i`` (i = 1..3); the yaw law
    ``psi'' = -K8 (psi - psi_goal) - K9 psi'`` is realized by the inner
    loop's yaw regulation to ``psi_goal`` (``K7`` is unused in 5.13).

    ``integral_gains`` (default on altitude only, as :class:`PositionLQR`)
    is the thrust trim every flight controller carries: without it a vehicle
    heavier than the model settles below the goal.  It is not part of the
    learned policy; set it to zeros for the bare law of eq. 5.13.
    """

    def __init__(self, gains, goal, goal_yaw: float = 0.0, *, integral_gains=(0.0, 0.0, 3.0)):
        self.gains = np.asarray(gains, float).reshape(9)
        self.goal = np.asarray(goal, float).reshape(3)
        self.goal_yaw = float(goal_yaw)
        self.integral_gains = np.asarray(integral_gains, float).reshape(3)
        self._integral, self._last_t = None, None

    def __call__(self, t: float, x: np.ndarray):
        K = self.gains
        err = x[:, :3] - self.goal
        if self._last_t is None or t <= self._last_t or self._integral.shape != err.shape:
            self._integral = np.zeros_like(err)
        else:
            self._integral = self._integral + (t - self._last_t) * err
        self._last_t = t
        a = -K[0:3] * err - K[3:6] * x[:, 3:6] - self.integral_gains * self._integral
        return a, np.broadcast_to(self.goal_yaw, x.shape[:1])


class OpenLoopAttitude:
    """An attitude-and-thrust schedule, open loop or with position feedback on top.

    ``schedule(t) -> (phi*, theta*, psi*, p*, q*, r*, u4)`` is given to the
    inner loop directly, bypassing the position loop: this is how the 2-D
    bang-bang policy (pitch rate and thrust, section 5.4) flies the 3-D
    vehicle.  With ``feedback`` (an outer loop returning *corrective*
    accelerations, e.g. a :class:`PositionLQR` on the deviation from the
    schedule's flight) the corrections are added through the linearization
    (A.15-A.16): a feedforward-plus-feedback trajectory tracker.  After the
    schedule ends (``t > t_end``) a position LQR takes over at ``goal`` if one
    is given.
    """

    def __init__(self, schedule, t_end: float, goal=None, feedback=None):
        self.schedule, self.t_end = schedule, float(t_end)
        self.hold = None if goal is None else PositionLQR(goal)
        self.feedback = feedback


def attitude_setpoints(a: np.ndarray, yaw: np.ndarray, x: np.ndarray,
                       params: QuadrotorParameters, tilt_limit: float):
    """Eqs. (A.15)-(A.17), corrected: ``(phi*, theta*, u4)`` from accelerations ``a (B, 3)``."""
    g, m = params.gravity, params.mass
    c, s = np.cos(yaw), np.sin(yaw)
    phi = np.clip((-s * a[:, 0] + c * a[:, 1]) / g, -tilt_limit, tilt_limit)
    theta = np.clip((-c * a[:, 0] - s * a[:, 1]) / g, -tilt_limit, tilt_limit)
    tilt = np.cos(x[:, 6]) * np.cos(x[:, 7])
    u4 = m * (g - a[:, 2]) / np.maximum(tilt, 0.3)
    return phi, theta, np.maximum(u4, 0.0)


class HierarchicalController:
    """Outer position loop, inner attitude LQR and rotor mixing (appendix A.1).

    Parameters
    ----------
    outer : callable or OpenLoopAttitude
        ``outer(t, x (B, 12)) -> (a (B, 3), yaw (B,))``: a :class:`PositionLQR`
        or :class:`PDPolicy`; or an :class:`OpenLoopAttitude` schedule.
    params : QuadrotorParameters
        The controller's model (nominal: it does not know the true vehicle).
    attitude_bandwidth : (3,) float
        Natural frequencies (rad/s) the inner LQRs are tuned for (roll,
        pitch, yaw): ``Q = diag(1, 0)``, ``R`` chosen so that the closed loop
        of ``J eta'' = u`` has that bandwidth.
    tilt_limit : float
        Largest roll and pitch set point, rad.
    """

    def __init__(self, outer, *, params: QuadrotorParameters = NOMINAL,
                 attitude_bandwidth=(25.0, 25.0, 8.0), tilt_limit: float = 0.8):
        self.outer, self.params, self.tilt_limit = outer, params, float(tilt_limit)
        J = params.J
        # With Q = diag(1, 0), R = r: k_p = 1/sqrt(r), closed loop
        # omega_n^2 = k_p / J, so r = 1 / (J omega_n^2)^2.
        self.K_attitude = np.array([
            double_integrator_gains(1.0, 0.0, 1.0 / (J[i] * w ** 2) ** 2, 1.0 / J[i])
            for i, w in enumerate(attitude_bandwidth)])
        self.W_inv = np.linalg.inv(mixing_matrix(params))
        self._set = None

    def update_outer(self, t: float, x: np.ndarray) -> None:
        """Recompute the set points ``(eta* (B, 3), omega* (B, 3), u4 (B,))``."""
        outer = self.outer
        if isinstance(outer, OpenLoopAttitude):
            if t <= outer.t_end or outer.hold is None:
                sp = np.asarray(outer.schedule(min(t, outer.t_end)), float)
                B = x.shape[0]
                sp = np.array(np.broadcast_to(sp, (B, 7)) if sp.ndim == 1 else sp)
                if outer.feedback is not None:
                    da, _ = outer.feedback(t, x)
                    g, m = self.params.gravity, self.params.mass
                    c, s = np.cos(sp[:, 2]), np.sin(sp[:, 2])
                    sp[:, 0] += (-s * da[:, 0] + c * da[:, 1]) / g
                    sp[:, 1] += (-c * da[:, 0] - s * da[:, 1]) / g
                    sp[:, 6] -= m * da[:, 2] / np.maximum(np.cos(x[:, 6]) * np.cos(x[:, 7]),
                                                           0.3)
                    lim = self.tilt_limit
                    sp[:, 0:2] = np.clip(sp[:, 0:2], -lim, lim)
                self._set = (sp[:, 0:3], sp[:, 3:6], sp[:, 6])
                return
            outer = outer.hold
        a, yaw = outer(t, x)
        a = np.broadcast_to(a, (x.shape[0], 3))
        phi, theta, u4 = attitude_setpoints(a, yaw, x, self.params, self.tilt_limit)
        eta = np.column_stack([phi, theta, yaw])
        self._set = (eta, np.zeros_like(eta), u4)

    @property
    def setpoints(self) -> tuple:
        """The set points ``(eta* (B, 3), omega* (B, 3), u4 (B,))`` of the last
        :meth:`update_outer` (None before the first)."""
        return self._set

    def inner(self, x: np.ndarray) -> np.ndarray:
        """Torques and thrust ``u (B, 4)`` from the attitude LQRs (A.18-A.20)."""
        eta_s, om_s, u4 = self._set
        e = x[:, 6:9] - eta_s
        e[:, 2] = (e[:, 2] + np.pi) % (2 * np.pi) - np.pi
        de = x[:, 9:12] - om_s
        tau = -(self.K_attitude[:, 0] * e + self.K_attitude[:, 1] * de)
        return np.column_stack([tau, u4])

    def rotor_commands(self, u: np.ndarray) -> np.ndarray:
        """Eq. (A.21): ``sigma = sqrt(W^{-1} u)``, squared speeds floored at 0."""
        return np.sqrt(np.maximum(u @ self.W_inv.T, 0.0))
