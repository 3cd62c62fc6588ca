"""An embedded SQLite store of finished experiment units.

One row per unit (a trial of one method on one system at one sweep value),
written and committed as soon as the unit finishes, so that an interrupted
run (Ctrl-C, a killed process) loses at most the units in flight.  Rerunning
the same command reads the finished units back instead of recomputing them:
rows are keyed by the experiment, a hash of its configuration, and the
unit's own key.
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import time
from typing import Any

__all__ = ["ResultStore", "config_hash"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS units (
    experiment  TEXT NOT NULL,
    config_hash TEXT NOT NULL,
    unit        TEXT NOT NULL,
    status      TEXT NOT NULL,
    reason      TEXT,
    record      TEXT NOT NULL,
    elapsed     REAL,
    finished_at REAL,
    PRIMARY KEY (experiment, config_hash, unit)
)
"""


_COLUMNS = ["experiment", "config_hash", "unit", "status", "reason", "record", "elapsed",
            "finished_at"]


def config_hash(config: dict[str, Any]) -> str:
    """A stable hash of a JSON-serializable configuration."""
    blob = json.dumps(config, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


class ResultStore:
    """Finished units of experiments, in ``DIR/results.sqlite``.

    Parameters
    ----------
    path : str
        The SQLite file (created with its folder if missing).

    Raises
    ------
    ValueError
        The folder cannot be created, the path is a folder, or the file
        exists but is not an invoc result store (random bytes, another
        SQLite database, another schema); such a file is never written to.
    """

    def __init__(self, path: str | os.PathLike):
        path = os.fspath(path)
        folder = os.path.dirname(os.path.abspath(path))
        if os.path.exists(folder) and not os.path.isdir(folder):
            raise ValueError(f"{folder} is a file, not a folder for the result store")
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"cannot create the result folder {folder}: "
                             f"{exc.strerror or exc}") from None
        if os.path.isdir(path):
            raise ValueError(f"{path} is a folder, not an invoc result store (SQLite file)")
        self.path = path
        existed = os.path.exists(path) and os.path.getsize(path) > 0
        try:
            # A long timeout lets several processes share the file without "database is locked".
            self._con = sqlite3.connect(path, timeout=60.0)
        except sqlite3.Error as exc:
            raise ValueError(f"{path}: cannot open the result store: {exc}") from None
        try:
            if existed:
                self._check_ours()
            self._con.execute("PRAGMA journal_mode=WAL")
            self._con.execute(_SCHEMA)
            self._con.commit()
        except sqlite3.DatabaseError as exc:
            self._con.close()
            raise ValueError(f"{path} is not an invoc result store ({exc}); it was left "
                             "untouched: remove it or choose another --out") from None
        except ValueError:
            self._con.close()
            raise

    def _check_ours(self) -> None:
        """An existing file must hold only our ``units`` table, or no table yet."""
        tables = {name for (name,) in self._con.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table'")}
        columns = [row[1] for row in self._con.execute("PRAGMA table_info(units)")]
        if tables and (tables != {"units"} or columns != _COLUMNS):   # empty: being created
            raise ValueError(
                f"{self.path} is an SQLite file but not an invoc result store (tables "
                f"{sorted(tables)}, units columns {columns}); it was left untouched: "
                "remove it or choose another --out")

    def close(self) -> None:
        self._con.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def finished(self, experiment: str, chash: str) -> dict[str, dict]:
        """Records of the finished units, by unit key."""
        rows = self._con.execute(
            "SELECT unit, record FROM units WHERE experiment = ? AND config_hash = ?",
            (experiment, chash)).fetchall()
        out = {}
        for unit, rec in rows:
            try:
                out[unit] = json.loads(rec)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{self.path}: the stored record of unit {unit!r} of "
                                 f"{experiment} is not valid JSON ({exc}); delete that row "
                                 "or the file to recompute it") from None
        return out

    def put(self, experiment: str, chash: str, unit: str, record: dict) -> None:
        """Write one finished unit and commit at once."""
        blob = json.dumps(record, sort_keys=True, default=_jsonable)
        with self._con:
            self._con.execute(
                "INSERT OR REPLACE INTO units VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (experiment, chash, unit, record.get("status", "ok"), record.get("reason"),
                 blob, record.get("elapsed"), time.time()))


def _jsonable(value):
    import numpy as np
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
