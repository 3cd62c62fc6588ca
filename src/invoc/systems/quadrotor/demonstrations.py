"""Pilot demonstrations of the flight task of section 5.3, recorded like motion capture.

Without a pilot and a lab, a demonstration is made the way the dissertation's
were, only simulated end to end:

1. **Intent**: the pilot means to fly the optimal flight of a cost he cannot
   state, here the 16 features of eq. (5.11) with hidden weights
   :data:`PILOT_WEIGHTS`, solved on the nominal model from where the vehicle
   happens to hover to hover at the goal (2 m along ``x``, 3 s).
2. **Execution**: he flies it on the *mismatched* vehicle (rotor lag,
   parameter errors, drag: :func:`~.vehicle.mismatched_vehicle`): the
   intended attitude, body rates and thrust go to the inner loop as
   feedforward (a pilot's practised stick motion), corrected by position
   feedback on the deviation from the intent seen with a reaction delay,
   with an unsteady hand (a smooth random acceleration, an
   Ornstein-Uhlenbeck process); after the horizon he holds hover.
3. **Recording**: position and yaw at 50 Hz with Gaussian noise (an
   Optitrack-like system: about a millimetre, a few milliradians), from
   half a second before the manoeuvre (he hovers at the start) to half a
   second after it, as a motion-capture take does: the splines of the
   flatness reconstruction then have no ends inside the manoeuvre (their
   end wiggle puts tens of degrees of error into the attitude there).

The learner sees only the records.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...observe.samples import Samples
from ...trajectory import Trajectory
from .control import HierarchicalController, OpenLoopAttitude, PositionLQR
from .model import hover_guess, hover_state, problem
from .simulate import Flight, simulate
from .vehicle import Vehicle, mismatched_vehicle

__all__ = ["PILOT_WEIGHTS", "GOAL", "HORIZON", "PilotModel", "Demonstration",
           "demonstrations", "intended_flight", "perturbed_starts", "MOCAP_NOISE"]

#: The pilot's hidden weights on the features of eq. (5.11), in BASIS_NAMES order.
PILOT_WEIGHTS = np.array([1.0, 1.0, 2.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.5, 0.01, 0.01, 0.02,
                          200.0, 200.0, 100.0, 0.02])
#: The task: from hover at the origin to hover 2 m along x, in 3 s (section 5.3).
GOAL = np.array([2.0, 0.0, 0.0])
HORIZON = 3.0
#: Motion-capture noise: position (m) and yaw (rad) standard deviations.
MOCAP_NOISE = (1e-3, 3e-3)


def intended_flight(x0, weights=PILOT_WEIGHTS, *, goal=GOAL, tf: float = HORIZON,
                    intervals: int = 30, degree: int = 6) -> Trajectory:
    """The optimal flight of ``weights`` on the nominal model from ``x0`` to hover at ``goal``."""
    from ...forward import solve_forward
    prob = problem(goal=goal, tf=tf, terminal="fixed")
    xf = hover_state(goal)
    return solve_forward(prob, weights, x0, xf, intervals=intervals, degree=degree,
                         warm_start=hover_guess(prob, x0, xf))


class PilotModel:
    """The pilot's corrections: position feedback on the deviation from his intent,
    with an unsteady hand (corrective accelerations, for :class:`OpenLoopAttitude`).

    Parameters
    ----------
    intent : Trajectory
        The flight he means to fly (states in A.9 order).
    rng : numpy.random.Generator
    hand_noise : float
        Stationary standard deviation of the acceleration error, m/s^2.
    hand_time : float
        Its correlation time, s.
    """

    def __init__(self, intent: Trajectory, rng: np.random.Generator, *,
                 hand_noise: float = 0.3, hand_time: float = 0.3):
        self.intent, self.rng = intent, rng
        self.sigma, self.tau = float(hand_noise), float(hand_time)
        t0, tf = intent.t0, intent.tf

        def reference(t):
            tc = min(max(t, t0), tf)
            x = intent.state_at(tc)
            return x[:3], x[3:6], np.zeros(3), x[8]

        self.tracker = PositionLQR(reference)
        self._noise, self._last = None, None

    def __call__(self, t: float, x: np.ndarray):
        a, yaw = self.tracker(t, x)
        if self._noise is None or self._last is None or t <= self._last:
            self._noise = self.sigma * self.rng.standard_normal(a.shape)
        else:
            # Exact Ornstein-Uhlenbeck update over the outer period.
            rho = np.exp(-(t - self._last) / self.tau)
            self._noise = (rho * self._noise + self.sigma * np.sqrt(1 - rho ** 2)
                           * self.rng.standard_normal(a.shape))
        self._last = t
        return a + self._noise, yaw


def _setpoints(intent: Trajectory):
    def schedule(t):
        x, u = intent.state_at(t), intent.input_at(t)
        return np.array([*x[6:12], u[3]])
    return schedule


@dataclass
class Demonstration:
    """One demonstration: what the learner sees (``record``) and what it does not.

    ``record`` spans ``[-margin, tf + margin]`` (hover before and after);
    :attr:`maneuver` is its part on the problem's horizon ``[0, tf]``.
    """

    record: Samples          # position and yaw at 50 Hz with noise
    flight: Flight           # the true flight on [0, tf + margin] (for validation only)
    intent: Trajectory       # the pilot's intended optimal flight
    horizon: float = HORIZON

    @property
    def maneuver(self) -> Samples:
        t = self.record.t
        sel = (t >= -1e-9) & (t <= self.horizon + 1e-9)
        return Samples(t[sel], self.record.values[sel], self.record.channels)

    def reconstruct(self, noise=None, params=None) -> Trajectory:
        """The flatness reconstruction on ``[0, tf]`` from the whole record."""
        from .flatness import flat_trajectory
        from .model import NOMINAL
        noise = (*(MOCAP_NOISE[0],) * 3, MOCAP_NOISE[1]) if noise is None else noise
        r = self.record
        return flat_trajectory(r.t, r.values[:, :3], r.values[:, 3], noise=noise,
                               params=NOMINAL if params is None else params,
                               window=(0.0, self.horizon))


def perturbed_starts(count: int, rng: np.random.Generator, *, position: float = 0.1,
                     yaw: float = 0.1, velocity: float = 0.0, attitude: float = 0.0,
                     rates: float = 0.0, around=None) -> np.ndarray:
    """``count`` initial states around hover at ``around`` (default the origin),
    independent Gaussian offsets with the given standard deviations, (count, 12)."""
    x = np.tile(hover_state() if around is None else np.asarray(around, float), (count, 1))
    x[:, :3] += position * rng.standard_normal((count, 3))
    x[:, 3:6] += velocity * rng.standard_normal((count, 3))
    x[:, 6:8] += attitude * rng.standard_normal((count, 2))
    x[:, 8] += yaw * rng.standard_normal(count)
    x[:, 9:12] += rates * rng.standard_normal((count, 3))
    return x


def demonstrations(count: int = 5, *, seed: int = 0, vehicle: Vehicle | None = None,
                   weights=PILOT_WEIGHTS, goal=GOAL, tf: float = HORIZON,
                   reaction_delay: float = 0.1, hand_noise: float = 0.3,
                   mocap_noise=MOCAP_NOISE, start_spread=(0.1, 0.1),
                   margin: float = 0.5, attitude_bandwidth=(25.0, 25.0, 8.0),
                   outer_rate: float = 100.0) -> list[Demonstration]:
    """Simulated pilot demonstrations of the 2 m translation (section 5.3).

    Parameters
    ----------
    count : int
        Number of flights.
    seed : int or sequence of int
        Seeds the starts, the pilot's hand and the recording noise
        (``numpy.random.default_rng(seed)``).
    vehicle : Vehicle, optional
        Default :func:`~.vehicle.mismatched_vehicle` without wind.
    weights : (16,) array_like
        The pilot's hidden weights.
    goal, tf
        The task.
    reaction_delay : float
        Age of what the pilot sees, s.
    hand_noise : float
        Acceleration noise of his hand, m/s^2.
    mocap_noise : (float, float)
        Recording noise of position (m) and yaw (rad).
    start_spread : (float, float)
        Standard deviations of the hover he starts from: position (m), yaw (rad).
    margin : float
        Seconds of hover recorded before and after the manoeuvre.
    attitude_bandwidth : (3,) float
        Of the inner attitude loop that executes the pilot's intended attitude
        (:class:`~.control.HierarchicalController`); with ``outer_rate`` (how
        often his set points and corrections reach it, Hz) this sets how
        tightly the flight follows his intent: the defaults are the vehicle's
        own controller at 100 Hz.

    Returns
    -------
    list of Demonstration
    """
    rng = np.random.default_rng(seed)
    vehicle = mismatched_vehicle() if vehicle is None else vehicle
    starts = perturbed_starts(count, rng, position=start_spread[0], yaw=start_spread[1])
    out = []
    for x0 in starts:
        intent = intended_flight(x0, weights, goal=goal, tf=tf)
        pilot = PilotModel(intent, rng, hand_noise=hand_noise)
        flight = simulate(vehicle, HierarchicalController(
            OpenLoopAttitude(_setpoints(intent), tf, goal, feedback=pilot),
            attitude_bandwidth=attitude_bandwidth), x0, tf + margin,
            outer_rate=outer_rate, outer_delay=reaction_delay)
        rec = flight.record(0.02, position_noise=mocap_noise[0], yaw_noise=mocap_noise[1],
                            seed=rng.integers(2 ** 32))[0]
        # The hover before take-off: the vehicle rests at x0.
        n_pre = int(round(margin / 0.02))
        t_pre = -0.02 * np.arange(n_pre, 0, -1)
        pre = np.tile(np.r_[x0[:3], x0[8]], (n_pre, 1))
        pre[:, :3] += mocap_noise[0] * rng.standard_normal((n_pre, 3))
        pre[:, 3] += mocap_noise[1] * rng.standard_normal(n_pre)
        rec = Samples(np.r_[t_pre, rec.t], np.vstack([pre, rec.values]), rec.channels)
        out.append(Demonstration(rec, flight, intent, tf))
    return out
