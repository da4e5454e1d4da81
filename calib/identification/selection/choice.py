"""Model selection: which candidate model, and how strong a prior, the data support.

With tens of noisy samples (a camera, motion capture: millimetre noise), fitting every
identifiable parameter overfits: held-out accuracy gets worse than fitting only the instrument and
tool frames. The candidates are the reduced models users know (``base-tool``, ``offsets``) and the
complete model (``full``) with a prior of strength lambda on the joint errors
(:func:`calib.identification.solver.fit`; lambda = (sigma / sigma_prior)^2, 0 = no
prior). Each candidate is scored by K-fold cross-validation on the user's own data: fit on K-1
folds, predict the held-out fold, pool the held-out position errors over the folds into an RMS.
The simplest candidate within one standard error of the best wins.

Cost: about one fit, not K x candidates. Each candidate is fitted once on all the poses (the prior
path: one Gauss-Newton step with the prior from the unregularised complete fit); a fold's fit is then
the Gauss-Newton step
from that solution on the fold's training rows, ``d = -(J_tr^T J_tr + lambda D^2)^-1 (J_tr^T r_tr +
lambda D^2 (x - x0))``, and its held-out residual ``r_te + J_te d``: exact to first order in how
much leaving a fold out moves the solution (tests/identification/test_selection.py checks it against refitting).
One Jacobian evaluation per candidate serves every fold; the priors share the complete fit's
Jacobian and its per-fold Gram matrices (the prior path is linearised there), and each prior's
residual is that linearisation's, ``r + J (x_lambda - x_full)``, as its folds' are: one linear model
around the complete fit scores the whole path (evaluating each prior's exact residual instead cost a
kinematics pass per prior, and chose the same models on the regression scenarios, base + tool less
often on the 23-pose camera data).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...exceptions import DataError
from .crossval import Candidate, cross_validate
from .folds import Folds
from .terms import choose_terms

#: The lambda grid searched for ``full`` (0 = unregularised); lambda = (noise / prior std)^2.
PRIORS = (0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)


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
    #: the problem the chosen candidate is of: with its terms
    #: (:meth:`calib.identification.problem.AssembledProblem.with_terms`)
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
                 for k, v in c.to_row().items()}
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
    :mod:`calib.model.jointterms`, added as one more parameter block by
    :meth:`calib.identification.problem.AssembledProblem.with_terms`), the complete model on its prior path (and
    the chosen geometric model, if a reduced one) is then scored again with each set of terms
    (compliance, harmonics, both) on the same folds; terms are kept only when they pass the tests
    of :mod:`calib.identification.selection.terms` (determined as what they are, held-out poses predicted better than by
    the best geometric candidate by more than :data:`TERMS_SE` standard errors, no more variance
    added over the robot's joint ranges than the error removed), and then the simplest of those
    within one standard error of the best of them. A tuple of kinds is added to every candidate
    instead (the user asked for those terms).

    Args:
        problem: a built :class:`calib.IdentificationProblem`.
        folds: K (reduced to the number of distinct poses if larger); at least 2. Duplicated poses
            stay in one fold (:meth:`calib.data.measurements.Measurements.duplicate_groups`).
        seed: seed of the fold partition.
        priors: lambda values tried for ``full`` (default :data:`PRIORS`).
        models: candidate models.
        rows: the poses to use (default all; e.g. the training part of a split).
        full_columns: free parameters of ``full`` (default ``problem.model_columns("full")``;
            :func:`calib.identification.pipeline.solve` passes those of its complete fit).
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
                            extra_columns=problem.term_columns(forced), fold_data=fd, linear=True)
    for c in scored:
        c.terms = forced
    chosen = _one_standard_error(scored)
    owner = problem
    ext = None
    if terms == "auto" and problem.term_candidates:  # the terms decided where the complete fit stands
        ext = problem.with_terms(problem.term_candidates, at=(starts or {}).get("full"))
    if ext is not None:
        with_terms, better = choose_terms(problem, ext, scored, chosen, priors, full_columns, rows_, fd, starts)
        scored += with_terms
        if better:
            chosen, owner = _one_standard_error(better), ext
    x = chosen.scoring.x
    for c in scored:
        c.release()
    return Selection(chosen.model, chosen.prior, folds, seed, scored, x, terms=chosen.terms, problem=owner)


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
        diff = c.scoring.sq - best.scoring.sq
        c.cv_position_se = float(np.std(diff) / np.sqrt(len(diff)))
        if np.mean(diff) <= c.cv_position_se:
            return c
    return best


