"""The time-optimal baseline of section 5.4 (the ETH Zurich method).

The planar model (5.16): state ``x = (q1, q3, v1, v3, theta)`` (horizontal
and vertical position, z down, velocities, pitch), input
``u = (omega, F)`` (pitch rate and total thrust) with the bounds (5.17)
``|omega| <= omega_max``, ``F_min <= F <= F_max``:

.. math::

    \\dot q = v,\\quad \\dot v = (0, g) - (F / m)(\\sin\\theta, \\cos\\theta),
    \\quad \\dot\\theta = \\omega .

Pontryagin's principle for minimum time (5.19-5.32): with
``H = 1 + p^T f`` the costates are ``p1 = c1, p2 = c2, p3 = c3 - c1 t,
p4 = c4 - c2 t`` (5.22) and ``p5' = (F/m)(p3 cos theta - p4 sin theta)``
(5.23 with the sine and cosine in their right places, see REFERENCE.md);
``omega = -omega_max sign(p5)`` off singular arcs (5.29) and, since ``F``
enters ``H`` as ``-Phi F / m`` with ``Phi = p3 sin theta + p4 cos theta``,
``F = F_max`` where ``Phi > 0``, else ``F_min`` (eq. 5.32 prints the
inequality the other way round; minimizing 5.20 gives this one).  The final
time is free, so ``H = 0`` throughout.

The method, step by step (a function each):

1. :func:`switching_time_optimization` (5.33): bang-bang schedules
   ``(initial inputs, switching times, T)`` whose simulated final state
   meets the goal, by least squares on the weighted terminal error (the
   simulation is exact: piecewise-constant inputs integrate in closed form,
   :func:`propagate`).
2. :func:`fit_costates` (5.34-5.37): the costate parameters ``c`` by linear
   least squares from ``p5 = 0`` at the pitch switches (``p5`` from
   ``H = 0``), integrals of ``p5'`` over arcs, and ``Phi = 0`` at the thrust
   switches; a small residual certifies the schedule as an extremal.
3. :func:`refine` : the schedule as a warm start of the collocation solver
   with free final time and input bounds.
4. :func:`iterative_learning_control` (5.38-5.40): the schedule flown open
   loop on the (mismatched) 3-D vehicle; a finite-difference Jacobian of
   the terminal error in the switching times and ``T`` corrects them flight
   after flight.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from .model import NOMINAL

__all__ = ["PlanarModel", "BangBangSchedule", "propagate", "switching_time_optimization",
           "schedule_from_trajectory", "polish_schedule",
           "CostateFit", "fit_costates", "extremal", "refine", "planar_problem",
           "SingularArcs", "singular_arcs",
           "ILCResult", "iterative_learning_control", "fly_schedule", "terminal_error"]


@dataclass(frozen=True)
class PlanarModel:
    """The planar quadrotor of eq. (5.16) with the bounds of eq. (5.17).

    Defaults: the A.8 mass, pitch rate up to 6 rad/s, thrust between 0.5 and
    1.8 times the hover thrust (the pitch-rate limit leaves the inner loop a
    margin of four in bandwidth; 1.8 m g keeps the rotors below 80% of
    their top speed on the mismatched vehicle).
    """

    mass: float = NOMINAL.mass
    gravity: float = NOMINAL.gravity
    pitch_rate_max: float = 3.0
    thrust_min: float = 0.5 * NOMINAL.mass * NOMINAL.gravity
    thrust_max: float = 1.8 * NOMINAL.mass * NOMINAL.gravity

    def dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``f(x (..., 5), u (..., 2)) -> (..., 5)``."""
        th, F = x[..., 4], u[..., 1]
        a = F / self.mass
        return np.stack([x[..., 2], x[..., 3], -a * np.sin(th), self.gravity - a * np.cos(th),
                         u[..., 0]], axis=-1)


@dataclass(frozen=True)
class BangBangSchedule:
    """A bang-bang control: each input starts at a bound and flips at its switching times.

    Attributes
    ----------
    pitch_sign0 : +1 or -1
        ``omega(0) = pitch_sign0 * omega_max``.
    thrust_high0 : bool
        ``F(0) = F_max`` if True, else ``F_min``.
    pitch_switches, thrust_switches : tuple of float
        Increasing switching times in ``(0, T)``.
    T : float
        Final time.
    """

    pitch_sign0: int
    thrust_high0: bool
    pitch_switches: tuple
    thrust_switches: tuple
    T: float

    @property
    def parameters(self) -> np.ndarray:
        """``P = (pitch switches, thrust switches, T)``, the ILC's parameter vector."""
        return np.array([*self.pitch_switches, *self.thrust_switches, self.T])

    def with_parameters(self, P) -> "BangBangSchedule":
        P = np.asarray(P, float)
        n1 = len(self.pitch_switches)
        n2 = len(self.thrust_switches)
        return replace(self, pitch_switches=tuple(np.sort(P[:n1])),
                       thrust_switches=tuple(np.sort(P[n1:n1 + n2])), T=float(P[-1]))

    def inputs(self, t, model: PlanarModel) -> np.ndarray:
        """``(omega, F)`` at times ``t``: (len(t), 2); right-continuous at switches."""
        t = np.atleast_1d(np.asarray(t, float))
        k1 = np.searchsorted(np.asarray(self.pitch_switches), t, side="right")
        k2 = np.searchsorted(np.asarray(self.thrust_switches), t, side="right")
        omega = self.pitch_sign0 * (-1.0) ** k1 * model.pitch_rate_max
        high = (k2 % 2 == 0) == bool(self.thrust_high0)
        F = np.where(high, model.thrust_max, model.thrust_min)
        return np.column_stack([omega, F])

    def segments(self) -> np.ndarray:
        """Break times ``0 = s_0 < ... < s_K = T`` between which both inputs are constant."""
        s = np.concatenate([[0.0], self.pitch_switches, self.thrust_switches, [self.T]])
        s = np.clip(s, 0.0, self.T)
        return np.unique(s)


def _segment(x0: np.ndarray, omega: float, F: float, tau: np.ndarray,
             model: PlanarModel) -> np.ndarray:
    """Closed-form solution of (5.16) for constant inputs: ``x0 (5,), tau (S,) -> (S, 5)``."""
    q1, q3, v1, v3, th0 = x0
    g, a = model.gravity, F / model.mass
    th = th0 + omega * tau
    s0, c0 = np.sin(th0), np.cos(th0)
    if abs(omega) * max(float(np.max(tau, initial=0.0)), 1e-12) < 1e-9:
        # No rotation: constant tilt.
        V1 = v1 - a * s0 * tau
        V3 = v3 + (g - a * c0) * tau
        Q1 = q1 + v1 * tau - 0.5 * a * s0 * tau ** 2
        Q3 = q3 + v3 * tau + 0.5 * (g - a * c0) * tau ** 2
    else:
        w = omega
        st, ct = np.sin(th), np.cos(th)
        V1 = v1 + a / w * (ct - c0)
        V3 = v3 + g * tau - a / w * (st - s0)
        Q1 = q1 + v1 * tau + a / w * ((st - s0) / w - tau * c0)
        Q3 = q3 + v3 * tau + 0.5 * g * tau ** 2 - a / w * (-(ct - c0) / w - tau * s0)
    return np.column_stack([Q1, Q3, V1, V3, th])


def propagate(schedule: BangBangSchedule, x0, model: PlanarModel = PlanarModel(),
              t=None) -> np.ndarray:
    """Exact state under a bang-bang schedule.

    Returns the final state ``(5,)``, or the states at the times ``t`` in
    ``[0, T]`` as ``(len(t), 5)``.
    """
    x = np.asarray(x0, float).copy()
    seg = schedule.segments()
    tq = None if t is None else np.atleast_1d(np.asarray(t, float))
    out = None if tq is None else np.empty((tq.size, 5))
    for a, b in zip(seg[:-1], seg[1:]):
        om, F = schedule.inputs([0.5 * (a + b)], model)[0]
        if tq is not None:
            last = b == seg[-1]
            sel = (tq >= a) & ((tq < b) | (last & (tq <= b)))
            if np.any(sel):
                out[sel] = _segment(x, om, F, tq[sel] - a, model)
        x = _segment(x, om, F, np.array([b - a]), model)[0]
    return x if tq is None else out


#: Default terminal weights of eq. (5.33): position (m), velocity (m/s), pitch (rad).
DEFAULT_TERMINAL_WEIGHTS = (1.0, 1.0, 0.3, 0.3, 0.3)


def switching_time_optimization(x0, xf, model: PlanarModel = PlanarModel(), *,
                                structures=None, weights=DEFAULT_TERMINAL_WEIGHTS,
                                T_guess: float | None = None, tol: float = 1e-10,
                                seed: int = 0, starts: int = 3) -> BangBangSchedule:
    """Switching-time optimization (5.33): a bang-bang schedule from ``x0`` to ``xf``.

    Parameters
    ----------
    x0, xf : (5,) array_like
        Initial and goal planar states.
    model : PlanarModel
    structures : sequence of (pitch_sign0, thrust_high0, n_pitch, n_thrust), optional
        Candidate switching structures.  Default: the pitch rate flipping 2 or
        4 times from either sign, the thrust starting at either bound with 0,
        2 or 4 flips (a rest-to-rest translation needs at least as many
        parameters as terminal conditions, five).
    weights : (5,) array_like
        Diagonal of ``W`` in (5.33).
    T_guess : float, optional
        Initial final time; default from a constant-tilt estimate.
    tol : float
        A candidate counts as a solution when its terminal error ``sqrt(J_res)``
        is below ``sqrt(tol)``.
    seed, starts : int
        Random restarts per structure (the problem is small and non-convex).

    Returns
    -------
    BangBangSchedule
        The feasible schedule of least final time.

    Raises
    ------
    RuntimeError
        If no candidate meets the goal.
    """
    x0 = np.asarray(x0, float)
    xf = np.asarray(xf, float)
    w = np.sqrt(np.asarray(weights, float))
    if structures is None:
        structures = [(s, hi, n1, n2) for s in (-1, 1) for hi in (True, False)
                      for n1 in (2, 4) for n2 in (0, 2, 4) if n1 + n2 + 1 >= 5]
    if T_guess is None:
        dist = np.hypot(*(xf[:2] - x0[:2]))
        T_guess = 2.0 * np.sqrt(max(dist, 0.1) / (0.5 * model.gravity))
    rng = np.random.default_rng(seed)
    best = None
    for sign0, high0, n1, n2 in structures:
        def unpack(z):
            T = z[-1]
            s1 = np.sort(z[:n1]) * T
            s2 = np.sort(z[n1:n1 + n2]) * T
            return BangBangSchedule(int(sign0), bool(high0), tuple(s1), tuple(s2), float(T))

        def resid(z):
            return w * (propagate(unpack(z), x0, model) - xf)

        for k in range(starts):
            z0 = np.concatenate([np.sort(rng.uniform(0.05, 0.95, n1)),
                                 np.sort(rng.uniform(0.2, 0.8, n2)),
                                 [T_guess * rng.uniform(0.7, 1.4)]])
            lo = np.concatenate([np.zeros(n1 + n2), [1e-3]])
            hi = np.concatenate([np.ones(n1 + n2), [10 * T_guess]])
            sol = least_squares(resid, z0, bounds=(lo, hi), xtol=1e-14, ftol=1e-14,
                                gtol=1e-14, max_nfev=200)
            if 2 * sol.cost < tol:
                cand = unpack(sol.x)
                if best is None or cand.T < best.T - 1e-9:
                    best = cand
    if best is None:
        raise RuntimeError("switching-time optimization found no bang-bang schedule meeting "
                           "the goal; try other structures or a longer T_guess")
    return best


@dataclass
class CostateFit:
    """The costate parameters of eqs. (5.34)-(5.37) and what they say.

    Attributes
    ----------
    c : (4,) ndarray
        ``(c1, c2, c3, c4)``.
    residual : float
        RMS of ``A c - r``, relative to the RMS of ``r``.
    A, r : ndarray
        The stacked linear system.
    pitch_switches, thrust_switches : ndarray
        Where the fitted ``p5`` and ``Phi`` change sign along the trajectory.
    structure_matches : bool
        Whether the controls the fitted costates prescribe (signs of ``p5``
        and ``Phi``) have the schedule's switching structure.
    """

    c: np.ndarray
    residual: float
    A: np.ndarray
    r: np.ndarray
    pitch_switches: np.ndarray
    thrust_switches: np.ndarray
    structure_matches: bool
    p5: object = field(repr=False, default=None)
    Phi: object = field(repr=False, default=None)


def _hamiltonian_terms(t, x, u, model):
    """``N(t) = 1 + a(t) . c`` with ``p5 = -N / omega`` (from H = 0): returns ``a (S, 4)``."""
    g, m = model.gravity, model.mass
    th, F = x[:, 4], u[:, 1]
    fs, fc = -np.sin(th) * F / m, g - np.cos(th) * F / m
    return np.column_stack([x[:, 2] - t * fs, x[:, 3] - t * fc, fs, fc])


def _pdot5_terms(t, x, u, model):
    """``p5' = b(t) . c``: (S, 4)."""
    th, F = x[:, 4], u[:, 1]
    k = F / model.mass
    return np.column_stack([-t * k * np.cos(th), t * k * np.sin(th), k * np.cos(th),
                            -k * np.sin(th)])


def _phi_terms(t, x):
    th = x[:, 4]
    return np.column_stack([-t * np.sin(th), -t * np.cos(th), np.sin(th), np.cos(th)])


def fit_costates(schedule: BangBangSchedule, x0, model: PlanarModel = PlanarModel(), *,
                 arcs_per_segment: int = 3, points: int = 200) -> CostateFit:
    """Costate parameters ``c`` of a bang-bang schedule by least squares (5.34-5.37).

    Equations, all linear in ``c``: ``p5 = 0`` at each pitch switch (``p5``
    from ``H = 0``); ``p5(b) - p5(a) = integral_a^b p5' dt`` over
    ``arcs_per_segment`` sub-intervals of every segment of constant inputs
    (Gauss-Legendre quadrature, exact to rounding for these smooth
    integrands); ``Phi = 0`` at each thrust switch.  Along an arc of
    constant inputs ``H`` is constant, so the integral conditions hold for
    any ``c``: they are kept as in the dissertation, but the switches carry
    the information, and at least four (pitch switches among them) are
    needed.

    Raises
    ------
    ValueError
        If the switches determine fewer than the four parameters.

    Returns
    -------
    CostateFit
        With the switching structure the fitted costates prescribe, found on
        a grid of ``points`` per segment and refined by bisection.
    """
    x0 = np.asarray(x0, float)
    rows, rhs = [], []
    eps = 1e-12
    for ts in schedule.pitch_switches:
        xs = propagate(schedule, x0, model, [ts])
        us = schedule.inputs([ts], model)
        rows.append(_hamiltonian_terms(np.array([ts]), xs, us, model)[0])
        rhs.append(-1.0)
    gl_x, gl_w = np.polynomial.legendre.leggauss(12)
    seg = schedule.segments()
    for a0, b0 in zip(seg[:-1], seg[1:]):
        edges = np.linspace(a0, b0, arcs_per_segment + 1)
        for a, b in zip(edges[:-1], edges[1:]):
            ti = np.array([a + eps * (b - a), b - eps * (b - a)])
            xi = propagate(schedule, x0, model, ti)
            ui = schedule.inputs([0.5 * (a + b)] * 2, model)
            Na, Nb = _hamiltonian_terms(ti, xi, ui, model)
            om = ui[0, 0]
            tq = 0.5 * (a + b) + 0.5 * (b - a) * gl_x
            xq = propagate(schedule, x0, model, tq)
            uq = schedule.inputs(np.full_like(tq, 0.5 * (a + b)), model)
            integral = (0.5 * (b - a) * gl_w) @ _pdot5_terms(tq, xq, uq, model)
            # -(1 + Nb c)/om + (1 + Na c)/om = integral . c
            rows.append((Na - Nb) / om - integral)
            rhs.append(0.0)
    for ts in schedule.thrust_switches:
        xs = propagate(schedule, x0, model, [ts])
        rows.append(_phi_terms(np.array([ts]), xs)[0])
        rhs.append(0.0)
    if not schedule.pitch_switches:
        raise ValueError("fit_costates needs at least one pitch switch: without one, H = 0 "
                         "does not fix the scale of the costates")
    A, r = np.array(rows), np.array(rhs)
    c, _, rank, _ = np.linalg.lstsq(A, r, rcond=1e-8)
    if rank < 4:
        # Within an arc the integral conditions (5.34) hold for any c (H is
        # constant along it), so only the switches carry information.
        raise ValueError(f"the schedule's {len(schedule.pitch_switches)} pitch and "
                         f"{len(schedule.thrust_switches)} thrust switches determine only "
                         f"{rank} of the 4 costate parameters")
    res = float(np.sqrt(np.mean((A @ c - r) ** 2)) / np.sqrt(np.mean(r ** 2)))

    def p5(t):
        t = np.atleast_1d(np.asarray(t, float))
        x = propagate(schedule, x0, model, t)
        u = schedule.inputs(t, model)
        return -(1.0 + _hamiltonian_terms(t, x, u, model) @ c) / u[:, 0]

    def Phi(t):
        t = np.atleast_1d(np.asarray(t, float))
        return _phi_terms(t, propagate(schedule, x0, model, t)) @ c

    # Where p5 and Phi change sign along [0, T] (p5 from H = 0 is continuous
    # exactly when the switching conditions hold), refined by bisection.
    def zeros(fun):
        tt = np.linspace(0.0, schedule.T, points * (len(seg) - 1) + 1)
        tt = tt[~np.isin(tt, seg)]
        v = np.sign(fun(tt))
        found = []
        for i in np.flatnonzero(v[:-1] != v[1:]):
            lo, hi, s_lo = tt[i], tt[i + 1], v[i]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if np.sign(fun([mid])[0]) == s_lo:
                    lo = mid
                else:
                    hi = mid
            found.append(0.5 * (lo + hi))
        return np.array(found)

    pz, fz = zeros(p5), zeros(Phi)
    # The structure matches when the prescribed controls switch where the
    # schedule does and nowhere else (a tolerance of 1e-6 T on the times).
    tol_t = 1e-6 * schedule.T
    matches = bool(
        pz.size == len(schedule.pitch_switches) and fz.size == len(schedule.thrust_switches)
        and np.all(np.abs(pz - np.asarray(schedule.pitch_switches)) < tol_t)
        and np.all(np.abs(fz - np.asarray(schedule.thrust_switches)) < tol_t)
        and bool(np.all((Phi(tt_mid := 0.5 * (seg[:-1] + seg[1:])) > 0)
                        == (schedule.inputs(tt_mid, model)[:, 1] == model.thrust_max))))
    return CostateFit(c, res, A, r, pz, fz, matches, p5, Phi)


def extremal(c, x0, T: float, model: PlanarModel = PlanarModel(), *,
             pitch_sign0: int | None = None) -> BangBangSchedule:
    """The bang-bang extremal of given costate parameters ``c`` from ``x0`` over ``[0, T]``.

    Integrates the state and ``p5`` under the minimum-principle controls
    (5.29, and 5.32 with its inequality corrected) with events at the zeros of ``p5`` and ``Phi``; ``p5(0)``
    comes from ``H = 0`` (its magnitude) and ``pitch_sign0`` (the sign of
    ``omega(0)``; by default the one that makes ``H = 0`` solvable).  The
    result is an exact extremal of the time-optimal problem to the state it
    reaches at ``T``: a reference for :func:`fit_costates`.

    Raises
    ------
    ValueError
        If ``H = 0`` has no solution at ``t = 0`` for these ``c`` (the
        constant part of ``H`` must be positive), or an arc is singular.
    """
    c = np.asarray(c, float)
    x0 = np.asarray(x0, float)
    m, g = model.mass, model.gravity

    def thrust(t, x):
        Phi = (c[2] - c[0] * t) * np.sin(x[4]) + (c[3] - c[1] * t) * np.cos(x[4])
        return model.thrust_max if Phi > 0 else model.thrust_min

    F0 = thrust(0.0, x0)
    N0 = 1.0 + _hamiltonian_terms(np.zeros(1), x0[None], np.array([[0.0, F0]]), model)[0] @ c
    if not N0 > 0:
        raise ValueError(f"H = 0 has no bang-bang solution at t = 0 for c = {c} "
                         f"(1 + p^T f without the pitch term is {N0:.3g} <= 0)")
    # p5 omega = -N0 with omega = -omega_max sign(p5): |p5| = N0 / omega_max.
    s = -1 if pitch_sign0 is None else int(pitch_sign0)    # sign of omega(0)
    p50 = -s * N0 / model.pitch_rate_max

    def rhs(t, z):
        x, p5 = z[:5], z[5]
        om = -np.sign(p5) * model.pitch_rate_max
        F = thrust(t, x)
        p3, p4 = c[2] - c[0] * t, c[3] - c[1] * t
        return np.concatenate([model.dynamics(x, np.array([om, F])),
                               [(F / m) * (p3 * np.cos(x[4]) - p4 * np.sin(x[4]))]])

    def ev_p5(t, z):
        return z[5]

    def ev_phi(t, z):
        return (c[2] - c[0] * t) * np.sin(z[4]) + (c[3] - c[1] * t) * np.cos(z[4])

    pitch, thr = [], []
    t, z = 0.0, np.concatenate([x0, [p50]])
    om0, F0 = -np.sign(p50), F0
    while t < T:
        sol = solve_ivp(rhs, (t, T), z, events=(ev_p5, ev_phi), rtol=1e-12, atol=1e-13,
                        method="DOP853")
        t_ev = [e[0] for e in sol.t_events if e.size and e[0] > t + 1e-12]
        if not t_ev:
            break
        te = min(t_ev)
        which = int(np.argmin([e[0] if e.size and e[0] > t + 1e-12 else np.inf
                               for e in sol.t_events]))
        z = sol.sol(te) if sol.sol is not None else sol.y_events[which][0]
        z = np.asarray(sol.y_events[which][0], float)
        (pitch if which == 0 else thr).append(te)
        # Step just past the switch so the new sign holds.
        z = z + 1e-12 * rhs(te, z)
        t = te + 1e-12
    del g, om0
    return BangBangSchedule(s, F0 == model.thrust_max, tuple(pitch), tuple(thr), float(T))


def planar_problem(model: PlanarModel = PlanarModel(), tf_bounds=(0.2, 5.0)):
    """Eq. (5.19) as an :class:`~invoc.OptimalControlProblem`: cost ``1``, free final time."""
    import casadi as ca

    from ...problem import OptimalControlProblem
    m, g = model.mass, model.gravity

    def f(t, x, u):
        return [x[2], x[3], -u[1] / m * ca.sin(x[4]), g - u[1] / m * ca.cos(x[4]), u[0]]

    return OptimalControlProblem(
        f, lambda t, x, u: [1.0 + 0.0 * t], 5, 2, "free", tf_bounds=tf_bounds,
        terminal="fixed",
        input_bounds=([-model.pitch_rate_max, model.thrust_min],
                      [model.pitch_rate_max, model.thrust_max]),
        state_names=["q1", "q3", "v1", "v3", "theta"], input_names=["omega", "F"],
        basis_names=["1"], name="planar_quadrotor_time_optimal")


def refine(schedule: BangBangSchedule, x0, xf, model: PlanarModel = PlanarModel(), *,
           intervals: int = 40, degree: int = 4, ipopt_options: dict | None = None):
    """Refine a bang-bang schedule with the collocation solver (step 3 of section 5.4).

    The time-optimal problem (5.19) with free final time and the input bounds
    (5.17), warm-started from the schedule's trajectory.  Returns the
    :class:`~invoc.Trajectory` (its ``tf`` is the refined minimum time).
    """
    from ...forward import solve_forward
    from ...trajectory import Trajectory
    prob = planar_problem(model, tf_bounds=(0.5 * schedule.T, 2.0 * schedule.T))
    t = np.linspace(0.0, schedule.T, 400)
    guess = Trajectory(t, propagate(schedule, x0, model, t), schedule.inputs(t, model))
    opts = {"max_iter": 500}
    opts.update(ipopt_options or {})
    return solve_forward(prob, [1.0], np.asarray(x0, float), np.asarray(xf, float),
                         intervals=intervals, degree=degree, warm_start=guess,
                         ipopt_options=opts)


@dataclass
class SingularArcs:
    """Where a refined time-optimal trajectory's pitch rate leaves its bounds.

    Attributes
    ----------
    intervals : list of (float, float)
        Arcs on which ``|omega| < (1 - tol) omega_max``.
    fraction : float
        Share of ``[0, T]`` they cover.
    pitch_deviation : float
        Largest ``|theta - arctan(p3 / p4)|`` (eq. 5.27, costates of the
        trajectory) inside the arcs, away from their ends by ``margin``, rad.
    rate_deviation : float
        Largest ``|omega - omega_singular|`` there (eq. 5.28 with ``c`` read
        off the costates: ``c1 = p1, c2 = p2, c3 = p3 + c1 t, c4 = p4 + c2 t``),
        rad/s.
    """

    intervals: list
    fraction: float
    pitch_deviation: float
    rate_deviation: float


def singular_arcs(traj, model: PlanarModel = PlanarModel(), *, tol: float = 0.02,
                  margin: float = 0.05, samples: int = 2000) -> SingularArcs:
    """Singular pitch arcs (eqs. 5.26-5.28) of a refined trajectory with costates.

    Switching-time optimization (:func:`switching_time_optimization`,
    :func:`polish_schedule`) parametrizes bang-bang schedules only; this
    says whether the refined optimum has arcs it cannot represent and checks
    them against the closed forms of the minimum principle: on a singular arc
    ``p5 = 0`` and the pitch follows ``arctan(p3 / p4)``.
    """
    t = np.linspace(traj.t0, traj.tf, samples)
    x, u, p = traj.state_at(t), traj.input_at(t), traj.costate_at(t)
    inside = np.abs(u[:, 0]) < (1.0 - tol) * model.pitch_rate_max
    edges = np.flatnonzero(np.diff(np.r_[0, inside.astype(int), 0]))
    intervals = [(float(t[a]), float(t[b - 1])) for a, b in zip(edges[::2], edges[1::2])]
    core = np.zeros_like(inside)
    for a, b in intervals:
        core |= (t > a + margin) & (t < b - margin)
    if not core.any():
        return SingularArcs(intervals, float(inside.mean()), float("nan"), float("nan"))
    th = np.arctan2(p[:, 2], p[:, 3])
    # The ratio fixes theta modulo pi; take the branch nearer the trajectory's.
    d = np.angle(np.exp(1j * (x[:, 4] - th)))
    d = np.minimum(np.abs(d), np.abs(np.angle(np.exp(1j * (x[:, 4] - th - np.pi)))))
    c1, c2 = p[:, 0], p[:, 1]
    c3, c4 = p[:, 2] + c1 * t, p[:, 3] + c2 * t
    den = (c1 ** 2 + c2 ** 2) * t ** 2 - 2 * (c1 * c3 + c2 * c4) * t + c3 ** 2 + c4 ** 2
    omega = (c3 * c2 - c1 * c4) / den
    return SingularArcs(intervals, float(inside.mean()), float(d[core].max()),
                        float(np.abs(u[core, 0] - omega[core]).max()))


def _to_3d(x2: np.ndarray) -> np.ndarray:
    """A planar state ``(q1, q3, v1, v3, theta)`` as the 12-state of A.9 (y, roll, yaw 0)."""
    x = np.zeros(x2.shape[:-1] + (12,))
    x[..., 0], x[..., 2], x[..., 3], x[..., 5], x[..., 7] = (x2[..., i] for i in range(5))
    return x


def _to_2d(x12: np.ndarray) -> np.ndarray:
    return x12[..., [0, 2, 3, 5, 7]]


def fly_schedule(schedule: BangBangSchedule, vehicle, x0, model: PlanarModel = PlanarModel(),
                 *, hold: float = 0.0, offsets=None, hold_at=None):
    """Fly a bang-bang schedule open loop on a 3-D vehicle (the ETH policy).

    The inner attitude loop tracks ``theta*(t)`` (the planar model's pitch)
    and the pitch rate ``omega(t)`` as rate set point, with roll and yaw held
    at zero and the scheduled thrust; after ``T`` a position LQR holds
    ``hold_at`` for ``hold`` seconds (0: stop at ``T``).  ``hold_at`` (3,)
    defaults to where the schedule ends on the planar model; after ILC that
    is not the goal (the switching times were adapted so that the *vehicle*
    ends there), so pass the task's goal.

    Parameters
    ----------
    schedule : BangBangSchedule
    vehicle : Vehicle
    x0 : (5,) planar initial state of the schedule
    offsets : (B, 12) array_like, optional
        Perturbations of the 3-D initial state, one flight each (the policy
        is the same open-loop schedule for all).

    Returns
    -------
    Flight
    """
    from .control import HierarchicalController, OpenLoopAttitude
    from .simulate import simulate
    x0 = np.asarray(x0, float)
    xT = propagate(schedule, x0, model)

    def sched(t):
        th = propagate(schedule, x0, model, [t])[0, 4]
        om, F = schedule.inputs([t], model)[0]
        return np.array([0.0, th, 0.0, 0.0, om, 0.0, F])

    goal = _to_3d(xT)[:3] if hold_at is None else np.asarray(hold_at, float).reshape(3)
    ctl = HierarchicalController(OpenLoopAttitude(sched, schedule.T,
                                                  goal if hold > 0 else None))
    start = _to_3d(x0)
    starts = start[None] if offsets is None else start + np.atleast_2d(offsets)
    return simulate(vehicle, ctl, starts, schedule.T + hold)


def terminal_error(flight, T: float, xf, weights=DEFAULT_TERMINAL_WEIGHTS) -> np.ndarray:
    """Weighted planar terminal errors ``W^(1/2) (x(T) - xf)`` of each flight, (B, 5)."""
    xT = _to_2d(flight.state_at(T))
    return np.sqrt(np.asarray(weights, float)) * (xT - np.asarray(xf, float))


@dataclass
class ILCResult:
    """Iterative learning control of the switching times (5.38-5.40).

    Attributes
    ----------
    schedules : list of BangBangSchedule
        The schedule flown at each iteration (``schedules[0]`` the nominal).
    errors : (iterations, 5) ndarray
        Weighted terminal error of each flight.
    error_norms : (iterations,) ndarray
    position_errors : (iterations,) ndarray
        ``|q(T) - q_goal|`` of each flight, m.
    jacobian : (5, len(P)) ndarray
        The model's finite-difference Jacobian (5.39).
    """

    schedules: list
    errors: np.ndarray
    error_norms: np.ndarray
    position_errors: np.ndarray
    jacobian: np.ndarray

    @property
    def final(self) -> BangBangSchedule:
        return self.schedules[-1]


def iterative_learning_control(schedule: BangBangSchedule, vehicle, x0, xf,
                               model: PlanarModel = PlanarModel(), *, iterations: int = 20,
                               step: float = 0.3, increments: float = 1e-4,
                               max_change: float = 0.03,
                               weights=DEFAULT_TERMINAL_WEIGHTS) -> ILCResult:
    """Adapt switching times and ``T`` to a vehicle by repeated flights (5.38-5.40).

    Parameters
    ----------
    schedule : BangBangSchedule
        The nominal schedule ``P_0`` (from switching-time optimization).
    vehicle : Vehicle
        The vehicle flown (the mismatched one: the model's Jacobian is all the
        method knows about it).
    x0, xf : (5,) planar initial and goal states
    iterations : int
        Flights, including the first with ``P_0`` (the dissertation: 20).
    step : float
        ``gamma`` of eq. (5.40).
    increments : float
        ``h_j`` of eq. (5.39), s.
    max_change : float
        Largest change of any switching time or ``T`` per flight, s (a trust
        region: the model's Jacobian is only locally right for the vehicle).
    weights : (5,)
        Terminal weights (as in 5.33).

    Returns
    -------
    ILCResult
    """
    x0, xf = np.asarray(x0, float), np.asarray(xf, float)
    w = np.sqrt(np.asarray(weights, float))
    P0 = schedule.parameters

    def F(P):
        return w * (propagate(schedule.with_parameters(P), x0, model) - xf)

    F0 = F(P0)
    J = np.column_stack([(F(P0 + increments * e) - F0) / increments for e in np.eye(P0.size)])
    Jinv = np.linalg.pinv(J)
    schedules, errors, pos = [], [], []
    P = P0.copy()
    for _ in range(int(iterations)):
        sch = schedule.with_parameters(P)
        flight = fly_schedule(sch, vehicle, x0, model)
        E = terminal_error(flight, sch.T, xf, weights)[0]
        schedules.append(sch)
        errors.append(E)
        pos.append(float(np.hypot(*(_to_2d(flight.state_at(sch.T))[0, :2] - xf[:2]))))
        # Eq. (5.40); switching times stay inside (0, T).
        dP = step * Jinv @ E
        dP *= min(1.0, max_change / max(np.abs(dP).max(), 1e-300))
        P = P - dP
        P[-1] = max(P[-1], 1e-2)
        P[:-1] = np.clip(P[:-1], 1e-3, P[-1] - 1e-3)
    errors = np.array(errors)
    return ILCResult(schedules, errors, np.linalg.norm(errors, axis=1), np.array(pos), J)


def schedule_from_trajectory(traj, model: PlanarModel = PlanarModel(), *,
                             samples: int = 4000) -> BangBangSchedule:
    """The bang-bang structure of a (refined) trajectory's inputs.

    Each input is classified by the bound it is nearer to on a fine grid;
    a switch is placed midway through each change.  The result seeds a
    switching-time optimization with that structure
    (:func:`polish_schedule`).
    """
    t = np.linspace(traj.t0, traj.tf, samples)
    u = traj.input_at(t)
    pitch = np.where(u[:, 0] >= 0, 1, -1)
    mid = 0.5 * (model.thrust_min + model.thrust_max)
    high = u[:, 1] >= mid

    def switches(levels):
        k = np.flatnonzero(levels[1:] != levels[:-1])
        return tuple(0.5 * (t[k] + t[k + 1]))

    return BangBangSchedule(int(pitch[0]), bool(high[0]), switches(pitch), switches(high),
                            float(traj.tf))


def polish_schedule(schedule: BangBangSchedule, x0, xf, model: PlanarModel = PlanarModel(),
                    ) -> BangBangSchedule:
    """The least final time of a given switching structure that meets the goal exactly.

    ``min T`` over the switching times and ``T`` subject to ``x(T) = xf``
    (SLSQP from ``schedule``'s own times): with more switching times than
    terminal conditions, (5.33) alone leaves a family of schedules, and the
    time-optimal one among them is the extremal.
    """
    from scipy.optimize import minimize
    x0, xf = np.asarray(x0, float), np.asarray(xf, float)
    P0 = schedule.parameters

    def cons(P):
        return propagate(schedule.with_parameters(P), x0, model) - xf

    order = np.diff(np.eye(P0.size), axis=0)   # consecutive differences
    n1 = len(schedule.pitch_switches)
    rows = [r for j, r in enumerate(order) if j != n1 - 1 or n1 == 0]
    ineq = [{"type": "ineq", "fun": lambda P, A=np.array(rows): A @ P}] if rows else []
    sol = minimize(lambda P: P[-1], P0, jac=lambda P: np.eye(P0.size)[-1], method="SLSQP",
                   constraints=[{"type": "eq", "fun": cons}] + ineq,
                   bounds=[(0.0, None)] * P0.size, options={"ftol": 1e-14, "maxiter": 500})
    if not sol.success or np.abs(cons(sol.x)).max() > 1e-8:
        raise RuntimeError(f"polishing the schedule failed: {sol.message}")
    return schedule.with_parameters(sol.x)
