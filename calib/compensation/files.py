"""What compensation reads and writes: targets and nominal trajectories (``.npz`` or ``.csv``), and
the corrected joint commands (:class:`CompensationResult`, an ``.npz``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._util.output import npz_mark, write_file
from ..data.npz import read_npz
from ..exceptions import DataError


@dataclass(frozen=True, eq=False)
class CompensationResult:
    """Corrected joint commands, one row per target (arrays are read-only).

    Attributes:
        q: N x n corrected joint values [rad or m], columns ``joint_names``; within the limits.
        joint_names: URDF joint names of the columns.
        target: N x 3 targets of the measured point, instrument frame [m].
        converged: N bool, the calibrated model reaches the target within ``tolerance``.
        residual: N, distance (over the compensated instrument axes) the calibrated model predicts
            between the point at ``q`` and the target [m] (what is left; > tolerance when not
            converged).
        iterations: N accepted IK iterations.
        at_limit: N bool, a joint sits on one of its limits at ``q``.
        seed: N x n joint values the IK started from (the first attempt, for targets solved with
            random restarts).
        tolerance: the convergence tolerance [m].
        tolerance_source: how it was chosen (e.g. ``"the calibration's noise estimate"``).
        warnings: what may make the commands wrong (one line each): the calibration's joint-space
            terms used beyond what its campaign covered (:meth:`calib.Calibration.extrapolation`).
    """

    q: np.ndarray
    joint_names: tuple[str, ...]
    target: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    at_limit: np.ndarray
    seed: np.ndarray
    tolerance: float
    tolerance_source: str = "given"
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("q", "target", "converged", "residual", "iterations", "at_limit", "seed"):
            getattr(self, name).setflags(write=False)

    def __len__(self) -> int:
        return self.q.shape[0]

    @property
    def all_converged(self) -> bool:
        return bool(self.converged.all())

    @property
    def failed(self) -> np.ndarray:
        """Indices of the targets not reached."""
        return np.flatnonzero(~self.converged)

    def report(self, limit: int = 20) -> str:
        """One summary line, then one line per target not reached (at most ``limit``)."""
        from .._util.text import length

        n, f = len(self), len(self.failed)
        ok = self.residual[self.converged]
        tol = f"tolerance {length(self.tolerance, 3)}, {self.tolerance_source}"
        done = f"{n - f} converged (max residual {length(ok.max(), 3)})" if len(ok) else "none converged"
        miss = f", {f} not reached (largest miss {length(self.residual[self.failed].max(), 3)})" if f else \
            ", all reached"
        lines = [f"compensated {n} targets ({tol}): {done}{miss}"]
        for i in self.failed[:limit]:
            why = ", a joint at its limit" if self.at_limit[i] else ""
            lines.append(f"  target {i}: not reached, {length(self.residual[i], 3)} left{why}")
        if f > limit:
            lines.append(f"  ... and {f - limit} more")
        return "\n".join(lines)

    def save(self, path: str | Path, force: bool = False) -> Path:
        """Write ``commands.npz`` (no pickled arrays), atomically.

        Raises:
            OutputExistsError: ``path`` exists and ``force`` is False.
        """
        arrays = {
            "q": self.q,
            "joint_names": np.array(self.joint_names, dtype=str),
            "converged": self.converged,
            "residual": self.residual,
            "iterations": self.iterations,
            "at_limit": self.at_limit,
            "position": self.target,
            "tolerance": np.array(self.tolerance),
        }

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays, **npz_mark(arrays, kind="commands"))

        return write_file(path, write, force=force, kind="commands")


def load_joint_targets(path: str | Path, require_q: bool = False):
    """Read a targets or nominal-trajectory ``.npz`` (``allow_pickle=False``), or a ``.csv`` with the
    same content as columns (:func:`calib.data.tables.load_table`: ``x, y, z`` and the joints by name).

    Keys: ``position`` (N x 3 [m], instrument frame; required unless ``require_q``), ``q`` (N x n
    [rad or m]) with ``joint_names`` (n strings); ``q`` is required with ``require_q``.

    Returns:
        (q or None, joint_names or None, position or None).

    Raises:
        InputFileError: missing, unreadable, not an npz, or holding pickled/object arrays.
        DataError: keys missing or arrays of the wrong type or shape.
    """
    path = Path(path)
    if path.suffix.lower() == ".csv":  # the same keys, from a CSV's columns
        from .._util.files import MAX_DATA_BYTES, regular_file
        from ..data.tables import load_table

        arrays = load_table(regular_file(path, MAX_DATA_BYTES))
    else:
        arrays = read_npz(path)
    has = ", ".join(sorted(arrays)) or "nothing"
    required = ("q", "joint_names") if require_q else ("position",)
    for key in required:
        if key not in arrays:
            raise DataError(f"{path}: missing array {key!r} (has: {has})")
    if ("q" in arrays) != ("joint_names" in arrays):
        raise DataError(f"{path}: 'q' and 'joint_names' go together (has: {has})")
    for key in ("q", "position"):
        if key in arrays and arrays[key].dtype.kind not in "fiu":
            raise DataError(f"{path}: {key} must be numeric, got dtype {arrays[key].dtype}")
    names = None
    if "joint_names" in arrays:
        a = arrays["joint_names"]
        if a.dtype.kind not in "US" or a.ndim != 1:
            raise DataError(f"{path}: joint_names must be a 1-D array of strings")
        names = tuple(str(n) for n in a)
    try:
        q = _joint_values(arrays["q"], names, None) if "q" in arrays else None
        pos = arrays.get("position")
        if pos is not None:
            pos = np.asarray(pos, dtype=float)
            if pos.ndim != 2 or pos.shape[1] != 3:
                raise DataError(f"position must be N x 3 (one row per row of q), got shape {pos.shape}")
            if q is not None and pos.shape[0] != q.shape[0]:
                raise DataError(f"q has {q.shape[0]} rows but position {pos.shape[0]}: give one row of q (the "
                                "seed) per target")
    except DataError as e:
        raise DataError(f"{path}: {e}") from e
    return q, names, pos


def load_target_payload(path: str | Path) -> tuple[np.ndarray | None, list[str]]:
    """The payload (N x 4: mass [kg], centre of mass [m] in the tool link's frame) of a targets or
    nominal-trajectory file (the ``.npz`` array ``payload``, the CSV columns ``payload_mass ..
    payload_z``), or None; and the arrays of an ``.npz`` that look like a payload misnamed
    (``payloads``, ``payload_mass``, ``mass``: they are not read).

    Raises:
        InputFileError: unreadable.
    """
    if Path(path).suffix.lower() == ".csv":
        from .._util.files import MAX_DATA_BYTES, regular_file
        from ..data.tables import load_table

        return load_table(regular_file(Path(path), MAX_DATA_BYTES)).get("payload"), []
    arrays = read_npz(path)
    misnamed = sorted(k for k in arrays if k != "payload" and ("payload" in k.lower() or k.lower() in MASS_NAMES))
    return arrays.get("payload"), misnamed


#: Array names that look like a payload's mass (``load_target_payload``).
MASS_NAMES = ("mass", "masses", "load", "loads", "com")


def _joint_values(q, joint_names, n_rows: int | None) -> np.ndarray:
    q = np.array(q, dtype=float)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2:
        raise DataError(f"joint values must be N x n, got shape {q.shape}")
    if joint_names is not None and q.shape[1] != len(joint_names):
        raise DataError(f"joint values have {q.shape[1]} columns but joint_names has {len(joint_names)} names")
    if n_rows is not None and q.shape[0] != n_rows:
        raise DataError(f"joint values have {q.shape[0]} rows but there are {n_rows} targets")
    if not np.all(np.isfinite(q)):
        row = int(np.argwhere(~np.isfinite(q))[0][0])
        raise DataError(f"joint values contain NaN or inf (row {row + 1}, index {row})")
    return q
