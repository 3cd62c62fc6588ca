"""Raw samples of some channels of a trajectory: :class:`Samples`.

A :class:`~invoc.Trajectory` is the complete, continuous kind of observation:
every state and input at every time.  Measured data are rarely like that.  A
:class:`Samples` holds what was actually measured: values of *some* channels
(states ``"x1".."xn"``, inputs ``"u1".."um"``) at discrete times, with no
interpolation and no smoothing.  It is what the data-file readers return for a
file that lacks some channels, and what the errors-in-variables method takes.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .._validate import check_times, check_values

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem
    from ..trajectory import Trajectory

__all__ = ["Samples", "parse_channel", "channel_names"]

_CHANNEL = re.compile(r"^([xu])([1-9][0-9]*)$")


def parse_channel(name: str) -> tuple[str, int]:
    """Split a channel name into its kind and zero-based index.

    ``"x3" -> ("x", 2)``, ``"u1" -> ("u", 0)``.

    Raises
    ------
    ValueError
        If ``name`` is not of the form ``x<i>`` or ``u<i>`` with ``i >= 1``.
    """
    match = _CHANNEL.match(str(name))
    if match is None:
        raise ValueError(f"channel name {name!r} is not of the form 'x<i>' or 'u<i>' "
                         "(i = 1, 2, ...)")
    return match.group(1), int(match.group(2)) - 1


def channel_names(n_states: int, n_inputs: int) -> tuple[str, ...]:
    """All channel names of a problem in the canonical order ``x1..xn, u1..um``."""
    return (tuple(f"x{i + 1}" for i in range(n_states))
            + tuple(f"u{j + 1}" for j in range(n_inputs)))


class Samples:
    """Raw, possibly partial samples of a trajectory.

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing, finite sample times; any spacing, possibly
        covering only part of the horizon.
    values : array_like, shape (N, c)
        The measured values, one column per channel.  A 1-D array is taken as
        a single channel.
    channels : sequence of str, length c
        Distinct channel names: ``"x1".."xn"`` for states and ``"u1".."um"``
        for inputs, in any order and any subset.

    Notes
    -----
    ``Samples`` never interpolates.  To turn samples of every state (and
    optionally every input) into a continuous :class:`~invoc.Trajectory`, use
    :meth:`to_trajectory`, which smooths them by cubic splines and recovers
    missing inputs from the dynamics.

    Examples
    --------
    Positions of a unicycle measured at 5 times, heading and input not
    measured:

    >>> import numpy as np
    >>> from invoc import Samples
    >>> s = Samples(np.linspace(0, 1, 5), np.zeros((5, 2)), ["x1", "x2"])
    >>> s.channels
    ('x1', 'x2')
    >>> s.channel("x2").shape
    (5,)
    """

    def __init__(self, t, values, channels: Sequence[str]):
        t = check_times(t)
        values = np.array(values, dtype=float)
        if values.ndim == 1:
            values = values[:, None]
        if values.ndim != 2 or values.shape[0] != t.shape[0]:
            raise ValueError(f"values must have shape (N, c) with N={t.shape[0]} rows "
                             f"matching t, got shape {values.shape}")
        if isinstance(channels, str):
            channels = [channels]
        channels = tuple(str(c) for c in channels)
        if len(channels) != values.shape[1]:
            raise ValueError(f"channels has {len(channels)} names but values has "
                             f"{values.shape[1]} columns")
        if len(channels) == 0:
            raise ValueError("channels is empty: samples must hold at least one channel")
        for c in channels:
            try:
                parse_channel(c)
            except ValueError as exc:
                raise ValueError(f"channels: {exc}") from None
        if len(set(channels)) != len(channels):
            dup = next(c for c in channels if channels.count(c) > 1)
            raise ValueError(f"channels must be distinct, {dup!r} appears twice")
        values = check_values(values, t.shape[0], "values", channels)
        t.setflags(write=False)
        values.setflags(write=False)
        self._t, self._values, self._channels = t, values, channels

    # ------------------------------------------------------------ accessors
    @property
    def t(self) -> np.ndarray:
        """Sample times, shape (N,)."""
        return self._t

    @property
    def values(self) -> np.ndarray:
        """Measured values, shape (N, c), columns in the order of :attr:`channels`."""
        return self._values

    @property
    def channels(self) -> tuple[str, ...]:
        """Channel names, length c."""
        return self._channels

    @property
    def t0(self) -> float:
        return float(self._t[0])

    @property
    def tf(self) -> float:
        return float(self._t[-1])

    def __len__(self) -> int:
        return self._t.shape[0]

    def __repr__(self) -> str:
        return (f"Samples(N={len(self)}, channels={list(self._channels)}, "
                f"t=[{self.t0:g}, {self.tf:g}])")

    def channel(self, name: str) -> np.ndarray:
        """The samples of one channel, shape (N,)."""
        try:
            j = self._channels.index(name)
        except ValueError:
            raise ValueError(f"no channel {name!r} in these samples; they hold "
                             f"{list(self._channels)}") from None
        return self._values[:, j]

    def has(self, name: str) -> bool:
        """Whether channel ``name`` was measured."""
        return name in self._channels

    # ------------------------------------------------------------- problems
    def check_problem(self, problem: "OptimalControlProblem", arg: str = "samples") -> None:
        """Raise ValueError if a channel does not exist in ``problem``."""
        for c in self._channels:
            kind, i = parse_channel(c)
            size = problem.n_states if kind == "x" else problem.n_inputs
            if i >= size:
                what = "states" if kind == "x" else "inputs"
                raise ValueError(f"{arg} has channel {c!r} but the problem has only "
                                 f"{size} {what}")

    def missing_channels(self, problem: "OptimalControlProblem") -> list[str]:
        """Channels of ``problem`` that these samples do not hold, in canonical order."""
        self.check_problem(problem)
        return [c for c in channel_names(problem.n_states, problem.n_inputs)
                if c not in self._channels]

    def columns(self, kind: str, size: int) -> np.ndarray:
        """Values of channels ``kind1..kind<size>`` as an (N, size) array, NaN where absent."""
        out = np.full((len(self), size), np.nan)
        for j, c in enumerate(self._channels):
            k, i = parse_channel(c)
            if k == kind and i < size:
                out[:, i] = self._values[:, j]
        return out

    def to_trajectory(self, problem: "OptimalControlProblem", *, smoothing="auto",
                      noise_scale=None, input_recovery_options: dict | None = None
                      ) -> "Trajectory":
        """Smooth these samples into a continuous trajectory.

        Every state must be measured.  Inputs that were not measured are
        recovered from the dynamics (:func:`invoc.observe.recover_inputs`);
        measured ones are smoothed like the states.

        Parameters
        ----------
        problem : OptimalControlProblem
        smoothing, noise_scale
            As in :func:`invoc.observe.from_samples`, per channel in the
            canonical order ``x1..xn`` then the measured inputs.
        input_recovery_options : dict, optional
            Passed to :func:`invoc.observe.recover_inputs`.

        Returns
        -------
        Trajectory

        Raises
        ------
        ValueError
            If a state channel is missing, or the dynamics do not determine
            the missing inputs.
        """
        from .splines import from_samples

        self.check_problem(problem)
        n, m = problem.n_states, problem.n_inputs
        missing_x = [f"x{i + 1}" for i in range(n) if f"x{i + 1}" not in self._channels]
        if missing_x:
            raise ValueError(f"samples lack state channel(s) {missing_x}; a trajectory "
                             "needs every state (the errors-in-variables method, "
                             "method='eiv', accepts partial samples)")
        x = self.columns("x", n)
        u = self.columns("u", m)
        known = ~np.isnan(u[0]) if m else np.zeros(0, bool)
        if np.all(known):
            return from_samples(self._t, x, u, problem=problem, smoothing=smoothing,
                                noise_scale=noise_scale)
        return from_samples(self._t, x, None if not np.any(known) else u,
                            problem=problem, smoothing=smoothing, noise_scale=noise_scale,
                            input_recovery_options=input_recovery_options)
