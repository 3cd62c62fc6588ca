"""Closed-loop simulation: a batch of flights at once, 1 kHz inner / 100 Hz outer.

Each step of the inner loop (default 1 ms) the attitude LQR computes torques
from the current state, the mixer turns them into rotor-speed commands, and
the vehicle (rigid body, rotor lag, drag, wind) is integrated over the step
by classical Runge-Kutta with the commands held (zero-order hold, as the
hardware does).  The outer loop runs every ``inner_rate / outer_rate``
inner steps, optionally on a delayed measurement (a pilot's reaction time).

Speed: the inner steps between two outer updates (attitude LQR, mixing,
saturation, rotor lag, RK4) are one compiled CasADi function, mapped over a
batch of ``B`` flights; Python runs only the outer loop.  ``compiled=False``
runs the same arithmetic step by step in NumPy (the slow, obviously correct
twin; the tests hold the two together).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...observe.samples import Samples
from .control import HierarchicalController
from .vehicle import Vehicle, symbolic_derivatives

__all__ = ["Flight", "simulate"]


@dataclass
class Flight:
    """Simulated flights.

    Attributes
    ----------
    t : (S,) times, s (the outer-loop instants)
    x : (B, S, 12) states (A.9 order)
    u : (B, S, 4) torques and thrust the rotors produced (A.10 order)
    sigma : (B, S, 4) rotor speeds, rad/s
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    sigma: np.ndarray

    @property
    def n_flights(self) -> int:
        return self.x.shape[0]

    def state_at(self, t: float) -> np.ndarray:
        """States ``(B, 12)`` at the stored time nearest to ``t``."""
        return self.x[:, int(np.argmin(np.abs(self.t - t)))]

    def record(self, period: float = 0.02, *, position_noise: float = 0.0,
               yaw_noise: float = 0.0, seed=None, t_start: float = 0.0,
               t_end: float | None = None) -> list[Samples]:
        """Motion-capture records: position and yaw every ``period`` s, with noise.

        ``period`` must be a multiple of the stored step.  Returns one
        :class:`~invoc.Samples` per flight with channels ``x1, x2, x3, x9``
        (position and yaw, A.9 numbering) on ``[t_start, t_end]``, times
        shifted to start at 0.
        """
        rng = np.random.default_rng(seed)
        t_end = self.t[-1] if t_end is None else t_end
        n = int(round((t_end - t_start) / period))
        tq = t_start + period * np.arange(n + 1)
        idx = np.searchsorted(self.t, tq - 1e-9)
        if np.any(idx >= self.t.size) or np.any(np.abs(self.t[np.minimum(idx, self.t.size - 1)]
                                                        - tq) > 1e-9):
            raise ValueError(f"period {period} and [t_start, t_end] must fall on the stored "
                             f"times (step {self.t[1] - self.t[0]:g} s, up to {self.t[-1]:g} s)")
        out = []
        for b in range(self.n_flights):
            pos = self.x[b, idx, :3] + position_noise * rng.standard_normal((idx.size, 3))
            yaw = self.x[b, idx, 8] + yaw_noise * rng.standard_normal(idx.size)
            out.append(Samples(tq - t_start, np.column_stack([pos, yaw]),
                               ["x1", "x2", "x3", "x9"]))
        return out


def _inner_numpy(controller, vehicle, x):
    return vehicle.clip_speeds(controller.rotor_commands(controller.inner(x)))


@functools.lru_cache(maxsize=32)
def _block(vehicle_key, K_attitude: tuple, W_inv: tuple, dt: float, steps: int,
           batch: int) -> ca.Function:
    """``steps`` inner steps: ``(x, sigma, eta*, omega*, u4, wind) -> (x, sigma, cmd0)``.

    ``wind`` (3, 2 steps + 1) holds the wind every half step; ``cmd0`` is the
    first rotor command of the block (recorded as the applied one).
    """
    params, tau, drag, (lo, hi) = vehicle_key
    K = np.asarray(K_attitude).reshape(3, 2)
    Winv = ca.DM(np.asarray(W_inv).reshape(4, 4))
    deriv = symbolic_derivatives(params, tau, drag)
    x0, s0 = ca.SX.sym("x", 12), ca.SX.sym("sigma", 4)
    eta_s, om_s, u4 = ca.SX.sym("eta", 3), ca.SX.sym("omega", 3), ca.SX.sym("u4")
    wind = ca.SX.sym("wind", 3, 2 * steps + 1)
    x, sg = x0, s0
    cmd0 = None
    for k in range(steps):
        e = x[6:9] - eta_s
        e[2] = ca.atan2(ca.sin(e[2]), ca.cos(e[2]))
        de = x[9:12] - om_s
        torque = -(ca.DM(K[:, 0]) * e + ca.DM(K[:, 1]) * de)
        sq = ca.mtimes(Winv, ca.vertcat(torque, u4))
        cmd = ca.fmin(ca.fmax(ca.sqrt(ca.fmax(sq, 0.0)), lo), hi)
        cmd0 = cmd if cmd0 is None else cmd0
        w0, w1, w2 = wind[:, 2 * k], wind[:, 2 * k + 1], wind[:, 2 * k + 2]
        k1x, k1s = deriv(x, sg, cmd, w0)
        k2x, k2s = deriv(x + dt / 2 * k1x, sg + dt / 2 * k1s, cmd, w1)
        k3x, k3s = deriv(x + dt / 2 * k2x, sg + dt / 2 * k2s, cmd, w1)
        k4x, k4s = deriv(x + dt * k3x, sg + dt * k3s, cmd, w2)
        x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        sg = sg + dt / 6 * (k1s + 2 * k2s + 2 * k3s + k4s)
        sg = ca.fmin(ca.fmax(sg, lo), hi) if tau > 0 else cmd
    fn = ca.Function("inner_block", [x0, s0, eta_s, om_s, u4, wind], [x, sg, cmd0])
    return fn.map(batch) if batch > 1 else fn


def simulate(vehicle: Vehicle, controller: HierarchicalController, x0, duration: float, *,
             inner_rate: float = 1000.0, outer_rate: float = 100.0,
             outer_delay: float = 0.0, compiled: bool = True) -> Flight:
    """Fly ``controller`` on ``vehicle`` from ``x0`` for ``duration`` seconds.

    Parameters
    ----------
    vehicle : Vehicle
    controller : HierarchicalController
    x0 : array_like, shape (12,) or (B, 12)
        Initial states; rotors start at the speeds of the first command.
    duration : float
        Flight time, s (rounded to outer-loop periods).
    inner_rate, outer_rate : float
        Loop rates, Hz; ``inner_rate`` must be a multiple of ``outer_rate``.
    outer_delay : float
        Age of the state the outer loop sees, s, rounded to outer periods (a
        pilot's reaction time).
    compiled : bool
        Run the inner loop as one compiled CasADi call per outer period
        (default) or step by step in NumPy.

    Returns
    -------
    Flight
        States, applied wrench and rotor speeds at the outer-loop instants.
    """
    x = np.atleast_2d(np.asarray(x0, float)).copy()
    if x.ndim != 2 or x.shape[1] != 12 or not np.all(np.isfinite(x)):
        raise ValueError(f"x0 must be finite with 12 columns, got shape {x.shape}")
    if not duration > 0:
        raise ValueError(f"duration must be positive, got {duration}")
    ratio = inner_rate / outer_rate
    if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
        raise ValueError(f"inner_rate ({inner_rate}) must be a multiple of outer_rate "
                         f"({outer_rate})")
    ratio = int(round(ratio))
    dt = 1.0 / inner_rate
    T_out = 1.0 / outer_rate
    n_out = int(round(duration / T_out))
    delay = int(round(outer_delay / T_out))
    B = x.shape[0]
    history = [x.copy()] * (delay + 1)
    controller.update_outer(0.0, history[0])
    sigma = _inner_numpy(controller, vehicle, x)
    if compiled:
        fn = _block(vehicle.key, tuple(controller.K_attitude.ravel()),
                    tuple(controller.W_inv.ravel()), dt, ratio, B)
    T = T_out * np.arange(n_out + 1)
    X = np.empty((B, n_out + 1, 12))
    SIG = np.empty((B, n_out + 1, 4))
    X[:, 0], SIG[:, 0] = x, sigma
    halves = np.arange(2 * ratio + 1) * dt / 2
    for j in range(n_out):
        t = T[j]
        if j > 0:
            controller.update_outer(t, history[0])
        eta_s, om_s, u4 = controller.setpoints
        if compiled:
            if vehicle.gusts is None:
                wind = np.zeros((3, 2 * ratio + 1))
            else:
                wind = np.column_stack([vehicle.gusts.wind(t + h) for h in halves])
            eta_s = np.broadcast_to(eta_s, (B, 3))
            om_s = np.broadcast_to(om_s, (B, 3))
            u4 = np.broadcast_to(u4, (B,))
            out = fn.call([ca.DM(x.T), ca.DM(sigma.T), ca.DM(eta_s.T), ca.DM(om_s.T),
                           ca.DM(u4[None, :]), ca.DM(np.tile(wind, (1, B)))])
            x_new = np.asarray(out[0]).T.reshape(B, 12)
            sig_new = np.asarray(out[1]).T.reshape(B, 4)
            cmd0 = np.asarray(out[2]).T.reshape(B, 4)
        else:
            x_new, sig_new, cmd0 = _numpy_block(vehicle, controller, t, x, sigma, dt, ratio)
        if j == 0 or vehicle.rotor_time_constant == 0:
            SIG[:, j] = sigma if vehicle.rotor_time_constant > 0 else cmd0
        x, sigma = x_new, sig_new
        if not np.all(np.isfinite(x)):
            raise FloatingPointError(f"the simulation diverged before t = {T[j + 1]:.3f} s")
        X[:, j + 1] = x
        SIG[:, j + 1] = sigma
        history.append(x)
        history.pop(0)
    if vehicle.rotor_time_constant == 0:
        # Instant rotors: the speed stored at an instant is the command issued then.
        controller.update_outer(T[-1], history[0])
        SIG[:, -1] = _inner_numpy(controller, vehicle, x)
    U = (SIG ** 2) @ vehicle.W.T
    return Flight(T, X, U, SIG)


def _numpy_block(vehicle, controller, t, x, sigma, dt, steps):
    cmd0 = None
    for k in range(steps):
        cmd = _inner_numpy(controller, vehicle, x)
        cmd0 = cmd if cmd0 is None else cmd0
        tk = t + k * dt
        k1x, k1s = vehicle.derivatives(tk, x, sigma, cmd)
        k2x, k2s = vehicle.derivatives(tk + dt / 2, x + dt / 2 * k1x, sigma + dt / 2 * k1s, cmd)
        k3x, k3s = vehicle.derivatives(tk + dt / 2, x + dt / 2 * k2x, sigma + dt / 2 * k2s, cmd)
        k4x, k4s = vehicle.derivatives(tk + dt, x + dt * k3x, sigma + dt * k3s, cmd)
        x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        sigma = sigma + dt / 6 * (k1s + 2 * k2s + 2 * k3s + k4s)
        sigma = vehicle.clip_speeds(sigma) if vehicle.rotor_time_constant > 0 else cmd
    return x, sigma, cmd0
