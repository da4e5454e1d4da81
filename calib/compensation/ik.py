"""Closed-loop IK of a point on a Pinocchio model: what compensation solves (:mod:`calib.compensation`).

For a target ``p*`` of the measured point in the instrument frame, find joint values ``q`` within
the joint limits at which the model puts the point there (docs/compensation.md, "Method"):

    e(q) = p_B(q) - base_T_instrument * p*         (robot base frame, [m]; |e| is the distance)
    J(q) = J_frame(q)[0:3]                           (LOCAL_WORLD_ALIGNED: base axes, [m/rad], [m/m])
    v    = -J^T (J J^T + lambda I)^-1 e              (damped least squares)
    q   <- project_limits(pin.integrate(model, q, v))

``lambda`` [m^2] adapts Levenberg-Marquardt style: a step is accepted only if it reduces |e|
(lambda / 10), else lambda is multiplied by 10 and the step retried; no decrease up to
``LAMBDA_MAX`` means a local minimum within the limits (target unreachable from that seed).

Joint limits: bounded joints (revolute, prismatic) are clipped to their limits after every step,
and a joint sitting on a limit whose step points outward is removed from the step (its Jacobian
column zeroed), so the others keep working. A target that could only be reached outside the
limits therefore ends ``converged = False`` with its remaining distance; it is never returned as
solved. Continuous joints are unbounded; their angle is returned on the turn nearest the seed.

Branches: damped least-squares steps are minimum-norm and capped at ``MAX_STEP`` per iteration, so
the solution is the one nearest the seed: seeding from the nominal solution keeps its branch
(elbow up/down, left/right arm).

One solver for one target and for many (:mod:`calib.compensation.ikbatch`): every target keeps its own lambda,
iteration count, limit handling and held-joint stage; the damped least squares of all the targets
still iterating are stacked (``np.linalg.solve`` on k x k stacks, ``matmul``), and only Pinocchio's
kinematics, and its integration when a joint is not a plain revolute or prismatic one (a continuous
joint), run target by target. :meth:`PointIK.solve` is one row of :meth:`PointIK.solve_many`.

With joint-space terms (:mod:`calib.model.jointterms`), the model's joints are turned by the deflections
at the commanded configuration (``deflect``) before every kinematics pass: the commands found put
the loaded robot's point on the target.

Build, then solve::

    ik = PointIK.for_calibration(calibration, joint_names)   # inspect ik.error / ik.jacobian
    q, converged, residual, iterations, at_limit = ik.solve_many(targets, seeds)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..calibration import Calibration
from ..exceptions import DataError
from ..model.evaluator import KinematicEvaluator
from ..model.parametrisation import parse_components
from ..robot import Robot
from .ikbatch import solve_batch

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Smallest default tolerance on the remaining distance [m] (noise-free calibrations).
TOLERANCE = 1e-10


#: Default maximum number of accepted IK iterations per target.
MAX_ITERATIONS = 100
#: Velocity weight of held joints (the campaign never moved them): used only where needed.
HOLD_WEIGHT = 1e-3
#: Random restarts for a target without a seed that the mid-range seed does not reach.
RESTARTS = 8
#: Pinocchio joint types whose integration is q + v (nq = nv = 1).
_VECTOR_SPACE_JOINTS = frozenset({
    "JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
    "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned",
})



@dataclass(frozen=True)
class MovingJoints:
    """The joints a :class:`PointIK` moves and where their values sit: what its batched steps
    (:mod:`calib.compensation.ikbatch`) read of it."""

    #: per moving joint: (its column among the joint values, q index, v index, nq)
    slots: tuple
    #: the moving joints' columns among the joint values, their q and v indices
    columns: np.ndarray
    q_index: np.ndarray
    v_index: np.ndarray
    #: which moving joints have finite limits (one coordinate), which are held near their seed
    bounded: np.ndarray
    held: np.ndarray
    #: named joints that do not move the frame: (column, q index, nq)
    others: tuple
    #: mimic joints: (q index, v index, their primary's position among the moving joints or None,
    #: multiplier, offset)
    mimics: tuple
    #: mimic joints the joint values name: (column, q index)
    named_mimics: tuple
    #: every joint of the model integrates as q + v
    vector_space: bool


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
        deflect: configurations (M x nq) -> the configurations the real robot has when commanded
            to them (joint-space terms: :class:`calib.model.jointterms.Deflector`); default: the same.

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
        deflect: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.model = model
        #: commanded configurations -> those the robot reaches (joint-space terms), or None
        self.deflect = deflect
        #: instrument axes the target fixes (the others are left free: minimum-norm joint motion)
        self.mask = parse_components(components)
        #: the rows of the instrument's rotation that the target fixes (base -> measured axes)
        self.target_rows = pin.SE3(instrument_T_base).rotation[self.mask]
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
        #: the joints that move the point (:class:`MovingJoints`) and their limits [rad or m], -inf/inf
        #: for unbounded ones
        self.joints, self.lower, self.upper = moving_joints(model, self.frame_id, names, hold, dict(mimics or {}))

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def for_calibration(cls, calibration: Calibration, joint_names=None, components: str = "xyz",
                        hold=(), payload=None) -> PointIK:
        """IK of the calibrated model's measured point (``calibrated.urdf`` + ``instrument_T_base``);
        with joint-space terms, of the model's own geometry (:attr:`calib.Calibration.terms_robot`)
        turned by the deflections at the commanded configuration carrying ``payload`` (a mass [kg]
        or (mass, x, y, z) [m, tool link frame]; default none)."""
        robot = calibration.terms_robot
        r = calibration.result
        deflect = None
        if r.joint_terms:
            from ..model.jointterms import GRAVITY, Deflector

            deflect = Deflector(calibration.torque_model, r.joint_terms, payload, r.gravity or GRAVITY)
        return cls(robot.model, robot.tool_frame_id, calibration.terms_instrument_T_base,
                   joint_names or ik_names(robot), components, hold, robot.mimics, deflect)

    @classmethod
    def for_nominal(cls, calibration: Calibration, nominal: Robot, joint_names=None,
                    components: str = "xyz", hold=()) -> PointIK:
        """IK of the *nominal* model's measured point: the nominal robot with the calibration's
        tool point (in the tool link frame) and ``instrument_T_base``, without joint errors.

        Raises:
            DataError: the nominal robot's chain differs from the calibrated one.
        """
        ev = nominal_evaluator(calibration, nominal)
        return cls(ev.model, ev.frame_id, ev.instrument_T_base, joint_names or ik_names(nominal), components,
                   hold, nominal.mimics)

    # -- joint values <-> Pinocchio configurations ----------------------------------------------
    def configuration(self, values: np.ndarray) -> np.ndarray:
        """Pinocchio configuration (nq) from one row of joint values (n) [rad or m]."""
        q = pin.neutral(self.model)
        for c, iq, _, nq in self.joints.slots:
            q[iq : iq + nq] = values[c] if nq == 1 else (np.cos(values[c]), np.sin(values[c]))
        for c, iq, nq in self.joints.others:
            q[iq : iq + nq] = values[c] if nq == 1 else (np.cos(values[c]), np.sin(values[c]))
        return self._couple(q)

    def _couple(self, q: np.ndarray) -> np.ndarray:
        """Set every mimic joint of configuration(s) q (nq, or M x nq) from its primary (in place)."""
        for iq, _, k, mult, off in self.joints.mimics:
            q[..., iq] = mult * (q[..., self.joints.slots[k][1]] if k is not None else 0.0) + off
        return q

    def _mimic_jacobian(self, J: np.ndarray) -> np.ndarray:
        """Columns of the moving joints of J (rows x nv), mimic columns folded into their primaries."""
        out = J[:, self.joints.v_index].copy()
        for _, iv, k, mult, _ in self.joints.mimics:
            if k is not None:
                out[:, k] += mult * J[:, iv]
        return out

    def values(self, q: np.ndarray, seed: np.ndarray) -> np.ndarray:
        """Joint values from a configuration; continuous angles on the turn nearest ``seed``."""
        out = np.array(seed, dtype=float, copy=True)
        for c, iq, _, nq in self.joints.slots:
            if nq == 1:
                out[c] = q[iq]
            else:
                a = np.arctan2(q[iq + 1], q[iq])
                out[c] = seed[c] + (a - seed[c] + np.pi) % (2 * np.pi) - np.pi
        for c, iq in self.joints.named_mimics:
            out[c] = q[iq]
        return out

    def _moving(self, values: np.ndarray) -> np.ndarray:
        return np.array([values[c] for c, _, _, _ in self.joints.slots])

    # -- kinematics -----------------------------------------------------------------------------
    def position(self, q: np.ndarray) -> np.ndarray:
        """Measured point in the instrument frame at configuration q [m]."""
        q = q if self.deflect is None else self.deflect(q[None])[0]
        pin.forwardKinematics(self.model, self.data, q)
        return self.instrument_T_base.act(pin.updateFramePlacement(self.model, self.data, self.frame_id).translation)

    def error(self, values: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Instrument-frame error p_I(q) - target [m] at joint values (n)."""
        return self.position(self.configuration(np.asarray(values, float))) - np.asarray(target, float)

    def jacobian(self, values: np.ndarray) -> np.ndarray:
        """d p_I / d (moving joint values), instrument axes (3 x n_moving)."""
        q = self.configuration(np.asarray(values, float))
        q = q if self.deflect is None else self.deflect(q[None])[0]
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, LWA).reshape(6, self.model.nv)
        return self.instrument_T_base.rotation @ self._mimic_jacobian(J[:3])

    # -- solve ----------------------------------------------------------------------------------
    def project(self, q: np.ndarray) -> np.ndarray:
        """Configuration(s) q (nq, or M x nq) clipped to the limits and coupled (in place)."""
        b = self.joints.bounded
        idx = self.joints.q_index[b]
        q[..., idx] = np.clip(q[..., idx], self.lower[b], self.upper[b])
        return self._couple(q)

    def solve(self, target: np.ndarray, seed: np.ndarray, tol: float = TOLERANCE,
              max_iter: int = MAX_ITERATIONS, accept: float | None = None) -> tuple[np.ndarray, bool, float, int, bool]:
        """Solve one target (instrument frame, [m]) from one row of seed joint values: one row of
        :meth:`solve_many` (one damped step serves both).

        Held joints stay exactly at the seed when the others reach the target; otherwise the
        solve goes on from there with them weighted by ``HOLD_WEIGHT``. The iterations go on
        until |e| <= ``tol``; the target counts as reached when |e| <= ``accept`` (default ``tol``).

        Returns:
            joint values (n), converged (|e| <= accept), remaining distance |e| [m], accepted
            iterations, whether a bounded joint sits on a limit.
        """
        q, ok, err, it, lim = self.solve_many(np.asarray(target, float)[None], np.asarray(seed, float)[None], tol,
                                              max_iter, accept)
        return q[0], bool(ok[0]), float(err[0]), int(it[0]), bool(lim[0])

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
        q, converged, err, it, at_limit = solve_batch(self, targets, seeds, tol, max_iter, accept, 0.0)
        redo = np.flatnonzero(~converged)
        if redo.size and self.joints.held.any():  # as solve: on from there with the held joints weighted
            more = solve_batch(self, targets[redo], q[redo], tol, max_iter, accept, HOLD_WEIGHT)
            q[redo], converged[redo], err[redo], at_limit[redo] = more[0], more[1], more[2], more[4]
            it[redo] += more[3]
        return q, converged, err, it, at_limit

    def solve_with_restarts(self, target: np.ndarray, seed: np.ndarray, tol: float = TOLERANCE,
                            max_iter: int = MAX_ITERATIONS, restarts: int = RESTARTS, rng_seed: int = 0,
                            accept: float | None = None):
        """:meth:`solve` from ``seed``, then, while not converged, from up to ``restarts`` random
        seeds within the limits (seeded by ``rng_seed``); the best attempt is returned. For targets
        without a seed only: a restart may land on any branch."""
        return self.restart(target, seed, self.solve(target, seed, tol, max_iter, accept), tol, max_iter,
                             restarts, rng_seed, accept)

    def restart(self, target, seed, best, tol, max_iter, restarts, rng_seed, accept):
        """The restarts of :meth:`solve_with_restarts` after its first attempt ``best`` from ``seed``:
        every random seed drawn (in the order one after the other would draw them) and solved in one
        :meth:`solve_many`; the attempts are then taken in order, stopping at the first that
        converges, as if they had been tried one by one."""
        if best[1] or restarts <= 0:
            return best
        rng = np.random.default_rng(rng_seed)
        b = self.joints.bounded
        span = self.upper[b] - self.lower[b]
        seeds = np.tile(np.asarray(seed, dtype=float), (restarts, 1))
        for s in seeds:
            x = self._moving(s)
            x[b] = rng.uniform(self.lower[b] + 0.05 * span, self.upper[b] - 0.05 * span)
            x[~b] = rng.uniform(-np.pi, np.pi, int((~b).sum()))
            for k, (c, _, _, _) in enumerate(self.joints.slots):
                s[c] = x[k]
        q, ok, err, it, lim = self.solve_many(np.tile(np.asarray(target, float), (restarts, 1)), seeds, tol,
                                              max_iter, accept)
        for r in range(restarts):
            if best[1]:
                break
            if err[r] < best[2]:
                best = q[r], bool(ok[r]), float(err[r]), int(it[r]), bool(lim[r])
        return best

    def mid_range(self) -> np.ndarray:
        """Joint values (n) at the middle of the limits (0 for unbounded and passed-through joints)."""
        out = np.zeros(len(self.joint_names))
        for k, (c, _, _, _) in enumerate(self.joints.slots):
            if self.joints.bounded[k]:
                out[c] = 0.5 * (self.lower[k] + self.upper[k])
        return out


def moving_joints(model: pin.Model, frame_id: int, names: list[str], hold,
                  mimics: dict) -> tuple[MovingJoints, np.ndarray, np.ndarray]:
    """The joints that move ``frame_id`` and where their values sit among ``names`` (the joint
    values' columns), with their limits [rad or m] (-inf/inf for unbounded ones).

    Raises:
        DataError: a joint that moves the frame is not named, or a held joint is not among the names.
    """
    support = list(model.supports[model.frames[frame_id].parentJoint])[1:]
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
    slots = tuple((names.index(model.names[j]), model.idx_qs[j], model.idx_vs[j], model.nqs[j]) for j in moving)
    moving_names = [model.names[j] for j in moving]
    mimic = []
    for j in [j for j in range(1, model.njoints) if model.names[j] in mimics]:
        primary, mult, off = mimics[model.names[j]]
        k = moving_names.index(primary) if primary in moving_names else None
        mimic.append((model.idx_qs[j], model.idx_vs[j], k, mult, off))
    lo, hi = [], []
    for _, iq, _, nq in slots:
        a, b = -np.inf, np.inf
        if nq == 1:
            a, b = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
        if not (np.isfinite(a) and np.isfinite(b) and a < b):
            a, b = -np.inf, np.inf
        lo.append(a)
        hi.append(b)
    lower, upper = np.array(lo), np.array(hi)
    unknown = [h for h in hold if h not in names]
    if unknown:
        raise DataError(f"held joint(s) {', '.join(map(repr, unknown))} not among the joint names")
    joints = MovingJoints(
        slots=slots,
        columns=np.array([c for c, _, _, _ in slots], int),
        q_index=np.array([iq for _, iq, _, _ in slots], int),
        v_index=np.array([iv for _, _, iv, _ in slots], int),
        bounded=np.array([nq == 1 for _, _, _, nq in slots], bool) & np.isfinite(lower),
        held=np.array([model.names[j] in set(hold) for j in moving], bool),
        others=tuple((c, model.idx_qs[model.getJointId(n)], model.nqs[model.getJointId(n)])
                     for c, n in enumerate(names) if model.getJointId(n) not in moving and n not in mimics),
        mimics=tuple(mimic),
        named_mimics=tuple((c, model.idx_qs[model.getJointId(n)]) for c, n in enumerate(names) if n in mimics),
        # every joint of the model integrates as q + v (one coordinate, a vector space): the batch
        # solve steps in numpy instead of calling pin.integrate per target
        vector_space=all(model.joints[j].shortname() in _VECTOR_SPACE_JOINTS for j in range(1, model.njoints)),
    )
    return joints, lower, upper


def ik_names(robot) -> list[str]:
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
    ev.set_parameters(x, calibration.terms_instrument_T_base)  # the frame the compensation's model is in
    return ev
