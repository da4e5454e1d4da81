"""Measurement campaigns from CSV files with a header row.

Columns (any order; names are case-sensitive), by calib's column keys:

- joints: one column per joint, named as in the URDF;
- the measured point: ``x, y, z``, or ``x1, y1, z1, x2, y2, z2, ...`` for several markers on the
  tool (an empty or NaN cell marks a marker not seen at that pose);
- optionally the measured frame's orientation (pose data; one frame, suffix ``1`` allowed):
  ``qx, qy, qz, qw`` (unit quaternion, scalar last), ``rx, ry, rz`` (rotation vector, R =
  exp3(r)), or ``phix, phiy, phiz`` (roll, pitch, yaw: R = Rz(phiz) Ry(phiy) Rx(phix), as
  ``pinocchio.rpy.rpyToMatrix``). With ``euler`` (a Tait-Bryan order, :func:`euler_matrix`),
  ``rx, ry, rz`` or ``phix, phiy, phiz`` are Euler angles about x, y and z in that order instead;
- optionally per-measurement standard deviations ``x_std, y_std, z_std`` (stored as
  ``extras["position_std"]``, N x 3 [m]) and ``rx_std, ry_std, rz_std`` (or ``phix_std, ...``:
  ``extras["orientation_std"]``, N x 3 [rad], of the orientation columns as they are); they weigh
  the fit's rows (:class:`calib.identification.weights.Whitening`).
- optionally ``session``: the measurement session of every pose (integers or text labels; each
  session has its own instrument frame, :attr:`calib.Measurements.session`); never a joint.
- optionally ``day``: the day every pose was measured on within one instrument frame
  (:attr:`calib.Measurements.day`); a cell that is a date, a date-time or a compact stamp of 8 or 14
  digits is read as its calendar date ``YYYY-MM-DD`` (:func:`calib.data.columns.calendar_date`), any
  other as the label written (integers when every label is one); never a joint.

A ``columns`` mapping ``{key: header name}`` (:mod:`calib.data.dialect`) says which header name
holds a key when the file does not use calib's names. With the robot given, a column that is
none of these and not a joint of the robot (a timestamp, a temperature, a commanded pose) is
ignored and listed in :attr:`calib.Measurements.ignored_columns`; without the robot every such
column is a joint.

Units: ``units`` (``"m"`` or ``"mm"``) applies to the point and position std columns and to
prismatic joints; ``angles`` (``"rad"`` or ``"deg"``) to the orientation angles and their std,
and to revolute/continuous joints unless ``joint_angles`` says otherwise (converting joints needs
the robot, to know their types).

The file is UTF-8, with or without the byte-order mark spreadsheet programs write; lines that
start with ``#`` (such as the ``# written by calib`` line of :func:`csv_text`) and blank lines
are skipped. The dialect (``delimiter`` ``,``, ``;`` or tab; ``decimal`` ``.`` or ``,``) is
sniffed from the header and the first rows unless given (:func:`calib.data.dialect.sniff`). Errors
name the file line and column (1-based) as an editor or a spreadsheet shows them, and the poses
keep their line numbers (:attr:`calib.Measurements.lines`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..exceptions import DataError
from .columns import (
    DAY,
    ORIENTATION_STD,
    PAYLOAD,
    POINT,
    POSITION_STD,
    SESSION,
    calendar_date,
    check_euler,
    euler_matrix,
    orientation_columns,
)
from .columns import keys as column_keys
from .dialect import read_rows
from .measurements import Measurements, spreadsheet_column


def _cell(line: int, col: int, header: list[str]) -> str:
    return f"line {line}, column {col + 1} ({spreadsheet_column(col + 1)}, {header[col]!r})"


def load_csv(
    path: str | Path,
    *,
    units: str = "m",
    angles: str = "rad",
    robot=None,
    delimiter: str | None = None,
    decimal: str | None = None,
    columns: dict[str, str] | None = None,
    euler: str | None = None,
    joint_angles: str | None = None,
) -> Measurements:
    """Load a campaign from a CSV file (format: module docstring).

    Args:
        path: the file (a regular file of at most :data:`calib._util.files.MAX_DATA_BYTES`).
        units: ``"m"`` or ``"mm"`` (point and position std columns, prismatic joints).
        angles: ``"rad"`` or ``"deg"`` (orientation angles, and revolute and continuous joints
            unless ``joint_angles`` is given).
        robot: the robot: needed to convert joint values (``units="mm"`` or degrees) and to
            tell joints from columns to ignore.
        delimiter: ``","``, ``";"`` or ``"\t"`` (default: sniffed).
        decimal: ``"."`` or ``","`` (default: sniffed).
        columns: ``{calib key: header name}`` for files with their own names.
        euler: Euler order of the angle orientation columns (:func:`euler_matrix`); default: a
            rotation vector for ``rx, ry, rz``, roll-pitch-yaw for ``phix, phiy, phiz``.
        joint_angles: ``"rad"`` or ``"deg"`` for revolute/continuous joints (default: ``angles``).

    Returns:
        The campaign; its ``ignored_columns`` lists the header names left out.

    Raises:
        InputFileError: missing, unreadable, not a regular file, too large, not UTF-8.
        DataError: no header, no point columns, non-numeric cells (with file line and column),
            unknown units, dialect or Euler order, a bad column mapping.
    """
    path = Path(path)
    joint_angles = angles if joint_angles is None else joint_angles
    _check_reading(units, angles, joint_angles, euler, delimiter, decimal)
    rows, lines, dialect = read_rows(path, delimiter, decimal)
    header, keys = _header(path, rows, lines, columns, robot)
    col = {n: i for i, n in enumerate(keys)}
    markers = _markers(keys, col)
    fixed_point = "point" in col  # ball-in-socket data: which unknown fixed point each row is at
    if fixed_point and markers:
        raise DataError(f"{path}: a point column (fixed-point data) with measured positions: give one or the other")
    if fixed_point:
        return _fixed_point_csv(path, rows, lines, header, keys, col, dialect, robot, units, joint_angles)
    marker_keys = _marker_keys(path, markers, header, columns, dialect)
    lay = _Layout.of(path, keys, header, col, markers, marker_keys, euler, robot, rows)
    values = _numbers(path, rows, lines, header, lay.parsed, dialect)
    data_lines = tuple(lines[1:])
    required = lay.joint_cols + lay.payload_cols + [col[n] for cols in lay.stds.values() for n in cols]
    if len(marker_keys) == 1 and lay.orient is None:  # several markers: an empty cell is a marker not seen
        required += list(markers[marker_keys[0]].values())
    _no_empty_cells(path, rows, required, data_lines, header)
    scale = 1e-3 if units == "mm" else 1.0
    pts = np.stack([values[:, [markers[k][a] for a in "xyz"]] for k in marker_keys], axis=1) * scale
    pose = None
    if lay.orient is not None:
        pose = _poses(path, values, lay.orient, col, pts, data_lines, header, angles, euler)
    extras = _std_extras(values, lay.stds, col, scale, angles)
    if not lay.joint_cols:
        raise DataError(f"{path}: no joint columns" + (f" (ignored: {', '.join(lay.ignored)})" if lay.ignored else ""))
    names = [keys[i] for i in lay.joint_cols]
    q = _joint_values(values[:, lay.joint_cols], names, robot, units, joint_angles)
    session, day = (None if c is None else read([r[c] for r in rows[1:]], data_lines, c, header, path)
                    for read, c in ((_session_labels, lay.session_col), (_day_labels, lay.day_col)))
    # the payload: kg, then the centre of mass in the file's length unit
    payload = values[:, lay.payload_cols] * np.array([1.0, scale, scale, scale]) if lay.payload_cols else None
    source = {"session": session, "day": day, "lines": data_lines, "columns": {n: i + 1 for i, n in enumerate(keys)},
              "ignored_columns": lay.ignored, "extras": extras, "payload": payload}
    try:
        if pose is not None:
            return Measurements(q=q, joint_names=tuple(names), pose=pose, **source)
        return Measurements(q=q, joint_names=tuple(names), position=pts[:, 0] if len(marker_keys) == 1 else pts,
                            **source)
    except DataError as e:
        raise DataError(f"{path}: {e}") from e


def _markers(keys: list[str], col: dict[str, int]) -> dict[str, dict[str, int]]:
    """The point columns by marker suffix and axis: ``{"": {"x": 3, ...}}`` or ``{"1": ..., "2": ...}``."""
    markers: dict[str, dict[str, int]] = {}
    for n in keys:
        m = POINT.match(n)
        if m:
            markers.setdefault(m.group(2), {})[m.group(1)] = col[n]
    return markers


def _std_extras(values: np.ndarray, stds: dict[str, list[str]], col: dict[str, int], scale: float,
                angles: str) -> dict[str, np.ndarray]:
    """The per-measurement std columns in m (``position_std``, times ``scale``) and rad."""
    extras = {}
    for name, cols in stds.items():
        if cols:
            s = values[:, [col[n] for n in cols]]
            extras[name] = s * scale if name == "position_std" else (np.deg2rad(s) if angles == "deg" else s)
    return extras


def _no_empty_cells(path, rows, cols, lines, header) -> None:
    """Refuse an empty cell among the columns ``cols`` of the data rows, naming its line and column
    (it would otherwise be reported as "NaN or inf")."""
    for c in sorted(cols):
        for i, r in enumerate(rows[1:]):
            if not r[c].strip():
                raise DataError(f"{path}: {_cell(lines[i], c, header)}: empty cell (a value is needed in every row "
                                "of this column)")


def _check_reading(units, angles, joint_angles, euler, delimiter, decimal) -> None:
    """Refuse unknown units, angle units, Euler orders and dialects before the file is read."""
    from .dialect import Dialect

    if units not in ("m", "mm"):
        raise DataError(f"units must be 'm' or 'mm', got {units!r}")
    for what, v in (("angles", angles), ("joint_angles", joint_angles)):
        if v not in ("rad", "deg"):
            raise DataError(f"{what} must be 'rad' or 'deg', got {v!r}")
    if euler is not None:
        check_euler(euler)
    if delimiter is not None or decimal is not None:
        Dialect(delimiter or (";" if decimal == "," else ","), decimal or ".")  # refuse bad values early


def _header(path: Path, rows, lines, columns, robot) -> tuple[list[str], list[str]]:
    """The header's names and calib's key of every column (the mapping applied).

    Raises:
        DataError: no data row, repeated names, a bad mapping.
    """
    if len(rows) < 2:
        raise DataError(f"{path}: needs a header row and at least one data row")
    header = [c.strip() for c in rows[0]]
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise DataError(f"{path}: repeated column names in the header (line {lines[0]}): {', '.join(dup)}")
    try:
        return header, column_keys(header, columns, robot)
    except DataError as e:
        raise DataError(f"{path}: {e}") from None


def _marker_keys(path: Path, markers: dict, header: list[str], columns, dialect) -> list[str]:
    """The markers' suffixes in order (``""`` for ``x, y, z``; ``"1"``, ``"2"``, ...).

    Raises:
        DataError: no point columns, both naming schemes, a marker without its three axes.
    """
    if not markers:
        hint = "" if columns or len(header) > 1 else f" (read with {dialect.describe()}: give --delimiter?)"
        raise DataError(f"{path}: no point columns (x, y, z or x1, y1, z1, ...); header: {', '.join(header)}{hint}"
                        + ("" if columns else "; name them with a column mapping (--column x=NAME ...)"))
    if "" in markers and len(markers) > 1:
        raise DataError(f"{path}: use either x, y, z or numbered x1, y1, z1, ..., not both")
    for suffix, axes in markers.items():
        if set(axes) != {"x", "y", "z"}:
            raise DataError(f"{path}: marker {suffix or 1} needs x{suffix}, y{suffix}, z{suffix}; "
                            f"header: {', '.join(header)}")
    return sorted(markers, key=lambda s: int(s) if s else 1)


@dataclass(frozen=True)
class _Layout:
    """What each column of a measured-data CSV holds (column indices, 0-based)."""

    orient: tuple[str, list[str]] | None  #: orientation kind and its column keys
    stds: dict[str, list[str]]  #: ``position_std`` / ``orientation_std`` -> their column keys
    session_col: int | None
    day_col: int | None
    payload_cols: list[int]  #: the payload's mass and centre of mass columns, or none
    joint_cols: list[int]
    ignored: tuple[str, ...]  #: header names of the columns left out
    parsed: list[int]  #: the columns read as numbers

    @classmethod
    def of(cls, path, keys, header, col, markers, marker_keys, euler, robot, rows) -> _Layout:
        """The layout of a header; an unnamed column with no value in any row (a trailing
        delimiter) is neither read nor listed as ignored.

        Raises:
            DataError: ``euler`` without angle columns, an incomplete set of std columns.
        """
        orient = orientation_columns(keys)
        if euler is not None and (orient is None or orient[0] == "quaternion"):
            raise DataError(f"{path}: euler {euler!r} needs the angle columns rx, ry, rz (or phix, phiy, phiz)"
                            + ("; these are a quaternion" if orient else ""))
        used = {i for k in marker_keys for i in markers[k].values()}
        if orient is not None:
            used |= {col[n] for n in orient[1]}
        stds = {"position_std": [n for n in POSITION_STD if n in col]}
        stds["orientation_std"] = next(([n for n in c if n in col] for c in ORIENTATION_STD if c[0] in col), [])
        for name, cols in stds.items():
            if cols and len(cols) != 3:
                raise DataError(f"{path}: {name} needs three columns, found {', '.join(cols)}")
            used |= {col[n] for n in cols}
        session_col, day_col = col.get(SESSION), col.get(DAY)
        used |= {c for c in (session_col, day_col) if c is not None}
        payload_cols = [col[n] for n in PAYLOAD if n in col]
        if payload_cols and len(payload_cols) != 4:
            raise DataError(f"{path}: a payload needs the four columns {', '.join(PAYLOAD)}")
        used |= set(payload_cols)
        joint_names = set(robot.joint_names) if robot is not None else None
        rest = [i for i in range(len(header)) if i not in used]
        joint_cols = [i for i in rest if joint_names is None or keys[i] in joint_names]
        blank = {i for i in rest if not header[i] and all(i >= len(r) or not r[i].strip() for r in rows[1:])}
        joint_cols = [i for i in joint_cols if i not in blank]
        ignored = tuple(header[i] or f"column {i + 1} ({spreadsheet_column(i + 1)}, unnamed)" for i in rest
                        if i not in joint_cols and i not in blank)
        parsed = sorted((used - {session_col, day_col}) | set(joint_cols))
        return cls(orient, stds, session_col, day_col, payload_cols, joint_cols, ignored, parsed)


def _session_labels(cells: list[str], lines, col: int, header: list[str], path) -> np.ndarray:
    """The ``session`` column: :func:`_labels`."""
    return _labels(SESSION, cells, lines, col, header, path)


def _day_labels(cells: list[str], lines, col: int, header: list[str], path) -> np.ndarray:
    """The ``day`` column: a cell that is a date, a date-time or a compact stamp as its calendar date
    (:func:`calib.data.columns.calendar_date`), any other as :func:`_labels` reads it.

    Raises:
        DataError: a cell written as a date that is not one (file line and column), and as :func:`_labels`.
    """
    dates = []
    for i, c in enumerate(cells):
        try:
            dates.append(calendar_date(c))
        except ValueError as e:
            raise DataError(f"{path}: {_cell(lines[i], col, header)}: {e}") from None
    return _labels(DAY, [c if d is None else d for c, d in zip(cells, dates, strict=True)], lines, col, header, path)


def _labels(key: str, cells: list[str], lines, col: int, header: list[str], path) -> np.ndarray:
    """A column of ``key`` (session, day) labels: integers when every label is an integer written
    plainly (``12``, ``-3``), else the labels as text, compared exactly (``1`` and ``01`` are not one
    label: :func:`calib.data.measurements._checked_labels` refuses such pairs). Surrounding spaces are
    dropped, and two labels that differ only in them are refused.

    Raises:
        DataError: an empty cell, two labels that differ only in surrounding spaces.
    """
    raw: dict[str, tuple[str, int]] = {}
    for i, c in enumerate(cells):
        v = c.strip()
        if not v:
            raise DataError(f"{path}: {_cell(lines[i], col, header)}: empty {key} label")
        if v in raw and raw[v][0] != c:
            raise DataError(f"{path}: {key} labels {raw[v][0]!r} (line {lines[raw[v][1]]}) and {c!r} (line "
                            f"{lines[i]}) differ only in spaces; write each {key}'s label one way")
        raw.setdefault(v, (c, i))
    labels = [c.strip() for c in cells]
    if all(re.fullmatch(r"-?(0|[1-9]\d*)", v) for v in raw):
        return np.array([int(v) for v in labels], np.int64)
    return np.array(labels, dtype=str)


def _numbers(path, rows, lines, header, parsed, dialect) -> np.ndarray:
    """The data rows' cells of the columns ``parsed`` as numbers (N x len(header), NaN elsewhere).

    Raises:
        DataError: a row of the wrong length, or a cell that is not a number (file line and
            spreadsheet column named).
    """
    values = np.full((len(rows) - 1, len(header)), np.nan)
    for i, (r, line) in enumerate(zip(rows[1:], lines[1:], strict=True)):
        if len(r) != len(header):
            raise DataError(f"{path}: line {line} has {len(r)} cells, the header (line {lines[0]}) {len(header)}"
                            f" (read with {dialect.describe()})")
        for c in parsed:
            try:
                values[i, c] = dialect.number(r[c])
            except ValueError as e:
                why = str(e) if "decimal mark" in str(e) else f"{r[c].strip()!r} is not a number"
                raise DataError(f"{path}: {_cell(line, c, header)}: {why} ({dialect.describe()}); "
                                "the first row must be the header") from None
    return values


def _joint_values(q: np.ndarray, names: list[str], robot, units: str, joint_angles: str) -> np.ndarray:
    """Joint columns in rad and m: revolute ones from degrees with ``joint_angles="deg"``,
    prismatic ones from millimetres with ``units="mm"`` (both need the robot to know the kinds)."""
    q = q.copy()
    if units == "mm" or joint_angles == "deg":
        if robot is None:
            raise DataError("converting joint values (units mm or angles deg) needs the robot")
        kinds = {j.name: j.kind for j in robot.chain}
        for c, n in enumerate(names):
            if kinds.get(n) in ("revolute", "continuous") and joint_angles == "deg":
                q[:, c] = np.deg2rad(q[:, c])
            elif kinds.get(n) == "prismatic" and units == "mm":
                q[:, c] *= 1e-3
    return q


def _fixed_point_csv(path, rows, lines, header, keys, col, dialect, robot, units, joint_angles) -> Measurements:
    """Fixed-point (ball-in-socket) CSV: the joint columns and a ``point`` column of integer ids
    (rows with the same id put the measured point at the same unknown point); other columns are
    ignored when the robot is known, as for measured data."""
    if DAY in col:
        raise DataError(f"{path}: a day column with fixed-point data (a point column): leaving a day out could take "
                        "every pose of a fixed point, which its other poses place; leave the day column out")
    joint_names = set(robot.joint_names) if robot is not None else None
    rest = [i for i in range(len(header)) if i != col["point"]]
    joint_cols = [i for i in rest if joint_names is None or keys[i] in joint_names]
    ignored = tuple(header[i] for i in rest if i not in joint_cols)
    if not joint_cols:
        raise DataError(f"{path}: no joint columns" + (f" (ignored: {', '.join(ignored)})" if ignored else ""))
    values = _numbers(path, rows, lines, header, [col["point"], *joint_cols], dialect)
    ids = values[:, col["point"]]
    if not np.all(ids == np.round(ids)):
        i = int(np.flatnonzero(ids != np.round(ids))[0])
        raise DataError(f"{path}: {_cell(lines[1 + i], col['point'], header)}: a point id must be an integer")
    names = [keys[i] for i in joint_cols]
    q = _joint_values(values[:, joint_cols], names, robot, units, joint_angles)
    try:
        return Measurements(q=q, joint_names=tuple(names), point_id=ids.astype(int), lines=tuple(lines[1:]),
                            columns={n: i + 1 for i, n in enumerate(keys)}, ignored_columns=ignored)
    except DataError as e:
        raise DataError(f"{path}: {e}") from e


def _poses(path, values, orient, col, pts, data_lines, header, angles, euler) -> np.ndarray:
    """N x 4 x 4 measured frames from the orientation columns and the (single) marker's position.

    Raises:
        DataError: an empty orientation or position cell, several markers, a quaternion whose
            norm is not 1.
    """
    kind, names = orient
    o = values[:, [col[n] for n in names]]
    if not np.all(np.isfinite(o)):
        i, c = np.argwhere(~np.isfinite(o))[0]
        raise DataError(f"{path}: {_cell(data_lines[i], col[names[c]], header)}: orientation cell is empty "
                        "or not finite")
    if pts.shape[1] > 1:
        raise DataError(f"{path}: orientation columns with several markers are not supported")
    if not np.all(np.isfinite(pts[:, 0])):
        i = int(np.argwhere(~np.isfinite(pts[:, 0]))[0][0])
        raise DataError(f"{path}: line {data_lines[i]}: the position of a pose is empty or not finite")
    if kind != "quaternion" and angles == "deg":
        o = np.deg2rad(o)
    pose = np.tile(np.eye(4), (len(values), 1, 1))
    if euler is not None:
        pose[:, :3, :3] = euler_matrix(euler, o)
    for i, v in enumerate(o if euler is None else ()):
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
    return pose
