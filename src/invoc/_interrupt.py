"""Ctrl-C that stops: ``KeyboardInterrupt`` through CasADi, IPOPT and workers.

CasADi checks for Ctrl-C while IPOPT runs and, when it sees one, stops the
solver and *swallows* the interrupt: the solve returns with IPOPT status
``NonIpopt_Exception_Thrown`` (or, when the interrupt arrives inside a CasADi
callback, the next CasADi call raises ``SystemError: ... returned a result
with an exception set``).  Either way the caller sees an ordinary failed
solve, and a fit or an experiment would carry on, or record a failure, after
the user asked it to stop.

:class:`interruptible` is a context manager around such calls: it records
every SIGINT that arrives while it is active (and still lets the previous
handler raise ``KeyboardInterrupt`` at once where Python code is running),
and on exit raises ``KeyboardInterrupt`` if one arrived, whatever the code
inside returned or raised.  Nested uses each see the signal.  It is a no-op
outside the main thread (signal handlers live there) and when SIGINT is
ignored.
"""

from __future__ import annotations

import signal
import threading
import weakref

__all__ = ["interruptible", "caused_by_interrupt"]


class interruptible:
    """Raise ``KeyboardInterrupt`` on exit if SIGINT arrived inside the block.

    Examples
    --------
    >>> with interruptible():
    ...     pass
    """

    def __init__(self):
        self.interrupted = False
        self._previous = None       # the handler that was installed (callable, or SIG_DFL)
        self._active = False

    def _handler(self, signum, frame):
        self.interrupted = True
        prev = self._previous
        if callable(prev):
            prev(signum, frame)
        raise KeyboardInterrupt

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            prev = signal.getsignal(signal.SIGINT)
            if prev is not signal.SIG_IGN and prev is not None:
                self._previous = prev
                signal.signal(signal.SIGINT, self._handler)
                self._active = True
        return self

    def __exit__(self, exc_type, exc, tb):
        if self._active:
            signal.signal(signal.SIGINT, self._previous)
            self._active = False
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            return False
        if self.interrupted or (exc is not None and caused_by_interrupt(exc)):
            raise KeyboardInterrupt("interrupted (Ctrl-C)") from exc
        return False


def caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is, or was caused while handling, a ``KeyboardInterrupt``."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


#: One lock per solver object (kept while the solver lives).
_SOLVER_LOCKS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_LOCKS_LOCK = threading.Lock()


def _lock_of(solver) -> threading.Lock:
    with _LOCKS_LOCK:
        lock = _SOLVER_LOCKS.get(solver)
        if lock is None:
            lock = _SOLVER_LOCKS[solver] = threading.Lock()
    return lock


def solve_nlp(solver, **args):
    """Call a CasADi ``nlpsol`` solver and return ``(solution, stats)``.

    Ctrl-C during the solve raises ``KeyboardInterrupt`` here instead of
    coming back as a failed solve (see the module docstring).  Calls of one
    solver object take turns: the solvers are cached on their problem, which
    threads may share (a user's thread pool, a Dask worker with
    ``processes=False``), and two threads calling one ``nlpsol`` through
    CasADi's call interface at once crashed the interpreter (measured;
    ``stats()`` would report the other call's anyway).  Different solvers
    still run at the same time.
    """
    with _lock_of(solver), interruptible():
        sol = solver(**args)
        stats = solver.stats()
    return sol, stats
