"""Opening input files safely: regular files only, and never more than a stated number of bytes.

A device (``/dev/zero``), a FIFO or a socket is refused before it is opened (reading one would
never end or grow without bound); so is a file larger than the limit of its kind:

- data (``.npz``, ``.csv``, targets): :data:`MAX_DATA_BYTES` on disk, and for an ``.npz`` also
  :data:`MAX_NPZ_BYTES` once uncompressed (a zip bomb is refused unread);
- text calib parses as a whole (URDF, ``result.json``): :data:`MAX_TEXT_BYTES`.

:func:`vector3` checks a point the Python API is given (a tool offset).
"""

from __future__ import annotations

import os
import stat
import zipfile
from pathlib import Path

from ..exceptions import ArgumentError, InputFileError

#: Largest data file read [bytes] (1 GiB).
MAX_DATA_BYTES = 2**30
#: Largest uncompressed content of an input ``.npz`` [bytes] (1 GiB).
MAX_NPZ_BYTES = 2**30
#: Largest URDF or ``result.json`` read [bytes] (64 MiB).
MAX_TEXT_BYTES = 64 * 2**20


def _size(n: int) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 else f"{n / 2**20:.3g} MiB"


def regular_file(path: str | Path, limit: int | None = None) -> Path:
    """``path`` if it is a readable regular file of at most ``limit`` bytes (default
    :data:`MAX_DATA_BYTES`).

    Raises:
        InputFileError: missing, a folder, not a regular file (device, FIFO, socket), larger
            than ``limit``, or unreadable.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputFileError(path, "no such file") from None
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from e
    if stat.S_ISDIR(st.st_mode):
        raise InputFileError(path, "is a folder, not a file")
    limit = MAX_DATA_BYTES if limit is None else limit
    if not stat.S_ISREG(st.st_mode):
        raise InputFileError(path, "is not a regular file (a device, FIFO or socket); refused: give a file")
    if st.st_size > limit:
        raise InputFileError(path, f"is {_size(st.st_size)}, more than the {_size(limit)} calib reads; refused")
    if not os.access(path, os.R_OK):
        raise InputFileError(path, "cannot read: Permission denied")
    return path


def read_bytes(path: str | Path, limit: int) -> bytes:
    """The content of a regular file of at most ``limit`` bytes (checked again while reading).

    Raises:
        InputFileError: see :func:`regular_file`.
    """
    path = regular_file(path, limit)
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from e
    if len(data) > limit:
        raise InputFileError(path, f"is more than the {_size(limit)} calib reads; refused")
    return data


def read_text(path: str | Path, limit: int | None = None) -> str:
    """UTF-8 text (a leading byte-order mark dropped) of a regular file of at most ``limit`` bytes
    (default :data:`MAX_TEXT_BYTES`).

    Raises:
        InputFileError: see :func:`regular_file`, or not UTF-8.
    """
    data = read_bytes(path, MAX_TEXT_BYTES if limit is None else limit)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputFileError(path, f"cannot read: not UTF-8 text ({e})") from e


def vector3(value, name: str):
    """``value`` as a float array of 3 finite numbers [m] (a point such as ``tool_offset``).

    Raises:
        ArgumentError: not 3 finite numbers; the message says what to pass.
    """
    import numpy as np

    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (3,) or not np.all(np.isfinite(v)):
        got = f"shape {v.shape}" if v is not None and v.shape != (3,) else repr(value)
        raise ArgumentError(f"{name} must be 3 finite numbers x, y, z [m] (e.g. [0, 0, 0.1]), got {got}")
    return v


def check_input_file(path: str | Path) -> Path:
    """An input data path that exists, is a regular file (not a device, FIFO or socket) of at most
    :data:`MAX_DATA_BYTES` and can be opened.

    For ``.npz`` files, also refuse a declared uncompressed size over :data:`MAX_NPZ_BYTES`.

    Raises:
        InputFileError: missing, a folder, not a regular file, unreadable, or too large.
    """
    path = regular_file(path, MAX_DATA_BYTES)
    try:
        with open(path, "rb") as f:
            f.read(1)
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from e
    if zipfile.is_zipfile(path):
        try:
            with zipfile.ZipFile(path) as z:
                size = sum(i.file_size for i in z.infolist())
        except (zipfile.BadZipFile, OSError) as e:
            raise InputFileError(path, f"not a readable npz file: {e}") from e
        if size > MAX_NPZ_BYTES:
            raise InputFileError(path, f"holds {size / 2**30:.1f} GiB once uncompressed; refused")
    return path
