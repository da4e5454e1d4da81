"""Calibration report: the plots people read a calibration by, and a self-contained HTML page.

``calib report --calibration result/ --data meas.npz --out report/`` writes, atomically:

- ``workspace.png``: nominal-model points against measured points (the seed paper's Fig. 4);
- ``errors.png``: per-point error before / after in x, y, z and norm (Figs. 5-6);
- ``histogram.png``: distribution of the per-point error before / after;
- ``parameters.png``: the identified joint errors with +-1 sigma [mm, mrad];
- ``accuracy.png``: the predicted error (Cramér-Rao, :mod:`calib.plan`) of a campaign at these
  poses with the calibration's noise estimate, over the joint box they span (point data only);
- ``report.html``: the summary tables with the PNGs embedded (base64), one file to send around.

Errors are predicted minus measured, in the instrument frame [m]. "before" is computed exactly as
the identification does: the nominal model with the initial tool offset, registered to the data by
the closed-form Kabsch fit over the measured components (or, with ``fix_base``, with the known
``instrument_T_base``). "after" is the calibrated model (``calibrated.urdf`` + ``instrument_T_base``).
The data may be the identification campaign or a validation campaign. A calibration from several
sessions needs the data's session labels: every session is registered and predicted in its own
instrument frame (its errors are in that frame), and the workspace plot draws every session's points
in the robot base frame.

matplotlib is optional (``pip install "calib[plot]"``); it is imported only here, inside the
functions, with the Agg canvas (no display, no pyplot global state).
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .errormodel import KinematicEvaluator, rotation_errors
from .exceptions import CalibError, DataError, InputFileError
from .export import Calibration, load_calibration, result_layout
from .measurements import Measurements, load_measurements
from .output import write_folder
from .parametrisation import parse_components
from .progress import progress
from .registration import kabsch
from .robot import Robot
from .summary import length

PLOTS = ("workspace", "errors", "histogram", "parameters", "accuracy")
AXES = "xyz"
#: Poses evaluated per progress-bar step.
CHUNK = 256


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


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(v)))) if len(v) else 0.0


def compute(
    calibration_dir: str | Path,
    data_path: str | Path,
    urdf: str | Path | None = None,
    *,
    units: str | None = None,
    angles: str | None = None,
    reading: dict | None = None,
) -> ReportData:
    """Load a calibration and a campaign; evaluate the nominal and the calibrated model on it.

    Args:
        calibration_dir: folder written by ``calib identify``.
        data_path: measurements (``.npz`` or ``.csv``; the identification campaign or a validation one).
        urdf: the nominal URDF (default: the folder's ``nominal.urdf``, else ``urdf_path`` of
            ``result.json``).
        units, angles: how to read a CSV (default: as ``identify`` read its data, ``result.json``'s
            ``data_options``).
        reading: other :data:`calib.csvdata.READING_OPTIONS` that replace those of ``data_options``
            (``None`` values are left out).

    Raises:
        InputFileError: a file is missing or invalid, or the nominal URDF cannot be found.
        DataError: the data do not match the calibrated robot or its data kind.
    """
    cal = load_calibration(calibration_dir)
    nominal, meas = _nominal_and_data(cal, calibration_dir, data_path, urdf, units, angles, reading)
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
    markers = np.asarray(meas.markers, dtype=float)
    seen = ~np.isnan(markers).any(axis=2)
    before, after, R_before, R_after = _predict(cal, nominal, meas, sessions, markers, seen)
    rot_b = rot_a = None
    if R_before is not None:
        R_meas = meas.pose[:, :3, :3]
        rot_b = np.linalg.norm(rotation_errors(R_before, R_meas), axis=1)
        rot_a = np.linalg.norm(rotation_errors(R_after, R_meas), axis=1)
    pose_index, marker = np.nonzero(seen)
    return ReportData(cal, meas, str(data_path), parse_components(result.components), markers[seen], before[seen],
                      after[seen], pose_index=pose_index, marker=marker + 1, rotation_before=rot_b,
                      rotation_after=rot_a, nominal=nominal)


def _nominal_and_data(cal: Calibration, calibration_dir, data_path, urdf, units, angles, reading):
    """The nominal robot and the campaign, read as ``identify`` read its data unless told otherwise.

    Raises:
        InputFileError: the nominal URDF cannot be found, the data file is missing or invalid.
        DataError: the nominal URDF does not match the calibration's parameters.
    """
    result = cal.result
    nominal = cal.nominal(urdf)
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
    return nominal, meas


def _predict(cal: Calibration, nominal: Robot, meas: Measurements, sessions, markers, seen):
    """Points (N x K x 3) before and after, and for pose data the rotations (N x 3 x 3) before and
    after (else None). Before: exactly as the identification starts (initial tool offset, Kabsch
    or known base); with several sessions each is registered and predicted in its own instrument
    frame."""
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
            after[rows], Ra = cal.measure(meas.joint_names, meas.q[rows], session=name)
            if lay.tool_rotation:
                R_before[rows], R_after[rows] = Rb, Ra
    return before, after, R_before, R_after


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
    after = cal.positions(meas.joint_names, meas.q)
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


# -- plots ------------------------------------------------------------------------------------------
def _figure(nrows: int = 1, ncols: int = 1, size: tuple[float, float] = (7.0, 5.0)):
    """A matplotlib Figure on the Agg canvas and its axes.

    Raises:
        CalibError: matplotlib is not installed.
    """
    try:
        import matplotlib  # noqa: F401  (first, so that a missing package is reported as such)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as e:
        raise CalibError('the report needs matplotlib: pip install "calib[plot]"') from e
    fig = Figure(figsize=size, dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _unit(values: np.ndarray) -> tuple[float, str]:
    """Scale and unit name for lengths [m] whose largest magnitude is in ``values``."""
    m = float(np.max(np.abs(values))) if np.size(values) else 0.0
    for scale, name in ((1.0, "m"), (1e3, "mm"), (1e6, "um"), (1e9, "nm")):
        if m * scale >= 1.0:
            return scale, name
    return 1e12, "pm"


def plot_workspace(d: ReportData) -> bytes:
    """Nominal-model points (stars) against measured points (circles), paper Fig. 4."""
    fig, ax = _figure()
    ax = ax[0, 0]
    i, j = _plane(d.mask)
    before, measured, after, frame = d.before, d.measured, d.after, "instrument frame"
    if d.sessions:  # several instrument frames: every session's points drawn in the robot base frame
        # (an axis not measured takes the calibrated model's value: the instrument holds none there)
        before, measured, after = before.copy(), np.where(d.mask, measured, after), after.copy()
        for name, at in d.sessions:
            T = d.calibration.result.instrument_T_base_se3(name).inverse()
            for a in (before, measured, after):
                a[at] = a[at] @ T.rotation.T + T.translation
        frame = "robot base frame"
    ax.plot(before[:, i], before[:, j], "*", color="tab:blue", label="nominal model (registered)")
    ax.plot(measured[:, i], measured[:, j], "o", mfc="none", color="tab:red", label="measured")
    ax.plot(after[:, i], after[:, j], "+", color="tab:green", label="calibrated model")
    ax.set_xlabel(f"{AXES[i]} [m] ({frame})")
    ax.set_ylabel(f"{AXES[j]} [m] ({frame})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{d.calibration.result.robot}: end-effector positions over the workspace")
    ax.legend(loc="best")
    ax.grid(True, alpha=0.3)
    return _png(fig)


def _plane(mask: np.ndarray) -> tuple[int, int]:
    measured = np.flatnonzero(mask)
    return (int(measured[0]), int(measured[1])) if len(measured) >= 2 else (0, 1)


def plot_errors(d: ReportData) -> bytes:
    """Per-point error before / after in x, y, z and norm (own scale per panel), paper Figs. 5-6."""
    fig, axes = _figure(4, 2, size=(11.0, 10.0))
    idx = np.arange(len(d.measured))
    eb, ea = d.error_before, d.error_after
    for r, label in enumerate([*AXES, "norm"]):
        for c, (e, when) in enumerate(((eb, "before"), (ea, "after"))):
            ax = axes[r, c]
            if r < 3 and not d.mask[r]:
                ax.text(0.5, 0.5, f"{label}: not measured", ha="center", va="center", transform=ax.transAxes)
                ax.set_xticks([])
                ax.set_yticks([])
                continue
            v = d.norm(e) if r == 3 else e[:, r]
            scale, unit = _unit(v)
            ax.plot(idx, v * scale, "o-", ms=3, lw=0.8, color="tab:red" if c == 0 else "tab:green")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(f"{label} error [{unit}]")
            ax.set_title(f"{label}, {when}: RMS {_rms(v) * scale:.3g} {unit}, max |e| "
                         f"{np.max(np.abs(v)) * scale:.3g} {unit}", fontsize=9)
            ax.grid(True, alpha=0.3)
    for c in range(2):
        axes[3, c].set_xlabel("pose")
    return _png(fig)


def plot_histogram(d: ReportData) -> bytes:
    """Distribution of the per-point error (distance over the measured axes), before / after."""
    fig, axes = _figure(1, 2, size=(10.0, 4.0))
    for ax, (e, when, color) in zip(axes[0], ((d.error_before, "before", "tab:red"),
                                              (d.error_after, "after", "tab:green")), strict=True):
        v = d.norm(e)
        scale, unit = _unit(v)
        ax.hist(v * scale, bins=min(30, max(5, len(v) // 3)), color=color, alpha=0.8)
        ax.set_xlabel(f"per-point error [{unit}]")
        ax.set_ylabel("poses")
        ax.set_title(f"{when}: RMS {_rms(v) * scale:.3g} {unit}")
        ax.grid(True, alpha=0.3)
    return _png(fig)


def plot_parameters(d: ReportData) -> bytes:
    """Identified joint errors with +-1 sigma: translations [mm], rotations [mrad].

    Error bars larger than the panel's scale are cut at its edge and their sigma is written."""
    params = [p for p in d.calibration.result.parameters
              if p.identifiable and not p.name.startswith(("base.", "tool."))]
    fig, axes = _figure(1, 2, size=(11.0, 4.5))
    for ax, unit, label in ((axes[0, 0], "m", "translations [mm]"), (axes[0, 1], "rad", "rotations [mrad]")):
        ps = [p for p in params if p.unit == unit]
        ax.set_title(f"identified joint errors, {label}")
        if not ps:
            ax.text(0.5, 0.5, "none identifiable", ha="center", va="center", transform=ax.transAxes)
            continue
        v = np.array([1e3 * p.value for p in ps])
        s = np.array([1e3 * (p.std or 0.0) for p in ps])
        lim = 1.25 * max(float(np.max(np.abs(v) + np.minimum(s, np.abs(v).max() + 1e-12))), 1e-9)
        x = np.arange(len(ps))
        ax.bar(x, v, yerr=np.minimum(s, 2 * lim), capsize=3, color="tab:blue", alpha=0.8)
        for k in np.flatnonzero(np.abs(v) + s > lim):
            ax.text(x[k], 0.9 * lim * np.sign(v[k] or 1), f"sigma {s[k]:.2g}", ha="center", fontsize=7)
        ax.set_ylim(-lim, lim)
        ax.set_xticks(x, [p.name for p in ps], rotation=60, ha="right", fontsize=8)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.grid(True, axis="y", alpha=0.3)
    return _png(fig)


def plot_accuracy_map(accuracy, title: str, poses: np.ndarray | None = None, label: str = "measured poses") -> bytes:
    """Predicted error over the workspace (a :class:`calib.plan.Accuracy`): top (x-y) and side (x-z)
    views of the measured point in the robot base frame, coloured by sqrt(trace) of the predicted
    covariance; ``poses`` (N x 3, base frame [m]) are marked with crosses."""
    fig, axes = _figure(1, 2, size=(11.0, 4.8))
    std, pts = accuracy.point_std, accuracy.workspace_points
    finite = np.isfinite(std)
    if not finite.any():
        for ax in axes[0]:
            ax.text(0.5, 0.5, "these poses do not determine the model", ha="center", va="center",
                    transform=ax.transAxes)
        return _png(fig)
    scale, unit = _unit(std[finite])
    lo, hi = float(std[finite].min() * scale), float(std[finite].max() * scale)
    for ax, (i, j) in zip(axes[0], ((0, 1), (0, 2)), strict=True):
        sc = ax.scatter(pts[finite, i], pts[finite, j], c=std[finite] * scale, s=6, cmap="viridis", vmin=lo, vmax=hi)
        if poses is not None and len(poses):
            ax.plot(poses[:, i], poses[:, j], "x", color="tab:red", ms=6, label=label)
            ax.legend(loc="best", fontsize=8)
        ax.set_xlabel(f"{AXES[i]} [m] (robot base frame)")
        ax.set_ylabel(f"{AXES[j]} [m] (robot base frame)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    fig.colorbar(sc, ax=axes[0, 1], label=f"predicted error [{unit}]")
    fig.suptitle(f"{title}: RMS {accuracy.rms * scale:.3g} {unit}, max {accuracy.max * scale:.3g} {unit} "
                 f"(noise {1e6 * accuracy.noise:.3g} um)", fontsize=10)
    return _png(fig)


def plot_accuracy(d: ReportData) -> bytes:
    """Predicted error of a campaign at the reported poses with the calibration's noise estimate,
    over the joint box those poses span (:func:`calib.plan.predict_accuracy`)."""
    from .plan import Constraints, predict_accuracy, tool_points

    r = d.calibration.result
    if d.nominal is None or r.measurement != "position" or r.n_markers != 1:
        return _note("accuracy map: point data only")
    if r.sessions and len(r.sessions) > 1:
        return _note("accuracy map: one instrument frame only (this calibration has one per session)")
    names = list(d.measurements.joint_names)
    qv = np.column_stack([d.measurements.q[:, names.index(n)] if n in names else np.zeros(len(d.measurements))
                          for n in d.nominal.chain_names])
    lo, hi = qv.min(axis=0), qv.max(axis=0)
    try:
        acc = predict_accuracy(d.nominal, qv, max(r.noise_estimate, 1e-15), components=r.components,
                               fix_base=r.fix_base, tool_offset=r.tool_offset(), workspace=1000,
                               constraints=Constraints(home=(lo + hi) / 2, joint_range=(hi - lo) / 2))
    except DataError as e:  # e.g. poses outside the joint limits
        return _note(f"accuracy map not available: {e}")
    poses = tool_points(d.nominal, qv, r.tool_offset())
    return plot_accuracy_map(acc, f"{r.robot}: predicted error, {len(qv)} poses", poses=poses)


def _note(text: str) -> bytes:
    fig, ax = _figure()
    ax[0, 0].text(0.5, 0.5, text, ha="center", va="center", wrap=True, transform=ax[0, 0].transAxes)
    ax[0, 0].set_axis_off()
    return _png(fig)


_PLOTTERS = {"workspace": plot_workspace, "errors": plot_errors, "histogram": plot_histogram,
             "parameters": plot_parameters, "accuracy": plot_accuracy}


# -- HTML -------------------------------------------------------------------------------------------
def summary_rows(d: ReportData) -> list[tuple[str, str]]:
    """The summary table: (quantity, value) rows."""
    r = d.calibration.result
    nb, na = d.norm(d.error_before), d.norm(d.error_after)
    red = 100.0 * (1.0 - _rms(na) / _rms(nb)) if _rms(nb) > 0 else 0.0
    rows = [
        ("robot, tool", f"{r.robot}, {r.tool}"),
        ("nominal URDF", str(r.urdf_path)),
        ("data", f"{d.data_path}: {len(d.measurements)} poses (identified on {r.n_poses})"),
        ("measured components", r.components + (" (instrument = base, fix_base)" if r.fix_base else "")),
        ("error RMS before / after", f"{1e3 * _rms(nb):.4g} mm / {1e3 * _rms(na):.4g} mm ({red:.4f} % reduction)"),
        ("error max before / after", f"{1e3 * nb.max():.4g} mm / {1e3 * na.max():.4g} mm"),
    ]
    for k in np.flatnonzero(d.mask):
        b, a = d.error_before[:, k], d.error_after[:, k]
        red_k = 100.0 * (1.0 - _rms(a) / _rms(b)) if _rms(b) > 0 else 0.0
        rows.append((f"{AXES[k]}: RMS before / after, max |e| before / after",
                     f"{1e3 * _rms(b):.4g} / {1e3 * _rms(a):.4g} mm, {1e3 * np.abs(b).max():.4g} / "
                     f"{1e3 * np.abs(a).max():.4g} mm ({red_k:.4f} %)"))
    if d.n_markers > 1:
        for k in range(1, d.n_markers + 1):
            sel = d.marker == k
            rows.append((f"marker {k}: RMS before / after ({int(sel.sum())} points)",
                         f"{1e3 * _rms(nb[sel]):.4g} mm / {1e3 * _rms(na[sel]):.4g} mm"))
    for name, at in d.sessions:
        rot = ""
        if d.rotation_before is not None:
            poses = np.unique(d.pose_index[at])
            rot = (f", orientation {1e3 * _rms(d.rotation_before[poses]):.4g} mrad / "
                   f"{1e3 * _rms(d.rotation_after[poses]):.4g} mrad")
        rows.append((f"session {name}: RMS before / after ({len(at)} points)",
                     f"{1e3 * _rms(nb[at]):.4g} mm / {1e3 * _rms(na[at]):.4g} mm{rot}"))
    if d.rotation_before is not None:
        rb, ra = d.rotation_before, d.rotation_after
        rows.append(("orientation error RMS before / after",
                     f"{1e3 * _rms(rb):.4g} mrad / {1e3 * _rms(ra):.4g} mrad (max {1e3 * rb.max():.4g} / "
                     f"{1e3 * ra.max():.4g} mrad)"))
    rows += [
        ("identifiable parameters", str(r.n_identifiable)),
        ("condition number", f"{r.condition_number:.3g}"),
        ("noise estimate", length(r.noise_estimate, 3)),
        ("solver", f"{r.solver_message} ({r.nfev} evaluations)"),
        ("instrument_T_base", "<br>".join(" ".join(f"{v:+.6f}" for v in row) for row in r.instrument_T_base)),
    ]
    return rows


def _fmt(value: float | None, unit: str) -> str:
    if value is None:
        return ""
    return f"{1e3 * value:+.6g} {'mm' if unit == 'm' else 'mrad'}"


def render_html(d: ReportData, pngs: dict[str, bytes]) -> str:
    """A self-contained HTML page: summary, parameters, the PNGs embedded as base64."""
    r = d.calibration.result
    e = html.escape
    rows = "\n".join(f"<tr><th>{e(k)}</th><td>{v if k == 'instrument_T_base' else e(v)}</td></tr>"
                     for k, v in summary_rows(d))
    # a parameter is either identified or absorbed: the natural order's answer when there is one
    natural = {k: v for k, v in ((r.identifiability or {}).get("absorbed_by") or {}).items() if v}
    if not natural:
        natural = {p.name: p.absorbed_by for p in r.parameters if not p.identifiable and p.absorbed_by}
    ident = "\n".join(
        f"<tr><td>{e(p.name)}</td><td>{_fmt(p.value, p.unit)}</td><td>{_fmt(p.std, p.unit)}</td></tr>"
        for p in r.parameters if p.identifiable and p.name not in natural
    )
    absorbed = "\n".join(
        f"<tr><td>{e(name)}</td><td>{e(', '.join(f'{k} x{v:+.3g}' for k, v in list(coefs.items())[:4]))}"
        "</td></tr>"
        for name, coefs in natural.items()
    )
    imgs = "\n".join(
        f'<h2>{e(name)}</h2>\n<img alt="{e(name)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'
        for name, png in pngs.items()
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>calib report: {e(r.robot)}</title>
<style>body{{font-family:sans-serif;max-width:1150px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 8px;text-align:left;font-family:monospace}}img{{max-width:100%}}</style>
</head><body>
<h1>Calibration report: {e(r.robot)}</h1>
<p>Errors are predicted minus measured, instrument frame{" (each session's own)" if d.sessions else ""}.
Before: nominal model after the initial registration (as the identification starts); after:
calibrated model.</p>
<table>
{rows}
</table>
<h2>identifiable parameters (value, std)</h2>
<table><tr><th>parameter</th><th>value</th><th>std</th></tr>
{ident}
</table>
<h2>not determined by these measurements (absorbed by)</h2>
<table><tr><th>parameter</th><th>absorbed by</th></tr>
{absorbed}
</table>
{imgs}
</body></html>
"""


def write_report(
    out: str | Path,
    calibration_dir: str | Path,
    data_path: str | Path,
    urdf: str | Path | None = None,
    force: bool = False,
    *,
    units: str | None = None,
    angles: str | None = None,
    reading: dict | None = None,
) -> ReportData:
    """Compute and write the report folder atomically (PNGs, ``report.html``, ``calib-manifest.json``).

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False (checked before any work).
        CalibError: matplotlib missing, inputs invalid (see :func:`compute`).
    """
    from .output import check_replaceable

    check_replaceable(out, force, folder=True)
    d = compute(calibration_dir, data_path, urdf, units=units, angles=angles, reading=reading)
    from .validation import check_output_path

    inputs = [calibration_dir, data_path, urdf, d.calibration.nominal_path, d.calibration.result.urdf_path]
    check_output_path(out, inputs, force=force, folder=True)  # never over an input
    _figure()  # fail early, before any folder is created, when matplotlib is missing

    def write(tmp: Path) -> None:
        pngs = {}
        for name in progress(PLOTS, label="plots"):
            pngs[name] = _PLOTTERS[name](d)
            (tmp / f"{name}.png").write_bytes(pngs[name])
        (tmp / "report.html").write_text(render_html(d, pngs), encoding="utf-8")

    write_folder(out, write, force=force)
    return d
