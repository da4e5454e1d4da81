"""Writing results without ever leaving a half-written output (folder or file), and never
replacing anything calib did not write.

Both writers call ``write(tmp)`` on a temporary sibling of the output and rename it into place
only when ``write`` returns normally; an exception, Ctrl-C (``KeyboardInterrupt``) or SIGTERM
(the command line turns it into :class:`Terminated`) inside ``write`` removes the temporary and
leaves any existing output untouched.

What calib wrote is recognised, so that ``--force`` replaces only that, and only by an output of
the same kind (:data:`KINDS`: a report never replaces a calibration, a campaign never a plan):

- a folder holds :data:`MANIFEST` (``calib-manifest.json``: its kind and every file calib wrote into
  it with ``sha256:<digest>`` of its bytes); a folder without it, holding anything the manifest does
  not list, or a listed file whose bytes no longer have their digest (a ``calibrated.urdf`` the user
  added meshes to, a campaign saved over the demo's) is never replaced;
- an ``.npz`` holds the array :data:`NPZ_MARK` (``calib_written_by``), a CSV or YAML file starts
  with the line :data:`CSV_MARK` (``# written by calib ...``), a URDF with :data:`XML_MARK` (the XML
  declaration, then the comment ``<!-- written by calib ... -->``), a PNG a ``tEXt`` chunk
  :data:`PNG_KEY` (:func:`png_mark`); every mark holds ``kind=<kind>`` and ``sha256:<digest>`` of
  the file's other content (:func:`npz_digest`, :func:`text_digest`, :func:`sign_text`), so a copy of
  a calib file that the user changed (new arrays, edited rows) no longer carries a mark that holds:
  it is the user's, never replaced;
- an empty folder or an empty file (nothing to lose) may be replaced too.

Outputs of a calib that wrote no kind or no digests (before 0.2) are refused: remove them yourself.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import struct
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Iterable
from pathlib import Path

from ..exceptions import CalibError, OutputError, OutputExistsError

#: File calib writes into every output folder: ``{"written_by": "calib <version>", "files": [...]}``.
MANIFEST = "calib-manifest.json"
#: Array calib writes into every ``.npz`` output (a string: ``calib <version>``).
NPZ_MARK = "calib_written_by"
#: First line of every CSV output calib writes (and of the YAML files of ``calib export``).
CSV_MARK = "# written by calib"
#: Start of every XML output calib writes as a single file (``calib export --format urdf``).
XML_MARK = '<?xml version="1.0"?>\n<!-- written by calib'
#: Keyword of the ``tEXt`` chunk that marks a PNG calib writes as a single file (``calib plan --map``).
PNG_KEY = b"calib"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: The kinds of output, as a message names them: ``--force`` replaces an output only by one of its kind.
KINDS = {
    "calibration": "a calibration (calib identify)",
    "fleet": "a fleet's calibrations (calib identify --data FOLDER)",
    "report": "a report (calib report)",
    "demo": "a demo folder (calib demo)",
    "campaign": "a campaign (calib simulate, calib sockets)",
    "plan": "a plan (calib plan)",
    "map": "a plan's map (calib plan --map)",
    "commands": "compensated commands (calib compensate)",
    "targets": "targets (calib demo)",
    "ur-kinematics": "a UR kinematics file (calib export)",
    "joint-origins": "a joint-origins file (calib export)",
    "urdf": "an exported URDF (calib export)",
    "static-transform": "a static-transform launch file (calib export)",
    "verification": "a verification (calib verify)",
    "images": "a rendered camera campaign (calib simulate --camera)",
}


class Terminated(BaseException):
    """SIGTERM received (raised by the command line's handler, cleaned up like Ctrl-C)."""


def _version() -> str:
    from .. import __version__

    return f"calib {__version__}"


def npz_digest(arrays: dict) -> str:
    """SHA-256 (hex) of the arrays of an ``.npz`` other than :data:`NPZ_MARK`: every key in sorted
    order with its dtype, shape and C-order bytes, as ``numpy.load`` gives them back."""
    import numpy as np

    h = hashlib.sha256()
    for k in sorted(arrays):
        if k == NPZ_MARK:
            continue
        a = np.ascontiguousarray(np.asanyarray(arrays[k]))
        h.update(f"{k}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def text_digest(text: str) -> str:
    """SHA-256 (hex) of the lines of a CSV output after its mark line (UTF-8)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _kind(kind: str) -> str:
    """``kind=<kind>``, the mark's word for the kind of output.

    Raises:
        ValueError: not one of :data:`KINDS`.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown kind of output {kind!r}")
    return f"kind={kind}"


def npz_mark(arrays: dict | None = None, *, kind: str) -> dict[str, object]:
    """The array to add to an ``.npz`` output of ``arrays`` (of ``kind``, :data:`KINDS`) so that calib
    recognises it as its own: ``calib <version> kind=<kind> sha256:<npz_digest(arrays)>``; it holds
    only while the other arrays are exactly these."""
    import numpy as np

    return {NPZ_MARK: np.array(f"{_version()} {_kind(kind)} sha256:{npz_digest(arrays or {})}")}


def csv_mark_line(body: str, *, kind: str = "campaign") -> str:
    """The first line of a CSV output whose other lines are ``body``: :data:`CSV_MARK`, the version,
    the kind and ``sha256:<text_digest(body)>`` (with its newline)."""
    return f"{CSV_MARK} ({_version()}) {_kind(kind)} sha256:{text_digest(body)}\n"


def png_mark(png: bytes, *, kind: str = "map") -> bytes:
    """``png`` with a ``tEXt`` chunk :data:`PNG_KEY` after its header: the version, the kind and
    ``sha256:`` of the PNG without that chunk (what :func:`not_written_by_calib` checks).

    Raises:
        ValueError: ``png`` is not a PNG.
    """
    if not png.startswith(PNG_SIGNATURE) or png[12:16] != b"IHDR":
        raise ValueError("not a PNG")
    end = 8 + 12 + struct.unpack(">I", png[8:12])[0]  # after the IHDR chunk
    text = PNG_KEY + b"\0" + f"{_version()} {_kind(kind)} sha256:{hashlib.sha256(png).hexdigest()}".encode()
    chunk = struct.pack(">I", len(text)) + b"tEXt" + text + struct.pack(">I", zlib.crc32(b"tEXt" + text))
    return png[:end] + chunk + png[end:]


def _png_mark(data: bytes) -> tuple[str, bytes] | None:
    """The text of a PNG's :data:`PNG_KEY` chunk and the PNG without it, or None."""
    at, found, rest = 8, None, []
    while at + 12 <= len(data):
        n = struct.unpack(">I", data[at : at + 4])[0]
        kind, body = data[at + 4 : at + 8], data[at + 8 : at + 8 + n]
        if kind == b"tEXt" and body.startswith(PNG_KEY + b"\0") and found is None:
            found = body[len(PNG_KEY) + 1 :].decode("latin-1")
        else:
            rest.append(data[at : at + 12 + n])
        at += 12 + n
    if found is None or at != len(data):
        return None
    return found, data[:8] + b"".join(rest)


def _mark_lines(text: str) -> int:
    """How many first lines of ``text`` are its mark: 1 after :data:`CSV_MARK`, 2 after
    :data:`XML_MARK` (the declaration and the comment), 0 for text calib did not mark."""
    return 2 if text.startswith(XML_MARK) else 1 if text.startswith(CSV_MARK) else 0


def sign_text(text: str, *, kind: str) -> str:
    """``text`` (starting with :data:`CSV_MARK` or :data:`XML_MARK`) with ``kind=<kind>`` and
    ``sha256:<digest>`` of the lines after its mark put into the mark: at the end of a CSV/YAML mark
    line, before the ``-->`` of an XML mark's comment (which must end its line).

    Raises:
        ValueError: ``text`` does not start with a mark, or its XML comment does not end its line.
    """
    k = _mark_lines(text)
    lines = text.split("\n")
    if k == 0 or len(lines) <= k:
        raise ValueError("text without calib's mark")
    body = "\n".join(lines[k:])
    sig = f"{_kind(kind)} sha256:{text_digest(body)}"
    if k == 1:
        lines[0] = f"{lines[0]} {sig}"
    else:
        if not lines[1].endswith("-->"):
            raise ValueError("the XML mark's comment must end its line")
        lines[1] = f"{lines[1][:-3].rstrip()} {sig} -->"
    return "\n".join(lines)


def _digest_holds(mark: str, digest: str) -> bool:
    """``mark`` states ``sha256:<digest>``."""
    _, sep, rest = mark.rpartition(" sha256:")
    return bool(sep) and rest.split()[:1] == [digest]


def _mark_kind(mark: str) -> str | None:
    """The kind (:data:`KINDS`) a mark states, or None (a mark of a calib before 0.2)."""
    m = re.search(r"(?:^|\s)kind=(\S+)", mark)
    return m.group(1) if m else None


def _text_mark(out: Path) -> str | None:
    """The mark of ``out`` (starting with a calib mark) when its digest is that of the rest of the
    file, else None."""
    try:
        text = out.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        return None
    k = _mark_lines(text)
    lines = text.split("\n")
    if k == 0 or len(lines) <= k:
        return None
    mark = " ".join(lines[:k])
    if mark.endswith("-->"):
        mark = mark[:-3]
    return mark if _digest_holds(mark, text_digest("\n".join(lines[k:]))) else None


def _npz_mark(out: Path) -> str | None:
    """The :data:`NPZ_MARK` of the npz ``out`` when its digest is that of its other arrays, else None."""
    import numpy as np

    from .files import MAX_NPZ_BYTES

    with zipfile.ZipFile(out) as z:
        if f"{NPZ_MARK}.npy" not in z.namelist() or sum(i.file_size for i in z.infolist()) > MAX_NPZ_BYTES:
            return None
    with np.load(out, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    mark = arrays.get(NPZ_MARK)
    if mark is None or mark.dtype.kind != "U" or mark.ndim != 0 or not _digest_holds(str(mark), npz_digest(arrays)):
        return None
    return str(mark)


def file_digest(path: Path) -> str:
    """``sha256:<hex>`` of the bytes of ``path`` (read in blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return f"sha256:{h.hexdigest()}"


def _manifest(folder: Path) -> tuple[str | None, dict[str, str] | None] | None:
    """The kind and the files (name -> ``sha256:<hex>``) the manifest of ``folder`` lists; None when
    it has no valid calib manifest; ``(None, None)`` for a manifest of a calib before 0.2 (names
    only, no kind)."""
    try:
        d = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(d, dict) or not str(d.get("written_by", "")).startswith("calib"):
        return None
    files = d.get("files")
    if isinstance(files, list) and all(isinstance(f, str) for f in files):
        return None, None
    if not isinstance(files, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in files.items()):
        return None
    kind = d.get("kind")
    return (kind if isinstance(kind, str) else None), files


def _refuse(why: str) -> str:
    return f"{why}; refusing to replace it, whatever --force"


def _other_kind(found: str | None, kind: str) -> str | None:
    """Why an output of kind ``found`` must not be replaced by one of ``kind``, or None."""
    if found is None:
        return _refuse("was written by an older calib, whose mark names no kind of output; remove it yourself")
    if found != kind:
        return _refuse(f"is {KINDS.get(found, found)}, not {KINDS[kind]}")
    return None


def _folder_not_calibs(out: Path, kind: str) -> str | None:
    """:func:`not_written_by_calib` of an existing, non-empty folder."""
    m = _manifest(out)
    if m is None:  # refused before listing what may be a large folder
        return _refuse(f"was not written by calib (no {MANIFEST} in it)")
    found, listed = m
    if listed is None:
        return _refuse(f"was written by an older calib, whose {MANIFEST} holds no digests; remove it yourself")
    foreign, changed = [], []
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out).as_posix()
        if rel == MANIFEST:
            continue
        if p.is_symlink() or not p.is_dir():
            if rel not in listed:
                foreign.append(rel)
            elif not p.is_file() or file_digest(p) != listed[rel]:
                changed.append(rel)
        elif next(p.iterdir(), None) is None:
            foreign.append(rel + "/")
        if len(foreign) > len(listed) + 10:
            break
    if foreign:
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        return _refuse(f"holds {foreign[0]}{more}, which calib did not write")
    if changed:
        more = f" (and {len(changed) - 1} more)" if len(changed) > 1 else ""
        return _refuse(f"holds {changed[0]}{more}, changed since calib wrote it (its digest in {MANIFEST} no "
                       "longer holds)")
    return _other_kind(found, kind)


def not_written_by_calib(out: Path, kind: str) -> str | None:
    """Why the existing ``out`` must not be replaced by an output of ``kind`` (:data:`KINDS`), or None
    when it may be.

    A folder may be replaced when empty, or when every entry in it is listed by its manifest with
    the digest of its bytes and the manifest's kind is ``kind``; a file when empty, or an ``.npz``
    holding :data:`NPZ_MARK`, a text file starting with :data:`CSV_MARK` or :data:`XML_MARK`, a PNG
    with a :data:`PNG_KEY` chunk, each mark's digest matching the rest of the file (a copy the user
    changed is the user's) and its kind ``kind``.
    """
    _kind(kind)
    if out.is_dir():
        if next(out.iterdir(), None) is None:
            return None
        return _folder_not_calibs(out, kind)
    if not out.is_file():
        return "is not a regular file or folder; refusing to replace it"
    changed = _refuse("its calib mark does not match its content (changed since calib wrote it, or written by an "
                      "older calib)")
    try:
        if out.stat().st_size == 0:
            return None
        with open(out, "rb") as f:
            head = f.read(len(XML_MARK))
        if head.startswith(CSV_MARK.encode()) or head == XML_MARK.encode():
            mark = _text_mark(out)
            return changed if mark is None else _other_kind(_mark_kind(mark), kind)
        if head.startswith(PNG_SIGNATURE):
            from .files import MAX_DATA_BYTES

            if out.stat().st_size <= MAX_DATA_BYTES:
                found = _png_mark(out.read_bytes())
                if found is not None:
                    mark, rest = found
                    if not _digest_holds(mark, hashlib.sha256(rest).hexdigest()):
                        return changed
                    return _other_kind(_mark_kind(mark), kind)
        if zipfile.is_zipfile(out):
            with zipfile.ZipFile(out) as z:
                marked = f"{NPZ_MARK}.npy" in z.namelist()
            if marked:
                mark = _npz_mark(out)
                return changed if mark is None else _other_kind(_mark_kind(mark), kind)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, struct.error):
        pass
    return "was not written by calib; refusing to replace it, whatever --force"


def _absolute(out: str | Path) -> Path:
    """Absolute, normalised path of ``out`` without following a symbolic link at ``out`` itself."""
    return Path(os.path.abspath(out))


def check_replaceable(out: str | Path, force: bool, folder: bool, *, kind: str) -> None:
    """Refuse outputs that must not be created or replaced by an output of ``kind`` (:data:`KINDS`;
    see :func:`write_folder`).

    Raises:
        OutputError: a symbolic link, a file where a folder is written or the reverse, the
            current, home or root folder, an existing output calib did not write (or that changed
            since), or an output of another kind.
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
    why = not_written_by_calib(out, kind)
    if why:
        raise OutputError(given, why)
    if not force:
        raise OutputExistsError(given)


def _default_mode(path: Path) -> None:
    """Give a temporary (mode 0700 / 0600) output the permissions a plain mkdir/open would have."""
    umask = os.umask(0)
    os.umask(umask)
    path.chmod((0o777 if path.is_dir() else 0o666) & ~umask)


def write_folder(out: str | Path, write: Callable[[Path], None], force: bool = False, *, kind: str) -> Path:
    """Create folder ``out`` (an output of ``kind``, :data:`KINDS`) by calling ``write(tmp)`` on a
    temporary sibling, then renaming it.

    Nothing appears at ``out`` unless ``write`` returns normally (errors, Ctrl-C and SIGTERM
    included); :data:`MANIFEST` is added, holding ``kind`` and every file ``write`` wrote with the
    digest of its bytes (:func:`file_digest`). An existing ``out`` (of the same kind) is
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
    check_replaceable(given, force, folder=True, kind=kind)
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    except OSError as e:
        raise CalibError(f"cannot write to {parent}: {e}") from e
    old: Path | None = None
    try:
        write(tmp)
        files = {p.relative_to(tmp).as_posix(): file_digest(p) for p in sorted(tmp.rglob("*")) if p.is_file()}
        manifest = {"written_by": _version(), "kind": kind, "files": files}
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


def write_file(out: str | Path, write: Callable[[Path], None], force: bool = False, *, kind: str) -> Path:
    """Create file ``out`` (an output of ``kind``, :data:`KINDS`) by writing a temporary sibling and
    renaming it (see :func:`write_folder`).

    ``write`` should mark what it writes with ``kind`` (:func:`npz_mark`, :func:`sign_text`,
    :func:`png_mark`) so that a later ``force`` may replace it: an existing file calib did not write,
    or of another kind, is never replaced.

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False.
        OutputError: ``out`` is a folder, a symbolic link or a file calib did not write.
        CalibError: the folder of ``out`` does not exist or cannot be written.
    """
    given = Path(out)
    out = _absolute(out)
    check_replaceable(given, force, folder=False, kind=kind)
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


def check_output_path(
    out: str | Path, inputs: Iterable[str | Path | None], force: bool = False, *, folder: bool = False, kind: str
) -> None:
    """Refuse, before any work, an output that must not be written: one that exists (without
    ``force``), that calib did not write (whatever ``force``, :func:`check_replaceable`),
    that is one of the inputs, a folder holding one or a path inside an input folder (a
    calibration folder), or whose folder cannot be created.

    Args:
        out: the output path.
        inputs: every file or folder the command reads (None entries are skipped): the data, the
            URDF (also the one ``--robot`` names), the calibration folder and the nominal URDF
            its ``result.json`` points to.
        force: replace an existing output calib wrote.
        folder: ``out`` is a folder (identify, report) rather than a file (simulate, compensate).
        kind: the kind of output (:data:`KINDS`): an existing output of another kind is refused.

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False.
        OutputError: naming the input that would be lost, or why ``out`` must not be replaced.
    """
    path = Path(out)
    real_out = Path(os.path.realpath(path))
    for p in inputs:
        if p is None:
            continue
        real_in = Path(os.path.realpath(p))
        if real_in == real_out or real_out in real_in.parents:
            raise OutputError(out, f"holds the input {p}; choose another output")
        if real_in.is_dir() and real_in in real_out.parents:
            raise OutputError(out, f"is inside the input folder {p}; choose another output")
    check_replaceable(path, force, folder=folder, kind=kind)
    parent = Path(os.path.abspath(path)).parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(out, f"cannot be written: {parent} is not a writable folder")
