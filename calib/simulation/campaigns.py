"""Synthetic campaigns with a known truth (the seed paper's "hypothetical experimental data")."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..data.measurements import Measurements
from ..exceptions import DataError
from ..model.evaluator import KinematicEvaluator
from ..model.layout import ParameterLayout
from ..model.sampling import follow_mimics, sample_joints
from ..robot import Robot

#: The seed paper's Table 2 (SCARA): T_err = Tx(ex) Ty(ey) Rz(etheta) on joints 1 and 2 [m, rad].
SEED_TABLE2 = {"joint1": (0.001, 0.002, 0.1), "joint2": (0.005, 0.003, 0.07)}


def seed_errors(robot: Robot) -> np.ndarray:
    """Full parameter vector of the seed paper's Table 2 errors (SCARA only), instrument = base.

    The paper's error frame ``T_err = Tx(ex) Ty(ey) Rz(etheta)`` sits before the joint rotation,
    exactly where calib's right-multiplied joint error frame sits; its twist is ``log6(T_err)``.

    Raises:
        DataError: the robot does not have the SCARA's joints ``joint1`` and ``joint2``.
    """
    lay = ParameterLayout.for_robot(robot)
    names = robot.chain_names
    if not all(n in names for n in SEED_TABLE2):
        raise DataError("--errors seed is the seed paper's SCARA (joints joint1, joint2); use --errors random")
    x = np.zeros(lay.size)
    for jn, (ex, ey, et) in SEED_TABLE2.items():
        T = pin.SE3(np.eye(3), np.array([ex, ey, 0.0])) * pin.SE3(pin.rpy.rpyToMatrix(0, 0, et), np.zeros(3))
        x[lay.joint_slice(names.index(jn))] = pin.log6(T).vector
    return x


def random_errors(
    robot: Robot,
    rng: np.random.Generator,
    translation: float = 1e-3,
    rotation: float = 1e-3,
    tool_offset: float = 0.05,
) -> np.ndarray:
    """Random joint errors (normal, std ``translation`` [m] and ``rotation`` [rad] per component)
    and a random measured point within ``tool_offset`` [m] of the tool link origin."""
    lay = ParameterLayout.for_robot(robot)
    x = np.zeros(lay.size)
    for k in range(lay.n_joints):
        s = lay.joint_slice(k)
        x[s] = np.concatenate([translation * rng.standard_normal(3), rotation * rng.standard_normal(3)])
    x[lay.tool_slice()] = tool_offset * rng.uniform(-1, 1, 3)
    return x


def random_instrument(rng: np.random.Generator, distance: float = 2.0) -> pin.SE3:
    """An instrument frame ``distance`` metres away from the base, arbitrarily rotated."""
    R = pin.exp3(rng.uniform(-np.pi, np.pi) * _unit(rng.standard_normal(3)))
    return pin.SE3(R, distance * _unit(rng.standard_normal(3)))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _checked_joints(robot: Robot, joints) -> np.ndarray:
    """Given chain joint values as a finite N x n_chain float array (N >= 1), ``<mimic>`` columns
    following their primaries.

    Raises:
        DataError: another shape, or NaN / inf.
    """
    joints = np.atleast_2d(np.asarray(joints, dtype=float))
    if joints.ndim != 2 or joints.shape[1] != len(robot.chain) or len(joints) == 0:
        raise DataError(f"joints must be N x {len(robot.chain)} chain joint values (N >= 1), got shape {joints.shape}")
    if not np.all(np.isfinite(joints)):
        raise DataError("joints contain NaN or inf")
    return follow_mimics(robot, joints)


def simulate(robot: Robot, n_poses: int = 50, *, errors: str | np.ndarray = "random", noise: float = 0.0,
             seed: int = 0, grid: tuple[int, ...] | None = None, instrument_T_base: pin.SE3 | None = None,
             joint_span: float | None = None, transmission: float = 0.0, rotation_error: float = 1e-3,
             joints: np.ndarray | None = None, compliance: dict[str, float] | None = None,
             harmonics: float | dict[str, float] | None = None, payload=None,
             payload_range: tuple[float, float] | None = None, gravity=None) -> Measurements:
    """A campaign measured on a simulated real robot with known errors.

    Realistic campaigns (what real data look like) take ``joint_span`` (narrow joint ranges),
    ``transmission`` (an effect no geometric model holds) and millimetre ``noise``.

    Args:
        robot: the nominal robot.
        n_poses: number of random configurations (ignored with ``grid``).
        errors: ``"seed"`` (the paper's Table 2, SCARA, instrument = base), ``"random"`` (1 mm /
            1 mrad per component, instrument 2 m away and rotated), or a full parameter vector.
        noise: standard deviation of the instrument per axis [m].
        seed: random seed (configurations, errors, noise).
        grid: per-joint counts of a full-range grid instead of random configurations.
        instrument_T_base: the instrument's pose (default: identity for ``"seed"``, random else).
        joint_span: poses within +-joint_span [rad or m] of mid-range (:func:`sample_joints`).
        transmission: amplitude [rad or m] of an error no model holds: the simulated robot is at
            ``q + transmission * sin(2 q)`` when the data say ``q``.
        rotation_error: std [rad] of each rotation component of the ``"random"`` joint errors
            (translations: 1 mm).
        joints: chain joint values to measure (N x n_chain) [rad or m] instead (a plan's ``q``);
            the simulated robot (errors, instrument) is the one ``seed`` gives with random poses.
        compliance: joint-space compliance of the simulated robot (:mod:`calib.model.jointterms`),
            ``{joint: value}`` [rad/(N m)]: the joint turns by value times its gravity torque.
        harmonics: ``{"joint.sin1": value, ...}`` [rad], or an amplitude [rad]: every harmonic term
            (sin1 .. cos2) of every revolute joint drawn from N(0, amplitude^2).
        payload: the payload on the tool link, a mass [kg], (mass, x, y, z) [m, tool link frame]
            or N x 4 (the campaign's ``payload``); ``payload_range`` ``(lo, hi)`` [kg]: a mass per
            pose drawn uniformly in it instead; ``gravity`` [m/s^2] (default (0, 0, -9.81)).

    Returns:
        Measurements with ``position`` and the truth in ``extras``: ``true_parameters`` (full
        vector), ``true_parameter_names``, ``true_instrument_T_base`` (4 x 4), ``noise``, ``seed``
        and, with joint-space terms, ``true_terms`` and ``true_term_names`` (``joint.term``).

    Raises:
        DataError: bad counts, noise, errors, payload or terms (unknown joint or term).
    """
    if joints is None and n_poses < 1 and grid is None:
        raise DataError(f"the number of poses must be positive, got {n_poses}")
    if noise < 0 or transmission < 0:
        raise DataError(f"noise and transmission must be >= 0, got {noise}, {transmission}")
    rng = np.random.default_rng(seed)
    x, T = _geometric_truth(robot, errors, rng, instrument_T_base, rotation_error)
    qv = sample_joints(robot, n_poses, rng, grid, span=joint_span) if joints is None else _checked_joints(robot, joints)
    load = _payloads(robot, payload, payload_range, len(qv), rng)
    Q = robot.configurations(robot.chain_names, qv + transmission * np.sin(2 * qv))
    truth = {}
    if compliance or harmonics:
        Q, truth = _turned_by_terms(robot, Q, compliance or {}, harmonics, load, gravity, rng)
    ev = KinematicEvaluator(robot)
    ev.set_parameters(x, T)
    p = ev.positions(Q)
    p = p + noise * rng.standard_normal(p.shape)
    return Measurements(
        q=qv,
        joint_names=tuple(robot.chain_names),
        position=p,
        payload=None if payload is None and payload_range is None else load,
        extras={"true_parameters": x, "true_parameter_names": np.array(ev.layout.names, dtype=str),
                "true_instrument_T_base": T.homogeneous, "noise": np.array(float(noise)),
                "transmission": np.array(float(transmission)), "seed": np.array(int(seed)), **truth},
    )


def _geometric_truth(robot: Robot, errors, rng: np.random.Generator, instrument_T_base: pin.SE3 | None,
                     rotation_error: float) -> tuple[np.ndarray, pin.SE3]:
    """The simulated robot's error parameters and instrument frame (:func:`simulate`'s ``errors``).

    Raises:
        DataError: unknown ``errors``.
    """
    if not isinstance(errors, str):
        return np.asarray(errors, dtype=float), instrument_T_base or pin.SE3.Identity()
    if errors == "seed":
        return seed_errors(robot), instrument_T_base or pin.SE3.Identity()
    if errors == "random":
        x = random_errors(robot, rng, rotation=rotation_error)
        return x, instrument_T_base or random_instrument(rng)
    raise DataError(f"errors must be 'seed' or 'random', got {errors!r}")


def _payloads(robot: Robot, payload, payload_range, n: int, rng: np.random.Generator) -> np.ndarray:
    """N x 4 payloads (module :mod:`calib.model.jointterms`): given, or masses drawn in ``payload_range``.

    Raises:
        DataError: a bad payload or range.
    """
    from ..model.jointterms import check_payload

    load = check_payload(payload, n, robot)
    if payload_range is not None:
        lo, hi = (float(v) for v in payload_range)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo <= hi):
            raise DataError(f"payload range must be 0 <= lo <= hi [kg], got {lo}, {hi}")
        load[:, 0] = rng.uniform(lo, hi, n)
        check_payload(load, n, robot)
    return load


def _turned_by_terms(robot: Robot, Q: np.ndarray, compliance: dict, harmonics, load: np.ndarray, gravity,
                     rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """The configurations turned by the simulated joint-space terms, and the truth (``true_terms``,
    ``true_term_names``).

    Raises:
        DataError: an unknown joint or term.
    """
    from ..model.jointterms import GRAVITY, HARMONICS, KINDS, JointTerms, check_gravity

    kinds = tuple(k for k, on in (("compliance", bool(compliance)), (HARMONICS, harmonics is not None)) if on)
    terms = JointTerms.for_campaign(robot, Q, kinds, load, GRAVITY if gravity is None else check_gravity(gravity, True))
    names = [f"{terms.joint_names[k]}.{t}" for k, t in zip(terms.joint, terms.term, strict=True)]
    given = {f"{j}.compliance": v for j, v in compliance.items()}
    if isinstance(harmonics, dict):
        given.update(harmonics)
    unknown = [n for n in given if n not in names]
    if unknown:
        raise DataError(f"no joint-space term {unknown[0]!r} on this robot (revolute, non-mimic chain joints; "
                        f"terms {', '.join(t for k in KINDS.values() for t in k)})")
    theta = np.array([given.get(n, 0.0) for n in names])
    _check_compliance(robot, terms, names, theta, load)
    if harmonics is not None and not isinstance(harmonics, dict):
        amp = float(harmonics)
        if not (np.isfinite(amp) and amp >= 0):
            raise DataError(f"harmonics amplitude must be >= 0 rad, got {harmonics}")
        h = np.array([t != "compliance" for t in terms.term])
        theta[h] = amp * rng.standard_normal(int(h.sum()))
    Q = terms.shift(Q, terms.deflections(theta, np.arange(len(Q))))
    return Q, {"true_terms": theta, "true_term_names": np.array(names, dtype=str)}


#: A simulated compliance that turns its joint by more than this [rad] under its load is not a joint's.
MAX_DEFLECTION = 0.1


def _check_compliance(robot: Robot, terms, names: list[str], theta: np.ndarray, load: np.ndarray) -> None:
    """Refuse a simulated compliance with no effect (no gravity torque on its joint over the poses) or
    an absurd one (a deflection beyond :data:`MAX_DEFLECTION`).

    Raises:
        DataError: naming the joint.
    """
    from ..model.jointterms import no_torque_reason

    for i, (name, t) in enumerate(zip(names, terms.term, strict=True)):
        if t != "compliance" or theta[i] == 0:
            continue
        joint = name.rsplit(".", 1)[0]
        torque = np.abs(terms.phi[:, i])
        if not np.any(torque > 0):
            raise DataError(f"the compliance of {joint} has no effect: {no_torque_reason(robot, load)}")
        turn = float(abs(theta[i]) * torque.max())
        if turn > MAX_DEFLECTION:
            raise DataError(f"the compliance {theta[i]:g} rad/(N m) of {joint} turns it by up to {turn:.3g} rad under "
                            f"its load ({torque.max():.4g} N m): no joint is that soft (1e-6 .. 1e-4 rad/(N m) are "
                            "typical); give rad/(N m)")


def simulate_fixed_points(
    robot: Robot,
    x_true: np.ndarray,
    n_points: int,
    per_point: int,
    rng: np.random.Generator,
    noise: float = 0.0,
    spread: float = 0.6,
) -> tuple[Measurements, np.ndarray]:
    """A fixed-point (ball-in-socket) campaign of the robot with errors ``x_true`` (position
    layout: joints and tool point; the base twist is ignored, there is no instrument).

    Each fixed point is where the true robot puts the measured point at a random configuration;
    ``per_point`` configurations reach it, from starts perturbed by ``spread`` [rad or m] per joint,
    by damped least-squares IK on the true model (clamped to the limits) to the point plus a
    normal error of std ``noise`` [m] per axis (the ball's play in the socket).

    Returns:
        The campaign (``point_id`` 0 .. n_points-1, no distances) and the true points (n_points x 3)
        in the robot base frame [m].
    """
    ev = KinematicEvaluator(robot)
    x = np.asarray(x_true, dtype=float).copy()
    x[ev.layout.base_slice()] = 0.0
    ev.set_parameters(x, pin.SE3.Identity())
    model, data, fid = ev.model, ev.model.createData(), ev.frame_id
    lo, hi = robot.joint_limits(robot.chain_names)
    q_rows, ids, points = [], [], []
    for k in range(n_points):
        q_c = sample_joints(robot, 1, rng, margin=0.2)[0]
        c = ev.base_positions(robot.configurations(robot.chain_names, q_c[None]))[0]
        points.append(c)
        done = 0
        while done < per_point:  # a start from which the clamped IK does not converge is redrawn
            target = c + noise * rng.standard_normal(3)
            q = np.clip(q_c + spread * rng.uniform(-1, 1, len(q_c)), lo, hi)
            for _ in range(100):
                Q = robot.configurations(robot.chain_names, q[None])[0]
                pin.forwardKinematics(model, data, Q)
                e = pin.updateFramePlacement(model, data, fid).translation - target
                if np.linalg.norm(e) < 1e-12:
                    break
                J = pin.computeFrameJacobian(model, data, Q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
                J = J[:, [model.idx_vs[j.joint_id] for j in robot.chain]]
                q = np.clip(q - J.T @ np.linalg.solve(J @ J.T + 1e-12 * np.eye(3), e), lo, hi)
            else:
                continue
            q_rows.append(q)
            ids.append(k)
            done += 1
    meas = Measurements(q=np.array(q_rows), joint_names=tuple(robot.chain_names), point_id=np.array(ids))
    return meas, np.array(points)
