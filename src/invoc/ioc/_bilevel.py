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
from ..forward import solve_forward
from ..metrics import normalize_weights
from ..trajectory import Trajectory
from . import check_observations

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["ForwardSolves", "ForwardFailure", "initial_guess", "finish_weights",
           "check_forward_options", "WARM_STARTS"]

WARM_STARTS = ("observation", "previous", "none")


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


def check_forward_options(forward_options: dict | None) -> dict:
    """Validate the ``forward_options=`` pass-through of a bi-level method."""
    if forward_options is None:
        return {}
    if not isinstance(forward_options, dict):
        raise ValueError(f"forward_options must be a dict of solve_forward arguments, got "
                         f"{type(forward_options).__name__}")
    for key in _RESERVED:
        if key in forward_options:
            raise ValueError(f"forward_options may not set {key!r}: the IOC method sets it "
                             "(boundary conditions come from each observation)")
    return dict(forward_options)


def check_horizon(problem: "OptimalControlProblem", observations: list[Trajectory]) -> None:
    """Each observation must span the problem's horizon ``[t0, tf]`` (for a free
    final time: start at ``t0`` and end inside ``tf_bounds``)."""
    for i, obs in enumerate(observations):
        problem.horizon_of(obs, f"observation {i}")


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
                 problems: list | None = None):
        if warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start must be one of {WARM_STARTS}, got {warm_start!r}")
        self.problem = problem
        self.observations = observations
        self.forward_options = forward_options
        self.warm_mode = warm_start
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
        try:
            traj = solve_forward(self.problems[i], weights, obs.x0, xf, warm_start=warm,
                                 raise_on_failure=True, **self.forward_options)
        except ForwardSolveError as exc:
            self.solve_time += time.perf_counter() - start
            self.failures.append(ForwardFailure(iteration, i, np.array(weights, float),
                                                str(exc.status or exc)))
            return None
        self.solve_time += time.perf_counter() - start
        if not (np.all(np.isfinite(traj.x)) and np.all(np.isfinite(traj.u))):
            self.failures.append(ForwardFailure(iteration, i, np.array(weights, float),
                                                "non-finite solution"))
            return None
        return traj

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
    return obs, check_forward_options(forward_options)


def as_rng(seed) -> np.random.Generator:
    """A Generator from an int seed, a Generator, or None (seed 0)."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None:
        return np.random.default_rng(0)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an int or a numpy Generator, got {seed!r}")
    return np.random.default_rng(int(seed))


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


def finish_weights(c: np.ndarray, normalization: str) -> tuple[np.ndarray, str]:
    """Scale the learned weights to the requested normalization.

    Returns the weights and the normalization actually applied: ``"first"``
    falls back to ``"unit"`` when the first weight is zero (possible for the
    nonnegative max-margin and MMP weights); the caller reports it.
    """
    if normalization == "first":
        try:
            return normalize_weights(c, "first"), "first"
        except ValueError:
            return normalize_weights(c, "unit"), "unit"
    return normalize_weights(c, normalization), normalization


def check_normalization(normalization: str) -> str:
    if normalization not in ("first", "unit"):
        raise ValueError(f"normalization must be 'first' or 'unit', got {normalization!r}")
    return normalization


def check_positive(value, arg: str, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{arg} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{arg} must be {'nonnegative' if allow_zero else 'positive'} "
                         f"and finite, got {value!r}")
    return v


def check_count(value, arg: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{arg} must be an integer >= {minimum}, got {value!r}")
    return int(value)
