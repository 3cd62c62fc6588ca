"""Pedestrian tracks in the ETH/UCY text format.

The format of the ETH (Pellegrini et al., ICCV 2009) and UCY (Lerner et al.,
2007) annotations as redistributed by the trajectory-forecasting literature
(e.g. the ``experiments/pedestrians/raw`` folder of Trajectron++): one line
per pedestrian and frame, ``frame_id pedestrian_id x y`` separated by tabs
or spaces, no header, positions in metres in a world frame.  Frame ids step
by ``frame_step`` (10) per sample, one sample every ``frame_period`` (0.4 s,
2.5 Hz).

:func:`read_pedestrian_tracks` groups the lines by pedestrian, orders each
pedestrian's samples by frame and splits a track where frames are missing
(a gap), so that every :class:`PedestrianTrack` is equally spaced in time.
A malformed line (wrong number of fields, a field that is not a number, a
non-finite value, a frame id that is not an integer multiple of the step, a
pedestrian seen twice in one frame) raises
:class:`~invoc.observe.ObservationFileError` with the file and line number;
nothing is dropped silently.  Blank lines and lines starting with ``#`` are
skipped.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .io import ObservationFileError

__all__ = ["PedestrianTrack", "read_pedestrian_tracks", "write_pedestrian_tracks",
           "FRAME_STEP", "FRAME_PERIOD"]

#: Frame-id increment per sample and seconds per sample of the ETH/UCY files.
FRAME_STEP = 10
FRAME_PERIOD = 0.4


@dataclass(frozen=True)
class PedestrianTrack:
    """One pedestrian's gap-free stretch of samples.

    Attributes
    ----------
    pedestrian : int
        The pedestrian id of the file.
    frames : ndarray of int, shape (N,)
        Frame ids, consecutive (step ``frame_step``).
    t : ndarray, shape (N,)
        Times in seconds, ``frames / frame_step * frame_period``.
    xy : ndarray, shape (N, 2)
        Positions (m).
    source : str
        The file it came from.
    """

    pedestrian: int
    frames: np.ndarray
    t: np.ndarray
    xy: np.ndarray
    source: str

    def __len__(self) -> int:
        return self.t.shape[0]

    @property
    def path_length(self) -> float:
        """Length of the polyline through the samples (m)."""
        return float(np.sum(np.linalg.norm(np.diff(self.xy, axis=0), axis=1)))


def _integer(value: float, path, line: int, column: str) -> int:
    if not float(value).is_integer():
        raise ObservationFileError(path, f"{column} {value!r} is not an integer", line=line,
                                   column=column)
    return int(value)


def read_pedestrian_tracks(path: str | os.PathLike, *, frame_step: int = FRAME_STEP,
                           frame_period: float = FRAME_PERIOD,
                           min_samples: int = 2) -> list[PedestrianTrack]:
    """Read an ETH/UCY pedestrian file into gap-free tracks.

    Parameters
    ----------
    path : str or path-like
    frame_step : int
        Frame-id increment between consecutive samples (default 10).
    frame_period : float
        Seconds between consecutive samples (default 0.4).
    min_samples : int
        Tracks shorter than this (after splitting at gaps) are left out;
        default 2 (a single sample is not a track).

    Returns
    -------
    list of PedestrianTrack
        Ordered by pedestrian id, then time.

    Raises
    ------
    ObservationFileError
        A malformed line (file and line number in the message), or a file
        without any sample.
    ValueError
        Bad arguments.
    """
    path = os.fspath(path)
    if isinstance(frame_step, bool) or not isinstance(frame_step, (int, np.integer)) \
            or frame_step < 1:
        raise ValueError(f"frame_step must be a positive integer, got {frame_step!r}")
    frame_period = float(frame_period)
    if not (np.isfinite(frame_period) and frame_period > 0):
        raise ValueError(f"frame_period must be positive, got {frame_period!r}")
    if isinstance(min_samples, bool) or not isinstance(min_samples, (int, np.integer)) \
            or min_samples < 1:
        raise ValueError(f"min_samples must be a positive integer, got {min_samples!r}")
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except UnicodeDecodeError as exc:
        raise ObservationFileError(path, f"not a text file ({exc})") from None
    rows: dict[int, list[tuple[int, float, float, int]]] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 4:
            raise ObservationFileError(
                path, f"{len(fields)} fields, expected 4 (frame_id pedestrian_id x y)",
                line=number)
        values = []
        for name, field in zip(("frame_id", "pedestrian_id", "x", "y"), fields):
            try:
                v = float(field)
            except ValueError:
                raise ObservationFileError(path, f"{name} is not a number: {field!r}",
                                           line=number, column=name) from None
            if not np.isfinite(v):
                raise ObservationFileError(path, f"{name} is not finite: {field!r}",
                                           line=number, column=name)
            values.append(v)
        frame = _integer(values[0], path, number, "frame_id")
        ped = _integer(values[1], path, number, "pedestrian_id")
        if frame % frame_step:
            raise ObservationFileError(
                path, f"frame_id {frame} is not a multiple of frame_step={frame_step}",
                line=number, column="frame_id")
        rows.setdefault(ped, []).append((frame, values[2], values[3], number))
    if not rows:
        raise ObservationFileError(path, "no samples (the file is empty)")

    tracks = []
    for ped in sorted(rows):
        entries = sorted(rows[ped], key=lambda r: r[0])
        frames = np.array([e[0] for e in entries])
        dup = np.flatnonzero(np.diff(frames) == 0)
        if dup.size:
            a, b = entries[dup[0]], entries[dup[0] + 1]
            first, second = sorted((a[3], b[3]))
            raise ObservationFileError(
                path, f"pedestrian {ped} appears twice in frame {a[0]} (also on line {first})",
                line=second)
        xy = np.array([[e[1], e[2]] for e in entries])
        # Split where frames are missing.
        cuts = np.flatnonzero(np.diff(frames) != frame_step) + 1
        for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(frames)]):
            if hi - lo < min_samples:
                continue
            fr = frames[lo:hi]
            tracks.append(PedestrianTrack(
                pedestrian=ped, frames=fr, t=fr / frame_step * frame_period,
                xy=xy[lo:hi].copy(), source=path))
    return tracks


def write_pedestrian_tracks(path: str | os.PathLike, tracks: Sequence[PedestrianTrack], *,
                            frame_step: int = FRAME_STEP) -> None:
    """Write tracks in the ETH/UCY format (tab-separated, sorted by frame, then id).

    The file is written to a temporary name and moved into place.
    """
    path = os.fspath(path)
    lines = []
    for tr in tracks:
        for fr, (x, y) in zip(tr.frames, tr.xy):
            lines.append((int(fr), int(tr.pedestrian), float(x), float(y)))
    lines.sort(key=lambda r: (r[0], r[1]))
    tmp = path + ".tmp"
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            for fr, ped, x, y in lines:
                fh.write(f"{fr}\t{float(ped)}\t{x!r}\t{y!r}\n")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
