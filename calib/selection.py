"""Model selection: which candidate model, and how strong a prior, the data support.

With tens of noisy samples (a camera, motion capture: millimetre noise), fitting every
identifiable parameter overfits: held-out accuracy gets worse than fitting only the instrument and
tool frames. The candidates are the reduced models users know (``base-tool``, ``offsets``) and the
complete model (``full``) with a prior of strength lambda on the joint errors
(:func:`calib.solver.fit`; lambda = (sigma / sigma_prior)^2, 0 = no
prior). Each candidate is scored by K-fold cross-validation on the user's own data: fit on K-1
folds, predict the held-out fold, pool the held-out position errors over the folds into an RMS.
The smallest wins (ties: the simpler candidate listed first).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .exceptions import CalibError, DataError
from .progress import progress

#: The lambda grid searched for ``full`` (0 = unregularised); lambda = (noise / prior std)^2.
PRIORS = (0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)
#: Cross-validation fits need not be converged to round-off: tolerance and evaluation budget (a
#: fit stopped by the budget is scored where it stopped).
CV_TOL = 1e-10
CV_MAX_NFEV = 40


@dataclass
class Candidate:
    """One scored candidate: its cross-validated held-out RMS (position [m], rotation [rad])."""

    model: str
    prior: float
    cv_position_rms: float
    cv_rotation_rms: float | None = None
    failed_folds: int = 0
    cv_position_se: float | None = None  # std error of the mean paired difference to the best [m^2]


@dataclass
class Selection:
    """The cross-validation table and the chosen candidate."""

    model: str
    prior: float
    folds: int
    seed: int
    candidates: list[Candidate] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "model": self.model,
            "prior": self.prior,
            "folds": self.folds,
            "seed": self.seed,
            # a candidate that failed on a fold scores inf: stored as null (JSON has no inf)
            "candidates": [
                {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in vars(c).items()}
                for c in self.candidates
            ],
        }

    @classmethod
    def from_dict(cls, d: dict) -> Selection:
        cands = [Candidate(**{**c, "cv_position_rms": np.inf if c["cv_position_rms"] is None else c["cv_position_rms"]})
                 for c in d["candidates"]]
        return cls(d["model"], d["prior"], d["folds"], d["seed"], cands)

    def table(self) -> str:
        """Human-readable table of the candidates (what ``calib identify`` prints)."""
        lines = [f"model selection ({self.folds}-fold cross-validation, held-out RMS):"]
        for c in self.candidates:
            rot = "" if c.cv_rotation_rms is None else f"  {c.cv_rotation_rms * 1e3:8.3f} mrad"
            mark = " <- chosen" if (c.model, c.prior) == (self.model, self.prior) else ""
            fail = f"  ({c.failed_folds} folds failed)" if c.failed_folds else ""
            name = c.model if c.model != "full" else f"full, prior {c.prior:g}"
            lines.append(f"  {name:24s} {c.cv_position_rms * 1e3:10.4f} mm{rot}{fail}{mark}")
        return "\n".join(lines)


def fold_indices(n: int, folds: int, seed: int = 0) -> list[np.ndarray]:
    """A seeded random partition of ``range(n)`` into ``folds`` near-equal parts."""
    perm = np.random.default_rng(seed).permutation(n)
    return [np.sort(p) for p in np.array_split(perm, folds)]


def cross_validate(
    problem,
    candidates: list[tuple[str, float]],
    folds: int = 5,
    seed: int = 0,
    rows: np.ndarray | None = None,
    full_columns: np.ndarray | None = None,
) -> list[Candidate]:
    """K-fold cross-validated held-out errors of each ``(model, prior)`` on ``problem``'s data.

    Every fit starts from the fold's base-tool fit; the ``full`` candidates (free parameters
    ``full_columns``, default ``problem.model_columns("full")``) are fitted along the prior path
    from the strongest prior down, each warm-started from the previous one. A fit that fails
    scores inf on that fold; a candidate that wanders is simply scored by what it predicts.
    ``rows`` restricts everything to those poses (default: all).
    """
    full_columns = problem.model_columns("full") if full_columns is None else np.asarray(full_columns, int)
    rows = np.arange(len(problem.Q)) if rows is None else np.asarray(rows)
    parts = [rows[p] for p in fold_indices(len(rows), folds, seed)]
    sq_pos = {c: [] for c in candidates}
    sq_rot = {c: [] for c in candidates}
    failed = dict.fromkeys(candidates, 0)
    order = sorted(candidates, key=lambda c: (c[0] != "base-tool", c[0] != "offsets", -c[1]))
    for test in progress(parts, label="cross-validation folds"):
        train = np.setdiff1d(rows, test)
        x_bt = problem.fit(problem.model_columns("base-tool"), 0.0, rows=train, tol=CV_TOL,
                           max_nfev=CV_MAX_NFEV, strict=False)
        start = x_bt
        for model, prior in order:
            try:
                if model == "base-tool":
                    x = x_bt
                else:
                    s = start if model == "full" else x_bt
                    cols = full_columns if model == "full" else problem.model_columns(model)
                    x = problem.fit(cols, prior, rows=train, start=s, tol=CV_TOL, max_nfev=CV_MAX_NFEV, strict=False)
                    if model == "full":
                        start = x
                pos, rot = problem.errors(x, test)
            except CalibError:
                failed[(model, prior)] += 1
                pos, rot = np.full(len(test), np.inf), None
            sq_pos[(model, prior)].append(pos**2)
            if rot is not None:
                sq_rot[(model, prior)].append(rot**2)
    out = []
    for c in candidates:
        rot = float(np.sqrt(np.mean(np.concatenate(sq_rot[c])))) if sq_rot[c] else None
        cand = Candidate(c[0], float(c[1]), float(np.sqrt(np.mean(np.concatenate(sq_pos[c])))), rot, failed[c])
        cand._sq = np.concatenate(sq_pos[c])  # per held-out pose, for the paired rule
        out.append(cand)
    return out


def _simplicity(c: Candidate) -> tuple:
    return ({"base-tool": 0, "offsets": 1}.get(c.model, 2), -c.prior if c.model == "full" else 0.0)


def select_model(
    problem,
    folds: int = 5,
    seed: int = 0,
    priors: list[float] | tuple[float, ...] | None = None,
    models: tuple[str, ...] = ("base-tool", "offsets", "full"),
    rows: np.ndarray | None = None,
    full_columns: np.ndarray | None = None,
) -> Selection:
    """Choose the candidate with the smallest cross-validated held-out position RMS.

    Args:
        problem: a built :class:`calib.problem.IdentificationProblem`.
        folds: K (reduced to the number of poses if larger); at least 2.
        seed: seed of the fold partition.
        priors: lambda values tried for ``full`` (default :data:`PRIORS`).
        models: candidate models.
        rows: the poses to use (default all; e.g. the training part of a split).
        full_columns: free parameters of ``full`` (default ``problem.model_columns("full")``;
            :func:`calib.identification.solve` passes those of its complete fit).

    Raises:
        DataError: fewer than 2 folds, or every candidate failed.
    """
    folds = min(folds, len(problem.Q) if rows is None else len(rows))
    if folds < 2:
        raise DataError(f"cross-validation needs at least 2 folds, got {folds}")
    priors = PRIORS if priors is None else tuple(priors)
    cands = [(m, 0.0) for m in models if m != "full"]
    if "full" in models:
        cands += [("full", float(p)) for p in priors]
    scored = cross_validate(problem, cands, folds, seed, rows, full_columns)
    best = min(scored, key=lambda c: c.cv_position_rms)
    if not np.isfinite(best.cv_position_rms):
        raise DataError("every candidate model failed in cross-validation; check the data")
    chosen = best
    for c in sorted(scored, key=_simplicity):
        if not np.isfinite(c.cv_position_rms):
            continue
        diff = c._sq - best._sq
        c.cv_position_se = float(np.std(diff) / np.sqrt(len(diff)))
        if np.mean(diff) <= c.cv_position_se:
            chosen = c
            break
    for c in scored:
        del c._sq
    return Selection(chosen.model, chosen.prior, folds, seed, scored)
