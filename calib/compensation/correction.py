"""Compensation: corrected joint commands from the calibrated model, by closed-loop IK (:mod:`calib.compensation.ik`).

For targets ``p*`` of the measured point in the instrument frame, :func:`compensate` finds joint
values within the joint limits at which the *calibrated* model puts the point there: the
``measured_point`` link of ``calibrated.urdf`` with the identified ``instrument_T_base`` or, with
joint-space terms (:mod:`calib.model.jointterms`), the model's own geometry turned by the deflections at
the commanded configuration and the payload carried (:meth:`calib.compensation.ik.PointIK.for_calibration`).

Seeds: the nominal solution the planner already has keeps its branch (elbow up/down, left/right
arm); without one, the nominal model's IK, else mid-range with random restarts.

Independent targets are solved :data:`BATCH` at a time (:meth:`calib.compensation.ik.PointIK.solve_many`). A
trajectory (an ordered path) with a seed per target is solved the same way, every target from its
own seed (the planner's joints, which are continuous: so is the correction, and the robot keeps the
planner's posture instead of drifting along the redundant directions of a point target); a jump
between consecutive solutions larger than the seeds' (a branch change near a singularity) is
solved again target by target from the previous solution plus the seed increment, as is a
trajectory without seeds.

Build, then solve::

    ik = PointIK.for_calibration(calibration, joint_names)   # inspect ik.error / ik.jacobian
    result = compensate(calibration, targets, q_seed=q_nominal, joint_names=names)
"""

from __future__ import annotations

import numpy as np

from .._util.progress import progress
from ..calibration import Calibration
from ..exceptions import DataError
from ..robot import Robot
from .files import CompensationResult, _joint_values
from .ik import MAX_ITERATIONS, RESTARTS, TOLERANCE, PointIK, ik_names, nominal_evaluator

#: Targets per :meth:`calib.compensation.ik.PointIK.solve_many` call in :func:`compensate` (one progress step each).
BATCH = 2000
#: A trajectory solution jumping from the previous one by this much more than the seeds do [rad or
#: m] (any joint) is solved again from the previous solution (a branch change).
JUMP = 0.1


def default_tolerance(calibration: Calibration) -> float:
    """The default tolerance on the remaining distance [m]: the calibration's own noise estimate
    (a miss below the instrument's 1-sigma noise cannot be told from a hit; camera data, whose noise is
    in pixels: the predicted std of the measured frame's position [m]), at least :data:`TOLERANCE`."""
    r = calibration.result
    noise = r.prediction_std_rms if r.measurement == "corners" and r.prediction_std_rms else r.noise_estimate
    return float(max(noise, TOLERANCE)) if np.isfinite(noise) else TOLERANCE

def nominal_targets(calibration: Calibration, nominal: Robot, joint_names, q: np.ndarray) -> np.ndarray:
    """Where the nominal model puts the measured point at joint values q: N x 3, instrument frame [m].

    These are the targets of the industrial form: the corrected commands make the real robot trace
    the Cartesian path the nominal model predicts for a nominal joint trajectory.
    """
    q = _joint_values(q, joint_names, None)
    ev = nominal_evaluator(calibration, nominal)
    return ev.positions(nominal.configurations(list(joint_names), q))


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
    payload=None,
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
        trajectory: the targets are an ordered path (module docstring): with a seed per target,
            each from its own seed unless the solution jumps; without, target i from solution i-1.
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
        payload: a calibration with joint-space terms: the payload the robot carries, a mass [kg],
            (mass, x, y, z) [m, tool link frame] or N x 4 (one per target); default none.

    Returns:
        A :class:`CompensationResult`; unreachable targets are in it with ``converged = False``.

    Raises:
        DataError: targets, seeds or payload malformed, joint names not matching the robot, a
            session with its own tool (each session's point differs: not supported), or joint-space
            terms used so far beyond their campaign that their prediction is not determined
            (:meth:`calib.Calibration.extrapolation`; not as far: ``warnings`` of the result).
        UnknownSessionError: ``session`` is not one of the calibration's.
    """
    if session is not None:
        targets = session_to_first(calibration, targets, session)
    accept, tol, source = _tolerances(calibration, tol)
    if max_iter < 1:
        raise DataError(f"max_iter must be positive, got {max_iter}")
    targets = _checked_targets(targets)
    _check_target_scale(calibration, targets)
    n = targets.shape[0]
    names = tuple(joint_names) if joint_names is not None else tuple(ik_names(calibration.robot))
    components = components or calibration.result.components
    if hold is None:
        ranges = calibration.result.joint_ranges
        hold = [n for n in names if n in ranges and ranges[n][1] - ranges[n][0] <= 1e-12]
    hold = tuple(hold)
    loads, iks, which = _payload_iks(calibration, names, components, hold, payload, n)
    solve = _Solve(iks, which, tol, max_iter, accept)
    seeds, given = _seeds(calibration, iks[0], targets, q_seed, names, nominal, trajectory, components, hold, solve)
    if trajectory and not given:
        out = solve.path(targets, seeds, np.arange(n), given=False)
    else:
        out = solve.batches(targets, seeds, restarts=not given, label="compensating targets")
        if trajectory:
            out = solve.mend_jumps(targets, seeds, out)
    # the commands' joint values and payloads, against what the calibration's terms were fitted on
    notes = tuple(calibration.extrapolation(names, out[0], loads))
    return CompensationResult(q=out[0], joint_names=names, target=targets, converged=out[1], residual=out[2],
                              iterations=out[3], at_limit=out[4], seed=out[5], tolerance=float(accept),
                              tolerance_source=source, warnings=notes)


def _payload_iks(calibration: Calibration, names, components, hold, payload, n: int) -> tuple:
    """The payload per target (N x 4), one :class:`PointIK` per distinct payload, and each target's.

    Raises:
        DataError: a payload malformed, or one no robot carries.
    """
    from ..model.jointterms import check_payload

    loads = check_payload(payload, n, calibration.torque_model if calibration.result.joint_terms else None)
    distinct, which = np.unique(loads, axis=0, return_inverse=True)
    iks = [PointIK.for_calibration(calibration, names, components, hold, payload=p) for p in distinct]
    return loads, iks, np.ravel(which)


def _tolerances(calibration: Calibration, tol: float | None) -> tuple[float, float, str]:
    """(tolerance a target counts as reached within, tolerance iterated to, where the first came from).

    Raises:
        DataError: not a positive number of metres.
    """
    source = "given"
    if tol is None:
        tol = default_tolerance(calibration)
        source = ("the calibration's noise estimate" if tol > TOLERANCE else "the default for a noise-free "
                  "calibration") + "; --tol to change"
    if not (np.isfinite(tol) and tol > 0):
        raise DataError(f"tolerance must be a positive number of metres, got {tol}")
    return tol, min(tol, TOLERANCE), source  # iterate to TOLERANCE, count as reached within the tolerance


def _checked_targets(targets) -> np.ndarray:
    """Raises: DataError: not N x 3 finite positions, N >= 1."""
    targets = np.array(targets, dtype=float)
    if targets.ndim == 1:
        targets = targets[None, :]
    if targets.ndim != 2 or targets.shape[1] != 3 or targets.shape[0] == 0:
        raise DataError(f"targets must be N x 3 positions [m] with N >= 1, got shape {targets.shape}")
    if not np.all(np.isfinite(targets)):
        row = int(np.argwhere(~np.isfinite(targets))[0][0])
        raise DataError(f"targets contain NaN or inf (target {row + 1}, index {row})")
    return targets


def _check_target_scale(calibration: Calibration, targets: np.ndarray) -> None:
    """Refuse targets farther from the robot base than identify accepts measured points
    (:data:`calib.data.checks.MM_FACTOR` times the reach + :data:`calib.data.checks.MM_SLACK`):
    millimetres given for metres (no target there was "1569 m left").

    Raises:
        DataError: naming the farthest target and the likely unit.
    """
    from ..data.checks import MM_FACTOR, MM_SLACK

    base = calibration.instrument_T_base.translation
    far = np.linalg.norm(targets - base, axis=1)
    limit = MM_FACTOR * calibration.robot.reach + MM_SLACK
    if far.max() > limit:
        i = int(np.argmax(far))
        raise DataError(f"target {i} is {far[i]:.4g} m from the robot base, more than {MM_FACTOR:g} x its reach "
                        f"({calibration.robot.reach:.3g} m): the targets look like millimetres; give them in metres, "
                        "in the instrument frame")


def _seeds(calibration, ik, targets, q_seed, names, nominal, trajectory, components, hold, solve) -> tuple:
    """A seed per target and whether they are seeds of the branch (given, or the nominal model's
    solutions: then no random restart), else mid-range."""
    n = len(targets)
    if q_seed is not None:
        return _joint_values(q_seed, names, n), True
    if nominal is None:
        return np.tile(ik.mid_range(), (n, 1)), False
    nominal_ik = PointIK.for_nominal(calibration, nominal, names, components, hold)
    start = np.tile(nominal_ik.mid_range(), (n, 1))
    nominal_solve = _Solve([nominal_ik], np.zeros(n, int), solve.tol, solve.max_iter, solve.accept)
    if trajectory:
        return nominal_solve.path(targets, start, np.arange(n), given=False, label="nominal seeds")[0], True
    return nominal_solve.batches(targets, start, restarts=True, label="nominal seeds")[0], True


class _Solve:
    """The IK of targets that carry different payloads (one :class:`PointIK` each, ``which`` per
    target), with the compensation's tolerances."""

    def __init__(self, iks: list[PointIK], which: np.ndarray, tol: float, max_iter: int, accept: float) -> None:
        self.iks, self.which, self.tol, self.max_iter, self.accept = iks, which, tol, max_iter, accept

    def batches(self, targets, seeds, restarts: bool, label: str) -> tuple:
        """:func:`_solve_batches` of every payload's targets: (q, converged, residual, iterations,
        at_limit, seeds used)."""
        n = len(targets)
        out = (np.empty_like(seeds), np.zeros(n, bool), np.empty(n), np.zeros(n, int), np.zeros(n, bool))
        for k, ik in enumerate(self.iks):
            at = np.flatnonzero(self.which == k)
            sol = _solve_batches(ik, targets[at], seeds[at], self.tol, self.max_iter, self.accept, restarts, label,
                                 rng_offsets=at)
            for a, b in zip(out, sol, strict=True):
                a[at] = b
        return (*out, seeds.copy())

    def path(self, targets, seeds, rows: np.ndarray, given: bool, label: str = "compensating targets",
             out: tuple | None = None) -> tuple:
        """Targets ``rows`` of a path one by one, each from the previous converged solution (plus the
        seed increment when the seeds are ``given``); without a previous one, from its seed (with
        random restarts unless ``given``). ``out`` (the arrays of :meth:`batches`) is filled in."""
        n = len(targets)
        if out is None:
            out = (np.empty_like(seeds), np.zeros(n, bool), np.empty(n), np.zeros(n, int), np.zeros(n, bool),
                   np.empty_like(seeds))
        q, converged, used = out[0], out[1], out[5]
        last = None if rows[0] == 0 or not converged[rows[0] - 1] else rows[0] - 1
        for i in progress(rows, total=len(rows), label=label):
            ik = self.iks[self.which[i]]
            seed = seeds[i] if last is None else (q[last] + (seeds[i] - seeds[last]) if given else q[last])
            used[i] = seed
            if given or last is not None:
                sol = ik.solve(targets[i], seed, self.tol, self.max_iter, self.accept)
            else:  # no seed at all: mid-range, then random restarts
                sol = ik.solve_with_restarts(targets[i], seed, self.tol, self.max_iter, rng_seed=int(i),
                                             accept=self.accept)
            for a, v in zip(out[:5], sol, strict=True):
                a[i] = v
            if converged[i]:
                last = i
        return out

    def mend_jumps(self, targets, seeds, out: tuple) -> tuple:
        """A trajectory solved target by target from its own seed: from the first solution that
        jumps from the previous one by :data:`JUMP` more than the seeds do (a branch change), the
        rest of the path is solved from the previous solution instead (:meth:`path`)."""
        q = out[0]
        jump = np.abs(np.diff(q, axis=0)) - np.abs(np.diff(seeds, axis=0))
        bad = np.flatnonzero(np.any(jump > JUMP, axis=1) & out[1][1:] & out[1][:-1])
        if not len(bad):
            return out
        return self.path(targets, seeds, np.arange(bad[0] + 1, len(targets)), given=True, out=out)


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
    T = r.instrument_T_base_se3(terms=True) * r.instrument_T_base_se3(session, terms=True).inverse()
    p = np.atleast_2d(np.asarray(targets, dtype=float))
    if p.ndim != 2 or p.shape[1] != 3:
        raise DataError(f"targets must be N x 3 positions [m], got shape {p.shape}")
    return p @ T.rotation.T + T.translation


def _solve_batches(ik: PointIK, targets: np.ndarray, seeds: np.ndarray, tol: float, max_iter: int,
                   accept: float, restarts: bool, label: str, rng_offsets: np.ndarray | None = None):
    """:meth:`PointIK.solve_many` of every target from its seed, :data:`BATCH` targets at a time
    (a progress step each); with ``restarts``, a target not reached goes on as in
    :meth:`PointIK.solve_with_restarts` with ``rng_seed`` its index (or its ``rng_offsets`` entry:
    its index among all the targets), so the results are those of that call on every target.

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
            rng = int(i) if rng_offsets is None else int(rng_offsets[i])
            sol = ik.restart(targets[i], seeds[i], first, tol, max_iter, RESTARTS, rng, accept)
            q[i], converged[i], residual[i], iterations[i], at_limit[i] = sol
    return q, converged, residual, iterations, at_limit
