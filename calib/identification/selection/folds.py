"""The cross-validation's folds: a seeded partition of the poses (duplicates together; every
session and every fixed point in every training fold) and what scoring a fold needs of the
stacked rows."""

from __future__ import annotations

import numpy as np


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


class Folds:
    """The cross-validation's partition of ``rows`` and what scoring a fold needs of the rows: which
    pose, marker and kind each stacked row is, its weight, and per fold its test rows."""

    def __init__(self, problem, rows: np.ndarray, folds: int, seed: int) -> None:
        self.parts = partition(problem, rows, folds, seed)
        self.owner, self.marker, self.is_rot = problem.row_layout(rows)
        self.weights = problem.row_weights(rows)
        self.tests = [np.isin(self.owner, test) for test in self.parts]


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
