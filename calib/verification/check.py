"""Whether a calibration still holds: its own model at the poses of a check campaign measured later.

    check poses -> the calibration's prediction (terms and payloads included) -> the instrument frame
    fitted on them (and nothing else) -> errors -> what the calibration promised there -> a test
    -> holds | changed, and what changed

The check's instrument is usually placed again (a tracker re-stationed, a camera moved): its frame is
fitted on the check poses alone, in closed form (Kabsch: :func:`calib.model.registration.kabsch`), each
session of the check its own; with ``same_instrument`` the calibration's frame is kept.

What the calibration promised (``expected``): per measured row, the noise the calibration's fit left
(``noise_estimate``), its parameters' uncertainty propagated to the check poses (``covariance``: the
prediction std there) and the model error its cross-validation measured beyond both (the chosen
candidate's held-out error less the noise and the prediction std at the calibration's poses), each less
what the fitted instrument frame absorbs: for residual rows ``e = (I - P)(noise + J dx + model error)``,
``P`` the projection on the frame's six columns, ``E|e|^2 = sum_j (sigma^2 + m^2/k)(1 - P_jj) + |(I - P) J
C^(1/2)|_j^2``. The test compares ``|e|^2`` with it as a chi-square on the rows' degrees of freedom (the
rows less the frame's rank, Wilson and Hilferty's approximation of its tail): ``changed`` when the check's
error is that large with probability below :data:`ALPHA` under the calibration's own account of its error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..exceptions import DataError
from ..model.parametrisation import parse_components
from ..model.registration import kabsch
from ..model.so3 import rotation_errors, skew
from .prediction import predict
from .suspects import Suspect, single_parameter_refits

#: Probability of ``changed`` when the calibration holds (the test's false-alarm rate).
ALPHA = 1e-3


@dataclass(frozen=True)
class Expected:
    """What the calibration promised at the check poses [m]: the RMS of the 3-D error after the
    instrument fit and its parts, ``rms^2 = noise^2 + prediction^2 + model_error^2``."""

    rms: float
    noise: float
    prediction: float
    model_error: float


@dataclass
class Verification:
    """A check of a calibration on later measurements (:func:`verify`); lengths in m, angles in rad.

    Attributes:
        n_poses: the check poses.
        errors: per pose, the 3-D distance between the prediction and the measurement after the
            instrument fit (several markers: the RMS over those seen) [m].
        rms, max: of ``errors`` [m].
        expected: what the calibration promised (:class:`Expected`).
        statistic, dof, p_value: the chi-square test of ``|e|^2`` against ``expected`` (module docstring).
        verdict: ``"holds"`` or ``"changed"`` (p below ``alpha``).
        suspects: when changed, the single-parameter refits that explain the change best, best first.
        outside: check poses outside what the calibration saw: ``{"pose", "joint" | "payload", "value",
            "range"}`` each (joint values [rad or m], payload mass [kg]).
        instrument_fitted: the check's instrument frame was fitted on its poses (else the calibration's).
        sessions: per session of the check, ``{"name", "n_poses", "calibration_session",
            "instrument_T_check"}``: the fitted frame mapping the calibration's instrument frame (of that
            session) to the check's (4 x 4), or the identity with ``same_instrument``.
        rotation_errors, rotation_rms: pose data, the angle of each pose's rotation error [rad], else None.
        expected_rotation_rms: pose data, the calibration's angular noise estimate [rad], else None.
    """

    n_poses: int
    errors: np.ndarray
    rms: float
    max: float
    expected: Expected
    statistic: float
    dof: int
    p_value: float
    verdict: str
    alpha: float = ALPHA
    suspects: list[Suspect] = field(default_factory=list)
    outside: list[dict] = field(default_factory=list)
    instrument_fitted: bool = True
    sessions: list[dict] = field(default_factory=list)
    rotation_errors: np.ndarray | None = None
    rotation_rms: float | None = None
    expected_rotation_rms: float | None = None
    session_of: np.ndarray | None = field(default=None, repr=False)

    @property
    def holds(self) -> bool:
        return self.verdict == "holds"

    def to_dict(self) -> dict:
        """``verify.json``: every figure (m, rad), the per-pose errors in ``errors``."""
        return {
            "schema": "calib.verify/1", "verdict": self.verdict, "n_poses": self.n_poses, "rms": self.rms,
            "max": self.max, "expected_rms": self.expected.rms,
            "expected": {"noise": self.expected.noise, "prediction": self.expected.prediction,
                         "model_error": self.expected.model_error},
            "test": {"statistic": self.statistic, "dof": self.dof, "p_value": self.p_value, "alpha": self.alpha,
                     "kind": "chi-square of the check's squared errors against the calibration's expected ones"},
            "suspects": [s.to_dict() for s in self.suspects], "outside": self.outside,
            "instrument_fitted": self.instrument_fitted, "sessions": self.sessions,
            "rotation_rms": self.rotation_rms, "expected_rotation_rms": self.expected_rotation_rms,
            "errors": [float(v) for v in self.errors],
            "rotation_errors": None if self.rotation_errors is None else [float(v) for v in self.rotation_errors],
        }


def verify(calibration, measurements, *, same_instrument: bool = False, payload=None,
           alpha: float = ALPHA) -> Verification:
    """Check ``calibration`` on later ``measurements`` of the same robot (module docstring).

    Args:
        calibration: a :class:`calib.Calibration` (:func:`calib.load_calibration`) or its folder.
        measurements: a :class:`calib.Measurements` of position, pose or multi-marker data (with a
            ``session`` array, every session its own instrument frame), of the calibration's kind.
        same_instrument: the check was measured from the calibration's instrument frame (not moved
            since): keep it instead of fitting it; the data's sessions, if any, name the calibration's.
        payload: what the tool carries: a mass [kg], (mass, x, y, z) [m, tool link frame] or N x 4;
            default the data's ``payload``, else none.
        alpha: the test's false-alarm probability.

    Raises:
        DataError: fixed-point data, data of another kind than the calibration's, too few poses to
            fit an instrument frame, sessions that name none of the calibration's with ``same_instrument``.
        InputFileError: the calibration folder or its nominal URDF cannot be read.
    """
    from ..calibration import Calibration, load_calibration

    cal = calibration if isinstance(calibration, Calibration) else load_calibration(calibration)
    r, meas = cal.result, measurements
    nominal = _nominal(cal)
    _check_kind(r, meas)
    payload = meas.payload if payload is None else payload
    groups = _groups(r, meas, same_instrument)
    pred = predict(cal, nominal, meas.joint_names, meas.q, [(s, rows) for _, s, rows in groups], payload)
    mask = parse_components(r.components)
    rows = _Rows(pred, meas, mask, groups, same_instrument)
    expected, total = _expected(r, rows, pred, groups, mask)
    e2 = float(rows.e @ rows.e)
    dof = rows.dof
    statistic = e2 / total * dof if total > 0 else math.inf
    p = chi2_survival(statistic, dof)
    verdict = "changed" if p < alpha and rows.rms > expected.rms else "holds"
    suspects = single_parameter_refits(rows.e, rows.J, rows.A, rows.pose, pred.names, rows.markers_seen,
                                       total / dof, zero_offsets(nominal)) if verdict == "changed" else []
    rot = None
    if pred.rotations is not None:
        rot = np.linalg.norm(rotation_errors(np.einsum("nij,njk->nik", rows.R_fit, pred.rotations),
                                             meas.pose[:, :3, :3]), axis=1)
    return Verification(
        n_poses=len(meas), errors=rows.errors, rms=rows.rms, max=float(rows.errors.max()), expected=expected,
        statistic=float(statistic), dof=int(dof), p_value=float(p), verdict=verdict, alpha=alpha, suspects=suspects,
        outside=outside_calibration(r, meas, payload), instrument_fitted=not same_instrument,
        sessions=[{"name": name, "n_poses": int(len(at)), "calibration_session": _session_name(r, s),
                   "instrument_T_check": rows.frames[k].homogeneous.tolist()}
                  for k, (name, s, at) in enumerate(groups)],
        rotation_errors=rot, rotation_rms=None if rot is None else float(np.sqrt(np.mean(rot**2))),
        expected_rotation_rms=r.angular_noise_estimate, session_of=rows.group_of_pose)


def zero_offsets(robot) -> frozenset[str]:
    """The parameters that are the chain joints' zero offsets: a revolute joint's rotation about its own
    axis, a prismatic one's translation along it, in its error frame (axes along a coordinate axis)."""
    out = set()
    for j in robot.chain:
        a = np.abs(np.asarray(j.axis, dtype=float))
        if a.max() > 1 - 1e-9:
            out.add(f"{j.name}.{'t' if j.kind == 'prismatic' else 'r'}{'xyz'[int(np.argmax(a))]}")
    return frozenset(out)


def _nominal(cal):
    """The calibration's nominal robot (the model's geometry is a correction of it).

    Raises:
        InputFileError: the folder has no nominal.urdf and result.json's urdf_path is gone.
    """
    from ..exceptions import InputFileError

    nominal = cal.nominal()
    if nominal is None:
        raise InputFileError(cal.result.urdf_path or "result.json", "the calibration's nominal URDF (nominal.urdf in "
                             "the calibration folder) is missing: verify predicts with the calibration's own model")
    return nominal


def _check_kind(result, meas) -> None:
    """Raises: DataError: fixed-point data, or data of another kind (pose, markers) than the calibration's."""
    if meas.kind == "fixed-point":
        raise DataError("fixed-point data (point_id: a ball in sockets) cannot check a calibration: they measure no "
                        "point in an instrument frame, only that poses meet, and their points are unknowns of the "
                        "fit; check with position or pose data measured by an instrument, or identify the sockets "
                        "again and compare")
    if result.measurement == "fixed-point":
        raise DataError("the calibration was made from fixed-point data (no instrument): its points are in the robot "
                        "base frame; a check with an instrument needs a calibration from position or pose data")
    kind = "pose" if meas.pose is not None and meas.position is None else "position"
    if kind != result.measurement or meas.n_markers != result.n_markers:
        raise DataError(f"the check holds {kind} data with {meas.n_markers} marker(s), but the calibration was made "
                        f"from {result.measurement} data with {result.n_markers} marker(s): measure what it measured")


def _session_name(result, s: int) -> str | None:
    return result.sessions[s]["name"] if result.sessions else None


def _groups(result, meas, same_instrument: bool) -> list[tuple[str | None, int, np.ndarray]]:
    """The check's sessions ``(name, calibration session index, poses)``: each fits its instrument frame
    (or, with ``same_instrument``, keeps its calibration session's); a session named like one of the
    calibration's is predicted in that one's frame and tool, the others in the first session's.

    Raises:
        DataError: ``same_instrument`` and a check session the calibration does not have, or a
            calibration of several sessions and a check without session labels.
    """
    names = [s["name"] for s in result.sessions or []]
    labels = meas.session_names if meas.session is not None else (None,)
    index = meas.session_index
    out = []
    for k, label in enumerate(labels):
        s = names.index(str(label)) if label is not None and str(label) in names else 0
        if same_instrument and len(names) > 1 and (label is None or str(label) not in names):
            raise DataError(f"--same-instrument: the calibration has {len(names)} sessions, each with its own "
                            f"instrument frame ({', '.join(names)}); give the check a session column naming the one "
                            f"it was measured from" + ("" if label is None else f" (got {label!r})"))
        out.append((None if label is None else str(label), s, np.flatnonzero(index == k)))
    return out


class _Rows:
    """The check's measured rows after the instrument fit: residual ``e`` (M), its Jacobian over the
    calibration's parameters ``J`` (M x P) and over the fitted frames' twists ``A`` (M x 6G), per row its
    pose, and per pose the errors (the RMS over its markers) and the frame fitted (``R_fit``)."""

    def __init__(self, pred, meas, mask: np.ndarray, groups, same: bool) -> None:
        markers = np.asarray(meas.markers, dtype=float)
        seen = ~np.isnan(markers).any(axis=2)
        n, K = seen.shape
        self.frames, self.R_fit = [], np.empty((n, 3, 3))
        self.group_of_pose = np.zeros(n, int)
        fitted = np.empty((n, K, 3))
        J = pred.jacobian.reshape(n, K, 3, -1).copy()
        A = np.zeros((n, K, 3, 6 * len(groups)))
        for g, (_, _, rows) in enumerate(groups):
            p, ok = pred.points[rows], seen[rows]
            if same:
                T = pin.SE3.Identity()
            else:
                if int(ok.sum()) < 3:
                    raise DataError(f"{'the check' if len(groups) == 1 else f'session {groups[g][0]!s}'} has "
                                    f"{int(ok.sum())} measured point(s): fitting its instrument frame needs at least "
                                    "3 (or --same-instrument: the calibration's instrument, not moved since)")
                T = kabsch(p[ok], markers[rows][ok], mask)
            self.frames.append(T)
            self.R_fit[rows] = T.rotation
            self.group_of_pose[rows] = g
            fitted[rows] = p @ T.rotation.T + T.translation
            J[rows] = np.einsum("ab,nkbp->nkap", T.rotation, J[rows])
            if not same:  # a left twist (v, w) of the fitted frame moves a point by v + w x p
                A[rows, :, :, 6 * g: 6 * g + 3] = np.eye(3)
                A[rows, :, :, 6 * g + 3: 6 * g + 6] = -skew(fitted[rows].reshape(-1, 3)).reshape(len(rows), K, 3, 3)
        take = seen[:, :, None] & mask[None, None, :]
        self.e = (fitted - np.nan_to_num(markers))[take]
        self.J, self.A = J[take], A[take]
        self.pose = np.broadcast_to(np.arange(n)[:, None, None], take.shape)[take]
        self.markers_seen = np.maximum(seen.sum(axis=1), 1)
        d2 = np.where(seen, np.sum(np.where(mask, fitted - np.nan_to_num(markers), 0.0) ** 2, axis=2), 0.0)
        self.errors = np.sqrt(d2.sum(axis=1) / self.markers_seen)
        self.rms = float(np.sqrt(np.mean(self.errors**2)))
        rank = int(np.linalg.matrix_rank(self.A)) if self.A.shape[1] else 0
        self.dof = len(self.e) - rank
        if self.dof <= 0:
            raise DataError(f"{n} check poses give {len(self.e)} measured values, no more than the {rank} the "
                            "instrument fit takes: measure more poses")


def _expected(result, rows: _Rows, pred, groups, mask: np.ndarray) -> tuple[Expected, float]:
    """What the calibration promised at the check's rows (module docstring), and ``E|e|^2`` [m^2]."""
    sigma = float(result.noise_estimate)
    k = int(mask.sum())
    model2 = model_error(result) ** 2
    lev = np.zeros(len(rows.e))
    var_pred = np.zeros(len(rows.e))
    root, cols = _covariance_root(result, pred, groups)
    for g in range(len(groups)):
        at = np.isin(rows.pose, groups[g][2])
        A = rows.A[at][:, 6 * g: 6 * g + 6] if rows.A.shape[1] else np.zeros((int(at.sum()), 0))
        Qa = np.linalg.qr(A)[0] if A.shape[1] else np.zeros((int(at.sum()), 0))
        if A.shape[1]:
            Qa = Qa[:, : np.linalg.matrix_rank(A)]
        lev[at] = np.sum(Qa**2, axis=1)
        if root[g] is not None:
            B = rows.J[at][:, cols[g]] @ root[g]
            B -= Qa @ (Qa.T @ B)
            var_pred[at] = np.sum(B**2, axis=1)
    keep = 1.0 - lev
    parts = [sigma**2 * keep, var_pred, model2 / k * keep]
    per_pose = [np.bincount(rows.pose, weights=v, minlength=len(rows.errors)) / rows.markers_seen for v in parts]
    noise, prediction, model = (float(np.sqrt(np.mean(v))) for v in per_pose)
    total = float(sum(v.sum() for v in parts))
    return Expected(float(np.sqrt(noise**2 + prediction**2 + model**2)), noise, prediction, model), total


def model_error(result) -> float:
    """The model error the calibration's choice measured on poses it did not fit [m]: the chosen
    candidate's held-out 3-D RMS less the noise (``noise_estimate`` on each measured axis) and the
    prediction std at the calibration's poses, in quadrature; 0 without a model choice."""
    sel = result.model_selection or {}
    chosen = [c for c in sel.get("candidates", []) if (c["model"], c["prior"], list(c.get("terms", ()))) ==
              (sel.get("model"), sel.get("prior"), list(sel.get("terms", ()))) and c.get("cv_position_rms")]
    if not chosen:
        return 0.0
    k = len(result.components)
    left = chosen[0]["cv_position_rms"] ** 2 - k * result.noise_estimate**2 - (result.prediction_std_rms or 0.0) ** 2
    return float(np.sqrt(max(left, 0.0)))


def _covariance_root(result, pred, groups) -> tuple[list, list]:
    """Per check session, ``(L, columns)``: ``L L^T`` the covariance of the calibration's parameters that
    move its poses (``result.covariance``; the check session's own instrument frame and tool named as
    the first's), over those columns of ``pred.jacobian``; None without a covariance."""
    cov = result.covariance
    if not cov:
        return [None] * len(groups), [None] * len(groups)
    at = {n: i for i, n in enumerate(pred.names)}
    names = [s["name"] for s in result.sessions or []]
    C = np.asarray(cov["matrix"], dtype=float)
    roots, cols = [], []
    for _, s, _ in groups:
        own = f"@{names[s]}" if s > 0 else None
        pick, where = [], []
        for i, name in enumerate(cov["parameters"]):
            owner, _, comp = name.partition(".")
            if "@" in owner:
                if own is None or not owner.endswith(own):
                    continue
                name = f"{owner[: -len(own)]}.{comp}"
            elif own is not None and (owner == "base" or (result.tool_per_session and owner.startswith(("tool",
                                                                                                        "marker")))):
                continue  # the first session's frame and tool: not this session's
            if name in at:
                pick.append(i)
                where.append(at[name])
        w, V = np.linalg.eigh(C[np.ix_(pick, pick)])
        roots.append(V * np.sqrt(np.maximum(w, 0.0)))
        cols.append(np.array(where, int))
    return roots, cols


def outside_calibration(result, meas, payload) -> list[dict]:
    """The check poses outside what the calibration measured: a joint value beyond its campaign's
    range (``result.joint_ranges``), a payload mass beyond its campaign's (``result.payloads``, a
    calibration with joint-space terms)."""
    out = []
    q = np.asarray(meas.q, dtype=float)
    for c, name in enumerate(meas.joint_names):
        lo, hi = result.joint_ranges.get(str(name), (-np.inf, np.inf))
        tol = 1e-9 * max(1.0, abs(lo), abs(hi))
        for i in np.flatnonzero((q[:, c] < lo - tol) | (q[:, c] > hi + tol)):
            out.append({"pose": int(i), "joint": str(name), "value": float(q[i, c]), "range": [lo, hi]})
    if result.payloads and payload is not None:
        masses = [p["mass"] for p in result.payloads]
        m = np.atleast_1d(np.asarray(payload, dtype=float))
        m = m[:, 0] if m.ndim == 2 else np.full(len(q), m[0])
        for i in np.flatnonzero((m < min(masses) - 1e-9) | (m > max(masses) + 1e-9)):
            out.append({"pose": int(i), "payload": "mass", "value": float(m[i]), "range": [min(masses), max(masses)]})
    return out


def chi2_survival(x: float, dof: int) -> float:
    """P(chi-square with ``dof`` degrees of freedom >= x), by Wilson and Hilferty's cube-root normal
    approximation: at the verdict's 1e-3 within 7 % of the exact tail for 10 degrees of freedom, 1.2 %
    for 84 (30 poses), 0.1 % for 1000 (tests/verification/test_check.py against scipy.stats, which
    costs 0.4-1 s to import: more than this whole command may take)."""
    if not np.isfinite(x):
        return 0.0
    if x <= 0:
        return 1.0
    v = 2.0 / (9.0 * dof)
    z = ((x / dof) ** (1.0 / 3.0) - (1.0 - v)) / math.sqrt(v)
    return 0.5 * math.erfc(z / math.sqrt(2.0))
