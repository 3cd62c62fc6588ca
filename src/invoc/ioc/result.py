"""The result object shared by every IOC method."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["IOCResult"]


@dataclass
class IOCResult:
    """The outcome of :func:`invoc.fit`, whatever the method.

    Attributes
    ----------
    weights : ndarray, shape (k,)
        Learned weights ``c``, scaled by the requested normalization (by
        default ``weights[0] == 1``).
    method : str
        The IOC method used.
    success : bool
        Whether the method reached its own convergence criterion.
    message : str
        Why it stopped.
    normalization : str
        The normalization applied to ``weights``.
    residual : float or None
        The method's optimal objective: for the residual method the summed
        squared violation of the necessary conditions; for the bi-level
        methods their final progress measure.
    residual_per_observation : ndarray, shape (M,), or None
        The same per observation, where the method separates it.
    costates : list of Trajectory, or None
        The recovered costates ``p_i(t)`` (residual-type methods), as
        trajectories whose ``costate`` field is filled.
    eigenvalues : ndarray, shape (k,), or None
        Eigenvalues of the reduced quadratic form ``H`` in the weights,
        ascending.
    condition : float or None
        Ratio of the largest eigenvalue of ``H`` to the smallest one left
        after the normalization; large values mean poorly identified weights.
    unidentified : list of ndarray
        Unit directions in weight space that the data do not determine
        (beyond the normalization); empty when all weights are identified.
    n_forward_solves : int
        Forward optimal-control solves performed (0 for the residual method).
    n_failed_forward_solves : int
        Forward solves that failed and were treated as bad candidates.
    n_iterations : int
        Iterations of the method's outer loop (0 for direct methods).
    history : list of dict
        Per iteration: at least ``weights`` and the method's progress measure.
    elapsed : float
        Wall time of the fit in seconds.
    basis_names : tuple of str
        Names of the basis functions, in the order of ``weights``.
    trajectories : list of Trajectory, or None
        Estimated (denoised, completed) trajectories with their costates, for
        methods that estimate them (``"eiv"``).
    noise_levels : dict or None
        Noise standard deviation per measured channel (``"x1"``, ``"u1"``...),
        given or estimated (``"eiv"``).
    goodness_of_fit : float or None
        Mean squared residual normalized by the noise levels (``"eiv"``):
        about 1 when the model explains the data, much larger when it does not.
    options : dict
        The options the method ran with.
    extra : dict
        Method-specific details.
    """

    weights: np.ndarray
    method: str
    success: bool = True
    message: str = ""
    normalization: str = "first"
    residual: float | None = None
    residual_per_observation: np.ndarray | None = None
    costates: list | None = None
    eigenvalues: np.ndarray | None = None
    condition: float | None = None
    unidentified: list = field(default_factory=list)
    n_forward_solves: int = 0
    n_failed_forward_solves: int = 0
    n_iterations: int = 0
    history: list = field(default_factory=list)
    elapsed: float = 0.0
    basis_names: tuple = ()
    trajectories: list | None = None
    noise_levels: dict | None = None
    goodness_of_fit: float | None = None
    options: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        w = np.array2string(np.asarray(self.weights), precision=6)
        return (f"IOCResult(method={self.method!r}, success={self.success}, weights={w}, "
                f"residual={self.residual!r}, n_forward_solves={self.n_forward_solves}, "
                f"elapsed={self.elapsed:.3g}s)")
