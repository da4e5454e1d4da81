"""Identification: the pipeline from a built problem to a result.

    problem -> complete fit (gauge, weakly determined, undetermined) -> [model selection] -> final
    fit -> outliers of the complete model with the chosen terms -> [without them: complete fit, model
    selection, final fit]
    -> analysis -> result

Each step has its own module with a small contract: the problem and its gauge (:mod:`.problem`), the
solver (:mod:`.solver`), model selection (:mod:`.selection`), the analysis at the solution
(:mod:`.analysis`) and the result (:mod:`calib.result`). Data flow one way: nothing downstream
changes the problem, but for one refinement: pose data whose noises were estimated get them
re-estimated from the complete fit (:meth:`IdentificationProblem.reestimate_rotation_weight`).

Which parameters the complete model frees, in this order:

1. the gauge-fixed complete set :attr:`IdentificationProblem.identifiable` (exact
   dependencies at every geometry removed, the instrument frame keeping what it absorbs);
2. of those, what this campaign determines where the fit stands: after the registration and the
   base-tool fit, and again where the complete fit lands, a parameter whose std (at the noise
   the linearised problem cannot fit) would exceed 5 % of the reach is held (:func:`_determined`);
   the fits' own steps never move along such a direction either (:mod:`calib.identification.gauss_newton`);
3. of those, the parameters that are dependent at the nominal geometry (URDF axes exactly
   parallel) or whose std at the solution is beyond 5 % of the reach are freed only when that
   lowers the cost significantly (F-test, :func:`calib.identification.analysis.significant`): a real robot's
   non-parallel axes do (UR5: 33 um of systematic error otherwise), noise does not; else they
   stay at nominal.

Whatever is not freed stays at its nominal value, its effect carried by what absorbs it: the fit is
the one the convention names, deterministic, not the solver's path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data.measurements import Measurements
from ..exceptions import ArgumentError, DataError, IdentificationError
from ..model.layout import POINTS
from ..result import CalibrationResult
from ..robot import Robot
from . import analysis, outcome
from .gauge import MODELS
from .problem import AssembledProblem
from .solver import LOSSES, fit_linearised

#: Rounds of "fit, then free what became determined where the fit landed" of the complete fit.
MAX_ROUNDS = 3
#: Poses with a residual row beyond this many robust sigmas are reported as outliers.
OUTLIER_THRESHOLD = 4.0



def complete_fit(problem: IdentificationProblem, rows: np.ndarray | None = None,
                 max_nfev: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """The unregularised complete model on ``rows`` and the parameters it frees (module docstring,
    steps 2 and 3).

    Returns:
        ``(cols, x, x_base_tool, freed)``: the freed parameters, the fit, the base-tool fit it started
        from, and whether weakly determined parameters were freed by the F-test (the data tell
        the robot's alignments from the URDF's).
    """
    rows = problem.all_rows if rows is None else np.asarray(rows)
    x_bt = problem.fit(problem.model_columns("base-tool"), 0.0, rows, max_nfev=max_nfev)
    # what is solved for, decided where the fit stands (the registration and the base-tool fit),
    # then again where it lands, until nothing more becomes determined
    cols = _determined(problem, x_bt, rows)
    x = problem.fit(cols, 0.0, rows, start=x_bt, max_nfev=max_nfev)
    for _ in range(MAX_ROUNDS):
        more = _determined(problem, x, rows)
        if set(more.tolist()) <= set(cols.tolist()):
            break
        cols = np.array([c for c in problem.identifiable if c in set(cols.tolist()) | set(more.tolist())], int)
        x = problem.fit(cols, 0.0, rows, start=x, max_nfev=max_nfev)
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


def _determined(problem: IdentificationProblem, x: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The gauge-fixed parameters (:attr:`IdentificationProblem.identifiable`) this campaign
    determines at the geometry ``x``: a direction whose std, at the noise the problem linearised
    there cannot fit, would exceed what a calibration can use is held
    (:func:`calib.identification.analysis.prune_undetermined`), as the gauge holds the rest, at its URDF value."""
    r, J = problem.evaluate(x, rows)
    return analysis.prune_undetermined(problem, J, problem.identifiable, r, linearised=True)


def _check_groups_left(problem: IdentificationProblem, rows: np.ndarray, n_dropped: int) -> None:
    """Dropping outliers must leave every session 3 poses (its instrument frame is fitted from them)
    and every fixed point 2 configurations (the data contract): else the fit would report a frame
    or a point that no kept pose determines.

    Raises:
        DataError: naming the session or the fixed point.
    """
    from ..data.measurements import MIN_SESSION_POSES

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
        prior: strength lambda >= 0 of the prior on the joint errors (:func:`calib.identification.solver.fit`).
        loss: ``"linear"``, ``"soft_l1"`` or ``"huber"``; robust losses use
            ``f_scale = 2 sigma``, sigma the robust (MAD) noise estimate of a linear fit.
        drop_outliers: leave out the poses flagged as outliers, then choose and fit the model
            again without them (else they are only reported).
        outlier_threshold: a pose is an outlier when one of its residual rows exceeds this
            many robust sigmas of a robust fit of the complete model with the chosen joint-space
            terms, on every pose (linearised at the final fit).

    Raises:
        IdentificationError: the solver produced non-finite values, or joint errors significantly
            beyond physically sane bounds.
        DataError: unknown model or loss, negative prior, too few poses left.
    """
    o = problem.options
    model = o["model"] if model is None else model
    prior = o["prior"] if prior is None else prior
    loss = o["loss"] if loss is None else loss
    drop_outliers = o["drop_outliers"] if drop_outliers is None else drop_outliers
    _check_options(problem, model, prior, loss)
    rows = problem.all_rows
    n_eval0 = problem.n_evaluations

    # 1. the complete model on every pose: its free parameters
    full_cols, x_full, x_bt, freed = complete_fit(problem, rows, max_nfev)
    if problem.reestimate_rotation_weight(x_full, full_cols, rows):  # pose data: noises from a better fit
        full_cols, x_full, x_bt, freed = complete_fit(problem, rows, max_nfev)
    # 2. the model, the prior and the joint-space terms, and the final fit
    f = _choose_and_fit(problem, model, prior, loss, rows, full_cols, x_full, x_bt, max_nfev)
    # 3. the outliers of a robust fit of the complete model with the chosen joint-space terms (they
    # fit what the geometry alone leaves at the heaviest payloads; a reduced model chosen for its
    # prediction leaves systematic residuals that are no pose's fault): reported, or left out and
    # steps 1-2 again
    judge = np.concatenate([full_cols, f.problem.term_columns(f.terms)])
    outliers = _outliers(f.problem, f.x, judge, rows, outlier_threshold)
    dropped: list[int] = []
    if drop_outliers and outliers:
        rows = _drop(problem, rows, outliers, full_cols)
        dropped = list(outliers)
        full_cols, x_full, x_bt, freed = complete_fit(problem, rows, max_nfev)
        f = _choose_and_fit(problem, model, prior, loss, rows, full_cols, x_full, x_bt, max_nfev)
    problem, terms = f.problem, f.terms
    x_urdf = urdf_geometry(problem, f.x, f.cols, rows, start=f.x_full) if len(problem.term_columns(terms)) else None
    return outcome.result(problem, outcome.Solved(f.x, f.cols, full_cols, freed, f.prior, f.model, loss, rows, f.fit,
                                                  outliers, dropped, f.selection, problem.n_evaluations - n_eval0,
                                                  x_urdf))


@dataclass
class _Final:
    """The chosen model (:func:`_choose_and_fit`) and its fit."""

    problem: IdentificationProblem  # with the chosen joint-space terms, if any
    model: str
    prior: float
    terms: tuple[str, ...]
    selection: dict | None
    x: np.ndarray
    cols: np.ndarray
    fit: object
    x_full: np.ndarray  # the complete geometric fit, in ``problem``'s layout


def _choose_and_fit(problem: IdentificationProblem, model: str, prior: float | None, loss: str, rows: np.ndarray,
                    full_cols: np.ndarray, x_full: np.ndarray, x_bt: np.ndarray, max_nfev: int | None) -> _Final:
    """The model, the prior and the joint-space terms (cross-validated with ``model="auto"``), then
    the final fit on ``rows``, warm-started from the cross-validation's fit of the chosen candidate."""
    o = problem.options
    selection, start = None, None
    terms = () if o["terms"] == "auto" or problem.terms is None else o["terms"]
    if model == "auto":
        from .selection.choice import select_model

        sel = select_model(problem, folds=o["folds"], priors=None if prior is None else [prior], rows=rows,
                           full_columns=full_cols, starts={"base-tool": x_bt, "full": x_full},
                           terms=o["terms"] if o["terms"] == "auto" or problem.terms is not None else ())
        model, prior, terms, selection, start = sel.model, sel.prior, sel.terms, sel.to_dict(), sel.x
        if sel.problem is not problem:  # the chosen model has joint-space terms: its problem is the larger one
            problem, x_full, x_bt = sel.problem, _padded(x_full, sel.problem), _padded(x_bt, sel.problem)
    prior = 0.0 if prior is None else float(prior)
    cols = np.concatenate([full_cols if model == "full" else problem.model_columns(model),
                           problem.term_columns(terms)])
    if start is None:
        start = x_full if model == "full" else x_bt
    x = problem.fit(cols, prior, rows, start=start, max_nfev=max_nfev)
    if loss != "linear":
        f_scale = 2 * analysis.robust_sigma(problem, x, rows)
        x = problem.fit(cols, prior, rows, start=x, loss=loss, f_scale=f_scale, max_nfev=max_nfev)
    return _Final(problem, model, prior, terms, selection, x, cols, problem.last_fit, x_full)


def _padded(x: np.ndarray, problem) -> np.ndarray:
    """``x`` with ``problem``'s joint-space terms after it, at 0."""
    return np.concatenate([x, np.zeros(problem.layout.size - len(x))])


def urdf_geometry(problem: IdentificationProblem, x: np.ndarray, cols: np.ndarray, rows: np.ndarray,
                  start: np.ndarray | None = None) -> np.ndarray:
    """What a URDF can hold of a model with joint-space terms: the joint error frames, the tool and
    the instrument frames that make the purely geometric robot closest to it on the campaign's poses
    (least squares of the two models' predictions), so that ``calibrated.urdf`` loaded alone is the
    best geometric calibration (to first order the geometric fit of the data itself) and not the
    geometric part of a model whose terms took over some of its work (on the laser-tracker data
    that part alone missed held-out poses by 1.3 mm where a geometric fit misses by 0.42).

    ``start`` (a full vector, e.g. the geometric complete fit, which is that robot to first order)
    is where the refit starts, else ``x`` without its terms.

    Returns:
        ``x`` with the terms at 0 and the geometry refitted (its instrument twists are the URDF's
        instrument frames: ``result.urdf_geometry``).
    """
    lay = problem.layout
    terms = lay.terms_indices()
    geo = np.array([c for c in cols if c not in set(terms.tolist()) and lay.block_of(int(c)).kind != POINTS], int)
    target = problem.evaluate(x, rows, jacobian=False)[0].copy()  # the model with terms, as residual rows
    x_geo = x.copy()
    x_geo[terms] = 0.0
    if start is not None:
        x_geo[geo] = start[geo]
    return _urdf_fit(problem, x_geo, geo, rows, target)


def _urdf_fit(problem, x_geo: np.ndarray, geo: np.ndarray, rows: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``x_geo`` with ``geo`` moved to minimise |r(x) - target|^2 (calib.identification.gauss_newton)."""
    from . import gauss_newton

    def fun_jac(y):
        z = x_geo.copy()
        z[geo] += y
        r, J = problem.evaluate(z, rows)
        return r - target, J[:, geo]

    sol = gauss_newton.solve(fun_jac, len(geo), problem.col_scale[geo])
    out = x_geo.copy()
    out[geo] += sol.y
    return out


def _check_options(problem: IdentificationProblem, model: str, prior: float | None, loss: str) -> None:
    """Raises: DataError: unknown model or loss, a prior not a finite number >= 0."""
    if loss not in LOSSES:
        raise DataError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    if model != "auto" and model not in MODELS:
        problem.model_columns(model)  # raises DataError
    if prior is not None and (not np.isfinite(prior) or not prior >= 0):
        raise DataError(f"prior must be a finite number >= 0, got {prior}")


def _outliers(problem: IdentificationProblem, x: np.ndarray, cols: np.ndarray, rows: np.ndarray,
              threshold: float) -> list[int]:
    """The poses a robust fit of ``cols`` (the complete model with the chosen joint-space terms;
    soft_l1, linearised at the final fit ``x``: :func:`calib.identification.solver.fit_linearised`)
    leaves beyond ``threshold`` robust sigmas."""
    sigma = analysis.robust_sigma(problem, x, rows)
    try:
        x_rob = fit_linearised(problem, x, cols, rows, "soft_l1", 2 * sigma, tol=max(0.01 * sigma, 1e-9))
    except IdentificationError:
        x_rob = x
    return analysis.outliers(problem, x_rob, rows, analysis.robust_sigma(problem, x_rob, rows), threshold)


def _drop(problem: IdentificationProblem, rows: np.ndarray, outliers: list[int], cols: np.ndarray) -> np.ndarray:
    """``rows`` without the outliers.

    Raises:
        DataError: too few measured values left, or a session or fixed point left without poses.
    """
    rows = np.array([i for i in rows if i not in set(outliers)], int)
    if int(problem.row_valid[rows].sum()) <= len(cols):
        raise DataError(f"dropping {len(outliers)} outlier poses leaves too few measured values")
    _check_groups_left(problem, rows, len(outliers))
    return rows


class IdentificationProblem(AssembledProblem):
    """The assembled identification problem (:class:`calib.identification.problem.AssembledProblem`, whose
    arguments it takes) and its solve."""

    def solve(self, max_nfev: int | None = None, **options) -> CalibrationResult:
        """Solve and report: :func:`solve` (options as there)."""
        return solve(self, max_nfev=max_nfev, **options)


def build_problem(robot: Robot, measurements: Measurements, **options) -> IdentificationProblem:
    """Build (but do not solve) the identification problem (:class:`IdentificationProblem`).

    Args:
        robot: the nominal robot.
        measurements: the campaign: points (N x 3), markers (N x K x 3, NaN rows masked), poses or
            fixed points.
        components: measured axes of the instrument used, e.g. ``"xy"`` for planar data.
        fix_base: the instrument frame is known (``instrument_T_base``, default identity) and not
            identified; joint 1's error frame then becomes identifiable.
        instrument_T_base: initial (or, with ``fix_base``, known) instrument <- base transform.
            Default: closed-form registration of the nominal model's points to the measured ones.
        tool_offset: initial measured point in the tool link frame [m] (default: its origin).
        rank_tol: relative tolerance of the identifiability test.
        seed: seed of the random geometry perturbation used by the rank test.
        angular_sigma: noise of the measured orientation [rad] (pose data; default: estimated).
        position_sigma: noise of the measured position [m] (pose data; default: estimated). Only
            their ratio matters: it weighs rotation residuals against position residuals.
        model, prior, loss, drop_outliers: what :meth:`solve` does when called without them.
            ``model="auto"`` chooses the model and the prior on held-out poses
            (:func:`calib.identification.selection.choice.select_model`); the API default is ``"full"`` (the complete
            model, what precise data need), the command line's is ``"auto"``.
        folds: None (default): the choice leaves each session out on data of several sessions, else
            each day out on data of several days (``measurements.day``), else scores by generalised
            cross-validation; K: K-fold cross-validation
            (:mod:`calib.identification.selection.folds`).
        distance_weight: fixed-point data: weight w of the known-distance rows ``w (|c_a - c_b| -
            d)`` (position noise over the distance's; default :data:`DISTANCE_WEIGHT`).
        tool_per_session: with several sessions (``measurements.session``), every session has its
            own tool parameters too (a different probe mount), not only its own instrument frame.
        terms: joint-space error terms (:mod:`calib.model.jointterms`): ``"compliance"``,
            ``"harmonics"``, both (``"compliance,harmonics"``) or ``"none"``, fitted with any model;
            default (None): with ``model="auto"`` both are candidates the cross-validation keeps only
            when they predict held-out poses better, else none.
        payload: the payload on the tool link for the compliance: a mass [kg], (mass, x, y, z) with
            the centre of mass [m] in the tool link's frame, or N x 4 (one per pose); default the
            campaign's own (``measurements.payload``), else none.
        gravity: the gravity vector in the robot base frame [m/s^2] (default (0, 0, -9.81): a robot
            standing on the floor; a wall or ceiling mount says otherwise).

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
