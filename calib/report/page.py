"""Calibration report: the plots people read a calibration by, and a self-contained HTML page.

``calib report --calibration result/ --data meas.npz --out report/`` writes, atomically:

- ``workspace.png``: nominal-model points against measured points (the seed paper's Fig. 4);
- ``errors.png``: per-point error before / after in x, y, z and norm (Figs. 5-6);
- ``histogram.png``: distribution of the per-point error before / after;
- ``parameters.png``: the identified joint errors with +-1 sigma [mm, mrad];
- ``accuracy.png``: the predicted error (Cramér-Rao, :mod:`calib.planning.plan`) of a campaign at these
  poses with the calibration's noise estimate, over the joint box they span (position data of one
  marker in one instrument frame; for other data no file is written and the page says why);
- ``report.html``: the summary, the chosen model and its cross-validation table, the warnings
  (``result.json``'s and the report's own), the outliers, the parameters (in ``calibrated.urdf``'s
  parametrisation, the one ``parameters.png`` draws), the joint-space terms with the campaign's
  payloads, and the PNGs embedded (base64): one file to send around.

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
from pathlib import Path

import numpy as np

from .._util.output import write_folder
from .._util.progress import progress
from .._util.text import length
from ..exceptions import CalibError, DataError
from .data import ReportData, compute, rms
from .text import model_line, payloads_line

PLOTS = ("workspace", "errors", "histogram", "parameters", "accuracy")
AXES = "xyz"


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
            T = d.calibration.result.instrument_T_base_se3(name, terms=True).inverse()  # the frame "after" is in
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
            if c == 1 and d.urdf_alone is not None:  # with joint-space terms: the URDF alone beside them
                eu = d.urdf_alone - d.measured
                vu = d.norm(eu) if r == 3 else eu[:, r]
                scale, unit = _unit(vu)
                ax.plot(idx, vu * scale, ".", ms=2, color="tab:gray", label=f"calibrated.urdf alone, RMS "
                        f"{rms(vu) * scale:.3g} {unit}")
            ax.plot(idx, v * scale, "o-", ms=3, lw=0.8, color="tab:red" if c == 0 else "tab:green")
            if c == 1 and d.urdf_alone is not None:
                ax.legend(fontsize=7, loc="upper right")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(f"{label} error [{unit}]")
            ax.set_title(f"{label}, {when}: RMS {rms(v) * scale:.3g} {unit}, max |e| "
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
        ax.set_title(f"{when}: RMS {rms(v) * scale:.3g} {unit}")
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
    """Predicted error over the workspace (a :class:`calib.planning.accuracy.Accuracy`): top (x-y) and side (x-z)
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


def accuracy_left_out(d: ReportData) -> str | None:
    """Why the report has no ``accuracy.png`` (the Cramér-Rao map is of position data with one marker
    and one instrument frame), or None."""
    r = d.calibration.result
    if d.nominal is None or r.measurement != "position" or r.n_markers != 1:
        return (f"the predicted-accuracy map is of the position of one point; this calibration is of "
                f"{r.measurement} data with {r.n_markers} marker(s)")
    if r.sessions and len(r.sessions) > 1:
        return "the predicted-accuracy map is in one instrument frame; this calibration has one per session"
    return None


def plot_accuracy(d: ReportData) -> bytes | str:
    """Predicted error of a campaign at the reported poses with the calibration's noise estimate,
    over the joint box those poses span (:func:`calib.planning.accuracy.predict_accuracy`); where
    the map does not apply or cannot be computed, why (text): no file rather than a blank one."""
    from ..planning.accuracy import predict_accuracy
    from ..planning.design import Constraints, tool_points

    r = d.calibration.result
    why = accuracy_left_out(d)
    if why:
        return why
    names = list(d.measurements.joint_names)
    qv = np.column_stack([d.measurements.q[:, names.index(n)] if n in names else np.zeros(len(d.measurements))
                          for n in d.nominal.chain_names])
    lo, hi = qv.min(axis=0), qv.max(axis=0)
    try:
        acc = predict_accuracy(d.nominal, qv, max(r.noise_estimate, 1e-15), components=r.components,
                               fix_base=r.fix_base, tool_offset=r.tool_offset(), workspace=1000,
                               constraints=Constraints(home=(lo + hi) / 2, joint_range=(hi - lo) / 2))
    except DataError as e:  # e.g. poses outside the joint limits
        return f"the predicted-accuracy map is not available for these poses: {e}"
    poses = tool_points(d.nominal, qv, r.tool_offset())
    return plot_accuracy_map(acc, f"{r.robot}: predicted error, {len(qv)} poses", poses=poses)


_PLOTTERS = {"workspace": plot_workspace, "errors": plot_errors, "histogram": plot_histogram,
             "parameters": plot_parameters, "accuracy": plot_accuracy}


# -- HTML -------------------------------------------------------------------------------------------
def summary_rows(d: ReportData) -> list[tuple[str, str]]:
    """The summary table: (quantity, value) rows."""
    r = d.calibration.result
    nb, na = d.norm(d.error_before), d.norm(d.error_after)
    pb, pa = d.pose_norm(d.error_before), d.pose_norm(d.error_after)  # identify's definition
    red = 100.0 * (1.0 - rms(pa) / rms(pb)) if rms(pb) > 0 else 0.0
    per_pose = " (per pose: RMS over its markers)" if d.n_markers > 1 else ""
    rows = [
        ("robot, tool", f"{r.robot}, {r.tool}"),
        ("nominal URDF", str(r.urdf_path)),
        ("data", f"{d.data_path}: {len(d.measurements)} poses (identified on {r.n_poses})"),
        ("measured components", r.components + (" (instrument = base, fix_base)" if r.fix_base else "")),
        (f"error RMS before / after{per_pose}",
         f"{1e3 * rms(pb):.4g} mm / {1e3 * rms(pa):.4g} mm ({red:.4f} % reduction)"),
        (f"error max before / after{per_pose}", f"{1e3 * pb.max():.4g} mm / {1e3 * pa.max():.4g} mm"),
    ]
    for k in np.flatnonzero(d.mask):
        b, a = d.error_before[:, k], d.error_after[:, k]
        red_k = 100.0 * (1.0 - rms(a) / rms(b)) if rms(b) > 0 else 0.0
        rows.append((f"{AXES[k]}: RMS before / after, max |e| before / after",
                     f"{1e3 * rms(b):.4g} / {1e3 * rms(a):.4g} mm, {1e3 * np.abs(b).max():.4g} / "
                     f"{1e3 * np.abs(a).max():.4g} mm ({red_k:.4f} %)"))
    if d.n_markers > 1:
        for k in range(1, d.n_markers + 1):
            sel = d.marker == k
            rows.append((f"marker {k}: RMS before / after ({int(sel.sum())} points)",
                         f"{1e3 * rms(nb[sel]):.4g} mm / {1e3 * rms(na[sel]):.4g} mm"))
    for name, at in d.sessions:
        rot = ""
        if d.rotation_before is not None:
            poses = np.unique(d.pose_index[at])
            rot = (f", orientation {1e3 * rms(d.rotation_before[poses]):.4g} mrad / "
                   f"{1e3 * rms(d.rotation_after[poses]):.4g} mrad")
        rows.append((f"session {name}: RMS before / after ({len(at)} points)",
                     f"{1e3 * rms(nb[at]):.4g} mm / {1e3 * rms(na[at]):.4g} mm{rot}"))
    if d.rotation_before is not None:
        rb, ra = d.rotation_before, d.rotation_after
        rows.append(("orientation error RMS before / after",
                     f"{1e3 * rms(rb):.4g} mrad / {1e3 * rms(ra):.4g} mrad (max {1e3 * rb.max():.4g} / "
                     f"{1e3 * ra.max():.4g} mrad)"))
    if d.urdf_alone is not None:
        pu = d.pose_norm(d.urdf_alone - d.measured)
        rows.append(("error RMS with the joint-space terms / calibrated.urdf alone",
                     f"{1e3 * rms(pa):.4g} mm / {1e3 * rms(pu):.4g} mm (no URDF field holds the terms)"))
    rows += [
        ("model", model_line(r)),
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


def _selection_html(r) -> str:
    """The cross-validation table of the model choice (``result.model_selection``), or ""."""
    if not r.model_selection:
        return ""
    from ..identification.selection.choice import Selection

    e = html.escape
    sel = Selection.from_dict(r.model_selection)
    rows = []
    for c in sel.candidates:
        name = (c.model if c.model != "full" else f"full, prior {c.prior:g}") + "".join(f" + {t}" for t in c.terms)
        rot = "" if c.cv_rotation_rms is None else f"{1e3 * c.cv_rotation_rms:.4g} mrad"
        chosen = "chosen" if (c.model, c.prior, c.terms) == (sel.model, sel.prior, sel.terms) else ""
        pos = f"{1e3 * c.cv_position_rms:.4f} mm" if np.isfinite(c.cv_position_rms) else "failed"
        rows.append(f"<tr><td>{e(name)}</td><td>{pos}</td><td>{rot}</td><td>{chosen}</td></tr>")
    return (f"<h2>model choice ({sel.folds}-fold cross-validation, held-out RMS)</h2>\n"
            "<table><tr><th>candidate</th><th>position</th><th>orientation</th><th></th></tr>\n"
            + "\n".join(rows) + "\n</table>")


def _notes_html(d: ReportData, left_out: list[str]) -> str:
    """The warnings (the calibration's, kept in result.json, and the report's), the outliers and
    what the page leaves out."""
    r, e = d.calibration.result, html.escape
    out = ""
    warnings = [*r.warnings, *d.warnings]
    if warnings:
        out += "<h2>warnings</h2>\n<ul>\n" + "\n".join(f"<li>{e(w)}</li>" for w in warnings) + "\n</ul>\n"
    if r.outliers:
        kept = "dropped from the fit" if r.dropped else "kept in the fit (--drop-outliers refits without them)"
        out += (f"<h2>outliers</h2>\n<p>{len(r.outliers)} pose(s) beyond 4 robust sigma of the final model (indices "
                f"of the identification campaign), {kept}: {e(', '.join(map(str, r.outliers)))}</p>\n")
    if left_out:
        out += "<p>" + "<br>".join(e(x) for x in left_out) + "</p>\n"
    return out


def render_html(d: ReportData, pngs: dict[str, bytes], left_out: list[str] | None = None) -> str:
    """A self-contained HTML page: summary, model choice, warnings and outliers, parameters, the
    PNGs embedded as base64 (``left_out``: lines saying which plots were not drawn and why)."""
    r = d.calibration.result
    e = html.escape
    rows = "\n".join(f"<tr><th>{e(k)}</th><td>{v if k == 'instrument_T_base' else e(v)}</td></tr>"
                     for k, v in summary_rows(d))
    # one view of what is determined, the one parameters.png draws and calibrated.urdf holds: the
    # exported parametrisation (the natural order, joint offsets and link lengths first, is the
    # summary's and result.json's identifiability)
    ident = "\n".join(
        f"<tr><td>{e(p.name)}</td><td>{_fmt(p.value, p.unit)}</td><td>{_fmt(p.std, p.unit)}</td></tr>"
        for p in r.parameters if p.identifiable
    )
    absorbed = "\n".join(
        f"<tr><td>{e(p.name)}</td><td>{e(', '.join(f'{k} x{v:+.3g}' for k, v in list(p.absorbed_by.items())[:4]))}"
        "</td></tr>" if p.absorbed_by else f"<tr><td>{e(p.name)}</td><td>held at its URDF value</td></tr>"
        for p in r.parameters if not p.identifiable
    )
    terms = "".join(
        f"<tr><td>{e(t['joint'] + '.' + t['term'])}</td><td>{t['value']:+.6g}</td>"
        f"<td>{'' if t['std'] is None else format(t['std'], '.3g')}</td><td>{e(t['unit'])}</td></tr>\n"
        for t in r.joint_terms)
    if terms:
        g = ",".join(f"{v:g}" for v in (r.gravity or ()))
        terms = ("<h2>joint-space terms (value, std; result.json's joint_terms, not in calibrated.urdf)</h2>\n"
                 f"<table><tr><th>term</th><th>value</th><th>std</th><th>unit</th></tr>\n{terms}</table>\n"
                 f"<p>{e(payloads_line(r.payloads))}; gravity {e(g)} m/s^2 (URDF base frame)</p>")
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
{_selection_html(r)}
{_notes_html(d, left_out or [])}
<h2>identifiable parameters (value, std; calibrated.urdf's parametrisation, as parameters.png)</h2>
<table><tr><th>parameter</th><th>value</th><th>std</th></tr>
{ident}
</table>
{terms}
<h2>not determined by the identification campaign (absorbed by; the same parametrisation: the natural
order, joint offsets and link lengths first, is result.json's identifiability)</h2>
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
    other_urdf: bool = False,
) -> ReportData:
    """Compute and write the report folder atomically (PNGs, ``report.html``, ``calib-manifest.json``).

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False (checked before any work).
        CalibError: matplotlib missing, inputs invalid (see :func:`compute`).
    """
    from .._util.output import check_output_path

    check_output_path(out, [calibration_dir, data_path, urdf], force=force, folder=True, kind="report")  # before work
    d = compute(calibration_dir, data_path, urdf, units=units, angles=angles, reading=reading, other_urdf=other_urdf)
    inputs = [calibration_dir, data_path, urdf, d.calibration.nominal_path, d.calibration.result.urdf_path]
    check_output_path(out, inputs, force=force, folder=True, kind="report")  # never over an input
    _figure()  # fail early, before any folder is created, when matplotlib is missing

    def write(tmp: Path) -> None:
        pngs, left_out = {}, []
        for name in progress(PLOTS, label="plots"):
            png = _PLOTTERS[name](d)
            if isinstance(png, str):  # does not apply to these data: no file rather than a blank one
                left_out.append(f"{name}.png: not drawn: {png}")
                continue
            pngs[name] = png
            (tmp / f"{name}.png").write_bytes(png)
        (tmp / "report.html").write_text(render_html(d, pngs, left_out), encoding="utf-8")

    write_folder(out, write, force=force, kind="report")
    return d
