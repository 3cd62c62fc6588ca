"""Raw samples of some channels of a trajectory: :class:`Samples`.

A :class:`~invoc.Trajectory` is the complete, continuous kind of observation:
every state and input at every time.  Measured data are rarely like that.  A
:class:`Samples` holds what was actually measured: values of *some* channels
(states ``"x1".."xn"``, inputs ``"u1".."um"``) at discrete times, with no
interpolation and no smoothing.  It is what the data-file readers return for a
file that lacks some channels, and what the errors-in-variables method takes.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import make_interp_spline

from .._channels import channel_names, parse_channel
from .._validate import check_times, check_values, same_time
from ..trajectory import SolverStats, Trajectory
from .inputs import recover_inputs
from .splines import ChannelSplines, smooth_channels

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["Samples", "parse_channel", "channel_names", "from_samples"]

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


def from_samples(t, x, u=None, *, problem: "OptimalControlProblem | None" = None,
                 smoothing="auto", noise_scale=None,
                 input_recovery_options: dict | None = None) -> Trajectory:
    """A continuous (C2) trajectory from sampled, possibly noisy, states and inputs.

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing sample times; irregular spacing allowed.
    x : array_like, shape (N, n)
        State samples.
    u : array_like, shape (N, m), optional
        Input samples.  When omitted, or for columns that are entirely NaN,
        the inputs are recovered from the dynamics by least squares on
        ``xdot - f(t, x, u)`` (:func:`invoc.observe.recover_inputs`), which
        requires ``problem``.
    problem : OptimalControlProblem, optional
        Checks the dimensions and that the samples span the horizon
        ``[problem.t0, problem.tf]``; required to recover inputs.
    smoothing : "auto", float >= 0, or sequence of those
        Per smoothed channel (the n states, then the observed inputs) or one
        value for all.  ``"auto"``: generalized cross-validation (or UBRE
        where ``noise_scale`` is given); ``0``: exact interpolation
        (not-a-knot cubic spline, for noise-free data); a positive float:
        the smoothing parameter ``lam`` of
        :func:`scipy.interpolate.make_smoothing_spline` (time^3 units).
    noise_scale : float, or sequence of float or None, optional
        Standard deviation of the measurement noise per smoothed channel,
        when known.
    input_recovery_options : dict, optional
        Passed to :func:`invoc.observe.recover_inputs` (``tol``,
        ``max_iter``, ``rank_tol``).

    Returns
    -------
    Trajectory
        Whose samples ``x (N, n)``, ``u (N, m)`` are the spline values at
        ``t`` (smoothed, not raw), and whose ``state_at``/``input_at``
        evaluate the splines and their derivatives.  ``stats.method`` is
        ``"smoothing_spline"``; ``stats.extra`` records per channel the
        smoothing used, the criterion, the residual RMS and a noise estimate,
        the raw samples (``"samples"``, a :class:`~invoc.Samples`) and, when
        inputs were recovered, the dynamics residual (``"input_recovery"``).

    Raises
    ------
    ValueError
        Bad shapes, non-finite values, times not strictly increasing, too
        few samples (5 for smoothing, 4 for interpolation), samples not
        spanning the problem's horizon, or inputs the dynamics do not
        determine.

    Notes
    -----
    Smoothing splines have natural end conditions (``s'' = 0`` at both ends),
    which bias the estimate within about one smoothing bandwidth of the ends;
    interpolation (``smoothing=0``) uses not-a-knot ends and has no such
    bias.

    Examples
    --------
    >>> import numpy as np
    >>> from invoc.observe import from_samples
    >>> t = np.linspace(0.0, 1.0, 21)
    >>> traj = from_samples(t, np.sin(t)[:, None], np.cos(t)[:, None], smoothing=0)
    >>> float(abs(traj.state_at(0.5, nu=1)[0] - np.cos(0.5))) < 1e-5
    True
    """
    start = time.perf_counter()
    t = check_times(t)
    N = t.shape[0]
    x = check_values(x, N, "x")
    n = x.shape[1]
    if u is not None:
        u = check_values(u, N, "u", allow_nan_columns=True)
    if problem is not None:
        if n != problem.n_states:
            raise ValueError(f"x has {n} columns but the problem has n_states="
                             f"{problem.n_states}")
        if u is not None and u.shape[1] != problem.n_inputs:
            raise ValueError(f"u has {u.shape[1]} columns but the problem has n_inputs="
                             f"{problem.n_inputs}")
        span = problem.tf - problem.t0
        if N >= 1 and not (same_time(t[0], problem.t0, span)
                           and same_time(t[-1], problem.tf, span)):
            raise ValueError(f"the samples span [{t[0]:.10g}, {t[-1]:.10g}] but the problem's "
                             f"horizon is [{problem.t0:.10g}, {problem.tf:.10g}]; an "
                             "observation must cover the horizon")
    observed_u = (np.zeros(0, dtype=int) if u is None
                  else np.flatnonzero(~np.all(np.isnan(u), axis=0)))
    recover = u is None or observed_u.size < u.shape[1]
    if recover and problem is None:
        raise ValueError("problem is required to recover unobserved inputs from the "
                         "dynamics (u is None or has NaN columns)")
    m = problem.n_inputs if u is None else u.shape[1]
    smoothed = x if observed_u.size == 0 else np.hstack([x, u[:, observed_u]])
    xsp_all, info = smooth_channels(t, smoothed, smoothing, noise_scale)
    cols_x = np.arange(n)
    xs = xsp_all(t)[:, :n]

    names = channel_names(n, m)
    samples = Samples(t, smoothed, [names[j] for j in cols_x]
                      + [names[n + j] for j in observed_u])

    def state_interp(tq, nu=0):
        return xsp_all(tq, nu)[:, :n]

    extra = {"channels": samples.channels, "smoothing": info["smoothing"],
             "criterion": info["criterion"], "residual_rms": info["residual_rms"],
             "noise_estimate": info["noise_estimate"], "samples": samples}
    if not recover:
        def input_interp(tq, nu=0):
            return xsp_all(tq, nu)[:, n:]
        us = xsp_all(t)[:, n:]
    else:
        fixed = {int(j): xsp_all(t)[:, n + k] for k, j in enumerate(observed_u)}
        opts = dict(input_recovery_options or {})
        us, rec = recover_inputs(problem, t, xs, state_interp(t, 1), fixed_inputs=fixed,
                                 return_info=True, **opts)
        # The recovered inputs are values at the sample times; interpolate them
        # (not-a-knot) so that u is as smooth as x's derivative.
        uspl = make_interp_spline(t, us, k=3, axis=0)
        input_interp = ChannelSplines([(uspl, np.arange(m))], m)
        extra["input_recovery"] = rec
    stats = SolverStats(method="smoothing_spline", success=True, status="ok",
                        iterations=None, wall_time=time.perf_counter() - start,
                        objective=None, extra=extra)
    return Trajectory.from_interpolants(t, xs, us, None, state_interp, input_interp, None,
                                         stats=stats, quad_points=4, breaks=t)
