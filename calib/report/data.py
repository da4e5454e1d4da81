"""What a calibration report shows, computed (:func:`compute`, :class:`ReportData`): the nominal and the
calibrated model evaluated on a campaign. :mod:`calib.report` draws it and writes the page.

Errors are predicted minus measured, in the instrument frame [m]. "before" is computed exactly as
the identification does: the nominal model with the initial tool offset, registered to the data by
the closed-form Kabsch fit over the measured components (or, with ``fix_base``, with the known
``instrument_T_base``). "after" is the calibrated model (``calibrated.urdf`` + ``instrument_T_base``).
A calibration from several sessions needs the data's session labels: every session is registered
and predicted in its own instrument frame.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from .._util.progress import progress
from ..calibration import Calibration, check_nominal, load_calibration, result_layout
from ..data.measurements import Measurements
from ..data.npz import load_measurements
from ..exceptions import CalibWarning, DataError, InputFileError
from ..identification.checked import check_against_calibration
from ..model.evaluator import KinematicEvaluator
from ..model.parametrisation import parse_components
from ..model.registration import kabsch
from ..model.so3 import rotation_errors
from ..robot import Robot

#: Poses evaluated per progress-bar step.
CHUNK = 256
#: A ``--urdf`` whose chain joint origins differ from the calibration's nominal URDF by more than
#: this [m] (rotations times the reach) is another robot's (round-off of a re-exported URDF passes).
URDF_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class ReportData:
    """Everything the plots and the tables show.

    One row per measured point seen: N rows for position or pose data, one per (pose, marker)
    seen for multi-marker data (``pose_index`` and ``marker`` say which).

    Attributes:
        calibration: the loaded calibration.
        measurements: the campaign reported on.
        data_path: where it was read from.
        mask: measured axes (from the calibration's ``components``).
        measured: M x 3 measured points, instrument frame [m].
        before: M x 3 points of the nominal model after the initial registration [m].
        after: M x 3 points of the calibrated model [m].
        pose_index: M, the pose (row of the campaign, 0-based) of each point.
        marker: M, the marker (1-based) of each point.
        rotation_before, rotation_after: N orientation errors [rad] (angle of
            ``R_pred R_meas^T``) for pose data, else None.
        nominal: the nominal robot.
        urdf_alone: with joint-space terms, M x 3 points of ``calibrated.urdf`` alone (in its own
            instrument frame: what a URDF reader gets), else None. ``after`` includes the terms at
            the campaign's payloads.
        warnings: what may make "after" wrong (:func:`report_warnings`), one line each.
    """

    calibration: Calibration
    measurements: Measurements
    data_path: str
    mask: np.ndarray
    measured: np.ndarray
    before: np.ndarray
    after: np.ndarray
    pose_index: np.ndarray | None = None
    marker: np.ndarray | None = None
    rotation_before: np.ndarray | None = None
    rotation_after: np.ndarray | None = None
    nominal: Robot | None = None
    urdf_alone: np.ndarray | None = None
    warnings: tuple[str, ...] = ()

    @property
    def error_before(self) -> np.ndarray:
        """M x 3 predicted minus measured, nominal model [m]."""
        return self.before - self.measured

    @property
    def error_after(self) -> np.ndarray:
        """M x 3 predicted minus measured, calibrated model [m]."""
        return self.after - self.measured

    def norm(self, e: np.ndarray) -> np.ndarray:
        """Per-point distance over the measured axes [m]."""
        return np.linalg.norm(e[:, self.mask], axis=1)

    def pose_norm(self, e: np.ndarray) -> np.ndarray:
        """Per-pose residual [m], the definition of ``calib identify`` (``result.json``'s
        ``rms_*``/``max_*``): the distance over the measured axes, for several markers the RMS over
        the markers seen at that pose. The report's "error RMS" and "max" are the RMS and the
        largest of these over the poses; the per-marker rows are over points."""
        d2 = self.norm(e) ** 2
        if self.pose_index is None:
            return np.sqrt(d2)
        n = len(self.measurements)
        count = np.bincount(self.pose_index, minlength=n)
        total = np.bincount(self.pose_index, weights=d2, minlength=n)
        seen = count > 0
        return np.sqrt(total[seen] / count[seen])

    @property
    def n_markers(self) -> int:
        return self.measurements.n_markers

    @property
    def sessions(self) -> list[tuple[str, np.ndarray]]:
        """For a calibration from several sessions: (name, point rows) of each session in the
        data (every error is in its session's instrument frame); else []."""
        r = self.calibration.result
        if not r.sessions or len(r.sessions) < 2 or self.measurements.session is None or self.pose_index is None:
            return []
        labels = np.asarray(self.measurements.session).astype(str)[self.pose_index]
        return [(s["name"], np.flatnonzero(labels == s["name"])) for s in r.sessions if (labels == s["name"]).any()]


def rms(v: np.ndarray) -> float:
    """Root mean square of ``v`` (0 for an empty array)."""
    return float(np.sqrt(np.mean(np.square(v)))) if len(v) else 0.0


def compute(
    calibration_dir: str | Path,
    data_path: str | Path,
    urdf: str | Path | None = None,
    *,
    units: str | None = None,
    angles: str | None = None,
    reading: dict | None = None,
    other_urdf: bool = False,
) -> ReportData:
    """Load a calibration and a campaign; evaluate the nominal and the calibrated model on it.

    Args:
        calibration_dir: folder written by ``calib identify``.
        data_path: measurements (``.npz`` or ``.csv``; the identification campaign or a validation one).
        urdf: the nominal URDF (default: the folder's ``nominal.urdf``, else ``urdf_path`` of
            ``result.json``).
        units, angles: how to read a CSV (default: as ``identify`` read its data, ``result.json``'s
            ``data_options``).
        reading: other :data:`calib.data.columns.READING_OPTIONS` that replace those of ``data_options``
            (``None`` values are left out).
        other_urdf: accept a ``urdf`` that is not the calibration's nominal one (its joint origins
            differ): "before" is then that robot's.

    Raises:
        InputFileError: a file is missing or invalid, or the nominal URDF cannot be found.
        DataError: the data do not match the calibrated robot or its data kind, look like degrees
            or millimetres (:func:`calib.data.checks.check_campaign`), spread over another scale than
            the nominal model's (:func:`calib.identification.diagnosis.check_scale`: a unit read wrongly), or
            ``urdf`` is not the calibration's nominal URDF (without ``other_urdf``).
    """
    cal = load_calibration(calibration_dir)
    nominal, meas = _nominal_and_data(cal, calibration_dir, data_path, urdf, units, angles, reading, other_urdf)
    result = cal.result
    if meas.kind == "fixed-point" or result.measurement == "fixed-point":
        if meas.kind != result.measurement:
            raise DataError(f"{data_path}: {meas.kind} data, but the calibration was made from {result.measurement} "
                            "data")
        return _fixed_point_data(cal, nominal, meas, data_path)
    kind = "pose" if meas.pose is not None and meas.position is None else "position"
    if kind != result.measurement or meas.n_markers != result.n_markers:
        raise DataError(f"{data_path}: {kind} data with {meas.n_markers} marker(s), but the calibration was "
                        f"made from {result.measurement} data with {result.n_markers} marker(s)")
    sessions = _session_labels(result, meas, data_path)
    notes = report_warnings(cal, meas, data_path)
    markers = np.asarray(meas.markers, dtype=float)
    seen = ~np.isnan(markers).any(axis=2)
    before, after, R_before, R_after, alone = _predict(cal, nominal, meas, sessions, markers, seen)
    rot_b = rot_a = None
    if R_before is not None:
        R_meas = meas.pose[:, :3, :3]
        rot_b = np.linalg.norm(rotation_errors(R_before, R_meas), axis=1)
        rot_a = np.linalg.norm(rotation_errors(R_after, R_meas), axis=1)
    pose_index, marker = np.nonzero(seen)
    d = ReportData(cal, meas, str(data_path), parse_components(result.components), markers[seen], before[seen],
                   after[seen], pose_index=pose_index, marker=marker + 1, rotation_before=rot_b,
                   rotation_after=rot_a, nominal=nominal, urdf_alone=None if alone is None else alone[seen],
                   warnings=notes)
    used = {**result.data_options, **{k: v for k, v in (("units", units), ("angles", angles)) if v is not None},
            **{k: v for k, v in (reading or {}).items() if v is not None}}
    misfit = _check_fit(d, data_path, used)
    return d if misfit is None else replace(d, warnings=(*notes, misfit))


def _check_fit(d: ReportData, data_path, used: dict) -> str | None:
    """identify's check of the result on the report's data: a calibrated model that misses them by
    more than :data:`calib.identification.checked.MAX_RMS_FRACTION` of the reach (RMS) does not
    explain them. Refused when the data suggest why (radians read as degrees, a joint's sign, ...:
    :func:`calib.identification.diagnosis.likely_causes`), else a warning (another robot or tool?).

    Raises:
        DataError: naming the misfit and its likely causes.
    """
    from ..identification.checked import MAX_RMS_FRACTION
    from ..identification.diagnosis import likely_causes

    nominal, r = d.nominal, d.calibration.result
    after = rms(d.pose_norm(d.error_after))
    limit = MAX_RMS_FRACTION * nominal.reach
    if not after > limit:
        return None
    what = (f"the calibrated model misses {data_path} by {1e3 * after:.4g} mm RMS, more than {1e3 * limit:.3g} mm (1 % "
            f"of the reach; on its own campaign {1e3 * r.rms_after:.4g} mm)")
    causes = likely_causes(nominal, d.measurements, components=r.components, tool_offset=r.tool_offset())
    if causes:
        raise DataError(f"{what}: {'; '.join(causes)} (read with {_reading(used)}; give --units, --angles or "
                        "--joint-angles as the data are written)")
    return f"{what}: another robot, tool or instrument set-up, or the data's units?"


def _reading(options: dict) -> str:
    """The unit options a campaign was read with, as the command line gives them."""
    return ", ".join(f"--{k.replace('_', '-')} {v}" for k, v in options.items()
                     if k in ("units", "angles", "joint_angles"))


def report_warnings(cal: Calibration, meas: Measurements, data_path) -> tuple[str, ...]:
    """What may make the report's "after" wrong: data without the payload column of a calibration
    whose compliance was fitted carrying payloads (predicted at none), the terms used beyond their
    campaign (:meth:`calib.Calibration.extrapolation`, which refuses where they are undetermined).

    Raises:
        DataError: see :meth:`calib.Calibration.extrapolation`.
    """
    r = cal.result
    out = []
    carried = [p["mass"] for p in r.payloads if p["mass"] > 0]
    if meas.payload is None and carried and any(t["term"] == "compliance" for t in r.joint_terms):
        out.append(f"{data_path} has no payload column, but the calibration's compliance was fitted carrying "
                   f"{min(carried):g} .. {max(carried):g} kg: every pose is predicted carrying none; give the data "
                   "their payload (npz payload, CSV payload_mass, payload_x, payload_y, payload_z)")
    load = np.zeros((len(meas), 4)) if meas.payload is None else meas.payload
    if meas.kind != "fixed-point":
        out += cal.extrapolation(meas.joint_names, meas.q, load)
    return tuple(out)


def _nominal_and_data(cal: Calibration, calibration_dir, data_path, urdf, units, angles, reading, other_urdf=False):
    """The nominal robot and the campaign, read as ``identify`` read its data unless told otherwise.

    Raises:
        InputFileError: the nominal URDF cannot be found, the data file is missing or invalid.
        DataError: the nominal URDF does not match the calibration's parameters.
    """
    result = cal.result
    nominal = cal.nominal(urdf, checked=False)  # checked below, with --other-urdf in mind
    if nominal is None:
        raise InputFileError(result.urdf_path or Path(calibration_dir) / "result.json",
                             "nominal URDF not found; pass --urdf")
    options = dict(result.data_options)
    if units is not None:
        options["units"] = units
    if angles is not None:
        options["angles"] = angles
    options.update({k: v for k, v in (reading or {}).items() if v is not None})
    meas = load_measurements(data_path, robot=nominal, **options)
    lay = result_layout(nominal, result)
    if list(lay.names) != [p.name for p in result.parameters]:
        raise DataError(f"the nominal URDF {urdf or cal.nominal_path} does not match the calibration's "
                        "parameters (different joints or tool); wrong --urdf?")
    if urdf is not None and not other_urdf:
        _same_nominal(cal, nominal, urdf)
    if not other_urdf:
        check_nominal(nominal, result, f"the nominal URDF {urdf or cal.nominal_path}")
    # the checks identify makes (degrees, millimetres), and the points' scale against the nominal model's
    check_against_calibration(nominal, meas, result, data_path)
    return nominal, meas


def _same_nominal(cal: Calibration, nominal: Robot, urdf) -> None:
    """Refuse a ``--urdf`` whose chain differs from the calibration's own nominal URDF (its joint
    origins by more than :data:`URDF_TOL`): the "before" would be another robot's.

    Raises:
        DataError: naming the joint and how far its origin is off.
    """
    own_path = cal.nominal_path
    if own_path is None or Path(own_path).resolve() == Path(urdf).resolve():
        return
    own = cal.nominal()
    worst = (0.0, "")
    for name in own.chain_names:
        if not nominal.model.existJointName(name):
            raise DataError(f"{urdf}: has no joint {name!r} of the calibration's nominal URDF ({own_path})")
        a = own.model.jointPlacements[own.model.getJointId(name)]
        b = nominal.model.jointPlacements[nominal.model.getJointId(name)]
        d = pin.log6(a.inverse() * b)
        gap = max(float(np.linalg.norm(d.linear)), float(np.linalg.norm(d.angular)) * own.reach)
        if gap > worst[0]:
            worst = (gap, name)
    if worst[0] > URDF_TOL:
        raise DataError(f"{urdf}: is not the calibration's nominal URDF ({own_path}): joint {worst[1]!r}'s origin "
                        f"differs by {1e3 * worst[0]:.4g} mm (rotations times the reach), so 'before' would be "
                        "another robot's; give the nominal URDF, or --other-urdf to report against this one anyway")


def _predict(cal: Calibration, nominal: Robot, meas: Measurements, sessions, markers, seen):
    """Points (N x K x 3) before and after, for pose data the rotations (N x 3 x 3) before and
    after (else None), and with joint-space terms the points of the URDF alone (else None). Before:
    exactly as the identification starts (initial tool offset, Kabsch or known base); with several
    sessions each is registered and predicted in its own instrument frame; after, at the
    campaign's payloads."""
    result = cal.result
    lay = result_layout(nominal, result)
    ev = KinematicEvaluator(nominal, lay.tool_rotation, lay.n_markers)
    mask = parse_components(result.components)
    Q = nominal.configurations(meas.joint_names, meas.q)
    n = len(meas)
    before = np.empty((n, lay.n_markers, 3))
    after = np.empty((n, lay.n_markers, 3))
    R_before = np.empty((n, 3, 3)) if lay.tool_rotation else None
    R_after = np.empty((n, 3, 3)) if lay.tool_rotation else None
    alone = np.empty((n, lay.n_markers, 3)) if result.joint_terms else None
    load = np.zeros((n, 4)) if meas.payload is None else meas.payload
    x0_all = np.array([p.initial for p in result.parameters])
    for name, at in sessions:
        x0 = x0_all
        if name is not None and result.tool_per_session and lay.sessions.index(name) > 0:
            # the session's own tool starts where the identification started it
            x0 = x0_all.copy()
            x0[lay.session_tool(0)] = x0_all[lay.session_tool(lay.sessions.index(name))]
        ev.set_parameters(x0, pin.SE3.Identity())
        if result.fix_base:
            base0 = result.instrument_T_base_se3()
        else:
            base0 = kabsch(ev.measure(Q[at], jacobian=False)[0][seen[at]], markers[at][seen[at]], mask)
        ev.set_parameters(x0, base0)
        for s in progress(range(0, len(at), CHUNK), label="evaluating poses"):
            rows = at[s : s + CHUNK]
            before[rows], Rb, _, _ = ev.measure(Q[rows], jacobian=False)
            with warnings.catch_warnings():  # said once, by compute (report_warnings)
                warnings.simplefilter("ignore", CalibWarning)
                after[rows], Ra = cal.measure(meas.joint_names, meas.q[rows], session=name, payload=load[rows])
            if alone is not None:
                alone[rows] = cal.measure(meas.joint_names, meas.q[rows], session=name, terms=False)[0]
            if lay.tool_rotation:
                R_before[rows], R_after[rows] = Rb, Ra
    return before, after, R_before, R_after, alone


def _session_labels(result, meas: Measurements, data_path) -> list[tuple[str | None, np.ndarray]]:
    """The poses of each session of a calibration from several sessions (each has its instrument
    frame), or ``[(None, all poses)]`` for one.

    Raises:
        DataError: the data have no session labels, or labels the calibration does not have.
    """
    every = np.arange(len(meas))
    known = [s["name"] for s in result.sessions or []]
    if len(known) == 1 and meas.session is not None:
        other = sorted(set(np.asarray(meas.session).astype(str).tolist()) - set(known))
        if other:
            raise DataError(f"{data_path}: session(s) {', '.join(other)} are not the calibration's ({known[0]}); "
                            "its instrument frame is that session's")
    if len(known) < 2:
        return [(None, every)]
    if meas.session is None:
        raise DataError(f"{data_path}: the calibration is from {len(known)} sessions ({', '.join(known)}), each "
                        "with its own instrument frame: the data need a session column (array) naming each "
                        "pose's")
    labels = np.asarray(meas.session).astype(str)
    unknown = sorted(set(labels.tolist()) - set(known))
    if unknown:
        raise DataError(f"{data_path}: session(s) {', '.join(unknown)} are not the calibration's "
                        f"({', '.join(known)}); their instrument frames are unknown")
    return [(name, every[labels == name]) for name in known if (labels == name).any()]


def _fixed_point_data(cal: Calibration, nominal: Robot, meas: Measurements, data_path) -> ReportData:
    """Fixed-point data: a configuration's error is its point's offset from its fixed point, in the
    robot base frame. After: the calibrated model against the identified fixed points (the mean of
    the calibrated points for an id the calibration did not have, e.g. new sockets of a validation
    campaign). Before: the nominal model's spread around its own mean per id, drawn at that point."""
    result = cal.result
    lay = result_layout(nominal, result)
    ev = KinematicEvaluator(nominal, lay.tool_rotation, lay.n_markers)
    ev.set_parameters(np.array([p.initial for p in result.parameters]), pin.SE3.Identity())
    Q = nominal.configurations(meas.joint_names, meas.q)
    p_nom = ev.measure(Q, jacobian=False)[0][:, 0]
    after = cal.positions(meas.joint_names, meas.q, payload=meas.payload)
    known = {int(f["id"]): np.asarray(f["xyz"], float) for f in result.fixed_points or []}
    ids = np.asarray(meas.point_id)
    centre = np.empty_like(after)
    before = np.empty_like(after)
    for i in np.unique(ids):
        rows = ids == i
        centre[rows] = known.get(int(i), after[rows].mean(axis=0))
        before[rows] = p_nom[rows] - p_nom[rows].mean(axis=0) + centre[rows]
    n = len(meas)
    return ReportData(cal, meas, str(data_path), np.ones(3, bool), centre, before, after,
                      pose_index=np.arange(n), marker=np.ones(n, int), nominal=nominal)
