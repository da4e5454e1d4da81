"""Ball-in-socket campaigns as they come: one file per socket, joint angles only.

A folder of placements (or one placement): each placement is a folder holding ``hole_0.csv``,
``hole_1.csv``, ... (any ``*.csv``), one configuration per line, the chain's joint values
comma-separated (rad, m for prismatic joints), no header; lines starting with ``#`` and blank
lines are skipped. Every file is one fixed point (``point_id`` 0, 1, ... in the order placements
then files sort by name); with ``distance``, every pair of files of one placement is that far apart
(a socket plate with two sockets: one row per placement). The result is fixed-point
:class:`calib.data.measurements.Measurements` (``calib sockets`` writes it as ``.npz``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._util import files as inputs
from ..exceptions import DataError, InputFileError
from .measurements import Measurements


def _read_socket(path: Path, n: int) -> np.ndarray:
    """The configurations of one socket file (k x n) [rad or m]."""
    text = inputs.read_text(path, inputs.MAX_DATA_BYTES)
    rows = []
    for line_no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split(",")
        if len(parts) != n:
            raise DataError(f"{path}: line {line_no} has {len(parts)} values, expected {n} joint values")
        try:
            v = [float(p) for p in parts]
        except ValueError:
            raise DataError(f"{path}: line {line_no} is not {n} numbers: {s[:60]!r}") from None
        if not np.all(np.isfinite(v)):
            raise DataError(f"{path}: line {line_no} contains NaN or inf")
        rows.append(v)
    if len(rows) < 2:
        raise DataError(f"{path}: {len(rows)} configuration(s); a fixed point needs at least 2")
    return np.array(rows)


def _socket_files(folder: Path) -> list[Path]:
    """The ``.csv`` files of ``folder`` (the suffix in any case: ``HOLE_0.CSV`` too), sorted by name."""
    return sorted(p for p in folder.iterdir() if p.suffix.lower() == ".csv" and p.is_file())


def placements(folder: str | Path) -> list[tuple[str, list[Path]]]:
    """``(name, socket files)`` of every placement of ``folder``: the folder itself when it holds
    ``.csv`` files (suffix in any case), else each sub-folder that does, sorted by name.

    Raises:
        InputFileError: no such folder, no socket file in it, or both socket files and placement
            folders (a stray file would make every placement be ignored).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(folder, "no such folder of socket files")
    own = _socket_files(folder)
    out = [(d.name, _socket_files(d)) for d in sorted(folder.iterdir()) if d.is_dir()]
    out = [(name, files) for name, files in out if files]
    if own and out:
        raise InputFileError(folder, f"holds both socket files ({', '.join(f.name for f in own[:3])}) and placement "
                             f"folders of them ({', '.join(name for name, _ in out[:3])}): give one placement's "
                             "folder, or move the loose files into a placement folder of their own")
    if own:
        return [(folder.name, own)]
    if not out:
        raise InputFileError(folder, "holds no socket files (*.csv, one configuration per line), nor folders "
                             "of them (one per placement)")
    return out


def load_sockets(folder: str | Path, joint_names: list[str] | tuple[str, ...],
                 distance: float | None = None) -> Measurements:
    """Fixed-point measurements from socket files (module docstring).

    Args:
        folder: one placement's folder, or a folder of placement folders.
        joint_names: the names of the files' columns (the chain's joints, in order).
        distance: known distance [m] between the sockets of one placement (default: none).

    Raises:
        InputFileError: missing folder or unreadable file.
        DataError: a line with the wrong number of values, a file with fewer than 2 lines, a
            distance that is not > 0.
    """
    if distance is not None and not (np.isfinite(distance) and distance > 0):
        raise DataError(f"socket distance must be a number > 0 [m], got {distance}")
    q, ids, dist, extras_names = [], [], [], []
    k = 0
    for name, files in placements(folder):
        first = k
        for f in files:
            Q = _read_socket(f, len(joint_names))
            q.append(Q)
            ids += [k] * len(Q)
            extras_names.append(f"{name}/{f.name}")
            k += 1
        if distance is not None:
            dist += [[a, b, distance] for a in range(first, k) for b in range(a + 1, k)]
    return Measurements(
        q=np.vstack(q), joint_names=tuple(joint_names), point_id=np.array(ids),
        distances=np.array(dist) if dist else None,
        extras={"point_names": np.array(extras_names, dtype=str)},
    )
