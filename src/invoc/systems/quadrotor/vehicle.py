"""The vehicle that flies: the model of eq. (A.6) plus what the model leaves out.

The learner (IOC, the time-optimal method) knows only the nominal model of
:mod:`.model`.  The simulated vehicle it is tested on differs from it the way
a real quadrotor differs from its textbook model:

* **rotor lag**: each rotor speed follows its command through a first-order
  lag, ``sigma' = (sigma_cmd - sigma) / tau`` (brushless motors with
  propellers: tens of milliseconds), and saturates in ``[sigma_min, sigma_max]``;
* **parameters**: mass, inertia and rotor coefficients off by a few percent;
* **drag**: a linear body-frame drag ``F = -R D R^T (v - w)`` on the airspeed,
  ``w`` the wind;
* **wind gusts**: ``1 - cos`` gusts (the discrete gust shape of
  MIL-F-8785C), each a smooth rise and fall of the wind vector.

:func:`nominal_vehicle` has none of these (instant rotors, nominal
parameters, no drag, no wind), so flights of it are exact solutions of the
model; :func:`mismatched_vehicle` has all of them (the documented defaults).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .model import NOMINAL, QuadrotorParameters, dynamics_components, mixing_matrix, rotation

__all__ = ["Gusts", "Vehicle", "nominal_vehicle", "mismatched_vehicle", "MISMATCH"]

#: The mismatch of :func:`mismatched_vehicle`: relative parameter errors,
#: rotor time constant (s) and body drag coefficients (N s / m).
MISMATCH = {"mass": 1.04, "inertia": (1.12, 1.10, 1.08), "k_thrust": 0.98,
            "rotor_time_constant": 0.02, "drag": (0.10, 0.10, 0.15)}


@dataclass(frozen=True)
class Gusts:
    """Wind as a sum of ``1 - cos`` gusts.

    Parameters
    ----------
    starts : (G,) onset times, s
    durations : (G,) gust lengths, s
    peaks : (G, 3) peak wind velocity of each gust in the world frame, m/s
    """

    starts: np.ndarray = field(default_factory=lambda: np.zeros(0))
    durations: np.ndarray = field(default_factory=lambda: np.ones(0))
    peaks: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self):
        s = np.atleast_1d(np.asarray(self.starts, float))
        d = np.atleast_1d(np.asarray(self.durations, float))
        p = np.asarray(self.peaks, float).reshape(-1, 3)
        if not (s.shape == d.shape == p.shape[:1]):
            raise ValueError("starts, durations and peaks must describe the same gusts")
        if np.any(d <= 0):
            raise ValueError("gust durations must be positive")
        object.__setattr__(self, "starts", s)
        object.__setattr__(self, "durations", d)
        object.__setattr__(self, "peaks", p)

    @classmethod
    def random(cls, rng: np.random.Generator, horizon: float, *, count: int = 2,
               max_speed: float = 2.0, duration=(0.3, 0.8)) -> "Gusts":
        """``count`` gusts at uniform times in ``[0, horizon]``, random horizontal directions."""
        starts = rng.uniform(0.0, horizon, count)
        durations = rng.uniform(*duration, count)
        ang = rng.uniform(0, 2 * np.pi, count)
        speed = rng.uniform(0.5, 1.0, count) * max_speed
        peaks = np.column_stack([speed * np.cos(ang), speed * np.sin(ang), np.zeros(count)])
        return cls(starts, durations, peaks)

    def wind(self, t: float) -> np.ndarray:
        """Wind velocity at time ``t``, (3,)."""
        s = (t - self.starts) / self.durations
        inside = (s >= 0) & (s <= 1)
        shape = np.where(inside, 0.5 * (1 - np.cos(2 * np.pi * s)), 0.0)
        return shape @ self.peaks


@dataclass(frozen=True)
class Vehicle:
    """A simulated quadrotor: rigid body, rotors, drag and wind.

    Parameters
    ----------
    params : QuadrotorParameters
        The vehicle's true parameters.
    rotor_time_constant : float
        First-order lag of the rotor speeds, s (0: instant).
    drag : (3,) array_like
        Body-frame linear drag coefficients, N s / m.
    rotor_speed_limits : (float, float)
        Rotor speeds are clipped to this range, rad/s.
    gusts : Gusts, optional
        Wind; none by default.

    Notes
    -----
    The simulation state is ``(x (12,), sigma (4,))``: the model's state in
    A.9 order and the rotor speeds.
    """

    params: QuadrotorParameters = NOMINAL
    rotor_time_constant: float = 0.0
    drag: tuple = (0.0, 0.0, 0.0)
    rotor_speed_limits: tuple = (50.0, 900.0)
    gusts: Gusts | None = None

    def __post_init__(self):
        if self.rotor_time_constant < 0:
            raise ValueError("rotor_time_constant must be nonnegative")
        lo, hi = self.rotor_speed_limits
        if not 0 <= lo < hi:
            raise ValueError(f"rotor_speed_limits must satisfy 0 <= low < high, got {lo, hi}")

    @property
    def W(self) -> np.ndarray:
        return mixing_matrix(self.params)

    def with_gusts(self, gusts: Gusts | None) -> "Vehicle":
        from dataclasses import replace
        return replace(self, gusts=gusts)

    def clip_speeds(self, sigma: np.ndarray) -> np.ndarray:
        return np.clip(sigma, *self.rotor_speed_limits)

    def derivatives(self, t: float, x: np.ndarray, sigma: np.ndarray,
                    sigma_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(xdot (B, 12), sigmadot (B, 4))`` for a batch of vehicles."""
        prm = self.params
        if self.rotor_time_constant > 0:
            sig_dot = (sigma_cmd - sigma) / self.rotor_time_constant
            sig = sigma
        else:
            sig_dot = np.zeros_like(sigma)
            sig = sigma_cmd
        u = (sig ** 2) @ self.W.T
        xdot = _rigid_body(x, u, prm)
        if np.any(self.drag) or self.gusts is not None:
            air = x[:, 3:6] - (0.0 if self.gusts is None else self.gusts.wind(t))
            R = np.stack([np.stack(r, -1) for r in rotation(x[:, 6], x[:, 7], x[:, 8])], -2)
            body = np.einsum("bji,bj->bi", R, air) * np.asarray(self.drag, float)
            xdot[:, 3:6] -= np.einsum("bij,bj->bi", R, body) / prm.mass
        return xdot, sig_dot

    @property
    def key(self) -> tuple:
        """The vehicle without its wind, hashable (compiled functions are cached by it)."""
        return (self.params, float(self.rotor_time_constant),
                tuple(float(d) for d in self.drag),
                tuple(float(v) for v in self.rotor_speed_limits))

    def wrench(self, sigma: np.ndarray) -> np.ndarray:
        """Torques and thrust ``u (B, 4)`` produced by rotor speeds ``sigma (B, 4)``."""
        return (sigma ** 2) @ self.W.T


def symbolic_derivatives(params: QuadrotorParameters, tau: float, drag):
    """The vehicle's right-hand side in CasADi: ``(x, sigma, cmd, wind) -> (xdot, sigmadot)``.

    The NumPy twin is :meth:`Vehicle.derivatives` (tests hold them together).
    """
    W = ca.DM(mixing_matrix(params))
    D = ca.DM(np.asarray(drag, float))

    def deriv(x, sigma, cmd, wind):
        sg = sigma if tau > 0 else cmd
        u = ca.mtimes(W, sg ** 2)
        xd = ca.vertcat(*dynamics_components(x, u, params, ca))
        R = ca.vertcat(*[ca.horzcat(*row) for row in rotation(x[6], x[7], x[8], ca)])
        body = ca.mtimes(R.T, x[3:6] - wind) * D
        xd[3:6] -= ca.mtimes(R, body) / params.mass
        sd = (cmd - sigma) / tau if tau > 0 else ca.SX.zeros(4)
        return xd, sd
    return deriv


def _rigid_body(x, u, prm):
    from .model import dynamics
    return dynamics(x, u, prm)


def nominal_vehicle(gusts: Gusts | None = None) -> Vehicle:
    """The model itself as a vehicle: nominal parameters, instant rotors, no drag."""
    return Vehicle(NOMINAL, 0.0, (0.0, 0.0, 0.0), (0.0, 2000.0), gusts)


def mismatched_vehicle(gusts: Gusts | None = None, *, mismatch: dict | None = None) -> Vehicle:
    """The "true" vehicle of the experiments: the model with :data:`MISMATCH` applied."""
    mm = dict(MISMATCH)
    mm.update(mismatch or {})
    prm = NOMINAL.with_(mass=NOMINAL.mass * mm["mass"],
                        inertia=tuple(np.asarray(NOMINAL.inertia) * np.asarray(mm["inertia"])),
                        k_thrust=tuple(np.asarray(NOMINAL.k_thrust) * mm["k_thrust"]))
    return Vehicle(prm, float(mm["rotor_time_constant"]), tuple(mm["drag"]), (50.0, 900.0),
                   gusts)
