"""Measurement campaign files (``.npz``; CSV through :mod:`calib.data.csvread`): joint values and what the
instrument measured at each of them.

File format (``.npz``, loaded with ``allow_pickle=False``):

- ``q``: N x n float, joint values in rad (revolute, continuous) or m (prismatic);
- ``joint_names``: n strings, URDF joint names of the columns of ``q``;
- ``position``: N x 3 float, the measured point in the instrument frame [m], or N x K x 3 for K
  markers on the tool (a marker not seen at a pose is a row of NaN: masked, not fatal); and/or
- ``pose``: N x 4 x 4 float, the measured tool frame in the instrument frame (homogeneous, m); or
- ``point_id``: N integers, for fixed-point data (no instrument: a ball on the tool put into sockets):
  configurations that put the measured point at the same unknown fixed point share an id (at least 2
  per id); optionally ``distances``, K x 3 rows ``id_a, id_b, metres``, known distances between fixed
  points (they set the scale, which such data cannot determine otherwise).
- ``session`` (optional, with ``position`` or ``pose``): N integers or strings, the measurement
  session of every pose; each session has its own instrument <- base transform (the instrument was
  re-stationed) and, on request, its own tool offset (docs/error-model.md, "Sessions"). At least
  :data:`MIN_SESSION_POSES` poses per session.
- ``day`` (optional, with ``position`` or ``pose``): N integers or strings (or numpy dates), the day
  every pose was measured on within one instrument frame: the model choice then leaves each day out
  (docs/verify.md). Any number of poses a day.
- ``payload`` (optional): N x 4, the payload on the tool link at every pose: mass [kg] and centre of
  mass x, y, z [m] in the tool link's frame (for the joints' compliance, :mod:`calib.model.jointterms`).

With ``pose`` (and no ``position``), the position measured is the pose's translation.
CSV files are read by :mod:`calib.data.csvread` (``load_measurements`` dispatches on the suffix). The
campaign itself, :class:`Measurements`, is :mod:`calib.data.measurements`'s (re-exported here).

Simulated campaigns (``calib simulate``) also store their known truth under ``true_*`` keys.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from .._util.output import npz_mark, write_file
from ..exceptions import ArgumentError, DataError, InputFileError
from .corners import CornerObservations
from .measurements import (
    PER_POSE_EXTRAS,
    Measurements,
)

#: The prefix of a simulation's truth arrays (``true_*``), kept as extras.
_TRUTH_PREFIX = "true_"
#: Keys a measurement file may contain besides the required ones, each a :class:`Measurements` field of
#: the same name (the order they are written in).
OPTIONAL_ARRAYS = ("position", "pose", "point_id", "distances", "session", "payload", "day")


def _not_npz(head: bytes) -> str:
    """What a file that is not a zip archive is, from its first bytes (for the error message)."""
    if not head:
        return "is empty, not an npz file"
    if head.startswith(b"\x93NUMPY"):
        return "is a single .npy array, not an npz archive (write campaigns with numpy.savez)"
    try:
        text = head.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = None
    if text is not None and all(c.isprintable() or c in "\r\n\t" for c in text):
        if "," in text or ";" in text or "\t" in text:
            return "is not an npz file (a zip archive): it looks like CSV text; name it .csv"
        return "is not an npz file (a zip archive): it is text"
    return "is not an npz file: no zip archive header (an .npz is what numpy.savez writes)"


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file, read with ``allow_pickle=False``.

    Refused unread: not a regular file, more than :data:`calib._util.files.MAX_DATA_BYTES` on disk or
    :data:`calib._util.files.MAX_NPZ_BYTES` once uncompressed, not a zip archive (the message says
    what it looks like instead: CSV text, a single ``.npy``...).

    Raises:
        InputFileError: missing, unreadable, not an npz, too large, or holding pickled/object arrays.
    """
    from .._util import files as inputs

    path = inputs.regular_file(path, inputs.MAX_DATA_BYTES)
    try:
        with open(path, "rb") as f:
            head = f.read(512)
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from e
    if not head.startswith(b"PK"):
        raise InputFileError(path, _not_npz(head))
    try:
        with zipfile.ZipFile(path) as z:
            size = sum(i.file_size for i in z.infolist())
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise InputFileError(path, f"not a readable npz file: {e}") from e
    if size > inputs.MAX_NPZ_BYTES:
        raise InputFileError(path, f"holds {size / 2**30:.1f} GiB once uncompressed; refused "
                             f"(limit {inputs.MAX_NPZ_BYTES / 2**30:.3g} GiB)")
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except ValueError as e:
        if "pickle" in str(e).lower():
            raise InputFileError(path, "contains pickled or object arrays; refused (allow_pickle=False)") from e
        raise InputFileError(path, f"not a valid npz file: {e}") from e
    except (OSError, zipfile.BadZipFile, EOFError) as e:
        raise InputFileError(path, f"not a readable npz file: {e}") from e


def load_measurements(path: str | Path, **csv_options) -> Measurements:
    """Load a campaign from an ``.npz`` file (see the module docstring for the keys), or from a
    ``.csv`` file (:func:`calib.data.csvread.load_csv`, which takes ``csv_options``).

    An ``.npz`` is in m and rad by its contract: ``units="mm"`` or ``angles="deg"`` for one is
    refused rather than silently ignored.

    Raises:
        InputFileError: missing, unreadable, not an npz, or holding pickled/object arrays.
        DataError: keys missing or arrays inconsistent, or CSV-only options for an npz.
    """
    path = Path(path)
    if path.suffix.lower() == ".csv":
        from .csvread import load_csv

        return load_csv(path, **csv_options)
    if (csv_options.get("units", "m") != "m" or csv_options.get("angles", "rad") != "rad"
            or csv_options.get("joint_angles") not in (None, "rad")):
        raise DataError(f"{path}: --units mm / --angles deg apply to CSV files; an .npz is in m and rad "
                        "(convert the arrays, or write a .csv)")
    given = [k for k in ("delimiter", "decimal", "columns", "euler") if csv_options.get(k)]
    if given:
        raise DataError(f"{path}: {', '.join('--' + k for k in given)} apply to CSV files, not to an .npz")
    arrays = read_npz(path)
    for key in ("q", "joint_names"):
        if key not in arrays:
            raise DataError(f"{path}: missing array {key!r} (has: {', '.join(sorted(arrays)) or 'nothing'})")
    names = arrays["joint_names"]
    if names.dtype.kind not in "US" or names.ndim != 1:
        raise DataError(f"{path}: joint_names must be a 1-D array of strings")
    for key in ("q", "position", "pose", "point_id", "distances", "payload"):
        if key in arrays and arrays[key].dtype.kind not in "fiu":
            raise DataError(f"{path}: {key} must be numeric, got dtype {arrays[key].dtype}")
    if arrays["q"].ndim == 2 and arrays["q"].shape[0] == 0:
        raise DataError(f"{path}: holds no poses (q is 0 x {arrays['q'].shape[1]}); a campaign needs measured poses")
    kept = ("noise", "seed", *PER_POSE_EXTRAS)
    extras = {k: v for k, v in arrays.items() if k.startswith(_TRUTH_PREFIX) or k in kept}
    try:
        corners = CornerObservations.from_arrays(arrays) if "corners" in arrays else None
        return Measurements(
            q=arrays["q"],
            joint_names=tuple(str(n) for n in names),
            extras=extras,
            corners=corners,
            **{k: arrays.get(k) for k in OPTIONAL_ARRAYS},
        )
    except DataError as e:
        raise DataError(f"{path}: {e}") from e


def save_measurements(path: str | Path, meas: Measurements, force: bool = False) -> None:
    """Write a campaign, atomically: CSV when ``path`` ends in ``.csv`` (the format
    :func:`calib.data.csvread.load_csv` reads; first line ``# written by calib ...``; m and rad,
    17 significant digits; without the simulation's ``true_*`` arrays), else ``.npz`` (no pickled
    arrays, every array of ``meas`` with its extras).

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is False.
        OutputError: ``path`` exists and calib did not write it (never replaced).
        ArgumentError: ``meas`` is not a :class:`Measurements` (the path comes first).
    """
    if not isinstance(meas, Measurements) or not isinstance(path, (str, Path)):
        swapped = isinstance(path, Measurements)
        raise ArgumentError("save_measurements(path, meas): " + (
            "the path comes first, then the campaign" if swapped else
            f"pass a file name (.npz or .csv) and a calib.Measurements, got {type(path).__name__}, "
            f"{type(meas).__name__}"))
    if Path(path).suffix.lower() == ".csv":
        if meas.point_id is not None or meas.corners is not None:
            raise DataError(f"{path}: fixed-point and camera data are written as .npz")
        from .csvwrite import csv_text

        text = csv_text(meas)
        write_file(path, lambda tmp: tmp.write_text(text, encoding="utf-8"), force=force, kind="campaign")
        return
    arrays: dict[str, np.ndarray] = {"q": meas.q, "joint_names": np.array(meas.joint_names, dtype=str)}
    arrays.update({k: getattr(meas, k) for k in OPTIONAL_ARRAYS if getattr(meas, k) is not None})
    if meas.corners is not None:
        arrays.update(meas.corners.to_arrays())
    arrays.update(meas.extras)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays, **npz_mark(arrays, kind="campaign"))

    write_file(path, write, force=force, kind="campaign")
