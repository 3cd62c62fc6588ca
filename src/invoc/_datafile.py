"""The one file layout of sampled channels (CSV and NPZ): one validated reader, one writer.

Observation files (:func:`invoc.observe.read_observations`,
:func:`~invoc.observe.write_observations`) and trajectory files
(:meth:`invoc.Trajectory.save`, :meth:`~invoc.Trajectory.load`) are one
layout, documented in :mod:`invoc.observe.io`; this module reads and writes it
for both.  A leaf module (it imports only other leaf modules of invoc), so
that :mod:`invoc.trajectory` can use it without an import cycle.
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ._channels import channel_names, costate_names, parse_channel
from ._files import atomic_write
from ._npz import NpzError, load_npz_arrays

if TYPE_CHECKING:  # pragma: no cover
    from .problem import OptimalControlProblem

__all__ = ["ObservationFileError", "Group", "FORMATS", "format_of", "column_map",
           "is_costate", "is_complete", "check_count", "read_groups", "wrap_error",
           "read_trajectory", "write_table"]

FORMATS = (".csv", ".npz")
_COSTATE = re.compile(r"^p[1-9][0-9]*$")
_CHANNEL_NAME = re.compile(r"^[xu][1-9][0-9]*$")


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


class Group:
    """The rows of one observation while reading: label, first line, samples."""

    def __init__(self, label: str, line: int):
        self.label = label
        self.line = line
        self.t: list[float] = []
        self.t_lines: list[int] = []
        self.rows: list[list[float]] = []


# ------------------------------------------------------------------ helpers
def format_of(path: str) -> str:
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise ValueError(f"path must end in .csv or .npz, got {path!r}")
    return ext


def column_map(problem: "OptimalControlProblem | None") -> dict[str, str]:
    """Header name -> canonical channel, for the names a problem accepts."""
    if problem is None:
        return {}
    canon = channel_names(problem.n_states, problem.n_inputs)
    mapping = {c: c for c in canon}
    for c, name in zip(canon, tuple(problem.state_names) + tuple(problem.input_names)):
        mapping[name] = c
    return mapping


def is_costate(name: str) -> bool:
    """Whether ``name`` is a costate column ``p1..pn``."""
    return _COSTATE.match(name) is not None


def _canonical(name: str, problem, mapping, path, line) -> str:
    if problem is not None:
        if name in mapping:
            return mapping[name]
        if is_costate(name):
            return name
        expected = ", ".join(["t"] + list(problem.state_names) + list(problem.input_names))
        raise ObservationFileError(
            path, f"extra column {name!r}: not a channel of the problem (expected "
            f"{expected}, optionally trajectory and costates p1..pn)", line=line,
            column=name)
    if is_costate(name):
        return name
    try:
        parse_channel(name)
    except ValueError:
        raise ObservationFileError(
            path, f"extra column {name!r}: channels are named x1..xn and u1..um (pass "
            "the problem to use its own names)", line=line, column=name) from None
    return name


def _positional(names: list, n_states: int, path, line) -> list:
    """Channel names by position (``n_states`` states, then inputs) for a custom header."""
    plain = [c for c in names if not is_costate(c)]
    if len(plain) <= n_states:
        raise ObservationFileError(
            path, f"{len(plain)} state and input column(s) for n_states={n_states}: no "
            "input column", line=line)
    canon = iter(channel_names(n_states, len(plain) - n_states))
    return [c if is_costate(c) else next(canon) for c in names]


def is_complete(channels: Sequence[str], problem) -> bool:
    """Whether ``channels`` are every state and input (of ``problem``, or ``x1..``, ``u1..``)."""
    channels = [c for c in channels if not is_costate(c)]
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


def _check_group_times(g: Group, path, npz: bool):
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


def check_count(g: Group, path, min_samples: int, npz: bool):
    """At least ``min_samples`` samples in group ``g``."""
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


def _read_csv(path: str, problem, n_states=None) -> tuple[list[Group], tuple[str, ...]]:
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
    groups: dict[str, Group] = {}
    order: list[Group] = []
    mapping = column_map(problem)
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
            names = [header[j] for j in chan_cols]
            if n_states is not None and not all(
                    is_costate(c) or _CHANNEL_NAME.match(c) for c in names):
                names = _positional(names, n_states, path, line)
            canon = [_canonical(c, problem, mapping, path, line) for c in names]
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
            g = groups[label] = Group(label, line)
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
def _read_npz(path: str, problem) -> tuple[list[Group], tuple[str, ...]]:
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
        nx = blocks[0].shape[1]
        channels = channel_names(nx, blocks[1].shape[1])
        value_cols = [f"x[:, {i}]" for i in range(nx)] + \
                     [f"u[:, {i}]" for i in range(blocks[1].shape[1])]
        if "costate" in arrays:
            p = arrays["costate"]
            if p.ndim == 1:
                p = p[:, None]
            if p.shape != (N, nx):
                raise ObservationFileError(path, f"must have shape (N, n) = ({N}, {nx}) like "
                                           f"x, got {arrays['costate'].shape}",
                                           column="costate")
            blocks.append(p)
            channels = channels + costate_names(nx)
            value_cols += [f"costate[:, {i}]" for i in range(nx)]
        values = np.hstack(blocks)
    else:
        ch = arrays["channels"]
        if ch.ndim != 1 or ch.dtype.kind not in "US":
            raise ObservationFileError(path, f"must be a 1-D array of strings, got dtype "
                                       f"{ch.dtype} shape {ch.shape}", column="channels")
        names = [c.decode() if isinstance(c, bytes) else str(c) for c in ch.tolist()]
        mapping = column_map(problem)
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
    order: list[Group] = []
    for i in range(N):
        label = None if labels is None else labels[i]
        g = groups.get(label)
        if g is None:
            g = groups[label] = Group(label, i)
            order.append(g)
        g.t.append(float(t[i]))
        g.t_lines.append(i)
        g.rows.append(values[i])
    for g in order:
        _check_group_times(g, path, True)
    return order, channels


def read_groups(path, problem=None, n_states: int | None = None):
    """Read and validate a file: ``(path, is_npz, groups, channels)``.

    ``channels`` are canonical (``x1..``, ``u1..``, costates ``p1..``), one
    per value column of every group.  ``n_states`` reads a CSV header of
    custom names by position: that many states, then inputs.
    """
    path = os.fspath(path)
    if format_of(path) == ".csv":
        return path, False, *_read_csv(path, problem, n_states)
    return path, True, *_read_npz(path, problem)


def wrap_error(path, g: Group, npz: bool, exc: Exception) -> ObservationFileError:
    """``exc`` raised for group ``g`` as an ObservationFileError naming its first line."""
    where = f"trajectory {g.label!r}: " if g.label is not None else ""
    if npz:
        return ObservationFileError(path, where + str(exc), row=g.line, column="t")
    return ObservationFileError(path, where + str(exc), line=g.line, column="t")


# ------------------------------------------------------------ trajectories
def read_trajectory(path, n_states: int | None = None):
    """One complete trajectory of a file: ``(t (N,), x (N, n), u (N, m), costate or None)``.

    The channels are recognised by their names (``x1..xn``, ``u1..um``,
    ``p1..pn``, in any order) or, for a CSV header of other names, by
    position with ``n_states`` given: ``t``, that many states, then inputs.

    Raises
    ------
    ObservationFileError
        The file failed validation, holds more than one trajectory, lacks a
        state or input channel, has some costate columns but not all, or its
        states do not number ``n_states``.
    """
    path, npz, groups, channels = read_groups(path, None, n_states)
    where = {"row": groups[0].line} if npz else {"line": 1}
    if len(groups) > 1:
        raise ObservationFileError(
            path, f"holds {len(groups)} trajectories ({[g.label for g in groups]}); read "
            "them with invoc.observe.read_observations", column="trajectory", **where)
    plain = [c for c in channels if not is_costate(c)]
    n = sum(1 for c in plain if c.startswith("x"))
    m = len(plain) - n
    if not is_complete(plain, None):
        raise ObservationFileError(
            path, f"not a complete trajectory: channels {list(plain)} are not x1..xn and "
            "u1..um (read partial observations with invoc.observe.read_samples)", **where)
    if n_states is not None and n != n_states:
        raise ObservationFileError(path, f"{n} state column(s), but n_states={n_states}",
                                   **where)
    col = {c: j for j, c in enumerate(channels)}
    values = np.asarray(groups[0].rows, dtype=float).reshape(len(groups[0].t), len(channels))
    x = values[:, [col[c] for c in channel_names(n, 0)]]
    u = values[:, [col[c] for c in channel_names(0, m)]]
    p = None
    costates = [c for c in channels if is_costate(c)]
    if costates:
        expected = costate_names(n)
        if sorted(costates) != sorted(expected):
            raise ObservationFileError(
                path, f"costate columns {costates} are not p1..p{n} (one per state)",
                column=costates[-1], **where)
        p = values[:, [col[c] for c in expected]]
    return np.asarray(groups[0].t, dtype=float), x, u, p


# ------------------------------------------------------------------ writing
def write_table(path, blocks, channels: Sequence[str], header_names: Sequence[str],
                labels: Sequence[str] | None = None, comment: str | None = None) -> None:
    """Write sampled channels in the one layout, atomically.

    Parameters
    ----------
    path : str
        Ends in ``.csv`` or ``.npz`` (checked by the caller with
        :func:`format_of`).
    blocks : list of (t (N_i,), values (N_i, c))
        One per trajectory.
    channels : sequence of str, (c,)
        Canonical channel names of the value columns (the NPZ ``channels``).
    header_names : sequence of str, (c,)
        Names of the value columns in the CSV header.
    labels : sequence of str, optional
        One trajectory label per block; without them no ``trajectory``
        column (NPZ array) is written.
    comment : str, optional
        ``#`` lines before the CSV header, or the NPZ ``comment`` array.

    Notes
    -----
    CSV values are written with Python's shortest round-trip representation,
    so reading the file back gives the same floats.
    """
    ext = format_of(path)
    with atomic_write(path, "wb") as fh:
        if ext == ".npz":
            arrays = {"t": np.concatenate([b[0] for b in blocks]),
                      "values": np.vstack([b[1] for b in blocks]),
                      "channels": np.array(channels, dtype=str)}
            if comment is not None:
                arrays["comment"] = np.array(str(comment))
            if labels is not None:
                arrays["trajectory"] = np.concatenate(
                    [np.full(len(b[0]), lb) for b, lb in zip(blocks, labels)]).astype(str)
            np.savez(fh, **arrays)
        else:
            buf = io.StringIO()
            writer = csv.writer(buf, lineterminator="\n")
            for text in ([] if comment is None else str(comment).splitlines()):
                buf.write(f"# {text}\n" if text else "#\n")
            writer.writerow((["trajectory"] if labels is not None else [])
                            + ["t"] + list(header_names))
            for k, (t, values) in enumerate(blocks):
                prefix = [labels[k]] if labels is not None else []
                for ti, row in zip(t, values):
                    writer.writerow(prefix + [repr(float(ti))]
                                    + [repr(float(v)) for v in row])
            fh.write(buf.getvalue().encode("utf-8"))
