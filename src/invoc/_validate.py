"""The validators every module shares: one rule, one message, one tolerance.

Sample times and values (shared by every data type), integers and indices
(booleans refused), positive numbers, pass-through option dicts with the keys
invoc reserves, the horizon tolerance, and renamed options.  Error messages
name the argument, the sample and the channel, so that a user can find the bad
value in their data.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

__all__ = ["check_times", "check_values", "check_int", "check_index", "check_positive",
           "check_options", "check_horizon", "same_time", "HORIZON_RTOL", "renamed_option",
           "SOLVE_IVP_RESERVED"]


def check_times(t, arg: str = "t", min_samples: int = 1) -> np.ndarray:
    """``t`` as a finite, strictly increasing 1-D float array (a new array)."""
    t = np.array(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < min_samples:
        raise ValueError(f"{arg} must be a 1-D array of at least {min_samples} sample "
                         f"time(s), got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{arg} has a non-finite value at sample "
                         f"{int(np.argmax(~np.isfinite(t)))}")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        what = "duplicate time stamp" if steps[i] == 0 else "times not increasing"
        raise ValueError(f"{arg} must be strictly increasing ({what}): {arg}[{i + 1}]="
                         f"{t[i + 1]!r} <= {arg}[{i}]={t[i]!r}")
    return t


def check_values(values, N: int, arg: str, channels: Sequence[str] | None = None,
                 allow_nan_columns: bool = False) -> np.ndarray:
    """``values`` as a finite ``(N, c)`` float array (1-D means one channel).

    With ``allow_nan_columns`` a column that is entirely NaN is accepted (it
    marks a channel that was not observed).
    """
    a = np.array(values, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != N:
        raise ValueError(f"{arg} must have shape (N, .) with N={N} samples matching t, "
                         f"got shape {np.shape(values)}")
    bad = ~np.isfinite(a)
    if allow_nan_columns:
        bad &= ~np.all(np.isnan(a), axis=0)[None, :]
    if np.any(bad):
        i, j = np.argwhere(bad)[0]
        ch = repr(channels[j]) if channels is not None else str(j)
        raise ValueError(f"{arg} has a non-finite value at sample {i}, channel {ch}")
    return a


# ---------------------------------------------------------------------------
# Scalars and options
# ---------------------------------------------------------------------------

def check_int(value, arg: str, minimum: int | None = None,
              maximum: int | None = None) -> int:
    """``value`` as an int in ``[minimum, maximum]`` (either end optional).

    Booleans are rejected although Python counts them as integers: ``True``
    passed as a count is always a mistake.
    """
    ok = not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, np.integer))
    if ok and ((minimum is not None and value < minimum)
               or (maximum is not None and value > maximum)):
        ok = False
    if not ok:
        if minimum is not None and maximum is not None:
            what = f"an integer from {minimum} to {maximum}"
        elif minimum is not None:
            what = f"an integer >= {minimum}"
        elif maximum is not None:
            what = f"an integer <= {maximum}"
        else:
            what = "an integer"
        raise ValueError(f"{arg} must be {what}, got {value!r}")
    return int(value)


def check_index(value, arg: str, size: int) -> int:
    """``value`` as an index into a sequence of ``size`` items, ``[0, size)``."""
    if (isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer))
            or not 0 <= value < size):
        raise ValueError(f"{arg} must be an integer in [0, {size}), got {value!r}")
    return int(value)


def check_positive(value, arg: str, allow_zero: bool = False) -> float:
    """``value`` as a finite float > 0 (>= 0 with ``allow_zero``)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{arg} must be a number, got {value!r}") from None
    if isinstance(value, (bool, np.bool_)) or not np.isfinite(v) or v < 0 \
            or (v == 0 and not allow_zero):
        raise ValueError(f"{arg} must be {'nonnegative' if allow_zero else 'positive'} "
                         f"and finite, got {value!r}")
    return v


#: ``scipy.integrate.solve_ivp`` arguments that invoc's integrations set
#: themselves (the problem, the output they read, and the stopping events).
SOLVE_IVP_RESERVED = ("fun", "t_span", "y0", "t_eval", "dense_output", "vectorized", "args",
                      "events")


def check_options(options, reserved: Sequence[str], arg: str, why: str | None = None) -> dict:
    """A copy of the pass-through options dict ``options`` (None -> ``{}``).

    ``reserved`` are the keys invoc sets itself (the function's own arguments,
    or what the algorithm depends on); setting one is an error, not a silent
    override.
    """
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"{arg} must be a dict, got {type(options).__name__}")
    clash = sorted(set(options) & set(reserved))
    if clash:
        raise ValueError(f"{arg} may not set {clash}: " + (
            why or "they are set by invoc (use the function's own arguments where there "
            "is one)"))
    return dict(options)


# ---------------------------------------------------------------------------
# Horizons
# ---------------------------------------------------------------------------

#: Relative tolerance (of the horizon length ``tf - t0``) to which two times
#: count as the same end of a horizon.  Loose enough for time stamps written
#: with seven significant digits, as recorded data often are; far below any
#: sample period a solver or a sensor uses.
HORIZON_RTOL = 1e-6


def same_time(a: float, b: float, span: float) -> bool:
    """Whether ``a`` and ``b`` agree to :data:`HORIZON_RTOL` of ``span``."""
    return abs(a - b) <= HORIZON_RTOL * span


def check_horizon(problem, trajectory, arg: str) -> tuple[float, float]:
    """``trajectory`` (anything with sample times ``t``) must span the problem's horizon.

    Returns ``(t0, tf)``: the problem's, or for a free final time the
    trajectory's own end (:meth:`~invoc.OptimalControlProblem.horizon_of`).
    """
    return problem.horizon_of(trajectory, arg)


# ---------------------------------------------------------------------------
# Renamed options
# ---------------------------------------------------------------------------

def renamed_option(old: str, old_value, new: str, new_value, default, func: str):
    """The value of option ``new``, taking a deprecated spelling ``old`` into account.

    ``old_value`` is None when the caller did not use the old spelling; when it
    did, a DeprecationWarning names the new one, and giving both is an error.
    """
    if old_value is None:
        return new_value
    warnings.warn(f"{func}: {old}= is deprecated, use {new}=", DeprecationWarning,
                  stacklevel=3)
    try:
        same = new_value is default or bool(new_value == default)
    except (TypeError, ValueError):   # an array compared elementwise
        same = False
    if not same:
        raise TypeError(f"{func}: give {new}= only (not also its old spelling {old}=)")
    return old_value
