"""The stacked residual rows' bookkeeping: which pose, marker and kind every row is, its weight,
and per-pose errors computed back from rows (what cross-validation scores held-out poses with).

Rows are stacked per pose, every residual block's rows of the pose in block order (the missing ones
left out), then the global rows (known distances), which belong to no pose.
"""

from __future__ import annotations

import numpy as np

from .residuals import ROTATION


def row_layout(problem, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every stacked residual row of the poses ``rows``: the pose (position in ``rows``),
    the marker (-1 for rotation rows) and whether it is a rotation row. Global rows (known
    distances, last) belong to no pose: owner -1 (cross-validation keeps them in every training
    fold)."""
    rows = problem.all_rows if rows is None else np.asarray(rows)
    valid = problem.row_valid[rows]
    owner = np.repeat(np.arange(len(rows))[:, None], valid.shape[1], axis=1)[valid]
    marker = np.broadcast_to(problem.row_marker, valid.shape)[valid]
    is_rot = np.broadcast_to(problem.row_kind == ROTATION, valid.shape)[valid]
    n_d = len(problem.distances)
    if n_d:
        owner = np.concatenate([owner, np.full(n_d, -1)])
        marker = np.concatenate([marker, np.zeros(n_d, int)])
        is_rot = np.concatenate([is_rot, np.zeros(n_d, bool)])
    return owner, marker, is_rot


def row_weights(problem, rows: np.ndarray | None = None) -> np.ndarray:
    """The weight of every stacked residual row of the poses ``rows`` (:func:`row_layout`'s
    order): what a row was multiplied by, so that ``r / w`` is in metres or radians."""
    rows = problem.all_rows if rows is None else np.asarray(rows)
    W = problem.pose_row_weights(rows)
    w = np.ones(int(problem.row_valid[rows].sum())) if W is None else W[problem.row_valid[rows]]
    return np.concatenate([w, np.ones(len(problem.distances))]) if len(problem.distances) else w


def errors_from_residual(problem, r, owner, marker, is_rot, poses, weights) -> tuple[np.ndarray, np.ndarray | None]:
    """Per pose of ``poses`` (positions in the rows ``owner`` refers to), the errors of
    :meth:`calib.identification.problem.AssembledProblem.errors` computed from stacked residual rows ``r`` (with
    :func:`row_layout`'s ``owner``, ``marker``, ``is_rot`` and :func:`row_weights`): position RMS over
    the markers seen [m], rotation angle [rad]."""
    r = r / weights
    poses = np.asarray(poses)
    order = np.argsort(poses, kind="stable")
    at = order[np.searchsorted(poses[order], owner)]
    n, K = len(poses), max(problem.n_markers, int(problem.row_marker.max()) + 1)  # camera data: K corners
    d2 = np.zeros((n, K))
    seen = np.zeros((n, K), bool)
    pos_rows = ~is_rot
    np.add.at(d2, (at[pos_rows], marker[pos_rows]), r[pos_rows] ** 2)
    seen[at[pos_rows], marker[pos_rows]] = True
    pos = np.sqrt(np.sum(d2, axis=1) / np.maximum(seen.sum(axis=1), 1))
    rot = None
    if problem.has_rotation:
        e2 = np.zeros(n)
        np.add.at(e2, at[is_rot], r[is_rot] ** 2)
        rot = np.sqrt(e2)
    return pos, rot
