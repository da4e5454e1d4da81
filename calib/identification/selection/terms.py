"""Which joint-space terms (:mod:`calib.model.jointterms`) the data support: the terms stage of the model
selection (:func:`calib.identification.selection.choice.select_model`, ``terms="auto"``).

A term is kept only when it passes four tests, the first three against what geometry alone gives:

1. *The campaign covers its feature.* A harmonic of order k of a joint is a candidate only where
   the campaign's range of that joint spans its period 2 pi / k (or, for a joint whose limits are
   closer than that, 80 % of its own range: a first harmonic of a joint limited to +-pi), a
   compliance only where the
   campaign's gravity torques on the joint span half their range over the joint limits
   (:meth:`calib.model.jointterms.JointTerms.for_campaign`, ``covered``): over less a harmonic is not
   told from the joint's geometry and a polynomial in its angle, and either predicts the rest of
   the robot's range by extrapolation (on the laser-tracker series, a wrist compliance fitted at
   nearly constant torque moved the predicted point by centimetres elsewhere). Terms the geometry
   makes exactly redundant are held by the gauge (:func:`calib.identification.gauge.terms_gauge`).
2. *It predicts held-out poses.* Scored on the same folds as the geometric candidates (the complete
   model on its prior path, the prior applying to the terms as to the joint errors, and the chosen
   reduced model), it must lower the held-out squared error of the best geometric candidate by more
   than :data:`TERMS_SE` standard errors of the paired difference: a new kind of model has to earn
   its place beyond the noise of choosing among many.
3. *It does not cost more where the campaign did not go.* A calibrated robot is used over its whole
   joint ranges, where held-out folds, drawn from the campaign, do not look. The variance the terms
   add to the predicted point there (the linearised covariance of the candidate's fit,
   ``sigma^2 (J^T J + lambda D^2)^-1``, against the geometric candidate of the same model and
   prior, at :data:`calib.model.jointterms.WORKSPACE_POSES` seeded configurations within the limits
   carrying the campaign's payloads) must stay below the held-out squared error they remove.
4. *It is determined.* A compliance whose value, in a candidate that passed and that the choice may
   make (within one standard error of the best), is below :data:`DETERMINED_STD` std is undetermined:
   it is taken out and the sets are scored again without it, until none of them has one (on a shipped
   TIAGo mocap session the default kept wrist compliances of 0.016 +- 0.027 and -15 +- 26 rad/(N m),
   which turned the wrist by degrees at a payload the campaign never carried). Harmonics are kept or
   not as a set (:func:`undetermined_terms`).

The first test's line: ``calib identify`` says which terms were not tried and why
(:func:`calib.model.jointterms.not_covered`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .crossval import Candidate, columns_of, complete_linearisation, cross_validate
from .folds import Folds

#: Joint-space terms are kept when they predict held-out poses better than geometry alone by more
#: than this many standard errors (test 2).
TERMS_SE = 2.0
#: A term kept must be this many std from zero (test 4).
DETERMINED_STD = 2.0


def choose_terms(problem, ext, geometric: list[Candidate], chosen: Candidate, priors, full_columns,
                 rows: np.ndarray, fd: Folds, starts: dict | None) -> tuple[list[Candidate], list[Candidate]]:
    """The candidates with each set of the terms ``ext`` holds, and those of them that pass tests 2
    to 4 (module docstring) against the scored geometric candidates ``geometric``. A compliance that
    test 4 finds undetermined is taken out of ``ext`` (its ``identifiable_terms``) and the sets are
    scored again without it.

    Args:
        problem: the geometric problem; ``ext`` the same with its term candidates
            (:meth:`calib.identification.problem.AssembledProblem.with_terms`).
        chosen: the geometric candidate the one-standard-error rule chose (scored again with terms
            when it is a reduced model).
        priors, full_columns, rows, fd, starts: as for :func:`calib.identification.selection.crossval.cross_validate`
            (``starts`` of ``problem``'s layout).

    Returns:
        ``(scored, kept)``.
    """
    moments: dict[str, np.ndarray] = {}  # test 3's workspace moments: the same in every round
    while True:  # each round takes at least one term out: it ends
        scored, kept = _tests(problem, ext, geometric, chosen, priors, full_columns, rows, fd, starts, moments)
        drop = undetermined_terms(ext, kept)
        if not drop:
            return scored, kept
        ext.identifiable_terms = np.array([i for i in ext.identifiable_terms if int(i) not in drop], int)


def _tests(problem, ext, geometric: list[Candidate], chosen: Candidate, priors, full_columns, rows: np.ndarray,
           fd: Folds, starts: dict | None, moments: dict) -> tuple[list[Candidate], list[Candidate]]:
    """The candidates with each set of ``ext``'s terms, scored, and those that pass tests 2 and 3
    (``moments``: test 3's :func:`workspace_moments`, ``"geo"`` and ``"ext"``, filled on first use)."""
    scored = _score_terms(ext, chosen, priors, full_columns, rows, fd, extended(starts, ext))
    best = min(geometric, key=lambda c: c.scored_rms)
    better = _beat_geometry(scored, best)
    if not better:
        return scored, []
    # test 3, every candidate linearised where the complete fit stands (as its prior path is)
    if not moments:
        Q, _, phi = ext.terms.at_workspace(problem.robot, ext.payload, ext.gravity)
        at = (starts or {}).get("full", best.scoring.x)
        moments["geo"] = workspace_moments(problem, at, Q, None)
        moments["ext"] = workspace_moments(ext, extended({"full": at}, ext)["full"], Q, phi)
    M_geo, M_ext = moments["geo"], moments["ext"]
    same = {(c.model, c.prior): c for c in geometric if np.isfinite(c.cv_position_rms)}
    kept = []
    for c in better:
        ref = same.get((c.model, c.prior), best)
        added = prediction_variance(M_ext, c) - prediction_variance(M_geo, ref)
        if added < float(np.mean(best.scoring.sq - c.scoring.sq)):
            kept.append(c)
    return scored, kept


def undetermined_terms(ext, candidates: list[Candidate]) -> set[int]:
    """Test 4: the columns (indices into x) of ``ext``'s compliances that a candidate the choice may
    make fits below :data:`DETERMINED_STD` of its std (``sigma^2 (J^T J + lambda D^2)^-1``). The
    candidates judged are those whose held-out squared errors exceed the best's by at most one
    standard error of the paired difference (the choice is among them): not the others (a candidate
    with a strong prior, far worse held out, shrinks a well-determined compliance below 2 std).

    Harmonics are not judged one by one: a set of them is kept or not as a whole by tests 2 and 3
    (taking out the pairs below 2 std and scoring the rest again kept pairs that noise alone had put
    above: wrist harmonics of 2.3 std on a simulated UR10 with compliance alone)."""
    if not candidates:
        return set()
    best = min(candidates, key=lambda c: c.scored_rms)
    columns = ext.layout.terms_indices()
    out: set[int] = set()
    for c in candidates:
        diff = c.scoring.sq - best.scoring.sq
        if np.mean(diff) > np.std(diff) / np.sqrt(len(diff)):
            continue
        sc = c.scoring
        std = np.sqrt(np.maximum(np.diag(sc.covariance()), 0.0))
        where = {int(col): k for k, col in enumerate(sc.cols)}
        for i, col in enumerate(columns.tolist()):
            if col in where and ext.terms.term[i] == "compliance" and \
                    abs(float(sc.x[col])) < DETERMINED_STD * float(std[where[col]]):
                out.add(col)
    return out


def extended(starts: dict | None, ext) -> dict | None:
    """Full-data solutions with the joint-space terms at 0 (the layout of ``ext``)."""
    if starts is None:
        return None
    n = len(ext.layout.terms_indices())
    return {k: np.concatenate([v, np.zeros(n)]) for k, v in starts.items()}


def _score_terms(problem, chosen: Candidate, priors, full_columns, rows: np.ndarray, fd: Folds,
                 starts: dict | None) -> list[Candidate]:
    """The candidates with each set of joint-space terms ``problem`` holds (compliance, harmonics,
    both): the complete model on the prior path (linearised at the complete fit, whose Jacobian
    already holds the terms' columns) and the chosen geometric model if it is a reduced one, on the
    same folds."""
    kinds = problem.terms.kinds
    sets = [(k,) for k in kinds] + ([tuple(kinds)] if len(kinds) > 1 else [])
    cands = [("full", float(p)) for p in priors]
    if chosen.model != "full":
        cands.append((chosen.model, chosen.prior))
    # one linearisation at the complete fit over the geometry and every term serves each set
    every = np.concatenate([np.asarray(full_columns, int), problem.term_columns(kinds)])
    where = {int(c): k for k, c in enumerate(every)}
    shared = None
    if starts is not None and "full" in starts:
        shared = complete_linearisation(problem, starts["full"], rows, every, fd)
    out = []
    done: dict[tuple[int, ...], list[Candidate]] = {}  # by the set's columns
    for terms in sets:
        extra = problem.term_columns(terms)
        if not len(extra):
            continue
        key = tuple(extra.tolist())
        if key in done:  # a kind with no term determined adds nothing to the set: the same scores
            out += [replace(c, terms=terms) for c in done[key]]
            continue
        mine = None if shared is None else columns_of(shared, np.array([where[int(c)] for c in
                                                                        np.concatenate([full_columns, extra])]))
        scored = cross_validate(problem, cands, len(fd.parts), 0, rows, full_columns, starts, extra_columns=extra,
                                fold_data=fd, linear=True, shared=mine)
        for c in scored:
            c.terms = terms
        done[key] = scored
        out += scored
    return out


def _beat_geometry(with_terms: list[Candidate], geometric: Candidate) -> list[Candidate]:
    """Test 2: the candidates with joint-space terms whose held-out squared errors are below the
    best geometric candidate's by more than :data:`TERMS_SE` standard errors of the paired
    difference (on purely geometric simulated truth, one standard error let compliance in on 1
    campaign of 45)."""
    out = []
    for c in with_terms:
        if not np.isfinite(c.cv_position_rms):
            continue
        diff = geometric.scoring.sq - c.scoring.sq
        if np.mean(diff) > TERMS_SE * np.std(diff) / np.sqrt(len(diff)):
            out.append(c)
    return out


def workspace_moments(problem, x: np.ndarray, Q: np.ndarray, phi: np.ndarray | None) -> np.ndarray:
    """``mean_n J_n^T J_n`` (P x P) of the first marker's position Jacobians ``J_n`` (3 x P) at the
    configurations ``Q`` (joint-space terms' features ``phi``), the model at ``x`` in the first
    session's instrument frame: what the mean predicted variance over them needs."""
    ev = problem.evaluator
    ev.set_parameters(x, problem.kinematics.session_base0[0])
    J = ev.measure(Q, phi=phi)[2][:, 0]
    return np.einsum("nij,nik->jk", J, J) / len(Q)


def prediction_variance(M: np.ndarray, c: Candidate) -> float:
    """Mean over the configurations of ``M`` (:func:`workspace_moments`) of the variance [m^2] of
    the predicted point under candidate ``c``'s fit: ``mean_n trace(J_n C J_n^T) = trace(C M)``,
    ``C = sigma^2 (J^T J + lambda D^2)^-1`` over its free parameters (what its scoring linearised)."""
    return float(np.sum(c.scoring.covariance() * M[np.ix_(c.scoring.cols, c.scoring.cols)]))
