"""The 12-state quadrotor of eq. (5.1) / (A.6), its parameters (A.8) and rotor mixing.

Frames and signs (kept in every public function of :mod:`invoc.systems.quadrotor`)
------------------------------------------------------------------------------------
* World frame 0: ``z`` axis **down** (north-east-down), gravity ``+g`` along ``z``.
* Body frame 1: principal axes, ``z`` down through the belly; the total
  thrust ``u4 > 0`` acts along the body's ``-z`` axis, i.e.
  ``vdot = [0, 0, g] - (u4 / m) R e3`` (eq. A.6; eq. A.13 prints ``+u4``, a
  sign slip: A.14 below it has the minus again).
* Attitude: ZYX Euler angles ``(phi, theta, psi)`` (roll, pitch, yaw),
  ``R = Rz(psi) Ry(theta) Rx(phi)`` rotates body vectors into the world frame.
* Euler rates from body rates ``omega = (p, q, r)``: ``etadot = S omega`` with
  ``S = 1/cos(theta) [[cos th, sin ph sin th, cos ph sin th],
  [0, cos ph cos th, -sin ph cos th], [0, sin ph, cos ph]]``; the (1,3) entry
  is ``cos(phi) sin(theta)`` (eq. A.5 prints ``cos(phi) cos(theta)``).
* State (A.9): ``x = (x, y, z, vx, vy, vz, phi, theta, psi, p, q, r)``, inputs
  (A.10): ``u = (u1, u2, u3, u4)`` = roll, pitch, yaw torques (N m) and thrust (N).

A positive pitch ``theta`` tilts the thrust towards ``-x``: to accelerate
along ``+x`` a quadrotor in this frame pitches *nose down*, ``theta < 0``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ...problem import OptimalControlProblem

__all__ = ["QuadrotorParameters", "NOMINAL", "STATE_NAMES", "INPUT_NAMES", "BASIS_NAMES",
           "problem", "dynamics", "rotation", "euler_rate_matrix", "hover_state",
           "hover_input", "mixing_matrix", "hover_guess", "actuator_bounds"]

STATE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")
INPUT_NAMES = ("u1", "u2", "u3", "u4")
#: The 16 features of eq. (5.11), with the body rates p^2, q^2, r^2 (REFERENCE.md).
BASIS_NAMES = ("(x-xg)^2", "(y-yg)^2", "(z-zg)^2", "vx^2", "vy^2", "vz^2", "phi^2",
               "theta^2", "(psi-psig)^2", "p^2", "q^2", "r^2", "u1^2", "u2^2", "u3^2",
               "(u4-mg)^2")


@dataclass(frozen=True)
class QuadrotorParameters:
    """Physical parameters of eq. (A.7); defaults are the nominal values of eq. (A.8).

    Attributes
    ----------
    mass : float
        kg.
    inertia : (3,) tuple
        Principal moments ``(Jxx, Jyy, Jzz)``, kg m^2.
    arm : float
        Distance ``l`` from a rotor to the centre of mass, m.
    k_thrust, k_moment : (4,) tuple
        Rotor thrust and drag-moment coefficients ``k_F`` (N / (rad/s)^2) and
        ``k_M`` (N m / (rad/s)^2) of eqs. (A.2)-(A.4).
    gravity : float
        m/s^2.
    """

    mass: float = 0.7
    inertia: tuple = (0.004, 0.004, 0.008)
    arm: float = 0.17
    k_thrust: tuple = (6.7e-6,) * 4
    k_moment: tuple = (1.7e-7,) * 4
    gravity: float = 9.81

    def __post_init__(self):
        if not self.mass > 0 or not self.gravity > 0 or not self.arm > 0:
            raise ValueError("mass, gravity and arm must be positive")
        if len(self.inertia) != 3 or min(self.inertia) <= 0:
            raise ValueError(f"inertia must be three positive moments, got {self.inertia}")
        if len(self.k_thrust) != 4 or len(self.k_moment) != 4:
            raise ValueError("k_thrust and k_moment need one value per rotor (4)")

    @property
    def J(self) -> np.ndarray:
        return np.asarray(self.inertia, float)

    @property
    def hover_thrust(self) -> float:
        return self.mass * self.gravity

    def with_(self, **changes) -> "QuadrotorParameters":
        """A copy with some parameters changed (e.g. a mismatched vehicle)."""
        return replace(self, **changes)


NOMINAL = QuadrotorParameters()


def mixing_matrix(params: QuadrotorParameters = NOMINAL) -> np.ndarray:
    """``W`` of appendix A: ``u = W sigma^2`` for rotor speeds ``sigma`` (rad/s), (4, 4)."""
    l = params.arm
    kF, kM = np.asarray(params.k_thrust, float), np.asarray(params.k_moment, float)
    return np.array([[0.0, -l * kF[1], 0.0, l * kF[3]],
                     [l * kF[0], 0.0, -l * kF[2], 0.0],
                     [-kM[0], kM[1], -kM[2], kM[3]],
                     kF])


def actuator_bounds(params: QuadrotorParameters = NOMINAL, *, thrust=(0.5, 1.8),
                    differential: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """A box on ``u = (tau_x, tau_y, tau_z, T)`` that the vehicle's rotors can deliver.

    Collective thrust ``T`` between ``thrust[0]`` and ``thrust[1]`` times the
    hover thrust (default: the range of eq. (5.17) that the time-optimal
    baseline uses); roll and pitch torques up to ``l * differential * m g``
    and yaw torque up to ``k_M / k_F * differential * m g``: a thrust
    difference of ``differential * m g`` across one rotor pair (through the
    mixing ``W`` of :func:`mixing_matrix`).  With the default 0.25 at hover
    thrust the two rotors of the pair deliver 0.375 and 0.125 m g, inside
    ``[0, thrust[1] / 4]`` per rotor.  The box is on ``u`` (what the
    collocation solver bounds); it is not the exact polytope ``W sigma^2``
    with bounded rotor speeds, whose torque range depends on ``T``.

    Returns ``(lower, upper)``, each (4,), for :func:`problem`'s ``input_bounds``.

    >>> lb, ub = actuator_bounds()
    >>> bool(lb[3] < hover_input()[3] < ub[3])
    True
    """
    lo, hi = (float(v) for v in thrust)
    if not 0.0 <= lo < 1.0 < hi or not differential > 0:
        raise ValueError("need 0 <= thrust[0] < 1 < thrust[1] (multiples of the hover thrust) "
                         f"and differential > 0, got thrust={thrust}, differential={differential}")
    mg = params.hover_thrust
    kr = float(np.min(np.asarray(params.k_moment, float) / np.asarray(params.k_thrust, float)))
    tau = np.array([params.arm, params.arm, kr]) * differential * mg
    return np.array([*-tau, lo * mg]), np.array([*tau, hi * mg])


def rotation(phi, theta, psi, lib=np):
    """``R = Rz(psi) Ry(theta) Rx(phi)`` as nested lists of entries (rows)."""
    cf, sf, ct, st, cp, sp = (lib.cos(phi), lib.sin(phi), lib.cos(theta), lib.sin(theta),
                              lib.cos(psi), lib.sin(psi))
    return [[cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
            [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
            [-st, ct * sf, ct * cf]]


def euler_rate_matrix(phi, theta, lib=np):
    """``S`` of eq. (A.5), corrected: ``etadot = S omega``, as nested lists (rows)."""
    cf, sf, ct, tt = lib.cos(phi), lib.sin(phi), lib.cos(theta), lib.tan(theta)
    return [[1.0 + 0.0 * phi, sf * tt, cf * tt],
            [0.0 * phi, cf, -sf],
            [0.0 * phi, sf / ct, cf / ct]]


def dynamics_components(x, u, params: QuadrotorParameters, lib):
    """The 12 right-hand sides of eq. (A.6) from indexable ``x``, ``u``."""
    m, g = params.mass, params.gravity
    J1, J2, J3 = params.inertia
    phi, theta, psi, p, q, r = x[6], x[7], x[8], x[9], x[10], x[11]
    R = rotation(phi, theta, psi, lib)
    S = euler_rate_matrix(phi, theta, lib)
    thrust = u[3] / m
    return [x[3], x[4], x[5],
            -R[0][2] * thrust, -R[1][2] * thrust, g - R[2][2] * thrust,
            S[0][0] * p + S[0][1] * q + S[0][2] * r,
            S[1][1] * q + S[1][2] * r,
            S[2][1] * q + S[2][2] * r,
            (u[0] - (J3 - J2) * q * r) / J1,
            (u[1] - (J1 - J3) * r * p) / J2,
            (u[2] - (J2 - J1) * p * q) / J3]


def dynamics(x, u, params: QuadrotorParameters = NOMINAL) -> np.ndarray:
    """Eq. (A.6) in NumPy, vectorized: ``x (..., 12), u (..., 4) -> xdot (..., 12)``."""
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    xs = np.moveaxis(x, -1, 0)
    us = np.moveaxis(u, -1, 0)
    out = dynamics_components(xs, us, params, np)
    return np.stack([np.broadcast_to(o, xs.shape[1:]) for o in out], axis=-1)


def hover_state(position=(0.0, 0.0, 0.0), yaw: float = 0.0) -> np.ndarray:
    """The hover state at ``position`` with heading ``yaw``, (12,)."""
    x = np.zeros(12)
    x[:3] = np.asarray(position, float)
    x[8] = float(yaw)
    return x


def hover_input(params: QuadrotorParameters = NOMINAL) -> np.ndarray:
    """``(0, 0, 0, m g)``."""
    return np.array([0.0, 0.0, 0.0, params.hover_thrust])


def problem(goal=(2.0, 0.0, 0.0), goal_yaw: float = 0.0, *, tf: float = 3.0,
            terminal: str = "fixed", params: QuadrotorParameters = NOMINAL,
            input_bounds=None) -> OptimalControlProblem:
    """The quadrotor of eq. (A.6) with the 16 features of eq. (5.11).

    Parameters
    ----------
    goal : (3,) array_like
        Goal position ``(xg, yg, zg)`` in the world frame (z down), m.
    goal_yaw : float
        Goal heading, rad (the yaw feature is ``(psi - goal_yaw)^2``).
    tf : float
        Horizon, s.  The demonstrations of section 5.3 are about 3 s long.
    terminal : {"fixed", "free"}
        ``"fixed"``: the flight ends in a given state (hover at the goal);
        ``"free"``: the features alone pull it there.
    params : QuadrotorParameters
        The model's parameters (default the nominal A.8 values).
    input_bounds : (array_like, array_like), optional
        Bounds on ``u``, honoured by the collocation solver.

    Returns
    -------
    OptimalControlProblem
        12 states (A.9 order), 4 inputs (A.10 order), 16 features (5.11) in
        the order of :data:`BASIS_NAMES`.  ``problem.quadrotor`` holds the
        parameters, goal and goal yaw.

    Examples
    --------
    >>> from invoc.systems import quadrotor
    >>> p = quadrotor.problem()
    >>> p.n_states, p.n_inputs, p.n_basis
    (12, 4, 16)
    """
    goal = np.asarray(goal, float).reshape(-1)
    if goal.shape != (3,) or not np.all(np.isfinite(goal)):
        raise ValueError(f"goal must be three finite coordinates, got {goal}")
    psi_g = float(goal_yaw)
    mg = params.hover_thrust

    def f(t, x, u):
        return dynamics_components(x, u, params, ca)

    def phi(t, x, u):
        return ([(x[0] - goal[0]) ** 2, (x[1] - goal[1]) ** 2, (x[2] - goal[2]) ** 2]
                + [x[i] ** 2 for i in (3, 4, 5, 6, 7)] + [(x[8] - psi_g) ** 2]
                + [x[i] ** 2 for i in (9, 10, 11)]
                + [u[0] ** 2, u[1] ** 2, u[2] ** 2, (u[3] - mg) ** 2])

    prob = OptimalControlProblem(f, phi, 12, 4, tf, terminal=terminal,
                                 input_bounds=input_bounds, state_names=STATE_NAMES,
                                 input_names=INPUT_NAMES, basis_names=BASIS_NAMES,
                                 name="quadrotor")
    prob.quadrotor = {"params": params, "goal": goal.copy(), "goal_yaw": psi_g}
    return prob


def hover_guess(prob: OptimalControlProblem, x0, xf=None, samples: int = 31):
    """A starting guess for forward solves: states from ``x0`` to ``xf`` in a straight
    line, inputs at hover (the collocation default, zero thrust, is far from any flight)."""
    from ...trajectory import Trajectory
    x0 = np.asarray(x0, float)
    xf = x0 if xf is None else np.asarray(xf, float)
    t = np.linspace(prob.t0, prob.tf, samples)
    s = ((t - prob.t0) / (prob.tf - prob.t0))[:, None]
    params = getattr(prob, "quadrotor", {}).get("params", NOMINAL)
    return Trajectory(t, x0 + s * (xf - x0), np.tile(hover_input(params), (samples, 1)))
