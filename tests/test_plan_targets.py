"""Plans for where the robot works (issue 20): the workspace (I-optimal) criterion."""

from __future__ import annotations

import numpy as np
import pytest

from calib import ioptimal


# -- the criterion -------------------------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 2, 3])
def test_workspace_state_updates_match_the_direct_computation(k):
    """Rank-k updated H_c, phi, addition and exchange gains equal their direct computation
    (additions through the ridge phase, then a swap)."""
    rng = np.random.default_rng(k)
    r = 3 * k + 1
    A = rng.standard_normal((70, k, r))
    B = rng.standard_normal((40, k, r))
    Z = np.einsum("tki,tkj->ij", B, B) / 40
    st = ioptimal.WorkspaceState(A, Z)
    for j in range(r + 2):
        st.add(j)
    st.swap(2, 50)
    M = st.eps * np.eye(r) + sum(A[j].T @ A[j] for j in st.chosen)
    P = np.linalg.inv(M)
    assert st.criterion() == pytest.approx(np.trace(Z @ P), rel=1e-9)
    H = np.einsum("ckp,pq,clq->klc", A, P @ Z @ P, A)  # stored k x k x C
    np.testing.assert_allclose(st.H, H, rtol=0, atol=1e-9 * np.abs(H).max())
    add, swap = st.add_gains(), st.exchange_gains(st.chosen[0])
    for j in (0, 61, 69):
        if j not in st.chosen:
            assert add[j] == pytest.approx(np.trace(Z @ P) - np.trace(Z @ np.linalg.inv(M + A[j].T @ A[j])), rel=1e-7)
        a = A[st.chosen[0]]
        expected = np.trace(Z @ P) - np.trace(Z @ np.linalg.inv(M - a.T @ a + A[j].T @ A[j]))
        assert (np.isneginf(swap[j]) if j in st.chosen else swap[j] == pytest.approx(expected, rel=1e-7, abs=1e-12))


