"""Observation files: CSV and NPZ, validated.

CSV layout
----------
A header row, then one row per sample::

    trajectory,t,x1,x2,x3,u1
    0,0.0,1.02,-0.98,0.51,0.12
    0,0.1,1.11,-0.97,0.50,0.11
    ...

- ``t`` (required): sample time.
- ``trajectory`` (optional): a label (any text) grouping rows into separate
  observations, in order of first appearance; without it the file holds one
  observation.
- Channel columns, in any order: ``x1..xn`` (states) and ``u1..um``
  (inputs), or the problem's own ``state_names``/``input_names`` when a
  problem is given.  A file with every channel of the problem is read as
  complete observations; a file with only some is read as partial
  :class:`~invoc.Samples`.
- Costate columns ``p1..pn`` (optional): a solver's costate, as
  :meth:`invoc.Trajectory.save` writes it; :meth:`invoc.Trajectory.load`
  reads them, the observation readers here skip them (a costate is not a
  measurement).
- Blank lines and lines starting with ``#`` are ignored.

NPZ layout
----------
Arrays ``t (N,)``, ``values (N, c)``, ``channels (c,)`` (strings, canonical
names ``x1..``, ``u1..``, costates ``p1..``) and optionally ``trajectory (N,)``
(integer or string labels) and ``comment`` (a string, ignored); or the layout
that :meth:`invoc.Trajectory.save` wrote before it used this one (``t``,
``x``, ``u``, optionally ``costate``).  Files are read with
``allow_pickle=False``: object arrays are refused.

One reader and one writer (``invoc._datafile``) serve these functions and
:meth:`invoc.Trajectory.save` / :meth:`~invoc.Trajectory.load`.

Validation
----------
Every problem raises :class:`ObservationFileError` (a ``ValueError``) naming
the file, the line (CSV; for NPZ the sample's row) and the column: missing or
extra columns, non-numeric or empty cells, NaN or infinite values, times not
increasing within a trajectory, duplicate time stamps, and too few samples
for a cubic spline.  Reading never writes; :func:`write_observations`
validates everything first and writes through a temporary file renamed into
place, so a failure leaves no output file (and an existing one untouched).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .._datafile import (ObservationFileError, check_count, format_of, is_complete,
                         is_costate, read_groups, wrap_error, write_table)
from ..trajectory import Trajectory
from .samples import Samples, channel_names, from_samples
from .splines import MIN_SAMPLES_INTERPOLATION, MIN_SAMPLES_SMOOTHING, smoothing_spec

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["ObservationFileError", "read_samples", "read_observations",
           "write_observations"]

def _measured(path, groups, channels):
    """The groups' samples without costate columns: ``[(group, t, values)]``, channels."""
    keep = [j for j, c in enumerate(channels) if not is_costate(c)]
    if not keep:
        raise ObservationFileError(path, "no channel columns (x1..xn, u1..um), only "
                                   "costates", column=channels[0])
    channels = tuple(channels[j] for j in keep)
    return [(g, np.asarray(g.t), np.asarray(g.rows, dtype=float).reshape(len(g.t), -1)[:, keep])
            for g in groups], channels


# ------------------------------------------------------------------- public
def read_samples(path: str | os.PathLike, problem: "OptimalControlProblem | None" = None,
                 *, min_samples: int = MIN_SAMPLES_INTERPOLATION,
                 return_labels: bool = False):
    """Read the raw samples of an observation file, one :class:`Samples` per trajectory.

    Parameters
    ----------
    path : str or path-like
        A ``.csv`` or ``.npz`` file (layouts in the module docstring).
    problem : OptimalControlProblem, optional
        Allows the problem's own channel names in the header and checks that
        every channel exists in it.
    min_samples : int
        Fewest samples accepted per trajectory; default 4 (a cubic spline).
    return_labels : bool
        Also return the trajectory labels (None for a file without a
        ``trajectory`` column).

    Returns
    -------
    list of Samples, and the list of labels if ``return_labels``.

    Raises
    ------
    ObservationFileError
        The file failed validation; the message names file, line (or row)
        and column.
    ValueError
        The path does not end in ``.csv`` or ``.npz``.
    """
    path, npz, groups, channels = read_groups(path, problem)
    rows, channels = _measured(path, groups, channels)
    out = []
    for g, t, values in rows:
        check_count(g, path, min_samples, npz)
        out.append(Samples(t, values, channels))
    labels = [g.label for g in groups]
    return (out, labels) if return_labels else out


def read_observations(path: str | os.PathLike,
                      problem: "OptimalControlProblem | None" = None, *,
                      smoothing="auto", noise_scale=None, return_labels: bool = False):
    """Read observations from a file: trajectories where complete, samples where not.

    A file holding every channel of the problem (without a problem: states
    ``x1..xn`` and inputs ``u1..um``, each numbered from 1 without gaps) is
    read as continuous observations, each smoothed by
    :func:`invoc.observe.from_samples`; a file holding only some channels is
    read as partial :class:`Samples` (convert those holding every state with
    :meth:`Samples.to_trajectory`, which recovers the inputs).

    Parameters
    ----------
    path : str or path-like
        A ``.csv`` or ``.npz`` file.
    problem : OptimalControlProblem, optional
        Required for complete files to check the horizon; allows the
        problem's channel names.
    smoothing, noise_scale
        As in :func:`invoc.observe.from_samples`.
    return_labels : bool
        Also return the trajectory labels.

    Returns
    -------
    list of Trajectory, or list of Samples; and the labels if ``return_labels``.

    Raises
    ------
    ObservationFileError
        The file failed validation, including a trajectory that cannot be
        smoothed (too few samples for the chosen smoothing, samples not
        spanning the problem's horizon); the message names file, line and
        column.
    """

    path, npz, groups, channels = read_groups(path, problem)
    rows, channels = _measured(path, groups, channels)
    complete = is_complete(channels, problem)
    if not complete:
        min_samples = MIN_SAMPLES_INTERPOLATION
    else:
        spec = smoothing_spec(smoothing, len(channels))
        min_samples = (MIN_SAMPLES_INTERPOLATION if all(s == 0 for s in spec)
                       else MIN_SAMPLES_SMOOTHING)
    out = []
    for g, t, values in rows:
        check_count(g, path, min_samples, npz)
        samples = Samples(t, values, channels)
        if not complete:
            if problem is not None:
                samples.check_problem(problem)
            out.append(samples)
            continue
        n = sum(1 for c in channels if c.startswith("x"))
        m = len(channels) - n
        x = samples.columns("x", n)
        u = samples.columns("u", m)
        try:
            out.append(from_samples(samples.t, x, u, problem=problem, smoothing=smoothing,
                                    noise_scale=noise_scale))
        except ValueError as exc:
            raise wrap_error(path, g, npz, exc) from None
    labels = [g.label for g in groups]
    return (out, labels) if return_labels else out


def _as_columns(obs, i: int, problem):
    if isinstance(obs, Samples):
        if problem is not None:
            obs.check_problem(problem, f"observation {i}")
        return obs.t, obs.values, obs.channels
    if isinstance(obs, Trajectory):
        if problem is not None:
            obs.check_problem(problem, f"observation {i}")
        return (obs.t, np.hstack([obs.x, obs.u]),
                channel_names(obs.n_states, obs.n_inputs))
    raise ValueError(f"observation {i} is a {type(obs).__name__}, not a Trajectory or "
                     "Samples")


def write_observations(path: str | os.PathLike, observations,
                       problem: "OptimalControlProblem | None" = None, *,
                       labels: Sequence | None = None, comment: str | None = None) -> None:
    """Write observations (trajectories or samples) to a CSV or NPZ file.

    Parameters
    ----------
    path : str or path-like
        Ends in ``.csv`` or ``.npz``.
    observations : Trajectory, Samples, or a list of them
        All with the same channels.  A :class:`~invoc.Trajectory` is written
        as its samples ``t, x, u`` (for a smoothed observation, the smoothed
        values at the sample times).
    problem : OptimalControlProblem, optional
        Checks the channels; the CSV header then uses the problem's
        ``state_names`` and ``input_names``.
    labels : sequence, optional
        Trajectory labels, one per observation; default ``0, 1, ...``.  The
        ``trajectory`` column is written only for more than one observation
        or when labels are given.
    comment : str, optional
        Text written before the header as ``#`` lines (CSV), or as a
        ``comment`` string array (NPZ); readers skip it.

    Raises
    ------
    ValueError
        Bad observations (different channels, wrong dimensions), bad labels
        or path; nothing is written.

    Notes
    -----
    CSV values are written with Python's shortest round-trip representation,
    so reading the file back gives the same floats.
    """
    path = os.fspath(path)
    format_of(path)
    if isinstance(observations, (Trajectory, Samples)):
        observations = [observations]
    observations = list(observations)
    if not observations:
        raise ValueError("observations is empty")
    cols = [_as_columns(o, i, problem) for i, o in enumerate(observations)]
    channels = cols[0][2]
    for i, (_, _, ch) in enumerate(cols[1:], start=1):
        if tuple(ch) != tuple(channels):
            raise ValueError(f"observation {i} has channels {list(ch)}, but observation 0 "
                             f"has {list(channels)}; one file holds one set of channels")
    if labels is not None:
        labels = [str(lb) for lb in labels]
        if len(labels) != len(observations):
            raise ValueError(f"labels has {len(labels)} entries for {len(observations)} "
                             "observations")
        if len(set(labels)) != len(labels) or any(lb.strip() == "" for lb in labels):
            raise ValueError("labels must be distinct and non-empty")
        if any(lb != lb.strip() for lb in labels):
            raise ValueError("labels must not start or end with whitespace")
    elif len(observations) > 1:
        labels = [str(i) for i in range(len(observations))]
    if problem is not None:
        names = dict(zip(channel_names(problem.n_states, problem.n_inputs),
                         tuple(problem.state_names) + tuple(problem.input_names)))
        header_names = [names[c] for c in channels]
    else:
        header_names = list(channels)

    write_table(path, [(t, values) for t, values, _ in cols], channels, header_names,
                labels, comment)
