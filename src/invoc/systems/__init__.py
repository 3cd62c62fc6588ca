"""The system zoo: the example problems of the dissertation.

Each factory returns an :class:`~invoc.OptimalControlProblem`.
"""

from . import quadrotor
from .classic import double_integrator, elastica, linear_quadratic, unicycle
from .trials import (TRIAL_GENERATORS, Trial, elastica_trial, lqr_trial, perfect_observation,
                     random_stable_lqr, unicycle_trial, walkthrough_trials)

__all__ = ["quadrotor", "double_integrator", "linear_quadratic", "unicycle", "elastica", "Trial",
           "random_stable_lqr", "lqr_trial", "unicycle_trial", "elastica_trial",
           "walkthrough_trials", "perfect_observation", "TRIAL_GENERATORS"]
