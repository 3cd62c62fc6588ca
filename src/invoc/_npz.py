"""Reading ``.npz`` archives defensively: every fault is a ValueError with its cause.

``numpy.load`` reports a text file or a truncated array as "pickled data"
(``allow_pickle=False``), a damaged archive as a raw ``BadZipFile``, and
allocates whatever shape a header claims before reading a byte (a 3 KB file
claiming ``(2**40,)`` raises ``MemoryError``).  :func:`load_npz_arrays`
checks the archive, then every member's header against the bytes the member
actually holds, before reading any array.
"""

from __future__ import annotations

import os
import zipfile
import zlib

import numpy as np

__all__ = ["NpzError", "load_npz_arrays"]

#: Deflate cannot compress by more than about 1032:1; a member claiming more
#: uncompressed bytes than this times its compressed size has a forged header.
_MAX_DEFLATE_RATIO = 1100


class NpzError(ValueError):
    """An NPZ file that cannot be read; ``reason`` says why, ``member`` which array."""

    def __init__(self, path, reason: str, member: str | None = None):
        self.path, self.reason, self.member = os.fspath(path), reason, member
        where = f"{self.path}" + (f", array {member!r}" if member else "")
        super().__init__(f"{where}: {reason}")


def _header(fh):
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(fh)
    return np.lib.format.read_array_header_2_0(fh)


def load_npz_arrays(path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` archive, read with ``allow_pickle=False``.

    Raises
    ------
    NpzError
        No such file, a folder, not a zip archive (a text file, a single
        ``.npy``), a damaged archive, a member that is not a ``.npy`` array,
        object (pickled) arrays, a header claiming more data than the member
        holds, or a truncated or corrupt array.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise NpzError(path, "is a folder, not a file")
    try:
        with open(path, "rb") as fh:
            magic = fh.read(6)
            is_zip = zipfile.is_zipfile(fh)
    except FileNotFoundError:
        raise NpzError(path, "no such file") from None
    except OSError as exc:
        raise NpzError(path, f"cannot be read: {exc.strerror or exc}") from None
    if magic == b"\x93NUMPY":
        raise NpzError(path, "is a single .npy array, not an NPZ archive")
    if not is_zip:
        raise NpzError(path, "is not an NPZ archive (not a zip file)")
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise NpzError(path, f"damaged zip archive: {exc}") from None
    arrays = {}
    with archive:
        for info in archive.infolist():
            name = info.filename
            if not name.endswith(".npy"):
                raise NpzError(path, f"member {name!r} is not a .npy array")
            key = name[:-4]
            try:
                with archive.open(info) as fh:
                    shape, _, dtype = _header(fh)
                    if dtype.hasobject:
                        raise NpzError(path, "holds pickled objects, which are not read "
                                       "(allow_pickle=False)", key)
                    claimed = int(np.prod(shape, dtype=object)) * dtype.itemsize
                    limit = info.file_size
                    if info.compress_type != zipfile.ZIP_STORED:
                        limit = min(limit, _MAX_DEFLATE_RATIO * info.compress_size + 4096)
                    if claimed > limit:
                        raise NpzError(path, f"header claims shape {shape} of {dtype} "
                                       f"({claimed} bytes), more than the member holds "
                                       f"({limit} bytes): damaged or forged", key)
                with archive.open(info) as fh:
                    arrays[key] = np.lib.format.read_array(fh, allow_pickle=False)
            except NpzError:
                raise
            except (ValueError, EOFError, OSError, zipfile.BadZipFile, zlib.error,
                    KeyError, TypeError, SyntaxError) as exc:
                # read_array reports a short read as "cannot reshape" or EOF.
                raise NpzError(path, f"truncated or damaged array: {exc}", key) from None
    return arrays
