"""Exceptions and warnings raised by invoc.

Every solver failure is reported through a typed exception that carries the
solver's own status, so that callers can tell "did not converge" apart from
"bad input" (which is always a plain :class:`ValueError`).
"""

from __future__ import annotations

__all__ = [
    "InvocError",
    "ForwardSolveError",
    "IOCSolveError",
    "IdentifiabilityWarning",
]


class InvocError(RuntimeError):
    """Base class of the numerical failures raised by invoc."""


class ForwardSolveError(InvocError):
    """A forward optimal-control solve did not converge.

    Attributes
    ----------
    status : str
        The solver's return status (IPOPT's ``return_status``, or the
        message of :func:`scipy.integrate.solve_bvp` / ``solve_ivp``).
    iterations : int or None
        Iterations performed before the solver stopped.
    method : str
        The forward method that failed (``"collocation"``, ``"indirect"``,
        ``"riccati"``).
    trajectory : Trajectory or None
        The last iterate, when the solver produced one; useful to diagnose
        the failure, never to be used as a solution.
    """

    def __init__(self, message: str, *, status: str = "", iterations: int | None = None,
                 method: str = "", trajectory=None):
        super().__init__(message)
        self.status = status
        self.iterations = iterations
        self.method = method
        self.trajectory = trajectory


class IOCSolveError(InvocError):
    """An inverse optimal control fit could not produce weights."""


class IdentifiabilityWarning(UserWarning):
    """The observations do not determine some combination of the weights."""
