"""Assembling a campaign's problem: its parameter blocks (through the evaluator's layout), its
residual blocks, its whitening and, when asked for, the joint-space terms' block.

Functions of the problem being built (:class:`calib.identification.problem.AssembledProblem`), which they give its
blocks; nothing here solves.
"""

from __future__ import annotations

import copy

import numpy as np

from ..data.measurements import Measurements
from ..exceptions import DataError
from ..model import jointterms
from ..model.evaluator import KinematicEvaluator
from ..model.jointterms import JointTerms, check_payload, no_torque_reason
from . import weights
from .corners import CornerRows, refined_count
from .kinematics import CampaignKinematics
from .residuals import DistanceRows, FixedPointRows, MarkerRows, RotationRows


def add_terms(problem, kinds: tuple[str, ...], payload, gravity, forced: bool) -> None:
    """The joint-space terms' parameter block (:mod:`calib.model.jointterms`): a new evaluator whose
    layout ends with it, the same residual blocks.

    Raises:
        DataError: a compliance asked for on a URDF without inertias (no gravity torque).
    """
    problem.payload, problem.gravity = terms_loads(problem.robot, problem.measurements, payload, gravity)
    terms = JointTerms.for_campaign(problem.robot, problem.Q, kinds, problem.payload, problem.gravity,
                                    covered=not forced)
    if jointterms.COMPLIANCE in kinds and not np.any(np.abs(terms.phi[:, terms.of_kinds([jointterms.COMPLIANCE])])
                                                    > 1e-9):
        if forced:
            raise DataError(f"compliance needs gravity torques, and {no_torque_reason(problem.robot, problem.payload)}")
        kinds = tuple(k for k in kinds if k != jointterms.COMPLIANCE)
        terms = JointTerms.for_campaign(problem.robot, problem.Q, kinds, problem.payload, problem.gravity,
                                        covered=not forced)
    if not len(terms.joint):
        return
    problem.terms = terms
    lay = problem.evaluator.layout
    problem.evaluator = KinematicEvaluator(problem.robot, lay.tool_rotation, problem.n_markers, lay.point_ids,
                                           lay.sessions, problem.tool_per_session, terms, camera_spec(lay))
    problem.layout = problem.evaluator.layout
    problem.kinematics = CampaignKinematics(problem.evaluator, problem.Q, problem.session_index,
                                            problem.tool_per_session)


def terms_loads(robot, meas: Measurements, payload, gravity) -> tuple[np.ndarray, np.ndarray]:
    """The payload per pose (N x 4) and the gravity [m/s^2] the joint-space terms are computed with:
    ``payload`` or the campaign's own (``meas.payload``), ``gravity`` or the default.

    Raises:
        DataError: both a ``payload`` and the campaign's own (one would silently replace the other),
            a payload no robot carries (:func:`calib.model.jointterms.check_carried`), a gravity that is
            not 3 finite numbers.
    """
    given = meas.payload  # the campaign's own payloads
    if payload is not None and given is not None:
        raise DataError("the data hold a payload per pose (their payload array or columns) and a payload is given "
                        "too (--payload), which would replace them; leave out one of the two")
    loads = check_payload(given if payload is None else payload, len(meas), robot)
    return loads, jointterms.check_gravity(jointterms.GRAVITY if gravity is None else gravity, any_gravity=True)


def assemble(problem, robot, meas: Measurements, sessions, distance_weight, position_sigma) -> None:
    """The parameter blocks (through the evaluator's layout), the residual blocks and the whitening."""
    # camera data (meas.corners): the pose layout (camera and board frames), the corners' rows
    problem.corners = meas.corners
    problem.has_rotation = meas.pose is not None and meas.corners is None  # rotation rows
    problem.n_markers = meas.n_markers
    point_ids = tuple(np.unique(meas.point_id).tolist()) if problem.fixed_point else ()
    # per pose, the index of its session among layout.sessions
    problem.session_index = meas.session_index
    camera = () if meas.corners is None else tuple(zip(meas.corners.camera.names, meas.corners.camera.units,
                                                       strict=True))[: refined_count(problem.refine_intrinsics)]
    problem.evaluator = KinematicEvaluator(robot, meas.pose is not None, problem.n_markers, point_ids, sessions,
                                           problem.tool_per_session, camera=camera)
    # the joint-space terms (calib.model.jointterms.JointTerms) the layout ends with, or None
    problem.terms = None
    problem.payload, problem.gravity = None, None
    problem.layout = lay = problem.evaluator.layout
    problem.Q = robot.configurations(meas.joint_names, meas.q)
    problem.all_rows = np.arange(len(problem.Q))
    problem.kinematics = CampaignKinematics(problem.evaluator, problem.Q, problem.session_index,
                                            problem.tool_per_session)
    problem.targets = np.asarray(meas.points)
    problem.R_meas = None if not problem.has_rotation else np.asarray(meas.pose)[:, :3, :3]
    problem.point_columns = None
    pairs = []
    if problem.fixed_point:
        problem.markers = np.zeros((len(problem.Q), 1, 3))  # the targets are the fixed points of x
        s0 = lay.point_slice().start
        # per pose, the first column of its fixed point's coordinates
        problem.point_columns = s0 + 3 * np.searchsorted(point_ids, meas.point_id)
        dist = meas.distances if meas.distances is not None else np.zeros((0, 3))
        pairs = [(s0 + 3 * point_ids.index(int(a)), s0 + 3 * point_ids.index(int(b)), float(d),
                  float(distance_weight)) for a, b, d in dist]
        problem.pose_blocks = [FixedPointRows(problem.markers, problem.mask, point_columns=problem.point_columns)]
    elif meas.corners is not None:
        problem.markers = np.asarray(meas.markers)  # the PnP poses' origins: the registration's
        problem.pose_blocks = [CornerRows(meas.corners, lay.camera_indices() if camera else None)]
    else:
        problem.markers = np.asarray(meas.markers)  # N x K x 3, NaN rows not seen
        problem.pose_blocks = [MarkerRows(problem.markers, problem.mask)]
    if problem.has_rotation:
        problem.pose_blocks.append(RotationRows(problem.R_meas))
    # the global rows: known distances between fixed points (and the scale gauge's)
    problem.distances = DistanceRows(pairs)
    problem.markers_seen = ~np.isnan(problem.markers).any(axis=2)  # N x K
    # per pose, which of its stacked rows exist (N x rows per pose)
    problem.row_valid = np.concatenate([b.valid for b in problem.pose_blocks], axis=1)
    # per stacked row of a pose: its kind (position, rotation) and its marker (-1 for rotation rows)
    problem.row_kind = np.concatenate([np.full(b.width, b.kind) for b in problem.pose_blocks])
    problem.row_marker = np.concatenate([b.marker for b in problem.pose_blocks])
    problem.whitening = weights.Whitening(meas.extras, len(meas), problem.mask, problem.n_markers, problem.has_rotation,
                                       position_sigma, robot.reach)
    if meas.corners is not None:
        problem.whitening.weigh_images(meas.corners)


def camera_spec(layout) -> tuple[tuple[str, str], ...]:
    """The camera intrinsics' ``(name, unit)`` of a layout (none without them)."""
    return tuple((layout.names[i].split(".", 1)[1], layout.units[i]) for i in layout.camera_indices())


def check_fixed_point_options(mask: np.ndarray, instrument_T_base, distance_weight: float) -> None:
    if not mask.all():
        raise DataError("fixed-point data constrain all three axes: components must be xyz")
    if instrument_T_base is not None:
        raise DataError("fixed-point data have no instrument: instrument_T_base is the identity")
    if not (np.isfinite(distance_weight) and distance_weight > 0):
        raise DataError(f"distance_weight must be a finite number > 0, got {distance_weight}")


def session_names(measurements: Measurements, fix_base: bool, instrument_T_base) -> tuple[str, ...]:
    """The sessions' names (none without ``measurements.session``); several sessions need their
    instrument frames identified.

    Raises:
        DataError: several sessions with a known instrument frame.
    """
    if measurements.session is None:
        return ()
    names = measurements.session_names
    if len(names) > 1 and (fix_base or instrument_T_base is not None):
        raise DataError("several sessions each have their own instrument frame, identified: fix_base and "
                        "instrument_T_base apply to one session")
    return names


def with_terms(problem, kinds, at: np.ndarray | None = None):
    """``problem`` with the joint-space terms of ``kinds`` as one more parameter block after the
    others (:mod:`calib.model.jointterms`): the same data, registration, gauge and weights, the geometric
    parameters where they were, the terms at 0; which terms are determined is decided at ``at`` (a
    full vector of ``problem``), else at the gauge's perturbed geometry
    (:func:`calib.identification.gauge.terms_gauge`). None when the robot has none of them."""
    from .gauge import terms_gauge

    ext = copy.copy(problem)
    ext.forget()
    ext.rank_cache = {}  # its own: the terms' columns are its own
    add_terms(ext, tuple(kinds), *problem.terms_options, forced=False)
    if ext.terms is None:
        return None
    ext.kinematics.session_base0 = problem.kinematics.session_base0  # the same registrations
    n = len(ext.layout.terms_indices())
    ext.x0 = np.concatenate([problem.x0, np.zeros(n)])
    ext.col_scale = np.concatenate([problem.col_scale, ext.terms.scale(problem.robot.reach)])
    ext.identifiable_terms = terms_gauge(ext, None if at is None else np.concatenate([at, np.zeros(n)]))
    return ext
