"""Where the accuracy is wanted (``calib plan --targets``) and which configurations to measure
(``calib simulate --joints``): joint configurations, or tool positions turned into configurations.

Files (m and rad, like every calib file):

- ``.npz``: ``q`` (N x n [rad or m]) with ``joint_names`` (n strings): configurations (a plan, a
  measurement file, compensated commands); or ``position`` (N x 3 [m]) alone: tool positions in
  the robot base frame;
- ``.csv`` with a header (``,``, ``;`` or tab, decimal point or comma: :func:`calib.data.dialect.sniff`):
  columns named after the robot's joints give configurations; without joint columns, ``x, y, z``
  give tool positions in the robot base frame. Other columns are ignored (and listed).

A file with both configurations and positions is read as configurations (a measurement file's
positions are in the instrument frame).

**Positions to configurations.** :func:`configurations_from_positions` solves the position IK of
the measured point (:class:`calib.compensation.ik.PointIK`: damped least squares, joint limits
honoured) at the planning geometry, every target seeded from one configuration (``calib plan``:
``--home``, default mid-range), so that a redundant arm (a 6-joint arm has 3 free joints for a
position) stays on the seed's branch, nearest it; a target the seed does not reach is solved again
from :data:`RESTARTS` random seeds within the limits. A target no seed reaches (within
:data:`IK_ACCEPT`) is refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..compensation.ik import PointIK
from ..data.dialect import read_rows
from ..data.npz import read_npz
from ..exceptions import DataError, JointLimitError
from ..model.evaluator import KinematicEvaluator
from ..robot import Robot
from .design import Geometry

#: IK tolerance on the distance to a target position [m], and the distance accepted as reached.
IK_TOL = 1e-10
IK_ACCEPT = 1e-7
#: Random restarts for a target position the seed does not reach.
RESTARTS = 8
#: Joint values may exceed the limits by this much [rad or m] (round-off of the user's files).
LIMIT_TOL = 1e-9


@dataclass(frozen=True)
class TargetFile:
    """What a targets or joints file holds.

    Attributes:
        path: the file.
        q: joint values (N x n) [rad or m], columns ``joint_names``; None for positions.
        joint_names: the columns of ``q``.
        position: tool positions (N x 3) [m], robot base frame; None for configurations.
        ignored: CSV header names that are neither joints nor x, y, z.
        measured: the file also holds measured positions or poses with its configurations (a
            measurement file: ``calib plan --measured`` identifies its geometry).
    """

    path: Path
    q: np.ndarray | None = None
    joint_names: tuple[str, ...] | None = None
    position: np.ndarray | None = None
    ignored: tuple[str, ...] = field(default=())
    measured: bool = False

    def __len__(self) -> int:
        return len(self.q if self.q is not None else self.position)


def _finite(a: np.ndarray, path: Path, what: str) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        row = int(np.argwhere(~np.isfinite(a))[0][0])
        raise DataError(f"{path}: {what} contain NaN or inf (row {row + 1}, index {row})")
    return a


def _from_npz(path: Path) -> TargetFile:
    arrays = read_npz(path)
    has = ", ".join(sorted(arrays)) or "nothing"
    if "q" in arrays or "joint_names" in arrays:
        if not ("q" in arrays and "joint_names" in arrays):
            raise DataError(f"{path}: 'q' and 'joint_names' go together (has: {has})")
        names, q = arrays["joint_names"], arrays["q"]
        if names.dtype.kind not in "US" or names.ndim != 1:
            raise DataError(f"{path}: joint_names must be a 1-D array of strings")
        if q.dtype.kind not in "fiu" or q.ndim != 2 or q.shape[1] != len(names) or len(q) == 0:
            raise DataError(f"{path}: q must be a numeric N x {len(names)} array (one column per joint name, "
                            f"N >= 1), got {q.dtype} of shape {q.shape}")
        return TargetFile(path, q=_finite(q.astype(float), path, "joint values"),
                          joint_names=tuple(str(n) for n in names), measured="position" in arrays or "pose" in arrays)
    if "position" in arrays:
        p = arrays["position"]
        if p.dtype.kind not in "fiu" or p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
            raise DataError(f"{path}: position must be a numeric N x 3 array [m] (N >= 1), got {p.dtype} "
                            f"of shape {p.shape}")
        return TargetFile(path, position=_finite(p.astype(float), path, "positions"))
    raise DataError(f"{path}: needs q and joint_names (configurations) or position (tool positions in the "
                    f"robot base frame, N x 3 [m]); has: {has}")


def _table(path: Path):
    """Header, data rows (cells as text), their file line numbers and the dialect of a CSV file
    (comments and blank lines left out)."""
    rows, lines, dialect = read_rows(path)
    if len(rows) < 2:
        raise DataError(f"{path}: needs a header row and at least one data row")
    header = [c.strip() for c in rows[0]]
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise DataError(f"{path}: repeated column names in the header (line {lines[0]}): {', '.join(dup)}")
    for r, line in zip(rows[1:], lines[1:], strict=True):
        if len(r) != len(header):
            raise DataError(f"{path}: line {line} has {len(r)} cells, the header (line {lines[0]}) {len(header)} "
                            f"(read with {dialect.describe()})")
    return header, rows[1:], lines[1:], dialect


def _from_csv(path: Path, robot: Robot) -> TargetFile:
    header, rows, lines, dialect = _table(path)
    joints = set(robot.joint_names)
    jcols = [c for c, h in enumerate(header) if h in joints]
    pcols = [header.index(a) for a in "xyz" if a in header]
    used = jcols or (pcols if len(pcols) == 3 else [])
    if not used:
        raise DataError(f"{path}: no joint columns (named as the robot's joints: {', '.join(robot.chain_names)}) "
                        f"and no x, y, z columns; header: {', '.join(header)}")
    values = np.empty((len(rows), len(used)))
    for i, (r, line) in enumerate(zip(rows, lines, strict=True)):
        for k, c in enumerate(used):
            try:
                values[i, k] = dialect.number(r[c])
            except ValueError as e:
                why = str(e) if "decimal mark" in str(e) else f"{r[c].strip()!r} is not a number"
                raise DataError(f"{path}: line {line}, column {c + 1} ({header[c]!r}): {why} "
                                f"({dialect.describe()})") from None
            if not np.isfinite(values[i, k]):
                raise DataError(f"{path}: line {line}, column {c + 1} ({header[c]!r}): empty, NaN or inf")
    ignored = tuple(h for c, h in enumerate(header) if c not in used)
    if jcols:
        return TargetFile(path, q=values, joint_names=tuple(header[c] for c in jcols), ignored=ignored,
                          measured=len(pcols) == 3)
    return TargetFile(path, position=values, ignored=ignored)


def read_targets(path: str | Path, robot: Robot) -> TargetFile:
    """Read a targets or joints file (module docstring): ``.csv`` by its name, else ``.npz``.

    Raises:
        InputFileError: missing, unreadable, not a regular file, too large, not an npz / CSV.
        DataError: neither configurations nor positions, wrong shapes, non-finite values, a CSV
            cell that is not a number (line and column named).
    """
    path = Path(path)
    return _from_csv(path, robot) if path.suffix.lower() == ".csv" else _from_npz(path)


def chain_values(robot: Robot, joint_names, q: np.ndarray) -> np.ndarray:
    """The chain joints' columns of ``q`` (N x n, named by ``joint_names``), in chain order.

    Raises:
        UnknownJointError: a name is not a joint of the robot, or is repeated.
        DataError: a chain joint is missing, or the shapes disagree.
    """
    names = robot.check_joint_names(joint_names)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[1] != len(names):
        raise DataError(f"q has {q.shape[1]} columns but there are {len(names)} joint names")
    missing = [n for n in robot.chain_names if n not in names]
    if missing:
        raise DataError(f"the poses do not give the chain joint(s) {', '.join(map(repr, missing))}")
    return q[:, [names.index(n) for n in robot.chain_names]]


def check_limits(robot: Robot, q: np.ndarray, what: str = "row") -> np.ndarray:
    """``q`` (N x n_chain) if every bounded chain joint is within its limits (continuous joints
    are not bounded).

    Raises:
        JointLimitError: naming the joint, the value and the row.
    """
    lo, hi = robot.joint_limits(robot.chain_names)
    bounded = np.array([j.kind != "continuous" for j in robot.chain])
    out = bounded & ((q < lo - LIMIT_TOL) | (q > hi + LIMIT_TOL))
    if out.any():
        i, c = np.argwhere(out)[0]
        unit = "m" if robot.chain[c].kind == "prismatic" else "rad"
        raise JointLimitError(robot.chain_names[c], q[i, c], lo[c], hi[c], unit=unit,
                              where=f"{what} {i + 1} (index {i})")
    return q


def configurations_from_positions(robot: Robot, geometry: Geometry, positions: np.ndarray,
                                  seed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chain configurations that put the measured point on each position (module docstring).

    Args:
        robot: the nominal robot.
        geometry: the robot's geometry (joint errors, tool point) for the IK.
        positions: N x 3 tool positions in the robot base frame [m].
        seed: chain joint values (n_chain) every target's IK starts from.

    Returns:
        The configurations (N x n_chain) [rad or m] and the distances left (N) [m].

    Raises:
        DataError: targets that no seed reaches within the joint limits (the first named).
    """
    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    if positions.ndim != 2 or positions.shape[1] != 3 or not np.all(np.isfinite(positions)):
        raise DataError(f"target positions must be N x 3 finite numbers [m], got shape {positions.shape}"
                        + ("" if positions.ndim != 2 or positions.shape[1] != 3 else " with NaN or inf"))
    ev = KinematicEvaluator(robot)
    ev.set_parameters(geometry.parameters, pin.SE3.Identity())
    names = [n for n in robot.chain_names if n not in robot.mimics]
    ik = PointIK(ev.model, ev.frame_id, pin.SE3.Identity(), names, "xyz", mimics=robot.mimics)
    s = np.asarray(seed, dtype=float)[[robot.chain_names.index(n) for n in names]]
    q, ok, err, _, _ = ik.solve_many(positions, s, tol=IK_TOL, accept=IK_ACCEPT)
    for i in np.flatnonzero(~ok):
        q[i], ok[i], err[i], _, _ = ik.solve_with_restarts(positions[i], s, IK_TOL, restarts=RESTARTS,
                                                           rng_seed=int(i), accept=IK_ACCEPT)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        i = int(bad[0])
        from .._util.text import length

        raise DataError(f"{len(bad)} of {len(positions)} target positions cannot be reached within the joint limits "
                        f"(first: target {i + 1} at {np.round(positions[i], 4).tolist()} m, {length(err[i], 3)} away "
                        "at best); remove them, or give configurations")
    given = {n: q[:, c] for c, n in enumerate(names)}
    given.update(robot.mimic_values(given, len(q)))
    return np.column_stack([given[n] for n in robot.chain_names]), err
