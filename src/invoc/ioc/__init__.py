"""Inverse optimal control: learn the weights ``c`` from observations.

One entry point, :func:`fit`, with ``method=`` choosing the algorithm (one
module each), and one result type, :class:`IOCResult`.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import TYPE_CHECKING

from .._interrupt import interruptible
from .._validate import check_within_horizon
from ..trajectory import Trajectory
from .result import IOCResult

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["fit", "IOCResult", "METHODS", "check_observations"]

#: method name -> "module:function"; each function takes
#: ``(problem, observations, **options)`` and returns an IOCResult.
METHODS = {
    "residual": "invoc.ioc.residual:fit_residual",
    "mombaur": "invoc.ioc.mombaur:fit_mombaur",
    "abbeel": "invoc.ioc.abbeel:fit_abbeel",
    "ratliff": "invoc.ioc.ratliff:fit_ratliff",
    "eiv": "invoc.ioc.eiv:fit_eiv",
}

#: The methods for a :class:`~invoc.discrete.DiscreteOptimalControlProblem`.
DISCRETE_METHODS = {
    "residual": "invoc.ioc.discrete_residual:fit_discrete_residual",
    "eiv": "invoc.ioc.discrete_eiv:fit_discrete_eiv",
}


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


def fit(problem: "OptimalControlProblem", observations, method: str = "residual",
        **options) -> IOCResult:
    """Learn cost weights under which ``observations`` are optimal for ``problem``.

    Parameters
    ----------
    problem : OptimalControlProblem
        Dynamics and basis functions.
    observations : Trajectory or list of Trajectory
        Observed trajectories; each may have its own boundary conditions and
        time grid.
    method : str
        One of :data:`METHODS`: ``"residual"`` (the dissertation's method,
        no forward solves), ``"mombaur"``, ``"abbeel"``, ``"ratliff"``.
        For a discrete-time problem: ``"residual"``
        (:mod:`invoc.ioc.discrete_residual`) or ``"eiv"``
        (:mod:`invoc.ioc.discrete_eiv`).
    **options
        The chosen method's options, documented in its module
        (:mod:`invoc.ioc.residual`, ...).  An unknown option raises TypeError.

    Returns
    -------
    IOCResult

    Raises
    ------
    KeyboardInterrupt
        Ctrl-C (SIGINT) during the fit stops it, also inside IPOPT, which
        would otherwise report an interrupted solve as an ordinary failure.
    """
    from ..discrete import DiscreteOptimalControlProblem
    table = DISCRETE_METHODS if isinstance(problem, DiscreteOptimalControlProblem) else METHODS
    if method not in table:
        kind = " for a discrete-time problem" if table is DISCRETE_METHODS else ""
        raise ValueError(f"method must be one of {sorted(table)}{kind}, got {method!r}")
    module, func = table[method].split(":")
    fn = getattr(importlib.import_module(module), func)
    # Ctrl-C stops the fit with KeyboardInterrupt, even where a solver swallowed it.
    with interruptible():
        return fn(problem, observations, **options)
