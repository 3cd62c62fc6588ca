"""A discrete-time quadrotor: 13 states with quaternion attitude, 4 rotor thrusts.

State ``x = (p, v, q, w)``: position ``p`` and velocity ``v`` in the world
frame (z up), unit quaternion ``q = (q_w, q_x, q_y, q_z)`` (body to world),
body angular rate ``w``.  Inputs: the four rotor thrusts ``f_1..f_4`` (N), in
the "+" configuration (rotors 1 and 3 on the body x axis, 2 and 4 on the y
axis, 1 and 3 spinning the other way from 2 and 4):

.. math::

    \\dot p = v,\\quad
    \\dot v = \\tfrac1m R(q) (0, 0, \\textstyle\\sum_i f_i)^T - (0, 0, g)^T,\\quad
    \\dot q = \\tfrac12 q \\otimes (0, w),\\quad
    \\dot w = J^{-1}(\\tau - w \\times J w),

``tau = (l (f_2 - f_4), l (f_3 - f_1), kappa (f_1 - f_2 + f_3 - f_4))``.  The
discrete model is one classical Runge-Kutta step of length ``dt`` with the
thrusts held (the quaternion is not renormalized, so that the map stays
smooth with an invertible state Jacobian; its norm drifts by O(dt^5) per step).

This model is separate from the continuous 12-state Euler-angle quadrotor of
:mod:`invoc.systems.quadrotor` (chapter 5, appendix A).

The cost features (regulation to hover at the origin) share their weights
with the terminal features:

====================  ===============================  ===================
feature               stage                            terminal
====================  ===============================  ===================
``thrust``            ``sum_i (f_i - m g / 4)^2``      0
``horizontal``        ``p_x^2 + p_y^2``                the same at ``x_T``
``altitude``          ``p_z^2``                        the same
``velocity``          ``|v|^2``                        the same
``attitude``          ``q_x^2 + q_y^2 + q_z^2``        the same
``rate``              ``|w|^2``                        the same
====================  ===============================  ===================
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..discrete import DiscreteOptimalControlProblem

__all__ = ["QuadrotorParameters", "discrete_quadrotor", "quadrotor_initial_states",
           "QUADROTOR_WEIGHTS", "STATE_NAMES"]

STATE_NAMES = ("px", "py", "pz", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz")
BASIS_NAMES = ("thrust", "horizontal", "altitude", "velocity", "attitude", "rate")
#: Weights used in the tests and the documentation.
QUADROTOR_WEIGHTS = np.array([1.0, 2.0, 3.0, 0.5, 4.0, 0.2])


@dataclass(frozen=True)
class QuadrotorParameters:
    """Physical parameters (a 0.5 kg vehicle of 0.17 m arm)."""

    mass: float = 0.5
    arm: float = 0.17
    inertia: tuple = (2.32e-3, 2.32e-3, 4.0e-3)
    yaw_coefficient: float = 0.01
    gravity: float = 9.81

    @property
    def hover_thrust(self) -> float:
        """Thrust per rotor at hover, ``m g / 4``."""
        return self.mass * self.gravity / 4.0


def _rotation(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def _continuous(x, f, par: QuadrotorParameters):
    v, q, w = x[3:6], x[6:10], x[10:13]
    J = ca.DM(par.inertia)
    thrust = f[0] + f[1] + f[2] + f[3]
    acc = _rotation(q) @ ca.vertcat(0, 0, thrust) / par.mass - ca.vertcat(0, 0, par.gravity)
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    qdot = 0.5 * ca.vertcat(-qx * w[0] - qy * w[1] - qz * w[2],
                            qw * w[0] + qy * w[2] - qz * w[1],
                            qw * w[1] + qz * w[0] - qx * w[2],
                            qw * w[2] + qx * w[1] - qy * w[0])
    tau = ca.vertcat(par.arm * (f[1] - f[3]), par.arm * (f[2] - f[0]),
                     par.yaw_coefficient * (f[0] - f[1] + f[2] - f[3]))
    wdot = (tau - ca.cross(w, J * w)) / J
    return ca.vertcat(v, acc, qdot, wdot)


def discrete_quadrotor(dt: float = 0.1, horizon: int = 50, *,
                       parameters: QuadrotorParameters | None = None,
                       input_bounds=None) -> DiscreteOptimalControlProblem:
    """The 13-state quadrotor as a discrete problem (module docstring).

    Parameters
    ----------
    dt : float
        Step (default 0.1 s).
    horizon : int
        Stages T (default 50: 5 s).
    parameters : QuadrotorParameters, optional
    input_bounds : (array_like, array_like), optional
        Thrust limits per rotor.

    Returns
    -------
    DiscreteOptimalControlProblem

    Examples
    --------
    >>> problem = discrete_quadrotor()
    >>> problem.n_states, problem.n_inputs, problem.n_basis
    (13, 4, 6)
    """
    par = parameters or QuadrotorParameters()
    fh = par.hover_thrust

    def step(k, x, u):
        k1 = _continuous(x, u, par)
        k2 = _continuous(x + dt / 2 * k1, u, par)
        k3 = _continuous(x + dt / 2 * k2, u, par)
        k4 = _continuous(x + dt * k3, u, par)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def regulation(x):
        return [x[0] ** 2 + x[1] ** 2, x[2] ** 2, ca.sumsqr(x[3:6]), ca.sumsqr(x[7:10]),
                ca.sumsqr(x[10:13])]

    return DiscreteOptimalControlProblem(
        dynamics=step,
        basis=lambda k, x, u: [ca.sumsqr(u - fh)] + regulation(x),
        terminal_basis=lambda x: [0] + regulation(x),
        n_states=13, n_inputs=4, horizon=horizon, dt=dt, input_bounds=input_bounds,
        state_names=STATE_NAMES, input_names=("f1", "f2", "f3", "f4"),
        basis_names=BASIS_NAMES, name="discrete quadrotor")


def quadrotor_initial_states(count: int, seed=0, *, offset: float = 1.0, speed: float = 0.5,
                             tilt: float = 0.3, rate: float = 0.3) -> np.ndarray:
    """Random initial states ``(count, 13)``.

    Position offsets uniform in ``[-offset, offset]`` (m) per axis, velocities
    in ``[-speed, speed]`` (m/s), a tilt angle uniform in ``[0, tilt]`` (rad)
    about a random axis, body rates in ``[-rate, rate]`` (rad/s).  The
    defaults are mild starts; the quadrotor-discrete experiment uses
    aggressive ones (``offset=2, speed=1.5, tilt=2.5, rate=3``), whose large
    attitude excursions determine the attitude and rate weights.
    """
    for name, v in (("offset", offset), ("speed", speed), ("tilt", tilt), ("rate", rate)):
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a finite nonnegative number, got {v!r}")
    rng = np.random.default_rng(seed)
    out = np.zeros((count, 13))
    out[:, 0:3] = rng.uniform(-offset, offset, (count, 3))
    out[:, 3:6] = rng.uniform(-speed, speed, (count, 3))
    axis = rng.normal(size=(count, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0.0, tilt, count)
    out[:, 6] = np.cos(angle / 2)
    out[:, 7:10] = np.sin(angle / 2)[:, None] * axis
    out[:, 10:13] = rng.uniform(-rate, rate, (count, 3))
    return out
