"""invoc: inverse optimal control for deterministic continuous-time nonlinear systems.

Learn the weights ``c`` of a cost ``integral c^T phi(t, x, u) dt`` under which
observed trajectories of ``xdot = f(t, x, u)`` are optimal, then predict and
plan with that cost.
"""

from .errors import ForwardSolveError, IdentifiabilityWarning, InvocError, IOCSolveError
from .forward import Mesh, solve_forward
from .forward import check_second_order, integrate_extremal
from ._blas import set_solver_threads
from .ioc import IOCResult, fit
from .observe import (ObservationFileError, Samples, read_observations, read_samples,
                      write_observations)
from .problem import OptimalControlProblem
from .discrete import DiscreteOptimalControlProblem, DiscreteTrajectory, discretize
from .trajectory import SolverStats, Trajectory

__version__ = "0.1.0"

__all__ = [
    "OptimalControlProblem",
    "DiscreteOptimalControlProblem",
    "DiscreteTrajectory",
    "discretize",
    "Trajectory",
    "SolverStats",
    "solve_forward",
    "integrate_extremal",
    "check_second_order",
    "fit",
    "IOCResult",
    "Mesh",
    "ForwardSolveError",
    "IOCSolveError",
    "InvocError",
    "IdentifiabilityWarning",
    "set_solver_threads",
    "Samples",
    "read_observations",
    "read_samples",
    "write_observations",
    "ObservationFileError",
    "__version__",
]
