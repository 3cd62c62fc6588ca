"""Shared pieces of ``invoc fit`` and ``invoc predict``: reading data, JSON output."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np

from .._files import atomic_write
from ..trajectory import Trajectory

__all__ = ["parse_per_channel", "read_data", "write_json", "jsonable", "DataFile"]


@dataclass
class DataFile:
    """One data file as read: its observations and where they came from."""

    path: str
    sha256: str
    labels: list
    observations: list

    def describe(self) -> dict:
        return {"path": self.path, "sha256": self.sha256,
                "observations": [{"label": lb, "samples": len(o)}
                                 for lb, o in zip(self.labels, self.observations)]}


def parse_per_channel(text: str | None, arg: str, allow_auto: bool):
    """``"auto"``, ``"1e-3"`` or a comma list ``"auto,0,1e-3"`` -> value or list."""
    if text is None:
        return None
    items = [s.strip() for s in str(text).split(",")]
    out = []
    for s in items:
        if allow_auto and s == "auto":
            out.append("auto")
            continue
        try:
            v = float(s)
        except ValueError:
            expected = "'auto' or a number" if allow_auto else "a number"
            raise ValueError(f"{arg}: expected {expected} (or a comma-separated list, one "
                             f"per channel), got {s!r}") from None
        if not math.isfinite(v):
            raise ValueError(f"{arg}: {s!r} is not finite")
        out.append(v)
    return out[0] if len(out) == 1 else out


def read_data(paths, problem, *, raw: bool, smoothing, noise_scale) -> list[DataFile]:
    """Read and validate every data file before anything runs.

    ``raw=True`` returns raw :class:`~invoc.Samples` (for the
    errors-in-variables method); otherwise complete files are smoothed into
    trajectories and files holding every state but not every input get their
    inputs recovered from the dynamics.
    """
    from ..observe import read_observations, read_samples
    from ..observe.samples import Samples
    from .problem_file import file_sha256

    out = []
    for path in paths:
        if raw:
            obs, labels = read_samples(path, problem, return_labels=True)
        else:
            obs, labels = read_observations(path, problem, smoothing=smoothing,
                                            noise_scale=noise_scale, return_labels=True)
            converted = []
            for o, lb in zip(obs, labels):
                where = f"{path}" + (f", trajectory {lb!r}" if lb is not None else "")
                if isinstance(o, Samples):
                    missing = o.missing_channels(problem)
                    if any(c.startswith("x") for c in missing):
                        raise ValueError(
                            f"{where}: the file lacks channel(s) {missing}; this method "
                            "needs every state (the errors-in-variables method, --method "
                            "eiv, accepts partial samples)")
                    try:
                        o = o.to_trajectory(problem, smoothing=smoothing,
                                            noise_scale=noise_scale)
                    except ValueError as exc:
                        raise ValueError(f"{where}: {exc}") from None
                converted.append(o)
            obs = converted
        out.append(DataFile(os.fspath(path), file_sha256(path), list(labels), list(obs)))
    return out


def jsonable(value):
    """Numpy scalars and arrays, tuples and non-finite floats made JSON-safe."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if value is None or isinstance(value, (str, int)):
        return value
    if isinstance(value, Trajectory):
        return repr(value)
    return repr(value)


def write_json(path: str, payload: dict) -> None:
    """Write JSON atomically (:func:`invoc._files.atomic_write`: nothing on failure)."""
    text = json.dumps(jsonable(payload), indent=2, allow_nan=False) + "\n"
    with atomic_write(path, "w") as fh:
        fh.write(text)
