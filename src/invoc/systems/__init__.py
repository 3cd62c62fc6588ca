"""The system zoo: the example problems of the dissertation.

Each factory returns an :class:`~invoc.OptimalControlProblem`.
"""

from .classic import double_integrator, elastica, linear_quadratic, unicycle

__all__ = ["double_integrator", "linear_quadratic", "unicycle", "elastica"]
