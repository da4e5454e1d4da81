"""The cross-validation of candidate models: each scored by K-fold held-out errors, one fit per
candidate on all the poses and linearised fold fits (:mod:`calib.identification.selection.choice`'s module docstring).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from ..._util.progress import progress
from ...exceptions import CalibError
from ..rows import errors_from_residual
from ..solver import prior_scale
from .folds import GCV, Folds

#: The least ``1 - h`` generalised cross-validation divides by (a fit with as many parameters as rows).
MIN_GCV_DENOMINATOR = 1e-3


@dataclass
class Scoring:
    """What scoring kept of a candidate for the choice (:mod:`calib.identification.selection.choice`,
    :mod:`.terms`), dropped once the choice is made (:meth:`Candidate.release`)."""

    #: per held-out pose, what the choice scores [m^2] (the paired rule): its squared position error, or
    #: for pose data its whitened squared pose error (position rows plus the rotation rows as the fit weighs
    #: them, in metres of position noise: scored by position alone, reduced models that tie in position but
    #: are 40 % worse in rotation won on 4 of FIGAROH's 5 UR10 camera folds)
    sq: np.ndarray
    #: the candidate's full-data solution (full vector), None when its fit failed
    x: np.ndarray | None
    #: its free parameters, the Gram matrix of its fit there (J^T J + lambda D^2) and the residual
    #: variance: its covariance is sigma2 gram^-1 (:mod:`.terms`)
    cols: np.ndarray | None = None
    gram: np.ndarray | None = None
    sigma2: float | None = None
    _covariance: np.ndarray | None = field(default=None, init=False, repr=False)

    def covariance(self) -> np.ndarray:
        """``sigma2 gram^+`` over :attr:`cols`, the linearised covariance of the fit (computed once: the
        terms stage asks for it in several of its tests)."""
        if self._covariance is None:
            self._covariance = self.sigma2 * np.linalg.pinv(self.gram, hermitian=True)
        return self._covariance


@dataclass
class Candidate:
    """One scored candidate: its cross-validated held-out RMS (position [m], rotation [rad])."""

    model: str
    prior: float
    cv_position_rms: float
    cv_rotation_rms: float | None = None
    failed_folds: int = 0
    cv_position_se: float | None = None  # std error of the mean paired difference to the best [m^2]
    #: the joint-space terms (calib.model.jointterms) the candidate adds to its model
    terms: tuple[str, ...] = ()
    #: pose data: the held-out RMS of the whitened pose error [m of position noise], what the choice scores
    cv_pose_rms: float | None = None
    #: what scoring kept for the choice (not part of the result)
    scoring: Scoring | None = field(default=None, repr=False, compare=False)

    def to_row(self) -> dict:
        """The candidate's row of the cross-validation table (``result.json``): every field but
        :attr:`scoring`."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "scoring"}

    @property
    def scored_rms(self) -> float:
        """The held-out RMS the choice compares [m]: :attr:`cv_pose_rms` for pose data, else
        :attr:`cv_position_rms` (inf when the candidate failed)."""
        return self.cv_position_rms if self.cv_pose_rms is None else self.cv_pose_rms

    def release(self) -> None:
        """Drop what scoring kept for the choice (per-pose errors, solution, its linearisation)."""
        self.scoring = None


def cross_validate(
    problem,
    candidates: list[tuple[str, float]],
    folds: int = 5,
    seed: int = 0,
    rows: np.ndarray | None = None,
    full_columns: np.ndarray | None = None,
    starts: dict[str, np.ndarray] | None = None,
    extra_columns: np.ndarray | None = None,
    fold_data: Folds | None = None,
    linear: bool = False,
    shared: tuple | None = None,
) -> list[Candidate]:
    """K-fold cross-validated held-out errors of each ``(model, prior)`` on ``problem``'s data
    (module docstring: one fit per candidate on all ``rows``, linearised fold fits).

    Args:
        problem: a built :class:`calib.IdentificationProblem`.
        candidates: ``(model, prior)`` pairs.
        folds, seed: the partition (:func:`fold_indices`).
        rows: the poses (default all).
        full_columns: free parameters of ``full`` (default ``problem.model_columns("full")``).
        starts: full-data solutions to start from, by model (``"base-tool"``, ``"full"``; default
            fitted here). A candidate whose full-data fit fails scores inf.
        extra_columns: parameters free in every candidate (joint-space terms the user asked for).
        fold_data: the partition and the rows' layout (default made here from ``folds``, ``seed``).
        linear: on the prior path, score each prior's residual as the linearisation's (``r + J d``
            at the complete fit) instead of evaluating it (one kinematics pass less per prior).
        shared: the complete fit's linearisation over ``full_columns`` then ``extra_columns``
            (:func:`linearisation` with ``keep``, or :func:`columns_of` one), when the caller has it.
    """
    full_columns = problem.model_columns("full") if full_columns is None else np.asarray(full_columns, int)
    rows = problem.all_rows if rows is None else np.asarray(rows)
    starts = dict(starts or {})
    extra = np.zeros(0, int) if extra_columns is None else np.asarray(extra_columns, int)
    fd = Folds(problem, rows, folds, seed) if fold_data is None else fold_data
    if "base-tool" not in starts:
        starts["base-tool"] = problem.fit(problem.model_columns("base-tool"), 0.0, rows)
    out = []
    x_path = None
    # the unregularised complete fit's linearisation, for the prior path (first: its Jacobian is
    # usually the one the outlier step left in the problem's cache)
    if shared is None and "full" in starts and any(m == "full" for m, _ in candidates):
        shared = complete_linearisation(problem, starts["full"], rows, np.concatenate([full_columns, extra]), fd)
    for model, prior in progress(sorted(candidates, key=lambda c: (c[0] != "base-tool", c[0] != "offsets", c[1])),
                                 label="cross-validation"):
        cols = np.concatenate([full_columns if model == "full" else problem.model_columns(model), extra])
        try:
            if model == "full" and shared is not None:
                # the prior path, linearised at the complete fit: one Jacobian and one set of fold
                # Grams for every prior; a prior's solution is the Gauss-Newton step with it
                x = starts["full"] if prior == 0 and not len(extra) else _prior_step(problem, starts["full"], cols,
                                                                                      prior, shared[:2])
                if prior == 0 and not len(extra):
                    r = shared[2]
                elif linear:
                    r = shared[2] + shared[3] @ (x - starts["full"])[cols]
                else:
                    r = problem.evaluate(x, rows, jacobian=False)[0]
                lin = shared
            else:
                if model == "base-tool" and not len(extra):
                    x = starts["base-tool"]
                elif model == "full":
                    x_path = problem.fit(cols, prior, rows, start=starts["base-tool"] if x_path is None else x_path)
                    x = x_path
                else:
                    x = problem.fit(cols, prior, rows, start=starts["base-tool"])
                r, lin = _linearise_at(problem, x, cols, rows, fd)
        except CalibError:
            out.append(_failed(model, prior, folds, len(rows)))
            continue
        out.append(_score(problem, model, prior, cols, x, r, lin, fd))
    order = {c: k for k, c in enumerate(candidates)}
    return sorted(out, key=lambda c: order[(c.model, c.prior)])


def _linearise_at(problem, x: np.ndarray, cols: np.ndarray, rows: np.ndarray, fd: Folds) -> tuple:
    """The residual at ``x`` and the linearisation of the free columns ``cols`` there (the base-tool
    candidate's columns need no regressor)."""
    r, J = problem.evaluate(x, rows, joints=any(problem.layout.is_joint(int(c)) for c in cols))
    lin = linearisation(J[:, cols], r, fd.tests)
    del J
    return r, lin


def _score(problem, model: str, prior: float, cols: np.ndarray, x: np.ndarray, r: np.ndarray, lin: tuple,
           fd: Folds, terms: tuple[str, ...] = ()) -> Candidate:
    """A candidate's held-out errors (:mod:`.folds`): with generalised cross-validation, every pose's
    residual at the candidate's full-data solution ``x`` inflated by ``1 / (1 - h)^2`` (``h`` the
    mean leverage, ``tr((J^T J + lambda D^2)^-1 J^T J) / m``); with folds, per fold the Gauss-Newton
    step from ``x`` on the training rows, ``d = -(J_tr^T J_tr + lambda D^2)^-1 (J_tr^T r_tr + lambda
    D^2 (x - x0))``, and the held-out residual ``r_te + J_te d`` (leaving a session out, then with
    the held-out session's own frame fitted on its own rows)."""
    G, _, _, J, folds_ = lin
    D2 = prior * prior_scale(problem, cols) ** 2
    n = sum(len(t) for t in fd.parts)  # the folds partition the poses
    sq_pos = np.empty(n)
    sq_rot = np.empty(n) if problem.has_rotation else None
    sq = np.empty(n)  # pose data: the whitened pose error, position and weighted rotation rows
    if fd.kind == GCV:
        h = float(np.trace(_solve(G + np.diag(D2), G))) / max(len(r), 1)
        poses = fd.owner >= 0  # the global rows (known distances) belong to no pose
        pieces = [(fd.parts[0], poses, r[poses] / max(1.0 - h, MIN_GCV_DENOMINATOR))]
    else:
        g = J.T @ r + D2 * (x - problem.x0)[cols]
        at = {int(c): k for k, c in enumerate(cols)}
        pieces = []
        for f, (test, te, (G_te, J_te)) in enumerate(zip(fd.parts, fd.tests, folds_, strict=True)):
            # the fold's training Gram matrix and gradient: the whole ones less the test rows'
            J_te = J[te] if J_te is None else J_te
            r_te = r[te]
            d, *_ = np.linalg.lstsq(G - G_te + np.diag(D2), -(g - J_te.T @ r_te), rcond=None)
            r_fold = r_te + J_te @ d
            own = [at[int(c)] for c in (fd.own[f] if fd.own else ()) if int(c) in at]
            if own:  # the held-out session's instrument frame (and tool), fitted on its own poses
                step, *_ = np.linalg.lstsq(J_te[:, own], -r_fold, rcond=None)
                r_fold = r_fold + J_te[:, own] @ step
            pieces.append((test, te, r_fold))
    for test, te, r_fold in pieces:
        pos, rot = errors_from_residual(problem, r_fold, fd.owner[te], fd.marker[te], fd.is_rot[te], test,
                                                fd.weights[te])
        sq_pos[test] = pos**2
        sq[test] = pos**2
        if sq_rot is not None:
            sq_rot[test] = rot**2
            sq[test] += whitened_rotation_sq(r_fold, fd.owner[te], fd.is_rot[te], test)
    cand = Candidate(model, float(prior), float(np.sqrt(np.mean(sq_pos))),
                     None if sq_rot is None else float(np.sqrt(np.mean(sq_rot))), 0, terms=tuple(terms),
                     cv_pose_rms=None if sq_rot is None else float(np.sqrt(np.mean(sq))))
    # the fit's linearisation, for its covariance sigma^2 (G + D^2)^-1 (calib.identification.selection.terms)
    cand.scoring = Scoring(sq, x, cols, G + np.diag(D2), float(r @ r) / max(len(r) - len(cols), 1))
    return cand


def whitened_rotation_sq(r: np.ndarray, owner: np.ndarray, is_rot: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Per pose of ``poses`` (positions in the rows ``owner`` refers to), the sum of its rotation rows
    of ``r`` squared, as the fit weighs them (``w log3(R_pred R_meas^T)``, in m^2 of position noise)."""
    poses = np.asarray(poses)
    order = np.argsort(poses, kind="stable")
    at = order[np.searchsorted(poses[order], owner[is_rot])]
    return np.bincount(at, weights=r[is_rot] ** 2, minlength=len(poses))


def complete_linearisation(problem, x_full: np.ndarray, rows: np.ndarray, cols: np.ndarray, fd: Folds) -> tuple | None:
    """The complete fit's linearisation (:func:`linearisation` with ``keep``) over the columns
    ``cols`` at ``x_full``, which the prior path shares; None when the model cannot be evaluated
    there."""
    try:
        r0, J0 = problem.evaluate(x_full, rows)
    except CalibError:
        return None
    return linearisation(J0[:, cols], r0, fd.tests, keep=True)


def columns_of(lin: tuple, ix: np.ndarray) -> tuple:
    """The linearisation ``lin`` (:func:`linearisation`, with ``keep``) of the columns ``ix`` of
    its own: the same Gram matrices, sub-indexed, instead of new products of the rows."""
    G, g, r, J, folds = lin
    sub = np.ix_(ix, ix)
    return G[sub], g[ix], r, J[:, ix], [(G_te[sub], J_te[:, ix]) for G_te, J_te in folds]


def linearisation(J: np.ndarray, r: np.ndarray, tests: list[np.ndarray], keep: bool = False) -> tuple:
    """``(J^T J, J^T r, r, J, [(J_te^T J_te, J_te or None) per fold])`` of the free columns ``J`` at
    a candidate's solution: what every fold's Gauss-Newton step needs (with ``keep``, the test
    rows' J_te too, for a linearisation that serves many candidates)."""
    folds = []
    for te in tests:
        J_te = J[te]
        folds.append((J_te.T @ J_te, J_te if keep else None))
    return J.T @ J, J.T @ r, r, J, folds


def _prior_step(problem, x: np.ndarray, cols: np.ndarray, prior: float, gram: tuple) -> np.ndarray:
    """``x`` moved by the Gauss-Newton step of the problem with a prior of strength ``prior`` on the
    joint errors (:func:`calib.identification.solver.fit`'s objective), linearised at ``x`` (``gram``: ``J^T J``
    and ``J^T r`` there, over the free columns ``cols``)."""
    G, g = gram
    D2 = prior * prior_scale(problem, cols) ** 2
    d = _solve(G + np.diag(D2), -(g + D2 * (x - problem.x0)[cols]))
    out = x.copy()
    out[cols] += d
    return out


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A^-1 b`` for a symmetric positive (semi-)definite A: Cholesky, else (singular) least squares."""
    try:
        c = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, b, rcond=None)[0]
    return np.linalg.solve(c.T, np.linalg.solve(c, b))


def _failed(model: str, prior: float, folds: int, n: int) -> Candidate:
    cand = Candidate(model, float(prior), float("inf"), None, folds)
    cand.scoring = Scoring(np.full(n, np.inf), None)
    return cand
