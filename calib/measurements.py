"""Measurement campaigns: joint values and what the instrument measured at each of them.

File format (``.npz``, loaded with ``allow_pickle=False``):

- ``q``: N x n float, joint values in rad (revolute, continuous) or m (prismatic);
- ``joint_names``: n strings, URDF joint names of the columns of ``q``;
- ``position``: N x 3 float, the measured point in the instrument frame [m], or N x K x 3 for K
  markers on the tool (a marker not seen at a pose is a row of NaN: masked, not fatal); and/or
- ``pose``: N x 4 x 4 float, the measured tool frame in the instrument frame (homogeneous, m).

With ``pose`` (and no ``position``), the position measured is the pose's translation.
CSV files are read by :mod:`calib.csvdata` (``load_measurements`` dispatches on the suffix).

Simulated campaigns (``calib simulate``) also store their known truth under ``true_*`` keys.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .exceptions import DataError, InputFileError
from .output import write_file

#: Keys a measurement file may contain besides the required ones.
_TRUTH_PREFIX = "true_"


@dataclass(frozen=True, eq=False)
class Measurements:
    """N joint configurations and the instrument's measurement at each.

    Attributes:
        q: N x n joint values [rad or m], columns named by ``joint_names``.
        joint_names: URDF names of the columns of ``q``.
        position: N x 3 measured point in the instrument frame [m], N x K x 3 for K markers (NaN
            rows for markers not seen), or None.
        pose: N x 4 x 4 measured tool frame in the instrument frame, or None.
        extras: other arrays stored with the campaign (e.g. a simulation's ``true_*`` values).
    """

    q: np.ndarray
    joint_names: tuple[str, ...]
    position: np.ndarray | None = None
    pose: np.ndarray | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        q = np.array(self.q, dtype=float)
        if q.ndim != 2:
            raise DataError(f"q must be a 2-D array (N x n joints), got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            bad = np.argwhere(~np.isfinite(q))[0]
            raise DataError(f"q contains NaN or inf (first at row {bad[0]}, column {bad[1]})")
        names = tuple(str(n) for n in self.joint_names)
        if len(names) != q.shape[1]:
            raise DataError(f"q has {q.shape[1]} columns but joint_names has {len(names)} names")
        if self.position is None and self.pose is None:
            raise DataError("no measurements: give 'position' (N x 3) or 'pose' (N x 4 x 4)")
        pos = None if self.position is None else np.array(self.position, dtype=float)
        if pos is not None:
            if pos.ndim == 3 and pos.shape[0] == q.shape[0] and pos.shape[2] == 3 and pos.shape[1] >= 1:
                nan = np.isnan(pos)
                partial = nan.any(axis=2) & ~nan.all(axis=2)
                if partial.any() or np.isinf(pos).any():
                    bad = np.argwhere(partial | np.isinf(pos).any(axis=2))[0]
                    raise DataError(f"position: marker {bad[1] + 1} at row {bad[0]} is partly NaN or inf "
                                    "(a missing marker is a whole row of NaN)")
                if nan.all(axis=2).all(axis=1).any():
                    row = int(np.argmax(nan.all(axis=2).all(axis=1)))
                    raise DataError(f"position: no marker seen at row {row}; leave that pose out")
                if nan.all(axis=2).all(axis=0).any():
                    raise DataError(f"position: marker {int(np.argmax(nan.all(axis=2).all(axis=0))) + 1} is never seen")
            elif pos.shape != (q.shape[0], 3):
                raise DataError(
                    f"position must be N x 3 (or N x K x 3 markers) with N = {q.shape[0]} rows of q, got {pos.shape}"
                )
            elif not np.all(np.isfinite(pos)):
                raise DataError(f"position contains NaN or inf (row {np.argwhere(~np.isfinite(pos))[0][0]})")
        pose = None if self.pose is None else np.array(self.pose, dtype=float)
        if pose is not None:
            if pose.shape != (q.shape[0], 4, 4):
                raise DataError(f"pose must be N x 4 x 4 with N = {q.shape[0]}, got {pose.shape}")
            if not np.all(np.isfinite(pose)):
                raise DataError("pose contains NaN or inf")
        for a in (q, pos, pose):
            if a is not None:
                a.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "pose", pose)

    def __len__(self) -> int:
        return self.q.shape[0]

    @property
    def n_markers(self) -> int:
        """Number of measured points on the tool (1 for N x 3 positions and for poses)."""
        return 1 if self.position is None or self.position.ndim == 2 else self.position.shape[1]

    @property
    def markers(self) -> np.ndarray:
        """Measured points N x K x 3 [m] (NaN rows: not seen); the pose translation for poses."""
        if self.position is None:
            return self.pose[:, None, :3, 3]
        return self.position if self.position.ndim == 3 else self.position[:, None, :]

    @property
    def points(self) -> np.ndarray:
        """Measured point positions N x 3 [m] (the translation of ``pose`` for pose data; for
        several markers, the first one, NaN where it was not seen)."""
        return self.markers[:, 0, :]

    def subset(self, rows: np.ndarray) -> Measurements:
        """The campaign restricted to the given rows (indices or boolean mask)."""
        return Measurements(
            q=self.q[rows],
            joint_names=self.joint_names,
            position=None if self.position is None else self.position[rows],
            pose=None if self.pose is None else self.pose[rows],
            extras=dict(self.extras),
        )


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file, read with ``allow_pickle=False``.

    Raises:
        InputFileError: missing, unreadable, not an npz, or holding pickled/object arrays.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such file")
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
    ``.csv`` file (:func:`calib.csvdata.load_csv`, which takes ``csv_options``).

    Raises:
        InputFileError: missing, unreadable, not an npz, or holding pickled/object arrays.
        DataError: keys missing or arrays inconsistent.
    """
    path = Path(path)
    if path.suffix.lower() == ".csv":
        from .csvdata import load_csv

        return load_csv(path, **csv_options)
    arrays = read_npz(path)
    for key in ("q", "joint_names"):
        if key not in arrays:
            raise DataError(f"{path}: missing array {key!r} (has: {', '.join(sorted(arrays)) or 'nothing'})")
    names = arrays["joint_names"]
    if names.dtype.kind not in "US" or names.ndim != 1:
        raise DataError(f"{path}: joint_names must be a 1-D array of strings")
    for key in ("q", "position", "pose"):
        if key in arrays and arrays[key].dtype.kind not in "fiu":
            raise DataError(f"{path}: {key} must be numeric, got dtype {arrays[key].dtype}")
    extras = {k: v for k, v in arrays.items() if k.startswith(_TRUTH_PREFIX) or k in ("noise", "seed")}
    try:
        return Measurements(
            q=arrays["q"],
            joint_names=tuple(str(n) for n in names),
            position=arrays.get("position"),
            pose=arrays.get("pose"),
            extras=extras,
        )
    except DataError as e:
        raise DataError(f"{path}: {e}") from e


def save_measurements(path: str | Path, meas: Measurements, force: bool = False) -> None:
    """Write a campaign to ``.npz`` (no pickled arrays), atomically.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is False.
    """
    arrays: dict[str, np.ndarray] = {"q": meas.q, "joint_names": np.array(meas.joint_names, dtype=str)}
    if meas.position is not None:
        arrays["position"] = meas.position
    if meas.pose is not None:
        arrays["pose"] = meas.pose
    arrays.update(meas.extras)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)

    write_file(path, write, force=force)
