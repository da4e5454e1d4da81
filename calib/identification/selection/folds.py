"""How the model choice holds poses out (:class:`Folds`):

- ``"gcv"`` (one session, the default): generalised cross-validation (Golub, Heath and Wahba 1979), every
  pose scored by its residual of the fit on all the poses inflated by ``1 / (1 - h)^2``, ``h = tr(H) / m``
  the mean leverage of the fit's m rows (its hat matrix ``H = J (J^T J + lambda D^2)^-1 J^T``): leaving
  one pose out, every pose given the mean leverage. K-fold cross-validation (``"kfold"``) judges a
  model trained on (K-1)/K of the poses at postures left out of it: it is biased against the complete
  model when poses are few for its parameters, and a few isolated postures dominate it (on FIGAROH's
  TIAGo sessions the 5-fold choice predicted other days 10-40 % worse than the complete model, which
  its held-out folds had put last);
- ``"sessions"`` (data of several sessions, the default): leaving each session out in turn, its
  instrument frame (and with ``tool_per_session`` its tool) fitted on its own poses, the rest of the
  model from the other sessions: how the calibration predicts another day;
- ``"days"`` (data of one instrument frame over at least 2 days, ``measurements.day``, the default):
  leaving each day out in turn, the whole model (its instrument frame included: it is the same frame)
  fitted on the other days and nothing refitted on the held-out day: how the calibration predicts
  another day where it is used. Sessions take precedence (several sessions are left out as sessions,
  whatever their days). A day of a few poses is held out as any other (it weighs by its poses in the
  pooled score) and is in every other fold's training; but leaving a day out is a fit on the other days
  alone, so when the other days hold fewer than :data:`MIN_VALUES_PER_PARAMETER` measured values per
  parameter of the complete model (one day holding nearly every pose), its fold's fit would be
  undetermined (or, linearised at the fit on all the poses, would keep what the held-out day itself
  taught it): the days are then not left out, the choice is by generalised cross-validation and
  :attr:`Folds.note` says why;
- ``"kfold"`` (``folds=K`` given): a seeded partition of the poses into K folds (duplicates together;
  every session and every fixed point in every training fold).
"""

from __future__ import annotations

import numpy as np

from ..rows import row_layout, row_weights


def fold_indices(n: int, folds: int, seed: int = 0, groups: np.ndarray | None = None,
                 strata: np.ndarray | None = None) -> list[np.ndarray]:
    """A seeded random partition of ``range(n)`` into ``folds`` near-equal parts; with ``groups``
    (an id per index), every group in one part (duplicated poses: a copy in the training fold
    would predict its twin in the test fold). Without repeated ids the parts are those of no
    ``groups``.

    With ``strata`` (fixed-point data: the point id of every index), the groups of each stratum are
    dealt round-robin over the parts from a random start, so a part holds at most ceil(n_s /
    folds) groups of a stratum of n_s: a stratum of at least 2 groups keeps some in every training
    fold (a stratum of one group, only duplicates, has nothing to be predicted from)."""
    rng = np.random.default_rng(seed)
    if strata is not None:
        g = np.arange(n) if groups is None else np.asarray(groups)
        part = np.empty(n, int)
        for s in np.unique(strata):
            ids = rng.permutation(np.unique(g[strata == s]))
            start = int(rng.integers(folds))
            for k, i in enumerate(ids):
                part[g == i] = (start + k) % folds
        return [np.flatnonzero(part == f) for f in range(folds)]
    if groups is None:
        return [np.sort(p) for p in np.array_split(rng.permutation(n), folds)]
    ids = rng.permutation(np.unique(groups))
    return [np.sort(np.flatnonzero(np.isin(groups, part))) for part in np.array_split(ids, folds)]


#: How the poses are held out (module docstring).
GCV, SESSIONS, DAYS, KFOLD = "gcv", "sessions", "days", "kfold"
#: Leaving a day out needs the other days to hold at least this many measured values (rows) per free
#: parameter of the complete model: at 1 its fit interpolates its rows (every leverage 1) and says
#: nothing of its error; at 2 the mean leverage is 1/2, what 2-fold cross-validation's fits have.
MIN_VALUES_PER_PARAMETER = 2


class Folds:
    """How the model choice holds poses out (module docstring) and what scoring needs of the rows:
    which pose, marker and kind each stacked row is, its weight, and per fold its held-out poses
    (``parts``, positions into ``rows``), their rows (``tests``) and, leaving sessions out, the
    columns of the held-out session's own frame (``own``, indices into the full vector).

    Args:
        folds: K of a K-fold partition, or None: leave each session out when ``rows`` hold several,
            else each day out when they hold several days (:data:`MIN_VALUES_PER_PARAMETER`), else
            generalised cross-validation.
        parameters: the complete model's free parameters, which the training days must determine
            (default: ``problem.model_columns("full")``'s).
    """

    def __init__(self, problem, rows: np.ndarray, folds: int | None, seed: int,
                 parameters: int | None = None) -> None:
        sessions = np.unique(problem.session_index[rows]) if len(problem.layout.sessions) > 1 else np.zeros(1, int)
        self.own: list[np.ndarray] = []
        self.names: list[str] = []  # leaving sessions or days out: each fold's session or day
        #: why the days of the data were not left out (sessions instead, or generalised cross-validation), or ""
        self.note = ""
        self.kind = KFOLD if folds is not None else SESSIONS if len(sessions) > 1 else GCV
        if self.kind == KFOLD:
            self.parts = partition(problem, rows, folds, seed)
        elif self.kind == SESSIONS:
            self.parts = [np.flatnonzero(problem.session_index[rows] == s) for s in sessions]
            self.own = [session_columns(problem, int(s)) for s in sessions]
            self.names = [problem.layout.sessions[int(s)] for s in sessions]
            day = problem.measurements.day
            if day is not None and len(np.unique(day[rows])) > 1:
                self.note = "the days within them not left out: sessions take precedence"
        else:
            self.parts, self.names, self.note = day_parts(problem, rows, parameters)
            self.kind = DAYS if self.parts else GCV
            self.parts = self.parts or [np.arange(len(rows))]
        self.owner, self.marker, self.is_rot = row_layout(problem, rows)
        self.weights = row_weights(problem, rows)
        # per fold its test rows (generalised cross-validation has no fold: it needs no fold Gram matrix)
        self.tests = [] if self.kind == GCV else [np.isin(self.owner, test) for test in self.parts]

    def describe(self) -> str:
        """How the candidates were scored, in words (the summary's and ``result.json``'s)."""
        note = f"; {self.note}" if self.note else ""
        if self.kind == GCV:
            return f"generalised cross-validation (each pose left out at the fit's mean leverage{note})"
        if self.kind == SESSIONS:
            return (f"leaving each of the {len(self.parts)} sessions out (its instrument frame fitted on its own "
                    f"poses, the rest of the model on the other sessions{note})")
        if self.kind == DAYS:
            return (f"leaving each of the {len(self.parts)} days out (the whole model, its instrument frame "
                    "included, fitted on the other days)")
        return f"{len(self.parts)}-fold cross-validation"


def day_parts(problem, rows: np.ndarray, parameters: int | None = None) -> tuple[list[np.ndarray], list[str], str]:
    """Leaving each day out (module docstring): per day of ``problem.measurements.day`` among ``rows``
    (in the labels' sorted order: dates by date), its poses (positions into ``rows``), and the days'
    names; no parts with fewer than 2 days, or when the other days of some day hold fewer than
    :data:`MIN_VALUES_PER_PARAMETER` measured values per parameter of the complete model
    (``parameters``; default ``problem.model_columns("full")``'s), then the reason in words."""
    day = problem.measurements.day
    if day is None:
        return [], [], ""
    labels, at = np.unique(day[rows], return_inverse=True)
    if len(labels) < 2:
        return [], [], ""
    values = problem.row_valid[rows].sum(axis=1)
    per_day = np.bincount(at, weights=values, minlength=len(labels))
    p = len(problem.model_columns("full")) if parameters is None else int(parameters)
    left = per_day.sum() - per_day
    if left.min() < MIN_VALUES_PER_PARAMETER * p:
        d = int(np.argmin(left))
        return [], [], (f"the {len(labels)} days not left out: without day {labels[d]} ({int(np.sum(at == d))} of "
                        f"{len(rows)} poses) the other days hold {int(left[d])} measured values, fewer than "
                        f"{MIN_VALUES_PER_PARAMETER} per parameter of the complete model's {p}")
    return [np.flatnonzero(at == k) for k in range(len(labels))], [str(v) for v in labels], ""


def session_columns(problem, s: int) -> np.ndarray:
    """The parameters only session ``s``'s poses determine: its instrument twist and, with
    ``tool_per_session``, its tool."""
    lay = problem.layout
    own = [lay.session_base(s)]
    if problem.tool_per_session:
        own.append(lay.session_tool(s))
    return np.concatenate(own)


def partition(problem, rows: np.ndarray, folds: int, seed: int) -> list[np.ndarray]:
    """The folds (positions into ``rows``): duplicated poses in one fold; every fixed point and every
    session keeps poses in every training fold (a held-out pose is scored against the point, or in
    the instrument frame, as the other poses of its id or session place it)."""
    groups = problem.measurements.duplicate_groups()[rows]
    if problem.fixed_point:
        return fold_indices(len(rows), folds, seed, groups, strata=problem.measurements.point_id[rows])
    if len(problem.layout.sessions) > 1:
        return fold_indices(len(rows), folds, seed, groups, strata=problem.session_index[rows])
    return fold_indices(len(rows), folds, seed, groups)
