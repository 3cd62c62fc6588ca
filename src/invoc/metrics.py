"""Error measures shared by every IOC method and the experiments (section 2.4).

All four methods are compared on the same three numbers (Table 2.1):

parameter error
    ``||c_hat/||c_hat|| - c/||c|| ||^2``: both weight vectors scaled to unit
    Euclidean norm first, since a cost is only determined up to a positive
    factor and each method normalizes differently (:func:`parameter_error`;
    the residual method's own convention, first weight equal to 1, is
    ``normalization="first"``).
feature error
    ``||mu(pred) - mu(obs)||^2`` with the feature vector
    ``mu = integral phi(t, x, u) dt`` of eq. (1.6) (:func:`feature_error`).
trajectory error
    ``integral ||[x_pred; u_pred] - [x_obs; u_obs]||^2 dt``, the objective of
    Mombaur's method, eq. (2.1) (:func:`trajectory_error`).

``pred`` is the forward solution with the learned weights from the
observation's own boundary conditions (:func:`predict`).

For a :class:`~invoc.discrete.DiscreteOptimalControlProblem` and
:class:`~invoc.discrete.DiscreteTrajectory` observations the same three
numbers are taken in discrete time: the feature vector is the discrete
cost's sum ``mu = sum_k phi(k, x_k, u_k) + phi_T(x_T)``, the trajectory
error ``dt (sum_{k=0}^{T} ||x_pred,k - x_obs,k||^2 + sum_{k=0}^{T-1}
||u_pred,k - u_obs,k||^2)`` (``dt = 1`` where the problem has none), and the
prediction is the DDP solution (``method="ddp"``, started from the
observation's inputs) from the observation's ``x_0`` (and ``x_T`` for a
fixed final state).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ._validate import check_options, same_time
from .errors import ForwardSolveError
from .trajectory import Trajectory

if TYPE_CHECKING:  # pragma: no cover
    from .problem import OptimalControlProblem

__all__ = ["parameter_error", "parameter_errors", "feature_error", "trajectory_error", "predict",
           "evaluate", "normalize_weights", "TrajectoryErrorEvaluator", "on_observed_time",
           "discrete_feature_error", "discrete_trajectory_error"]

_NORMALIZATIONS = ("unit", "first")


def normalize_weights(weights, normalization: str = "unit", index: int = 0) -> np.ndarray:
    """Scale a weight vector to a normalization convention.

    Parameters
    ----------
    weights : array_like, shape (k,)
        Finite weights, not all zero.
    normalization : {"unit", "first"}
        ``"unit"``: unit Euclidean norm.  ``"first"``: weight ``index``
        equal to 1 (the dissertation's convention for the residual method).
    index : int
        The fixed weight for ``normalization="first"``.

    Returns
    -------
    ndarray, shape (k,)

    Raises
    ------
    ValueError
        Non-finite or all-zero weights, an unknown normalization, an index
        out of range, or (for ``"first"``) a zero weight at ``index``.
    """
    c = np.asarray(weights, dtype=float)
    if c.ndim != 1 or c.shape[0] == 0:
        raise ValueError(f"weights must be a non-empty 1-D array, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"weights must be finite, got {c}")
    if normalization not in _NORMALIZATIONS:
        raise ValueError(f"normalization must be one of {_NORMALIZATIONS}, "
                         f"got {normalization!r}")
    norm = np.linalg.norm(c)
    if norm == 0.0:
        raise ValueError("weights are all zero and cannot be normalized")
    if normalization == "unit":
        return c / norm
    if not (isinstance(index, (int, np.integer)) and -c.shape[0] <= index < c.shape[0]):
        raise ValueError(f"index must be an integer in [0, {c.shape[0]}), got {index!r}")
    # A first weight that vanishes relative to the others cannot be scaled to 1.
    if abs(c[index]) <= 1e-14 * norm:
        raise ValueError(f"weights[{index}] is zero, so the weights cannot be scaled to "
                         f"weights[{index}] == 1; use normalization='unit'")
    return c / c[index]


def parameter_error(weights, true_weights, normalization: str = "unit", index: int = 0) -> float:
    """Squared distance between two weight vectors after normalizing both.

    Parameters
    ----------
    weights, true_weights : array_like, shape (k,)
        Learned and true weights.
    normalization : {"unit", "first"}
        ``"unit"`` (default): both scaled to unit Euclidean norm, which makes
        all methods comparable (Table 2.1).  ``"first"``: both scaled so that
        weight ``index`` equals 1 (the residual method's convention).
    index : int
        The fixed weight for ``normalization="first"``.

    Returns
    -------
    float
        ``sum((w/s(w) - w_true/s(w_true))^2)``.

    Examples
    --------
    >>> parameter_error([2.0, 0.0], [1.0, 0.0])
    0.0
    """
    a = normalize_weights(weights, normalization, index)
    b = normalize_weights(true_weights, normalization, index)
    if a.shape != b.shape:
        raise ValueError(f"weights has length {a.shape[0]} but true_weights has length "
                         f"{b.shape[0]}")
    return float(np.sum((a - b) ** 2))


def _points_per_piece(traj: Trajectory) -> int:
    # The nodes per piece of traj.quadrature(), without computing them.
    return max(1, traj.quad_points)


def _check_same_horizon(a: Trajectory, b: Trajectory, arg_a: str, arg_b: str) -> None:
    span = max(a.tf - a.t0, b.tf - b.t0)
    if not (same_time(a.t0, b.t0, span) and same_time(a.tf, b.tf, span)):
        raise ValueError(f"{arg_a} spans [{a.t0}, {a.tf}] but {arg_b} spans "
                         f"[{b.t0}, {b.tf}]; they must cover the same horizon")


def trajectory_error(predicted: Trajectory, observed: Trajectory,
                     points: int | None = None) -> float:
    """``integral ||[x_pred; u_pred] - [x_obs; u_obs]||^2 dt`` (eq. 2.1).

    Parameters
    ----------
    predicted, observed : Trajectory
        On the same horizon ``[t0, tf]``.
    points : int, optional
        Gauss-Legendre nodes per piece.  Default: the larger of the two
        trajectories' own orders, on the merged breakpoints of both, so that
        the squared difference of two piecewise polynomials is integrated
        exactly (to rounding) when both are polynomial between breaks.

    Returns
    -------
    float
    """
    for arg, tr in (("predicted", predicted), ("observed", observed)):
        if not isinstance(tr, Trajectory):
            raise ValueError(f"{arg} must be a Trajectory, got {type(tr).__name__}")
    if (predicted.n_states, predicted.n_inputs) != (observed.n_states, observed.n_inputs):
        raise ValueError(f"predicted has (n, m) = ({predicted.n_states}, {predicted.n_inputs}) "
                         f"but observed has ({observed.n_states}, {observed.n_inputs})")
    _check_same_horizon(predicted, observed, "predicted", "observed")
    if points is None:
        points = max(_points_per_piece(predicted), _points_per_piece(observed))
    nodes, w = predicted.quadrature(points, breaks=observed.breaks)
    dx = predicted.state_at(nodes) - observed.state_at(nodes)
    du = predicted.input_at(nodes) - observed.input_at(nodes)
    return float(w @ (np.sum(dx * dx, axis=1) + np.sum(du * du, axis=1)))


class TrajectoryErrorEvaluator:
    """:func:`trajectory_error` against one observation, for many predictions.

    The bi-level methods compare many predicted trajectories, all on the same
    mesh, with one observation.  For a prediction that is piecewise
    polynomial of degree below ``q`` on its breaks (``q`` its quadrature
    points per piece, as every invoc solver's trajectories are), split the
    observation into its L2 projection ``P obs`` onto that space and the rest
    ``r``.  By orthogonality

    .. math::

        \\int \\|pred - obs\\|^2 = \\int \\|pred - P obs\\|^2 + \\int \\|r\\|^2,

    where the first term is integrated exactly by the prediction's own
    ``q``-point Gauss rule and the second is a constant.  Both ``P obs`` at
    the Gauss nodes and the constant are computed once per mesh on the merged
    breakpoints, so each call costs one evaluation of the prediction at its
    own nodes, however finely the observation is sampled.  The first call
    for each mesh is checked against :func:`trajectory_error` and, should the
    prediction not be polynomial of that degree, that mesh falls back to the
    direct computation.

    Parameters
    ----------
    observed : Trajectory
    rtol : float
        Agreement required by the first-call check: relative, plus 1e-13
        times ``integral ||[x_obs; u_obs]||^2`` for rounding.  Default 1e-9.
    """

    def __init__(self, observed: Trajectory, rtol: float = 1e-9):
        if not isinstance(observed, Trajectory):
            raise ValueError(f"observed must be a Trajectory, got {type(observed).__name__}")
        self.observed = observed
        self.rtol = float(rtol)
        self._obs_points = _points_per_piece(observed)
        self._cache: dict[tuple, Any] = {}

    def _projection(self, predicted: Trajectory, q: int):
        """Gauss nodes/weights of the prediction, ``P obs`` there, and ``int ||r||^2``."""
        obs = self.observed
        b = predicted.breaks
        nodes, w = predicted.quadrature(q)                      # (Ni*q,)
        # Fine rule on merged breaks, exact for obs (degree < q_obs) times a
        # Legendre polynomial of degree < q.
        fine_q = max(q, self._obs_points)
        fn, fw = predicted.quadrature(fine_q, breaks=obs.breaks)
        piece = np.clip(np.searchsorted(b, fn, side="right") - 1, 0, b.shape[0] - 2)
        a, h = b[piece], b[piece + 1] - b[piece]
        z_fine = 2.0 * (fn - a) / h - 1.0                       # local coordinate in [-1, 1]
        leg_fine = np.polynomial.legendre.legvander(z_fine, q - 1)   # (F, q)
        vals = np.hstack([obs.state_at(fn), obs.input_at(fn)])       # (F, n+m)
        Ni, dim = b.shape[0] - 1, vals.shape[1]
        # <L_p, obs> on each piece, divided by <L_p, L_p> = h / (2p + 1).
        moments = np.zeros((Ni, q, dim))
        np.add.at(moments, piece, (fw[:, None] * leg_fine)[:, :, None] * vals[:, None, :])
        coef = moments * ((2 * np.arange(q) + 1)[None, :, None] / _piece_lengths(b)[:, None, None])
        proj_fine = np.einsum("fp,fpd->fd", leg_fine, coef[piece])
        rest = float(fw @ np.sum((vals - proj_fine) ** 2, axis=1))
        piece_n = np.repeat(np.arange(Ni), q)
        z = 2.0 * (nodes - b[piece_n]) / _piece_lengths(b)[piece_n] - 1.0
        proj = np.einsum("np,npd->nd", np.polynomial.legendre.legvander(z, q - 1),
                         coef[piece_n])
        return nodes, w, proj, rest

    def __call__(self, predicted: Trajectory) -> float:
        obs = self.observed
        if not isinstance(predicted, Trajectory):
            raise ValueError(f"predicted must be a Trajectory, got {type(predicted).__name__}")
        if (predicted.n_states, predicted.n_inputs) != (obs.n_states, obs.n_inputs):
            raise ValueError(f"predicted has (n, m) = ({predicted.n_states}, "
                             f"{predicted.n_inputs}) but observed has ({obs.n_states}, "
                             f"{obs.n_inputs})")
        _check_same_horizon(predicted, obs, "predicted", "observed")
        q = _points_per_piece(predicted)
        key = (predicted.breaks.tobytes(), q)
        hit = self._cache.get(key)
        if hit is None:
            nodes, w, proj, rest = self._projection(predicted, q)
            fast = self._fast(predicted, nodes, w, proj, rest)
            slow = trajectory_error(predicted, obs)
            # Rounding in the projection is relative to the signals' size,
            # which matters when the prediction all but equals the observation.
            ok = abs(fast - slow) <= self.rtol * abs(slow) + 1e-13 * self._energy()
            self._cache[key] = (nodes, w, proj, rest) if ok else "direct"
            return slow
        if isinstance(hit, str):
            return trajectory_error(predicted, obs)
        return self._fast(predicted, *hit)

    def paths(self) -> list[str]:
        """For each prediction mesh seen so far, the computation it uses:
        ``"projection"`` (the fast split) or ``"direct"``."""
        return ["direct" if isinstance(v, str) else "projection" for v in self._cache.values()]

    def _energy(self) -> float:
        """``integral ||[x_obs; u_obs]||^2 dt``."""
        obs = self.observed
        n, w = obs.quadrature()
        return float(w @ (np.sum(obs.state_at(n) ** 2, axis=1)
                          + np.sum(obs.input_at(n) ** 2, axis=1)))

    @staticmethod
    def _fast(predicted, nodes, w, proj, rest) -> float:
        d = np.hstack([predicted.state_at(nodes), predicted.input_at(nodes)]) - proj
        return float(w @ np.sum(d * d, axis=1)) + rest


def _piece_lengths(breaks: np.ndarray) -> np.ndarray:
    """Lengths of the pieces between consecutive breaks."""
    return np.diff(breaks)


def feature_error(problem: "OptimalControlProblem", predicted: Trajectory,
                  observed: Trajectory, points: int | None = None) -> float:
    """``||mu(pred) - mu(obs)||^2`` with ``mu = integral phi dt`` (eq. 1.6).

    Parameters
    ----------
    problem : OptimalControlProblem
        Supplies the basis ``phi``.
    predicted, observed : Trajectory
    points : int, optional
        Quadrature nodes per piece for both feature vectors (default: each
        trajectory's own order).

    Returns
    -------
    float
    """
    _check_same_horizon(predicted, observed, "predicted", "observed")
    d = predicted.feature_vector(problem, points) - observed.feature_vector(problem, points)
    return float(d @ d)


def _boundary(problem: "OptimalControlProblem", observation: Trajectory):
    xf = observation.xf if problem.terminal_fixed.any() else None
    return observation.x0, xf


def on_observed_time(predicted: Trajectory, observed: Trajectory) -> Trajectory:
    """``predicted`` on ``observed``'s horizon, in normalized time.

    With a free final time a prediction ends when its own optimum says, not
    when the observation did; comparing them at equal fractions of their
    horizons (``t -> t0 + (t - t0) T_pred / T_obs``) matches start with
    start and arrival with arrival, and a wrong duration still shows in the
    velocities.  A prediction already on the observed horizon is returned
    as it is.
    """
    span = observed.tf - observed.t0
    if abs(predicted.t0 - observed.t0) <= 1e-9 * span and \
            abs(predicted.tf - observed.tf) <= 1e-9 * span:
        return predicted
    a, b = predicted.t0, observed.t0
    r = (predicted.tf - a) / span

    def wrap(fn):
        return lambda tq, nu=0: fn(a + (np.asarray(tq, float) - b) * r, nu) * r ** nu
    breaks = b + (predicted.breaks - a) / r
    t = b + (predicted.t - a) / r
    t[-1] = observed.tf
    breaks[-1] = observed.tf
    return Trajectory.from_interpolants(
        t, predicted.x, predicted.u, predicted.costate, wrap(predicted.state_interpolant),
        wrap(predicted.input_interpolant),
        None if predicted.costate_interpolant is None else wrap(predicted.costate_interpolant),
        stats=predicted.stats, quad_points=predicted.quad_points, breaks=breaks)


def predict(problem: "OptimalControlProblem", weights, observation: Trajectory, *,
            forward_options: dict | None = None) -> Trajectory:
    """The forward solution for ``weights`` from an observation's boundary conditions.

    Parameters
    ----------
    problem : OptimalControlProblem
    weights : array_like, shape (k,)
    observation : Trajectory
        Supplies ``x0 = observation.x0`` and, where ``problem.terminal``
        fixes components, ``xf = observation.xf``.  For a
        :class:`~invoc.discrete.DiscreteOptimalControlProblem`: a
        DiscreteTrajectory; the solve is DDP (``forward_options["method"]``
        may say "ilqr" or "direct") started from the observation's inputs.
    forward_options : dict, optional
        Keyword arguments of :func:`invoc.solve_forward` (``method``,
        ``intervals``, ``degree``, ``ipopt_options``...).  The observation is
        the warm start unless ``warm_start`` is given.

    Returns
    -------
    Trajectory

    Raises
    ------
    ForwardSolveError
        The forward solve did not converge.
    """
    from .forward import solve_forward

    if _is_discrete(problem):
        return _predict_discrete(problem, weights, observation, forward_options)
    if not isinstance(observation, Trajectory):
        raise ValueError(f"observation must be a Trajectory, got {type(observation).__name__}")
    observation.check_problem(problem, "observation")
    from .forward import OPTIONS, check_forward_options, default_method

    opts = check_options(forward_options, ("x0", "xf", "raise_on_failure"), "forward_options",
                         why="they come from the observation")
    method = opts.pop("method", None) or default_method(problem)
    check_forward_options(method, opts)
    if "warm_start" in OPTIONS[method]:
        opts.setdefault("warm_start", observation)
    x0, xf = _boundary(problem, observation)
    return solve_forward(problem, weights, x0, xf, method=method, **opts)


def _is_discrete(problem) -> bool:
    from .discrete import DiscreteOptimalControlProblem
    return isinstance(problem, DiscreteOptimalControlProblem)


def discrete_feature_error(problem, predicted, observed) -> float:
    """``||mu(pred) - mu(obs)||^2`` with the discrete feature vector
    ``mu = sum_k phi(k, x_k, u_k) + phi_T(x_T)`` (module docstring)."""
    for arg, tr in (("predicted", predicted), ("observed", observed)):
        tr.check_problem(problem, arg)
    d = problem.features(predicted.x, predicted.u) - problem.features(observed.x, observed.u)
    return float(d @ d)


def discrete_trajectory_error(predicted, observed, dt: float | None = None) -> float:
    """``dt (sum_k ||x_pred,k - x_obs,k||^2 + sum_k ||u_pred,k - u_obs,k||^2)``.

    Parameters
    ----------
    predicted, observed : DiscreteTrajectory
        Same horizon and dimensions.
    dt : float, optional
        Step; default the trajectories' ``dt`` (1 where neither has one).
    """
    from .discrete import DiscreteTrajectory
    for arg, tr in (("predicted", predicted), ("observed", observed)):
        if not isinstance(tr, DiscreteTrajectory):
            raise ValueError(f"{arg} must be a DiscreteTrajectory, got {type(tr).__name__}")
    if predicted.x.shape != observed.x.shape or predicted.u.shape != observed.u.shape:
        raise ValueError(f"predicted has x {predicted.x.shape}, u {predicted.u.shape} but "
                         f"observed has x {observed.x.shape}, u {observed.u.shape}")
    if dt is None:
        dt = observed.dt if observed.dt is not None else (predicted.dt or 1.0)
    return float(dt * (np.sum((predicted.x - observed.x) ** 2)
                       + np.sum((predicted.u - observed.u) ** 2)))


def _predict_discrete(problem, weights, observation, forward_options):
    from .discrete import DiscreteTrajectory
    from .forward import solve_forward

    if not isinstance(observation, DiscreteTrajectory):
        raise ValueError(f"observation must be a DiscreteTrajectory for a discrete problem, "
                         f"got {type(observation).__name__}")
    observation.check_problem(problem, "observation")
    opts = check_options(forward_options, ("x0", "xf", "raise_on_failure"), "forward_options",
                         why="they come from the observation")
    from .forward import OPTIONS, check_forward_options

    method = opts.pop("method", None) or "ddp"
    check_forward_options(method, opts)
    if "initial_inputs" in OPTIONS[method]:
        opts.setdefault("initial_inputs", observation.u)
    xf = observation.xf if problem.terminal == "fixed" else None
    return solve_forward(problem, weights, observation.x0, xf, method=method, **opts)


def evaluate(problem: "OptimalControlProblem", weights, observations,
             true_weights=None, *, forward_options: dict | None = None) -> dict[str, Any]:
    """All metrics of learned weights against observations (and true weights).

    Parameters
    ----------
    problem : OptimalControlProblem
    weights : array_like, shape (k,)
        Learned weights.
    observations : Trajectory or sequence of Trajectory
    true_weights : array_like, shape (k,), optional
        When given, the parameter errors are included.
    forward_options : dict, optional
        For :func:`predict`.

    Returns
    -------
    dict
        ``feature_error`` and ``trajectory_error``: means over observations
        of the per-observation errors (``nan`` if a prediction failed);
        ``n_failed_predictions``; with ``true_weights``, ``parameter_error``
        (unit norm) and ``parameter_error_first`` (first weight 1; ``nan``
        when either first weight is zero).
    """
    from .discrete import DiscreteTrajectory

    discrete = _is_discrete(problem)
    kind = DiscreteTrajectory if discrete else Trajectory
    if isinstance(observations, kind):
        observations = [observations]
    if not isinstance(observations, Sequence) or len(observations) == 0:
        raise ValueError(f"observations must be a {kind.__name__} or a non-empty list of them")
    c = problem.check_weights(weights)
    feats, trajs, failed = [], [], 0
    for i, obs in enumerate(observations):
        if not isinstance(obs, kind):
            raise ValueError(f"observation {i} is a {type(obs).__name__}, not a "
                             f"{kind.__name__}")
        try:
            pred = predict(problem, c, obs, forward_options=forward_options)
        except ForwardSolveError:
            failed += 1
            feats.append(np.nan)
            trajs.append(np.nan)
            continue
        if discrete:
            feats.append(discrete_feature_error(problem, pred, obs))
            trajs.append(discrete_trajectory_error(pred, obs, problem.dt))
            continue
        if problem.free_final_time:
            # Each trajectory's features over its own horizon; the states
            # compared in normalized time (on_observed_time).
            d = pred.feature_vector(problem) - obs.feature_vector(problem)
            feats.append(float(d @ d))
            trajs.append(trajectory_error(on_observed_time(pred, obs), obs))
            continue
        feats.append(feature_error(problem, pred, obs))
        trajs.append(trajectory_error(pred, obs))
    out: dict[str, Any] = {
        "feature_error": float(np.mean(feats)),
        "trajectory_error": float(np.mean(trajs)),
        "n_failed_predictions": failed,
    }
    if true_weights is not None:
        out.update(parameter_errors(c, problem.check_weights(true_weights, "true_weights")))
    return out


def parameter_errors(weights, true_weights) -> dict[str, float]:
    """Both parameter errors of Table 2.1: ``parameter_error`` (unit norm) and
    ``parameter_error_first`` (first weight 1; ``nan`` when either first
    weight is zero)."""
    out = {"parameter_error": parameter_error(weights, true_weights, "unit")}
    try:
        out["parameter_error_first"] = parameter_error(weights, true_weights, "first")
    except ValueError:
        out["parameter_error_first"] = float("nan")
    return out
