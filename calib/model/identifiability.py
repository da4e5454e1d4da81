"""Which parameters the measurements determine, and which only in combination.

The analysis runs on the identification Jacobian with its columns in a *natural priority order*
(instrument frame first, then joint offsets, the tool offset, link translations, other rotations)
and scaled so that rotations [rad] and translations [m] compare (rotation columns divided by the
robot's characteristic length). Columns are taken in that order and one is kept
when the kept set with it keeps full numerical rank (its smallest singular value above ``tol``
times the largest of the whole matrix): the order-preserving equivalent of a QR without pivoting,
but rank-revealing when exact and near dependencies mix. A dropped column is a combination of kept
ones before it, ``W_dep = W_kept @ beta``: ``beta`` is the "absorbed by" report.

Done at a randomly perturbed geometry (the default in :mod:`calib.identification`), the test finds
the dependencies that hold at every geometry: exact aliases that no data can separate. Directions
that are dependent only because nominal axes are exactly parallel are *not* deleted (the
identifiability trap, docs/error-model.md "What is solved for"); they show up as weakly determined
directions of the solved problem.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ColumnAnalysis:
    """Result of :func:`analyse_columns` (indices are into the analysed matrix's columns).

    Attributes:
        kept: independent columns, in the given order.
        dependent: columns that are combinations of kept columns before them.
        absorbed_by: for each dependent column, ``beta`` over the kept columns
            (``W[:, dep] = W[:, kept] @ beta``).
        residual_norms: per column, the smallest singular value of the kept columns before it
            with it, relative to the largest singular value of the matrix (~1e-16 = exact alias).
    """

    kept: np.ndarray
    dependent: np.ndarray
    absorbed_by: dict[int, np.ndarray] = field(default_factory=dict)
    residual_norms: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def rank(self) -> int:
        return len(self.kept)


def analyse_columns(W: np.ndarray, tol: float = 1e-9) -> ColumnAnalysis:
    """Rank-revealing, order-preserving column selection of ``W`` (m x n), see the module docstring.

    Columns are taken in order; one is kept when the kept set with it stays of full rank, judged
    by its smallest singular value against ``tol`` times the largest singular value of ``W``
    (an unpivoted Gram-Schmidt is not rank-revealing when exact and near dependencies mix).

    Args:
        W: matrix whose columns are in priority order (and comparably scaled).
        tol: relative singular-value threshold of the rank decision.
    """
    W = np.asarray(W, dtype=float)
    m, n = W.shape
    # R of W (upper trapezoidal): the columns up to i have no entries below row i, so each trial's
    # SVD takes only the rows up to its last column
    W = np.linalg.qr(W, mode="r") if W.size else W
    smax = np.linalg.norm(W, 2) if W.size else 0.0
    if smax == 0.0:
        return ColumnAnalysis(np.zeros(0, int), np.arange(n), {}, np.zeros(n))
    kept: list[int] = []
    dep: list[int] = []
    res = np.zeros(n)
    for i in range(n):
        trial = kept + [i]
        s = np.linalg.svd(W[: i + 1, trial], compute_uv=False)
        res[i] = s[-1] / smax if len(s) == len(trial) else 0.0
        if res[i] > tol:
            kept.append(i)
        else:
            dep.append(i)
    kept_a, dep_a = np.array(kept, int), np.array(dep, int)
    absorbed = {}
    if dep:
        beta, *_ = np.linalg.lstsq(W[:, kept_a], W[:, dep_a], rcond=None)
        absorbed = {int(d): beta[:, k] for k, d in enumerate(dep_a)}
    return ColumnAnalysis(kept_a, dep_a, absorbed, res)


#: A column may carry a null direction when its share is at least this fraction of the largest.
NULL_SHARE = 0.1


def gauge_columns(W: np.ndarray, tol: float = 1e-9) -> ColumnAnalysis:
    """Which columns of ``W`` (m x n, comparably scaled) to hold so that the rest has full rank,
    resolving every dependency in favour of the *first* columns.

    The null space of ``W`` (singular values below ``tol`` times the largest) is spanned by d
    directions. One column is held per direction: the *last* column that carries a substantial
    share of a remaining null direction (at least :data:`NULL_SHARE` of the largest share), the
    direction then deflated. Unlike :func:`analyse_columns`, which holds the last column with any
    share at all, this choice does not change when a small perturbation of the geometry gives a
    dependency tiny components on further columns, so the held set found at a perturbed geometry is
    also right at the real one.

    Returns:
        ``kept`` and ``dependent`` (held) columns, in the given order; ``absorbed_by`` from a
        least-squares fit of each held column by the kept ones.
    """
    W = triangular(W)
    m, n = W.shape
    if n == 0:
        return ColumnAnalysis(np.zeros(0, int), np.zeros(0, int))
    _, S, Vt = np.linalg.svd(W, full_matrices=True)  # n x n at most (see _triangular)
    S = np.concatenate([S, np.zeros(n - len(S))])
    if S[0] == 0.0:
        return ColumnAnalysis(np.zeros(0, int), np.arange(n), {}, np.zeros(n))
    null = Vt[S <= tol * S[0]].T  # n x d, orthonormal columns
    held: list[int] = []
    for _ in range(null.shape[1]):
        share = np.linalg.norm(null, axis=1)
        c = max(i for i in range(n) if share[i] >= NULL_SHARE * share.max() and i not in held)
        held.append(c)
        v = null[c] / share[c]
        null = null - np.outer(null @ v, v)
    dep = np.array(sorted(held), int)
    kept = np.array([i for i in range(n) if i not in set(held)], int)
    absorbed = {}
    if len(dep) and len(kept):
        beta, *_ = np.linalg.lstsq(W[:, kept], W[:, dep], rcond=None)
        absorbed = {int(d): beta[:, k] for k, d in enumerate(dep)}
    return ColumnAnalysis(kept, dep, absorbed, S / S[0])


def triangular(W: np.ndarray) -> np.ndarray:
    """``R`` of ``W = Q R`` when ``W`` has more rows than columns, else ``W``: every quantity used
    here (singular values and right vectors of any column subset, least-squares coefficients
    between columns) is the same for ``R`` as for ``W``, at O(n^2) memory instead of O(m n)."""
    W = np.asarray(W, dtype=float)
    if W.shape[0] > W.shape[1] > 0:
        return np.linalg.qr(W, mode="r")
    return W
