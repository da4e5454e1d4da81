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
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import DataError, InputFileError
from .measurements import Measurements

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


def load_csv(path: str | Path, *, units: str = "m", angles: str = "rad", robot=None) -> Measurements:
    """Load a campaign from a CSV file (format: module docstring).

    Args:
        path: the file.
        units: ``"m"`` or ``"mm"`` (point columns, prismatic joints).
        angles: ``"rad"`` or ``"deg"`` (orientation angles, revolute and continuous joints).
        robot: the robot, needed only to convert joint values (``units="mm"`` or ``angles="deg"``).

    Raises:
        InputFileError: missing or unreadable file.
        DataError: no header, no point columns, non-numeric cells, unknown units.
    """
    path = Path(path)
    if units not in ("m", "mm"):
        raise DataError(f"units must be 'm' or 'mm', got {units!r}")
    if angles not in ("rad", "deg"):
        raise DataError(f"angles must be 'rad' or 'deg', got {angles!r}")
    try:
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except FileNotFoundError:
        raise InputFileError(path, "no such file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputFileError(path, f"not a readable CSV file: {e}") from e
    if len(rows) < 2:
        raise DataError(f"{path}: needs a header row and at least one data row")
    header = [c.strip() for c in rows[0]]
    if len(set(header)) != len(header):
        raise DataError(f"{path}: repeated column names in the header")
    try:
        values = np.array([[float(c) if c.strip() else np.nan for c in r] for r in rows[1:]], dtype=float)
    except ValueError as e:
        raise DataError(f"{path}: non-numeric cell ({e}); the first row must be the header") from e
    if values.ndim != 2 or values.shape[1] != len(header):
        raise DataError(f"{path}: every row must have {len(header)} cells like the header")
    col = {n: i for i, n in enumerate(header)}

    markers: dict[str, dict[str, int]] = {}
    for n in header:
        m = _POINT.match(n)
        if m:
            markers.setdefault(m.group(2), {})[m.group(1)] = col[n]
    if not markers:
        raise DataError(f"{path}: no point columns (x, y, z or x1, y1, z1, ...)")
    if "" in markers and len(markers) > 1:
        raise DataError(f"{path}: use either x, y, z or numbered x1, y1, z1, ..., not both")
    for suffix, axes in markers.items():
        if set(axes) != {"x", "y", "z"}:
            raise DataError(f"{path}: marker {suffix or 1} needs x{suffix}, y{suffix}, z{suffix}")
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
            raise DataError(f"{path}: orientation columns contain empty or NaN cells")
        if len(keys) > 1:
            raise DataError(f"{path}: orientation columns with several markers are not supported")
        if kind != "quaternion" and angles == "deg":
            o = np.deg2rad(o)
        pose = np.tile(np.eye(4), (len(values), 1, 1))
        for i, v in enumerate(o):
            if kind == "quaternion":
                qn = np.linalg.norm(v)
                if not 0.9 < qn < 1.1:
                    raise DataError(f"{path}: row {i + 1}: quaternion norm {qn:.3g} is not 1")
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
    try:
        if pose is not None:
            return Measurements(q=q, joint_names=tuple(names), pose=pose)
        return Measurements(q=q, joint_names=tuple(names), position=pts[:, 0] if len(keys) == 1 else pts)
    except DataError as e:
        raise DataError(f"{path}: {e}") from e
