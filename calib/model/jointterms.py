"""Joint-space error terms: what a geometric model cannot hold (issue "Beyond geometry").

The link angle of a revolute (or continuous) joint i of the chain is its measured value plus

    dq_i = sum_k theta_ik phi_ik(q, payload)

with the features

- ``compliance``: phi = -g_i(q) [N m], g(q) Pinocchio's generalized gravity
  (``computeGeneralizedGravity``: the torque the motors apply to *hold* the arm) of the URDF's
  inertias plus the payload carried by the tool link, at the measured configuration; theta in
  rad/(N m) (a joint and its gearbox deflecting under load). A joint deflects the way gravity pulls
  it, against its holding torque: dq_i = -C_i g_i(q), so that a physical compliance C_i is positive
  (a stretched UR10 at q = 0 *sags* under a payload);
- ``sin1, cos1, sin2, cos2`` (the ``harmonics``): phi = sin(k q_i), cos(k q_i), k = 1, 2; theta in rad
  (gear and encoder eccentricity).

The thetas are one parameter block (:data:`calib.model.layout.JOINT_TERMS`) after all the others; their
Jacobian is analytic: the joint's column of the frame Jacobian (its own-axis twist column of
Pinocchio's kinematic regressor) times phi (:meth:`calib.model.evaluator.KinematicEvaluator.measure`).
Prismatic joints and ``<mimic>`` followers get no terms (a follower keeps the commanded coupling).

A payload is given per pose as (mass [kg], centre of mass x, y, z [m] in the tool link's frame);
gravity is the URDF base frame's -z (9.81 m/s^2) unless stated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..exceptions import DataError
from .sampling import sample_joints

COMPLIANCE, HARMONICS = "compliance", "harmonics"
#: The kinds of term and the terms of each.
KINDS = {COMPLIANCE: ("compliance",), HARMONICS: ("sin1", "cos1", "sin2", "cos2")}
UNITS = {"compliance": "rad/(N m)", "sin1": "rad", "cos1": "rad", "sin2": "rad", "cos2": "rad"}
#: Standard gravity in the URDF base frame [m/s^2].
GRAVITY = (0.0, 0.0, -9.81)
#: A gravity torque below this fraction of the campaign's largest is round-off (a vertical axis).
ROUND_OFF = 1e-9
#: A compliance is a candidate only where the campaign's torques span at least this fraction of the
#: joint's torque range over the joint limits (:meth:`JointTerms.for_campaign`, ``covered``).
TORQUE_COVERAGE = 0.5
#: A harmonic of order k is a candidate where the campaign's range of its joint spans its period
#: 2 pi / k, or this fraction of the joint's own range when that is shorter (a joint limited to +-pi:
#: random poses within the limits shrunk by 5 % span 90 % of it).
HARMONIC_COVERAGE = 0.8
#: Configurations within the limits that give a joint's torque range over them (seeded).
WORKSPACE_POSES = 256


def workspace_configurations(robot, n: int = WORKSPACE_POSES, seed: int = 0) -> np.ndarray:
    """``n`` seeded Pinocchio configurations (n x nq) with the chain's joints uniform within their
    limits (:func:`calib.model.sampling.joint_box`, ``<mimic>`` followers following): the joint
    ranges a calibrated robot is used over."""
    return robot.configurations(robot.chain_names, sample_joints(robot, n, np.random.default_rng(seed), margin=0.0))


def workspace(robot, payload: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`workspace_configurations` and, for each, the payload (N x 4) of a campaign pose drawn
    at random (seeded) from ``payload``: where, and carrying what, a calibrated robot is used."""
    Q = workspace_configurations(robot)
    return Q, payload[np.random.default_rng(0).integers(len(payload), size=len(Q))]


def parse_kinds(terms) -> tuple[str, ...]:
    """The kinds of term from ``"compliance,harmonics"``, a sequence of names, or ``"none"``.

    Raises:
        DataError: an unknown kind.
    """
    if terms is None:
        return ()
    names = [t.strip() for t in (terms.split(",") if isinstance(terms, str) else terms) if t.strip()]
    if not names:
        raise DataError(f"terms must be 'none' or among {', '.join(KINDS)} (comma-separated), got {terms!r}")
    if names == ["none"]:
        return ()
    if "none" in names:
        raise DataError(f"terms 'none' cannot go with other kinds, got {terms!r}: give 'none' alone, or the kinds")
    bad = [t for t in names if t not in KINDS]
    if bad:
        raise DataError(f"terms must be 'none' or among {', '.join(KINDS)} (comma-separated), got {bad[0]!r}")
    return tuple(k for k in KINDS if k in names)


def check_payload(payload, n: int, robot=None) -> np.ndarray:
    """The payload as N x 4 (mass [kg], x, y, z [m]) from None (no payload), a mass, a 4-vector or an
    N x 4 array; with ``robot``, one it can carry (:func:`check_carried`).

    Raises:
        DataError: wrong shape, not finite (naming the pose), a negative mass, or (with ``robot``)
            what no robot carries.
    """
    if payload is None:
        return np.zeros((n, 4))
    try:
        a = np.atleast_1d(np.asarray(payload, dtype=float))
    except (TypeError, ValueError):
        raise DataError(f"payload must be numbers (a mass [kg], (mass, x, y, z) or N x 4), got {payload!r:.60}") \
            from None
    if a.shape == (1,):
        a = np.array([a[0], 0.0, 0.0, 0.0])
    if a.shape == (4,):
        a = np.tile(a, (n, 1))
    if a.shape != (n, 4):
        raise DataError(f"payload must be a mass [kg], (mass, x, y, z) or N x 4 finite numbers (N = {n}), "
                        f"got shape {np.shape(payload)}")
    if not np.all(np.isfinite(a)):
        row = int(np.argwhere(~np.isfinite(a))[0][0])
        raise DataError(f"payload contains NaN or inf (at pose {row + 1}, index {row}: {a[row].tolist()})")
    if np.any(a[:, 0] < 0):
        raise DataError("payload mass must be >= 0 kg")
    if robot is not None:
        check_carried(robot, a)
    return a


#: No robot arm carries more than its own mass (a UR10 of 33 kg: 10 kg; a 4.7 t KUKA titan: 1.3 t),
#: nor more than this [kg] whatever its URDF says (the heaviest payloads of industrial arms: 2.3 t).
MAX_PAYLOAD = 2500.0
#: A URDF whose links weigh less than this [kg] in all has placeholder inertias: its mass is no bound.
MIN_URDF_MASS = 1.0
#: Earth's gravity [m/s^2] and how far from it a gravity vector may be without ``any_gravity``
#: (9.78 at the equator, 9.83 at the poles).
STANDARD_GRAVITY, GRAVITY_TOLERANCE = 9.81, 0.1


def urdf_mass(robot) -> float:
    """The mass [kg] of the robot's links in its URDF (0 without ``<inertial>``)."""
    return float(sum(i.mass for i in robot.model.inertias))


def check_carried(robot, payload: np.ndarray) -> None:
    """Refuse a payload (N x 4) no robot carries: a mass beyond the robot's own (its URDF's links,
    when they weigh at least :data:`MIN_URDF_MASS`) or :data:`MAX_PAYLOAD`, a centre of mass farther
    from the tool link's origin than the robot's reach (grams for kilograms, millimetres for metres).

    Raises:
        DataError: naming the largest mass or the farthest centre of mass.
    """
    mass = float(payload[:, 0].max(initial=0.0))
    own = urdf_mass(robot)
    bound, what = (own, f"the robot's own mass in its URDF ({own:.4g} kg)") if own >= MIN_URDF_MASS else (
        MAX_PAYLOAD, f"{MAX_PAYLOAD:g} kg, more than any robot arm carries")
    if mass > bound:
        raise DataError(f"payload mass {mass:.6g} kg is more than {what}: no robot arm carries that; grams given for "
                        "kilograms? give the payload in kg")
    far = float(np.linalg.norm(payload[:, 1:], axis=1).max(initial=0.0))
    if far > robot.reach:
        raise DataError(f"payload centre of mass {far:.6g} m from the tool link's origin, more than the robot's reach "
                        f"({robot.reach:.3g} m); millimetres given for metres? give it in m, in the tool link's frame")


def check_gravity(gravity, any_gravity: bool = False) -> np.ndarray:
    """The gravity vector [m/s^2] in the robot base frame, three finite numbers whose length is the
    Earth's (:data:`STANDARD_GRAVITY` within :data:`GRAVITY_TOLERANCE`) unless ``any_gravity`` (a
    test rig, a centrifuge, another planet).

    Raises:
        DataError: not 3 finite numbers, zero, or (without ``any_gravity``) not the Earth's.
    """
    g = np.asarray(gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)) or not np.linalg.norm(g) > 0:
        raise DataError(f"gravity must be 3 finite numbers gx, gy, gz [m/s^2], not all zero, got {gravity!r:.60}")
    norm = float(np.linalg.norm(g))
    if not any_gravity and abs(norm - STANDARD_GRAVITY) > GRAVITY_TOLERANCE:
        raise DataError(f"gravity {','.join(f'{v:g}' for v in g)} is {norm:.4g} m/s^2 long, not the Earth's "
                        f"{STANDARD_GRAVITY:g} m/s^2: given in g? give m/s^2 (e.g. 0,0,-9.81), or --any-gravity "
                        "(any_gravity=True) for another")
    return g


def gravity_warnings(gravity) -> list[str]:
    """A warning when ``gravity`` points up the URDF base frame's z (its z component positive): a
    robot hanging from a ceiling, or a sign slip of 0,0,-9.81."""
    if gravity is None or not np.asarray(gravity, float)[2] > 0:
        return []
    g = ",".join(f"{v:g}" for v in np.asarray(gravity, float))
    return [f"the gravity {g} m/s^2 points up the URDF base frame's z axis: a robot hanging from a ceiling? for a "
            "robot standing on the floor it is 0,0,-9.81 (--gravity), and a wrong sign flips every compliance"]


def no_torque_reason(robot, payload: np.ndarray) -> str:
    """Why a campaign's gravity torques on the revolute joints are all zero: a URDF without mass and
    no payload, or (with mass) axes along gravity."""
    if urdf_mass(robot) == 0 and not np.any(payload[:, 0] > 0):
        return "the URDF's links have no mass (no <inertial>) and the tool carries no payload"
    return "the gravity torque on every revolute joint is zero over these poses (their axes are along gravity: a " \
        "SCARA's vertical joints)"


#: A compliance this many std below zero is unphysical (a joint rising under its load).
NEGATIVE_COMPLIANCE_STD = 3.0


def term_warnings(joint_terms: list[dict], gravity) -> list[str]:
    """A warning for each compliance significantly negative (below -:data:`NEGATIVE_COMPLIANCE_STD`
    std): the joint would rise under its load, what no joint does; the gravity's direction or sign?"""
    out = []
    for t in joint_terms:
        std = t.get("std")
        if t["term"] == "compliance" and std and t["value"] < -NEGATIVE_COMPLIANCE_STD * std:
            g = ",".join(f"{v:g}" for v in (gravity or GRAVITY))
            out.append(f"the compliance of {t['joint']} is {t['value']:.3g} rad/(N m), {-t['value'] / std:.0f} std "
                       f"below zero: that joint would rise under its load; is the gravity direction or its sign right "
                       f"(gravity {g} m/s^2 in the URDF base frame, --gravity)?")
    return out


def gravity_torques(robot, Q: np.ndarray, payload: np.ndarray, gravity=GRAVITY) -> np.ndarray:
    """Gravity torque on every chain joint (N x n_chain) [N m, or N for a prismatic joint] at the
    Pinocchio configurations ``Q``, of the URDF's inertias plus ``payload`` (N x 4) on the tool link:
    ``computeGeneralizedGravity`` on the model with a point mass at the payload's centre of mass
    (one model per distinct payload)."""
    model = robot.model.copy()
    model.gravity = pin.Motion(np.asarray(gravity, float), np.zeros(3))
    frame = model.frames[robot.tool_frame_id]
    v = [model.idx_vs[j.joint_id] for j in robot.chain]
    out = np.empty((len(Q), len(v)))
    distinct, which = np.unique(payload, axis=0, return_inverse=True)
    for k, (m, *c) in enumerate(distinct):
        mp = model.copy()
        if m > 0:
            mp.appendBodyToJoint(frame.parentJoint, pin.Inertia(m, np.asarray(c), np.zeros((3, 3))), frame.placement)
        data = mp.createData()
        for i in np.flatnonzero(np.ravel(which) == k):
            out[i] = pin.computeGeneralizedGravity(mp, data, Q[i])[v]
    return out


@dataclass
class JointTerms:
    """The joint-space terms of a campaign: which, on which joints, and their features per pose.

    Attributes:
        kinds: the kinds present (:data:`KINDS`).
        joint: per term, its chain joint (index in ``robot.chain``).
        term: per term, its name (``compliance``, ``sin1`` ...).
        phi: N x T features (module docstring).
        axis: per chain joint, the unit axis in the joint frame.
        q_index: per chain joint, its Pinocchio configuration index and size (1, or 2 for a continuous
            joint stored as cos, sin).
    """

    kinds: tuple[str, ...]
    joint: np.ndarray
    term: tuple[str, ...]
    phi: np.ndarray
    axis: np.ndarray
    q_index: list[tuple[int, int]]
    joint_names: tuple[str, ...]
    #: with ``covered``: per term left out, ``(joint name, term, what the campaign spans, what it needs)``
    #: (radians of the joint's range for a harmonic, a fraction of the torque range for a compliance)
    skipped: tuple[tuple[str, str, float, float], ...] = ()
    #: with ``covered`` and compliance: ``(payload, gravity, Q, loads, torques)``, the campaign's loads and the
    #: :func:`workspace` configurations, their loads and gravity torques the torque ranges were taken from
    #: (:meth:`at_workspace` reuses them)
    workspace_torques: tuple | None = field(default=None, repr=False, compare=False)

    @classmethod
    def for_campaign(cls, robot, Q: np.ndarray, kinds: tuple[str, ...], payload: np.ndarray,
                     gravity=GRAVITY, covered: bool = False, torques: np.ndarray | None = None) -> JointTerms:
        """The terms of ``kinds`` on every revolute or continuous chain joint that is not a mimic
        follower. With ``covered``, only the terms whose feature the campaign covers (the others
        in ``skipped``): a joint's harmonic of order k where the campaign's range of that joint spans
        its period 2 pi / k or, for a joint whose limits are closer than that,
        :data:`HARMONIC_COVERAGE` of its own range (over less it is not told from the joint's
        geometry and a polynomial in the angle, and is used where it was not fitted), its
        compliance where the campaign's gravity torques span :data:`TORQUE_COVERAGE` of their range
        over the joint limits (:func:`workspace_configurations`, carrying the campaign's payloads):
        beyond that, a term fitted on the campaign predicts by extrapolation. ``torques``: the gravity
        torques at ``Q`` (:func:`gravity_torques`), when the caller has them."""
        model = robot.model
        q_index = [(model.idx_qs[j.joint_id], model.nqs[j.joint_id]) for j in robot.chain]
        angles = np.column_stack([Q[:, i] if n == 1 else np.arctan2(Q[:, i + 1], Q[:, i]) for i, n in q_index])
        if COMPLIANCE not in kinds:
            torques = None
        else:
            torques = gravity_torques(robot, Q, payload, gravity) if torques is None else np.array(torques, float)
            # a torque that is zero but for round-off (a vertical axis) is zero
            torques[np.abs(torques) <= ROUND_OFF * max(np.abs(torques).max(initial=0.0), 1e-300)] = 0.0
        spans = ws = None
        if covered and torques is not None:  # each joint's torque range over the joint limits
            Q_ws, loads = workspace(robot, payload)
            ws = (payload, gravity, Q_ws, loads, gravity_torques(robot, Q_ws, loads, gravity))
            spans = np.ptp(ws[4], axis=0)
        needs = _harmonic_spans(robot) if covered else None
        joint, term, phi, skipped = [], [], [], []
        for k, j in enumerate(robot.chain):
            if j.kind == "prismatic" or j.name in robot.mimics:
                continue
            for kind in kinds:
                for t in KINDS[kind]:
                    if needs is not None and t != "compliance":
                        need = min(2 * np.pi / int(t[-1]), needs[k])
                        if np.ptp(angles[:, k]) < need - 1e-9:
                            skipped.append((j.name, t, float(np.ptp(angles[:, k])), float(need)))
                            continue
                    if spans is not None and t == "compliance" and np.ptp(torques[:, k]) < TORQUE_COVERAGE * spans[k]:
                        if spans[k] > ROUND_OFF * spans.max():  # not said of a vertical axis: no torque anywhere
                            skipped.append((j.name, t, float(np.ptp(torques[:, k]) / spans[k]), TORQUE_COVERAGE))
                        continue
                    joint.append(k)
                    term.append(t)
                    phi.append(-torques[:, k] if t == "compliance" else
                               (np.sin if t.startswith("sin") else np.cos)(int(t[-1]) * angles[:, k]))
        return cls(tuple(kinds), np.array(joint, int), tuple(term),
                   np.column_stack(phi) if phi else np.zeros((len(Q), 0)),
                   np.array([j.axis for j in robot.chain], float), q_index, tuple(robot.chain_names), tuple(skipped),
                   ws)

    def at_workspace(self, robot, payload: np.ndarray, gravity=GRAVITY) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Q, loads, phi)``: :func:`workspace` of the campaign's ``payload`` and the features of
        these terms there (:meth:`at`); the gravity torques there are those :meth:`for_campaign`
        took the torque ranges from, when it did for the same loads."""
        ws = self.workspace_torques
        if ws is not None and np.array_equal(ws[0], payload) and np.array_equal(np.asarray(ws[1], float),
                                                                                   np.asarray(gravity, float)):
            return ws[2], ws[3], self.at(robot, ws[2], ws[3], gravity, torques=ws[4])
        Q, loads = workspace(robot, payload)
        return Q, loads, self.at(robot, Q, loads, gravity)

    def at(self, robot, Q: np.ndarray, payload: np.ndarray, gravity=GRAVITY,
           torques: np.ndarray | None = None) -> np.ndarray:
        """The features (len(Q) x T) of these terms at other configurations ``Q`` of ``robot``,
        carrying ``payload`` (N x 4) (``torques``: the gravity torques there, if the caller has them)."""
        full = JointTerms.for_campaign(robot, Q, self.kinds, payload, gravity, torques=torques)
        where = {(j, t): i for i, (j, t) in enumerate(zip(full.joint.tolist(), full.term, strict=True))}
        return full.phi[:, [where[(j, t)] for j, t in zip(self.joint.tolist(), self.term, strict=True)]]

    @property
    def spec(self) -> tuple[tuple[str, str, str], ...]:
        """Per term ``(joint name, term, unit)``: the parameter block's names and units."""
        return tuple((self.joint_names[k], t, UNITS[t]) for k, t in zip(self.joint, self.term, strict=True))

    def of_kinds(self, kinds) -> np.ndarray:
        """Indices (among the terms) of the terms of ``kinds``."""
        names = {t for k in kinds for t in KINDS[k]}
        return np.array([i for i, t in enumerate(self.term) if t in names], int)

    def scale(self, reach: float) -> np.ndarray:
        """Per term, the size of theta whose RMS deflection over the campaign moves the reach by
        1 m: ``1 / (reach * RMS phi)`` (what the solver and the rank tests compare it by)."""
        rms = np.sqrt(np.mean(self.phi**2, axis=0)) if len(self.phi) else np.ones(0)
        return 1.0 / (reach * np.maximum(rms, 1e-12))

    def deflections(self, theta: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """dq (len(rows) x n_chain) [rad] of the thetas at the poses ``rows``."""
        dq = np.zeros((len(rows), len(self.q_index)))
        np.add.at(dq.T, self.joint, (self.phi[rows] * theta).T)
        return dq

    def shift(self, Q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Pinocchio configurations ``Q`` (n x nq) with every chain joint turned by ``dq`` (n x n_chain)."""
        Q = np.array(Q, dtype=float, copy=True)
        for k in np.unique(self.joint):
            i, n = self.q_index[k]
            if n == 1:
                Q[:, i] += dq[:, k]
            else:  # continuous: (cos, sin) of the angle, turned
                c, s, cd, sd = Q[:, i].copy(), Q[:, i + 1].copy(), np.cos(dq[:, k]), np.sin(dq[:, k])
                Q[:, i], Q[:, i + 1] = c * cd - s * sd, s * cd + c * sd
        return Q


def deflections_at(robot, joint_terms: list[dict], joint_names, q: np.ndarray, payload=None,
                   gravity=GRAVITY) -> np.ndarray:
    """The identified terms' deflections dq (N x n_chain of ``robot``) [rad] at joint values ``q``
    (N x len(joint_names)) carrying ``payload`` (default none), the gravity torques from
    ``robot``'s inertias: what a calibration's predictions add to the commanded joint values.

    Args:
        robot: the nominal robot (its tool the link the payload is on).
        joint_terms: ``result.joint_terms`` (``{"joint", "term", "value"}`` each).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    Q = robot.configurations(joint_names, q)
    kinds = tuple(k for k, names in KINDS.items() if any(t["term"] in names for t in joint_terms))
    terms = JointTerms.for_campaign(robot, Q, kinds, check_payload(payload, len(q)), gravity)
    value = {(t["joint"], t["term"]): float(t["value"]) for t in joint_terms}
    theta = np.array([value.get((terms.joint_names[k], t), 0.0) for k, t in zip(terms.joint, terms.term, strict=True)])
    return terms.deflections(theta, np.arange(len(q)))


def _harmonic_spans(robot) -> np.ndarray:
    """Per chain joint, :data:`HARMONIC_COVERAGE` of its range [rad] within its limits
    (:func:`calib.model.sampling.joint_box`), infinite for a continuous joint (it turns for ever)."""
    from .sampling import joint_box

    lo, hi = joint_box(robot)
    return np.array([np.inf if j.kind == "continuous" else HARMONIC_COVERAGE * (b - a)
                     for j, a, b in zip(robot.chain, lo, hi, strict=True)])


def not_covered(skipped) -> str:
    """The terms ``skipped`` (:attr:`JointTerms.skipped`) and why, grouped: what ``calib identify``
    says in one line of the terms it did not try."""
    names = {"sin1": "harmonics of q", "cos1": "harmonics of q", "sin2": "harmonics of 2q", "cos2": "harmonics of 2q",
             "compliance": "compliance"}
    groups: dict[str, list[str]] = {}
    for joint, t, _, _ in skipped:
        if joint not in groups.setdefault(names[t], []):
            groups[names[t]].append(joint)
    why = {"harmonics of q": "the campaign spans less than their period, or 80 % of the joint's own range",
           "compliance": f"the campaign's torques span less than {100 * TORQUE_COVERAGE:.0f} % of their range over the "
                         "joint limits"}
    why["harmonics of 2q"] = why["harmonics of q"]
    return "; ".join(f"{k} of {', '.join(js)} ({why[k]})" for k, js in groups.items())


def shift_joints(robot, Q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Pinocchio configurations ``Q`` of ``robot`` with its chain joints turned by ``dq`` (N x n_chain)
    [rad]: a revolute joint's value plus dq, a continuous joint's (cos, sin) turned by it."""
    model = robot.model
    terms = JointTerms((), np.flatnonzero(np.any(dq != 0, axis=0)), (), np.zeros((len(Q), 0)),
                       np.array([j.axis for j in robot.chain], float),
                       [(model.idx_qs[j.joint_id], model.nqs[j.joint_id]) for j in robot.chain],
                       tuple(robot.chain_names))
    return terms.shift(Q, dq)


class Deflector:
    """Commanded configurations -> those the real robot has, carrying one payload: every chain joint
    turned by the identified terms' deflection there (what the compensation's IK evaluates, so that
    its commands put the loaded robot on the target).

    Args:
        robot: the nominal robot (its inertias give the torques; its tool link carries the payload);
            the configurations are those of any model with the same joints (the calibrated one).
        joint_terms: ``result.joint_terms``.
        payload: a mass [kg], (mass, x, y, z) [m, tool link frame], or None (none).
        gravity: the gravity vector [m/s^2] in the base frame.
    """

    def __init__(self, robot, joint_terms: list[dict], payload=None, gravity=GRAVITY) -> None:
        self.robot = robot
        self.kinds = tuple(k for k, names in KINDS.items() if any(t["term"] in names for t in joint_terms))
        self.value = {(t["joint"], t["term"]): float(t["value"]) for t in joint_terms}
        self.payload = check_payload(payload, 1)[0]
        self.gravity = gravity

    def __call__(self, Q: np.ndarray) -> np.ndarray:
        terms = JointTerms.for_campaign(self.robot, Q, self.kinds, np.tile(self.payload, (len(Q), 1)), self.gravity)
        theta = np.array([self.value.get((terms.joint_names[k], t), 0.0) for k, t in zip(terms.joint, terms.term,
                                                                                         strict=True)])
        return terms.shift(Q, terms.deflections(theta, np.arange(len(Q))))


#: A term's feature beyond its campaign's range (``result.joint_terms[...]["range"]``) by more than
#: this fraction of that range is used by extrapolation (:func:`extrapolation`).
EXTRAPOLATION_MARGIN = 0.05
#: Refused where the predicted std of the point from extrapolated terms exceeds this many times the
#: calibration's noise estimate.
EXTRAPOLATION_REFUSAL = 10.0


def extrapolation(torque_robot, robot, result, joint_names, q, payload=None) -> list[str]:
    """Where a calibration's joint-space terms are used beyond what its campaign covered: a term
    whose feature at joint values ``q`` carrying ``payload`` (a payload or a joint range the
    campaign did not have) lies outside its range over the campaign by more than
    :data:`EXTRAPOLATION_MARGIN` of it.

    There the term predicts by extrapolation, with a std of the point of about its coefficient's
    std times how far its feature is beyond that range times the joint's lever arm (the norm of its
    column of the point's position Jacobian): inside the range the data fixed the deflection; a
    constant part of it is held by the geometry anyway.

    Args:
        torque_robot: the nominal robot whose inertias give the torques (``Calibration.torque_model``).
        robot: the calibrated robot (its tool the measured point), for the lever arms.
        result: the calibration's :class:`calib.result.CalibrationResult` (its ``joint_terms`` with
            their ``range``; a ``result.json`` without it is judged by its payload masses alone).

    Returns:
        One warning line, or none.

    Raises:
        DataError: where that std exceeds :data:`EXTRAPOLATION_REFUSAL` times the calibration's noise.
    """
    terms = result.joint_terms
    if not terms:
        return []
    q = np.atleast_2d(np.asarray(q, dtype=float))
    loads = check_payload(payload, len(q))
    Q = torque_robot.configurations(joint_names, q)
    kinds = tuple(k for k, names in KINDS.items() if any(t["term"] in names for t in terms))
    every = JointTerms.for_campaign(torque_robot, Q, kinds, loads, result.gravity or GRAVITY)
    where = {(every.joint_names[k], t): i for i, (k, t) in enumerate(zip(every.joint.tolist(), every.term,
                                                                           strict=True))}
    excess = np.zeros((len(q), len(terms)))
    for i, t in enumerate(terms):
        lo, hi = t.get("range") or (-np.inf, np.inf)
        margin = EXTRAPOLATION_MARGIN * (hi - lo) if np.isfinite(hi - lo) else 0.0
        phi = every.phi[:, where[(t["joint"], t["term"])]]
        excess[:, i] = np.maximum(np.maximum(lo - margin - phi, phi - hi - margin), 0.0)
    masses = [p["mass"] for p in result.payloads]
    payload_out = bool(masses) and (loads[:, 0].max() > max(masses) * (1 + EXTRAPOLATION_MARGIN) + 1e-9
                                    or loads[:, 0].min() < min(masses) * (1 - EXTRAPOLATION_MARGIN) - 1e-9)
    heavier = payload_out and any(t.get("range") is None for t in terms)
    out = np.flatnonzero(np.any(excess > 0, axis=1))
    if not len(out) and not heavier:
        return []
    std = _extrapolated_std(robot, joint_names, q[out], terms, excess[out]) if len(out) else np.zeros(0)
    names = [f"{terms[i]['joint']}.{terms[i]['term']}" for i in np.flatnonzero(np.any(excess > 0, axis=0))]
    what = (f"the calibration's joint-space terms are used beyond what its campaign covered at {len(out)} of {len(q)} "
            f"pose(s) ({', '.join(names[:4]) + (' ...' if len(names) > 4 else '') or 'its compliance'}: "
            + (f"a payload of {_kg(loads[:, 0])} where the campaign carried {_kg(np.array(masses))}" if payload_out
               else "joint values beyond those the campaign measured") + ")")
    worst = float(std.max(initial=0.0))
    noise = float(result.noise_estimate)
    if np.isfinite(noise) and worst > EXTRAPOLATION_REFUSAL * noise:
        raise DataError(f"{what}: their prediction there has a std up to {1e3 * worst:.3g} mm, more than "
                        f"{EXTRAPOLATION_REFUSAL:g} times the calibration's noise ({1e3 * noise:.3g} mm): the campaign "
                        "did not determine them there; calibrate with such payloads and poses, or without the terms "
                        "(--terms none)")
    return [f"{what}: predicted by extrapolation (std up to {1e6 * worst:.3g} um there)"]


def _kg(m: np.ndarray) -> str:
    lo, hi = float(m.min()), float(m.max())
    return f"{lo:g} kg" if lo == hi else f"{lo:g} .. {hi:g} kg"


def _extrapolated_std(robot, joint_names, q: np.ndarray, terms: list[dict], excess: np.ndarray) -> np.ndarray:
    """Per pose, the std [m] of the point from the terms used beyond their range (:func:`extrapolation`):
    the root sum of squares of std x excess x lever arm."""
    model, data = robot.model, robot.model.createData()
    Q = robot.configurations(joint_names, q)
    col = {j.name: model.idx_vs[j.joint_id] for j in robot.chain}
    sd = np.array([float(t.get("std") or 0.0) for t in terms])
    out = np.empty(len(q))
    for n, qn in enumerate(Q):
        J = pin.computeFrameJacobian(model, data, qn, robot.tool_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        lever = np.array([np.linalg.norm(J[:, col[t["joint"]]]) if t["joint"] in col else 0.0 for t in terms])
        out[n] = float(np.sqrt(np.sum((sd * excess[n] * lever) ** 2)))
    return out
