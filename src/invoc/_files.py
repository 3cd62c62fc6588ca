"""Atomic file writes: a file is either written completely or not at all.

Every writer in invoc (trajectories, observation files, figures, JSON results)
goes through :func:`atomic_write`, so an interruption (Ctrl-C, a full disk, an
exception while formatting) never leaves a half-written file under the
target name, and never clobbers a good file with a broken one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from typing import IO

__all__ = ["atomic_write"]


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb",
                 encoding: str | None = None) -> Iterator[IO]:
    """Open a temporary file beside ``path``; move it onto ``path`` on success.

    The temporary file lives in the target's directory (so the final
    ``os.replace`` is an atomic rename on POSIX and Windows) under a hidden
    unique name, and is removed if the block raises.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.
    mode : {"wb", "w"}
    encoding : str, optional
        For text mode; default UTF-8.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix="." + os.path.basename(path) + ".",
                               suffix=".tmp")
    try:
        # mkstemp creates the file 0600; give the result the mode a plain
        # open() would (0666 less the umask), as users expect of output files.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        kwargs = {} if mode == "wb" else {"encoding": encoding or "utf-8", "newline": ""}
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
