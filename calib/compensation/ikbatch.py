"""The damped least-squares iterations of the IK, for N targets at once (:mod:`calib.compensation.ik`).

Functions of a :class:`calib.compensation.ik.PointIK` (its joint bookkeeping, limits and model): every target
keeps its own lambda, iteration count, limit handling and held-joint stage; the damped least
squares of all the targets still iterating are stacked; Pinocchio's calls run target by target.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Damping [m^2]: initial, smallest and largest (beyond it the target is declared stuck).
LAMBDA_INIT = 1e-6
LAMBDA_MIN = 1e-14
LAMBDA_MAX = 1e4
#: Largest joint change of one iteration [rad or m] (keeps the solution on the seed's branch).
MAX_STEP = 0.3
#: Stop when an accepted step gains less than this [m] (stationary: unreachable target).
MIN_GAIN = 1e-15
#: A joint closer than this to a limit [rad or m] is reported as at the limit.
LIMIT_EPS = 1e-9


def solve_batch(ik, targets, seeds, tol, max_iter, accept, hold_weight):
    """:meth:`calib.compensation.ik.PointIK.solve_many`'s iterations on every row, with the held joints'
    weight ``hold_weight``."""
    N, nq = len(targets), ik.model.nq
    act = ik.base_T_instrument.act
    tb = np.empty((N, 3))
    for i in range(N):
        tb[i] = act(targets[i])
    if ik.joints.vector_space:
        Q = np.tile(pin.neutral(ik.model), (N, 1))
        Q[:, ik.joints.q_index] = seeds[:, ik.joints.columns]
        for c, iq, _ in ik.joints.others:
            Q[:, iq] = seeds[:, c]
        Q = ik.project(Q)
    else:
        Q = np.empty((N, nq))
        for i in range(N):
            Q[i] = ik.project(ik.configuration(seeds[i]))
    E, J = kinematics_batch(ik, Q, tb)
    err = norms(E)
    lam = np.full(N, LAMBDA_INIT)
    it = np.zeros(N, int)
    w = np.where(ik.joints.held, hold_weight, 1.0)
    active = np.flatnonzero((err > tol) & (it < max_iter))
    while active.size:  # one trial step of every active target: a new iteration or a retry
        dq = damped_step(ik, Q[active][:, ik.joints.q_index], E[active], J[active], lam[active], w)
        Qn = integrate_batch(ik, Q[active], dq)
        En, Jn = kinematics_batch(ik, Qn, tb[active])
        errn = norms(En)
        better = errn < err[active]
        acc, rej = active[better], active[~better]
        gain = err[acc] - errn[better]
        Q[acc], E[acc], J[acc], err[acc] = Qn[better], En[better], Jn[better], errn[better]
        it[acc] += 1
        lam[acc] = np.maximum(lam[acc] / 10.0, LAMBDA_MIN)
        retry = rej[lam[rej] < LAMBDA_MAX]  # the others: no descent within the limits, stop
        lam[retry] *= 10.0
        go = np.zeros(N, bool)
        go[acc[(gain >= MIN_GAIN) & (err[acc] > tol) & (it[acc] < max_iter)]] = True
        go[retry] = True
        active = np.flatnonzero(go)
    x = Q[:, ik.joints.q_index]
    at_limit = np.any(ik.joints.bounded & ((x <= ik.lower + LIMIT_EPS) | (x >= ik.upper - LIMIT_EPS)), axis=1)
    if ik.joints.vector_space:
        values = seeds.copy()
        values[:, ik.joints.columns] = x
        for c, iq in ik.joints.named_mimics:
            values[:, c] = Q[:, iq]
    else:
        values = np.empty_like(seeds)
        for i in range(N):
            values[i] = ik.values(Q[i], seeds[i])
    return values, err <= accept, err, it, at_limit

def kinematics_batch(ik, Q: np.ndarray, tb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The error and its Jacobian at every row of Q (M x nq) for base-frame targets tb (M x 3):
    e (M x k) and J (M x k x n_moving)."""
    model, data, fid = ik.model, ik.data, ik.frame_id
    Qk = Q if ik.deflect is None else ik.deflect(Q)  # where the robot is when commanded to Q
    M = len(Q)
    J6 = np.empty((M, 6, model.nv))
    rows = J6[:, :, 0] if model.nv == 1 else J6  # Pinocchio returns a 6-vector for nv = 1
    p = np.empty((M, 3))
    oMf = data.oMf
    jac = pin.computeFrameJacobian
    for i in range(M):
        rows[i] = jac(model, data, Qk[i], fid, LWA)
        p[i] = oMf[fid].translation
    J = np.ascontiguousarray(J6[:, :3, ik.joints.v_index])
    for _, iv, k, mult, _ in ik.joints.mimics:
        if k is not None:
            J[:, :, k] += mult * J6[:, :3, iv]
    e = (ik.target_rows @ (p - tb)[:, :, None])[:, :, 0]
    return e, ik.target_rows @ J

def damped_step(ik, x: np.ndarray, e: np.ndarray, J: np.ndarray, lam: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The damped least-squares step of M targets at once, the one step of every solve: held joints
    weighted by ``w``, joints pushing outward on their limit removed, capped at :data:`MAX_STEP`
    (moving joint values x, M x n; e, M x k; J, M x k x n; lam, M). Returns the steps dq (M x n)."""
    M, k, n = J.shape
    Jw = J * w
    eye = np.eye(k)
    b = ik.joints.bounded
    low, high = (x <= ik.lower + LIMIT_EPS) & b, (x >= ik.upper - LIMIT_EPS) & b
    dq = np.empty((M, n))
    rows = np.arange(M)
    Jr, er, lr = Jw, e[:, :, None], lam[:, None, None]
    for _ in range(n + 1):  # while a joint on a limit steps outward: without it
        JT = Jr.transpose(0, 2, 1)
        d = -w * (JT @ np.linalg.solve(Jr @ JT + lr * eye, er))[:, :, 0]
        out = (low[rows] & (d < 0)) | (high[rows] & (d > 0))
        d[out] = 0.0
        dq[rows] = d
        hit = out.any(axis=1)
        if not hit.any():
            break
        rows, out = rows[hit], out[hit]
        Jr = np.where(out[:, None, :], 0.0, Jr[hit])
        er, lr = er[hit], lr[hit]
    m = np.abs(dq).max(axis=1)
    big = m > MAX_STEP
    dq[big] *= (MAX_STEP / m[big])[:, None]
    return dq

def integrate_batch(ik, Q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """pin.integrate of every row of Q by its moving joints' step dq, projected on the limits
    (in place)."""
    if ik.joints.vector_space:
        Q[:, ik.joints.q_index] += dq
    else:
        v = np.zeros(ik.model.nv)
        for i in range(len(Q)):
            v[ik.joints.v_index] = dq[i]
            Q[i] = pin.integrate(ik.model, Q[i], v)
    return ik.project(Q)


def norms(e: np.ndarray) -> np.ndarray:
    """|e| of every row (M x k), computed as ``np.linalg.norm`` of one row is (sqrt of a dot
    product), so that the decisions do not depend on how many targets are solved together."""
    return np.sqrt((e[:, None, :] @ e[:, :, None])[:, 0, 0])
