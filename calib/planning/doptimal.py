"""D-optimal selection of measurement poses, and a short tour through them (pure linear algebra).

Each candidate pose c contributes a block ``A_c`` (k x r: its k measured rows of the identification
Jacobian) to the information matrix ``M = M_0 + sum_c A_c^T A_c``. A D-optimal design maximises
``log det M``. Adding a block changes it by the determinant lemma

    log det(M + A_c^T A_c) - log det M = log det(I_k + G_c),    G_c = A_c M^-1 A_c^T,

and every ``G_c`` follows a rank-k update of ``M`` (Woodbury) with one (C k x r) x (r x k) product,
so that a greedy step over C = 20 000 candidates costs milliseconds. The greedy design (started from
``M_0 + eps I``, eps a tiny ridge so that the first steps are defined) is then improved by
Fedorov/DETMAX exchanges: for each chosen pose i, the candidate j that most increases the
determinant when it replaces i,

    gain(i -> j) = log det(I_k - G_ii) + log det(I_k + G_j + V_j (I_k - G_ii)^-1 V_j^T),
    V_j = A_j M^-1 A_i^T,

is swapped in when the gain is positive, for a bounded number of passes.

Poses are then ordered by a nearest-neighbour tour improved by 2-opt, joint motion measured by
``max_j |q_j - q'_j|`` (the duration of a move when the joints move together at equal speed).
"""

from __future__ import annotations

import numpy as np

from .._util.progress import progress

#: Ridge on the information matrix, relative to the mean eigenvalue of one candidate's block.
RIDGE = 1e-8
#: Smallest exchange gain (log det) that counts as an improvement.
EXCHANGE_TOL = 1e-9
def logdet_i_plus(G: np.ndarray) -> np.ndarray:
    """log det(I + G_c) for a batch of symmetric positive semi-definite k x k matrices, stored
    k x k x C (closed-form determinants for k <= 3: 20 times faster than a batched LU)."""
    k = G.shape[0]
    M = G + np.eye(k)[:, :, None]
    if k == 1:
        d = M[0, 0]
    elif k == 2:
        d = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    elif k == 3:
        d = (M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]) - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
             + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]))
    else:
        sign, ld = np.linalg.slogdet(M.transpose(2, 0, 1))
        return np.where(sign > 0, ld, -np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, np.log(np.where(d > 0, d, 1.0)), -np.inf)


def sandwich(V: np.ndarray, X: np.ndarray, W: np.ndarray, symmetric: bool = False) -> np.ndarray:
    """V_c^T X W_c for every candidate c, stored k x l x C, from V (m x k x C), X (m x n), W
    (n x l x C): one matrix product, then k l sums of products of contiguous C-vectors (three times
    faster than batched matmul on 20 000 small blocks). ``symmetric``: the result is (V = W, X
    symmetric), only its upper triangle is computed."""
    m, k, C = V.shape
    XV = (X.T @ V.reshape(m, -1)).reshape(X.shape[1], k, C)
    out = np.empty((k, W.shape[1], C))
    for i in range(k):
        for j in range(i if symmetric else 0, W.shape[1]):
            out[i, j] = np.einsum("nc,nc->c", XV[:, i], W[:, j])
            if symmetric:
                out[j, i] = out[i, j]
    return out


def inv_small(M: np.ndarray) -> np.ndarray:
    """Inverses of a batch of k x k matrices stored k x k x C; closed form (adjugate) for k <= 3,
    five times faster than a batched LU on 20 000 of them."""
    k = M.shape[0]
    if k == 1:
        return 1.0 / M
    if k == 2:
        a, b, c, d = M[0, 0], M[0, 1], M[1, 0], M[1, 1]
        return np.array([[d, -b], [-c, a]]) / (a * d - b * c)
    if k > 3:
        return np.linalg.inv(M.transpose(2, 0, 1)).transpose(1, 2, 0)
    (a, b, c), (d, e, f), (g, h, i) = M
    out = np.array([[e * i - f * h, c * h - b * i, b * f - c * e],
                    [f * g - d * i, a * i - c * g, c * d - a * f],
                    [d * h - e * g, b * g - a * h, a * e - b * d]])
    return out / (a * out[0, 0] + b * out[1, 0] + c * out[2, 0])


class DesignState:
    """Information matrix of a design over a fixed candidate set, with every candidate's ``G_c``.

    Per-candidate k x k matrices (``G``) are stored k x k x C, so that their updates run on
    contiguous C-vectors.

    Args:
        A: candidate blocks, C x k x r.
        M0: information already gathered (poses measured before), r x r; default zero.
    """

    def __init__(self, A: np.ndarray, M0: np.ndarray | None = None) -> None:
        self.A = np.asarray(A, dtype=float)
        C, k, r = self.A.shape
        self.k, self.r = k, r
        #: the candidates' blocks as r x k x C (the layout of the batched products)
        self.At = np.ascontiguousarray(self.A.transpose(2, 1, 0))
        self.eps = RIDGE * max(float(np.einsum("ckr,ckr->", self.A, self.A)) / (C * r), 1e-300)
        self.M0 = np.zeros((r, r)) if M0 is None else np.asarray(M0, dtype=float)
        self.chosen: list[int] = []
        self.refresh()

    def refresh(self) -> None:
        """Recompute M^-1 and every G_c from the chosen set (clears accumulated round-off)."""
        M = self.M0 + self.eps * np.eye(self.r)
        if self.chosen:
            a = self.A[self.chosen].reshape(-1, self.r)
            M = M + a.T @ a
        self.Minv = np.linalg.inv(M)
        self.Minv = 0.5 * (self.Minv + self.Minv.T)
        self.G = sandwich(self.At, self.Minv, self.At, symmetric=True)

    def logdet(self) -> float:
        """log det(M_0 + eps I + sum of the chosen blocks)."""
        sign, ld = np.linalg.slogdet(self.Minv)
        return -ld if sign > 0 else -np.inf

    def _cross(self, u: np.ndarray) -> np.ndarray:
        """(A_c u)^T for every candidate, stored m x k x C, u an r x m matrix (one matrix product)."""
        return (u.T @ self.At.reshape(self.r, -1)).reshape(u.shape[1], self.k, -1)

    def _rank_k(self, u: np.ndarray, S_inv: np.ndarray, sign: float) -> None:
        """M^-1 <- M^-1 + sign u S^-1 u^T and the matching update of every G_c."""
        V = self._cross(u)
        self.G += sign * sandwich(V, S_inv, V, symmetric=True)
        self.Minv += sign * u @ S_inv @ u.T

    @property
    def regular(self) -> bool:
        """True once the chosen rows (with M_0) can make M nonsingular: before that M^-1 is of the
        order of 1 / eps and rank-k updates lose every digit to cancellation, so :meth:`add`
        recomputes instead."""
        return len(self.chosen) * self.k + int(np.any(self.M0)) * self.r > self.r

    def add(self, j: int) -> None:
        """Add candidate j to the design (rank-k update of M^-1 and G)."""
        if not self.regular:
            self.chosen.append(j)
            self.refresh()
            return
        a = self.A[j]
        u = self.Minv @ a.T
        self._rank_k(u, np.linalg.inv(np.eye(self.k) + a @ u), -1.0)
        self.chosen.append(j)

    def swap(self, i: int, j: int) -> None:
        """Replace chosen pose i by candidate j in one rank-2k update (no singular intermediate):
        M' = M + U s U^T with U = [a_i^T, a_j^T], s = diag(-I, I)."""
        U = np.vstack([self.A[i], self.A[j]]).T
        s = np.diag(np.r_[-np.ones(self.k), np.ones(self.k)])
        W = self.Minv @ U
        self._rank_k(W, np.linalg.inv(s + U.T @ W), -1.0)
        self.chosen[self.chosen.index(i)] = j

    def exchange_gains(self, i: int) -> np.ndarray:
        """log det change of replacing chosen pose i by each candidate (C,); -inf for chosen ones."""
        a = self.A[i]
        u = self.Minv @ a.T
        D = np.eye(self.k) - a @ u
        sign, ld_D = np.linalg.slogdet(D)
        if sign <= 0:  # i alone carries a direction: removing it makes M singular
            return np.full(len(self.A), -np.inf)
        V = self._cross(u)
        gain = ld_D + logdet_i_plus(self.G + sandwich(V, np.linalg.inv(D), V, symmetric=True))
        gain[self.chosen] = -np.inf
        return gain


def select(
    A: np.ndarray,
    n: int,
    M0: np.ndarray | None = None,
    max_passes: int = 10,
    start: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Choose ``n`` distinct candidates maximising ``log det(M0 + sum A_c^T A_c)``.

    Greedy from ``M0 + eps I`` (or from the candidates ``start``), then up to ``max_passes``
    exchange passes (each stops early when no swap improves the determinant).

    Args:
        A: candidate blocks, C x k x r (k measured rows per pose, r parameters).
        n: number of poses to choose (at most C).
        M0: information of the poses already measured (r x r), kept in the design.
        max_passes: bound on the exchange passes (0: greedy only).
        start: initial design instead of the greedy one (n indices).

    Returns:
        The chosen indices (in selection order) and ``log det`` of the final information matrix
        (with the eps ridge, negligible unless the design is singular).
    """
    C = A.shape[0]
    if not 0 < n <= C:
        raise ValueError(f"cannot choose {n} of {C} candidates")
    st = DesignState(A, M0)
    if start is not None:
        st.chosen = [int(i) for i in start]
        st.refresh()
    for _ in progress(range(n - len(st.chosen)), label="D-optimal poses"):
        gain = logdet_i_plus(st.G)
        gain[st.chosen] = -np.inf
        st.add(int(np.argmax(gain)))
    st.refresh()
    exchange(st, max_passes, lambda: EXCHANGE_TOL)
    return np.array(st.chosen, int), st.logdet()


def exchange(st, max_passes: int, threshold) -> None:
    """Up to ``max_passes`` exchange passes over the design ``st`` (a :class:`DesignState` or one
    with the same ``exchange_gains``, ``swap`` and ``refresh``): each chosen candidate is swapped for
    the best other one when that gains more than ``threshold()``; a pass without a swap ends them."""
    for _ in progress(range(max_passes), label="exchange passes (each may end them)"):
        improved = False
        for i in list(st.chosen):
            gain = st.exchange_gains(i)
            j = int(np.argmax(gain))
            if gain[j] > threshold():
                st.swap(i, j)
                improved = True
        st.refresh()
        if not improved:
            break


def motion(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Joint motion between configurations: max over joints of |a - b| (broadcast over rows)."""
    return np.max(np.abs(a - b), axis=-1)


def tour(q: np.ndarray, start: np.ndarray | None = None, max_passes: int = 20) -> np.ndarray:
    """Order of the rows of ``q`` (N x n) that keeps the motion between consecutive poses short.

    Nearest neighbour from the pose closest to ``start`` (default: the first row), then 2-opt
    (reversing a segment when that shortens the open path) for at most ``max_passes`` passes.
    """
    n = len(q)
    if n <= 2:
        return np.arange(n)
    first = 0 if start is None else int(np.argmin(motion(q, start)))
    left = np.ones(n, bool)
    order = [first]
    left[first] = False
    for _ in range(n - 1):
        d = np.where(left, motion(q, q[order[-1]]), np.inf)
        j = int(np.argmin(d))
        order.append(j)
        left[j] = False
    order = np.array(order)
    D = motion(q[:, None, :], q[None, :, :])
    for _ in range(max_passes):
        improved = False
        for i in range(n - 2):
            # reverse order[i+1 .. j]: edges (i, i+1) and (j, j+1) become (i, j) and (i+1, j+1)
            a, b = order[i], order[i + 1]
            js = np.arange(i + 2, n)
            c = order[js]
            d_next = np.where(js + 1 < n, D[order[np.minimum(js + 1, n - 1)], c], 0.0)
            d_new = np.where(js + 1 < n, D[b, order[np.minimum(js + 1, n - 1)]], 0.0)
            delta = D[a, c] + d_new - D[a, b] - d_next
            k = int(np.argmin(delta))
            if delta[k] < -1e-12:
                j = js[k]
                order[i + 1 : j + 1] = order[i + 1 : j + 1][::-1]
                improved = True
        if not improved:
            break
    return order


def path_length(q: np.ndarray) -> float:
    """Total joint motion along the rows of ``q`` in order."""
    return float(motion(q[1:], q[:-1]).sum()) if len(q) > 1 else 0.0
