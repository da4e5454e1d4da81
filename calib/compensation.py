"""Compensation: corrected joint commands from the calibrated model, by closed-loop IK.

For a target ``p*`` of the measured point in the instrument frame, find joint values ``q`` within
the joint limits at which the *calibrated* model puts the point there (DESIGN.md, Compensation):

    e(q) = p_B(q) - base_T_instrument * p*         (robot base frame, [m]; |e| is the distance)
    J(q) = J_frame(q)[0:3]                           (LOCAL_WORLD_ALIGNED: base axes, [m/rad], [m/m])
    v    = -J^T (J J^T + lambda I)^-1 e              (damped least squares)
    q   <- project_limits(pin.integrate(model, q, v))

``p_B`` is the measured point (the ``measured_point`` link of ``calibrated.urdf``) in the robot
base frame and ``base_T_instrument`` the inverse of the identified ``instrument_T_base``, so the
error is the instrument-frame error rotated into base axes (same norm). ``lambda`` [m^2] adapts
Levenberg-Marquardt style: a step is accepted only if it reduces |e| (lambda / 10), else lambda is
multiplied by 10 and the step retried; no decrease up to ``LAMBDA_MAX`` means a local minimum
within the limits (target unreachable from that seed).

Joint limits: bounded joints (revolute, prismatic) are clipped to their limits after every step,
and a joint sitting on a limit whose step points outward is removed from the step (its Jacobian
column zeroed), so the others keep working. A target that could only be reached outside the
limits therefore ends ``converged = False`` with its remaining distance; it is never returned as
solved. Continuous joints are unbounded; their angle is returned on the turn nearest the seed.

Branches: damped least-squares steps are minimum-norm and capped at ``MAX_STEP`` per iteration, so
the solution is the calibrated solution nearest the seed: seeding from the nominal solution keeps
its branch (elbow up/down, left/right arm). On a trajectory each target is seeded from the
previous solution plus the nominal joint increment, which keeps the corrected path continuous.

Batches: :meth:`PointIK.solve_many` is :meth:`PointIK.solve` on N targets at once. Every target
keeps its own lambda, iteration count, limit handling and held-joint stage; the damped least
squares of all the targets still iterating are stacked (``np.linalg.solve`` on k x k stacks,
``matmul``), and only Pinocchio's kinematics, and its integration when a joint is not a plain
revolute or prismatic one (a continuous joint), run target by target. The arithmetic per target is
the same, so the results are those of ``solve`` (``tests/test_compensation.py`` compares them).
:func:`compensate` solves independent targets that way, :data:`BATCH` at a time; a trajectory is
solved target by target, each seed being the previous solution.

Build, then solve::

    ik = PointIK.for_calibration(calibration, joint_names)   # inspect ik.error / ik.jacobian
    q, converged, residual, iterations, at_limit = ik.solve_many(targets, seeds)
    result = compensate(calibration, targets, q_seed=q_nominal, joint_names=names)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .errormodel import KinematicEvaluator
from .exceptions import DataError
from .export import Calibration
from .measurements import read_npz
from .output import npz_mark, write_file
from .parametrisation import parse_components
from .progress import progress
from .robot import Robot

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Smallest default tolerance on the remaining distance [m] (noise-free calibrations).
TOLERANCE = 1e-10


def default_tolerance(calibration: Calibration) -> float:
    """The default tolerance on the remaining distance [m]: the calibration's own noise estimate
    (a miss below the instrument's 1-sigma noise cannot be told from a hit), at least
    :data:`TOLERANCE`."""
    noise = calibration.result.noise_estimate
    return float(max(noise, TOLERANCE)) if np.isfinite(noise) else TOLERANCE
#: Default maximum number of accepted IK iterations per target.
MAX_ITERATIONS = 100
#: Damping [m^2]: initial, smallest and largest (beyond it the target is declared stuck).
LAMBDA_INIT = 1e-6
LAMBDA_MIN = 1e-14
LAMBDA_MAX = 1e4
#: Largest joint change of one iteration [rad or m] (keeps the solution on the seed's branch).
MAX_STEP = 0.3
#: Stop when an accepted step gains less than this [m] (stationary: unreachable target).
MIN_GAIN = 1e-15
#: Velocity weight of held joints (the campaign never moved them): used only where needed.
HOLD_WEIGHT = 1e-3
#: Random restarts for a target without a seed that the mid-range seed does not reach.
RESTARTS = 8
#: A joint closer than this to a limit [rad or m] is reported as at the limit.
LIMIT_EPS = 1e-9
#: Targets per :meth:`PointIK.solve_many` call in :func:`compensate` (one progress step each).
BATCH = 2000
#: Pinocchio joint types whose integration is q + v (nq = nv = 1).
_VECTOR_SPACE_JOINTS = frozenset({
    "JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
    "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned",
})


class PointIK:
    """Closed-loop IK of a point frame of a Pinocchio model, targets in the instrument frame.

    Owns a private ``data`` of ``model``; ``model`` is not modified.

    Args:
        model: Pinocchio model (e.g. the calibrated robot's).
        frame_id: the frame whose origin is placed (the measured point).
        instrument_T_base: instrument <- robot base transform.
        joint_names: columns of the user's joint values. Every joint moving the frame must be named;
            named joints that do not move it are passed through unchanged.
        components: instrument axes of the target to reach, e.g. ``"xy"`` after a planar
            calibration (the calibrated model does not know the others); default all three.
        hold: joints kept near their seed value (e.g. one the calibration campaign never moved,
            whose motion axis is therefore not calibrated): weighted by ``HOLD_WEIGHT`` in the
            damped least squares, they move only for what the other joints cannot reach.
        mimics: URDF ``<mimic>`` couplings (:attr:`calib.Robot.mimics`): a mimic joint is not a
            variable of the IK; it follows ``multiplier * q_primary + offset`` and its Jacobian
            column is added, times the multiplier, to its primary's.

    Raises:
        DataError: a joint that moves the frame is not named, or a name is unknown or repeated.
    """

    def __init__(
        self,
        model: pin.Model,
        frame_id: int,
        instrument_T_base: pin.SE3,
        joint_names: list[str] | tuple[str, ...],
        components: str = "xyz",
        hold: list[str] | tuple[str, ...] = (),
        mimics: dict[str, tuple[str, float, float]] | None = None,
    ) -> None:
        self.model = model
        #: instrument axes the target fixes (the others are left free: minimum-norm joint motion)
        self.mask = parse_components(components)
        self._R_mask = pin.SE3(instrument_T_base).rotation[self.mask]
        self.data = model.createData()
        self.frame_id = int(frame_id)
        self.instrument_T_base = pin.SE3(instrument_T_base)
        self.base_T_instrument = self.instrument_T_base.inverse()
        names = [str(n) for n in joint_names]
        valid = [model.names[j] for j in range(1, model.njoints)]
        bad = [n for n in names if n not in valid]
        dup = sorted({n for n in names if names.count(n) > 1})
        if bad or dup:
            which = bad or dup
            raise DataError(
                f"{'unknown' if bad else 'repeated'} joint name(s) {', '.join(map(repr, which))}; "
                f"valid joint names: {', '.join(valid)}"
            )
        self.joint_names = tuple(names)
        mimics = dict(mimics or {})
        support = list(model.supports[model.frames[self.frame_id].parentJoint])[1:]
        coupled = [j for j in support if model.names[j] in mimics]
        missing = [model.names[j] for j in support if model.names[j] not in names and j not in coupled]
        if missing:
            raise DataError(f"joint values must include every joint moving the tool; missing: {', '.join(missing)}")
        moving = [j for j in support if j not in coupled]
        for j in coupled:  # a named primary moves the tool through its mimic
            pj = model.getJointId(mimics[model.names[j]][0])
            if pj not in moving and model.names[pj] in names:
                moving.append(pj)
        # moving columns: (column in joint_names, q index, v index, nq)
        self._cols = [(names.index(model.names[j]), model.idx_qs[j], model.idx_vs[j], model.nqs[j]) for j in moving]
        moving_names = [model.names[j] for j in moving]
        # mimic joints: (q index, v index, column of the primary in _cols or None, multiplier, offset)
        self._mimic = []
        for j in [j for j in range(1, model.njoints) if model.names[j] in mimics]:
            primary, mult, off = mimics[model.names[j]]
            k = moving_names.index(primary) if primary in moving_names else None
            self._mimic.append((model.idx_qs[j], model.idx_vs[j], k, mult, off))
        self._other = [(c, model.idx_qs[model.getJointId(n)], model.nqs[model.getJointId(n)])
                       for c, n in enumerate(names) if model.getJointId(n) not in moving and n not in mimics]
        self._named_mimics = [(c, model.idx_qs[model.getJointId(n)]) for c, n in enumerate(names) if n in mimics]
        self._vcols = np.array([iv for _, _, iv, _ in self._cols], int)
        lo, hi = [], []
        for _, iq, _, nq in self._cols:
            a, b = -np.inf, np.inf
            if nq == 1:
                a, b = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
            if not (np.isfinite(a) and np.isfinite(b) and a < b):
                a, b = -np.inf, np.inf
            lo.append(a)
            hi.append(b)
        #: limits of the moving joints [rad or m], -inf/inf for unbounded ones
        self.lower, self.upper = np.array(lo), np.array(hi)
        self._qidx = np.array([iq for _, iq, _, _ in self._cols], int)
        self._bounded = np.array([nq == 1 for _, _, _, nq in self._cols]) & np.isfinite(self.lower)
        unknown = [h for h in hold if h not in names]
        if unknown:
            raise DataError(f"held joint(s) {', '.join(map(repr, unknown))} not among the joint names")
        self._held = np.array([model.names[j] in set(hold) for j in moving], bool)
        self._hold_weight = 0.0
        # every joint of the model integrates as q + v (one coordinate, a vector space): the batch
        # solve steps in numpy instead of calling pin.integrate per target
        self._vector_space = all(model.joints[j].shortname() in _VECTOR_SPACE_JOINTS for j in range(1, model.njoints))
        self._cq = np.array([c for c, _, _, _ in self._cols], int)  # columns of the moving joints

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def for_calibration(cls, calibration: Calibration, joint_names=None, components: str = "xyz",
                        hold=()) -> PointIK:
        """IK of the calibrated model's measured point (``calibrated.urdf`` + ``instrument_T_base``)."""
        robot = calibration.robot
        return cls(robot.model, robot.tool_frame_id, calibration.instrument_T_base,
                   joint_names or _ik_names(robot), components, hold, robot.mimics)

    @classmethod
    def for_nominal(cls, calibration: Calibration, nominal: Robot, joint_names=None,
                    components: str = "xyz", hold=()) -> PointIK:
        """IK of the *nominal* model's measured point: the nominal robot with the calibration's
        tool point (in the tool link frame) and ``instrument_T_base``, without joint errors.

        Raises:
            DataError: the nominal robot's chain differs from the calibrated one.
        """
        ev = nominal_evaluator(calibration, nominal)
        return cls(ev.model, ev.frame_id, ev.instrument_T_base, joint_names or _ik_names(nominal), components,
                   hold, nominal.mimics)

    # -- joint values <-> Pinocchio configurations ----------------------------------------------
    def configuration(self, values: np.ndarray) -> np.ndarray:
        """Pinocchio configuration (nq) from one row of joint values (n) [rad or m]."""
        q = pin.neutral(self.model)
        for c, iq, _, nq in self._cols:
            q[iq : iq + nq] = values[c] if nq == 1 else (np.cos(values[c]), np.sin(values[c]))
        for c, iq, nq in self._other:
            q[iq : iq + nq] = values[c] if nq == 1 else (np.cos(values[c]), np.sin(values[c]))
        return self._couple(q)

    def _couple(self, q: np.ndarray) -> np.ndarray:
        """Set every mimic joint of configuration(s) q (nq, or M x nq) from its primary (in place)."""
        for iq, _, k, mult, off in self._mimic:
            q[..., iq] = mult * (q[..., self._cols[k][1]] if k is not None else 0.0) + off
        return q

    def _mimic_jacobian(self, J: np.ndarray) -> np.ndarray:
        """Columns of the moving joints of J (rows x nv), mimic columns folded into their primaries."""
        out = J[:, self._vcols].copy()
        for _, iv, k, mult, _ in self._mimic:
            if k is not None:
                out[:, k] += mult * J[:, iv]
        return out

    def values(self, q: np.ndarray, seed: np.ndarray) -> np.ndarray:
        """Joint values from a configuration; continuous angles on the turn nearest ``seed``."""
        out = np.array(seed, dtype=float, copy=True)
        for c, iq, _, nq in self._cols:
            if nq == 1:
                out[c] = q[iq]
            else:
                a = np.arctan2(q[iq + 1], q[iq])
                out[c] = seed[c] + (a - seed[c] + np.pi) % (2 * np.pi) - np.pi
        for c, iq in self._named_mimics:
            out[c] = q[iq]
        return out

    def _moving(self, values: np.ndarray) -> np.ndarray:
        return np.array([values[c] for c, _, _, _ in self._cols])

    # -- kinematics -----------------------------------------------------------------------------
    def position(self, q: np.ndarray) -> np.ndarray:
        """Measured point in the instrument frame at configuration q [m]."""
        pin.forwardKinematics(self.model, self.data, q)
        return self.instrument_T_base.act(pin.updateFramePlacement(self.model, self.data, self.frame_id).translation)

    def error_and_jacobian(self, q: np.ndarray, target_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """e = p_B(q) - target_B [m] along the instrument axes in ``components`` (k), and de/dv of
        the moving joints (k x n_moving); with all three axes, |e| is the distance."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, LWA).reshape(6, self.model.nv)
        e = self.data.oMf[self.frame_id].translation - target_base
        return self._R_mask @ e, self._R_mask @ self._mimic_jacobian(J[:3])

    def error(self, values: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Instrument-frame error p_I(q) - target [m] at joint values (n)."""
        return self.position(self.configuration(np.asarray(values, float))) - np.asarray(target, float)

    def jacobian(self, values: np.ndarray) -> np.ndarray:
        """d p_I / d (moving joint values), instrument axes (3 x n_moving)."""
        q = self.configuration(np.asarray(values, float))
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, LWA).reshape(6, self.model.nv)
        return self.instrument_T_base.rotation @ self._mimic_jacobian(J[:3])

    # -- solve ----------------------------------------------------------------------------------
    def _project(self, q: np.ndarray) -> np.ndarray:
        """Configuration(s) q (nq, or M x nq) clipped to the limits and coupled (in place)."""
        b = self._bounded
        idx = self._qidx[b]
        q[..., idx] = np.clip(q[..., idx], self.lower[b], self.upper[b])
        return self._couple(q)

    def _step(self, q: np.ndarray, e: np.ndarray, J: np.ndarray, lam: float) -> np.ndarray:
        """Weighted damped least-squares step (held joints weighted by ``HOLD_WEIGHT``: they move
        only where the others cannot do the job), joints pushing outward on their limit removed,
        capped."""
        w = np.where(self._held, self._hold_weight, 1.0)
        Jw = J * w
        x = q[self._qidx]
        for _ in range(J.shape[1] + 1):
            dq = -w * (Jw.T @ np.linalg.solve(Jw @ Jw.T + lam * np.eye(len(e)), e))
            low, high = x <= self.lower + LIMIT_EPS, x >= self.upper - LIMIT_EPS
            out = self._bounded & ((low & (dq < 0)) | (high & (dq > 0)))
            if not out.any():
                break
            Jw[:, out] = 0.0
            dq[out] = 0.0
        m = np.abs(dq).max()
        if m > MAX_STEP:
            dq *= MAX_STEP / m
        v = np.zeros(self.model.nv)
        v[self._vcols] = dq
        return v

    def solve(self, target: np.ndarray, seed: np.ndarray, tol: float = TOLERANCE,
              max_iter: int = MAX_ITERATIONS, accept: float | None = None) -> tuple[np.ndarray, bool, float, int, bool]:
        """Solve one target (instrument frame, [m]) from one row of seed joint values.

        Held joints stay exactly at the seed when the others reach the target; otherwise the
        solve goes on from there with them weighted by ``HOLD_WEIGHT``. The iterations go on
        until |e| <= ``tol``; the target counts as reached when |e| <= ``accept`` (default ``tol``).

        Returns:
            joint values (n), converged (|e| <= accept), remaining distance |e| [m], accepted
            iterations, whether a bounded joint sits on a limit.
        """
        accept = tol if accept is None else max(accept, tol)
        self._hold_weight = 0.0
        sol = self._solve(target, seed, tol, max_iter, accept)
        if sol[1] or not self._held.any():
            return sol
        self._hold_weight = HOLD_WEIGHT
        try:
            more = self._solve(target, sol[0], tol, max_iter, accept)
        finally:
            self._hold_weight = 0.0
        return more[0], more[1], more[2], sol[3] + more[3], more[4]

    def _solve(self, target: np.ndarray, seed: np.ndarray, tol: float, max_iter: int, accept: float):
        seed = np.asarray(seed, dtype=float)
        target_base = self.base_T_instrument.act(np.asarray(target, dtype=float))
        q = self._project(self.configuration(seed))
        e, J = self.error_and_jacobian(q, target_base)
        err = float(np.linalg.norm(e))
        lam, it = LAMBDA_INIT, 0
        while err > tol and it < max_iter:
            while True:
                qn = self._project(pin.integrate(self.model, q, self._step(q, e, J, lam)))
                en, Jn = self.error_and_jacobian(qn, target_base)
                errn = float(np.linalg.norm(en))
                if errn < err or lam >= LAMBDA_MAX:
                    break
                lam *= 10.0
            if not errn < err:
                break  # no descent direction within the limits: local minimum
            gain = err - errn
            q, e, J, err, it = qn, en, Jn, errn, it + 1
            lam = max(lam / 10.0, LAMBDA_MIN)
            if gain < MIN_GAIN:
                break
        x = q[self._qidx]
        at_limit = bool(np.any(self._bounded & ((x <= self.lower + LIMIT_EPS) | (x >= self.upper - LIMIT_EPS))))
        return self.values(q, seed), err <= accept, err, it, at_limit

    # -- batch solve ----------------------------------------------------------------------------
    def solve_many(self, targets: np.ndarray, seeds: np.ndarray, tol: float = TOLERANCE,
                   max_iter: int = MAX_ITERATIONS, accept: float | None = None):
        """:meth:`solve` for N targets at once: the same iterations on every target (the same
        arithmetic, so the same results), the damped least squares of all the targets still
        iterating stacked into batched numpy; only Pinocchio's calls (kinematics, and integration
        with a continuous joint) run target by target.

        Args:
            targets: N x 3 targets, instrument frame [m].
            seeds: N x n seed joint values, or one row (n) for every target.

        Returns:
            joint values (N x n), converged (N bool), remaining distance (N [m]), accepted
            iterations (N int), whether a bounded joint sits on a limit (N bool).

        Raises:
            DataError: targets or seeds of the wrong shape.
        """
        targets = np.asarray(targets, dtype=float)
        if targets.ndim != 2 or targets.shape[1] != 3:
            raise DataError(f"targets must be N x 3 positions [m], got shape {targets.shape}")
        seeds = np.asarray(seeds, dtype=float)
        shape = (targets.shape[0], len(self.joint_names))
        if seeds.shape not in (shape, shape[1:]):
            raise DataError(f"seeds must be {shape[0]} x {shape[1]} (or one row of {shape[1]}), "
                            f"got shape {seeds.shape}")
        seeds = np.array(np.broadcast_to(seeds, shape))
        accept = tol if accept is None else max(accept, tol)
        q, converged, err, it, at_limit = self._solve_many(targets, seeds, tol, max_iter, accept, 0.0)
        redo = np.flatnonzero(~converged)
        if redo.size and self._held.any():  # as solve: on from there with the held joints weighted
            more = self._solve_many(targets[redo], q[redo], tol, max_iter, accept, HOLD_WEIGHT)
            q[redo], converged[redo], err[redo], at_limit[redo] = more[0], more[1], more[2], more[4]
            it[redo] += more[3]
        return q, converged, err, it, at_limit

    def _solve_many(self, targets, seeds, tol, max_iter, accept, hold_weight):
        """:meth:`_solve` on every row, with the held joints' weight ``hold_weight``."""
        N, nq = len(targets), self.model.nq
        act = self.base_T_instrument.act
        tb = np.empty((N, 3))
        for i in range(N):
            tb[i] = act(targets[i])
        if self._vector_space:
            Q = np.tile(pin.neutral(self.model), (N, 1))
            Q[:, self._qidx] = seeds[:, self._cq]
            for c, iq, _ in self._other:
                Q[:, iq] = seeds[:, c]
            Q = self._project(Q)
        else:
            Q = np.empty((N, nq))
            for i in range(N):
                Q[i] = self._project(self.configuration(seeds[i]))
        E, J = self._kinematics_many(Q, tb)
        err = _norms(E)
        lam = np.full(N, LAMBDA_INIT)
        it = np.zeros(N, int)
        w = np.where(self._held, hold_weight, 1.0)
        active = np.flatnonzero((err > tol) & (it < max_iter))
        while active.size:  # one trial step of every active target: a new iteration or a retry
            dq = self._step_many(Q[active][:, self._qidx], E[active], J[active], lam[active], w)
            Qn = self._integrate_many(Q[active], dq)
            En, Jn = self._kinematics_many(Qn, tb[active])
            errn = _norms(En)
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
        x = Q[:, self._qidx]
        at_limit = np.any(self._bounded & ((x <= self.lower + LIMIT_EPS) | (x >= self.upper - LIMIT_EPS)), axis=1)
        if self._vector_space:
            values = seeds.copy()
            values[:, self._cq] = x
            for c, iq in self._named_mimics:
                values[:, c] = Q[:, iq]
        else:
            values = np.empty_like(seeds)
            for i in range(N):
                values[i] = self.values(Q[i], seeds[i])
        return values, err <= accept, err, it, at_limit

    def _kinematics_many(self, Q: np.ndarray, tb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`error_and_jacobian` of every row of Q (M x nq) for base-frame targets tb (M x 3):
        e (M x k) and J (M x k x n_moving)."""
        model, data, fid = self.model, self.data, self.frame_id
        M = len(Q)
        J6 = np.empty((M, 6, model.nv))
        rows = J6[:, :, 0] if model.nv == 1 else J6  # Pinocchio returns a 6-vector for nv = 1
        p = np.empty((M, 3))
        oMf = data.oMf
        jac = pin.computeFrameJacobian
        for i in range(M):
            rows[i] = jac(model, data, Q[i], fid, LWA)
            p[i] = oMf[fid].translation
        J = np.ascontiguousarray(J6[:, :3, self._vcols])
        for _, iv, k, mult, _ in self._mimic:
            if k is not None:
                J[:, :, k] += mult * J6[:, :3, iv]
        e = (self._R_mask @ (p - tb)[:, :, None])[:, :, 0]
        return e, self._R_mask @ J

    def _step_many(self, x: np.ndarray, e: np.ndarray, J: np.ndarray, lam: np.ndarray, w: np.ndarray) -> np.ndarray:
        """:meth:`_step` of M targets at once (moving joint values x, M x n; e, M x k; J, M x k x n;
        lam, M): the joint steps dq (M x n), capped."""
        M, k, n = J.shape
        Jw = J * w
        eye = np.eye(k)
        b = self._bounded
        low, high = (x <= self.lower + LIMIT_EPS) & b, (x >= self.upper - LIMIT_EPS) & b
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

    def _integrate_many(self, Q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """pin.integrate of every row of Q by its moving joints' step dq, projected on the limits
        (in place)."""
        if self._vector_space:
            Q[:, self._qidx] += dq
        else:
            v = np.zeros(self.model.nv)
            for i in range(len(Q)):
                v[self._vcols] = dq[i]
                Q[i] = pin.integrate(self.model, Q[i], v)
        return self._project(Q)

    def solve_with_restarts(self, target: np.ndarray, seed: np.ndarray, tol: float = TOLERANCE,
                            max_iter: int = MAX_ITERATIONS, restarts: int = RESTARTS, rng_seed: int = 0,
                            accept: float | None = None):
        """:meth:`solve` from ``seed``, then, while not converged, from up to ``restarts`` random
        seeds within the limits (seeded by ``rng_seed``); the best attempt is returned. For targets
        without a seed only: a restart may land on any branch."""
        return self._restart(target, seed, self.solve(target, seed, tol, max_iter, accept), tol, max_iter,
                             restarts, rng_seed, accept)

    def _restart(self, target, seed, best, tol, max_iter, restarts, rng_seed, accept):
        """The restarts of :meth:`solve_with_restarts` after its first attempt ``best`` from ``seed``."""
        rng = np.random.default_rng(rng_seed)
        for _ in range(restarts):
            if best[1]:
                break
            s = np.array(seed, dtype=float, copy=True)
            b = self._bounded
            span = self.upper[b] - self.lower[b]
            x = self._moving(s)
            x[b] = rng.uniform(self.lower[b] + 0.05 * span, self.upper[b] - 0.05 * span)
            x[~b] = rng.uniform(-np.pi, np.pi, int((~b).sum()))
            for k, (c, _, _, _) in enumerate(self._cols):
                s[c] = x[k]
            attempt = self.solve(target, s, tol, max_iter, accept)
            if attempt[2] < best[2]:
                best = attempt
        return best

    def mid_range(self) -> np.ndarray:
        """Joint values (n) at the middle of the limits (0 for unbounded and passed-through joints)."""
        out = np.zeros(len(self.joint_names))
        for k, (c, _, _, _) in enumerate(self._cols):
            if self._bounded[k]:
                out[c] = 0.5 * (self.lower[k] + self.upper[k])
        return out


def _norms(e: np.ndarray) -> np.ndarray:
    """|e| of every row (M x k), computed as ``np.linalg.norm`` of one row is (sqrt of a dot
    product), so that the batch solve's decisions are those of the one-target solve."""
    return np.sqrt((e[:, None, :] @ e[:, :, None])[:, 0, 0])


def _ik_names(robot: Robot) -> list[str]:
    """Default joint columns of the IK: the chain without its mimic joints (they follow)."""
    return [n for n in robot.chain_names if n not in robot.mimics]


def nominal_evaluator(calibration: Calibration, nominal: Robot) -> KinematicEvaluator:
    """The nominal model's measured point: no joint errors, the calibration's tool point and
    ``instrument_T_base``.

    Raises:
        DataError: the nominal robot's chain differs from the calibrated one.
    """
    if nominal.chain_names != calibration.robot.chain_names:
        raise DataError(
            f"the nominal robot's chain ({', '.join(nominal.chain_names)}) differs from the calibrated "
            f"one ({', '.join(calibration.robot.chain_names)}); wrong URDF or tool?"
        )
    ev = KinematicEvaluator(nominal)
    x = np.zeros(ev.layout.size)
    x[ev.layout.tool_slice()] = calibration.result.tool_offset()
    ev.set_parameters(x, calibration.instrument_T_base)
    return ev


def nominal_targets(calibration: Calibration, nominal: Robot, joint_names, q: np.ndarray) -> np.ndarray:
    """Where the nominal model puts the measured point at joint values q: N x 3, instrument frame [m].

    These are the targets of the industrial form: the corrected commands make the real robot trace
    the Cartesian path the nominal model predicts for a nominal joint trajectory.
    """
    q = _joint_values(q, joint_names, None)
    ev = nominal_evaluator(calibration, nominal)
    return ev.positions(nominal.configurations(list(joint_names), q))


@dataclass(frozen=True, eq=False)
class CompensationResult:
    """Corrected joint commands, one row per target (arrays are read-only).

    Attributes:
        q: N x n corrected joint values [rad or m], columns ``joint_names``; within the limits.
        joint_names: URDF joint names of the columns.
        target: N x 3 targets of the measured point, instrument frame [m].
        converged: N bool, the calibrated model reaches the target within ``tolerance``.
        residual: N, distance (over the compensated instrument axes) the calibrated model predicts
            between the point at ``q`` and the target [m] (what is left; > tolerance when not
            converged).
        iterations: N accepted IK iterations.
        at_limit: N bool, a joint sits on one of its limits at ``q``.
        seed: N x n joint values the IK started from (the first attempt, for targets solved with
            random restarts).
        tolerance: the convergence tolerance [m].
        tolerance_source: how it was chosen (e.g. ``"the calibration's noise estimate"``).
    """

    q: np.ndarray
    joint_names: tuple[str, ...]
    target: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    at_limit: np.ndarray
    seed: np.ndarray
    tolerance: float
    tolerance_source: str = "given"

    def __post_init__(self) -> None:
        for name in ("q", "target", "converged", "residual", "iterations", "at_limit", "seed"):
            getattr(self, name).setflags(write=False)

    def __len__(self) -> int:
        return self.q.shape[0]

    @property
    def all_converged(self) -> bool:
        return bool(self.converged.all())

    @property
    def failed(self) -> np.ndarray:
        """Indices of the targets not reached."""
        return np.flatnonzero(~self.converged)

    def report(self, limit: int = 20) -> str:
        """One summary line, then one line per target not reached (at most ``limit``)."""
        from .summary import length

        n, f = len(self), len(self.failed)
        ok = self.residual[self.converged]
        tol = f"tolerance {length(self.tolerance, 3)}, {self.tolerance_source}"
        done = f"{n - f} converged (max residual {length(ok.max(), 3)})" if len(ok) else "none converged"
        miss = f", {f} not reached (largest miss {length(self.residual[self.failed].max(), 3)})" if f else \
            ", all reached"
        lines = [f"compensated {n} targets ({tol}): {done}{miss}"]
        for i in self.failed[:limit]:
            why = ", a joint at its limit" if self.at_limit[i] else ""
            lines.append(f"  target {i}: not reached, {self.residual[i]:.6g} m left{why}")
        if f > limit:
            lines.append(f"  ... and {f - limit} more")
        return "\n".join(lines)

    def save(self, path: str | Path, force: bool = False) -> Path:
        """Write ``commands.npz`` (no pickled arrays), atomically.

        Raises:
            OutputExistsError: ``path`` exists and ``force`` is False.
        """
        arrays = {
            "q": self.q,
            "joint_names": np.array(self.joint_names, dtype=str),
            "converged": self.converged,
            "residual": self.residual,
            "iterations": self.iterations,
            "at_limit": self.at_limit,
            "position": self.target,
            "tolerance": np.array(self.tolerance),
        }

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays, **npz_mark(arrays))

        return write_file(path, write, force=force)


def load_joint_targets(path: str | Path, require_q: bool = False):
    """Read a targets or nominal-trajectory ``.npz`` (``allow_pickle=False``), or a ``.csv`` with the
    same content as columns (:func:`calib.csvdata.load_table`: ``x, y, z`` and the joints by name).

    Keys: ``position`` (N x 3 [m], instrument frame; required unless ``require_q``), ``q`` (N x n
    [rad or m]) with ``joint_names`` (n strings); ``q`` is required with ``require_q``.

    Returns:
        (q or None, joint_names or None, position or None).

    Raises:
        InputFileError: missing, unreadable, not an npz, or holding pickled/object arrays.
        DataError: keys missing or arrays of the wrong type or shape.
    """
    path = Path(path)
    if path.suffix.lower() == ".csv":  # the same keys, from a CSV's columns
        from .csvdata import load_table
        from .inputs import MAX_DATA_BYTES, regular_file

        arrays = load_table(regular_file(path, MAX_DATA_BYTES))
    else:
        arrays = read_npz(path)
    has = ", ".join(sorted(arrays)) or "nothing"
    required = ("q", "joint_names") if require_q else ("position",)
    for key in required:
        if key not in arrays:
            raise DataError(f"{path}: missing array {key!r} (has: {has})")
    if ("q" in arrays) != ("joint_names" in arrays):
        raise DataError(f"{path}: 'q' and 'joint_names' go together (has: {has})")
    for key in ("q", "position"):
        if key in arrays and arrays[key].dtype.kind not in "fiu":
            raise DataError(f"{path}: {key} must be numeric, got dtype {arrays[key].dtype}")
    names = None
    if "joint_names" in arrays:
        a = arrays["joint_names"]
        if a.dtype.kind not in "US" or a.ndim != 1:
            raise DataError(f"{path}: joint_names must be a 1-D array of strings")
        names = tuple(str(n) for n in a)
    try:
        q = _joint_values(arrays["q"], names, None) if "q" in arrays else None
        pos = arrays.get("position")
        if pos is not None:
            pos = np.asarray(pos, dtype=float)
            if pos.ndim != 2 or pos.shape[1] != 3:
                raise DataError(f"position must be N x 3 (one row per row of q), got shape {pos.shape}")
            if q is not None and pos.shape[0] != q.shape[0]:
                raise DataError(f"q has {q.shape[0]} rows but position {pos.shape[0]}: give one row of q (the "
                                "seed) per target")
    except DataError as e:
        raise DataError(f"{path}: {e}") from e
    return q, names, pos


def _joint_values(q, joint_names, n_rows: int | None) -> np.ndarray:
    q = np.array(q, dtype=float)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2:
        raise DataError(f"joint values must be N x n, got shape {q.shape}")
    if joint_names is not None and q.shape[1] != len(joint_names):
        raise DataError(f"joint values have {q.shape[1]} columns but joint_names has {len(joint_names)} names")
    if n_rows is not None and q.shape[0] != n_rows:
        raise DataError(f"joint values have {q.shape[0]} rows but there are {n_rows} targets")
    if not np.all(np.isfinite(q)):
        row = int(np.argwhere(~np.isfinite(q))[0][0])
        raise DataError(f"joint values contain NaN or inf (row {row + 1}, index {row})")
    return q


def compensate(
    calibration: Calibration,
    targets: np.ndarray,
    q_seed: np.ndarray | None = None,
    joint_names: list[str] | tuple[str, ...] | None = None,
    *,
    nominal: Robot | None = None,
    trajectory: bool = False,
    tol: float | None = None,
    max_iter: int = MAX_ITERATIONS,
    components: str | None = None,
    hold: list[str] | tuple[str, ...] | None = None,
    session: str | int | None = None,
) -> CompensationResult:
    """Corrected joint commands that put the calibrated model's measured point on the targets.

    Args:
        calibration: from :func:`calib.load_calibration`.
        targets: N x 3 targets of the measured point in the instrument frame [m].
        q_seed: N x n seed joint values [rad or m], normally the nominal solution the planner
            already has; the IK stays on its branch. Default: the nominal model's IK solution when
            ``nominal`` is given (itself started at mid-range), else the mid-range configuration.
        joint_names: columns of ``q_seed`` and of the result (default: the calibrated chain).
        nominal: the nominal robot, used only to seed when ``q_seed`` is None.
        trajectory: the targets are an ordered path: target i is seeded from solution i-1 plus the
            seed increment ``q_seed[i] - q_seed[i-1]`` (plain solution i-1 without ``q_seed``).
        tol: convergence tolerance on the distance [m]; default :func:`default_tolerance`, the
            calibration's noise estimate (at least :data:`TOLERANCE`).
        max_iter: maximum accepted iterations per target.
        components: instrument axes to reach (default: those the calibration measured, its
            ``result.components``); the others are left free, the joints moving least.
        hold: joints kept near their seed value, moved only where the others cannot reach the
            target. Default: the chain joints that the calibration campaign never moved
            (``result.joint_ranges``): their motion is not calibrated.
        session: for a calibration from several sessions, the session whose instrument frame the
            targets are in (default: the first session's, the frame of ``result.instrument_T_base``).

    Returns:
        A :class:`CompensationResult`; unreachable targets are in it with ``converged = False``.

    Raises:
        DataError: targets or seeds malformed, joint names not matching the robot, or a session
            with its own tool (each session's point differs: not supported).
        UnknownSessionError: ``session`` is not one of the calibration's.
    """
    if session is not None:
        targets = session_to_first(calibration, targets, session)
    source = "given"
    if tol is None:
        tol = default_tolerance(calibration)
        source = ("the calibration's noise estimate" if tol > TOLERANCE else "the default for a noise-free "
                  "calibration") + "; --tol to change"
    if not (np.isfinite(tol) and tol > 0):
        raise DataError(f"tolerance must be a positive number of metres, got {tol}")
    accept, tol = tol, min(tol, TOLERANCE)  # iterate to TOLERANCE, count as reached within the tolerance
    if max_iter < 1:
        raise DataError(f"max_iter must be positive, got {max_iter}")
    targets = np.array(targets, dtype=float)
    if targets.ndim == 1:
        targets = targets[None, :]
    if targets.ndim != 2 or targets.shape[1] != 3 or targets.shape[0] == 0:
        raise DataError(f"targets must be N x 3 positions [m] with N >= 1, got shape {targets.shape}")
    if not np.all(np.isfinite(targets)):
        row = int(np.argwhere(~np.isfinite(targets))[0][0])
        raise DataError(f"targets contain NaN or inf (target {row + 1}, index {row})")
    n = targets.shape[0]
    names = tuple(joint_names) if joint_names is not None else tuple(_ik_names(calibration.robot))
    components = components or calibration.result.components
    if hold is None:
        ranges = calibration.result.joint_ranges
        hold = [n for n in names if n in ranges and ranges[n][1] - ranges[n][0] <= 1e-12]
    hold = tuple(hold)
    ik = PointIK.for_calibration(calibration, names, components, hold)

    given = q_seed is not None
    if given:
        seeds = _joint_values(q_seed, names, n)
    elif nominal is not None:
        nominal_ik = PointIK.for_nominal(calibration, nominal, names, components, hold)
        prev = nominal_ik.mid_range()
        if trajectory:
            seeds = np.empty((n, len(names)))
            for i, p in progress(enumerate(targets), total=n, label="nominal seeds"):
                if i > 0:
                    seeds[i] = nominal_ik.solve(p, seeds[i - 1], tol, max_iter, accept)[0]
                else:
                    seeds[i] = nominal_ik.solve_with_restarts(p, prev, tol, max_iter, rng_seed=i, accept=accept)[0]
        else:
            seeds = _solve_batches(nominal_ik, targets, np.tile(prev, (n, 1)), tol, max_iter, accept,
                                   restarts=True, label="nominal seeds")[0]
        given = True  # a seed per target, as if the planner had given it
    else:
        seeds = np.tile(ik.mid_range(), (n, 1))

    if not trajectory:  # independent targets: solved in batches
        q, converged, residual, iterations, at_limit = _solve_batches(
            ik, targets, seeds, tol, max_iter, accept, restarts=not given, label="compensating targets")
        return CompensationResult(
            q=q, joint_names=names, target=targets, converged=converged, residual=residual,
            iterations=iterations, at_limit=at_limit, seed=seeds, tolerance=float(accept), tolerance_source=source,
        )

    # a trajectory: each target seeded from the previous solution
    q = np.empty((n, len(names)))
    converged = np.zeros(n, bool)
    residual = np.empty(n)
    iterations = np.zeros(n, int)
    at_limit = np.zeros(n, bool)
    used = np.empty_like(q)
    last_ok: int | None = None
    for i, p in progress(enumerate(targets), total=n, label="compensating targets"):
        seed = seeds[i]
        if trajectory and last_ok is not None:
            seed = q[last_ok] + (seeds[i] - seeds[last_ok]) if given else q[last_ok]
        used[i] = seed
        if given or (trajectory and last_ok is not None):
            sol = ik.solve(p, seed, tol, max_iter, accept)
        else:  # no seed at all: mid-range, then random restarts
            sol = ik.solve_with_restarts(p, seed, tol, max_iter, rng_seed=i, accept=accept)
        q[i], converged[i], residual[i], iterations[i], at_limit[i] = sol
        if converged[i]:
            last_ok = i
    return CompensationResult(
        q=q, joint_names=names, target=targets, converged=converged, residual=residual,
        iterations=iterations, at_limit=at_limit, seed=used, tolerance=float(accept), tolerance_source=source,
    )


def session_to_first(calibration: Calibration, targets: np.ndarray, session: str | int) -> np.ndarray:
    """Targets (N x 3) [m] in ``session``'s instrument frame, expressed in the first session's (the
    frame the calibrated model predicts in): ``T_first_base * T_session_base^-1 * p``.

    Raises:
        UnknownSessionError: no such session.
        DataError: the session has its own tool (its measured point is not the URDF's).
    """
    r = calibration.result
    entry = r.session(session)
    if r.tool_per_session and entry is not r.sessions[0]:
        raise DataError(f"session {session!s} has its own tool offset: compensating its targets is not supported; "
                        f"give targets in session {r.sessions[0]['name']}'s frame (the URDF's tool)")
    T = r.instrument_T_base_se3() * r.instrument_T_base_se3(session).inverse()
    p = np.atleast_2d(np.asarray(targets, dtype=float))
    if p.ndim != 2 or p.shape[1] != 3:
        raise DataError(f"targets must be N x 3 positions [m], got shape {p.shape}")
    return p @ T.rotation.T + T.translation


def _solve_batches(ik: PointIK, targets: np.ndarray, seeds: np.ndarray, tol: float, max_iter: int,
                   accept: float, restarts: bool, label: str):
    """:meth:`PointIK.solve_many` of every target from its seed, :data:`BATCH` targets at a time
    (a progress step each); with ``restarts``, a target not reached goes on as in
    :meth:`PointIK.solve_with_restarts` with ``rng_seed`` its index, so the results are those of
    that call on every target.

    Returns:
        (q, converged, residual, iterations, at_limit), N rows each.
    """
    n = len(targets)
    q = np.empty_like(seeds)
    converged, residual = np.zeros(n, bool), np.empty(n)
    iterations, at_limit = np.zeros(n, int), np.zeros(n, bool)
    batches = range(0, n, BATCH)
    if len(batches) > 1:
        label = f"{label}, batches of {BATCH}"  # what the progress counts
    for start in progress(batches, label=label):
        b = slice(start, start + BATCH)
        q[b], converged[b], residual[b], iterations[b], at_limit[b] = ik.solve_many(
            targets[b], seeds[b], tol, max_iter, accept)
        if not restarts:
            continue
        for i in start + np.flatnonzero(~converged[b]):
            first = (q[i].copy(), converged[i], residual[i], iterations[i], at_limit[i])
            sol = ik._restart(targets[i], seeds[i], first, tol, max_iter, RESTARTS, int(i), accept)
            q[i], converged[i], residual[i], iterations[i], at_limit[i] = sol
    return q, converged, residual, iterations, at_limit
