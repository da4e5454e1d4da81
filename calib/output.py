"""Writing results without ever leaving a half-written output folder."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from .exceptions import CalibError, OutputExistsError


def write_folder(out: str | Path, write: Callable[[Path], None], force: bool = False) -> Path:
    """Create folder ``out`` by calling ``write(tmp)`` on a temporary sibling, then renaming it.

    Nothing appears at ``out`` unless ``write`` returns normally (errors and Ctrl-C included);
    an existing ``out`` is replaced only with ``force``.

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False.
        CalibError: the parent folder cannot be written.
    """
    out = Path(out)
    if out.exists() and not force:
        raise OutputExistsError(out)
    parent = out.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    except OSError as e:
        raise CalibError(f"cannot write to {parent}: {e}") from e
    try:
        write(tmp)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=parent))
            old.rmdir()
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def write_file(out: str | Path, write: Callable[[Path], None], force: bool = False) -> Path:
    """Create file ``out`` by writing a temporary sibling and renaming it (see :func:`write_folder`)."""
    out = Path(out)
    if out.exists() and not force:
        raise OutputExistsError(out)
    parent = out.resolve().parent
    if not parent.is_dir():
        raise CalibError(f"cannot write {out}: folder {parent} does not exist")
    fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=out.suffix, dir=parent)
    tmp = Path(name)
    try:
        os.close(fd)
        write(tmp)
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out
