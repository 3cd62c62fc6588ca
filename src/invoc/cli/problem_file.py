"""Loading a user's problem file: ``FILE.py[:NAME]``.

A problem file is ordinary Python that defines an
:class:`~invoc.OptimalControlProblem` (or a function of no arguments
returning one) under a name, ``problem`` unless ``:NAME`` says otherwise.

**The file is executed as Python code**, with the permissions of the user
running ``invoc``: load only files you trust, as you would ``python FILE.py``.
It runs with its own folder first on ``sys.path`` (so it can import modules
next to it) and with ``__name__`` set to ``"__invoc_problem__"``, so a
``if __name__ == "__main__":`` block in it does not run.
"""

from __future__ import annotations

import hashlib
import os
import runpy
import sys
import traceback

from ..problem import OptimalControlProblem

__all__ = ["load_problem", "split_spec", "file_sha256"]

DEFAULT_NAME = "problem"


def file_sha256(path: str) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


def split_spec(spec: str) -> tuple[str, str]:
    """``"dir/file.py:name" -> ("dir/file.py", "name")``; the name defaults to ``problem``.

    Only a suffix after the last ``:`` that is a Python identifier, following
    a ``.py`` file name, is taken as the name, so Windows drive letters
    (``C:\\...``) are left alone.
    """
    head, sep, tail = spec.rpartition(":")
    if sep and head.endswith(".py") and tail.isidentifier():
        return head, tail
    return spec, DEFAULT_NAME


def load_problem(spec: str) -> tuple[OptimalControlProblem, dict]:
    """Execute a problem file and return the problem it defines.

    Parameters
    ----------
    spec : str
        ``FILE.py`` or ``FILE.py:NAME``.

    Returns
    -------
    problem : OptimalControlProblem
    info : dict
        ``file`` (as given), ``path`` (absolute), ``name``, ``sha256``.

    Raises
    ------
    ValueError
        The file is missing or not ``.py``, running it raised (the message
        gives the exception and the line in the file), the name is not
        defined, or it is neither a problem nor a function returning one.

    Notes
    -----
    The file is run as code: see the module docstring.
    """
    path, name = split_spec(spec)
    if not path.endswith(".py"):
        raise ValueError(f"--problem must be a Python file FILE.py[:NAME], got {spec!r}")
    if not os.path.isfile(path):
        raise ValueError(f"problem file {path!r} does not exist")
    abspath = os.path.abspath(path)
    folder = os.path.dirname(abspath)
    sys.path.insert(0, folder)
    try:
        namespace = runpy.run_path(abspath, run_name="__invoc_problem__")
    except SystemExit as exc:
        raise ValueError(f"problem file {path} called sys.exit({exc.code!r})") from None
    except Exception as exc:
        frames = [f for f in traceback.extract_tb(exc.__traceback__)
                  if os.path.abspath(f.filename) == abspath]
        where = f", line {frames[-1].lineno}" if frames else ""
        raise ValueError(f"problem file {path}{where}: running it raised "
                         f"{type(exc).__name__}: {exc}") from exc
    finally:
        try:
            sys.path.remove(folder)
        except ValueError:
            pass
    if name not in namespace:
        found = sorted(k for k, v in namespace.items()
                       if isinstance(v, OptimalControlProblem) and not k.startswith("_"))
        hint = (f"; it defines {', '.join(found)} (use {path}:{found[0]})" if found
                else "; it defines no OptimalControlProblem")
        raise ValueError(f"problem file {path} does not define {name!r}{hint}")
    obj = namespace[name]
    if not isinstance(obj, OptimalControlProblem) and callable(obj):
        try:
            obj = obj()
        except Exception as exc:
            raise ValueError(f"problem file {path}: calling {name}() raised "
                             f"{type(exc).__name__}: {exc}") from exc
    if not isinstance(obj, OptimalControlProblem):
        raise ValueError(f"problem file {path}: {name!r} is a {type(obj).__name__}, not an "
                         "OptimalControlProblem (or a function returning one)")
    return obj, {"file": path, "path": abspath, "name": name, "sha256": file_sha256(path)}
