"""Prediction-optimal (I-, V-optimal) selection of measurement poses (pure linear algebra).

The calibrated model predicts the measured point at a target configuration t with covariance
``sigma^2 B_t M^-1 B_t^T`` (``B_t``, k x r: the target's rows of the identification Jacobian;
``M = M_0 + sum_c A_c^T A_c`` the information of the design, see :mod:`calib.planning.doptimal`). The
mean over the targets of its trace, divided by ``sigma^2``,

    phi(M) = trace(Z M^-1),    Z = sum_t w_t B_t^T B_t / sum_t w_t      (r x r),

is the workspace criterion (I-optimality over a finite set of targets, V-optimality): the mean
squared error of the calibrated model over the targets, per unit noise variance. It depends on the
targets through ``Z`` alone, so 2 000 targets cost one r x r matrix.

**Rank-k updates.** Adding a block ``a`` (k x r) to the design changes M^-1 by Woodbury,
``M^-1 <- M^-1 - u S^-1 u^T`` with ``u = M^-1 a^T`` and ``S = I_k + a u``, hence

    phi(M + a^T a) = phi(M) - trace(S^-1 u^T Z u).

For every candidate c the state keeps ``G_c = A_c M^-1 A_c^T`` (as the D-optimal state does) and
``H_c = A_c M^-1 Z M^-1 A_c^T`` (k x k each); the gain of adding c is ``trace((I + G_c)^-1 H_c)``.
A general update ``M^-1 <- M^-1 + s u S^-1 u^T`` (s = +-1, u r x m, S m x m symmetric) moves them by

    G_c <- G_c + s V_c S^-1 V_c^T,
    H_c <- H_c + s (V_c S^-1 W_c^T + W_c S^-1 V_c^T) + V_c S^-1 (u^T Z u) S^-1 V_c^T,

``V_c = A_c u`` and ``W_c = A_c M^-1 Z u`` (old M^-1): one (C k x r) by (r x 2m) product per update.

**Exchange.** Replacing chosen pose i by candidate j: first remove i, ``M_-^-1 = M^-1 + u D^-1 u^T``
with ``u = M^-1 a_i^T``, ``D = I - a_i u`` (the update above with s = +1), which raises phi by
``trace(D^-1 u^T Z u)``, then add j; so

    gain(i -> j) = trace((I + G_-j)^-1 H_-j) - trace(D^-1 u^T Z u),

``G_-``, ``H_-`` the candidates' matrices after the removal, all from one product. The best swap of
each chosen pose is made when it lowers phi (one rank-2k update), for a bounded number of passes.

**Start.** phi is infinite while the design does not determine the model (M singular but for the
tiny ridge of :class:`calib.planning.doptimal.DesignState`), so the first poses are chosen by the D-optimal
greedy step, until the chosen blocks can make M regular; the greedy then goes on by the workspace
criterion, and the exchange improves the whole design by it.
"""

from __future__ import annotations

import numpy as np

from .._util.progress import progress
from . import doptimal

#: Smallest relative decrease of phi that counts as an improving swap.
EXCHANGE_TOL = 1e-9


def _trace_solve(S: np.ndarray, H: np.ndarray) -> np.ndarray:
    """trace(S_c^-1 H_c) for batches of k x k matrices stored k x k x C (S symmetric positive definite)."""
    return np.einsum("ijc,jic->c", doptimal.inv_small(S), H)


def _update(V: np.ndarray, W: np.ndarray, S_inv: np.ndarray, uZu: np.ndarray, sign: float) -> np.ndarray:
    """The change of every H_c (stored k x k x C) when M^-1 <- M^-1 + sign u S^-1 u^T, from
    V_c^T = A_c u and W_c^T = A_c M^-1 Z u (stored m x k x C)."""
    cross = doptimal.sandwich(V, S_inv, W)
    return sign * (cross + cross.transpose(1, 0, 2)) + doptimal.sandwich(V, S_inv @ uZu @ S_inv, V, symmetric=True)


class WorkspaceState(doptimal.DesignState):
    """:class:`calib.planning.doptimal.DesignState` that also keeps every candidate's ``H_c`` (see the
    module docstring, stored k x k x C) for the workspace criterion phi(M) = trace(Z M^-1).

    Args:
        A: candidate blocks, C x k x r.
        Z: target moment matrix, r x r (symmetric positive semi-definite).
        M0: information already gathered, r x r; default zero.
    """

    def __init__(self, A: np.ndarray, Z: np.ndarray, M0: np.ndarray | None = None) -> None:
        Z = np.asarray(Z, dtype=float)
        self.Z = 0.5 * (Z + Z.T)
        super().__init__(A, M0)

    def refresh(self) -> None:
        """Recompute M^-1, every G_c and every H_c from the chosen set (clears round-off)."""
        super().refresh()
        N = self.Minv @ self.Z @ self.Minv
        self.H = doptimal.sandwich(self.At, 0.5 * (N + N.T), self.At, symmetric=True)

    def criterion(self) -> float:
        """phi(M) = trace(Z M^-1) of the current design (M with the ridge)."""
        return float(np.sum(self.Z * self.Minv))

    def _split(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A_c u)^T, (A_c M^-1 Z u)^T (m x k x C each) from one product, and u^T Z u."""
        m = u.shape[1]
        VW = self._cross(np.hstack([u, self.Minv @ self.Z @ u]))
        return VW[:m], VW[m:], u.T @ self.Z @ u

    def _rank_k(self, u: np.ndarray, S_inv: np.ndarray, sign: float) -> None:
        """M^-1 <- M^-1 + sign u S^-1 u^T, with the matching updates of G_c and H_c."""
        V, W, uZu = self._split(u)  # with the old M^-1
        self.H += _update(V, W, S_inv, uZu, sign)
        self.G += sign * doptimal.sandwich(V, S_inv, V, symmetric=True)
        self.Minv += sign * u @ S_inv @ u.T

    def add_gains(self) -> np.ndarray:
        """Decrease of phi when each candidate is added (C,); -inf for the chosen ones."""
        gain = _trace_solve(self.G + np.eye(self.k)[:, :, None], self.H)
        gain[self.chosen] = -np.inf
        return gain

    def exchange_gains(self, i: int) -> np.ndarray:
        """Decrease of phi when chosen pose i is replaced by each candidate (C,); -inf for the
        chosen ones, and for every candidate when i alone carries a direction."""
        a = self.A[i]
        u = self.Minv @ a.T
        D = np.eye(self.k) - a @ u
        w = np.linalg.eigvalsh(D)
        if w[0] <= 1e-12 * max(w[-1], 1.0):
            return np.full(len(self.A), -np.inf)
        D_inv = np.linalg.inv(D)
        V, W, uZu = self._split(u)
        H = self.H + _update(V, W, D_inv, uZu, 1.0)
        G = self.G + doptimal.sandwich(V, D_inv, V, symmetric=True) + np.eye(self.k)[:, :, None]
        gain = _trace_solve(G, H) - float(np.trace(D_inv @ uZu))
        gain[self.chosen] = -np.inf
        return gain


def select(
    A: np.ndarray,
    n: int,
    Z: np.ndarray,
    M0: np.ndarray | None = None,
    max_passes: int = 10,
    start: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Choose ``n`` distinct candidates minimising ``trace(Z (M0 + sum A_c^T A_c)^-1)``.

    D-optimal greedy steps while the design cannot yet be regular, then greedy steps by the
    workspace criterion (or the candidates ``start``), then up to ``max_passes`` exchange passes
    (each stops early when no swap lowers the criterion by more than :data:`EXCHANGE_TOL` of it).

    Args:
        A: candidate blocks, C x k x r (k measured rows per pose, r parameters).
        n: number of poses to choose (at most C).
        Z: target moment matrix (r x r): mean of B_t^T B_t over the targets.
        M0: information of the poses already measured (r x r), kept in the design.
        max_passes: bound on the exchange passes (0: greedy only).
        start: initial design instead of the greedy one (n indices).

    Returns:
        The chosen indices (in selection order) and phi = trace(Z M^-1) of the final design
        (M with the ridge of :class:`calib.planning.doptimal.DesignState`; [1 / unit noise variance]).

    Raises:
        ValueError: n out of range, or Z of the wrong shape.
    """
    C, _, r = A.shape
    if not 0 < n <= C:
        raise ValueError(f"cannot choose {n} of {C} candidates")
    if np.shape(Z) != (r, r):
        raise ValueError(f"Z must be {r} x {r}, got shape {np.shape(Z)}")
    st = WorkspaceState(A, Z, M0)
    if start is not None:
        st.chosen = [int(i) for i in start]
        st.refresh()
    for _ in progress(range(n - len(st.chosen)), label="poses for the targets"):
        if st.regular:
            st.add(int(np.argmax(st.add_gains())))
        else:
            gain = doptimal.logdet_i_plus(st.G)
            gain[st.chosen] = -np.inf
            st.add(int(np.argmax(gain)))
    st.refresh()
    doptimal.exchange(st, max_passes, lambda: EXCHANGE_TOL * st.criterion())
    return np.array(st.chosen, int), st.criterion()


def choose(A: np.ndarray, A_old: np.ndarray, Bt: np.ndarray, n: int, workspace: bool, tol: float,
           max_passes: int = 10) -> tuple[np.ndarray, np.ndarray | None]:
    """The D-optimal design of ``n`` candidates and, with ``workspace``, the workspace design.

    The selection works in the directions that the candidates with the poses already measured
    determine (eigenvalue of their information above ``tol`` of the largest): the whole basis
    unless, say, a joint never moves where poses may be measured; the targets must need nothing
    else (the caller checks it).

    Args:
        A: candidate blocks, C x k x r; A_old: stacked blocks of the poses measured ((N k) x r).
        Bt: the targets' blocks (T x k x r).

    Returns:
        (workspace design, D-optimal design) with ``workspace``, else (D-optimal design, None):
        candidate indices in selection order.
    """
    r = A.shape[-1]
    _, s, Vt = np.linalg.svd(np.vstack([A.reshape(-1, r), A_old]), full_matrices=False)
    keep = s**2 > tol * s[0] ** 2
    if not keep.all():  # select in the determined directions (the others carry only round-off)
        V = Vt[keep].T
        A, A_old, Bt = A @ V, A_old @ V, Bt @ V
    M0 = A_old.T @ A_old
    d_chosen, _ = doptimal.select(A, n, M0=M0, max_passes=max_passes)
    if not workspace:
        return d_chosen, None
    Bf = Bt.reshape(-1, Bt.shape[-1])
    return select(A, n, Bf.T @ Bf / len(Bt), M0=M0, max_passes=max_passes)[0], d_chosen
