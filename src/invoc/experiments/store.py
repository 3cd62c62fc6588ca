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
    """

    def __init__(self, path: str | os.PathLike):
        path = os.fspath(path)
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        self.path = path
        # A long timeout lets several processes share the file without "database is locked".
        self._con = sqlite3.connect(path, timeout=60.0)
        self._con.execute("PRAGMA journal_mode=WAL")
        self._con.execute(_SCHEMA)
        self._con.commit()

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
        return {unit: json.loads(rec) for unit, rec in rows}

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
