"""Writing results without ever leaving a half-written output (folder or file).

Both writers call ``write(tmp)`` on a temporary sibling of the output and rename it into place
only when ``write`` returns normally; an exception or Ctrl-C (``KeyboardInterrupt``) inside
``write`` removes the temporary and leaves any existing output untouched.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from .exceptions import CalibError, OutputError, OutputExistsError


def _absolute(out: str | Path) -> Path:
    """Absolute, normalised path of ``out`` without following a symbolic link at ``out`` itself."""
    return Path(os.path.abspath(out))


def _check_replaceable(out: Path, force: bool, folder: bool) -> None:
    """Refuse outputs that must not be created or replaced (see :func:`write_folder`)."""
    if out.is_symlink():
        raise OutputError(out, "is a symbolic link; give the real path")
    if not out.exists():
        return
    if not force:
        raise OutputExistsError(out)
    if not folder and out.is_dir():
        raise OutputError(out, "is a folder; give a file name")
    if out.is_dir():
        cwd, home = Path.cwd().resolve(), Path.home().resolve()
        real = out.resolve()
        if real == Path(real.anchor) or real == home or real == cwd or real in cwd.parents:
            raise OutputError(out, "is the current, home or root folder (or holds it); refusing to replace it")


def _default_mode(path: Path) -> None:
    """Give a temporary (mode 0700 / 0600) output the permissions a plain mkdir/open would have."""
    umask = os.umask(0)
    os.umask(umask)
    path.chmod((0o777 if path.is_dir() else 0o666) & ~umask)


def write_folder(out: str | Path, write: Callable[[Path], None], force: bool = False) -> Path:
    """Create folder ``out`` by calling ``write(tmp)`` on a temporary sibling, then renaming it.

    Nothing appears at ``out`` unless ``write`` returns normally (errors and Ctrl-C included);
    an existing ``out`` is replaced only with ``force``, and is put back if the final renames fail.
    Never replaced, even with ``force``: a symbolic link, the root, home or current folder or a
    folder holding the current folder.

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False.
        OutputError: ``out`` must not be replaced (see above).
        CalibError: the parent folder cannot be written.
    """
    given = Path(out)
    out = _absolute(out)
    _check_replaceable(out, force, folder=True)
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    except OSError as e:
        raise CalibError(f"cannot write to {parent}: {e}") from e
    old: Path | None = None
    try:
        write(tmp)
        _default_mode(tmp)
        if out.exists() or out.is_symlink():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=parent))
            old.rmdir()
            out.rename(old)
        tmp.rename(out)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and old.exists() and not out.exists():
            old.rename(out)  # put the previous output back
        if isinstance(e, OSError):
            raise CalibError(f"cannot write {given}: {e}") from e
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return given


def write_file(out: str | Path, write: Callable[[Path], None], force: bool = False) -> Path:
    """Create file ``out`` by writing a temporary sibling and renaming it (see :func:`write_folder`).

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False.
        OutputError: ``out`` is a folder or a symbolic link.
        CalibError: the folder of ``out`` does not exist or cannot be written.
    """
    given = Path(out)
    out = _absolute(out)
    _check_replaceable(out, force, folder=False)
    parent = out.parent
    if not parent.is_dir():
        raise CalibError(f"cannot write {given}: folder {parent} does not exist")
    try:
        fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=out.suffix, dir=parent)
    except OSError as e:
        raise CalibError(f"cannot write to {parent}: {e}") from e
    tmp = Path(name)
    try:
        os.close(fd)
        write(tmp)
        _default_mode(tmp)
        tmp.replace(out)
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise CalibError(f"cannot write {given}: {e}") from e
        raise
    return given
