"""Recognising an IPOPT solve that has stopped making progress, and stopping it.

A collocation solve that fails inside an IOC method's inner loop usually
fails the same way: the barrier parameter is at its floor and the iterates
cycle, the constraint violation and the objective going round in the same
range for hundreds of iterations until ``max_iter``.  :class:`StallMonitor`
is an IPOPT iteration callback (CasADi's ``iteration_callback``) that
watches the iterates and asks IPOPT to stop (status ``User_Requested_Stop``)
once ``window`` consecutive iterations brought no progress:

- the constraint violation ``max |g|`` fell below half its best value so
  far, or
- the objective fell below its best value so far by more than
  ``rtol * (1 + |best|)``,

count as progress (either is what every accepted step of IPOPT's filter
line search does while a solve converges).  With ``window=None`` the
monitor only watches: it never stops a solve, and records the longest run
without progress (``longest``) so that a window can be chosen from solves
that succeed.

The other way a solve fails in an inner loop is a forward problem that has
no minimum: candidate weights with a negative component (Mombaur's search
over the weights themselves, Abbeel and Ng's unconstrained max-margin
weights) often make ``c^T phi`` unbounded below, and IPOPT's objective then
falls steadily (every step "progress") with the states growing, until
``max_iter``.  Measured (Table 2.1, dissertation protocol, unicycle trial
43): 164 of its 567 forward solves ran IPOPT's 1000 iterations that way,
with the objective below -1e3 within 19-51 iterations and -3e6 at the end,
and took 335 of the unit's 358 CPU seconds.  A ``floor`` on the objective
catches them: the solve stops (status :data:`UNBOUNDED_STATUS`) once
:data:`FLOOR_ITERATIONS` consecutive iterates had an objective below it.
Not at the first: a solve with a minimum can pass far below it on the way
(measured: Table 2.1's elastica trial 2, Abbeel and Ng's first candidate
under the dissertation protocol, objective -778 at iteration 17 of 23 and
-87.2 at the solution, 4 consecutive iterates below -100), while an
unbounded one stays below and keeps falling.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["StallMonitor", "STALL_STATUS", "UNBOUNDED_STATUS", "FLOOR_ITERATIONS",
           "constraint_violation"]

#: The status a solve stopped by the monitor for lack of progress reports.
STALL_STATUS = "Stalled (no progress)"
#: The status of a solve stopped because its objective stayed below the floor.
UNBOUNDED_STATUS = "Objective below floor (unbounded below)"
#: Consecutive iterates below the objective floor after which a solve stops.
FLOOR_ITERATIONS = 50


@dataclass
class _Record:
    """One solve's settings and what the monitor has seen of it."""

    window: int | None = None
    floor: float | None = None
    stopped: bool = False
    status: str | None = None
    longest: int = 0
    run: int = 0                # iterations since the last progress
    below: int = 0              # consecutive iterates below the floor
    best_viol: float = np.inf
    best_f: float = np.inf


class StallMonitor(ca.Callback):
    """IPOPT iteration callback that stops a solve without progress.

    Parameters
    ----------
    ng : int
        Number of the NLP's constraints (the only iterate the monitor reads,
        besides the objective).
    rtol : float
        Relative objective decrease that counts as progress.

    Attributes
    ----------
    window : int or None
        Iterations without progress after which the solve stops; None:
        never stop.  Set before each solve (:meth:`reset`).
    floor : float or None
        The solve stops after :data:`FLOOR_ITERATIONS` consecutive iterates
        with an objective below it; None: no floor.  Set before each solve
        (:meth:`reset`).
    stopped : bool
        Whether the last solve was stopped by the monitor.
    status : str or None
        Why: :data:`STALL_STATUS` or :data:`UNBOUNDED_STATUS` (None when
        not stopped).
    longest : int
        The longest run of iterations without progress in the last solve.

    Notes
    -----
    Every attribute above belongs to the calling thread: the monitor lives
    in a cached NLP (:func:`~invoc.forward.collocation.get_transcription`),
    which threads solving the same problem on the same mesh share (a Dask
    worker with ``processes=False``, a user's thread pool), and IPOPT calls
    its iteration callback in the thread that runs the solve.  One record
    for all threads would let one thread's :meth:`reset` change another's
    window or floor in the middle of its solve.
    """

    def __init__(self, ng: int, rtol: float = 1e-9):
        ca.Callback.__init__(self)
        self.ng, self.rtol = int(ng), float(rtol)
        self._local = threading.local()
        self.construct("stall_monitor", {})

    def _record(self) -> _Record:
        record = getattr(self._local, "record", None)
        if record is None:
            record = self._local.record = _Record()
        return record

    def reset(self, window: int | None, floor: float | None = None) -> None:
        """Start the calling thread's next solve with these settings."""
        self._local.record = _Record(window=window,
                                     floor=None if floor is None else float(floor))

    window = property(lambda self: self._record().window)
    floor = property(lambda self: self._record().floor)
    stopped = property(lambda self: self._record().stopped)
    status = property(lambda self: self._record().status)
    longest = property(lambda self: self._record().longest)

    # CasADi's Callback interface: the inputs are nlpsol's outputs.
    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        # Only f and g are read: the iterates and multipliers are declared
        # empty, so that CasADi copies none of them into the call.
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name == "g":
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    # IPOPT calls the monitor once per iteration through the copy-free buffer
    # interface: the DM interface (eval) costs about 0.15 ms per call (a DM per
    # input, and CasADi's norm_inf builds a DM per nonzero), some 10% of an
    # iteration on the chapter-2 problems.
    def has_eval_buffer(self):
        return True

    def eval_buffer(self, arg, res):
        f = np.frombuffer(arg[1], dtype=np.float64)[0]
        g = np.frombuffer(arg[2], dtype=np.float64)
        res_view = np.frombuffer(res[0], dtype=np.float64)
        res_view[0] = 1.0 if self.step(float(f), constraint_violation(g)) else 0.0
        return 0

    def eval(self, arg):
        """The DM interface (the same decision as :meth:`eval_buffer`)."""
        viol = float(ca.norm_inf(arg[2])) if self.ng else 0.0
        return [1 if self.step(float(arg[1]), viol) else 0]

    def step(self, f: float, viol: float) -> bool:
        """Record one iterate (objective ``f``, violation ``max |g|``); True: stop."""
        rec = self._record()
        if rec.floor is not None:
            rec.below = rec.below + 1 if f < rec.floor else 0
            if rec.below >= FLOOR_ITERATIONS:
                rec.stopped, rec.status = True, UNBOUNDED_STATUS
                return True
        progress = False
        if viol < 0.5 * rec.best_viol:
            rec.best_viol = viol
            progress = True
        if not np.isfinite(rec.best_f) or \
                f < rec.best_f - self.rtol * (1.0 + abs(rec.best_f)):
            rec.best_f = f
            progress = True
        rec.run = 0 if progress else rec.run + 1
        rec.longest = max(rec.longest, rec.run)
        if rec.window is not None and rec.run >= rec.window:
            rec.stopped, rec.status = True, STALL_STATUS
            return True
        return False


def constraint_violation(g: np.ndarray) -> float:
    """``max |g|`` as CasADi's ``norm_inf`` computes it: NaNs are skipped (``fmax``),
    and 0 for an empty or all-NaN ``g``."""
    return float(np.fmax.reduce(np.abs(g), initial=0.0))
