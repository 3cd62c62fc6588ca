"""Riccati equations of appendix B: the exact solution of linear-quadratic problems.

:mod:`invoc.riccati.continuous`
    The continuous-time generalized LQR (appendix B.2): :func:`solve_riccati`
    in standard form, :func:`solve_riccati_fgh` for ``||F z + G v + h||^2``
    (the residual IOC problem), and the gain :func:`lq_gain`.
:mod:`invoc.riccati.discrete`
    The discrete-time recursion (appendix B.1): :func:`solve_discrete_riccati`.
:mod:`invoc.riccati.coefficients`
    Coefficients as constants or functions of time.

These are mathematics, not solvers of an :class:`~invoc.OptimalControlProblem`:
the forward solver ``method="riccati"`` (:mod:`invoc.forward.lqr`) and the
residual method's Riccati solver (:mod:`invoc.ioc._residual_riccati`) both
build on them.
"""

from .continuous import (DEFAULT_RICCATI_IVP_OPTIONS, DOP853_STEP_FACTOR, STIFFNESS_THRESHOLD,
                         RiccatiSolution, lq_gain, solve_riccati, solve_riccati_fgh)
from .discrete import DiscreteRiccatiSolution, solve_discrete_riccati

__all__ = ["RiccatiSolution", "solve_riccati", "solve_riccati_fgh", "lq_gain",
           "DiscreteRiccatiSolution", "solve_discrete_riccati", "DEFAULT_RICCATI_IVP_OPTIONS",
           "STIFFNESS_THRESHOLD", "DOP853_STEP_FACTOR"]
