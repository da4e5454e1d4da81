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
  the fit's rows (:meth:`calib.problem.IdentificationProblem._set_measurement_weights`).
- optionally ``session``: the measurement session of every pose (integers or text labels; each
  session has its own instrument frame, :attr:`calib.Measurements.session`); never a joint.

A ``columns`` mapping ``{key: header name}`` (:mod:`calib.csvdialect`) says which header name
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
sniffed from the header and the first rows unless given (:func:`calib.csvdialect.sniff`). Errors
name the file line and column (1-based) as an editor or a spreadsheet shows them, and the poses
keep their line numbers (:attr:`calib.Measurements.lines`).
"""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import numpy as np
import pinocchio as pin

from .campaign import Measurements, spreadsheet_column
from .csvdialect import sniff
from .exceptions import DataError, InputFileError

_POINT = re.compile(r"^([xyz])(\d*)$")
_ORIENTATION = {
    "quaternion": ("qx", "qy", "qz", "qw"),
    "rotvec": ("rx", "ry", "rz"),
    "rpy": ("phix", "phiy", "phiz"),
}
_POSITION_STD = ("x_std", "y_std", "z_std")
#: The optional column of measurement session labels (one instrument placement each): read as
#: text, integers when every label is one; never a joint.
SESSION = "session"
_ORIENTATION_STD = tuple(tuple(f"{c}_std" for c in _ORIENTATION[k]) for k in ("rotvec", "rpy"))


def euler_matrix(order: str, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (N x 3 x 3) from Euler angles (N x 3 [rad]) given about x, y, z.

    ``order`` is a Tait-Bryan sequence of the three axes: upper case intrinsic (``"XYZ"``: R =
    Rx(ax) Ry(ay) Rz(az), each rotation about the axis the previous ones moved), lower case
    extrinsic (``"xyz"``: R = Rz(az) Ry(ay) Rx(ax), about fixed axes; calib's own ``phix, phiy,
    phiz`` convention). The angles are taken by axis, whatever the order: column 0 is about x.
    Computed by ``scipy.spatial.transform.Rotation.from_euler``.

    Raises:
        DataError: not one of the 12 Tait-Bryan orders (proper Euler orders such as ``ZYZ``
            repeat an axis: their angles cannot be named by axis).
    """
    check_euler(order)
    from scipy.spatial.transform import Rotation

    seq = [ord(a) - ord("x") for a in order.lower()]
    return Rotation.from_euler(order, np.asarray(angles, float)[:, seq]).as_matrix()


def check_euler(order: str) -> str:
    """``order`` if it is a Tait-Bryan order (``XYZ`` ... intrinsic, ``xyz`` ... extrinsic).

    Raises:
        DataError: anything else.
    """
    if not (isinstance(order, str) and len(order) == 3 and (order.isupper() or order.islower())
            and sorted(order.lower()) == ["x", "y", "z"]):
        raise DataError(f"euler must be a Tait-Bryan order of x, y, z: upper case intrinsic (XYZ, ZYX, ...) or "
                        f"lower case extrinsic (xyz, zyx, ...), got {order!r} (proper Euler orders such as ZYZ "
                        "are not supported)")
    return order


#: The keywords of :func:`load_csv` that say how a file is read (``result.json``'s ``data_options``).
READING_OPTIONS = ("units", "angles", "joint_angles", "delimiter", "decimal", "columns", "euler")


def check_reading_options(opts: dict) -> dict:
    """``opts`` if it holds only :data:`READING_OPTIONS` with valid values (``None`` for the
    sniffed or default ones); what ``result.json``'s ``data_options`` may hold.

    Raises:
        DataError: naming the first bad entry.
    """
    from .csvdialect import DELIMITERS

    if not isinstance(opts, dict) or set(opts) - set(READING_OPTIONS):
        raise DataError(f"expected an object with keys among {', '.join(READING_OPTIONS)}, got {opts!r}")
    allowed = {"units": ("m", "mm"), "angles": ("rad", "deg"), "joint_angles": (None, "rad", "deg"),
               "delimiter": (None, *DELIMITERS), "decimal": (None, ".", ",")}
    for k, values in allowed.items():
        if opts.get(k, values[0]) not in values:
            raise DataError(f"{k} must be one of {', '.join(map(repr, values))}, got {opts[k]!r}")
    if opts.get("euler") is not None:
        check_euler(opts["euler"])
    c = opts.get("columns")
    if c is not None and not (isinstance(c, dict) and all(isinstance(a, str) and isinstance(b, str)
                                                          for a, b in c.items())):
        raise DataError(f"columns must map key names to header names (strings), got {c!r}")
    return opts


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


def _keys(header: list[str], columns: dict[str, str] | None, robot) -> list[str]:
    """calib's key of every header column, the mapping applied.

    Raises:
        DataError: a key calib does not know, a mapped name not in the header, two keys on one
            column, a key both mapped and present as a header name.
    """
    keys = list(header)
    if not columns:
        return keys
    known = {k + s for cols in _ORIENTATION.values() for k in cols for s in ("", "1")}
    known |= {*_POSITION_STD, *(c for cols in _ORIENTATION_STD for c in cols), "point", SESSION}
    joints = set(robot.joint_names) if robot is not None else set()
    unknown = [k for k in columns if not (_POINT.match(k) or k in known or k in joints)]
    if unknown:
        valid = "x, y, z (x1, y1, z1, ...), qx, qy, qz, qw, rx, ry, rz, phix, phiy, phiz, x_std, y_std, z_std, " \
                "rx_std, ry_std, rz_std, phix_std, phiy_std, phiz_std, session" + (
                    ", or a joint name" if joints else "")
        raise DataError(f"unknown column key(s) {', '.join(map(repr, unknown))} in the column mapping; "
                        f"valid keys: {valid}")
    seen: dict[str, str] = {}
    for key, name in columns.items():
        if name not in header:
            raise DataError(f"column {name!r} (mapped to {key!r}) is not in the header; header: {', '.join(header)}")
        if name in seen:
            raise DataError(f"column {name!r} is mapped to both {seen[name]!r} and {key!r}")
        seen[name] = key
        if key in header and columns.get(key) != key and key not in columns.values():
            raise DataError(f"the header has a column {key!r} and the mapping maps {key!r} to {name!r}: rename one")
        keys[header.index(name)] = key
    return keys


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
        path: the file (a regular file of at most :data:`calib.inputs.MAX_DATA_BYTES`).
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
    from .csvdialect import Dialect
    from .inputs import MAX_DATA_BYTES, read_text

    path = Path(path)
    joint_angles = angles if joint_angles is None else joint_angles
    if units not in ("m", "mm"):
        raise DataError(f"units must be 'm' or 'mm', got {units!r}")
    for what, v in (("angles", angles), ("joint_angles", joint_angles)):
        if v not in ("rad", "deg"):
            raise DataError(f"{what} must be 'rad' or 'deg', got {v!r}")
    if euler is not None:
        check_euler(euler)
    if delimiter is not None or decimal is not None:
        Dialect(delimiter or (";" if decimal == "," else ","), decimal or ".")  # refuse bad values early
    text = read_text(path, MAX_DATA_BYTES)
    data = [s for s in text.splitlines() if s.strip() and not s.lstrip().startswith("#")]
    dialect = sniff(data, delimiter, decimal)
    rows, lines = [], []
    try:
        reader = csv.reader(io.StringIO(text, newline=""), delimiter=dialect.delimiter)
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
    try:
        keys = _keys(header, columns, robot)
    except DataError as e:
        raise DataError(f"{path}: {e}") from None
    data_lines = tuple(lines[1:])
    col = {n: i for i, n in enumerate(keys)}

    markers: dict[str, dict[str, int]] = {}
    for n in keys:
        m = _POINT.match(n)
        if m:
            markers.setdefault(m.group(2), {})[m.group(1)] = col[n]
    fixed_point = "point" in col  # ball-in-socket data: which unknown fixed point each row is at
    if fixed_point and markers:
        raise DataError(f"{path}: a point column (fixed-point data) with measured positions: give one or the other")
    if fixed_point:
        return _fixed_point_csv(path, rows, lines, header, keys, col, dialect, robot, units, joint_angles)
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
    marker_keys = sorted(markers, key=lambda s: int(s) if s else 1)
    orient = _orientation_columns(keys)
    if euler is not None and (orient is None or orient[0] == "quaternion"):
        raise DataError(f"{path}: euler {euler!r} needs the angle columns rx, ry, rz (or phix, phiy, phiz)"
                        + ("; these are a quaternion" if orient else ""))
    used = {i for k in marker_keys for i in markers[k].values()}
    if orient is not None:
        used |= {col[n] for n in orient[1]}
    stds = {"position_std": [n for n in _POSITION_STD if n in col]}
    stds["orientation_std"] = next(([n for n in c if n in col] for c in _ORIENTATION_STD if c[0] in col), [])
    for name, cols in stds.items():
        if cols and len(cols) != 3:
            raise DataError(f"{path}: {name} needs three columns, found {', '.join(cols)}")
        used |= {col[n] for n in cols}
    session_col = col.get(SESSION)
    if session_col is not None:
        used.add(session_col)
    joint_names = set(robot.joint_names) if robot is not None else None
    rest = [i for i in range(len(header)) if i not in used]
    joint_cols = [i for i in rest if joint_names is None or keys[i] in joint_names]
    ignored = tuple(header[i] for i in rest if i not in joint_cols)
    parsed = sorted((used - {session_col}) | set(joint_cols))

    values = _numbers(path, rows, lines, header, parsed, dialect)

    scale = 1e-3 if units == "mm" else 1.0
    pts = np.stack([values[:, [markers[k][a] for a in "xyz"]] for k in marker_keys], axis=1) * scale
    pose = None
    if orient is not None:
        kind, names = orient
        o = values[:, [col[n] for n in names]]
        if not np.all(np.isfinite(o)):
            i, c = np.argwhere(~np.isfinite(o))[0]
            raise DataError(f"{path}: {_cell(data_lines[i], col[names[c]], header)}: orientation cell is empty "
                            "or not finite")
        if len(marker_keys) > 1:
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
    extras = {}
    for name, cols in stds.items():
        if cols:
            s = values[:, [col[n] for n in cols]]
            extras[name] = s * scale if name == "position_std" else (np.deg2rad(s) if angles == "deg" else s)
    if not joint_cols:
        raise DataError(f"{path}: no joint columns" + (f" (ignored: {', '.join(ignored)})" if ignored else ""))
    names = [keys[i] for i in joint_cols]
    q = _joint_values(values[:, joint_cols], names, robot, units, joint_angles)
    session = None
    if session_col is not None:
        session = _session_labels([r[session_col] for r in rows[1:]], data_lines, session_col, header, path)
    source = {"session": session, "lines": data_lines, "columns": {n: i + 1 for i, n in enumerate(keys)},
              "ignored_columns": ignored, "extras": extras}
    try:
        if pose is not None:
            return Measurements(q=q, joint_names=tuple(names), pose=pose, **source)
        return Measurements(q=q, joint_names=tuple(names), position=pts[:, 0] if len(marker_keys) == 1 else pts,
                            **source)
    except DataError as e:
        raise DataError(f"{path}: {e}") from e


def _session_labels(cells: list[str], lines, col: int, header: list[str], path) -> np.ndarray:
    """The ``session`` column: integers when every label is one, else the labels as text."""
    labels = [c.strip() for c in cells]
    for i, v in enumerate(labels):
        if not v:
            raise DataError(f"{path}: {_cell(lines[i], col, header)}: empty session label")
    try:
        return np.array([int(v) for v in labels], np.int64)
    except ValueError:
        return np.array(labels, dtype=str)


def csv_text(meas: Measurements) -> str:
    """A campaign as CSV text that :func:`load_csv` reads back (m, rad, 17 significant digits):
    the ``# written by calib`` line, the header (joint names, then ``x, y, z``, ``x1, y1, z1,
    ...`` for several markers, ``qx, qy, qz, qw`` for poses), the per-measurement std columns
    ``x_std, y_std, z_std`` [m] and ``rx_std, ry_std, rz_std`` [rad] when the campaign has them
    (``extras["position_std"]``, ``extras["orientation_std"]``: they weigh the fit), one line per
    pose (an empty cell for a marker not seen). The other ``extras`` (a simulation's truth) are
    not written."""
    from .output import csv_mark_line

    clash = [n for n in meas.joint_names if _POINT.match(n) or any(n in c for c in _ORIENTATION.values())]
    if clash:
        raise DataError(f"joint name(s) {', '.join(map(repr, clash))} would be read back as point or "
                        "orientation columns; write an .npz instead")
    cols = list(meas.joint_names)
    K = meas.n_markers
    cols += ["x", "y", "z"] if K == 1 else [f"{a}{k}" for k in range(1, K + 1) for a in "xyz"]
    if meas.pose is not None and meas.position is None:
        cols += list(_ORIENTATION["quaternion"])
    stds = [(name, names) for name, names in (("position_std", _POSITION_STD),
                                               ("orientation_std", _ORIENTATION_STD[0]))
            if meas.extras.get(name) is not None and (name == "position_std" or meas.pose is not None)]
    for _, names in stds:
        cols += list(names)
    if meas.session is not None:
        cols.append(SESSION)
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(cols)
    markers = meas.markers
    for i in range(len(meas)):
        row = [repr(float(v)) for v in meas.q[i]]
        row += ["" if np.isnan(v) else repr(float(v)) for v in markers[i].reshape(-1)]
        if meas.pose is not None and meas.position is None:
            qu = pin.Quaternion(meas.pose[i, :3, :3].copy())
            row += [repr(float(v)) for v in (qu.x, qu.y, qu.z, qu.w)]
        for name, _ in stds:
            row += [repr(float(v)) for v in np.asarray(meas.extras[name][i], float)]
        if meas.session is not None:
            row.append(str(meas.session[i]))
        w.writerow(row)
    return csv_mark_line(out.getvalue()) + out.getvalue()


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
