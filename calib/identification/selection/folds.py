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
GCV, SESSIONS, KFOLD = "gcv", "sessions", "kfold"


class Folds:
    """How the model choice holds poses out (module docstring) and what scoring needs of the rows:
    which pose, marker and kind each stacked row is, its weight, and per fold its held-out poses
    (``parts``, positions into ``rows``), their rows (``tests``) and, leaving sessions out, the
    columns of the held-out session's own frame (``own``, indices into the full vector).

    Args:
        folds: K of a K-fold partition, or None: leave each session out when ``rows`` hold several,
            else generalised cross-validation.
    """

    def __init__(self, problem, rows: np.ndarray, folds: int | None, seed: int) -> None:
        sessions = np.unique(problem.session_index[rows]) if len(problem.layout.sessions) > 1 else np.zeros(1, int)
        self.kind = KFOLD if folds is not None else SESSIONS if len(sessions) > 1 else GCV
        self.own: list[np.ndarray] = []
        if self.kind == KFOLD:
            self.parts = partition(problem, rows, folds, seed)
        elif self.kind == SESSIONS:
            self.parts = [np.flatnonzero(problem.session_index[rows] == s) for s in sessions]
            self.own = [session_columns(problem, int(s)) for s in sessions]
        else:
            self.parts = [np.arange(len(rows))]
        self.owner, self.marker, self.is_rot = row_layout(problem, rows)
        self.weights = row_weights(problem, rows)
        # per fold its test rows (generalised cross-validation has no fold: it needs no fold Gram matrix)
        self.tests = [] if self.kind == GCV else [np.isin(self.owner, test) for test in self.parts]
        self.names = [problem.layout.sessions[int(s)] for s in sessions] if self.kind == SESSIONS else []

    def describe(self) -> str:
        """How the candidates were scored, in words (the summary's and ``result.json``'s)."""
        if self.kind == GCV:
            return "generalised cross-validation (each pose left out at the fit's mean leverage)"
        if self.kind == SESSIONS:
            return (f"leaving each of the {len(self.parts)} sessions out (its instrument frame fitted on its own "
                    "poses, the rest of the model on the other sessions)")
        return f"{len(self.parts)}-fold cross-validation"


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
