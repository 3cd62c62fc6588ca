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
- Blank lines and lines starting with ``#`` are ignored.

NPZ layout
----------
Arrays ``t (N,)``, ``values (N, c)``, ``channels (c,)`` (strings, canonical
names ``x1..``, ``u1..``) and optionally ``trajectory (N,)`` (integer or string
labels) and ``comment`` (a string, ignored); or the layout of
:meth:`invoc.Trajectory.save` (``t``, ``x``, ``u``, optionally ``costate``,
which is ignored).  Files are read with
``allow_pickle=False``: object arrays are refused.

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

import csv
import io
import os
import zipfile
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .._files import atomic_write
from .._npz import NpzError, load_npz_arrays
from ..trajectory import Trajectory
from .samples import Samples, channel_names, from_samples, parse_channel
from .splines import MIN_SAMPLES_INTERPOLATION, MIN_SAMPLES_SMOOTHING, smoothing_spec

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["ObservationFileError", "read_samples", "read_observations",
           "write_observations"]

_FORMATS = (".csv", ".npz")


class ObservationFileError(ValueError):
    """An observation file failed validation.

    Attributes
    ----------
    path : str
        The file.
    line : int or None
        CSV: the 1-based line number in the file.
    row : int or None
        NPZ: the 0-based sample (row) index.
    column : str or None
        The column (CSV header name, or NPZ array / channel name).
    reason : str
        What is wrong.
    """

    def __init__(self, path, reason: str, *, line: int | None = None,
                 row: int | None = None, column: str | None = None):
        self.path = os.fspath(path)
        self.line, self.row, self.column, self.reason = line, row, column, reason
        where = [self.path]
        if line is not None:
            where.append(f"line {line}")
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(", ".join(where) + ": " + reason)


class _Group:
    """The rows of one observation while reading: label, first line, samples."""

    def __init__(self, label: str, line: int):
        self.label = label
        self.line = line
        self.t: list[float] = []
        self.t_lines: list[int] = []
        self.rows: list[list[float]] = []


# ------------------------------------------------------------------ helpers
def _format_of(path: str) -> str:
    ext = os.path.splitext(path)[1].lower()
    if ext not in _FORMATS:
        raise ValueError(f"path must end in .csv or .npz, got {path!r}")
    return ext


def _column_map(problem: "OptimalControlProblem | None") -> dict[str, str]:
    """Header name -> canonical channel, for the names a problem accepts."""
    if problem is None:
        return {}
    canon = channel_names(problem.n_states, problem.n_inputs)
    mapping = {c: c for c in canon}
    for c, name in zip(canon, tuple(problem.state_names) + tuple(problem.input_names)):
        mapping[name] = c
    return mapping


def _canonical(name: str, problem, mapping, path, line) -> str:
    if problem is not None:
        if name in mapping:
            return mapping[name]
        expected = ", ".join(["t"] + list(problem.state_names) + list(problem.input_names))
        raise ObservationFileError(
            path, f"extra column {name!r}: not a channel of the problem (expected "
            f"{expected}, optionally trajectory)", line=line, column=name)
    try:
        parse_channel(name)
    except ValueError:
        raise ObservationFileError(
            path, f"extra column {name!r}: channels are named x1..xn and u1..um (pass "
            "the problem to use its own names)", line=line, column=name) from None
    return name


def _is_complete(channels: Sequence[str], problem) -> bool:
    if problem is not None:
        return set(channels) == set(channel_names(problem.n_states, problem.n_inputs))
    xs = sorted(parse_channel(c)[1] for c in channels if c.startswith("x"))
    us = sorted(parse_channel(c)[1] for c in channels if c.startswith("u"))
    return bool(xs) and bool(us) and xs == list(range(len(xs))) and us == list(range(len(us)))


def _number(cell: str, path, line, column) -> float:
    text = cell.strip()
    if text == "":
        raise ObservationFileError(path, "empty cell", line=line, column=column)
    try:
        v = float(text)
    except ValueError:
        raise ObservationFileError(path, f"not a number: {text!r}", line=line,
                                   column=column) from None
    if not np.isfinite(v):
        raise ObservationFileError(path, f"not a finite number: {text!r}", line=line,
                                   column=column)
    return v


def _check_group_times(g: _Group, path, npz: bool):
    """Times strictly increasing within a group (``t_lines``: CSV lines or NPZ rows)."""
    t = np.asarray(g.t)
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if not bad.size:
        return
    t = [float(v) for v in t]
    i = int(bad[0]) + 1
    unit = "row" if npz else "line"
    prev = g.t_lines[i - 1]
    where = f"trajectory {g.label!r}" if g.label is not None else "the file"
    if steps[i - 1] == 0:
        reason = f"duplicate time stamp t={t[i]!r} within {where} (also at {unit} {prev})"
    else:
        reason = (f"time t={t[i]!r} is not increasing within {where} (previous "
                  f"t={t[i - 1]!r} at {unit} {prev})")
    if npz:
        raise ObservationFileError(path, reason, row=g.t_lines[i], column="t")
    raise ObservationFileError(path, reason, line=g.t_lines[i], column="t")


def _check_count(g: _Group, path, min_samples: int, npz: bool):
    if len(g.t) < min_samples:
        where = f"trajectory {g.label!r}" if g.label is not None else "the file"
        reason = (f"{where} has {len(g.t)} sample(s), too few for a cubic spline "
                  f"(at least {min_samples} needed)")
        if npz:
            raise ObservationFileError(path, reason, row=g.line, column="t")
        raise ObservationFileError(path, reason, line=g.line, column="t")


# ---------------------------------------------------------------------- CSV
def _csv_rows(reader, path):
    """The rows of a ``csv.reader``, its ``csv.Error`` as ObservationFileError with the line."""
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise ObservationFileError(path, f"malformed CSV: {exc}",
                                       line=reader.line_num) from None
        yield row


def _read_csv(path: str, problem) -> tuple[list[_Group], tuple[str, ...]]:
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise ObservationFileError(path, "no such file") from None
    except IsADirectoryError:
        raise ObservationFileError(path, "is a folder, not a file") from None
    except OSError as exc:
        raise ObservationFileError(path, f"cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ObservationFileError(path, f"not a UTF-8 text file ({exc.reason} at byte "
                                   f"{exc.start})") from None
    # Universal newlines: CR-only (old Mac) and CRLF files read like LF files.
    reader = csv.reader(io.StringIO(text, newline=None))
    header = None
    header_line = None
    groups: dict[str, _Group] = {}
    order: list[_Group] = []
    mapping = _column_map(problem)
    channels: tuple[str, ...] = ()
    for row in _csv_rows(reader, path):
        line = reader.line_num
        if not row or all(c.strip() == "" for c in row) or row[0].lstrip().startswith("#"):
            continue
        if header is None:
            header = [c.strip() for c in row]
            header_line = line
            for j, name in enumerate(header):
                if name == "":
                    raise ObservationFileError(path, f"empty column name (column {j + 1})",
                                               line=line, column=f"#{j + 1}")
                if header.index(name) != j:
                    raise ObservationFileError(path, f"column {name!r} appears twice",
                                               line=line, column=name)
            if "t" not in header:
                raise ObservationFileError(path, "missing column 't' (the sample times)",
                                           line=line, column="t")
            chan_cols = [j for j, h in enumerate(header) if h not in ("t", "trajectory")]
            if not chan_cols:
                raise ObservationFileError(path, "no channel columns (x1..xn, u1..um)",
                                           line=line)
            canon = [_canonical(header[j], problem, mapping, path, line) for j in chan_cols]
            dup = {c for c in canon if canon.count(c) > 1}
            if dup:
                c = sorted(dup)[0]
                names = [header[j] for j, k in zip(chan_cols, canon) if k == c]
                raise ObservationFileError(path, f"columns {names} are the same channel "
                                           f"{c!r}", line=line, column=names[-1])
            channels = tuple(canon)
            t_col = header.index("t")
            traj_col = header.index("trajectory") if "trajectory" in header else None
            continue
        if len(row) < len(header):
            missing = header[len(row)]
            raise ObservationFileError(path, f"{len(row)} fields, expected {len(header)}: "
                                       f"missing column {missing!r}", line=line,
                                       column=missing)
        if len(row) > len(header):
            if all(c.strip() == "" for c in row[len(header):]):
                row = row[:len(header)]
            else:
                raise ObservationFileError(
                    path, f"{len(row)} fields, expected {len(header)}: extra column "
                    f"{len(header) + 1} has no header", line=line,
                    column=f"#{len(header) + 1}")
        label = None
        if traj_col is not None:
            label = row[traj_col].strip()
            if label == "":
                raise ObservationFileError(path, "empty trajectory label", line=line,
                                           column="trajectory")
        g = groups.get(label)
        if g is None:
            g = groups[label] = _Group(label, line)
            order.append(g)
        g.t.append(_number(row[t_col], path, line, "t"))
        g.t_lines.append(line)
        g.rows.append([_number(row[j], path, line, header[j]) for j in chan_cols])
    if header is None:
        raise ObservationFileError(path, "empty file: no header row", line=1)
    if not order:
        raise ObservationFileError(path, "no data rows after the header",
                                   line=header_line)
    for g in order:
        _check_group_times(g, path, False)
    return order, channels


# ---------------------------------------------------------------------- NPZ
def _read_npz(path: str, problem) -> tuple[list[_Group], tuple[str, ...]]:
    try:
        arrays = load_npz_arrays(path)
    except NpzError as exc:
        raise ObservationFileError(path, exc.reason, column=exc.member) from None
    keys = set(arrays)
    if {"x", "u"} <= keys and "values" not in keys:
        allowed = {"t", "x", "u", "costate", "trajectory", "comment"}
        layout = "trajectory"
    else:
        allowed = {"t", "values", "channels", "trajectory", "comment"}
        layout = "samples"
    for k in sorted(keys - allowed):
        raise ObservationFileError(path, f"extra array {k!r} (expected "
                                   f"{sorted(allowed)})", column=k)
    required = {"t", "x", "u"} if layout == "trajectory" else {"t", "values", "channels"}
    for k in sorted(required - keys):
        raise ObservationFileError(path, f"missing array {k!r}", column=k)

    t = arrays["t"]
    if t.ndim != 1 or t.shape[0] == 0:
        raise ObservationFileError(path, f"must be a non-empty 1-D array, got shape "
                                   f"{t.shape}", column="t")
    N = t.shape[0]
    if layout == "trajectory":
        blocks = []
        for k in ("x", "u"):
            a = arrays[k]
            if a.ndim == 1:
                a = a[:, None]
            if a.ndim != 2 or a.shape[0] != N:
                raise ObservationFileError(path, f"must have shape (N, .) with N={N}, "
                                           f"got {arrays[k].shape}", column=k)
            blocks.append(a)
        channels = channel_names(blocks[0].shape[1], blocks[1].shape[1])
        values = np.hstack(blocks)
        value_cols = [f"x[:, {i}]" for i in range(blocks[0].shape[1])] + \
                     [f"u[:, {i}]" for i in range(blocks[1].shape[1])]
    else:
        ch = arrays["channels"]
        if ch.ndim != 1 or ch.dtype.kind not in "US":
            raise ObservationFileError(path, f"must be a 1-D array of strings, got dtype "
                                       f"{ch.dtype} shape {ch.shape}", column="channels")
        names = [c.decode() if isinstance(c, bytes) else str(c) for c in ch.tolist()]
        mapping = _column_map(problem)
        channels = tuple(_canonical(c, problem, mapping, path, None) for c in names)
        for j, c in enumerate(channels):
            if channels.index(c) != j:
                raise ObservationFileError(path, f"channel {c!r} appears twice",
                                           column="channels")
        values = arrays["values"]
        if values.ndim == 1:
            values = values[:, None]
        if values.ndim != 2 or values.shape != (N, len(channels)):
            raise ObservationFileError(path, f"must have shape (N, c) = ({N}, "
                                       f"{len(channels)}), got {arrays['values'].shape}",
                                       column="values")
        value_cols = list(channels)
    for name, a in (("t", t), ("values", values)):
        if a.dtype.kind not in "iuf":
            raise ObservationFileError(path, f"must be numeric, got dtype {a.dtype}",
                                       column=name)
    t = t.astype(float)
    values = values.astype(float)
    bad_t = ~np.isfinite(t)
    if np.any(bad_t):
        i = int(np.argmax(bad_t))
        raise ObservationFileError(path, f"not a finite number: {float(t[i])!r}", row=i,
                                   column="t")
    bad = ~np.isfinite(values)
    if np.any(bad):
        i, j = np.argwhere(bad)[0]
        raise ObservationFileError(path, f"not a finite number: {float(values[i, j])!r}",
                                   row=int(i), column=value_cols[j])
    labels = arrays.get("trajectory")
    if labels is not None:
        if labels.shape != (N,) or labels.dtype.kind not in "iuUS":
            raise ObservationFileError(path, f"must be integer or string labels of shape "
                                       f"({N},), got dtype {labels.dtype} shape "
                                       f"{labels.shape}", column="trajectory")
        labels = [lb.decode() if isinstance(lb, bytes) else str(lb)
                  for lb in labels.tolist()]
    groups: dict = {}
    order: list[_Group] = []
    for i in range(N):
        label = None if labels is None else labels[i]
        g = groups.get(label)
        if g is None:
            g = groups[label] = _Group(label, i)
            order.append(g)
        g.t.append(float(t[i]))
        g.t_lines.append(i)
        g.rows.append(values[i])
    for g in order:
        _check_group_times(g, path, True)
    return order, channels


def _read_groups(path, problem):
    path = os.fspath(path)
    if _format_of(path) == ".csv":
        return path, False, *_read_csv(path, problem)
    return path, True, *_read_npz(path, problem)


def _wrap(path, g: _Group, npz: bool, exc: Exception) -> ObservationFileError:
    where = f"trajectory {g.label!r}: " if g.label is not None else ""
    if npz:
        return ObservationFileError(path, where + str(exc), row=g.line, column="t")
    return ObservationFileError(path, where + str(exc), line=g.line, column="t")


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
    path, npz, groups, channels = _read_groups(path, problem)
    out = []
    for g in groups:
        _check_count(g, path, min_samples, npz)
        out.append(Samples(np.asarray(g.t), np.asarray(g.rows, dtype=float), channels))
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

    path, npz, groups, channels = _read_groups(path, problem)
    complete = _is_complete(channels, problem)
    if not complete:
        min_samples = MIN_SAMPLES_INTERPOLATION
    else:
        spec = smoothing_spec(smoothing, len(channels))
        min_samples = (MIN_SAMPLES_INTERPOLATION if all(s == 0 for s in spec)
                       else MIN_SAMPLES_SMOOTHING)
    out = []
    for g in groups:
        _check_count(g, path, min_samples, npz)
        samples = Samples(np.asarray(g.t), np.asarray(g.rows, dtype=float), channels)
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
            raise _wrap(path, g, npz, exc) from None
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
    ext = _format_of(path)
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

    with atomic_write(path, "wb") as fh:
        if ext == ".npz":
            arrays = {"t": np.concatenate([c[0] for c in cols]),
                      "values": np.vstack([c[1] for c in cols]),
                      "channels": np.array(channels, dtype=str)}
            if comment is not None:
                arrays["comment"] = np.array(str(comment))
            if labels is not None:
                arrays["trajectory"] = np.concatenate(
                    [np.full(len(c[0]), lb) for c, lb in zip(cols, labels)]).astype(str)
            np.savez(fh, **arrays)
        else:
            buf = io.StringIO()
            writer = csv.writer(buf, lineterminator="\n")
            for text in ([] if comment is None else str(comment).splitlines()):
                buf.write(f"# {text}\n" if text else "#\n")
            writer.writerow((["trajectory"] if labels is not None else [])
                            + ["t"] + header_names)
            for k, (t, values, _) in enumerate(cols):
                prefix = [labels[k]] if labels is not None else []
                for ti, row in zip(t, values):
                    writer.writerow(prefix + [repr(float(ti))]
                                    + [repr(float(v)) for v in row])
            fh.write(buf.getvalue().encode("utf-8"))
