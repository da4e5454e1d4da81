"""A rank-revealing damped Gauss-Newton (Levenberg-Marquardt) least-squares solver.

Why calib has its own: a fit's free parameters are chosen where it starts, but a direction can
become flat on the way (a measured point that converges onto the last joint's axis makes that
joint's tilt and its shift across the axis one motion). MINPACK's Levenberg-Marquardt
(``scipy.optimize.least_squares(method="lm")``) has no rank-revealing step: it creeps along such a
direction, about 2 000 evaluations on 5 000 Panda poses where this solver takes about 10
(docs/performance.md). Each step here is the minimum-norm solution of the linearised problem
truncated at the current Jacobian:

    J_s = U S V^T (scaled columns: J_s = J diag(scale)),   step_s = -sum_{i kept} v_i s_i (u_i^T r) / (s_i^2 + mu)

where a singular value is kept when it is above ``rcond`` times the largest *and* above
``sigma / usable_std``: the direction's standard deviation (``sigma``, the noise estimated from the
current residual, over ``s_i``) must be one a calibration can use. A truncated direction is not
moved: its parameters keep the value they had, as the gauge holds the rest. ``mu`` (0 for a pure
Gauss-Newton step) grows when a step does not lower the cost and shrinks after a good one.

The singular values come from R of a QR of ``[J_s | r]`` (LAPACK factors a tall matrix that way
itself): the same values, vectors and ``U^T r`` at O(n^2) memory beyond J.

Stopping (every one of them a converged fit, ``status > 0``):

1. the cost has stopped decreasing: a step lowers it (or the linear model predicts it would
   lower it) by less than ``tol`` relative to it, or no damping makes a step lower it (the minimum
   to round-off);
2. the step is below ``tol`` relative to the parameters;
3. the residual is at round-off (noise-free data fit to ~1e-16 m).

A fit still improving when ``max_nfev`` evaluations are spent returns its best point with
``status = 0``; the caller turns that into a warning, never a refusal.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Singular values below this fraction of the largest are numerically zero.
RCOND = 1e-12
#: A residual RMS below this [m] is round-off: nothing is left to fit.
ROUND_OFF = 1e-14
#: Damping growth on a rejected step, and its floor relative to the largest squared singular value.
DAMPING_GROWTH = 10.0
DAMPING_FLOOR = 1e-9
#: The data-tied cut applies where a Gauss-Newton step would lower the cost by at most this fraction.
NOISE_FLOOR_GAIN = 0.1
#: ... and where the directions it would cut pull at most this many noise variances each.
NOISE_PULL = 25.0
#: A step is accepted when it achieves this fraction of the decrease its linear model predicts.
ACCEPT = 1e-4


@dataclass(frozen=True)
class Solution:
    """A least-squares solution.

    Attributes:
        y: the unknowns at the best point found.
        cost: |r(y)|^2 there.
        nfev: residual (and Jacobian) evaluations.
        status: 1 cost stopped decreasing, 2 small step, 3 round-off residual, 4 nothing to fit,
            0 evaluation budget spent while still improving.
        message: what ``status`` means, in words.
        rank: singular values kept in the last step.
    """

    y: np.ndarray
    cost: float
    nfev: int
    status: int
    message: str
    rank: int

    @property
    def success(self) -> bool:
        return self.status > 0


_MESSAGES = {
    0: "the evaluation budget was spent while the cost was still decreasing",
    1: "the cost stopped decreasing",
    2: "the step became negligible",
    3: "the residual is at round-off",
    4: "nothing to fit",
}


def _solution(y, cost, nfev, status, rank) -> Solution:
    return Solution(y, float(cost), int(nfev), status, _MESSAGES[status], int(rank))


def _flat_for_the_data(S: np.ndarray, c: np.ndarray, rho: float, cost: float, m: int,
                       usable_std: float, rcond: float) -> np.ndarray:
    """Directions (singular values ``S``, residual components ``c = U^T Q^T r``) a step must not move
    along: a standard deviation ``sigma / s_i`` beyond ``usable_std``, where they pull no more than
    noise would.

    The noise ``sigma`` is what the linearised problem cannot fit (``rho``, the norm of its
    least-squares residual, over the remaining degrees of freedom): the current residual is mostly
    misfit far from the minimum. The cut applies only where the fit stands at that noise floor
    (the Gauss-Newton step would lower the cost by at most :data:`NOISE_FLOOR_GAIN`) and where the
    candidates' pull ``sum c_i^2`` is one noise would give (at most :data:`NOISE_PULL` sigma^2 per
    direction, a 5-sigma bound): far from the minimum a weakly determined direction the data pull
    along is not flat, and is stepped along.
    """
    weak = S > rcond * S[0]
    sigma2 = rho * rho / max(m - int(weak.sum()), 1)
    flat = weak & (S * S * usable_std * usable_std < sigma2)
    k = int(flat.sum())
    if k == 0 or rho * rho < (1.0 - NOISE_FLOOR_GAIN) * cost or float(np.sum(c[flat] ** 2)) > NOISE_PULL * k * sigma2:
        return np.zeros(len(S), bool)
    return flat


def solve(
    fun_jac: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    n: int,
    scale: np.ndarray,
    *,
    n_prior: int = 0,
    usable_std: float = np.inf,
    tol: float = 1e-10,
    max_nfev: int = 100,
    rcond: float = RCOND,
) -> Solution:
    """Minimise |r(y)|^2 from ``y = 0`` (module docstring).

    Args:
        fun_jac: ``y -> (r, J)``, the residual (m,) and its Jacobian (m x n) at ``y``.
        n: number of unknowns.
        scale: per unknown, its characteristic size (the solver works in ``y / scale``, so that a
            step's norm and ``usable_std`` compare unknowns of different units).
        n_prior: the last ``n_prior`` rows are a prior's, not data: the data rows' RMS alone
            estimates the noise.
        usable_std: largest standard deviation of a direction [scaled units] a step may move
            along; ``inf``: only the relative ``rcond`` truncates.
        tol: relative cost decrease and relative step below which the fit has converged.
        max_nfev: evaluation budget.
        rcond: relative singular-value cut-off.
    """
    scale = np.asarray(scale, dtype=float)
    y = np.zeros(n)
    r, J = fun_jac(y)
    nfev = 1
    cost = float(r @ r)
    m = len(r) - int(n_prior)
    if n == 0:
        return _solution(y, cost, nfev, 4, 0)
    mu = 0.0
    rank = 0
    while True:
        if np.sqrt(float(r[:m] @ r[:m]) / max(m, 1)) < ROUND_OFF:
            return _solution(y, cost, nfev, 3, rank)
        Ra = np.linalg.qr(np.column_stack([J * scale, r]), mode="r")
        U, S, Vt = np.linalg.svd(Ra[:n, :n])
        c = U.T @ Ra[:n, n]  # U^T Q^T r
        keep = S > rcond * S[0]
        if np.isfinite(usable_std):
            keep &= ~_flat_for_the_data(S, c, float(Ra[n, n]) if Ra.shape[0] > n else 0.0, cost, m, usable_std, rcond)
        rank = int(keep.sum())
        if rank == 0:
            return _solution(y, cost, nfev, 1, rank)
        Sk, ck, Vk = S[keep], c[keep], Vt[keep]
        while True:
            f = Sk / (Sk * Sk + mu)
            step = -(Vk.T @ (f * ck)) * scale
            # decrease predicted by the linear model: |r|^2 - |r + J step|^2
            predicted = float(np.sum(ck * ck * (1.0 - (mu / (Sk * Sk + mu)) ** 2)))
            if predicted <= tol * cost:  # the linear model itself says the cost cannot go lower
                return _solution(y, cost, nfev, 1, rank)
            if nfev >= max_nfev:
                return _solution(y, cost, nfev, 0, rank)
            y_new = y + step
            r_new, J_new = fun_jac(y_new)
            nfev += 1
            cost_new = float(r_new @ r_new)
            if np.isfinite(cost_new) and cost - cost_new >= ACCEPT * predicted:
                break
            # not a good enough step: damp it (Levenberg-Marquardt), the same Jacobian
            mu = max(DAMPING_GROWTH * mu, DAMPING_FLOOR * Sk[0] ** 2)
            if mu > 1e6 * Sk[0] ** 2:  # no damping lowers the cost: the minimum, to round-off
                return _solution(y, cost, nfev, 1, rank)
        decrease = cost - cost_new
        small_step = np.linalg.norm(step / scale) <= tol * (np.linalg.norm(y / scale) + tol)
        y, r, J, cost = y_new, r_new, J_new, cost_new
        mu = mu / DAMPING_GROWTH if decrease >= 0.75 * predicted else mu
        if mu < DAMPING_FLOOR * Sk[0] ** 2:
            mu = 0.0
        if decrease <= tol * (cost + decrease):
            return _solution(y, cost, nfev, 1, rank)
        if small_step:
            return _solution(y, cost, nfev, 2, rank)
