"""Writing results without ever leaving a half-written output (folder or file), and never
replacing anything calib did not write.

Both writers call ``write(tmp)`` on a temporary sibling of the output and rename it into place
only when ``write`` returns normally; an exception, Ctrl-C (``KeyboardInterrupt``) or SIGTERM
(the command line turns it into :class:`Terminated`) inside ``write`` removes the temporary and
leaves any existing output untouched.

What calib wrote is recognised, so that ``--force`` replaces only that:

- a folder holds :data:`MANIFEST` (``calib-manifest.json``: the files calib wrote into it); a
  folder without it, or holding anything the manifest does not list, is never replaced;
- an ``.npz`` holds the array :data:`NPZ_MARK` (``calib_written_by``), a CSV or YAML file starts
  with the line :data:`CSV_MARK` (``# written by calib ...``), a URDF with :data:`XML_MARK` (the XML
  declaration, then the comment ``<!-- written by calib ... -->``);
- an empty folder or an empty file (nothing to lose) may be replaced too.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from .exceptions import CalibError, OutputError, OutputExistsError

#: File calib writes into every output folder: ``{"written_by": "calib <version>", "files": [...]}``.
MANIFEST = "calib-manifest.json"
#: Array calib writes into every ``.npz`` output (a string: ``calib <version>``).
NPZ_MARK = "calib_written_by"
#: First line of every CSV output calib writes (and of the YAML files of ``calib export``).
CSV_MARK = "# written by calib"
#: Start of every XML output calib writes as a single file (``calib export --format urdf``).
XML_MARK = '<?xml version="1.0"?>\n<!-- written by calib'


class Terminated(BaseException):
    """SIGTERM received (raised by the command line's handler, cleaned up like Ctrl-C)."""


def _version() -> str:
    from . import __version__

    return f"calib {__version__}"


def npz_mark() -> dict[str, object]:
    """The array to add to an ``.npz`` output so that calib recognises it as its own."""
    import numpy as np

    return {NPZ_MARK: np.array(_version())}


def _manifest_files(folder: Path) -> set[str] | None:
    """Files listed by the manifest of ``folder``, or None when it has no valid calib manifest."""
    try:
        d = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(d, dict) or not str(d.get("written_by", "")).startswith("calib"):
        return None
    files = d.get("files")
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return set(files) | {MANIFEST}


def not_written_by_calib(out: Path) -> str | None:
    """Why the existing ``out`` must not be replaced (it is not calib's), or None when it may be.

    A folder may be replaced when empty or when every entry in it is listed by its manifest; a
    file when empty, or an ``.npz`` holding :data:`NPZ_MARK`, or a text file starting with
    :data:`CSV_MARK` or :data:`XML_MARK`.
    """
    if out.is_dir():
        if next(out.iterdir(), None) is None:
            return None
        listed = _manifest_files(out)
        if listed is None:  # refused before listing what may be a large folder
            return f"was not written by calib (no {MANIFEST} in it); refusing to replace it, whatever --force"
        foreign = []
        for p in out.rglob("*"):
            rel = p.relative_to(out).as_posix()
            if p.is_symlink() or not p.is_dir():
                if rel not in listed:
                    foreign.append(rel)
            elif next(p.iterdir(), None) is None:
                foreign.append(rel + "/")
            if len(foreign) > len(listed) + 10:
                break
        if foreign:
            foreign.sort()
            more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
            return f"holds {foreign[0]}{more}, which calib did not write; refusing to replace it, whatever --force"
        return None
    if not out.is_file():
        return "is not a regular file or folder; refusing to replace it"
    try:
        if out.stat().st_size == 0:
            return None
        with open(out, "rb") as f:
            head = f.read(len(XML_MARK))
        if head.startswith(CSV_MARK.encode()) or head == XML_MARK.encode():
            return None
        import zipfile

        if zipfile.is_zipfile(out):
            with zipfile.ZipFile(out) as z:
                if f"{NPZ_MARK}.npy" in z.namelist():
                    return None
    except (OSError, ValueError):
        pass
    return "was not written by calib; refusing to replace it, whatever --force"


def _absolute(out: str | Path) -> Path:
    """Absolute, normalised path of ``out`` without following a symbolic link at ``out`` itself."""
    return Path(os.path.abspath(out))


def check_replaceable(out: str | Path, force: bool, folder: bool) -> None:
    """Refuse outputs that must not be created or replaced (see :func:`write_folder`).

    Raises:
        OutputError: a symbolic link, a file where a folder is written or the reverse, the
            current, home or root folder, or an existing output calib did not write.
        OutputExistsError: a replaceable output exists and ``force`` is False.
    """
    given = out
    out = _absolute(out)
    if out.is_symlink():
        raise OutputError(given, "is a symbolic link; give the real path")
    if not out.exists():
        return
    if folder and not out.is_dir():
        raise OutputError(given, "is a file, not a folder; give a new folder name (calib writes a folder here)")
    if not folder and out.is_dir():
        raise OutputError(given, "is a folder; give a file name")
    if out.is_dir():
        cwd, home = Path.cwd().resolve(), Path.home().resolve()
        real = out.resolve()
        if real == Path(real.anchor) or real == home or real == cwd or real in cwd.parents:
            raise OutputError(given, "is the current, home or root folder (or holds it); refusing to replace it")
    why = not_written_by_calib(out)
    if why:
        raise OutputError(given, why)
    if not force:
        raise OutputExistsError(given)


def _default_mode(path: Path) -> None:
    """Give a temporary (mode 0700 / 0600) output the permissions a plain mkdir/open would have."""
    umask = os.umask(0)
    os.umask(umask)
    path.chmod((0o777 if path.is_dir() else 0o666) & ~umask)


def write_folder(out: str | Path, write: Callable[[Path], None], force: bool = False) -> Path:
    """Create folder ``out`` by calling ``write(tmp)`` on a temporary sibling, then renaming it.

    Nothing appears at ``out`` unless ``write`` returns normally (errors, Ctrl-C and SIGTERM
    included); :data:`MANIFEST` is added, listing what ``write`` wrote. An existing ``out`` is
    replaced only with ``force``, and is put back if the final renames fail. Never replaced, even
    with ``force``: a symbolic link, a regular file, the root, home or current folder or a folder
    holding the current folder, a folder calib did not write (see :func:`not_written_by_calib`).

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False.
        OutputError: ``out`` must not be replaced (see above).
        CalibError: the parent folder cannot be written.
    """
    given = Path(out)
    out = _absolute(out)
    check_replaceable(given, force, folder=True)
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    except OSError as e:
        raise CalibError(f"cannot write to {parent}: {e}") from e
    old: Path | None = None
    try:
        write(tmp)
        files = sorted(p.relative_to(tmp).as_posix() for p in tmp.rglob("*") if p.is_file())
        manifest = {"written_by": _version(), "files": files}
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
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

    ``write`` should mark what it writes (:func:`npz_mark`, :data:`CSV_MARK`) so that a later
    ``force`` may replace it: an existing file calib did not write is never replaced.

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False.
        OutputError: ``out`` is a folder, a symbolic link or a file calib did not write.
        CalibError: the folder of ``out`` does not exist or cannot be written.
    """
    given = Path(out)
    out = _absolute(out)
    check_replaceable(given, force, folder=False)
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
