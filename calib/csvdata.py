"""Measurement campaigns from CSV files with a header row.

Columns (any order; names are case-sensitive):

- joints: one column per joint, named as in the URDF (every column not listed below is a joint);
- the measured point: ``x, y, z``, or ``x1, y1, z1, x2, y2, z2, ...`` for several markers on the
  tool (an empty or NaN cell marks a marker not seen at that pose);
- optionally the measured frame's orientation (pose data; one frame, suffix ``1`` allowed):
  ``qx, qy, qz, qw`` (unit quaternion, scalar last), ``rx, ry, rz`` (rotation vector, R =
  exp3(r)), or ``phix, phiy, phiz`` (roll, pitch, yaw: R = Rz(phiz) Ry(phiy) Rx(phix), as
  ``pinocchio.rpy.rpyToMatrix``).

Units: ``units`` (``"m"`` or ``"mm"``) applies to the point columns and to prismatic joints;
``angles`` (``"rad"`` or ``"deg"``) to the orientation angles and to revolute/continuous joints
(converting joints needs the robot, to know their types).

The file is UTF-8, with or without the byte-order mark spreadsheet programs write; lines that
start with ``#`` (such as the ``# written by calib`` line of :func:`csv_text`) and blank lines
are skipped. Errors name the file line and column (1-based) as an editor or a spreadsheet shows
them, and the poses keep their line numbers (:attr:`calib.Measurements.lines`).
"""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import DataError, InputFileError
from .measurements import Measurements, spreadsheet_column

_POINT = re.compile(r"^([xyz])(\d*)$")
_ORIENTATION = {
    "quaternion": ("qx", "qy", "qz", "qw"),
    "rotvec": ("rx", "ry", "rz"),
    "rpy": ("phix", "phiy", "phiz"),
}


def _orientation_columns(header: list[str]) -> tuple[str, list[str]] | None:
    found = []
    for kind, cols in _ORIENTATION.items():
        for suffix in ("", "1"):
            names = [c + suffix for c in cols]
            if all(n in header for n in names):
                found.append((kind, names))
    if len(found) > 1:
        raise DataError(f"several orientation column sets: {', '.join(','.join(f[1]) for f in found)}")
    return found[0] if found else None


def _cell(line: int, col: int, header: list[str]) -> str:
    return f"line {line}, column {col + 1} ({spreadsheet_column(col + 1)}, {header[col]!r})"


def load_csv(path: str | Path, *, units: str = "m", angles: str = "rad", robot=None) -> Measurements:
    """Load a campaign from a CSV file (format: module docstring).

    Args:
        path: the file (a regular file of at most :data:`calib.inputs.MAX_DATA_BYTES`).
        units: ``"m"`` or ``"mm"`` (point columns, prismatic joints).
        angles: ``"rad"`` or ``"deg"`` (orientation angles, revolute and continuous joints).
        robot: the robot, needed only to convert joint values (``units="mm"`` or ``angles="deg"``).

    Raises:
        InputFileError: missing, unreadable, not a regular file, too large, not UTF-8.
        DataError: no header, no point columns, non-numeric cells, unknown units (with file line
            and column).
    """
    from .inputs import MAX_DATA_BYTES, read_text

    path = Path(path)
    if units not in ("m", "mm"):
        raise DataError(f"units must be 'm' or 'mm', got {units!r}")
    if angles not in ("rad", "deg"):
        raise DataError(f"angles must be 'rad' or 'deg', got {angles!r}")
    text = read_text(path, MAX_DATA_BYTES)
    rows, lines = [], []
    try:
        reader = csv.reader(io.StringIO(text, newline=""))
        for r in reader:
            if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#"):
                rows.append(r)
                lines.append(reader.line_num)
    except csv.Error as e:
        raise InputFileError(path, f"not a readable CSV file: {e}") from e
    if len(rows) < 2:
        raise DataError(f"{path}: needs a header row and at least one data row")
    header = [c.strip() for c in rows[0]]
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise DataError(f"{path}: repeated column names in the header (line {lines[0]}): {', '.join(dup)}")
    values = np.empty((len(rows) - 1, len(header)))
    for i, (r, line) in enumerate(zip(rows[1:], lines[1:], strict=True)):
        if len(r) != len(header):
            raise DataError(f"{path}: line {line} has {len(r)} cells, the header (line {lines[0]}) {len(header)}")
        for c, cell in enumerate(r):
            try:
                values[i, c] = float(cell) if cell.strip() else np.nan
            except ValueError:
                raise DataError(f"{path}: {_cell(line, c, header)}: {cell.strip()!r} is not a number; "
                                "the first row must be the header") from None
    data_lines = tuple(lines[1:])
    col = {n: i for i, n in enumerate(header)}

    markers: dict[str, dict[str, int]] = {}
    for n in header:
        m = _POINT.match(n)
        if m:
            markers.setdefault(m.group(2), {})[m.group(1)] = col[n]
    if not markers:
        raise DataError(f"{path}: no point columns (x, y, z or x1, y1, z1, ...); header: {', '.join(header)}")
    if "" in markers and len(markers) > 1:
        raise DataError(f"{path}: use either x, y, z or numbered x1, y1, z1, ..., not both")
    for suffix, axes in markers.items():
        if set(axes) != {"x", "y", "z"}:
            raise DataError(f"{path}: marker {suffix or 1} needs x{suffix}, y{suffix}, z{suffix}; "
                            f"header: {', '.join(header)}")
    keys = sorted(markers, key=lambda s: int(s) if s else 1)
    scale = 1e-3 if units == "mm" else 1.0
    pts = np.stack([values[:, [markers[k][a] for a in "xyz"]] for k in keys], axis=1) * scale

    orient = _orientation_columns(header)
    used = {i for k in keys for i in markers[k].values()}
    pose = None
    if orient is not None:
        kind, names = orient
        used |= {col[n] for n in names}
        o = values[:, [col[n] for n in names]]
        if not np.all(np.isfinite(o)):
            i, c = np.argwhere(~np.isfinite(o))[0]
            raise DataError(f"{path}: {_cell(data_lines[i], col[names[c]], header)}: orientation cell is empty "
                            "or not finite")
        if len(keys) > 1:
            raise DataError(f"{path}: orientation columns with several markers are not supported")
        if not np.all(np.isfinite(pts[:, 0])):
            i = int(np.argwhere(~np.isfinite(pts[:, 0]))[0][0])
            raise DataError(f"{path}: line {data_lines[i]}: the position of a pose is empty or not finite")
        if kind != "quaternion" and angles == "deg":
            o = np.deg2rad(o)
        pose = np.tile(np.eye(4), (len(values), 1, 1))
        for i, v in enumerate(o):
            if kind == "quaternion":
                qn = np.linalg.norm(v)
                if not 0.9 < qn < 1.1:
                    raise DataError(f"{path}: line {data_lines[i]}: quaternion norm {qn:.3g} is not 1")
                R = pin.Quaternion(v[3], v[0], v[1], v[2]).normalized().toRotationMatrix()
            elif kind == "rotvec":
                R = pin.exp3(v)
            else:
                R = pin.rpy.rpyToMatrix(v[0], v[1], v[2])
            pose[i, :3, :3] = R
        pose[:, :3, 3] = pts[:, 0]
    joint_cols = [i for i in range(len(header)) if i not in used]
    if not joint_cols:
        raise DataError(f"{path}: no joint columns")
    names = [header[i] for i in joint_cols]
    q = values[:, joint_cols].copy()
    if units == "mm" or angles == "deg":
        if robot is None:
            raise DataError("converting joint values (units mm or angles deg) needs the robot")
        kinds = {j.name: j.kind for j in robot.chain}
        for c, n in enumerate(names):
            k = kinds.get(n)
            if k in ("revolute", "continuous") and angles == "deg":
                q[:, c] = np.deg2rad(q[:, c])
            elif k == "prismatic" and units == "mm":
                q[:, c] *= 1e-3
    source = {"lines": data_lines, "columns": {n: i + 1 for i, n in enumerate(header)}}
    try:
        if pose is not None:
            return Measurements(q=q, joint_names=tuple(names), pose=pose, **source)
        return Measurements(q=q, joint_names=tuple(names), position=pts[:, 0] if len(keys) == 1 else pts, **source)
    except DataError as e:
        raise DataError(f"{path}: {e}") from e


def csv_text(meas: Measurements) -> str:
    """A campaign as CSV text that :func:`load_csv` reads back (m, rad, 17 significant digits):
    the ``# written by calib`` line, the header (joint names, then ``x, y, z``, ``x1, y1, z1,
    ...`` for several markers, ``qx, qy, qz, qw`` for poses), one line per pose (an empty cell
    for a marker not seen). The ``extras`` (a simulation's truth) are not written."""
    from .output import CSV_MARK, _version

    clash = [n for n in meas.joint_names if _POINT.match(n) or any(n in c for c in _ORIENTATION.values())]
    if clash:
        raise DataError(f"joint name(s) {', '.join(map(repr, clash))} would be read back as point or "
                        "orientation columns; write an .npz instead")
    cols = list(meas.joint_names)
    K = meas.n_markers
    cols += ["x", "y", "z"] if K == 1 else [f"{a}{k}" for k in range(1, K + 1) for a in "xyz"]
    if meas.pose is not None and meas.position is None:
        cols += list(_ORIENTATION["quaternion"])
    out = io.StringIO()
    out.write(f"{CSV_MARK} ({_version()})\n")
    w = csv.writer(out, lineterminator="\n")
    w.writerow(cols)
    markers = meas.markers
    for i in range(len(meas)):
        row = [repr(float(v)) for v in meas.q[i]]
        row += ["" if np.isnan(v) else repr(float(v)) for v in markers[i].reshape(-1)]
        if meas.pose is not None and meas.position is None:
            qu = pin.Quaternion(meas.pose[i, :3, :3].copy())
            row += [repr(float(v)) for v in (qu.x, qu.y, qu.z, qu.w)]
        w.writerow(row)
    return out.getvalue()
