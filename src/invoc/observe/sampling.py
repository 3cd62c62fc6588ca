"""Sampling and noise for experiments (section 2.4.3).

The dissertation's sampled-data experiments take an optimal trajectory,
sample it at a fixed period ``h`` and add zero-mean Gaussian noise with
diagonal covariance to every state and input sample.  :func:`sample_trajectory`
and :func:`add_noise` do exactly that, seeded, and return
:class:`~invoc.Samples`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..trajectory import Trajectory
from .samples import Samples, channel_names, parse_channel

__all__ = ["sample_trajectory", "add_noise", "sample_times"]


def sample_times(t0: float, tf: float, period: float) -> np.ndarray:
    """``t0, t0 + h, ..., tf`` for a period ``h`` that divides the horizon.

    Raises
    ------
    ValueError
        If ``period`` is not positive, or ``(tf - t0) / period`` is not an
        integer (to 1e-9 relative): samples must end at ``tf`` for the
        observation to cover the horizon.  Pass explicit ``times`` to
        :func:`sample_trajectory` otherwise.
    """
    h = float(period)
    span = float(tf) - float(t0)
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"period must be positive and finite, got {period!r}")
    count = span / h
    steps = int(round(count))
    if steps < 1 or abs(count - steps) > 1e-9 * max(1.0, count):
        raise ValueError(f"period {h:g} does not divide the horizon [{t0:g}, {tf:g}] "
                         f"({count:.6g} periods); choose a period tf/k or pass times=")
    return np.linspace(float(t0), float(tf), steps + 1)


def _std_vector(std, channels: Sequence[str], arg: str) -> np.ndarray:
    c = len(channels)
    if isinstance(std, Mapping):
        unknown = set(std) - set(channels)
        if unknown:
            raise ValueError(f"{arg} names channels {sorted(unknown)} that are not sampled "
                             f"(sampled: {list(channels)})")
        out = np.array([float(std.get(ch, 0.0)) for ch in channels])
    else:
        out = np.asarray(std, dtype=float)
        if out.ndim == 0:
            out = np.full(c, float(out))
        elif out.shape != (c,):
            raise ValueError(f"{arg} must be a scalar, a mapping channel -> std, or have "
                             f"one entry per channel ({c}), got shape {out.shape}")
    if not np.all(np.isfinite(out)) or np.any(out < 0):
        raise ValueError(f"{arg} must be finite and >= 0, got {out}")
    return out


def add_noise(samples: Samples, std, *, seed=None) -> Samples:
    """Add zero-mean Gaussian noise, independent per sample and channel.

    Parameters
    ----------
    samples : Samples
    std : float, array_like (c,), or mapping channel -> float
        Standard deviation per channel (the square roots of the diagonal of
        ``Sigma_x``, ``Sigma_u`` in section 2.4.3); a mapping leaves
        channels it does not name noise-free.
    seed : int or numpy.random.Generator, optional
        Seed of :func:`numpy.random.default_rng`, for reproducible noise.

    Returns
    -------
    Samples
        Same times and channels, noisy values.
    """
    if not isinstance(samples, Samples):
        raise ValueError(f"samples must be a Samples, got {type(samples).__name__}")
    sd = _std_vector(std, samples.channels, "std")
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(samples.values.shape) * sd[None, :]
    return Samples(samples.t, samples.values + noise, samples.channels)


def sample_trajectory(trajectory: Trajectory, period: float | None = None, *, times=None,
                      channels: Sequence[str] | None = None, noise_std=0.0,
                      seed=None) -> Samples:
    """Sample a trajectory at a fixed period (or given times), optionally with noise.

    Parameters
    ----------
    trajectory : Trajectory
        E.g. an optimal trajectory from :func:`invoc.solve_forward`.
    period : float, optional
        Sample period ``h``; must divide the horizon (see :func:`sample_times`).
    times : array_like, shape (N,), optional
        Explicit sample times within ``[t0, tf]`` instead of ``period``.
    channels : sequence of str, optional
        Channels to sample (``"x1".."xn"``, ``"u1".."um"``); default all.
    noise_std : float, array_like (c,), or mapping channel -> float
        Standard deviation of the additive Gaussian noise per channel;
        default 0 (exact samples).
    seed : int or numpy.random.Generator, optional
        Seed of the noise.

    Returns
    -------
    Samples

    Examples
    --------
    >>> import numpy as np
    >>> from invoc import Trajectory
    >>> from invoc.observe import sample_trajectory
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> traj = Trajectory(t, np.c_[t, t ** 2], np.c_[np.ones(11)])
    >>> s = sample_trajectory(traj, 0.25, noise_std={"x1": 1e-3}, seed=0)
    >>> s.t
    array([0.  , 0.25, 0.5 , 0.75, 1.  ])
    >>> s.channels
    ('x1', 'x2', 'u1')
    """
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"trajectory must be a Trajectory, got {type(trajectory).__name__}")
    if (period is None) == (times is None):
        raise ValueError("give exactly one of period and times")
    if times is None:
        ts = sample_times(trajectory.t0, trajectory.tf, period)
    else:
        ts = np.asarray(times, dtype=float)
        if ts.ndim != 1 or ts.shape[0] < 1:
            raise ValueError(f"times must be a non-empty 1-D array, got shape {ts.shape}")
    n, m = trajectory.n_states, trajectory.n_inputs
    names = channel_names(n, m) if channels is None else tuple(channels)
    cols = []
    X = trajectory.state_at(ts)
    U = trajectory.input_at(ts)
    for ch in names:
        kind, i = parse_channel(ch)
        size = n if kind == "x" else m
        if i >= size:
            raise ValueError(f"channels: {ch!r} does not exist; the trajectory has "
                             f"{n} states and {m} inputs")
        cols.append(X[:, i] if kind == "x" else U[:, i])
    exact = Samples(ts, np.column_stack(cols), names)
    sd = _std_vector(noise_std, names, "noise_std")
    if not np.any(sd > 0):
        return exact
    return add_noise(exact, sd, seed=seed)
