"""``calib verify``'s files: the check campaign read as ``calib identify`` read the calibration's data,
and the folder it writes (``verify.json``, ``verify.csv``, ``verify.svg``), atomically, with its
manifest (:func:`calib._util.output.write_folder`)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from .._util.output import csv_mark_line, write_folder
from ..data.npz import load_measurements
from ..identification.checked import check_against_calibration
from .plot import verification_svg

#: The files of a verification folder.
FILES = ("verify.json", "verify.csv", "verify.svg")


def read_check(calibration, path, units: str | None = None, angles: str | None = None, reading: dict | None = None):
    """The check campaign ``path`` read as ``calib identify`` read the calibration's data (``result.json``'s
    ``data_options``) unless ``units``, ``angles`` or other ``reading`` options say otherwise, with
    identify's checks of the joints, units and scale.

    Raises:
        InputFileError: the file is missing or invalid.
        DataError: the data do not fit the calibrated robot, look like degrees or millimetres, or spread
            over another scale than the calibration's model.
    """
    r = calibration.result
    nominal = calibration.nominal()
    options = dict(r.data_options)
    options.update({k: v for k, v in {"units": units, "angles": angles, **(reading or {})}.items() if v is not None})
    meas = load_measurements(path, robot=nominal, **options)
    if meas.kind != "fixed-point":
        check_against_calibration(nominal, meas, r, path)
    return meas


def write_verification(out, v, source: str, force: bool = False) -> Path:
    """Write the folder ``out``: ``verify.json`` (:meth:`Verification.to_dict`, m and rad), ``verify.csv``
    (per check pose: its session, the error after the instrument fit [m], for pose data the rotation
    error [rad], and what it was outside of) and ``verify.svg`` (:func:`calib.verification.plot.verification_svg`).

    Raises:
        OutputExistsError, OutputError: see :func:`calib._util.output.write_folder`.
    """
    def write(tmp: Path) -> None:
        d = {**v.to_dict(), "calibration": source}
        (tmp / "verify.json").write_text(json.dumps(d, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        body = _table(v)
        (tmp / "verify.csv").write_text(csv_mark_line(body, kind="verification") + body, encoding="utf-8")
        title = f"calib verify: {v.verdict} ({v.n_poses} check poses of {Path(source).name})"
        (tmp / "verify.svg").write_text(verification_svg(v, title), encoding="utf-8")

    return write_folder(out, write, force=force, kind="verification")


def _table(v) -> str:
    """The per-pose CSV body (header and one row per check pose)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    rot = v.rotation_errors is not None
    w.writerow(["pose", "session", "error_m"] + (["rotation_error_rad"] if rot else []) + ["outside"])
    names = [s["name"] for s in v.sessions]
    outside: dict[int, list[str]] = {}
    for o in v.outside:
        outside.setdefault(o["pose"], []).append(o.get("joint", "payload"))
    for i, e in enumerate(v.errors):
        session = "" if v.session_of is None or names[v.session_of[i]] is None else names[v.session_of[i]]
        w.writerow([i, session, repr(float(e))] + ([repr(float(v.rotation_errors[i]))] if rot else [])
                   + [" ".join(outside.get(i, []))])
    return buf.getvalue()
