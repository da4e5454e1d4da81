"""Identification: the pipeline from a built problem to a result.

    problem -> complete fit (gauge, weakly determined, undetermined) -> [outliers] -> [model
    selection] -> final fit -> analysis -> result

Each step has its own module with a small contract: the problem and its gauge
(:mod:`calib.problem`), the solver (:mod:`calib.solver`), model selection (:mod:`calib.selection`),
the analysis at the solution (:mod:`calib.analysis`) and the result (:mod:`calib.result`). Data flow
one way: nothing downstream changes the problem, but for one refinement: pose data whose noises
were estimated get them re-estimated from the complete fit (:meth:`IdentificationProblem.reestimate_rotation_weight`).

Which parameters the complete model frees, in this order:

1. the gauge-fixed complete set :attr:`calib.problem.IdentificationProblem.identifiable` (exact
   dependencies at every geometry removed, the instrument frame keeping what it absorbs);
2. of those, the parameters that are dependent at the nominal geometry (URDF axes exactly
   parallel) or whose std is beyond 5 % of the reach are freed only when that lowers the cost
   significantly (F-test, :func:`calib.analysis.significant`): a real robot's non-parallel axes
   do (UR5: 33 um of systematic error otherwise), noise does not; else they stay at nominal.

Whatever is not freed stays at its nominal value, its effect carried by what absorbs it: the fit is
the one the convention names, deterministic, not the solver's path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from . import analysis
from .exceptions import ArgumentError, DataError, IdentificationError
from .identifiability import triangular
from .measurements import Measurements
from .problem import MODELS, IdentificationProblem
from .result import CalibrationResult, ParameterEstimate
from .robot import Robot
from .solver import LOSSES, fit_linearised

#: Poses with a residual row beyond this many robust sigmas are reported as outliers.
OUTLIER_THRESHOLD = 4.0

__all__ = ["MODELS", "LOSSES", "IdentificationProblem", "build_problem", "identify", "solve", "complete_fit"]


def complete_fit(problem: IdentificationProblem, rows: np.ndarray | None = None,
                 max_nfev: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """The unregularised complete model on ``rows`` and the parameters it frees (module docstring).

    Returns:
        ``(cols, x, x_base_tool, freed)``: the freed parameters, the fit, the base-tool fit it started
        from, and whether weakly determined parameters were freed by the F-test (the data tell
        the robot's alignments from the URDF's).
    """
    rows = problem.all_rows if rows is None else np.asarray(rows)
    x_bt = problem.fit(problem.model_columns("base-tool"), 0.0, rows, max_nfev=max_nfev)
    cols = problem.identifiable.copy()
    x = problem.fit(cols, 0.0, rows, start=x_bt, max_nfev=max_nfev)
    cost, m = problem.last_fit.cost, int(problem.row_valid[rows].sum())
    # candidates to hold at nominal: determined only through deviations from the nominal
    # alignments, or separated only by noise (std beyond 5 % of the reach)
    r, J = problem.evaluate(x, rows)
    loose = set(analysis.weak_at_nominal(problem, x, cols).tolist())
    loose |= set(cols.tolist()) - set(analysis.prune_undetermined(problem, J, cols, r).tolist())
    if loose:
        hold = np.array(sorted(loose), int)
        small = np.array([c for c in cols if c not in loose], int)
        x_small = problem.fit(small, 0.0, rows, start=_reset(problem, x, hold), max_nfev=max_nfev)
        if not analysis.significant(problem.last_fit.cost, cost, len(hold), m, len(cols)):
            return small, x_small, x_bt, False
        return cols, x, x_bt, True
    return cols, x, x_bt, False


def _check_groups_left(problem: IdentificationProblem, rows: np.ndarray, n_dropped: int) -> None:
    """Dropping outliers must leave every session 3 poses (its instrument frame is fitted from them)
    and every fixed point 2 configurations (the data contract): else the fit would report a frame
    or a point that no kept pose determines.

    Raises:
        DataError: naming the session or the fixed point.
    """
    from .measurements import MIN_SESSION_POSES

    meas = problem.measurements
    if meas.session is not None and len(problem.layout.sessions) > 1:
        left = np.bincount(problem.session_index[rows], minlength=len(problem.layout.sessions))
        for s, n in enumerate(left):
            if n < MIN_SESSION_POSES:
                raise DataError(f"dropping the {n_dropped} outlier poses leaves session {problem.layout.sessions[s]} "
                                f"{n} pose(s), fewer than the {MIN_SESSION_POSES} that fit its instrument frame; "
                                "check that session's data, or identify without --drop-outliers")
    if problem.fixed_point:
        ids, counts = np.unique(meas.point_id[rows], return_counts=True)
        lost = sorted(set(np.unique(meas.point_id).tolist()) - set(ids.tolist())) + ids[counts < 2].tolist()
        if lost:
            raise DataError(f"dropping the {n_dropped} outlier configurations leaves fixed point {lost[0]} fewer than "
                            "2 configurations; check its data, or identify without --drop-outliers")


def _reset(problem: IdentificationProblem, x: np.ndarray, cols: np.ndarray) -> np.ndarray:
    x = x.copy()
    x[cols] = problem.x0[cols]
    return x


def solve(
    problem: IdentificationProblem,
    max_nfev: int | None = None,
    *,
    model: str | None = None,
    prior: float | None = None,
    loss: str | None = None,
    drop_outliers: bool | None = None,
    outlier_threshold: float = OUTLIER_THRESHOLD,
) -> CalibrationResult:
    """Solve by nonlinear least squares and report what the data determine.

    Arguments left as None take the problem's options (see :class:`IdentificationProblem`).

    Args:
        model: ``"full"`` (complete parametrisation), ``"offsets"``, ``"base-tool"``
            (:meth:`IdentificationProblem.model_columns`) or ``"auto"`` (cross-validated choice; a
            given ``prior`` is then the only one tried for ``full``).
        prior: strength lambda >= 0 of the prior on the joint errors (:func:`calib.solver.fit`).
        loss: ``"linear"``, ``"soft_l1"`` or ``"huber"``; robust losses use
            ``f_scale = 2 sigma``, sigma the robust (MAD) noise estimate of a linear fit.
        drop_outliers: leave out the poses flagged as outliers before the model is chosen and
            fitted (else they are only reported).
        outlier_threshold: a pose is an outlier when one of its residual rows exceeds this
            many robust sigmas of a robust fit of the complete model.

    Raises:
        IdentificationError: the solver did not converge, produced non-finite values, or joint
            errors significantly beyond physically sane bounds.
        DataError: unknown model or loss, negative prior, too few poses left.
    """
    o = problem.options
    model = o["model"] if model is None else model
    prior = o["prior"] if prior is None else prior
    loss = o["loss"] if loss is None else loss
    drop_outliers = o["drop_outliers"] if drop_outliers is None else drop_outliers
    if loss not in LOSSES:
        raise DataError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    if model != "auto" and model not in MODELS:
        problem.model_columns(model)  # raises DataError
    if prior is not None and (not np.isfinite(prior) or not prior >= 0):
        raise DataError(f"prior must be a finite number >= 0, got {prior}")
    rows = problem.all_rows
    n_eval0 = problem.n_evaluations

    # 1. the complete model on every pose: its free parameters, and the outliers of a robust fit
    full_cols, x_full, x_bt, freed = complete_fit(problem, rows, max_nfev)
    if problem.reestimate_rotation_weight(x_full, full_cols, rows):  # pose data: noises from a better fit
        full_cols, x_full, x_bt, freed = complete_fit(problem, rows, max_nfev)
    sigma = analysis.robust_sigma(problem, x_full, rows)
    try:  # the outliers' robust fit, linearised at the complete fit (calib.solver.fit_linearised)
        x_rob = fit_linearised(problem, x_full, full_cols, rows, "soft_l1", 2 * sigma, tol=max(0.01 * sigma, 1e-9))
    except IdentificationError:
        x_rob = x_full
    outliers = analysis.outliers(problem, x_rob, rows, analysis.robust_sigma(problem, x_rob, rows),
                                 outlier_threshold)
    dropped: list[int] = []
    if drop_outliers and outliers:
        rows = np.array([i for i in rows if i not in set(outliers)], int)
        if int(problem.row_valid[rows].sum()) <= len(full_cols):
            raise DataError(f"dropping {len(outliers)} outlier poses leaves too few measured values")
        _check_groups_left(problem, rows, len(outliers))
        dropped = list(outliers)
        full_cols, x_full, x_bt, freed = complete_fit(problem, rows, max_nfev)

    # 2. the model and the prior
    selection = None
    if model == "auto":
        from .selection import select_model

        sel = select_model(problem, folds=o["folds"], priors=None if prior is None else [prior], rows=rows,
                           full_columns=full_cols, starts={"base-tool": x_bt, "full": x_full})
        model, prior, selection = sel.model, sel.prior, sel.to_dict()
    prior = 0.0 if prior is None else float(prior)

    # 3. the final fit, warm-started (from the cross-validation's fit of the chosen candidate)
    cols, start = (full_cols, x_full) if model == "full" else (problem.model_columns(model), x_bt)
    if selection is not None and sel.x is not None:
        start = sel.x
    x = problem.fit(cols, prior, rows, start=start, max_nfev=max_nfev)
    if loss != "linear":
        f_scale = 2 * analysis.robust_sigma(problem, x, rows)
        x = problem.fit(cols, prior, rows, start=x, loss=loss, f_scale=f_scale, max_nfev=max_nfev)
    return _result(problem, x, cols, full_cols, freed, prior, rows, model, loss, problem.last_fit, outliers,
                   dropped, selection, problem.n_evaluations - n_eval0)


def _result(problem, x, cols, full_cols, freed_weak, prior, rows, model, loss, fit, outliers, dropped, selection,
            nfev):
    """4. the analysis at the solution (:mod:`calib.analysis`) and the result."""
    lay = problem.layout
    r, J = problem.evaluate(x, rows)
    unc = analysis.uncertainty(problem, J, r, cols, prior, rows)
    analysis.check_sane(problem, x, unc.std)
    free = set(cols.tolist())
    held = np.array([i for i in range(lay.size) if i not in free], int)
    # column relations only: R of the Jacobian (p x p) serves, and the N-row matrix can go
    R = triangular(J if len(rows) == len(problem.all_rows) else problem.full_jacobian(x))
    del J
    problem.forget()
    absorbed = analysis.absorbed_by(problem, R, cols, held)
    before_pos, before_rot = problem.errors(problem.x0)
    after_pos, after_rot = problem.errors(x)
    natural = analysis.natural_identifiability(problem, x, cols, nominal=not freed_weak, solution_r=R)
    # identifiable: fitted here, or (held by a reduced model) determined in the complete model
    ident = free | (set(full_cols.tolist()) - free)
    params = [
        ParameterEstimate(
            name=name,
            value=float(x[i]),
            unit=lay.units[i],
            std=unc.std.get(i),
            identifiable=i in ident,
            absorbed_by={} if i in ident else absorbed.get(i, {}),
            initial=float(problem.x0[i]),
            free=i in free,
        )
        for i, name in enumerate(lay.names)
        if lay.group[i] != "points"  # fixed points: result.fixed_points
    ]
    fixed = _fixed_points(problem, x, unc.std) if problem.fixed_point else {}
    if problem.fixed_point:
        natural["undetermined"] = fixed.pop("undetermined")
        # what the base-placement gauge holds is undetermined, not "weakly determined"
        held = set(problem.names(problem.unresolved)) | {n for n in lay.names if n.startswith(
            problem.robot.chain_names[0] + ".")}
        natural["weakly_determined"] = [n for n in natural.get("weakly_determined", []) if n not in held]
    T = problem.base0 * pin.exp6(x[lay.base_slice()])
    w = problem.rotation_weight if problem.has_rotation else None
    meas = problem.measurements
    return CalibrationResult(
        robot=problem.robot.name,
        urdf_path=str(Path(problem.robot.urdf_path).resolve()) if problem.robot.urdf_path else None,
        tool=problem.robot.tool,
        joint_names=list(meas.joint_names),
        joint_ranges={
            str(n): [float(c.min()), float(c.max())]
            for n, c in zip(meas.joint_names, np.asarray(meas.q).T, strict=True)
        },
        components=problem.components,
        instrument_T_base=T.homogeneous,
        parameters=params,
        # over the poses fitted (dropped outliers left out); ``residuals`` keeps every pose
        rms_before=_rms(before_pos[rows]),
        max_before=float(before_pos[rows].max()),
        rms_after=_rms(after_pos[rows]),
        max_after=float(after_pos[rows].max()),
        n_poses=len(meas),
        n_identifiable=len(cols),
        condition_number=unc.condition_number,
        noise_estimate=unc.noise,
        chi2_per_dof=unc.chi2_per_dof,
        solver_status=fit.status,
        solver_message=fit.message,
        solver_success=fit.success,
        nfev=nfev,
        weak_directions=unc.weak,
        fix_base=problem.fix_base,
        measurement=problem.measurements.kind,
        instrument_identified=not problem.fix_base,
        n_markers=problem.n_markers,
        model=model,
        prior=float(prior),
        loss=loss,
        rotation_rms_before=None if before_rot is None else _rms(before_rot[rows]),
        rotation_rms_after=None if after_rot is None else _rms(after_rot[rows]),
        angular_noise_estimate=None if w is None else unc.noise / w,
        correlations=unc.correlations,
        prediction_std_rms=unc.prediction_std_rms,
        outliers=outliers,
        dropped=dropped,
        model_selection=selection,
        identifiability=natural,
        residuals=after_pos,
        sessions=_sessions(problem, x, before_pos, after_pos, rows),
        tool_per_session=problem.tool_per_session,
        **fixed,
    )


def _sessions(problem: IdentificationProblem, x: np.ndarray, before: np.ndarray, after: np.ndarray,
              rows: np.ndarray) -> list | None:
    """Per session (data with ``session``): its instrument frame, poses and residuals before and
    after (over the poses fitted: dropped outliers left out)."""
    lay = problem.layout
    if problem.measurements.session is None:
        return None
    out = []
    for s, name in enumerate(lay.sessions):
        at = np.zeros(len(problem.all_rows), bool)
        at[rows] = problem.session_index[rows] == s
        entry = {"name": name, "instrument_T_base": [[float(v) for v in row] for row in
                                                     problem.session_instrument_T_base(x, s).homogeneous],
                 "n_poses": int(at.sum()), "rms_before": _rms(before[at]), "rms_after": _rms(after[at])}
        if problem.tool_per_session:
            entry["tool_offset"] = [float(v) for v in x[lay.session_tool(s)[:3]]]
        out.append(entry)
    return out


def _fixed_points(problem: IdentificationProblem, x: np.ndarray, std: dict[int, float]) -> dict:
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


def build_problem(robot: Robot, measurements: Measurements, **options) -> IdentificationProblem:
    """Build (but do not solve) the identification problem; see :class:`IdentificationProblem`.

    Raises:
        ArgumentError: ``robot`` is not a :class:`calib.Robot` or ``measurements`` not a
            :class:`calib.Measurements` (a file name: read it with ``calib.load_measurements``).
    """
    if not isinstance(robot, Robot):
        raise ArgumentError(f"robot must be a calib.Robot (calib.load_robot(urdf) or calib.load_robot(robot='ur5')), "
                            f"got {type(robot).__name__} {robot!r:.60}")
    if not isinstance(measurements, Measurements):
        raise ArgumentError(f"measurements must be a calib.Measurements (read a file with "
                            f"calib.load_measurements(path, robot=robot)), got {type(measurements).__name__} "
                            f"{measurements!r:.60}")
    return IdentificationProblem(robot, measurements, **options)


def identify(robot: Robot, measurements: Measurements, **options) -> CalibrationResult:
    """Identify the error model from a campaign; options as for :class:`IdentificationProblem`
    (``model="auto"`` for the cross-validated choice of model and prior; default ``"full"``)."""
    return build_problem(robot, measurements, **options).solve()
