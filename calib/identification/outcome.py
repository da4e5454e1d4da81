"""From a solved problem to its :class:`calib.result.CalibrationResult`: the analysis at the solution
(:mod:`calib.identification.analysis`: uncertainty, sanity, what absorbs what, the natural identifiability report),
the errors before and after, per session and per fixed point.

Contract: :func:`result` takes the problem and a :class:`Solved` (what the pipeline of
:mod:`calib.identification` decided and where it landed) and changes nothing but the problem's cache.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..model.identifiability import triangular
from ..result import CalibrationResult, ParameterEstimate
from . import analysis
from .camera import camera_section


@dataclass
class Solved:
    """What the identification pipeline decided, and where it landed.

    Attributes:
        x: the full parameter vector of the final fit.
        cols: its free parameters.
        full_cols: the free parameters of the complete fit (what the data determine).
        freed_weak: the complete fit freed weakly determined parameters (the data tell the robot's
            alignments from the URDF's).
        prior, model, loss: of the final fit.
        rows: the poses fitted (dropped outliers left out).
        fit: the final fit's :class:`calib.identification.solver.Fit`.
        outliers, dropped: pose indices flagged, and left out.
        selection: the cross-validation table (``Selection.to_dict()``), or None.
        nfev: model evaluations of the whole solve.
        x_urdf: with joint-space terms, the geometry the calibrated URDF holds
            (:func:`calib.identification.pipeline.urdf_geometry`), else None.
    """

    x: np.ndarray
    cols: np.ndarray
    full_cols: np.ndarray
    freed_weak: bool
    prior: float
    model: str
    loss: str
    rows: np.ndarray
    fit: object
    outliers: list[int]
    dropped: list[int]
    selection: dict | None
    nfev: int
    x_urdf: np.ndarray | None = None


def result(problem, s: Solved) -> CalibrationResult:
    """The analysis at the solution and the result (module docstring).

    Raises:
        IdentificationError: joint errors significantly beyond physically sane bounds
            (:func:`calib.identification.analysis.check_sane`).
    """
    x, cols, rows = s.x, s.cols, s.rows
    r, J = problem.evaluate(x, rows)
    unc = analysis.uncertainty(problem, J, r, cols, s.prior, rows)
    analysis.check_sane(problem, x, unc.std)
    # column relations only: R of the Jacobian (p x p) serves, and the N-row matrix can go
    R = triangular(J if len(rows) == len(problem.all_rows) else problem.full_jacobian(x))
    del J
    problem.forget()
    before_pos, before_rot = problem.errors(problem.x0)
    after_pos, after_rot = problem.errors(x)
    natural = analysis.natural_identifiability(problem, x, cols, nominal=not s.freed_weak, solution_r=R)
    fixed = _fixed_points(problem, x, unc.std) if problem.fixed_point else {}
    if problem.fixed_point:
        natural["undetermined"] = fixed.pop("undetermined")
        # what the base-placement gauge holds is undetermined, not "weakly determined"
        held = set(problem.names(problem.unresolved)) | {n for n in problem.layout.names if n.startswith(
            problem.robot.chain_names[0] + ".")}
        natural["weakly_determined"] = [n for n in natural.get("weakly_determined", []) if n not in held]
    w = problem.rotation_weight if problem.has_rotation else None
    meas = problem.measurements
    camera = None if problem.corners is None else camera_section(problem, x, rows, unc.covariance, before_pos,
                                                                 after_pos, s.outliers, s.x_urdf)
    return CalibrationResult(
        robot=problem.robot.name,
        urdf_path=str(Path(problem.robot.urdf_path).resolve()) if problem.robot.urdf_path else None,
        tool=problem.robot.tool,
        joint_names=list(meas.joint_names),
        joint_ranges={str(n): [float(c.min()), float(c.max())]
                      for n, c in zip(meas.joint_names, np.asarray(meas.q).T, strict=True)},
        components=problem.components,
        # the frame that goes with calibrated.urdf: with joint-space terms, the URDF geometry's own
        instrument_T_base=(problem.base0 * pin.exp6((x if s.x_urdf is None else s.x_urdf)[
            problem.layout.base_slice()])).homogeneous,
        parameters=_parameters(problem, s, unc.std, R),
        # over the poses fitted (dropped outliers left out); ``residuals`` keeps every pose
        rms_before=_rms(before_pos[rows]), max_before=float(before_pos[rows].max()),
        rms_after=_rms(after_pos[rows]), max_after=float(after_pos[rows].max()),
        n_poses=len(meas), n_identifiable=len(cols), condition_number=unc.condition_number,
        noise_estimate=unc.noise, chi2_per_dof=unc.chi2_per_dof,
        solver_status=s.fit.status, solver_message=s.fit.message, solver_success=s.fit.success, nfev=s.nfev,
        weak_directions=unc.weak, fix_base=problem.fix_base, measurement=meas.kind,
        instrument_identified=not problem.fix_base, n_markers=problem.n_markers,
        model=s.model, prior=float(s.prior), loss=s.loss,
        rotation_rms_before=None if before_rot is None else _rms(before_rot[rows]),
        rotation_rms_after=None if after_rot is None else _rms(after_rot[rows]),
        angular_noise_estimate=None if w is None else unc.noise / w,
        correlations=unc.correlations,
        prediction_std_rms=unc.prediction_std_rms if camera is None else camera["prediction_std"],
        covariance=_covariance(problem, unc.covariance),
        outliers=s.outliers, dropped=s.dropped, model_selection=s.selection,
        identifiability=natural, residuals=after_pos,
        sessions=_sessions(problem, x, s.x_urdf, before_pos, after_pos, rows),
        tool_per_session=problem.tool_per_session,
        warnings=_fit_warnings(s.fit),
        camera=camera,
        nominal_origins=problem.robot.chain_origins(),
        **_joint_terms(problem, s, unc.std),
        **fixed,
    )


def _joint_terms(problem, s: Solved, std: dict[int, float]) -> dict:
    """The joint-space terms the final fit freed (``joint_terms``), and with them the campaign's
    payloads and the gravity vector (:mod:`calib.model.jointterms`)."""
    lay = problem.layout
    terms = [i for i in lay.terms_indices() if i in set(s.cols.tolist())]
    if not terms:
        return {}
    # each term's feature over the poses fitted (N m of -g(q), or sin / cos): where it was not
    # extrapolated (calib.model.jointterms.extrapolation)
    at = {int(c): k for k, c in enumerate(lay.terms_indices())}
    phi = problem.terms.phi[s.rows]
    out = [{"joint": lay.group[i], "term": lay.names[i].split(".")[-1], "value": float(s.x[i]),
            "std": None if i not in std else float(std[i]), "unit": lay.units[i],
            "range": [float(phi[:, at[i]].min()), float(phi[:, at[i]].max())]} for i in terms]
    payloads, counts = np.unique(problem.payload, axis=0, return_counts=True)
    geo = [i for i in range(lay.size) if lay.group[i] != "points" and i not in set(lay.terms_indices().tolist())]
    urdf_pos = problem.errors(s.x_urdf)[0][s.rows]
    return {"joint_terms": out, "gravity": [float(g) for g in problem.gravity],
            "payloads": [{"mass": float(p[0]), "com": [float(v) for v in p[1:]], "poses": int(n)}
                         for p, n in zip(payloads, counts, strict=True)],
            "urdf_geometry": [float(s.x_urdf[i]) for i in geo], "rms_after_urdf": _rms(urdf_pos),
            "instrument_T_base_with_terms": (problem.base0 * pin.exp6(s.x[lay.base_slice()])).homogeneous.tolist()}


def _parameters(problem, s: Solved, std: dict[int, float], R: np.ndarray) -> list[ParameterEstimate]:
    """Every parameter but the fixed points' (``result.fixed_points``) and the joint-space terms'
    (``result.joint_terms``): value, std, and what absorbs those the data do not determine."""
    lay = problem.layout
    terms = set(lay.terms_indices().tolist())
    free = set(s.cols.tolist())
    held = np.array([i for i in range(lay.size) if i not in free], int)
    absorbed = analysis.absorbed_by(problem, R, s.cols, held)
    # identifiable: fitted here, or (held by a reduced model) determined in the complete model
    ident = free | (set(s.full_cols.tolist()) - free)
    return [
        ParameterEstimate(name=name, value=float(s.x[i]), unit=lay.units[i], std=std.get(i), identifiable=i in ident,
                          absorbed_by={} if i in ident else absorbed.get(i, {}), initial=float(problem.x0[i]),
                          free=i in free)
        for i, name in enumerate(lay.names)
        if lay.group[i] != "points" and i not in terms
    ]


def _covariance(problem, covariance: dict | None) -> dict | None:
    """The fitted parameters' covariance (:attr:`calib.identification.analysis.Uncertainty.covariance`)
    without the fixed points' (what predicting other poses needs: ``calib verify``'s expected error),
    ``{"parameters": [names], "matrix": [[...]]}`` in natural units."""
    if covariance is None:
        return None
    cols, cov = covariance["columns"], covariance["matrix"]
    keep = [k for k, c in enumerate(cols) if problem.layout.group[int(c)] != "points"]
    return {"parameters": [problem.layout.names[int(cols[k])] for k in keep],
            "matrix": [[float(v) for v in cov[k, keep]] for k in keep]}


def _fit_warnings(fit) -> list[str]:
    """A final fit still improving when its evaluation budget was spent is kept, at its best point,
    with a warning: never a refusal of legitimate data."""
    if fit.status != 0:
        return []
    return [f"the final fit was still improving when its budget of {fit.nfev} evaluations was spent ({fit.message}): "
            "the result is its best point; pass a larger max_nfev to solve() to continue"]


def _sessions(problem, x: np.ndarray, x_urdf: np.ndarray | None, before: np.ndarray, after: np.ndarray,
              rows: np.ndarray) -> list | None:
    """Per session (data with ``session``): its instrument frame (the one that goes with
    ``calibrated.urdf``, the URDF geometry ``x_urdf``'s with joint-space terms, and then the model's own
    too), poses and residuals before and after (over the poses fitted: dropped outliers left out)."""
    lay = problem.layout
    if problem.measurements.session is None:
        return None
    out = []
    for s, name in enumerate(lay.sessions):
        at = np.zeros(len(problem.all_rows), bool)
        at[rows] = problem.session_index[rows] == s
        frame = problem.session_instrument_T_base(x if x_urdf is None else x_urdf, s)
        entry = {"name": name, "instrument_T_base": frame.homogeneous.tolist(),
                 "n_poses": int(at.sum()), "rms_before": _rms(before[at]), "rms_after": _rms(after[at])}
        if x_urdf is not None:
            entry["instrument_T_base_with_terms"] = problem.session_instrument_T_base(x, s).homogeneous.tolist()
        if problem.tool_per_session:
            entry["tool_offset"] = [float(v) for v in x[lay.session_tool(s)[:3]]]
        out.append(entry)
    return out


def _fixed_points(problem, x: np.ndarray, std: dict[int, float]) -> dict:
    """Fixed-point data: the fixed points with their std, the known distances before (nominal
    model, points at its mean) and after, and what such data cannot determine."""
    lay = problem.layout
    s0 = lay.point_slice().start
    points = [{"id": int(pid), "xyz": [float(v) for v in x[s0 + 3 * k : s0 + 3 * k + 3]],
               "std": [float(std.get(s0 + 3 * k + a, 0.0)) for a in range(3)]}
              for k, pid in enumerate(lay.point_ids)]
    dist = problem.measurements.distances
    rows = []
    for a, b, d in ([] if dist is None else dist):
        ka, kb = lay.point_ids.index(int(a)), lay.point_ids.index(int(b))

        def between(v, ka=ka, kb=kb):
            return float(np.linalg.norm(v[s0 + 3 * ka : s0 + 3 * ka + 3] - v[s0 + 3 * kb : s0 + 3 * kb + 3]))

        rows.append({"a": int(a), "b": int(b), "known": float(d), "before": between(problem.x0),
                     "after": between(x)})
    first = problem.robot.chain_names[0]
    held = [n for n in problem.names(problem.unresolved) if not n.startswith(first + ".")]
    undetermined = [f"base placement: the rigid motion of the robot and the fixed points together (6; {first}'s "
                    f"error frame{' and ' + ', '.join(held) if held else ''} held at the URDF, instrument_T_base "
                    "is the identity, not identified)"]
    if problem.scale_gauge is not None:
        a, b, d0 = problem.scale_gauge
        undetermined.append(f"scale: undetermined without a known distance (held by the distance between points "
                            f"{a} and {b} at its value under the URDF, {d0:.6g} m)")
    return {"fixed_points": points, "fixed_point_distances": rows, "undetermined": undetermined}


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(d**2)))
