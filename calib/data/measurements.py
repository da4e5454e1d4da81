"""A measurement campaign in memory: joint values and what the instrument measured at each of them
(:class:`Measurements`), with the checks every campaign passes whatever it was read from.

Files are read and written by :mod:`calib.data.npz` (``.npz``) and :mod:`calib.data.csvread` (CSV);
both build this class, which imports neither.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..exceptions import DataError
from .corners import CornerObservations

#: A measured pose's rotation must satisfy max |R^T R - I| <= POSE_TOL and det R > 0, its bottom
#: row be (0, 0, 0, 1) within POSE_TOL.
POSE_TOL = 1e-6
#: Extras with one row per pose (N x 3): per-measurement standard deviations a CSV may carry
#: (they weigh the fit's rows); :meth:`Measurements.subset` takes their rows.
PER_POSE_EXTRAS = ("position_std", "orientation_std")
#: Poses a session needs at least: its instrument frame is registered from its own poses (Kabsch).
MIN_SESSION_POSES = 3


def spreadsheet_column(c: int) -> str:
    """Column number (1-based) as a spreadsheet names it: 1 -> A, 27 -> AA."""
    name = ""
    while c > 0:
        c, r = divmod(c - 1, 26)
        name = chr(65 + r) + name
    return name


#: Smallest float width accepted [bytes]: float16 keeps about 3 significant digits (steps of
#: 1e-3 rad near 1 rad: half a millimetre at the tool of a 0.5 m arm), float32 about 7 (0.1 um).
MIN_FLOAT_BYTES = 4
#: Smallest per-measurement std accepted [m or rad]: no instrument measures a point to a nanometre
#: (laser trackers: 10-30 um); below it a std is a placeholder or a unit mistake, and its weight
#: (sigma_ref / sigma) would swamp every other row.
MIN_STD = 1e-9
#: Two ``distances`` rows of the same pair may differ by this much [m] (round-off of the files).
DISTANCE_TOL = 1e-9


def check_precision(key: str, a) -> None:
    """Refuse a float array narrower than :data:`MIN_FLOAT_BYTES` (float16): converting it to
    float64 cannot bring back the digits it lost.

    Raises:
        DataError: naming the array and what to do.
    """
    dt = getattr(a, "dtype", None)
    if dt is not None and dt.kind == "f" and dt.itemsize < MIN_FLOAT_BYTES:
        raise DataError(f"{key} is {dt.name} (about 3 significant digits: 1e-3 rad steps near 1 rad, half a millimetre "
                        "at the tool of a 0.5 m arm); save it from the original values as float64 (or float32)")


@dataclass(frozen=True, eq=False)
class Measurements:
    """N joint configurations and the instrument's measurement at each.

    Attributes:
        q: N x n joint values [rad or m], columns named by ``joint_names``.
        joint_names: URDF names of the columns of ``q``.
        position: N x 3 measured point in the instrument frame [m], N x K x 3 for K markers (NaN
            rows for markers not seen), or None.
        pose: N x 4 x 4 measured tool frame in the instrument frame, or None.
        extras: other arrays stored with the campaign (e.g. a simulation's ``true_*`` values; the
            per-pose :data:`PER_POSE_EXTRAS`: ``position_std`` N x 3 [m], ``orientation_std`` N x 3
            [rad], the instrument's standard deviations of each measurement, which weigh the fit).
        lines: for a campaign read from a text file, the file line (1-based, as an editor or a
            spreadsheet shows it) of every pose; errors and warnings name poses by it.
        columns: for such a file, the column (1-based) of every header name (calib's key for a
            mapped column).
        ignored_columns: for such a file, the header names left out (neither measurement nor joint).
        point_id: fixed-point data: N integers, one per pose; poses sharing an id put the
            measured point at the same unknown point (at least 2 poses per id). No ``position``
            or ``pose`` then.
        distances: with ``point_id``, optional K x 3 rows ``(id_a, id_b, d)``: the known distance
            d [m] between fixed points id_a and id_b.
        session: optional N session labels (ints or strings, stored as given): poses measured
            with the same instrument placement (and probe mount) share one; at least
            :data:`MIN_SESSION_POSES` per session. Not with fixed-point data (no instrument).
        day: optional N day labels (ints or strings, stored as given; numpy dates as their calendar
            date ``YYYY-MM-DD``): the day every pose was measured on, within one instrument frame
            (the model choice leaves each day out, :mod:`calib.identification.selection.folds`); any
            number of poses a day. Not with fixed-point data.
        payload: optional N x 4, the payload on the tool link at every pose: mass [kg] and centre
            of mass x, y, z [m] in the tool link's frame (the joints' compliance under it,
            :mod:`calib.model.jointterms`).
        corners: camera data: the board's corners detected in every image
            (:class:`calib.data.corners.CornerObservations`); ``pose`` then holds each image's PnP board
            pose (the identification's start), and the fit is of the corners' pixels.

    Errors and warnings name a pose as :meth:`where` does: ``line 7`` for a CSV, ``pose 6
    (index 5)`` for arrays; a joint as :meth:`joint_column` does.
    """

    q: np.ndarray
    joint_names: tuple[str, ...]
    position: np.ndarray | None = None
    pose: np.ndarray | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    lines: tuple[int, ...] | None = None
    columns: dict[str, int] | None = None
    ignored_columns: tuple[str, ...] = ()
    point_id: np.ndarray | None = None
    distances: np.ndarray | None = None
    session: np.ndarray | None = None
    payload: np.ndarray | None = None
    corners: CornerObservations | None = None
    day: np.ndarray | None = None

    def where(self, row: int) -> str:
        """The pose at (0-based) ``row`` as the user finds it: ``line L`` of the CSV file, else
        ``pose row+1 (index row)``."""
        if self.lines is not None and 0 <= row < len(self.lines):
            return f"line {self.lines[row]}"
        return f"pose {row + 1} (index {row})"

    def joint_column(self, col: int) -> str:
        """Joint column ``col`` (0-based among the joints) as the user finds it: ``column 8
        (H, joint2)`` in a CSV, else ``joint 'joint2'``."""
        name = self.joint_names[col]
        if self.columns and name in self.columns:
            c = self.columns[name]
            return f"column {c} ({spreadsheet_column(c)}, {name})"
        return f"joint {name!r}"

    def __post_init__(self) -> None:
        for key in ("q", "position", "pose", "distances"):
            check_precision(key, getattr(self, key))
        q = np.array(self.q, dtype=float)
        if q.ndim != 2:
            raise DataError(f"q must be a 2-D array (N x n joints), got shape {q.shape}")
        names = tuple(str(n) for n in self.joint_names)
        object.__setattr__(self, "joint_names", names)
        if self.lines is not None and len(self.lines) != q.shape[0]:
            raise DataError(f"lines: {len(self.lines)} line numbers for {q.shape[0]} poses")
        for k in PER_POSE_EXTRAS:
            if k in self.extras:
                _check_std(self, k, self.extras[k], q.shape[0])
        if len(names) != q.shape[1]:
            raise DataError(f"q has {q.shape[1]} columns but joint_names has {len(names)} names")
        if not np.all(np.isfinite(q)):
            bad = np.argwhere(~np.isfinite(q))[0]
            raise DataError(f"q contains NaN or inf (first at {self.where(int(bad[0]))}, "
                            f"{self.joint_column(int(bad[1]))})")
        for key in ("session", "day"):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _checked_labels(self, key, q.shape[0]))
        if self.payload is not None:
            object.__setattr__(self, "payload", _checked_payload(self.payload, q.shape[0]))
        if self.point_id is not None or self.distances is not None:
            self._check_fixed_points(q.shape[0])
        elif self.position is None and self.pose is None:
            raise DataError("no measurements: give 'position' (N x 3), 'pose' (N x 4 x 4) or 'point_id' (N ids)")
        pos = None if self.position is None else np.array(self.position, dtype=float)
        if pos is not None:
            if pos.ndim == 3 and pos.shape[0] == q.shape[0] and pos.shape[2] == 3 and pos.shape[1] >= 1:
                nan = np.isnan(pos)
                partial = nan.any(axis=2) & ~nan.all(axis=2)
                if partial.any() or np.isinf(pos).any():
                    bad = np.argwhere(partial | np.isinf(pos).any(axis=2))[0]
                    raise DataError(f"position: marker {bad[1] + 1} at {self.where(int(bad[0]))} is partly NaN "
                                    "or inf (a missing marker is a whole row of NaN)")
                if nan.all(axis=2).all(axis=1).any():
                    row = int(np.argmax(nan.all(axis=2).all(axis=1)))
                    raise DataError(f"position: no marker seen at {self.where(row)}; leave that pose out")
                if nan.all(axis=2).all(axis=0).any():
                    raise DataError(f"position: marker {int(np.argmax(nan.all(axis=2).all(axis=0))) + 1} is never seen")
            elif pos.shape != (q.shape[0], 3):
                raise DataError(
                    f"position must be N x 3 (or N x K x 3 markers) with N = {q.shape[0]} rows of q, got {pos.shape}"
                )
            elif not np.all(np.isfinite(pos)):
                row = int(np.argwhere(~np.isfinite(pos))[0][0])
                raise DataError(f"position contains NaN or inf (at {self.where(row)})")
        pose = None if self.pose is None else np.array(self.pose, dtype=float)
        if pose is not None:
            if pose.shape != (q.shape[0], 4, 4):
                raise DataError(f"pose must be N x 4 x 4 with N = {q.shape[0]}, got {pose.shape}")
            _check_poses(self, pose)
        if self.corners is not None:
            _check_corners(self, q.shape[0], pose)
        for a in (q, pos, pose):
            if a is not None:
                a.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "pose", pose)

    @property
    def session_names(self) -> tuple[str, ...]:
        """The sessions' labels as text, in order of first appearance (one unnamed session without
        ``session``)."""
        if self.session is None:
            return ("",)
        _, first = np.unique(self.session, return_index=True)
        return tuple(str(self.session[i]) for i in np.sort(first))

    @property
    def session_index(self) -> np.ndarray:
        """Per pose, the index of its session in :attr:`session_names` (N ints; zeros without ``session``)."""
        if self.session is None:
            return np.zeros(len(self), int)
        at = {name: k for k, name in enumerate(self.session_names)}
        return np.array([at[str(v)] for v in self.session.tolist()], int)

    def _check_fixed_points(self, n: int) -> None:
        """Check and freeze ``point_id`` and ``distances`` (fixed-point data)."""
        if self.point_id is None:
            raise DataError("distances given without point_id: known distances are between fixed points")
        if self.position is not None or self.pose is not None:
            raise DataError("point_id (fixed-point data) and position/pose are different kinds of data; give one")
        ids = np.asarray(self.point_id)
        if ids.shape != (n,) or ids.dtype.kind not in "iu" and not (
                ids.dtype.kind == "f" and np.all(np.isfinite(ids)) and np.all(ids == np.round(ids))):
            raise DataError(f"point_id must be {n} integers (one per row of q), got shape {ids.shape}, "
                            f"dtype {ids.dtype}")
        ids = ids.astype(np.int64)
        uniq, counts = np.unique(ids, return_counts=True)
        if (counts < 2).any():
            i = int(uniq[np.argmax(counts < 2)])
            raise DataError(f"point_id {i} has 1 configuration ({self.where(int(np.flatnonzero(ids == i)[0]))}); "
                            "a fixed point needs at least 2")
        if len(uniq) < 2 and self.distances is not None:
            raise DataError("distances need at least 2 fixed points")
        dist = None
        if self.distances is not None:
            dist = np.array(self.distances, dtype=float)
            if dist.ndim != 2 or dist.shape[1] != 3 or not np.all(np.isfinite(dist)):
                raise DataError(f"distances must be K x 3 finite rows (id_a, id_b, metres), got shape {dist.shape}")
            for k, (a, b, d) in enumerate(dist):
                bad = [v for v in (a, b) if v != round(v) or int(v) not in set(uniq.tolist())]
                if bad:
                    known = ", ".join(str(int(u)) for u in uniq[:10]) + (" ..." if len(uniq) > 10 else "")
                    raise DataError(f"distances row {k + 1}: point id {bad[0]:g} is not a point_id of the data "
                                    f"(ids: {known})")
                if a == b or not d > 0:
                    raise DataError(f"distances row {k + 1}: needs two different ids and a distance > 0, got "
                                    f"{a:g}, {b:g}, {d:g}")
            _check_distance_pairs(dist)
            dist.setflags(write=False)
        ids.setflags(write=False)
        object.__setattr__(self, "point_id", ids)
        object.__setattr__(self, "distances", dist)

    @property
    def kind(self) -> str:
        """``"fixed-point"``, ``"corners"`` (camera data), ``"pose"`` or ``"position"``."""
        return "corners" if self.corners is not None else "fixed-point" if self.point_id is not None else \
            "pose" if self.pose is not None else "position"

    def duplicate_groups(self) -> np.ndarray:
        """A group id per pose (N ints): poses whose joint values and measurements are identical
        (bit for bit, NaN equal to NaN) share one id, the others have their own. Ids are 0, 1, ...
        in order of first appearance. Cross-validation must keep a group in one fold, or a
        duplicated pose in the test fold is predicted by its copy in the training fold."""
        parts = [self.q.reshape(len(self), self.q.shape[1])]
        for a in (self.position, self.pose, None if self.point_id is None else self.point_id[:, None]):
            if a is not None:
                parts.append(np.nan_to_num(a.reshape(len(self), int(np.prod(a.shape[1:]))), nan=np.inf))
        rows = np.ascontiguousarray(np.concatenate(parts, axis=1) + 0.0)  # -0.0 == 0.0
        _, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
        inverse = np.asarray(inverse).reshape(-1)
        order = np.argsort(np.argsort(first))  # unique rows renumbered by first appearance
        return order[inverse]

    def __len__(self) -> int:
        return self.q.shape[0]

    @property
    def n_markers(self) -> int:
        """Number of measured points on the tool (1 for N x 3 positions and for poses)."""
        return 1 if self.position is None or self.position.ndim == 2 else self.position.shape[1]

    @property
    def markers(self) -> np.ndarray:
        """Measured points N x K x 3 [m] (NaN rows: not seen); the pose translation for poses;
        NaN for fixed-point data (nothing is measured: the points are unknowns)."""
        if self.point_id is not None:
            return np.full((len(self), 1, 3), np.nan)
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
            extras={k: v[rows] if k in PER_POSE_EXTRAS else v for k, v in self.extras.items()},
            lines=None if self.lines is None else tuple(np.asarray(self.lines)[rows].tolist()),
            columns=self.columns,
            ignored_columns=self.ignored_columns,
            point_id=None if self.point_id is None else self.point_id[rows],
            distances=self._distances_within(rows),
            session=None if self.session is None else self.session[rows],
            payload=None if self.payload is None else self.payload[rows],
            corners=None if self.corners is None else self.corners.subset(rows),
            day=None if self.day is None else self.day[rows],
        )

    def _distances_within(self, rows) -> np.ndarray | None:
        """The distances between fixed points that keep poses in ``rows``."""
        if self.distances is None:
            return None
        left = set(self.point_id[rows].tolist())
        d = self.distances[[int(a) in left and int(b) in left for a, b, _ in self.distances]]
        return d if len(d) else None


def _check_poses(meas: Measurements, pose: np.ndarray) -> None:
    """Refuse, naming the first pose, non-finite values, a bottom row other than (0, 0, 0, 1)
    and a rotation block that is not a rotation within :data:`POSE_TOL` (scaled, sheared,
    noisy, all zero, or a reflection)."""
    bad = ~np.isfinite(pose).all(axis=(1, 2))
    if bad.any():
        raise DataError(f"pose contains NaN or inf (at {meas.where(int(np.argmax(bad)))})")
    bottom = np.abs(pose[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
    if (bottom > POSE_TOL).any():
        row = int(np.argmax(bottom > POSE_TOL))
        raise DataError(f"{meas.where(row)}: the pose's bottom row is {pose[row, 3].tolist()}, not [0, 0, 0, 1]")
    R = pose[:, :3, :3]
    ortho = np.abs(np.einsum("nba,nbc->nac", R, R) - np.eye(3)).max(axis=(1, 2))
    if (ortho > POSE_TOL).any():
        row = int(np.argmax(ortho > POSE_TOL))
        raise DataError(f"{meas.where(row)}: the pose's rotation is not orthonormal (max |R^T R - I| = "
                        f"{ortho[row]:.3g} > {POSE_TOL:g}); give a rotation matrix (re-orthonormalise, or "
                        "export quaternions)")
    det = np.linalg.det(R)
    if (det < 0).any():
        row = int(np.argmax(det < 0))
        raise DataError(f"{meas.where(row)}: the pose's rotation is a reflection (det = {det[row]:.3g}); "
                        "a left-handed frame? give a right-handed rotation")


def _check_corners(meas: Measurements, n: int, pose: np.ndarray | None) -> None:
    """Camera data: N images of corners, each with its PnP pose, and nothing else measured."""
    if len(meas.corners.images) != n:
        raise DataError(f"corners: {len(meas.corners.images)} images for {n} rows of q")
    if pose is None or meas.position is not None or meas.point_id is not None or meas.session is not None:
        raise DataError("corners (camera data) go with each image's PnP pose ('pose') alone: no position, "
                        "point_id or session")


def _checked_payload(payload, n: int) -> np.ndarray:
    """The campaign's payload, N x 4 (mass [kg], centre of mass [m]).

    Raises:
        DataError: not N x 4 finite numbers with masses >= 0.
    """
    from ..model.jointterms import check_payload

    if np.ndim(payload) != 2:
        raise DataError(f"payload must be N x 4 (mass [kg], x, y, z [m]), got shape {np.shape(payload)}")
    return check_payload(payload, n)


def _check_std(meas: Measurements, key: str, a, n: int) -> None:
    """Refuse a per-measurement std array that is not N x 3 finite numbers of at least
    :data:`MIN_STD` (naming the pose and the column)."""
    if np.shape(a) != (n, 3):
        raise DataError(f"{key} must be N x 3 with N = {n}, got {np.shape(a)}")
    a = np.asarray(a, dtype=float)
    bad = ~np.isfinite(a) | (a < MIN_STD)
    if not bad.any():
        return
    row, c = (int(v) for v in np.argwhere(bad)[0])
    names = ("x_std", "y_std", "z_std") if key == "position_std" else ("rx_std", "ry_std", "rz_std")
    column = f", column {meas.columns[names[c]]} ({names[c]})" if meas.columns and names[c] in meas.columns \
        else f", component {c + 1}"
    unit = "m" if key == "position_std" else "rad"
    why = (f"{a[row, c]:.3g} {unit} is below {MIN_STD:g} {unit}, finer than any instrument measures: a zero "
           f"placeholder, or a unit mistake? give the std in {unit}") if np.isfinite(a[row, c]) else \
        "is NaN or inf (or an empty cell)"
    raise DataError(f"{key} at {meas.where(row)}{column}: {why}")


def _checked_labels(meas: Measurements, key: str, n: int) -> np.ndarray:
    """``meas.session`` or ``meas.day`` (``key``) checked and frozen: N labels, integers (integral
    floats become integers) or text, compared exactly; text refused when empty or when two labels
    differ only in surrounding spaces or name the same integer (``1``, ``01``, ``+1``). Days may be
    numpy dates (their calendar date ``YYYY-MM-DD``); every session keeps :data:`MIN_SESSION_POSES`
    poses to register its instrument (a day any number). Neither with fixed-point data.

    Raises:
        DataError: naming the label and its first pose.
    """
    if meas.point_id is not None:
        why = "fixed-point data have no instrument" if key == "session" else \
            "leaving a day out could take every pose of a fixed point, which its other poses place"
        raise DataError(f"{key} given with fixed-point data (point_id): {why}")
    s = np.asarray(getattr(meas, key))
    if s.ndim != 1 or s.shape[0] != n:
        raise DataError(f"{key} must be {n} labels (one per row of q), got shape {s.shape}")
    if s.dtype.kind == "M" and key == "day":
        if np.isnat(s).any():
            raise DataError(f"day is not a date (NaT) at {meas.where(int(np.argmax(np.isnat(s))))}")
        s = np.datetime_as_string(s.astype("datetime64[D]"))
    if s.dtype.kind == "f":
        if not np.all(np.isfinite(s)) or np.any(s != np.round(s)):
            raise DataError(f"{key} must be integers or strings, got non-integer numbers")
        s = s.astype(np.int64)
    elif s.dtype.kind not in "iuUS":
        raise DataError(f"{key} must be integers or strings" + (" (or numpy dates)" if key == "day" else "")
                        + f", got dtype {s.dtype}")
    if s.dtype.kind == "S":
        s = s.astype(str)
    names, counts = np.unique(s, return_counts=True)
    if s.dtype.kind == "U":
        _check_labels(key, [str(v) for v in names], lambda v: meas.where(int(np.flatnonzero(s == v)[0])))
    for name, c in zip(names, counts, strict=True):
        if key == "session" and c < MIN_SESSION_POSES:
            first = meas.where(int(np.flatnonzero(s == name)[0]))
            raise DataError(f"session {name!s} has {c} pose{'s' if c != 1 else ''} (first at {first}); "
                            f"a session needs at least {MIN_SESSION_POSES} to register its instrument")
    s = s.copy()
    s.setflags(write=False)
    return s


def _check_labels(what: str, labels: list[str], where) -> None:
    """Refuse an empty ``what`` (session or day) label, and two labels that differ only in surrounding
    spaces or that name the same integer: they look like one session (day) but are compared as text."""
    seen: dict[str, str] = {}
    for v in labels:
        if not v.strip():
            raise DataError(f"empty {what} label (at {where(v)}); give every pose its {what}'s name")
        key = v.strip()
        try:
            key = str(int(key))
        except ValueError:
            pass
        if key in seen:
            raise DataError(f"{what} labels {seen[key]!r} (at {where(seen[key])}) and {v!r} (at {where(v)}) look "
                            f"like one {what} but differ as text; write each {what}'s label one way")
        seen[key] = v


def _check_distance_pairs(dist: np.ndarray) -> None:
    """Refuse two ``distances`` rows of the same pair (either order) with different distances."""
    first: dict[tuple[int, int], int] = {}
    for k, (a, b, d) in enumerate(dist):
        pair = (int(min(a, b)), int(max(a, b)))
        if pair in first and abs(dist[first[pair], 2] - d) > DISTANCE_TOL:
            j = first[pair]
            raise DataError(f"distances rows {j + 1} and {k + 1} give points {pair[0]} and {pair[1]} different "
                            f"distances ({dist[j, 2]:.6g} m and {d:.6g} m); give each pair once (the mean of "
                            "repeated measurements)")
        first.setdefault(pair, k)
