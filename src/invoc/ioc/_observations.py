"""The check every IOC method makes of its observations."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from .._validate import check_within_horizon
from ..trajectory import Trajectory

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["check_observations"]


def check_observations(problem: "OptimalControlProblem", observations) -> list[Trajectory]:
    """Return ``observations`` as a non-empty list of trajectories matching ``problem``.

    Raises ValueError naming the offending observation's index: wrong
    dimensions, or samples outside the problem's horizon ``[t0, tf]`` (to
    :data:`invoc._validate.HORIZON_RTOL` of its length).
    """
    if isinstance(observations, Trajectory) or hasattr(observations, "missing_channels"):
        observations = [observations]
    if not isinstance(observations, Sequence) or isinstance(observations, (str, bytes)):
        raise ValueError("observations must be a Trajectory or a list of Trajectory")
    if len(observations) == 0:
        raise ValueError("observations is empty")
    out = []
    for i, obs in enumerate(observations):
        if hasattr(obs, "missing_channels"):    # raw Samples: say what is missing
            missing = obs.missing_channels(problem)
            what = (f"lacks channels {', '.join(missing)}" if missing else
                    "is raw samples, not a continuous trajectory")
            raise ValueError(
                f"observation {i} {what}: this method needs complete, continuous "
                "trajectories of every state and input; use method='eiv' for partial or "
                "noisy samples, or build a Trajectory with invoc.observe.from_samples")
        if not isinstance(obs, Trajectory):
            raise ValueError(f"observation {i} is a {type(obs).__name__}, not a Trajectory")
        obs.check_problem(problem, f"observation {i}")
        # A trajectory on another interval would be fitted as if it were on
        # this one: wrong weights for a time-varying problem, silently.  Part
        # of the horizon is fine (the residual method fits cut-short
        # observations); methods that need all of it check that themselves.
        check_within_horizon(problem, obs, f"observation {i}")
        out.append(obs)
    return out
