"""Measurement campaigns: joint values and what the instrument measured at each of them.

File format (``.npz``, loaded with ``allow_pickle=False``):

- ``q``: N x n float, joint values in rad (revolute, continuous) or m (prismatic);
- ``joint_names``: n strings, URDF joint names of the columns of ``q``;
- ``position``: N x 3 float, the measured point in the instrument frame [m]; or
- ``pose``: N x 4 x 4 float, the measured tool frame in the instrument frame (homogeneous, m).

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
        position: N x 3 measured point in the instrument frame [m], or None.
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
            if pos.shape != (q.shape[0], 3):
                raise DataError(f"position must be N x 3 with N = {q.shape[0]} rows of q, got {pos.shape}")
            if not np.all(np.isfinite(pos)):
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
    def points(self) -> np.ndarray:
        """Measured point positions N x 3 [m] (the translation of ``pose`` for pose data)."""
        if self.position is not None:
            return self.position
        return self.pose[:, :3, 3]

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


def load_measurements(path: str | Path) -> Measurements:
    """Load a campaign from an ``.npz`` file (see the module docstring for the keys).

    Raises:
        InputFileError: missing, unreadable, not an npz, or holding pickled/object arrays.
        DataError: keys missing or arrays inconsistent.
    """
    path = Path(path)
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
