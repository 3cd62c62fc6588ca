"""Atomic file writes: a file is either written completely or not at all.

Writers go through :func:`atomic_write`, so an interruption (Ctrl-C, a full
disk, an exception while formatting) never leaves a half-written file under
the target name, and never clobbers a good file with a broken one.

File modes and links follow what a plain ``open(path, "w")`` (or a shell
redirection) does, since that is what users expect of output files: a new
file gets ``0666`` less the umask (``tempfile.mkstemp`` alone would give
``0600``); a replaced file keeps its mode; a symbolic link is followed, so
the file it points to is replaced and the link stays a link.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from typing import IO

__all__ = ["atomic_write"]


def _new_file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb",
                 encoding: str | None = None) -> Iterator[IO]:
    """Open a temporary file beside ``path``; move it onto ``path`` on success.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; a symbolic link is followed (module docstring).
    mode : {"wb", "w"}
    encoding : str, optional
        For text mode; default UTF-8.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    target = os.path.realpath(os.fspath(path))
    try:
        file_mode = stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        file_mode = _new_file_mode()
    directory = os.path.dirname(target)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix="." + os.path.basename(target) + ".",
                               suffix=".tmp")
    try:
        os.chmod(tmp, file_mode)
        kwargs = {} if mode == "wb" else {"encoding": encoding or "utf-8", "newline": ""}
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
