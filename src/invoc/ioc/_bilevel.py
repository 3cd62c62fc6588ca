"""What the three bi-level IOC methods share: forward solves in an inner loop.

Mombaur's, Abbeel and Ng's and Ratliff's methods (section 2.1) each solve the
forward problem (1.1) for candidate weights, once per observation and from
that observation's own boundary conditions.  :class:`ForwardSolves` does
those solves through :func:`invoc.forward.solve_forward` (the cached NLP with
the weights as parameters), warm-starts each from the previous solution for
the same observation (or from the observation itself), counts them, and
turns a solver failure into a recorded bad candidate instead of an exception.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ForwardSolveError
from ..forward import OPTIONS as FORWARD_OPTIONS
from ..forward import check_forward_options as _check_solver_options
from ..forward import default_method as default_forward_method
from ..forward import solve_forward
from ..metrics import normalize_weights
from .._validate import check_horizon as _check_horizon
from .._validate import check_int, check_options
from ..trajectory import Trajectory
from .result import IOCResult
from ._observations import check_observations

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["ForwardSolves", "ForwardFailure", "initial_guess", "finish_weights",
           "check_forward_options", "check_stall", "WARM_STARTS", "STALL_FLOOR",
           "STALL_FACTOR", "UNBOUNDED_FACTOR"]

WARM_STARTS = ("observation", "previous", "none")

#: ``forward_stall_iterations="adaptive"``: a forward solve stops after
#: ``max(STALL_FLOOR, STALL_FACTOR * s)`` iterations without progress, ``s``
#: the longest such run among the same fit's successful solves so far.
#: Measured (Table 2.1, unicycle trial 38 under the improved protocol): the
#: failing solves cycle without progress from their first iterations until
#: IPOPT's ``max_iter`` (1000), while successful solves had runs of at most
#: 439 iterations; most fits' successful solves have runs under 20.
STALL_FLOOR = 200
STALL_FACTOR = 2.0

#: ``forward_stall_iterations="adaptive"`` also gives up on a forward problem
#: that is unbounded below: a solve stops once 50 consecutive iterates
#: (:data:`invoc.forward._stall.FLOOR_ITERATIONS`) had an objective below
#: ``-UNBOUNDED_FACTOR * (1 + F)``, ``F`` the largest ``|objective|`` of the
#: same fit's successful solves so far (no floor before the first success).
#: Measured (Table 2.1, dissertation protocol, unicycle trial 43, all 404
#: successful and 6 of the 164 failing solves replayed with every iterate
#: recorded): the successful solves' iterates never went below
#: ``-0.35 (1 + F)``, ``F = 67.6``; the failing ones, whose weights make
#: ``c^T phi`` unbounded below, passed ``-1e4`` after 34-80 of IPOPT's 1000
#: iterations and kept falling.  A solve that converges can still dip below
#: the floor for a few iterates (elastica trial 2: four, down to -778, with
#: ``F`` about 0.01), hence the 50.
UNBOUNDED_FACTOR = 100.0


def check_stall(value) -> "int | str | None":
    """Validate ``forward_stall_iterations``: None, ``"adaptive"`` or an int >= 1."""
    if value is None or value == "adaptive":
        return value
    if isinstance(value, str):
        raise ValueError(f"forward_stall_iterations must be None, 'adaptive' or an int >= 1, "
                         f"got {value!r}")
    return check_int(value, "forward_stall_iterations", 1)


# solve_forward arguments that the bi-level machinery sets itself.
_RESERVED = ("x0", "xf", "warm_start", "raise_on_failure", "weights", "problem")


@dataclass(frozen=True)
class ForwardFailure:
    """A forward solve that did not converge inside an IOC method.

    Attributes
    ----------
    iteration : int
        The method's iteration when it happened.
    observation : int
        Index of the observation whose boundary conditions were used.
    weights : ndarray, shape (k,)
        The candidate weights.
    status : str
        The forward solver's status.
    """

    iteration: int
    observation: int
    weights: np.ndarray
    status: str


def check_forward_options(forward_options: dict | None, problem=None) -> dict:
    """Validate the ``forward_options=`` pass-through of a bi-level method.

    ValueError for the keys the method sets itself, TypeError (from
    :func:`invoc.forward.check_forward_options`) for a keyword the chosen
    forward method does not take, before any solve runs.
    """
    opts = check_options(forward_options, _RESERVED, "forward_options",
                         why="the IOC method sets them (boundary conditions come from each "
                         "observation)")
    options = dict(opts)
    method = options.pop("method", None) or (
        "collocation" if problem is None else default_forward_method(problem))
    _check_solver_options(method, options)
    return opts


def check_horizon(problem: "OptimalControlProblem", observations: list[Trajectory]) -> None:
    """Each observation must span the problem's horizon ``[t0, tf]``."""
    for i, obs in enumerate(observations):
        _check_horizon(problem, obs, f"observation {i}")


def boundary_of(problem: "OptimalControlProblem", obs: Trajectory):
    """The final state to impose for an observation: its own, where fixed."""
    return obs.xf if problem.terminal_fixed.any() else None


class ForwardSolves:
    """Forward solves for candidate weights, per observation, counted and warm-started.

    Parameters
    ----------
    problem : OptimalControlProblem
    observations : list of Trajectory
        Each supplies its boundary conditions: ``x0 = obs.x0`` and, where
        ``problem.terminal`` fixes components, ``xf = obs.xf``.
    forward_options : dict
        Keyword arguments of :func:`invoc.solve_forward` (validated by
        :func:`check_forward_options`).
    warm_start : {"observation", "previous", "none"}
        Start each solve from the observation itself, from the last
        successful solution for the same observation (the observation before
        there is one), or cold.  A failed solve is retried once from the other
        of the first two guesses.
    problems : list of OptimalControlProblem, optional
        One problem per observation to solve instead of ``problem`` (Ratliff's
        loss-augmented problems); their weights have their own length.
    stall : None, "adaptive" or int
        When to give up on a forward solve that makes no progress (the
        forward method's ``stall_iterations``; ignored by a method without
        it): never (None), after that many iterations without progress, or
        (``"adaptive"``) after ``max(STALL_FLOOR, STALL_FACTOR * s)`` of them,
        ``s`` the longest run without progress of the successful solves so
        far, or once 50 consecutive iterates had an objective below
        ``-UNBOUNDED_FACTOR * (1 + F)``, ``F`` the largest ``|objective|`` of
        the successful solves so far (a forward problem unbounded below).  A
        solve stopped this way counts as failed (status ``"Stalled (no
        progress)"`` or ``"Objective below floor (unbounded below)"``) and is
        retried like any other.

    Attributes
    ----------
    n_solves : int
        Forward solves attempted (successful or not).
    failures : list of ForwardFailure
        The solves that failed.
    solve_time : float
        Seconds spent inside the forward solver.
    """

    def __init__(self, problem: "OptimalControlProblem", observations: list[Trajectory],
                 forward_options: dict, warm_start: str = "observation",
                 problems: list | None = None, stall: "int | str | None" = None):
        if warm_start not in WARM_STARTS:
            raise ValueError(f"forward_warm_start must be one of {WARM_STARTS}, got "
                             f"{warm_start!r}")
        self.problem = problem
        self.observations = observations
        self.forward_options = forward_options
        # A method that needs no initial guess (riccati) gets none, and is not
        # retried from another.
        method = forward_options.get("method") or default_forward_method(problem)
        self.warm_mode = warm_start if "warm_start" in FORWARD_OPTIONS[method] else "none"
        self.stall = check_stall(stall) if "stall_iterations" in FORWARD_OPTIONS[method] \
            else None
        self.longest_stall = 0          # over the successful solves
        self.largest_objective: float | None = None   # largest |objective|, the same
        #: What each attempt was given: the initial guess (None: the solver's
        #: neutral default), the stall window and the objective floor, in order.
        self.given: list[dict] = []
        self.problems = problems if problems is not None else [problem] * len(observations)
        self._last: list[Trajectory | None] = [None] * len(observations)
        self.n_solves = 0
        self.failures: list[ForwardFailure] = []
        self.solve_time = 0.0

    @property
    def n_failed(self) -> int:
        return len(self.failures)

    def _guesses(self, i: int) -> list:
        """Initial guesses to try for observation ``i``, in order."""
        if self.warm_mode == "none":
            return [None]
        obs, last = self.observations[i], self._last[i]
        order = [last, obs] if self.warm_mode == "previous" else [obs, last]
        return [g for g in order if g is not None]

    def _attempt(self, weights: np.ndarray, i: int, iteration: int,
                 warm: Trajectory | None) -> Trajectory | None:
        obs = self.observations[i]
        xf = boundary_of(self.problem, obs)
        self.n_solves += 1
        start = time.perf_counter()
        guess = {} if self.warm_mode == "none" else {"warm_start": warm}
        window = self._stall_window()
        if window is not None:
            guess["stall_iterations"] = window
        floor = self._objective_floor()
        if floor is not None:
            guess["objective_floor"] = floor
        self.given.append({"observation": i, "warm_start": warm if guess.get("warm_start")
                           is not None else None, "stall_iterations": window,
                           "objective_floor": floor})
        try:
            traj = solve_forward(self.problems[i], weights, obs.x0, xf, raise_on_failure=True,
                                 **guess, **self.forward_options)
        except ForwardSolveError as exc:
            self.solve_time += time.perf_counter() - start
            self.failures.append(ForwardFailure(iteration, i, np.array(weights, float),
                                                str(exc.status or exc)))
            return None
        self.solve_time += time.perf_counter() - start
        longest = (traj.stats.extra or {}).get("longest_stall") if traj.stats else None
        if longest is not None:
            self.longest_stall = max(self.longest_stall, int(longest))
        if not (np.all(np.isfinite(traj.x)) and np.all(np.isfinite(traj.u))):
            self.failures.append(ForwardFailure(iteration, i, np.array(weights, float),
                                                "non-finite solution"))
            return None
        objective = traj.stats.objective if traj.stats else None
        if objective is not None and np.isfinite(objective):
            self.largest_objective = max(self.largest_objective or 0.0, abs(float(objective)))
        return traj

    def _objective_floor(self) -> float | None:
        if self.stall != "adaptive" or self.largest_objective is None:
            return None
        return -UNBOUNDED_FACTOR * (1.0 + self.largest_objective)

    def _stall_window(self) -> int | None:
        if self.stall == "adaptive":
            return int(max(STALL_FLOOR, np.ceil(STALL_FACTOR * self.longest_stall)))
        return self.stall

    def solve(self, weights: np.ndarray, i: int, iteration: int) -> Trajectory | None:
        """Solve for observation ``i``; None (and a recorded failure) if it fails.

        A solve that fails is retried once from the other initial guess
        (the observation, or the last successful solution for it) when
        there is one: a poor initial guess is the commonest cause of a
        failure that another guess cures.  Both attempts count as forward
        solves, and each failed one as a failure.
        """
        traj = None
        for guess in self._guesses(i):
            traj = self._attempt(weights, i, iteration, guess)
            if traj is not None:
                break
        if traj is not None:
            self._last[i] = traj
        return traj

    def solve_all(self, weights: np.ndarray, iteration: int) -> list[Trajectory] | None:
        """Solve for every observation; None as soon as one fails.

        Stopping at the first failure spares the remaining solves for a
        candidate that is already known to be bad.
        """
        out = []
        for i in range(len(self.observations)):
            traj = self.solve(weights, i, iteration)
            if traj is None:
                return None
            out.append(traj)
        return out

    def failure_records(self) -> list[dict[str, Any]]:
        return [{"iteration": f.iteration, "observation": f.observation,
                 "weights": f.weights, "status": f.status} for f in self.failures]


def prepare(problem: "OptimalControlProblem", observations, forward_options) -> tuple[list, dict]:
    """Validate the common inputs; return the observations as a list and the options."""
    obs = check_observations(problem, observations)
    check_horizon(problem, obs)
    return obs, check_forward_options(forward_options, problem)


def as_rng(seed) -> np.random.Generator:
    """A Generator from an int seed, a Generator, or None (seed 0)."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None:
        return np.random.default_rng(0)
    return np.random.default_rng(check_int(seed, "seed (an int or a numpy Generator)"))


def initial_guess(problem: "OptimalControlProblem", initial, seed, *,
                    positive: bool) -> np.ndarray:
    """The initial guess: ``initial`` validated, or seeded uniform random weights.

    The random guess is uniform on [0.1, 1] per weight: positive, so that the
    first forward problem is well posed, and within a decade of each other.
    """
    if initial is not None:
        c = problem.check_weights(initial, "initial_weights")
        if positive and np.any(c <= 0):
            raise ValueError(f"initial_weights must be positive, got {c}")
        if not positive and np.any(c < 0):
            raise ValueError(f"initial_weights must be nonnegative, got {c}")
        if not np.any(c != 0):
            raise ValueError("initial_weights must not be all zero")
        return c
    return as_rng(seed).uniform(0.1, 1.0, problem.n_basis)


def finish_weights(c: np.ndarray, normalization: str, index: int = 0,
                   value: float = 1.0) -> tuple[np.ndarray, str]:
    """Scale the learned weights to the requested normalization.

    Returns the weights and the normalization actually applied: ``"first"``
    (``c[index] = value``) falls back to ``"unit"`` when that weight is zero
    (possible for the nonnegative max-margin and MMP weights); the caller
    reports it.
    """
    if normalization == "first":
        try:
            return value * normalize_weights(c, "first", index), "first"
        except ValueError:
            return normalize_weights(c, "unit"), "unit"
    return normalize_weights(c, normalization), normalization


def bilevel_result(method: str, problem: "OptimalControlProblem", raw_weights: np.ndarray,
                   solves: ForwardSolves, start: float, *, success: bool, message: str,
                   residual: float, residual_measure: str, history: list[dict],
                   progress: str, n_iterations: int, normalization: str,
                   normalization_index: int = 0, normalization_value: float = 1.0,
                   options: dict, extra: dict) -> IOCResult:
    """The IOCResult of a bi-level method, built the same way for all three.

    The weights are scaled to the normalization; every history entry gets
    ``"progress"``, the value of its ``progress`` key (the method's progress
    measure); the forward-solve counts, failures and solve time come from
    ``solves``.
    """
    weights, applied = finish_weights(raw_weights, normalization, normalization_index,
                                      normalization_value)
    for entry in history:
        entry["progress"] = entry.get(progress)
    return IOCResult(
        weights=weights, method=method, success=bool(success), message=message,
        normalization=applied, residual=residual, residual_measure=residual_measure,
        n_forward_solves=solves.n_solves, n_failed_forward_solves=solves.n_failed,
        n_iterations=int(n_iterations), history=history,
        elapsed=time.perf_counter() - start, basis_names=tuple(problem.basis_names),
        options=options,
        extra={**extra, "failures": solves.failure_records(),
               "forward_solve_time": solves.solve_time, "progress_measure": progress})


def check_normalization(normalization: str) -> str:
    if normalization not in ("first", "unit"):
        raise ValueError(f"normalization must be 'first' or 'unit', got {normalization!r}")
    return normalization


