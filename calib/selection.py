"""Model selection: which candidate model, and how strong a prior, the data support.

With tens of noisy samples (a camera, motion capture: millimetre noise), fitting every
identifiable parameter overfits: held-out accuracy gets worse than fitting only the instrument and
tool frames. The candidates are the reduced models users know (``base-tool``, ``offsets``) and the
complete model (``full``) with a prior of strength lambda on the joint errors
(:func:`calib.solver.fit`; lambda = (sigma / sigma_prior)^2, 0 = no
prior). Each candidate is scored by K-fold cross-validation on the user's own data: fit on K-1
folds, predict the held-out fold, pool the held-out position errors over the folds into an RMS.
The simplest candidate within one standard error of the best wins.

Cost: about one fit, not K x candidates. Each candidate is fitted once on all the poses (the prior
path: one Gauss-Newton step with the prior from the unregularised complete fit); a fold's fit is then
the Gauss-Newton step
from that solution on the fold's training rows, ``d = -(J_tr^T J_tr + lambda D^2)^-1 (J_tr^T r_tr +
lambda D^2 (x - x0))``, and its held-out residual ``r_te + J_te d``: exact to first order in how
much leaving a fold out moves the solution (tests/test_selection.py checks it against refitting).
One Jacobian evaluation per candidate serves every fold; the priors share the complete fit's
Jacobian and its per-fold Gram matrices (the prior path is linearised there), each with its own
residual.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .exceptions import CalibError, DataError
from .folds import Folds, fold_indices
from .progress import progress
from .solver import prior_scale

__all__ = ["PRIORS", "TERMS_SE", "Candidate", "Selection", "cross_validate", "fold_indices", "select_model"]

#: Joint-space terms are kept when they predict held-out poses better than geometry alone by more
#: than this many standard errors (:func:`_beat_geometry`).
TERMS_SE = 2.0
#: The lambda grid searched for ``full`` (0 = unregularised); lambda = (noise / prior std)^2.
PRIORS = (0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)


@dataclass
class Candidate:
    """One scored candidate: its cross-validated held-out RMS (position [m], rotation [rad])."""

    model: str
    prior: float
    cv_position_rms: float
    cv_rotation_rms: float | None = None
    failed_folds: int = 0
    cv_position_se: float | None = None  # std error of the mean paired difference to the best [m^2]
    #: the joint-space terms (calib.jointterms) the candidate adds to its model
    terms: tuple[str, ...] = ()


@dataclass
class Selection:
    """The cross-validation table and the chosen candidate."""

    model: str
    prior: float
    folds: int
    seed: int
    candidates: list[Candidate] = field(default_factory=list)
    #: the chosen candidate's parameters on all the poses (full vector; what the final fit starts from)
    x: np.ndarray | None = field(default=None, repr=False, compare=False)
    #: the chosen candidate's joint-space terms
    terms: tuple[str, ...] = ()
    #: the problem the chosen candidate is of: with its terms (:meth:`calib.problem.AssembledProblem.with_terms`)
    problem: object = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        return {
            "model": self.model,
            "prior": self.prior,
            "terms": list(self.terms),
            "folds": self.folds,
            "seed": self.seed,
            # a candidate that failed on a fold scores inf: stored as null (JSON has no inf)
            "candidates": [
                {k: (None if isinstance(v, float) and not np.isfinite(v) else list(v) if isinstance(v, tuple) else v)
                 for k, v in vars(c).items()}
                for c in self.candidates
            ],
        }

    @classmethod
    def from_dict(cls, d: dict) -> Selection:
        cands = [Candidate(**{**c, "cv_position_rms": np.inf if c["cv_position_rms"] is None else c["cv_position_rms"],
                              "terms": tuple(c.get("terms", ()))})
                 for c in d["candidates"]]
        return cls(d["model"], d["prior"], d["folds"], d["seed"], cands, terms=tuple(d.get("terms", ())))

    def table(self) -> str:
        """Human-readable table of the candidates (what ``calib identify`` prints)."""
        lines = [f"model selection ({self.folds}-fold cross-validation, held-out RMS):"]
        for c in self.candidates:
            rot = "" if c.cv_rotation_rms is None else f"  {c.cv_rotation_rms * 1e3:8.3f} mrad"
            mark = " <- chosen" if (c.model, c.prior, c.terms) == (self.model, self.prior, self.terms) else ""
            fail = f"  ({c.failed_folds} folds failed)" if c.failed_folds else ""
            name = (c.model if c.model != "full" else f"full, prior {c.prior:g}") + "".join(f" + {t}" for t in c.terms)
            lines.append(f"  {name:42s} {c.cv_position_rms * 1e3:10.4f} mm{rot}{fail}{mark}")
        return "\n".join(lines)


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
    shared = None
    if "full" in starts and any(m == "full" for m, _ in candidates):
        try:
            r0, J0 = problem.evaluate(starts["full"], rows)
            shared = _linearisation(J0[:, np.concatenate([full_columns, extra])], r0, fd.tests, keep=True)
            del J0
        except CalibError:
            shared = None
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
    lin = _linearisation(J[:, cols], r, fd.tests)
    del J
    return r, lin


def _score(problem, model: str, prior: float, cols: np.ndarray, x: np.ndarray, r: np.ndarray, lin: tuple,
           fd: Folds, terms: tuple[str, ...] = ()) -> Candidate:
    """A candidate's held-out errors: per fold the Gauss-Newton step from its full-data solution
    ``x`` on the training rows, ``d = -(J_tr^T J_tr + lambda D^2)^-1 (J_tr^T r_tr + lambda D^2 (x -
    x0))``, and the held-out residual ``r_te + J_te d`` (module docstring)."""
    G, _, _, J, folds_ = lin
    D2 = prior * prior_scale(problem, cols) ** 2
    g = J.T @ r + D2 * (x - problem.x0)[cols]
    n = sum(len(t) for t in fd.parts)  # the folds partition the poses
    sq_pos = np.empty(n)
    sq_rot = np.empty(n) if problem.has_rotation else None
    for test, te, (G_te, J_te) in zip(fd.parts, fd.tests, folds_, strict=True):
        # the fold's training Gram matrix and gradient: the whole ones less the test rows'
        J_te = J[te] if J_te is None else J_te
        r_te = r[te]
        d, *_ = np.linalg.lstsq(G - G_te + np.diag(D2), -(g - J_te.T @ r_te), rcond=None)
        pos, rot = problem.errors_from_residual(r_te + J_te @ d, fd.owner[te], fd.marker[te], fd.is_rot[te], test,
                                                fd.weights[te])
        sq_pos[test] = pos**2
        if sq_rot is not None:
            sq_rot[test] = rot**2
    cand = Candidate(model, float(prior), float(np.sqrt(np.mean(sq_pos))),
                     None if sq_rot is None else float(np.sqrt(np.mean(sq_rot))), 0, terms=tuple(terms))
    cand._sq = sq_pos  # per held-out pose, for the paired rule
    cand._x = x
    return cand


def _linearisation(J: np.ndarray, r: np.ndarray, tests: list[np.ndarray], keep: bool = False) -> tuple:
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
    joint errors (:func:`calib.solver.fit`'s objective), linearised at ``x`` (``gram``: ``J^T J``
    and ``J^T r`` there, over the free columns ``cols``)."""
    G, g = gram
    D2 = prior * prior_scale(problem, cols) ** 2
    d, *_ = np.linalg.lstsq(G + np.diag(D2), -(g + D2 * (x - problem.x0)[cols]), rcond=None)
    out = x.copy()
    out[cols] += d
    return out


def _failed(model: str, prior: float, folds: int, n: int) -> Candidate:
    cand = Candidate(model, float(prior), float("inf"), None, folds)
    cand._sq, cand._x = np.full(n, np.inf), None
    return cand


def _simplicity(c: Candidate) -> tuple:
    return (len(c.terms), {"base-tool": 0, "offsets": 1}.get(c.model, 2), -c.prior if c.model == "full" else 0.0)


def select_model(
    problem,
    folds: int = 5,
    seed: int = 0,
    priors: list[float] | tuple[float, ...] | None = None,
    models: tuple[str, ...] = ("base-tool", "offsets", "full"),
    rows: np.ndarray | None = None,
    full_columns: np.ndarray | None = None,
    starts: dict[str, np.ndarray] | None = None,
    terms: tuple[str, ...] | str = (),
) -> Selection:
    """Choose the candidate with the smallest cross-validated held-out position RMS: the simplest
    within one standard error of the best (paired over the held-out poses).

    The geometric candidates come first. With ``terms="auto"`` (the problem's term candidates,
    :mod:`calib.jointterms`, added as one more parameter block by
    :meth:`calib.problem.AssembledProblem.with_terms`), the complete model on its prior path (and
    the chosen geometric model, if a reduced one) is then scored again with each set of terms
    (compliance, harmonics, both) on the same folds; terms are kept only when they predict the
    held-out poses better than the best geometric candidate by more than :data:`TERMS_SE` standard
    errors, and then the simplest of those within one standard error of the best of them. A tuple
    of kinds is added to every candidate instead (the user asked for those terms).

    Args:
        problem: a built :class:`calib.IdentificationProblem`.
        folds: K (reduced to the number of distinct poses if larger); at least 2. Duplicated poses
            stay in one fold (:meth:`calib.measurements.Measurements.duplicate_groups`).
        seed: seed of the fold partition.
        priors: lambda values tried for ``full`` (default :data:`PRIORS`).
        models: candidate models.
        rows: the poses to use (default all; e.g. the training part of a split).
        full_columns: free parameters of ``full`` (default ``problem.model_columns("full")``;
            :func:`calib.identification.solve` passes those of its complete fit).
        starts: full-data solutions by model (:func:`cross_validate`).
        terms: ``"auto"``, or the kinds of term every candidate has (default none).

    Raises:
        DataError: fewer than 2 folds, or every candidate failed.
    """
    rows_ = problem.all_rows if rows is None else np.asarray(rows)
    folds = min(folds, len(np.unique(problem.measurements.duplicate_groups()[rows_])))
    if folds < 2:
        raise DataError(f"cross-validation needs at least 2 folds, got {folds}")
    priors = PRIORS if priors is None else tuple(priors)
    cands = [(m, 0.0) for m in models if m != "full"]
    if "full" in models:
        cands += [("full", float(p)) for p in priors]
    forced = () if terms == "auto" else tuple(terms)
    fd = Folds(problem, rows_, folds, seed)
    scored = cross_validate(problem, cands, folds, seed, rows, full_columns, starts,
                            extra_columns=problem.term_columns(forced), fold_data=fd)
    for c in scored:
        c.terms = forced
    chosen = _one_standard_error(scored)
    owner = problem
    ext = None
    if terms == "auto" and problem.term_candidates:  # the terms decided where the complete fit stands
        ext = problem.with_terms(problem.term_candidates, at=(starts or {}).get("full"))
    if ext is not None:
        with_terms = _score_terms(ext, chosen, priors, full_columns, rows_, fd, _extended(starts, ext))
        better = _beat_geometry(with_terms, min(scored, key=lambda c: c.cv_position_rms))
        scored += with_terms
        if better:
            chosen, owner = _one_standard_error(better), ext
    x = chosen._x
    for c in scored:
        del c._sq, c._x
    return Selection(chosen.model, chosen.prior, folds, seed, scored, x, terms=chosen.terms, problem=owner)


def _extended(starts: dict | None, ext) -> dict | None:
    """Full-data solutions with the joint-space terms at 0 (the layout of ``ext``)."""
    if starts is None:
        return None
    n = len(ext.layout.terms_indices())
    return {k: np.concatenate([v, np.zeros(n)]) for k, v in starts.items()}


def _one_standard_error(scored: list[Candidate]) -> Candidate:
    """The simplest candidate (:func:`_simplicity`) whose held-out squared errors exceed the best's
    by at most one standard error of their paired difference.

    Raises:
        DataError: every candidate failed.
    """
    best = min(scored, key=lambda c: c.cv_position_rms)
    if not np.isfinite(best.cv_position_rms):
        raise DataError("every candidate model failed in cross-validation; check the data")
    for c in sorted(scored, key=_simplicity):
        if not np.isfinite(c.cv_position_rms):
            continue
        diff = c._sq - best._sq
        c.cv_position_se = float(np.std(diff) / np.sqrt(len(diff)))
        if np.mean(diff) <= c.cv_position_se:
            return c
    return best


def _beat_geometry(with_terms: list[Candidate], geometric: Candidate) -> list[Candidate]:
    """The candidates with joint-space terms whose held-out squared errors are below the best
    geometric candidate's by more than :data:`TERMS_SE` standard errors of the paired difference: a
    new kind of model has to earn its place beyond the noise of choosing among many (on purely
    geometric simulated truth, one standard error let compliance in on 1 campaign of 45)."""
    out = []
    for c in with_terms:
        if not np.isfinite(c.cv_position_rms):
            continue
        diff = geometric._sq - c._sq
        if np.mean(diff) > TERMS_SE * np.std(diff) / np.sqrt(len(diff)):
            out.append(c)
    return out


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
    out = []
    for terms in sets:
        extra = problem.term_columns(terms)
        if not len(extra):
            continue
        scored = cross_validate(problem, cands, len(fd.parts), 0, rows, full_columns, starts, extra_columns=extra,
                                fold_data=fd, linear=True)
        for c in scored:
            c.terms = terms
        out += scored
    return out
