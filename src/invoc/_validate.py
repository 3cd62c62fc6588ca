"""Validation of sample times and sample values, shared by every data type.

Error messages name the argument, the sample and the channel, so that a user
can find the bad value in their data.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["check_times", "check_values"]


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
