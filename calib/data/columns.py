"""calib's CSV column keys: point, orientation and std columns, the session and day columns (a day cell
read as its calendar date, :func:`calendar_date`), a mapping of a file's own header names to these keys
(:func:`keys`), Euler angle orders (:func:`euler_matrix`) and the reading options
:func:`calib.data.csvread.load_csv` takes (:data:`READING_OPTIONS`)."""

from __future__ import annotations

import datetime
import re

import numpy as np

from ..exceptions import DataError

#: A point column: ``x``, ``y``, ``z`` (one marker) or ``x1``, ``y1``, ... (numbered markers).
POINT = re.compile(r"^([xyz])(\d*)$")
#: The orientation column sets, by kind (one set per file, suffix ``1`` allowed).
ORIENTATION = {
    "quaternion": ("qx", "qy", "qz", "qw"),
    "rotvec": ("rx", "ry", "rz"),
    "rpy": ("phix", "phiy", "phiz"),
}
#: Per-measurement std columns of the point [m] (``--units`` applies) and of the angle sets [rad].
POSITION_STD = ("x_std", "y_std", "z_std")
#: The optional column of measurement session labels (one instrument placement each): read as
#: text, integers when every label is one; never a joint.
SESSION = "session"
#: The optional column of the day every pose was measured on, within one instrument frame
#: (:attr:`calib.Measurements.day`): a date, date-time or compact stamp is read as its calendar date
#: (:func:`calendar_date`), any other cell as the label written; never a joint.
DAY = "day"
#: A day cell that is a date: ISO 8601 ``2020-07-14``, with a time ``2020-07-14T16:39:04`` or
#: ``2020-07-14 16:39:04`` (minutes, seconds, a fraction and a zone optional), or a compact stamp of 8
#: or 14 digits ``20200714``, ``20200714163904`` (the shipped laser-tracker file's ``Timestamp``).
_ISO_DAY = re.compile(r"(\d{4})-(\d{2})-(\d{2})(?:[T ](\d{2})(?::(\d{2})(?::(\d{2})(?:[.,]\d+)?)?)?"
                      r"(?:Z|[+-]\d{2}(?::?\d{2})?)?)?")
_STAMP_DAY = re.compile(r"(\d{4})(\d{2})(\d{2})(?:(\d{2})(\d{2})(\d{2}))?")
#: The optional payload columns: mass [kg] and centre of mass [m, ``--units`` applies] in the tool
#: link's frame (:attr:`calib.Measurements.payload`).
PAYLOAD = ("payload_mass", "payload_x", "payload_y", "payload_z")
ORIENTATION_STD = tuple(tuple(f"{c}_std" for c in ORIENTATION[k]) for k in ("rotvec", "rpy"))


def calendar_date(cell: str) -> str | None:
    """The calendar date ``YYYY-MM-DD`` of a day cell that is a date, a date-time or a compact stamp
    (:data:`DAY`; the date as written, a zone not applied), None for any other cell (a label).

    Raises:
        ValueError: a cell written as a date that is not one (``2020-13-45``, ``20200231``, a
            25th hour), saying which form it was read as.
    """
    v = cell.strip()
    m = _ISO_DAY.fullmatch(v) or _STAMP_DAY.fullmatch(v)
    if m is None:
        return None
    y, mo, d, h, mi, sec = (int(g) if g else 0 for g in m.groups())
    try:
        datetime.datetime(y, mo, d, h, mi, sec)
    except ValueError as e:
        form = "ISO 8601 (YYYY-MM-DD[Thh:mm:ss])" if m.re is _ISO_DAY else \
            f"a compact stamp of {len(v)} digits (YYYYMMDD{'hhmmss' if len(v) == 14 else ''})"
        raise ValueError(f"{v!r} is not a date ({e}; read as {form})") from None
    return f"{y:04d}-{mo:02d}-{d:02d}"


def euler_matrix(order: str, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (N x 3 x 3) from Euler angles (N x 3 [rad]) given about x, y, z.

    ``order`` is a Tait-Bryan sequence of the three axes: upper case intrinsic (``"XYZ"``: R =
    Rx(ax) Ry(ay) Rz(az), each rotation about the axis the previous ones moved), lower case
    extrinsic (``"xyz"``: R = Rz(az) Ry(ay) Rx(ax), about fixed axes; calib's own ``phix, phiy,
    phiz`` convention). The angles are taken by axis, whatever the order: column 0 is about x.
    Computed as the product of the three elementary rotations (tests/data/test_dialects.py checks it
    against scipy's ``Rotation.from_euler``, whose import alone costs 0.3 s of every run).

    Raises:
        DataError: not one of the 12 Tait-Bryan orders (proper Euler orders such as ``ZYZ``
            repeat an axis: their angles cannot be named by axis).
    """
    check_euler(order)
    angles = np.asarray(angles, float)
    factors = [_elementary(ord(a) - ord("x"), angles[:, ord(a) - ord("x")]) for a in order.lower()]
    if order.islower():  # extrinsic: about the fixed axes, the first rotation applied last
        factors.reverse()
    return factors[0] @ factors[1] @ factors[2]


def _elementary(axis: int, a: np.ndarray) -> np.ndarray:
    """Rotations (N x 3 x 3) by the angles ``a`` (N,) [rad] about coordinate axis ``axis`` (0: x)."""
    i, j = (axis + 1) % 3, (axis + 2) % 3
    R = np.zeros((len(a), 3, 3))
    c, s = np.cos(a), np.sin(a)
    R[:, axis, axis] = 1.0
    R[:, i, i], R[:, i, j], R[:, j, i], R[:, j, j] = c, -s, s, c
    return R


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


#: The keywords of :func:`calib.data.csvread.load_csv` that say how a file is read (``result.json``'s ``data_options``).
READING_OPTIONS = ("units", "angles", "joint_angles", "delimiter", "decimal", "columns", "euler")


def check_reading_options(opts: dict) -> dict:
    """``opts`` if it holds only :data:`READING_OPTIONS` with valid values (``None`` for the
    sniffed or default ones); what ``result.json``'s ``data_options`` may hold.

    Raises:
        DataError: naming the first bad entry.
    """
    from .dialect import DELIMITERS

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


def orientation_columns(header: list[str]) -> tuple[str, list[str]] | None:
    found = []
    for kind, cols in ORIENTATION.items():
        for suffix in ("", "1"):
            names = [c + suffix for c in cols]
            if all(n in header for n in names):
                found.append((kind, names))
    if len(found) > 1:
        raise DataError(f"several orientation column sets: {', '.join(','.join(f[1]) for f in found)}")
    return found[0] if found else None


def keys(header: list[str], columns: dict[str, str] | None, robot) -> list[str]:
    """calib's key of every header column, the mapping applied.

    Raises:
        DataError: a key calib does not know, a mapped name not in the header, two keys on one
            column, a key both mapped and present as a header name.
    """
    keys = list(header)
    if not columns:
        return keys
    known = {k + s for cols in ORIENTATION.values() for k in cols for s in ("", "1")}
    known |= {*POSITION_STD, *(c for cols in ORIENTATION_STD for c in cols), "point", SESSION, DAY, *PAYLOAD}
    joints = set(robot.joint_names) if robot is not None else set()
    unknown = [k for k in columns if not (POINT.match(k) or k in known or k in joints)]
    if unknown:
        valid = "x, y, z (x1, y1, z1, ...), qx, qy, qz, qw, rx, ry, rz, phix, phiy, phiz, x_std, y_std, z_std, " \
                "rx_std, ry_std, rz_std, phix_std, phiy_std, phiz_std, session, day, " + ", ".join(PAYLOAD) + (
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
