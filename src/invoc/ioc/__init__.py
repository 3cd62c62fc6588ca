"""Inverse optimal control: learn the weights ``c`` from observations.

One entry point, :func:`fit`, with ``method=`` choosing the algorithm (one
module each), and one result type, :class:`IOCResult`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._interrupt import interruptible
from ..discrete import DiscreteOptimalControlProblem
from ._observations import check_observations
from .abbeel import fit_abbeel
from .discrete_eiv import fit_discrete_eiv
from .discrete_residual import fit_discrete_residual
from .eiv import fit_eiv
from .mombaur import fit_mombaur
from .profile import ProfileInterval, profile_intervals
from .ratliff import fit_ratliff
from .residual import fit_residual
from .result import IOCResult

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["fit", "IOCResult", "METHODS", "check_observations", "profile_intervals",
           "ProfileInterval"]

#: method name -> function; each takes ``(problem, observations, **options)``
#: and returns an IOCResult.
METHODS = {
    "residual": fit_residual,
    "mombaur": fit_mombaur,
    "abbeel": fit_abbeel,
    "ratliff": fit_ratliff,
    "eiv": fit_eiv,
}

#: The methods for a :class:`~invoc.discrete.DiscreteOptimalControlProblem`.
DISCRETE_METHODS = {
    "residual": fit_discrete_residual,
    "eiv": fit_discrete_eiv,
}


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
        One of :data:`METHODS`:

        ``"residual"`` (default)
            The dissertation's residual method: the weights from the
            residual of the optimality conditions along the observations,
            no forward solves
            (:func:`invoc.ioc.residual.fit_residual`).
        ``"eiv"``
            Errors-in-variables: states, inputs, costates and weights
            estimated together from noisy or partial samples
            (:func:`invoc.ioc.eiv.fit_eiv`).
        ``"mombaur"``
            Bi-level (section 2.1.1): Nelder-Mead on the weights of the
            summed trajectory error of forward solves
            (:func:`invoc.ioc.mombaur.fit_mombaur`).
        ``"abbeel"``
            Bi-level (section 2.1.2): max-margin matching of the feature
            vector
            (:func:`invoc.ioc.abbeel.fit_abbeel`).
        ``"ratliff"``
            Bi-level (section 2.1.3): maximum margin planning by
            subgradient descent
            (:func:`invoc.ioc.ratliff.fit_ratliff`).

        For a discrete-time problem: ``"residual"``
        (:func:`invoc.ioc.discrete_residual.fit_discrete_residual`) or
        ``"eiv"`` (:func:`invoc.ioc.discrete_eiv.fit_discrete_eiv`).
    **options
        The chosen method's options, documented with its function; the names
        shared by all methods are in ``docs/vocabulary.md``.  An unknown
        option raises TypeError.

    Returns
    -------
    IOCResult
    """
    # A problem class may bring its own implementations of the methods (the
    # geometric rod of invoc.systems.rod): its ``ioc_methods`` table of
    # "module:function" entries, imported on use.
    custom = getattr(problem, "ioc_methods", None)
    if custom is not None:
        if method not in custom:
            raise ValueError(f"method must be one of {sorted(custom)} for "
                             f"{type(problem).__name__}, got {method!r}")
        import importlib
        module, func = custom[method].split(":")
        return getattr(importlib.import_module(module), func)(problem, observations, **options)
    table = DISCRETE_METHODS if isinstance(problem, DiscreteOptimalControlProblem) else METHODS
    if method not in table:
        kind = " for a discrete-time problem" if table is DISCRETE_METHODS else ""
        raise ValueError(f"method must be one of {sorted(table)}{kind}, got {method!r}")
    # Ctrl-C stops the fit with KeyboardInterrupt, even where a solver swallowed it.
    with interruptible():
        return table[method](problem, observations, **options)
