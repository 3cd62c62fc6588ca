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
           "SOLVE_IVP_RESERVED", "as_float_array", "check_n_jobs", "check_within_horizon",
           "check_channel_names", "RESERVED_NAMES", "check_ipopt_options", "check_output_file",
           "check_output_folder", "check_normalization_value", "check_names",
           "check_input_bounds"]


def as_float_array(values, arg: str) -> np.ndarray:
    """``values`` as a new float array, or an error naming ``arg``.

    NumPy would drop an imaginary part with only a warning (TypeError here),
    and report text or a ragged list without saying which argument
    (ValueError here).
    """
    try:
        a = np.asarray(values)
    except ValueError as exc:         # ragged nested sequences
        raise ValueError(f"{arg} must be a rectangular array of real numbers ({exc})") from None
    if np.iscomplexobj(a) or (a.dtype == object
                              and any(isinstance(v, complex) for v in a.ravel())):
        raise TypeError(f"{arg} is complex-valued; invoc works with real numbers (pass "
                        "the real part explicitly if that is what is meant)")
    try:
        return np.array(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{arg} must be an array of real numbers, got "
                         f"{type(values).__name__} ({exc})") from None


def check_times(t, arg: str = "t", min_samples: int = 1) -> np.ndarray:
    """``t`` as a finite, strictly increasing 1-D float array (a new array)."""
    t = as_float_array(t, arg)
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
    a = as_float_array(values, arg)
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


def check_names(names, prefix: str, count: int, arg: str) -> tuple[str, ...]:
    """``count`` distinct names (default ``prefix1..prefix<count>``)."""
    if names is None:
        return tuple(f"{prefix}{i + 1}" for i in range(count))
    names = tuple(str(s) for s in names)
    if len(names) != count:
        raise ValueError(f"{arg} has {len(names)} entries, expected {count}")
    if len(set(names)) != count:
        raise ValueError(f"{arg} must be distinct, got {names}")
    return names


def check_input_bounds(bounds, m: int) -> tuple[np.ndarray, np.ndarray]:
    """``input_bounds`` as ``(lower (m,), upper (m,))``; None is unbounded."""
    if bounds is None:
        return np.full(m, -np.inf), np.full(m, np.inf)
    try:
        lb, ub = bounds
    except (TypeError, ValueError):
        raise ValueError("input_bounds must be a pair (lower, upper)") from None
    lb = np.broadcast_to(np.asarray(lb, dtype=float), (m,)).copy()
    ub = np.broadcast_to(np.asarray(ub, dtype=float), (m,)).copy()
    if np.any(np.isnan(lb)) or np.any(np.isnan(ub)) or np.any(lb > ub):
        raise ValueError(f"input_bounds must satisfy lower <= upper, got {lb}, {ub}")
    return lb, ub


def check_normalization_value(value, arg: str = "normalization_value") -> float:
    """``value`` as a finite nonzero float: the value a normalization fixes a weight to."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not np.isfinite(v) or v == 0.0:
        raise ValueError(f"{arg} must be finite and nonzero, got {value!r}")
    return v


def check_finite_float(value, arg: str) -> float:
    """``value`` as a finite float (not a bool)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{arg} must be a number, got {value!r}") from None
    if isinstance(value, (bool, np.bool_)) or not np.isfinite(v):
        raise ValueError(f"{arg} must be a finite number, got {value!r}")
    return v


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


def check_n_jobs(n_jobs, arg: str = "n_jobs") -> int | None:
    """A joblib worker count: None, a positive int, or -1 (every core).

    joblib's own ``-2, -3, ...`` (all cores but some) are refused: on a small
    machine they silently mean one process, which is rarely what was meant.
    """
    if n_jobs is None:
        return None
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)):
        raise TypeError(f"{arg} must be None, a positive integer or -1 (every core), got "
                        f"{type(n_jobs).__name__} {n_jobs!r}")
    if n_jobs == 0 or n_jobs < -1:
        raise ValueError(f"{arg} must be None, a positive integer or -1 (every core), got "
                         f"{n_jobs}")
    return int(n_jobs)


def check_within_horizon(problem, trajectory, arg: str) -> None:
    """``trajectory``'s samples must lie in ``[problem.t0, problem.tf]`` (a part is allowed).

    For methods that accept an observation of part of the horizon (the
    residual method on a cut-short observation); same tolerance as
    :func:`check_horizon`.
    """
    tf = problem.tf
    if tf is None:                      # free final time: tf lies in tf_bounds
        tf = problem.tf_bounds[1]
    tol = HORIZON_RTOL * (tf - problem.t0)
    if trajectory.t0 < problem.t0 - tol or trajectory.tf > tf + tol:
        horizon = (f"[{problem.t0:.10g}, {tf:.10g}]" if problem.tf is not None else
                   f"[{problem.t0:.10g}, tf] with tf at most {tf:.10g}")
        raise ValueError(f"{arg} spans [{trajectory.t0:.10g}, {trajectory.tf:.10g}], outside "
                         f"the problem's horizon {horizon}")


# ------------------------------------------------------------------- names
#: Column names the observation files reserve.
RESERVED_NAMES = ("t", "trajectory")


def check_channel_names(state_names, input_names) -> None:
    """Channel names that the CSV/NPZ writers can write and the readers read back.

    Names are stripped by the readers and compared across states and inputs,
    so they must be non-empty, free of surrounding whitespace and control
    characters, distinct across states and inputs, and not ``t`` or
    ``trajectory``.
    """
    seen: dict[str, str] = {}
    for kind, names in (("state_names", state_names), ("input_names", input_names)):
        for name in names:
            if name == "" or name != name.strip():
                raise ValueError(f"{kind}: {name!r} is empty or has surrounding whitespace, "
                                 "which observation files cannot hold")
            if any(not ch.isprintable() for ch in name):
                raise ValueError(f"{kind}: {name!r} holds a control character, which "
                                 "observation files cannot hold")
            if name in RESERVED_NAMES:
                raise ValueError(f"{kind}: {name!r} is reserved for the sample times and "
                                 "trajectory labels of observation files")
            if name.startswith("#"):
                raise ValueError(f"{kind}: {name!r} starts with '#', which marks a comment "
                                 "line in observation files")
            if name in seen:
                raise ValueError(f"{kind}: {name!r} is also a name in {seen[name]}; state and "
                                 "input names must be distinct")
            seen[name] = kind


# ------------------------------------------------------------ IPOPT options
_IPOPT_CHECKED: dict[str, None] = {}


def check_ipopt_options(options, defaults: dict | None = None,
                        arg: str = "ipopt_options") -> dict:
    """``defaults`` updated by the user's IPOPT ``options``, checked by IPOPT itself.

    IPOPT validates its options only when a solver is built, deep inside
    CasADi (``RuntimeError``); here a one-variable NLP is built with them
    (once per distinct set) so that a misspelt option or a bad value raises
    ``ValueError`` naming ``arg`` before any real solver is built.
    """
    if options is not None and not isinstance(options, dict):
        raise TypeError(f"{arg} must be a dict of IPOPT options, got "
                        f"{type(options).__name__}")
    merged = dict(defaults or {})
    for key, value in (options or {}).items():
        if not isinstance(key, str):
            raise TypeError(f"{arg}: option names must be strings, got {key!r}")
        if isinstance(value, bool) or not isinstance(value, (str, int, float, np.integer,
                                                             np.floating)):
            raise TypeError(f"{arg}: option {key!r} must be a string or a number, got "
                            f"{type(value).__name__} {value!r}")
        merged[key] = value.item() if isinstance(value, np.generic) else value
    key = repr(sorted(merged.items()))
    if key not in _IPOPT_CHECKED:
        import casadi as ca
        x = ca.MX.sym("x")
        try:
            ca.nlpsol("check", "ipopt", {"x": x, "f": x * x},
                      {"print_time": False, "ipopt": dict(merged, print_level=0, sb="yes")})
        except RuntimeError as exc:
            # The last line reads ".../ipopt_interface.cpp:320: No such IPOPT option: x".
            last = str(exc).strip().splitlines()[-1]
            reason = last.split(".cpp:", 1)[-1].split(": ", 1)[-1]
            raise ValueError(f"{arg}: {reason} (IPOPT refused the options "
                             f"{options!r})") from None
        _IPOPT_CHECKED[key] = None
        while len(_IPOPT_CHECKED) > 64:
            _IPOPT_CHECKED.pop(next(iter(_IPOPT_CHECKED)))
    return merged


# ------------------------------------------------------------------- files
def check_output_file(path, arg: str) -> str:
    """Fail early, naming ``arg``, where an output file could not be written.

    Checked before any long computation (a fit, an experiment) so that a
    typo in an output path does not cost the run: the path must not be a
    folder, and its folder must exist, be a folder and be writable.  A
    symbolic link is followed (the file it points to is replaced), as a
    shell redirection would do.
    """
    import os
    path = os.fspath(path)
    target = os.path.realpath(path)
    if os.path.isdir(target):
        raise ValueError(f"{arg} {path!r} is a folder; give a file name")
    folder = os.path.dirname(target) or "."
    if not os.path.exists(folder):
        raise ValueError(f"{arg} {path!r}: the folder {folder!r} does not exist")
    if not os.path.isdir(folder):
        raise ValueError(f"{arg} {path!r}: {folder!r} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{arg} {path!r}: the folder {folder!r} is not writable")
    if os.path.exists(target) and not os.access(target, os.W_OK) and not os.access(
            folder, os.W_OK):
        raise ValueError(f"{arg} {path!r} is not writable")
    return path


def check_output_folder(path, arg: str) -> str:
    """An output folder: an existing folder, or a path where one can be created."""
    import os
    path = os.fspath(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{arg} {path!r} is a file; give a folder")
    parent = os.path.abspath(path)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise ValueError(f"{arg} {path!r}: {parent!r} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{arg} {path!r}: {parent!r} is not writable")
    return path
