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
        The normalization applied to ``weights``: ``"first"``
        (``weights[normalization_index] == normalization_value``), ``"unit"``
        or ``"nonnegative"`` (see ``docs/vocabulary.md``); the exact
        constraint is in ``extra["normalization_detail"]`` where the method
        records it.
    residual : float or None
        The method's own objective at the returned weights; which quantity
        that is, is named by ``residual_measure``.
    residual_measure : str
        ``"residual"`` (residual method: the summed squared violation of the
        necessary conditions ``c^T H c``), ``"goodness_of_fit"`` (eiv),
        ``"trajectory_error"`` (mombaur) or ``"feature_error"`` (abbeel,
        ratliff), the last two as defined in :mod:`invoc.metrics`.
    residual_per_observation : ndarray, shape (M,), or None
        The same per observation, where the method separates it.
    costates : list of Trajectory, or None
        Trajectories whose ``costate`` is filled: the observations with their
        recovered costates (residual method) or the estimated trajectories
        (eiv, where this is the same list as ``trajectories``).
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
        Per iteration of the iterative (bi-level) methods: ``iteration``,
        ``weights``, ``n_forward_solves`` and ``progress``, the method's
        progress measure (``extra["progress_measure"]`` names it; the entry
        also holds it under that name).  Empty for the direct methods.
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
    standard_errors : ndarray, shape (k,), or None
        Standard errors of ``weights`` (``"eiv"``, and methods that estimate
        them): the square roots of the diagonal of ``covariance``; 0 for the
        weight fixed by the normalization, NaN where the data do not
        determine a weight.  They describe the spread of the estimate over
        repeated noise draws at the given (or estimated) noise levels; they do
        not include a model error (check ``goodness_of_fit`` first).  They
        linearize the misfit at the solution: where the data determine a
        weight poorly that can mislead, and the profile-likelihood intervals
        (:func:`invoc.ioc.profile_intervals`, or ``profile=True`` of
        ``method="eiv"``: ``extra["profile_intervals"]``) say so.
    covariance : ndarray, shape (k, k), or None
        The estimate's covariance (Gauss-Newton: from the curvature of the
        misfit at the solution, under the necessary conditions and the
        normalization; :mod:`invoc.ioc._uncertainty`).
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
    residual_measure: str = ""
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
    standard_errors: np.ndarray | None = None
    covariance: np.ndarray | None = None
    options: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self, true_weights=None, *, problem=None, observations=None,
                forward_options: dict | None = None) -> dict[str, Any]:
        """One table row: the figures of Table 2.1 for this fit.

        Parameters
        ----------
        true_weights : array_like, shape (k,), optional
            The weights that generated the observations; adds the parameter
            errors.
        problem : OptimalControlProblem or DiscreteOptimalControlProblem, optional
        observations : Trajectory or list of Trajectory, optional
            Given together, they add the feature and trajectory errors of
            the learned weights' predictions (forward solves from each
            observation's boundary conditions, see
            :func:`invoc.metrics.evaluate`; these solves are not counted in
            ``forward_problems``).  For a discrete problem: DiscreteTrajectory
            observations, DDP predictions from ``x_0`` and the discrete
            feature vector (the cost's sum).
        forward_options : dict, optional
            Passed to :func:`invoc.metrics.predict`.

        Returns
        -------
        dict
            ``method``, ``success``, ``computation_s`` (``elapsed``),
            ``forward_problems``, ``failed_forward_problems``,
            ``iterations``; with ``true_weights``: ``parameter_error`` (unit
            norm) and ``parameter_error_first`` (first weight 1, ``nan``
            where a first weight is zero); with ``problem`` and
            ``observations``: ``feature_error``, ``trajectory_error`` (means
            over observations) and ``failed_predictions``.

        Examples
        --------
        >>> import pandas as pd                                 # doctest: +SKIP
        >>> pd.DataFrame([r.summary(c_true) for r in results])  # doctest: +SKIP
        """
        from .. import metrics

        row: dict[str, Any] = {
            "method": self.method, "success": bool(self.success),
            "computation_s": float(self.elapsed),
            "forward_problems": int(self.n_forward_solves),
            "failed_forward_problems": int(self.n_failed_forward_solves),
            "iterations": int(self.n_iterations),
        }
        if (problem is None) != (observations is None):
            raise ValueError("problem and observations must be given together")
        if true_weights is not None:
            w = np.asarray(self.weights, dtype=float)
            ct = np.asarray(true_weights, dtype=float)
            if ct.shape != w.shape:
                raise ValueError(f"true_weights must have shape {w.shape}, got {ct.shape}")
            row.update(metrics.parameter_errors(w, ct))
        if problem is not None:
            ev = metrics.evaluate(problem, self.weights, observations,
                                  forward_options=forward_options)
            row["feature_error"] = ev["feature_error"]
            row["trajectory_error"] = ev["trajectory_error"]
            row["failed_predictions"] = ev["n_failed_predictions"]
        return row

    def confidence_intervals(self, level: float = 0.95) -> np.ndarray:
        """Normal-approximation intervals ``weights -/+ z * standard_errors``, shape (k, 2).

        Raises ValueError when the method reported no standard errors.
        """
        from scipy.stats import norm

        if self.standard_errors is None:
            raise ValueError(f"method {self.method!r} reported no standard errors")
        if not 0 < level < 1:
            raise ValueError(f"level must be in (0, 1), got {level!r}")
        z = norm.ppf(0.5 + 0.5 * level)
        w = np.asarray(self.weights, float)
        se = np.asarray(self.standard_errors, float)
        return np.column_stack([w - z * se, w + z * se])

    def __repr__(self) -> str:
        w = np.array2string(np.asarray(self.weights), precision=6)
        return (f"IOCResult(method={self.method!r}, success={self.success}, weights={w}, "
                f"residual={self.residual!r}, n_forward_solves={self.n_forward_solves}, "
                f"elapsed={self.elapsed:.3g}s)")
