"""The assembled identification problem: parameter blocks, residual blocks, whitening, the gauge.

Build, inspect, then solve (:class:`calib.IdentificationProblem`, :mod:`calib.identification`)::

    problem = build_problem(robot, measurements)         # registration + gauge
    problem.names(problem.identifiable), problem.jacobian(y)
    result = problem.solve()

The problem is assembled from parts with one contract each, as Ceres' problems are:

- *parameter blocks* (:mod:`calib.model.layout`): the instrument frame of each session, the joint error
  frames, the tool of each session, the fixed points; their initial values (:mod:`calib.identification.start`);
- *residual blocks* (:mod:`calib.identification.residuals`): the measured axes of the markers (or the fixed
  points), the rotation rows of poses, the known distances; each gives its rows and Jacobian blocks
  from one shared kinematics pass (:mod:`calib.identification.kinematics`);
- *whitening* (:mod:`calib.identification.weights`): one weight per stacked row;
- *the gauge* (:mod:`calib.identification.gauge`): what is solved for (``identifiable``).

Sessions (``measurements.session``, docs/error-model.md, "Sessions"): every session has its own
instrument <- base transform, registered from its own poses (parameters ``base@<s>.*`` beyond the
first session's ``base.*``), the robot's parameters are shared.

Fixed-point data (``measurements.point_id``): nothing is measured; the unknowns are the robot, the
measured point on the tool and one point ``c`` per id in the robot base frame (parameters
``point<id>.x ..``); residual rows ``p_B(q_i) - c_{id(i)}`` (3 per pose) then one row per known
distance. There is no instrument: ``instrument_T_base`` is the identity, not identified (as with
``fix_base``); the gauge of :mod:`calib.identification.gauge` holds the rigid motion and, without a known
distance, the scale (docs/error-model.md, "Fixed-point data").

Residual rows are stacked per pose (every block's rows of the pose, in block order, the missing ones
left out), then the global rows. The unknowns ``y`` of :meth:`~AssembledProblem.residual` and
:meth:`~AssembledProblem.jacobian` are the deviations of the identifiable parameters from their
initial values; joint and base errors enter through exp6, so the Jacobian is Pinocchio's kinematic
regressor times Jexp6 (:mod:`calib.model.evaluator`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .._util.files import vector3
from ..data.measurements import Measurements
from ..exceptions import DataError
from ..model import jointterms
from ..model.jointterms import parse_kinds
from ..model.parametrisation import parse_components
from ..robot import Robot
from . import gauge, weights
from . import rows as rows_
from .assembly import add_terms, assemble, check_fixed_point_options, session_names, terms_loads, with_terms
from .camera import check_camera_options
from .corners import PIXEL
from .handeye import camera_start
from .residuals import POSITION, ROTATION
from .solver import LOSSES
from .solver import fit as _fit
from .start import initial_parameters

if TYPE_CHECKING:
    from ..data.corners import CornerObservations
    from ..model.evaluator import KinematicEvaluator
    from ..model.identifiability import ColumnAnalysis
    from ..model.jointterms import JointTerms
    from ..model.layout import ParameterLayout
    from .kinematics import CampaignKinematics
    from .residuals import DistanceRows
    from .weights import Whitening

#: Default weight of a known-distance row ``w (|c_a - c_b| - d)`` of fixed-point data: a known
#: distance (a machined socket plate, micrometres) counts as a coordinate 10 times more precise
#: than the ball's seating; on the real Panda sockets 10 (and 100) predict held-out distances to
#: 0.22 mm RMS, 1 to 0.38 mm (benchmarks/ball_socket.py, docs/error-model.md).
DISTANCE_WEIGHT = 10.0


class AssembledProblem:
    """A built identification problem: blocks, registration, gauge, residual, Jacobian. Solved by
    :func:`calib.identification.pipeline.solve` (the method ``solve`` of its subclass
    :class:`calib.IdentificationProblem`, what :func:`calib.build_problem` returns).

    Residual rows, per pose: the measured components of every marker seen (predicted minus
    measured [m]) then, for pose data, ``w * log3(R_pred R_meas^T)`` with ``w = position_sigma /
    angular_sigma`` [m/rad], so that every row is in metres of the position noise.

    Args: those of :func:`calib.identification.build_problem`.

    Raises:
        DataError: too few measured values for the identifiable parameters, degenerate data,
            unknown model or loss.
        UnknownJointError: the data's joint names do not match the robot.
    """

    # -- what a problem holds (set by __init__, calib.identification.assembly, .gauge and .weights) --
    # the blocks (assembly): the evaluator whose layout orders x, the configurations, the rows
    evaluator: KinematicEvaluator
    layout: ParameterLayout
    kinematics: CampaignKinematics  # one kinematics pass over the poses (with their sessions)
    Q: np.ndarray  # N x nq configurations
    all_rows: np.ndarray  # the poses' indices 0 .. N-1
    session_index: np.ndarray  # per pose, its session's index among the layout's sessions
    has_rotation: bool  # rotation rows (pose data)
    corners: CornerObservations | None  # camera data: the corners' rows (calib.identification.corners)
    refine_intrinsics: str | bool  # camera data: False, or the intrinsics block ("pinhole", "all")
    n_markers: int
    targets: np.ndarray  # the measured points (N x 3) [m]
    R_meas: np.ndarray | None  # the measured rotations (pose data), N x 3 x 3
    markers: np.ndarray  # N x K x 3 measured markers (NaN: not seen; zeros for fixed points)
    markers_seen: np.ndarray  # N x K
    point_columns: np.ndarray | None  # fixed-point data: per pose, the first column of its point
    pose_blocks: list  # the residual blocks of every pose (calib.identification.residuals)
    distances: DistanceRows  # the global rows (known distances, the scale gauge's)
    row_valid: np.ndarray  # per pose, which of its stacked rows exist (N x rows per pose)
    row_kind: np.ndarray  # per stacked row of a pose: position or rotation
    row_marker: np.ndarray  # per stacked row of a pose: its marker (-1 for rotation rows)
    whitening: Whitening  # one weight per row (calib.identification.weights)
    terms: JointTerms | None  # the joint-space terms the layout ends with
    payload: np.ndarray | None  # N x 4, with terms
    gravity: np.ndarray | None  # [m/s^2], with terms
    # the gauge (calib.identification.gauge): what is solved for
    order: np.ndarray  # the natural reporting order
    solved: np.ndarray  # the complete parametrisation, in the gauge's order
    aliases: np.ndarray  # the exact aliases, never solved for
    analysis: ColumnAnalysis  # the gauge's rank test
    identifiable: np.ndarray  # what is solved for
    unresolved: np.ndarray  # held at the URDF value, its effect carried by what absorbs it
    identifiable_terms: np.ndarray  # the joint-space terms the data determine
    scale_gauge: tuple | None  # fixed-point data without a distance: (id_a, id_b, d0)
    # pose data's noises (calib.identification.weights): given or estimated, None for position data
    position_sigma: float | None
    angular_sigma: float | None
    estimated_sigmas: set[str]  # which of them were estimated

    def __init__(self, robot: Robot, measurements: Measurements, *, components: str = "xyz",
                 fix_base: bool = False, instrument_T_base: pin.SE3 | np.ndarray | None = None,
                 tool_offset: np.ndarray | None = None, rank_tol: float = 1e-9, seed: int = 0,
                 angular_sigma: float | None = None, position_sigma: float | None = None, model: str = "full",
                 prior: float | None = None, loss: str = "linear", drop_outliers: bool = False,
                 folds: int | None = None,
                 distance_weight: float = DISTANCE_WEIGHT, tool_per_session: bool = False, terms=None,
                 payload=None, gravity=None, refine_intrinsics: bool = False) -> None:
        self._cache: tuple | None = None  # the last evaluation with a Jacobian
        self._cache_r: tuple | None = None  # the last residual alone
        #: R of the scaled tangent Jacobian's QR at the last few geometries (calib.identification.gauge.tangent_r)
        self.rank_cache: dict = {}
        #: the reduced models' columns, by model (calib.identification.gauge.model_columns)
        self.reduced_columns: dict[str, np.ndarray] = {}
        #: the last fit (calib.identification.solver.Fit), by :meth:`fit`
        self.last_fit = None
        #: the prior's lever arms [m] per joint and D per parameter (solver.lever_arms, prior_scale), on first use
        self.lever_arms: np.ndarray | None = None
        self.prior_scales: np.ndarray | None = None
        self.position_sigma = self.angular_sigma = None
        self.estimated_sigmas = set()
        #: model evaluations so far (residual, with or without the Jacobian), for the result's nfev
        self.n_evaluations = 0
        self.options = {"model": model, "prior": prior, "loss": loss, "drop_outliers": drop_outliers,
                        "folds": folds, "terms": "auto" if terms is None else parse_kinds(terms)}
        self.robot, self.measurements, self.components = robot, measurements, components
        self.mask = parse_components(components)
        self.seed, self.rank_tol = seed, rank_tol
        #: fixed-point data: the measured point's unknown fixed points are parameters
        self.fixed_point = measurements.point_id is not None
        if self.fixed_point:
            check_fixed_point_options(self.mask, instrument_T_base, distance_weight)
            fix_base = True
        self.fix_base = fix_base
        sessions = session_names(measurements, fix_base, instrument_T_base)
        self.tool_per_session = bool(tool_per_session) and len(sessions) > 1
        check_camera_options(self, refine_intrinsics, fix_base, instrument_T_base, tool_offset)
        assemble(self, robot, measurements, sessions, distance_weight, position_sigma)
        #: the joint-space terms the cross-validation may add (:meth:`with_terms`), and their payload and gravity
        # (none for camera data: a camera's intrinsics errors pass for joint-angle harmonics there, and
        # would hide the fit's misfit; docs/camera.md)
        self.term_candidates = (tuple(jointterms.KINDS) if model == "auto" and terms is None and measurements.corners
                                is None else ())
        self.terms_options = (payload, gravity)
        terms_loads(robot, measurements, payload, gravity)  # refused now rather than after the geometric fits
        if terms is not None and parse_kinds(terms):  # asked for: part of the problem from the start
            add_terms(self, parse_kinds(terms), payload, gravity, forced=True)
        if tool_offset is not None:
            tool_offset = vector3(tool_offset, "tool_offset")
        self.x0 = initial_parameters(self.kinematics, self.layout, self.markers, self.markers_seen, self.mask,
                                     self.R_meas, tool_offset, instrument_T_base, fix_base, self.point_columns)
        # rotations [rad] against translations [m]: rotation columns divided by the reach; a joint
        # term by the reach and its feature's RMS
        self.col_scale = np.where(self.layout.is_rotation, 1.0 / robot.reach, 1.0)
        if self.terms is not None:
            self.col_scale[self.layout.terms_indices()] = self.terms.scale(robot.reach)
        camera_start(self)  # camera data: the robot-world hand-eye of the PnP poses, the intrinsics' scales
        gauge.fix_gauge(self)
        n_rows = int(self.row_valid.sum())
        if n_rows <= len(self.identifiable):
            raise DataError(f"{len(measurements)} poses give {n_rows} measured values, not more than the "
                            f"{len(self.identifiable)} identifiable parameters; measure more poses")
        if model != "auto":
            self.model_columns(model)
        if loss not in LOSSES:
            raise DataError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
        if self.has_rotation:
            weights.estimate_rotation_weight(self, angular_sigma, position_sigma)

    # -- what other modules read ------------------------------------------------------------------
    @property
    def distance_pairs(self) -> list:
        return self.distances.pairs

    @property
    def rotation_weight(self) -> float:
        return self.whitening.rotation_weight

    @property
    def noise_reference(self) -> float | None:
        return self.whitening.noise_reference

    @property
    def base0(self) -> pin.SE3:
        """The first session's registration (what ``base.*`` is around)."""
        return self.kinematics.session_base0[0]

    def session_instrument_T_base(self, x: np.ndarray, s: int) -> pin.SE3:
        """Session ``s``'s instrument <- base transform at ``x`` (0: ``base.*``)."""
        return self.kinematics.instrument_T_base(x, s)

    def names(self, indices: np.ndarray) -> list[str]:
        return [self.layout.names[i] for i in indices]

    def full_parameters(self, y: np.ndarray) -> np.ndarray:
        """Full parameter vector from the identifiable parameters' deviations ``y``."""
        x = self.x0.copy()
        x[self.identifiable] += y
        return x

    # -- the gauge and the tangent Jacobian (calib.identification.gauge) -------------------------------------------
    def model_columns(self, model: str) -> np.ndarray:
        """:func:`calib.identification.gauge.model_columns`."""
        return gauge.model_columns(self, model)

    def with_terms(self, kinds, at: np.ndarray | None = None) -> AssembledProblem | None:
        """This problem with the joint-space terms of ``kinds`` as one more parameter block after the
        others (:func:`calib.identification.assembly.with_terms`), decided at ``at`` (a full vector of this problem:
        where the complete fit stands), else at the gauge's perturbed geometry; None when the robot
        has none of them (no revolute joint, no inertia)."""
        return with_terms(self, kinds, at)

    def term_columns(self, kinds) -> np.ndarray:
        """The joint-space terms of ``kinds`` the data determine (:attr:`identifiable_terms`), as
        indices into x."""
        if self.terms is None:
            return np.zeros(0, int)
        mine = self.layout.terms_indices()[self.terms.of_kinds(kinds)]
        return np.array([i for i in self.identifiable_terms if i in set(mine.tolist())], int)

    def rank_test(self, x: np.ndarray, **options):
        """:func:`calib.identification.gauge.rank_test`."""
        return gauge.rank_test(self, x, **options)

    def tangent_r(self, x: np.ndarray) -> np.ndarray:
        """:func:`calib.identification.gauge.tangent_r`."""
        return gauge.tangent_r(self, x)

    def stacked_r(self, block, rows: np.ndarray | None = None) -> np.ndarray:
        """:func:`calib.identification.gauge.stacked_r`."""
        return gauge.stacked_r(self, block, rows)

    def tangent_jacobian(self, x: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """:func:`calib.identification.gauge.tangent_jacobian`."""
        return gauge.tangent_jacobian(self, x, rows)

    def tangent_to_coordinates(self, J: np.ndarray, x: np.ndarray, inverse: bool = False) -> np.ndarray:
        """:func:`calib.identification.gauge.tangent_to_coordinates`."""
        return gauge.tangent_to_coordinates(self, J, x, inverse)

    # -- evaluation -----------------------------------------------------------------------------
    def stack(self, x, p, R, Jp, Jr, rows, jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """The whitened residual and (with ``jacobian``) Jacobian of the poses ``rows``' valid rows,
        then the global rows, from the kinematics pass ``(p, R, Jp, Jr)`` at ``x``."""
        n = len(rows)
        J = None
        if jacobian:  # each block's residual and Jacobian together (pose data: one rotation log for both)
            both = [b.residual_and_jacobian(x, p, R, Jp, Jr, rows) for b in self.pose_blocks]
            parts, J = [r for r, _ in both], _join([Jb for _, Jb in both], n)
        else:
            parts = [b.residual(x, p, R, rows) for b in self.pose_blocks]
        d = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)
        W = self.pose_row_weights(rows)
        if W is not None:
            d = d * W
        valid = self.row_valid[rows]
        if J is not None and W is not None:
            J *= W[:, :, None]
        if valid.all():
            r, J = np.nan_to_num(d.reshape(-1)), None if J is None else J.reshape(-1, J.shape[-1])
        else:
            r, J = np.nan_to_num(d[valid]), None if J is None else J[valid]
        if len(self.distances):
            rd, Jd = self.distances.rows(x, None if J is None else self.layout.size)
            r = np.concatenate([r, rd])
            J = None if J is None else np.vstack([J, Jd])
        return r, J

    def pose_row_weights(self, rows: np.ndarray) -> np.ndarray | None:
        """Per pose of ``rows`` and stacked row, its weight (:mod:`calib.identification.weights`); None when every
        row weighs 1."""
        if self.whitening.ones and not self.has_rotation:
            return None
        parts = [self.whitening.block_weights(b.kind, b.width, rows) for b in self.pose_blocks]
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)

    def evaluate(self, x: np.ndarray, rows: np.ndarray, jacobian: bool = True, joints: bool = True) -> tuple:
        """Data residual and full-parameter Jacobian (None unless ``jacobian``) at ``x`` for the
        given poses; ``joints=False``: the joint columns are left zero (no regressor: for fits of
        the other parameters). The last evaluation is cached (a solver asks for the residual and
        the Jacobian at the same x)."""
        c = self._cache
        if (c is not None and c[0] is rows and np.array_equal(c[1], x)
                and (not jacobian or c[3] is not None and (c[4] or not joints))):
            return c[2], c[3]
        if not jacobian:  # kept apart: a residual alone never evicts the last Jacobian
            c = self._cache_r
            if c is not None and c[0] is rows and np.array_equal(c[1], x):
                return c[2], None
            self.n_evaluations += 1
            r = self.stack(x, *self.kinematics.measure(x, rows, jacobian=False), rows, jacobian=False)[0]
            self._cache_r = (rows, np.array(x, copy=True), r)
            return r, None
        self._cache = None  # free the last Jacobian before computing the next one
        self.n_evaluations += 1
        r, J = self.stack(x, *self.kinematics.measure(x, rows, jacobian=True, joints=joints), rows)
        self._cache = (rows, np.array(x, copy=True), r, J, joints)
        return r, J

    def forget(self) -> None:
        """Drop the cached last evaluations (a Jacobian is N x P)."""
        self._cache = self._cache_r = None

    def residual(self, y: np.ndarray) -> np.ndarray:
        """Predicted minus measured, measured rows stacked per pose [m] (identifiable ``y``)."""
        return self.evaluate(self.full_parameters(y), self.all_rows, jacobian=False)[0]

    def jacobian(self, y: np.ndarray) -> np.ndarray:
        """d residual / d y (analytic, from Pinocchio's regressor)."""
        return self.evaluate(self.full_parameters(y), self.all_rows)[1][:, self.identifiable]

    def full_jacobian(self, x: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """d residual / d x for the full parameter vector at ``x`` ((rows) x P)."""
        self._cache = None
        return self.evaluate(x, self.all_rows if rows is None else np.asarray(rows))[1]

    # -- rows and errors --------------------------------------------------------------------------
    def errors(self, x: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Per pose: position error [m] (RMS over the markers seen of the distance over the
        measured axes) and, for pose data, rotation error angle [rad]."""
        rows = self.all_rows if rows is None else rows
        p, R, _, _ = self.kinematics.measure(x, rows, jacobian=False)
        by_kind = {b.kind: b.errors(x, p, R, rows) for b in self.pose_blocks}
        return by_kind.get(POSITION, by_kind.get(PIXEL)), by_kind.get(ROTATION)  # camera data: per image [px]

    def rows_by_kind(self, r: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Split stacked residual rows into (position rows, rotation rows)."""
        rot = rows_.row_layout(self, rows)[2]
        return r[~rot], r[rot]

    def reestimate_rotation_weight(self, x: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> bool:
        """:func:`calib.identification.weights.reestimate_rotation_weight`."""
        return weights.reestimate_rotation_weight(self, x, cols, rows)

    # -- fitting (calib.identification.solver) -------------------------------------------------------------------
    def fit(self, cols: np.ndarray, prior: float = 0.0, rows: np.ndarray | None = None, **options) -> np.ndarray:
        """:func:`calib.identification.solver.fit` of this problem; returns the full parameter vector and keeps
        the :class:`calib.identification.solver.Fit` in ``self.last_fit``."""
        self.last_fit = _fit(self, cols, prior, rows, **options)
        return self.last_fit.x


def _join(parts: list[np.ndarray], n: int) -> np.ndarray:
    """The residual blocks' Jacobians (n x width_b x P each) side by side: the pass's one array of
    every row when they are consecutive views of it (no copy), else a new array."""
    if len(parts) == 1:
        return parts[0]
    whole = parts[0].base
    width = sum(J.shape[1] for J in parts)
    if whole is not None and all(J.base is whole for J in parts) and whole.shape == (n, width, parts[0].shape[2]):
        return whole
    return np.concatenate(parts, axis=1)
