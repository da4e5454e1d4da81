"""Model selection: which candidate model, and how strong a prior, the data support.

With tens of noisy samples (a camera, motion capture: millimetre noise), fitting every
identifiable parameter overfits: held-out accuracy gets worse than fitting only the instrument and
tool frames. The candidates are the reduced models users know (``base-tool``, ``offsets``) and the
complete model (``full``) with a prior of strength lambda on the joint errors
(:func:`calib.identification.solver.fit`; lambda = (sigma / sigma_prior)^2, 0 = no prior; a joint's
rotations weighed by its lever arm to the measured point, :func:`calib.identification.solver.lever_arms`).
Each candidate is scored on poses it did not fit (:mod:`.folds`): by generalised cross-validation on one
session, by leaving each session out on several (how the calibration predicts another day), by leaving
each day out on one instrument frame's poses of several days (``measurements.day``: how it predicts
another day where it is used), or by K-fold cross-validation when asked; position data by the 3-D
position error, pose data by the whitened pose error (position and rotation rows as the fit weighs
them). The simplest candidate within :data:`TIE` (1 %) of the least held-out RMS wins.

Cost: about one fit, not K x candidates. Each candidate is fitted once on all the poses (the prior
path: one Gauss-Newton step with the prior from the unregularised complete fit); generalised
cross-validation needs only the trace of its hat matrix there, and a fold's fit is the Gauss-Newton
step from that solution on the fold's training rows, ``d = -(J_tr^T J_tr + lambda D^2)^-1 (J_tr^T r_tr
+ lambda D^2 (x - x0))``, and its held-out residual ``r_te + J_te d``: exact to first order in how
much leaving a fold out moves the solution (tests/identification/test_selection.py checks it against
refitting). One Jacobian evaluation per candidate serves every fold; the priors share the complete
fit's Jacobian and its Gram matrices (the prior path is linearised there), and each prior's residual
is that linearisation's, ``r + J (x_lambda - x_full)``: one linear model around the complete fit
scores the whole path.

The rule was judged where calibrations are used (benchmarks/across_days.py): on other days (FIGAROH's
TIAGo sessions, each fitted alone and scored on the three others) as well as within small campaigns
(benchmarks/realdata.py's 16-pose splits, benchmarks/narrow.py). The earlier rule (5-fold
cross-validation of the position error, the simplest candidate within one standard error, the prior
weighing rotations by the reach) predicted other days 10-40 % worse than the complete model on TIAGo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...exceptions import DataError
from ..analysis import ROUND_OFF
from .crossval import Candidate, cross_validate
from .folds import Folds
from .terms import choose_terms

#: The lambda grid searched for ``full`` (0 = unregularised); lambda = (noise / prior std)^2.
PRIORS = (0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)
#: Candidates whose held-out RMS is within this fraction of the least are ties: the simplest of them
#: wins (a stronger prior, a reduced model: what extrapolates more safely). No benchmark resolves
#: differences below it (their standard errors are 2-4 %).
TIE = 0.01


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
    #: how the candidates were held out (:data:`calib.identification.selection.folds.GCV`, ``SESSIONS``,
    #: ``DAYS``, ``KFOLD``) and that in words; ``folds``: the number of folds (1 for generalised
    #: cross-validation)
    scoring: str = "kfold"
    scored_by: str = ""

    def to_dict(self) -> dict:
        return {
            "model": self.model,
            "prior": self.prior,
            "terms": list(self.terms),
            "scoring": self.scoring,
            "scored_by": self.scored_by,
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
        return cls(d["model"], d["prior"], d["folds"], d["seed"], cands, terms=tuple(d.get("terms", ())),
                   scoring=d.get("scoring", "kfold"),
                   scored_by=d.get("scored_by", f"{d['folds']}-fold cross-validation"))

    def table(self, pixels: bool = False) -> str:
        """Human-readable table of the candidates (what ``calib identify`` prints): held-out RMS in mm
        and mrad, or with ``pixels`` (camera data, whose residuals are reprojection errors) in px."""
        unit, scale = ("px", 1.0) if pixels else ("mm", 1e3)
        pose = any(c.cv_pose_rms is not None for c in self.candidates)
        lines = [f"model selection, scored by {self.scored_by}: held-out RMS"
                 + (" (position, rotation, and the whitened pose error compared)" if pose else "")]
        names = [(c.model if c.model != "full" else f"full, prior {c.prior:g}") + "".join(f" + {t}" for t in c.terms)
                 for c in self.candidates]
        width = max([42, *map(len, names)])  # one column of numbers, however long the names
        for c, name in zip(self.candidates, names, strict=True):
            rot = "" if c.cv_rotation_rms is None else f"  {c.cv_rotation_rms * 1e3:8.3f} mrad"
            if c.cv_pose_rms is not None:
                rot += f"  {c.cv_pose_rms * scale:10.4f} {unit}"
            mark = " <- chosen" if (c.model, c.prior, c.terms) == (self.model, self.prior, self.terms) else ""
            fail = f"  ({c.failed_folds} folds failed)" if c.failed_folds else ""
            lines.append(f"  {name:{width}s} {c.cv_position_rms * scale:10.4f} {unit}{rot}{fail}{mark}")
        return "\n".join(lines)


def _simplicity(c: Candidate) -> tuple:
    return (len(c.terms), {"base-tool": 0, "offsets": 1}.get(c.model, 2), -c.prior if c.model == "full" else 0.0)


def select_model(
    problem,
    folds: int | None = None,
    seed: int = 0,
    priors: list[float] | tuple[float, ...] | None = None,
    models: tuple[str, ...] = ("base-tool", "offsets", "full"),
    rows: np.ndarray | None = None,
    full_columns: np.ndarray | None = None,
    starts: dict[str, np.ndarray] | None = None,
    terms: tuple[str, ...] | str = (),
) -> Selection:
    """Choose the simplest candidate within :data:`TIE` of the least held-out RMS (:mod:`.folds`).

    The geometric candidates come first. With ``terms="auto"`` (the problem's term candidates,
    :mod:`calib.model.jointterms`, added as one more parameter block by
    :meth:`calib.identification.problem.AssembledProblem.with_terms`), the complete model on its prior path (and
    the chosen geometric model, if a reduced one) is then scored again with each set of terms
    (compliance, harmonics, both) on the same poses; terms are kept only when they pass the tests
    of :mod:`calib.identification.selection.terms` (determined as what they are, held-out poses predicted better than by
    the best geometric candidate by more than :data:`TERMS_SE` standard errors, no more variance
    added over the robot's joint ranges than the error removed), and then the best of those. A tuple
    of kinds is added to every candidate instead (the user asked for those terms).

    Args:
        problem: a built :class:`calib.IdentificationProblem`.
        folds: None (default): leave each session out when the data hold several sessions, else each
            day out when they hold several days (:mod:`.folds`), else generalised cross-validation; K:
            K-fold cross-validation (reduced to the number of distinct poses if larger; at least 2;
            duplicated poses stay in one fold, :meth:`calib.data.measurements.Measurements.duplicate_groups`).
        seed: seed of the K-fold partition.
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
    if folds is not None:
        folds = min(folds, len(np.unique(problem.measurements.duplicate_groups()[rows_])))
        if folds < 2:
            raise DataError(f"cross-validation needs at least 2 folds, got {folds}")
    priors = PRIORS if priors is None else tuple(priors)
    cands = [(m, 0.0) for m in models if m != "full"]
    if "full" in models:
        cands += [("full", float(p)) for p in priors]
    forced = () if terms == "auto" else tuple(terms)
    fd = Folds(problem, rows_, folds, seed, None if full_columns is None else len(full_columns))
    scored = cross_validate(problem, cands, folds, seed, rows, full_columns, starts,
                            extra_columns=problem.term_columns(forced), fold_data=fd, linear=True)
    for c in scored:
        c.terms = forced
    chosen = _best(scored)
    owner = problem
    ext = None
    # the terms decided where the complete fit stands; not beside a geometry that predicts held-out poses
    # to round-off (nothing more is significant there)
    if terms == "auto" and problem.term_candidates and chosen.scored_rms > ROUND_OFF:
        ext = problem.with_terms(problem.term_candidates, at=(starts or {}).get("full"))
    if ext is not None:
        with_terms, better = choose_terms(problem, ext, scored, chosen, priors, full_columns, rows_, fd, starts)
        scored += with_terms
        if better:
            chosen, owner = _best(better), ext
    x = chosen.scoring.x
    for c in scored:
        c.release()
    return Selection(chosen.model, chosen.prior, len(fd.parts), seed, scored, x, terms=chosen.terms, problem=owner,
                     scoring=fd.kind, scored_by=_scored_by(fd, problem))


def _scored_by(fd, problem) -> str:
    """How the candidates were scored, in words: the hold-out and what was compared."""
    what = "the whitened pose error" if problem.has_rotation else "the 3-D position error"
    return f"{fd.describe()}, {what}"


def _best(scored: list[Candidate]) -> Candidate:
    """The simplest candidate (:func:`_simplicity`) whose held-out RMS (:attr:`Candidate.scored_rms`) is
    within :data:`TIE` of the least; every candidate's ``cv_position_se`` is set to the standard error
    of its paired difference to the least.

    Judged on both kinds of campaign (the module docstring): the simplest candidate within one standard
    error of the least chose priors that predicted FIGAROH's TIAGo sessions on other days 5-10 % worse,
    and the UR10 camera folds 2 %; the least alone, where candidates tie (a flat stretch of the prior
    path, scores equal to 4 digits), took the weakest prior, which extrapolates worst: on the laser-tracker
    series trained on one workspace cube and used in the seven others, 24 % worse than the strongest of the
    tied priors.

    Raises:
        DataError: every candidate failed.
    """
    least = min(scored, key=lambda c: c.scored_rms)
    if not np.isfinite(least.scored_rms):
        raise DataError("every candidate model failed in cross-validation; check the data")
    for c in scored:
        if np.isfinite(c.scored_rms):
            diff = c.scoring.sq - least.scoring.sq
            c.cv_position_se = float(np.std(diff) / np.sqrt(len(diff)))
    return min((c for c in scored if c.scored_rms <= (1 + TIE) * least.scored_rms), key=_simplicity)
