"""Joint values and target points from a CSV: what ``calib compensate --targets`` /
``--nominal-joints`` and ``calib plan --measured`` read from a ``.csv`` as they read an ``.npz``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..exceptions import DataError
from .columns import ORIENTATION, ORIENTATION_STD, PAYLOAD, POINT, POSITION_STD, SESSION
from .csvread import _header, _no_empty_cells, _numbers
from .dialect import read_rows


def load_table(path: str | Path) -> dict[str, np.ndarray]:
    """Joint values and, when present, target points from a CSV (m and rad; dialect sniffed): what
    ``calib compensate --targets``/``--nominal-joints`` and ``calib plan --measured`` read from a
    ``.csv`` as they read the arrays of an ``.npz``.

    Columns: ``x, y, z`` (the points, instrument frame [m]); ``payload_mass, payload_x, payload_y,
    payload_z`` (kg, m: what the tool carries at each target); calib's other measurement columns
    (orientation, std, ``session``) are left out; every other column is a joint, by URDF name.

    Returns:
        ``{"q": N x n, "joint_names": n names, "position": N x 3, "payload": N x 4}``, each only
        when present.

    Raises:
        InputFileError: unreadable, not UTF-8 or not CSV.
        DataError: no data row, repeated names, cells that are not numbers (file line and column).
    """
    path = Path(path)
    rows, lines, dialect = read_rows(path)
    header, keys = _header(path, rows, lines, None, None)
    measured = {"point", SESSION, *POSITION_STD, *(c for cs in ORIENTATION_STD for c in cs),
                *(k + s for cs in ORIENTATION.values() for k in cs for s in ("", "1"))}
    point = [keys.index(a) for a in "xyz" if a in keys]
    load = [keys.index(a) for a in PAYLOAD if a in keys]
    joints = [i for i, k in enumerate(keys) if k not in measured and k not in PAYLOAD and not POINT.match(k)]
    values = _numbers(path, rows, lines, header, sorted(point + joints + load), dialect)
    _no_empty_cells(path, rows, joints + point + load, lines[1:], header)
    if load and len(load) != len(PAYLOAD):
        raise DataError(f"{path}: a payload needs the four columns {', '.join(PAYLOAD)}; header: {', '.join(header)}")
    out: dict[str, np.ndarray] = {}
    if joints:
        out["q"] = values[:, joints]
        out["joint_names"] = np.array([keys[i] for i in joints], dtype=str)
    if point:
        if len(point) != 3:
            raise DataError(f"{path}: the target points need the columns x, y, z; header: {', '.join(header)}")
        out["position"] = values[:, point]
    if load:
        out["payload"] = values[:, load]
    return out
