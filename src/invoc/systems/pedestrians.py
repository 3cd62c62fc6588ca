"""The walking model on real pedestrian tracks: pooled fit and goal-conditioned prediction.

Tracks of the ETH/UCY scenes (:mod:`invoc.observe.pedestrians`) give
positions only, at 2.5 Hz.  Each track used for fitting becomes one
observation of the walking problem (:func:`invoc.systems.walking.walking`)
in the frame of its goal, the track's last position with the heading of its
last motion: the positions are smoothed by cubic smoothing splines and the
heading, the body velocities and the accelerations follow from the dynamics,
the walker facing its direction of travel
(:func:`~invoc.systems.walking.walk_from_samples`).  One cost is learned from
all tracks by the residual method (free final time: ``H = 0``; free final
velocities: ``p_v(tf) = 0``).

:func:`predict_tracks` cuts every track into non-overlapping windows of
``observe + predict`` samples, estimates the walker's state at the last
observed sample from the observed ones, gives the model the goal (position
and heading at the window's last sample) and solves the free-time forward
problem; the walker follows the predicted path at the last observed speed
(or, with ``pace="model"``, at the model's own optimal pace), and its
positions at the remaining sample times are compared with the track,
together with two baselines: constant velocity (the last observed velocity)
and straight to the goal at the last observed speed.  A walker who reaches
the goal before the window ends stays there (model and straight-to-goal
alike).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import ForwardSolveError, IdentifiabilityWarning
from ..observe.pedestrians import PedestrianTrack
from ..trajectory import Trajectory
from .walking import (from_goal_frame, to_goal_frame, walk_from_samples, walk_guess,
                      walking, wrap_angle)

__all__ = ["PEDESTRIAN_TF_BOUNDS", "MIN_SPEED", "MIN_PATH", "track_goal", "track_observation",
           "synthetic_tracks", "pedestrian_problem",
           "usable_for_fit", "fit_tracks", "predict_tracks", "PredictionReport"]

#: Final-time bounds of the pedestrian problem (s): tracks last up to a minute.
PEDESTRIAN_TF_BOUNDS = (0.4, 90.0)
#: Tracks (and windows) slower than this mean speed (m/s) or shorter than
#: MIN_PATH (m) are people standing or loitering, not walking to a goal;
#: they are left out of the fit.
MIN_SPEED = 0.5
MIN_PATH = 2.0
#: Weights of the synthetic pedestrians: Mombaur et al.'s with the time
#: weight divided by 3 (then rescaled to 1).  Over 22-28 m they still walk
#: about 2 m/s, faster than real pedestrians; they exist to exercise the
#: file format and the command line, not to model a scene.
SYNTHETIC_PEDESTRIAN = np.array([1.0, 3.6, 5.1, 2.1, 15.6])


def pedestrian_problem():
    """The walking problem with the final-time bounds of pedestrian tracks."""
    return walking(tf_bounds=PEDESTRIAN_TF_BOUNDS)


def _end_heading(xy: np.ndarray) -> float:
    d = xy[-1] - xy[-2]
    return float(np.arctan2(d[1], d[0]))


def track_goal(xy: np.ndarray) -> np.ndarray:
    """The goal of a stretch of positions: its last point, heading of its last step."""
    return np.array([xy[-1, 0], xy[-1, 1], _end_heading(xy)])


def usable_for_fit(track: PedestrianTrack, min_samples: int = 8) -> bool:
    """Whether a track is a walk to a goal (long, fast and far enough)."""
    if len(track) < min_samples:
        return False
    duration = track.t[-1] - track.t[0]
    return track.path_length >= MIN_PATH and track.path_length / duration >= MIN_SPEED


def track_observation(track: PedestrianTrack) -> tuple[Trajectory, np.ndarray]:
    """A track as a walking observation in its goal frame, and the goal (world frame)."""
    t = track.t - track.t[0]
    world = walk_from_samples(t, track.xy)
    goal = np.array([world.x[-1, 0], world.x[-1, 1], world.x[-1, 2]])
    x = to_goal_frame(world.x, goal)
    return Trajectory(t, x, world.u), goal


def fit_tracks(tracks: Sequence[PedestrianTrack], *, min_samples: int = 8):
    """One pooled walking cost from every usable track (residual method).

    Returns
    -------
    result : IOCResult
        Weights with the time weight 1.
    used : int
        The number of tracks fitted.

    Raises
    ------
    ValueError
        No track is usable.
    """
    from ..ioc import fit
    obs = [track_observation(tr)[0] for tr in tracks if usable_for_fit(tr, min_samples)]
    if not obs:
        raise ValueError(f"none of the {len(tracks)} tracks is a walk to a goal (at least "
                         f"{min_samples} samples, {MIN_PATH} m and {MIN_SPEED} m/s)")
    problem = pedestrian_problem()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        res = fit(problem, obs, method="residual")
        if np.any(res.weights <= 0):
            # A weight pushed through zero makes the forward problem
            # unbounded; the nonnegative normalization keeps it well posed.
            res = fit(problem, obs, method="residual", normalization="nonnegative")
            res.weights = res.weights / res.weights[0]
    return res, len(obs)


@dataclass
class PredictionReport:
    """Per-window displacement errors of the model and the baselines."""

    n_tracks: int = 0
    n_windows: int = 0
    failed: int = 0
    errors: dict = field(default_factory=lambda: {"model": [], "constant_velocity": [],
                                                  "straight_to_goal": []})
    examples: list = field(default_factory=list)

    def metrics(self) -> dict:
        """``{"n_tracks", "model", "constant_velocity", "straight_to_goal"}`` with ADE/FDE."""
        out = {"n_tracks": int(self.n_tracks)}
        for name, errs in self.errors.items():
            if errs:
                e = np.asarray(errs)
                out[name] = {"ade": float(e.mean()), "fde": float(e[:, -1].mean())}
            else:
                out[name] = {"ade": float("nan"), "fde": float("nan")}
        return out


def _observed_state(t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Walking state at the last of the observed samples (world frame)."""
    traj = walk_from_samples(t - t[0], xy)
    return traj.x[-1].copy()


def _along(path: np.ndarray, speed: float, times: np.ndarray) -> np.ndarray:
    """Points of a polyline ``(P, 2)`` reached at ``speed`` after ``times``; then its end."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    d = np.minimum(speed * times, s[-1])
    return np.column_stack([np.interp(d, s, path[:, 0]), np.interp(d, s, path[:, 1])])


def _walk_to(p: np.ndarray, goal: np.ndarray, speed: float, times: np.ndarray) -> np.ndarray:
    d = goal - p
    dist = float(np.hypot(*d))
    if dist == 0.0:
        return np.repeat(p[None], times.shape[0], axis=0)
    step = np.minimum(speed * times, dist)
    return p[None] + step[:, None] * (d / dist)[None]


PACES = ("observed", "model")


def predict_tracks(weights, tracks: Sequence[PedestrianTrack], *, observe: int = 8,
                   predict: int = 12, pace: str = "observed", max_windows: int | None = None,
                   examples: int = 0) -> PredictionReport:
    """Goal-conditioned prediction of every window of every track.

    Parameters
    ----------
    weights : array_like, shape (5,)
    tracks : sequence of PedestrianTrack
    observe, predict : int
        Samples given to the model and samples predicted.
    pace : {"observed", "model"}
        How the predicted path is timed.  ``"observed"`` (default): the
        walker follows the model's path at the last observed speed, the
        pace straight-to-goal assumes too, so the two differ only in the
        path.  ``"model"``: at the model's own optimal pace (its free final
        time), which one cost learned from a whole scene sets for every
        walker alike.
    max_windows : int, optional
        Stop after this many windows (for quick checks); default all.
    examples : int
        Keep this many windows' paths (observed, true, predicted) for plots.

    Returns
    -------
    PredictionReport
        A window whose model forward solve fails counts in ``failed`` and is
        left out of every method's errors, so all three are measured on the
        same windows.
    """
    from ..forward import solve_forward
    if observe < 3 or predict < 1:
        raise ValueError(f"observe must be >= 3 and predict >= 1, got {observe}, {predict}")
    if pace not in PACES:
        raise ValueError(f"pace must be one of {PACES}, got {pace!r}")
    problem = pedestrian_problem()
    c = problem.check_weights(weights)
    rep = PredictionReport()
    size = observe + predict
    for tr in tracks:
        used = False
        for start in range(0, len(tr) - size + 1, size):
            if max_windows is not None and rep.n_windows >= max_windows:
                break
            xy = tr.xy[start:start + size]
            t = tr.t[start:start + size]
            obs_xy, fut_xy = xy[:observe], xy[observe:]
            tau = t[observe:] - t[observe - 1]                 # (predict,)
            goal = track_goal(xy)
            v_last = (obs_xy[-1] - obs_xy[-2]) / (t[observe - 1] - t[observe - 2])
            speed = float(np.hypot(*v_last))
            cv = obs_xy[-1][None] + tau[:, None] * v_last[None]
            stg = _walk_to(obs_xy[-1], goal[:2], speed, tau)
            state = _observed_state(t[:observe], obs_xy)
            x0 = to_goal_frame(state, goal)
            # The heading relative to the goal's, in (-pi, pi]: a walker already
            # facing the gate does not turn a full circle to face it again.
            x0[2] = wrap_angle(x0[2])
            if np.hypot(x0[0], x0[1]) < 0.3:
                # Already at the goal: the walker stays.
                model = np.repeat(goal[None, :2], predict, axis=0)
            else:
                try:
                    pred = solve_forward(problem, c, x0, xf=np.zeros(6),
                                         warm_start=walk_guess(x0, max(speed, 0.5)))
                except ForwardSolveError:
                    rep.failed += 1
                    continue
                if pace == "model":
                    inside = np.minimum(tau, pred.tf)
                    model = from_goal_frame(pred.state_at(inside)[:, :3], goal)[:, :2]
                    model[tau > pred.tf] = goal[:2]
                else:
                    model = _along(from_goal_frame(
                        pred.state_at(np.linspace(0.0, pred.tf, 400))[:, :3], goal)[:, :2],
                        speed, tau)
            rep.n_windows += 1
            used = True
            for name, path in (("model", model), ("constant_velocity", cv),
                               ("straight_to_goal", stg)):
                rep.errors[name].append(np.linalg.norm(path - fut_xy, axis=1))
            if len(rep.examples) < examples:
                rep.examples.append({"observed": obs_xy, "future": fut_xy, "model": model,
                                     "constant_velocity": cv, "straight_to_goal": stg})
        rep.n_tracks += int(used)
    return rep


def synthetic_tracks(count: int, rng: np.random.Generator, *, weights=None,
                     noise: float = 0.02, frame_step: int = 10,
                     frame_period: float = 0.4) -> list[PedestrianTrack]:
    """Walks of the walking model sampled like the ETH/UCY annotations (for tests, examples).

    Each pedestrian starts walking (1 to 1.5 m/s, heading within 0.5 rad of
    its goal's bearing) 22 to 28 m from a goal with a random orientation, and
    is sampled every ``frame_period`` with Gaussian position noise ``noise``
    (m); consecutive pedestrians start ``frame_step`` frames apart.
    """
    from ..forward import solve_forward

    problem = pedestrian_problem()
    c = SYNTHETIC_PEDESTRIAN if weights is None else problem.check_weights(weights)
    tracks = []
    for i in range(count):
        dist, bearing = rng.uniform(22.0, 28.0), rng.uniform(-np.pi, np.pi)
        goal = np.array([dist * np.cos(bearing), dist * np.sin(bearing),
                         bearing + rng.uniform(-0.8, 0.8)])
        start = np.array([0.0, 0.0, bearing + rng.uniform(-0.5, 0.5),
                          rng.uniform(1.0, 1.5), 0.0, 0.0])
        x0 = to_goal_frame(start, goal)
        traj = solve_forward(problem, c, x0, xf=np.zeros(6), warm_start=walk_guess(x0))
        n = int(np.floor(traj.tf / frame_period)) + 1
        t = np.arange(n) * frame_period
        xy = from_goal_frame(traj.state_at(t)[:, :3], goal)[:, :2]
        xy += noise * rng.standard_normal(xy.shape)
        first = 10 * i
        frames = (first + np.arange(n)) * frame_step
        tracks.append(PedestrianTrack(pedestrian=i + 1, frames=frames,
                                      t=frames / frame_step * frame_period, xy=xy,
                                      source="synthetic"))
    return tracks
