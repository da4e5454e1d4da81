"""Human-readable summary of a calibration result (what ``calib identify`` prints)."""

from __future__ import annotations

import numpy as np

from .._util.text import length
from ..exceptions import ArgumentError
from ..result import CalibrationResult
from .camera import camera_lines, pixels


def _fmt(value: float, unit: str) -> tuple[str, str]:
    return (f"{value * 1e3:+10.4f}", "mm" if unit == "m" else "mrad")


def model_line(result: CalibrationResult) -> str:
    """The chosen model in one line: model, prior, joint-space terms, loss, how it was chosen, the data."""
    sel = result.model_selection
    how = "as requested" if not sel else f"chosen on held-out poses: {sel['scored_by']}" if sel.get("scored_by") else \
        "chosen by cross-validation"
    prior = f", prior {result.prior:g}" if result.prior else ""
    loss = f", loss {result.loss}" if result.loss != "linear" else ""
    kinds = sorted({"compliance" if t["term"] == "compliance" else "harmonics" for t in result.joint_terms})
    terms = "".join(f" + {k}" for k in kinds)
    return f"model {result.model}{prior}{terms}{loss} ({how}), {result.measurement} data, {result.n_markers} marker(s)"


def _terms_lines(result: CalibrationResult) -> list[str]:
    """The joint-space terms (calib.model.jointterms), and what calibrated.urdf alone gives up without them."""
    if not result.joint_terms:
        return []
    lines = ["", f"calibrated.urdf alone (geometric: no URDF field holds joint-space terms) misses the campaign by "
             f"{length(result.rms_after_urdf)} RMS, the model with its terms by {length(result.rms_after)} "
             "(calib.load_calibration(...).positions includes them; docs/error-model.md)",
             f"{'joint-space term':32s} {'value':>10s} {'std':>10s} unit"]
    for t in result.joint_terms:
        std = "-" if t["std"] is None else f"{t['std']:.3g}"
        lines.append(f"{t['joint'] + '.' + t['term']:32s} {t['value']:10.3g} {std:>10s} {t['unit']}")
    if result.payloads:
        lines.append(payloads_line(result.payloads))
    return lines


#: At most this many distinct payloads are listed one by one (else their range).
MAX_PAYLOADS_LISTED = 6


def payloads_line(payloads: list[dict]) -> str:
    """``result.payloads`` in one bounded line: each distinct payload with its poses when there are
    few, else their number and range (a campaign of 300 poses each with its own mass made a line of
    6661 characters)."""
    n = sum(int(p["poses"]) for p in payloads)
    if len(payloads) <= MAX_PAYLOADS_LISTED:
        return "payloads of the campaign: " + ", ".join(
            f"{p['mass']:g} kg" + ("" if not any(p["com"]) else " at (" + ", ".join(f"{v:g}" for v in p["com"]) +
                                   ") m") + f" ({p['poses']} poses)" for p in payloads)
    masses = [float(p["mass"]) for p in payloads]
    far = max(float(np.linalg.norm(p["com"])) for p in payloads)
    com = f", centres of mass up to {far:.3g} m from the tool link" if far > 0 else ""
    return (f"payloads of the campaign: {len(payloads)} distinct over {n} poses, {min(masses):g} .. {max(masses):g} kg"
            f"{com} (result.json's payloads lists them)")


def summary(result: CalibrationResult, max_rows: int = 40) -> str:
    """Table of the significant identified errors, the aliases, and before/after residuals.

    A parameter is listed when it is identifiable and differs from its initial value by more than
    two standard deviations (and more than 1 nm / 1 nrad). A parameter is either listed there or
    among those "determined only in combination" (the natural order's absorbed ones), never both.
    Lengths are written in the unit their magnitude reads best in (:func:`length`).
    """
    if not isinstance(result, CalibrationResult):
        raise ArgumentError(f"summary(result) needs a calib.CalibrationResult (calib.identify(...), or "
                            f"calib.load_calibration(folder).result), got {type(result).__name__} {result!r:.60}")
    lines = _overview(result)
    lines += ["", f"{'parameter':32s} {'value':>10s} {'std':>10s} unit"]
    rows = _parameter_rows(result)
    lines += rows[:max_rows] or ["(no significant joint error)"]
    if len(rows) > max_rows:
        lines.append(f"... {len(rows) - max_rows} more in result.json")
    lines += _terms_lines(result)
    lines += camera_lines(result)
    lines += _identifiability_lines(result.identifiability, max_rows)
    lines += _fixed_point_lines(result, max_rows)
    if result.weak_directions:
        lines += ["", "weakest directions (relative singular value, std):"]
        for w in result.weak_directions[:3]:
            comps = ", ".join(f"{k} {v:+.2f}" for k, v in w.components.items())
            lines.append(f"  {w.relative_singular_value:.2e}  {length(w.std, 3)}  [{comps}]")
    return "\n".join(lines)


def _overview(result: CalibrationResult) -> list[str]:
    """Residuals, model, orientation, sessions, outliers and correlations: the summary's head."""
    corners = result.measurement == "corners"  # camera data: per-image reprojection RMS [px]
    res = pixels if corners else length
    lines = [
        f"robot {result.robot}, tool {result.tool}, {result.n_poses} {'images' if corners else 'poses'}, "
        f"components {result.components}",
        f"{'reprojection' if corners else 'residual'} RMS before {res(result.rms_before)} (max "
        f"{res(result.max_before)}), after {res(result.rms_after)} (max {res(result.max_after)}): "
        f"{100 * result.improvement:.2f} % reduction",
        f"{result.n_identifiable} identifiable parameters, condition number {result.condition_number:.3g}, "
        f"noise estimate {pixels(result.noise_estimate) if corners else length(result.noise_estimate, 3)}, "
        f"solver: {result.solver_message}",
        model_line(result),
    ]
    if result.rotation_rms_after is not None:
        lines.append(
            f"orientation RMS before {result.rotation_rms_before * 1e3:.4f} mrad, after "
            f"{result.rotation_rms_after * 1e3:.4f} mrad (angular noise estimate "
            f"{(result.angular_noise_estimate or 0) * 1e3:.3g} mrad)"
        )
    if result.chi2_per_dof is not None:
        by = "each image's own corner noise (its PnP)" if corners else "the stated measurement std"
        lines.append(f"weighted by {by}: chi-square per degree of freedom "
                     f"{result.chi2_per_dof:.3g} (about 1 when the stated noise and the model are right)")
    for s in result.sessions or []:
        tool = "" if "tool_offset" not in s else ", tool (" + ", ".join(f"{1e3 * v:.3f}" for v in s["tool_offset"]) + \
            ") mm"
        lines.append(f"session {s['name'] or '(one)'}: {s['n_poses']} poses, residual RMS before "
                     f"{length(s['rms_before'])}, after {length(s['rms_after'])}{tool}")
    if result.prediction_std_rms is not None:
        what = "" if not corners else " of the board" if result.camera["mount"] == "eye-to-hand" else " of the camera"
        lines.append(f"predicted position std{what} at the measured poses: {length(result.prediction_std_rms)} RMS")
    if result.outliers:
        kept = "dropped from the fit" if result.dropped else "kept in the fit (--drop-outliers to refit without)"
        lines.append(f"outliers (> 4 robust sigma): poses {', '.join(map(str, result.outliers))}; {kept}")
    for c in result.correlations[:5]:
        lines.append(f"strongly correlated: {c['a']} ~ {c['b']} (rho {c['rho']:+.3f})")
    if len(result.correlations) > 5:
        lines.append(f"... {len(result.correlations) - 5} more correlated pairs in result.json")
    return lines


def _parameter_rows(result: CalibrationResult) -> list[str]:
    """One line per significant identified error (and every tool parameter), natural aliases left out."""
    rows = []
    absorbed = {name for name, coefs in (result.identifiability or {}).get("absorbed_by", {}).items() if coefs}
    for p in result.parameters:
        if not p.identifiable or not p.free or p.name.startswith("base.") or p.name in absorbed:
            continue
        d = p.value - p.initial
        std = p.std or 0.0
        if abs(d) > max(2 * std, 1e-9) or p.name.startswith("tool."):
            v, unit = _fmt(p.value, p.unit)
            s, _ = _fmt(std, p.unit)
            rows.append(f"{p.name:32s} {v} {s.strip():>10s} {unit}")
    return rows


def _identifiability_lines(nat: dict | None, max_rows: int) -> list[str]:
    """What is determined only in combination, weakly or not at all (the natural-order report)."""
    lines: list[str] = []
    if nat and nat.get("absorbed_by"):
        aliased = [(name, coefs) for name, coefs in nat["absorbed_by"].items() if coefs]
        lines += [
            "",
            "determined only in combination (natural order: joint offsets and link lengths are kept,",
            "their aliases listed with what absorbs them; the values above are in calibrated.urdf's",
            "parametrisation, see docs/error-model.md):",
        ]
        for name, coefs in aliased[:max_rows]:
            terms = ", ".join(f"{k} x{v:+.3g}" for k, v in list(coefs.items())[:3])
            lines.append(f"  {name:30s} -> {terms}")
        if len(aliased) > max_rows:
            lines.append(f"  ... {len(aliased) - max_rows} more in result.json")
    if nat and nat.get("weakly_determined"):
        lines += ["", "weakly determined (separable only through nearly parallel axes): "
                  + ", ".join(nat["weakly_determined"])]
    if nat and nat.get("undetermined"):
        lines += ["", "not determined by these data:"] + [f"  {u}" for u in nat["undetermined"]]
    return lines


def _fixed_point_lines(result: CalibrationResult, max_rows: int) -> list[str]:
    """The identified fixed points and the known distances between them (fixed-point data)."""
    lines: list[str] = []
    if result.fixed_points:
        lines += ["", f"{len(result.fixed_points)} fixed points (robot base frame; xyz, std):"]
        for p in result.fixed_points[:max_rows]:
            xyz = ", ".join(f"{1e3 * v:.3f}" for v in p["xyz"])
            lines.append(f"  point {p['id']}: ({xyz}) mm, std {length(float(np.linalg.norm(p['std'])), 3)}")
    for d in result.fixed_point_distances[:max_rows]:
        lines.append(f"  distance {d['a']}-{d['b']}: known {length(d['known'])}, before {length(d['before'])}, "
                     f"after {length(d['after'])}")
    return lines
