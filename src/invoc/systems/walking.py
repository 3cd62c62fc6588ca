"""Goal-directed human walking in the plane (chapter 4, eqs. 4.1-4.4).

The body model of Mombaur, Truong and Laumond (2010): states
``x = (x, y, theta, v1, v2, omega)`` (position, heading, forward and sideward
velocity in the body frame, turning rate), inputs the three accelerations
``u = (u1, u2, u3)``,

.. math::

    \\dot x = v_1 \\cos\\theta - v_2 \\sin\\theta,\\quad
    \\dot y = v_1 \\sin\\theta + v_2 \\cos\\theta,\\quad
    \\dot\\theta = \\omega,\\quad \\dot v_1 = u_1,\\quad \\dot v_2 = u_2,\\quad
    \\dot\\omega = u_3,

and the cost ``integral c^T phi dt`` with the basis (eq. 4.3)

.. math::

    \\phi = [1,\\; u_1^2,\\; u_2^2,\\; u_3^2,\\; w(r)\\, \\psi^2],

``psi`` the angle from the heading to the direction of the goal (eq. 4.4).

Two choices the dissertation leaves open, made here:

* ``psi`` is computed as ``atan2`` of the goal direction *in the body frame*,
  ``atan2(-dx sin(theta) + dy cos(theta), dx cos(theta) + dy sin(theta))``
  with ``(dx, dy)`` the vector to the goal, which is eq. (4.4) wrapped to
  ``(-pi, pi]``: a walker facing the goal has ``psi = 0`` whatever the number
  of turns in ``theta``.
* The direction to the goal is undefined *at* the goal, where every walk
  ends (its position is fixed there), and ``d psi / d(x, y)`` grows like
  ``1 / r`` with the distance ``r`` to it.  The heading feature is therefore
  multiplied by the smooth distance factor ``w(r) = r^2 / (r^2 + rho^2)``
  (``rho`` = :data:`GOAL_RADIUS` = 0.3 m by default, about a step): beyond a few ``rho``
  the feature is the dissertation's ``psi^2``, and its gradient stays bounded
  (it vanishes like ``r``) as the walker reaches the goal, so collocation,
  the necessary conditions and the residual method are well defined there.
  Within ``r^2 < 1e-12`` (a micrometre) ``psi`` is evaluated at a fixed
  direction, so that no NaN arises exactly at the goal; ``w`` is 1e-10 there.

Every walk is best expressed in the *goal frame* (goal at the origin, goal
heading along the x axis): the dynamics and the cost are invariant under
rigid motions of the plane (the accelerations are body-frame, ``psi`` is a
relative angle), so one problem (:func:`walking`) serves walks to any goal,
and walks to different goals can be pooled in one fit.  :func:`to_goal_frame`
and :func:`from_goal_frame` convert.

References
----------
K. Mombaur, A. Truong, J.-P. Laumond, "From human to humanoid locomotion:
an inverse optimal control approach", Autonomous Robots 28(3), 2010.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..problem import OptimalControlProblem
from ..trajectory import Trajectory

__all__ = ["walking", "heading_error", "to_goal_frame", "from_goal_frame", "GOAL_RADIUS",
           "STATE_NAMES", "INPUT_NAMES", "BASIS_NAMES", "MOMBAUR_WEIGHTS", "WALK_TERMINAL",
           "wrap_angle", "Walk", "subject_weights", "gate_goals", "synthetic_walks",
           "observe_walk", "walk_guess", "walk_from_samples", "fit_walks_eiv", "EIV_INTERVALS_PER_SECOND",
           "walk_cramer_rao",
           "SAMPLE_RATE", "POSITION_NOISE", "HEADING_NOISE", "SUBJECT_SPREAD"]

#: Radius ``rho`` (m) of the distance factor of the heading feature.
GOAL_RADIUS = 0.3
STATE_NAMES = ("x", "y", "theta", "v1", "v2", "omega")
INPUT_NAMES = ("u1", "u2", "u3")
BASIS_NAMES = ("1", "u1^2", "u2^2", "u3^2", "psi^2")
#: The goal's position and orientation are reached; the velocities there are
#: free (the dissertation's walkers pass their gate at walking speed).
WALK_TERMINAL = ("fixed", "fixed", "fixed", "free", "free", "free")
#: Weights of the same basis reported by Mombaur et al. (2010) for their
#: subjects (time weight 1), the centre of the synthetic subjects.
MOMBAUR_WEIGHTS = np.array([1.0, 1.2, 1.7, 0.7, 5.2])
MOMBAUR_WEIGHTS.setflags(write=False)

_AT_GOAL = 1e-12   # r^2 below which psi is evaluated at a fixed direction


def wrap_angle(a):
    """Angles wrapped to ``(-pi, pi]`` (NumPy arrays)."""
    a = np.asarray(a, float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def heading_error(x, y, theta, goal=(0.0, 0.0), *, radius: float = GOAL_RADIUS):
    """``psi`` (wrapped) and the distance factor ``w(r)``: CasADi or NumPy inputs.

    Returns ``(psi, w)`` with ``psi`` the angle from the heading ``theta`` to
    the direction from ``(x, y)`` to ``goal`` and ``w = r^2 / (r^2 + radius^2)``.
    """
    dx, dy = goal[0] - x, goal[1] - y
    symbolic = any(isinstance(v, (ca.SX, ca.MX)) for v in (x, y, theta))
    cos, sin, atan2 = (ca.cos, ca.sin, ca.atan2) if symbolic else (np.cos, np.sin, np.arctan2)
    e1 = dx * cos(theta) + dy * sin(theta)     # goal direction in the body frame
    e2 = -dx * sin(theta) + dy * cos(theta)
    r2 = dx * dx + dy * dy
    if symbolic:
        away = r2 > _AT_GOAL
        psi = atan2(ca.if_else(away, e2, 0.0), ca.if_else(away, e1, 1.0))
    else:
        away = np.asarray(r2) > _AT_GOAL
        psi = np.where(away, atan2(np.where(away, e2, 0.0), np.where(away, e1, 1.0)), 0.0)
    return psi, r2 / (r2 + radius ** 2)


def walking(tf_bounds: tuple[float, float] = (0.5, 30.0), *,
            terminal: str | Sequence[str] = WALK_TERMINAL, goal=(0.0, 0.0),
            radius: float = GOAL_RADIUS) -> OptimalControlProblem:
    """The walking problem of eqs. (4.1)-(4.4) with a free final time.

    Parameters
    ----------
    tf_bounds : (float, float)
        Bounds of the free final time (s), default 0.5 to 30.
    terminal : str or sequence of 6 str
        Per state; default :data:`WALK_TERMINAL` (position and heading fixed
        at the goal, velocities free).
    goal : (float, float)
        The goal position the heading feature points to; default the origin
        (the goal frame, see the module docstring).
    radius : float
        ``rho`` of the distance factor (m), default :data:`GOAL_RADIUS`.

    Returns
    -------
    OptimalControlProblem
        ``n_states=6, n_inputs=3``, basis ``[1, u1^2, u2^2, u3^2, w psi^2]``.

    Examples
    --------
    >>> import numpy as np, invoc
    >>> from invoc.systems.walking import walking, MOMBAUR_WEIGHTS
    >>> problem = walking()
    >>> x0 = [-3.0, -1.0, 0.3, 0, 0, 0]            # at rest, 3.2 m from the goal
    >>> traj = invoc.solve_forward(problem, MOMBAUR_WEIGHTS, x0, xf=np.zeros(6))
    >>> bool(np.allclose(traj.xf[:3], 0.0, atol=1e-8)), 2.0 < traj.t[-1] < 6.0
    (True, True)
    """
    radius = float(radius)
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be positive, got {radius!r}")
    gx, gy = (float(v) for v in goal)

    def dynamics(t, s, u):
        th, v1, v2 = s[2], s[3], s[4]
        return [v1 * ca.cos(th) - v2 * ca.sin(th), v1 * ca.sin(th) + v2 * ca.cos(th),
                s[5], u[0], u[1], u[2]]

    def basis(t, s, u):
        psi, w = heading_error(s[0], s[1], s[2], (gx, gy), radius=radius)
        return [1.0 + 0.0 * t, u[0] ** 2, u[1] ** 2, u[2] ** 2, w * psi ** 2]

    return OptimalControlProblem(
        dynamics, basis, n_states=6, n_inputs=3, tf="free", tf_bounds=tf_bounds,
        terminal=terminal, state_names=STATE_NAMES, input_names=INPUT_NAMES,
        basis_names=BASIS_NAMES, name="walking")


def to_goal_frame(states, goal) -> np.ndarray:
    """World-frame walking states ``(N, 6)`` (or positions ``(N, 2)``, headings
    ``(N, 3)``) in the frame of ``goal = (xg, yg, theta_g)``.

    Positions are translated and rotated, headings shifted by ``-theta_g``;
    the body-frame velocities are unchanged.
    """
    s = np.array(states, dtype=float)
    flat = s.ndim == 1
    s = np.atleast_2d(s)
    gx, gy, gth = (float(v) for v in goal)
    c, si = np.cos(gth), np.sin(gth)
    dx, dy = s[:, 0] - gx, s[:, 1] - gy
    out = s.copy()
    out[:, 0] = c * dx + si * dy
    out[:, 1] = -si * dx + c * dy
    if s.shape[1] >= 3:
        out[:, 2] = s[:, 2] - gth
    return out[0] if flat else out


def from_goal_frame(states, goal) -> np.ndarray:
    """Inverse of :func:`to_goal_frame`."""
    s = np.array(states, dtype=float)
    flat = s.ndim == 1
    s = np.atleast_2d(s)
    gx, gy, gth = (float(v) for v in goal)
    c, si = np.cos(gth), np.sin(gth)
    out = s.copy()
    out[:, 0] = gx + c * s[:, 0] - si * s[:, 1]
    out[:, 1] = gy + si * s[:, 0] + c * s[:, 1]
    if s.shape[1] >= 3:
        out[:, 2] = s[:, 2] + gth
    return out[0] if flat else out


# ---------------------------------------------------------------------------
# Synthetic subjects
# ---------------------------------------------------------------------------

#: Motion-capture sampling rate (Hz) and noise of the synthetic observations:
#: 1 cm on positions, 0.01 rad (0.6 degrees) on the heading.
SAMPLE_RATE = 100.0
POSITION_NOISE = 0.01
HEADING_NOISE = 0.01
#: Per-subject spread of the weights around :data:`MOMBAUR_WEIGHTS`: each
#: weight but the time weight is multiplied by ``exp(N(0, SUBJECT_SPREAD^2))``
#: (about +-20%, the subject-to-subject variation Mombaur et al. report).
SUBJECT_SPREAD = 0.2


@dataclass
class Walk:
    """One synthetic goal-directed walk.

    Attributes
    ----------
    goal : ndarray, shape (3,)
        The gate's position and orientation in the world frame.
    trajectory : Trajectory
        The optimal walk in the goal frame (``t: (N,)``, ``x: (N, 6)``).
    weights : ndarray, shape (5,)
        The subject's weights.
    """

    goal: np.ndarray
    trajectory: Trajectory
    weights: np.ndarray

    @property
    def start(self) -> np.ndarray:
        """The initial state in the goal frame."""
        return self.trajectory.x0

    def world_path(self, t=None) -> np.ndarray:
        """``(x, y, theta)`` in the world frame at times ``t`` (default the samples)."""
        x = self.trajectory.x if t is None else self.trajectory.state_at(t)
        return from_goal_frame(x[:, :3], self.goal)


def subject_weights(rng: np.random.Generator, spread: float = SUBJECT_SPREAD) -> np.ndarray:
    """A subject's weights: :data:`MOMBAUR_WEIGHTS` with log-normal spread, time weight 1."""
    c = MOMBAUR_WEIGHTS * np.exp(spread * rng.standard_normal(5))
    c[0] = 1.0
    return c


def gate_goals(count: int = 8, rng: np.random.Generator | None = None) -> np.ndarray:
    """Gates ``(count, 3)`` in the world frame, for walks from rest at the origin facing +x.

    Like the setup of fig. 4.1: the start is fixed, the gates lie 3 to 5.5 m
    ahead at bearings within +-50 degrees, with orientations within +-60
    degrees of the bearing.  Without ``rng``, a fixed fan of gates.
    """
    if rng is None:
        bearing = np.linspace(-0.85, 0.85, count)
        dist = 3.0 + 2.5 * (0.5 + 0.5 * np.sin(np.arange(count) * 2.1))
        turn = 0.9 * np.sin(np.arange(count) * 1.7 + 0.5)
    else:
        bearing = rng.uniform(-0.85, 0.85, count)
        dist = rng.uniform(3.0, 5.5, count)
        turn = rng.uniform(-1.05, 1.05, count)
    return np.column_stack([dist * np.cos(bearing), dist * np.sin(bearing), bearing + turn])


def synthetic_walks(weights, goals, *, problem: OptimalControlProblem | None = None,
                    method: str = "collocation", **forward_options) -> list[Walk]:
    """Optimal walks from rest at the world origin (heading +x) to each gate.

    Parameters
    ----------
    weights : array_like, shape (5,)
    goals : array_like, shape (M, 3)
        Gates in the world frame.
    problem : OptimalControlProblem, optional
        Default :func:`walking`.
    method : str
        Forward method (``"indirect"`` for Pontryagin-exact walks).
    **forward_options
        Further :func:`invoc.solve_forward` arguments.
    """
    from ..forward import solve_forward
    problem = walking() if problem is None else problem
    c = problem.check_weights(weights)
    out = []
    for goal in np.atleast_2d(np.asarray(goals, float)):
        x0 = to_goal_frame(np.zeros(6), goal)
        opts = dict(forward_options)
        opts.setdefault("warm_start", walk_guess(x0))
        traj = solve_forward(problem, c, x0, xf=np.zeros(6), method=method, **opts)
        out.append(Walk(np.array(goal, float), traj, c.copy()))
    return out


def walk_guess(x0, speed: float = 1.3, samples: int = 50) -> Trajectory:
    """A straight walk from ``x0`` to the goal (the origin of the goal frame) at ``speed``.

    The initial guess of the forward solves: positions along the line,
    heading turning uniformly from ``x0``'s to the goal's, forward speed
    constant, inputs zero; its duration ``distance / speed`` (at least
    0.5 s) is the guess of the free final time.
    """
    x0 = np.asarray(x0, float)
    dist = float(np.hypot(x0[0], x0[1]))
    T = max(dist / speed, 0.5)
    s = np.linspace(0.0, 1.0, samples)[:, None]
    x = np.zeros((samples, 6))
    x[:, :2] = (1.0 - s) * x0[None, :2]
    x[:, 2] = (1.0 - s[:, 0]) * x0[2]
    x[:, 3] = dist / T
    x[:, 5] = -x0[2] / T
    return Trajectory(s[:, 0] * T, x, np.zeros((samples, 3)))


def observe_walk(walk: Walk | Trajectory, rng: np.random.Generator, *,
                 rate: float = SAMPLE_RATE, position_noise: float = POSITION_NOISE,
                 heading_noise: float = HEADING_NOISE):
    """Motion-capture-like samples of positions and heading, in the goal frame.

    The samples are equally spaced on ``[0, tf]`` at the rate nearest to
    ``rate`` that puts one at the end (the gate crossing, where the walk is
    over); Gaussian noise of ``position_noise`` (m) on ``x, y`` and
    ``heading_noise`` (rad) on ``theta``.  Velocities and accelerations are
    not observed.

    Returns
    -------
    invoc.Samples
        Channels ``["x1", "x2", "x3"]``.
    """
    from ..observe import Samples
    traj = walk.trajectory if isinstance(walk, Walk) else walk
    N = int(round((traj.tf - traj.t0) * rate)) + 1
    t = np.linspace(traj.t0, traj.tf, N)
    y = traj.state_at(t)[:, :3].copy()
    y[:, :2] += position_noise * rng.standard_normal((N, 2))
    y[:, 2] += heading_noise * rng.standard_normal(N)
    return Samples(t, y, ["x1", "x2", "x3"])


def walk_from_samples(t, xy, theta=None, *, lam=None) -> Trajectory:
    """A complete walking trajectory (6 states, 3 inputs) from sampled positions.

    Positions (and the heading, when measured) are smoothed by cubic
    smoothing splines (:func:`scipy.interpolate.make_smoothing_spline`,
    penalty by generalized cross-validation unless ``lam`` is given), and
    the unmeasured channels follow from the dynamics (4.1): with ``R(theta)``
    the body frame, ``(v1, v2) = R(theta)^T (xdot, ydot)``, ``omega =
    thetadot`` and ``u = (v1dot, v2dot, omegadot)``, which needs second
    derivatives only.  Without a measured heading the walker is taken to
    face the direction of travel (``theta`` from the smoothed velocity,
    unwrapped; ``v2 = 0``), the usual assumption for pedestrian tracks.

    Parameters
    ----------
    t : array_like, shape (N,)
    xy : array_like, shape (N, 2)
    theta : array_like, shape (N,), optional
    lam : float or (float, float, float), optional
        Smoothing penalties for x, y (and theta).

    Returns
    -------
    Trajectory
        On the sample times.
    """
    from scipy.interpolate import make_smoothing_spline

    from .._validate import check_times, check_values
    t = check_times(t, "t", min_samples=5)
    xy = check_values(xy, t.shape[0], "xy")
    if xy.shape[1] != 2:
        raise ValueError(f"xy must have 2 columns (x, y), got {xy.shape[1]}")
    lams = (lam, lam, lam) if lam is None or np.isscalar(lam) else tuple(lam)
    sx = make_smoothing_spline(t, xy[:, 0], lam=lams[0])
    sy = make_smoothing_spline(t, xy[:, 1], lam=lams[1])
    xd, yd = sx.derivative(1)(t), sy.derivative(1)(t)
    xdd, ydd = sx.derivative(2)(t), sy.derivative(2)(t)
    if theta is None:
        th = np.unwrap(np.arctan2(yd, xd))
        speed2 = np.maximum(xd ** 2 + yd ** 2, 1e-12)
        om = (xd * ydd - yd * xdd) / speed2
        # omega' by differentiating the smoothed omega (a spline through it).
        som = make_smoothing_spline(t, om, lam=lams[2])
        om, omd = som(t), som.derivative(1)(t)
    else:
        theta = check_values(theta, t.shape[0], "theta")[:, 0]
        sth = make_smoothing_spline(t, np.unwrap(theta), lam=lams[2])
        th, om, omd = sth(t), sth.derivative(1)(t), sth.derivative(2)(t)
    c, s = np.cos(th), np.sin(th)
    v1 = xd * c + yd * s
    v2 = -xd * s + yd * c
    u1 = xdd * c + ydd * s + om * v2
    u2 = -xdd * s + ydd * c - om * v1
    x = np.column_stack([sx(t), sy(t), th, v1, v2, om])
    u = np.column_stack([u1, u2, omd])
    return Trajectory(t, x, u)


#: Collocation intervals per second of walk for :func:`fit_walks_eiv` (degree
#: 6).  Sized to the manoeuvre, not to the samples: on exact 100 Hz samples
#: of a 3.3 s walk, 20 intervals return the weights to rounding (misfit 1e-17)
#: and standard errors equal to the Cramer-Rao bound, where the default of
#: :func:`~invoc.ioc.eiv.fit_eiv` (one interval per 4 samples, 83 here)
#: costs 3-10 times more for the same estimate.
EIV_INTERVALS_PER_SECOND = 6.0


def fit_walks_eiv(problem: OptimalControlProblem, samples, *, noise=(POSITION_NOISE,
                  HEADING_NOISE), intervals_per_second: float = EIV_INTERVALS_PER_SECOND,
                  degree: int = 6, initial_weights=None, ipopt_options: dict | None = None,
                  raise_on_failure: bool = True):
    """Errors-in-variables IOC on sampled walks (positions, and the heading when measured).

    The errors-in-variables NLP (:func:`invoc.ioc.eiv.fit_eiv`) started from
    what the samples say without the cost: each walk smoothed and completed
    by :func:`walk_from_samples` (velocities, turning rate and accelerations
    from the splines), two starting weights with the costates that fit
    them best (unit weights and the published weights of Mombaur et al.,
    :data:`MOMBAUR_WEIGHTS`), and a mesh sized to each walk's duration.
    Each start is first solved with the weights held at it
    (``hold_weights_first`` of :func:`~invoc.ioc.eiv.fit_eiv`), and the
    full solve begins from the one whose held extremals fit the samples
    best.  Measured on 21 noisy walks of three synthetic subjects: from unit
    weights alone the one-step solve ran into IPOPT's iteration limit on
    one of the first subject's 7 walks (misfit 152, every input weight at
    0), the held two-step solve on one of the other 14 (misfit 11.6); with
    the two starts held and ranked all 21 converged.  On that second walk
    the full solve from the residual method's nonnegative weights on the
    smoothed walk (held misfit 8.1) had not converged after 6 minutes
    (stopped); from the published weights both difficult walks converged
    at the noise level (held misfits 1.05 and 1.97 against 14.5 and 15.2
    for unit weights; 6 full iterations each).  The synthetic subjects'
    weights lie within about 20% of the published ones, so on them that
    start is near the truth by construction; on walks whose weights are
    far from it the held misfit ranks it last.
    Weights are kept nonnegative
    (the walking problem with a negative weight has no minimum; measured:
    from the residual method's start on noisy samples, where some weights
    come out negative, IPOPT stopped at a stationary point with negative
    weights and a misfit 17% above the noise level).

    Parameters
    ----------
    problem : OptimalControlProblem
        :func:`walking` (goal frame).
    samples : Samples or list of Samples
        Channels ``["x1", "x2", "x3"]`` (positions and heading) or
        ``["x1", "x2"]`` (positions only), in the goal frame.
    noise : (float, float)
        Noise levels of the positions (m) and the heading (rad).
    intervals_per_second : float
        Collocation intervals per second of each walk (at least 10 per walk).
    degree : int
        Collocation points per interval.
    initial_weights : array_like, shape (5,) or (starts, 5), optional
        Starting weights (default the two rows ``[1, 1, 1, 1, 1]`` and
        :data:`MOMBAUR_WEIGHTS`).
    ipopt_options : dict, optional
        Passed on (IPOPT's ``max_iter`` defaults to 300 here).
    raise_on_failure : bool

    Returns
    -------
    IOCResult
        Of :func:`~invoc.ioc.eiv.fit_eiv`, with ``standard_errors``.
    """
    from ..ioc.eiv import fit_eiv
    obs = list(samples) if isinstance(samples, (list, tuple)) else [samples]
    starts = []
    for i, s in enumerate(obs):
        names = tuple(s.channels)
        if names not in (("x1", "x2", "x3"), ("x1", "x2")):
            raise ValueError(f"samples[{i}] has channels {list(names)}; expected positions "
                             "and heading ['x1', 'x2', 'x3'] or positions ['x1', 'x2']")
        v = np.asarray(s.values, float)
        starts.append(walk_from_samples(s.t, v[:, :2], v[:, 2] if v.shape[1] > 2 else None))
    durations = [float(s.t[-1] - s.t[0]) for s in obs]
    intervals = max(10, int(np.ceil(intervals_per_second * max(durations))))
    levels = np.ones(problem.n_states + problem.n_inputs)   # unmeasured: no misfit
    levels[:2], levels[2] = noise[0], noise[1]
    return fit_eiv(problem, obs, noise_levels=levels, intervals=intervals, degree=degree,
                   nonnegative=True, initial_trajectories=starts, hold_weights_first=True,
                   initial_weights=np.vstack([np.ones(problem.n_basis), MOMBAUR_WEIGHTS])
                   if initial_weights is None else initial_weights,
                   ipopt_options=dict({"max_iter": 300}, **(ipopt_options or {})),
                   raise_on_failure=raise_on_failure)


def _extremal_equations(c0: float, radius: float):
    """Pontryagin's state-costate ODE and end conditions of eqs. (4.1)-(4.4), goal frame.

    Written from the equations, not from :func:`walking`'s CasADi graph, so
    that the bound they give is independent of the problem's code.
    """
    def parts(z, th):
        x, p = z[:6], z[6:]
        c = ca.vertcat(c0, th)
        u = ca.SX.sym("u", 3)
        f = ca.vertcat(x[3] * ca.cos(x[2]) - x[4] * ca.sin(x[2]),
                       x[3] * ca.sin(x[2]) + x[4] * ca.cos(x[2]), x[5], u[0], u[1], u[2])
        dx, dy = -x[0], -x[1]                                    # the goal at the origin
        e1 = dx * ca.cos(x[2]) + dy * ca.sin(x[2])
        e2 = -dx * ca.sin(x[2]) + dy * ca.cos(x[2])
        r2 = dx * dx + dy * dy
        phi = ca.vertcat(1, u[0] ** 2, u[1] ** 2, u[2] ** 2,
                         r2 / (r2 + radius ** 2) * ca.atan2(e2, e1) ** 2)
        H = ca.dot(c, phi) + ca.dot(p, f)
        ustar = ca.vertcat(*[-p[3 + j] / (2 * c[1 + j]) for j in range(3)])   # H_u = 0

        def sub(e):
            return ca.substitute(e, u, ustar)
        return sub(f), sub(ca.gradient(H, x)), sub(H), p

    def rhs(z, th):
        f, Hx, _, _ = parts(z, th)
        return ca.vertcat(f, -Hx)

    def ends(z, th):   # free velocities: p_v1 = p_v2 = p_omega = 0; free time: H = 0
        _, _, H, p = parts(z, th)
        return ca.vertcat(p[3:6], H)
    return rhs, ends


def walk_cramer_rao(walk: Walk | Trajectory, weights, t=None, *, noise=(POSITION_NOISE,
                    HEADING_NOISE), heading: bool = True, radius: float = GOAL_RADIUS):
    """Cramer-Rao covariance of the weights ``c[1:]`` (``c[0] = 1``) from one sampled walk.

    The walk is an extremal of :func:`walking` (goal frame) with its
    costate (e.g. from :func:`synthetic_walks`); the samples are positions
    (and the heading) at times ``t`` (default: :data:`SAMPLE_RATE` on the
    walk, as :func:`observe_walk` samples), with Gaussian noise ``noise``.
    The initial state, the costate and the end of the walk are unknown to
    the estimator, the final time is the last sample's.  Computed by
    shooting (:func:`invoc.ioc.cramer_rao.shooting_bound`).

    Returns
    -------
    covariance : ndarray (4, 4)
        Of ``c[1:]``; ``np.sqrt(np.diag(covariance))`` are the standard
        deviations one walk allows; ``M`` such walks allow ``1/sqrt(M)`` of
        them (:func:`invoc.ioc.cramer_rao.pooled_covariance`).
    nominal : ndarray (S, 2 or 3)
        The shot extremal's samples (check against the walk).
    """
    from ..ioc.cramer_rao import shooting_bound
    traj = walk.trajectory if isinstance(walk, Walk) else walk
    if traj.costate is None:
        raise ValueError("walk has no costate: use a forward solution (synthetic_walks)")
    c = np.asarray(weights, float)
    if t is None:
        t = np.linspace(traj.t0, traj.tf, int(round((traj.tf - traj.t0) * SAMPLE_RATE)) + 1)
    rhs, ends = _extremal_equations(float(c[0]), float(radius))
    observed = [0, 1, 2] if heading else [0, 1]
    sigma = [noise[0], noise[0], noise[1]][:len(observed)]
    return shooting_bound(rhs, ends, 12, 4, c[1:], np.concatenate([traj.x0, traj.costate[0]]),
                          t, observed, sigma)
