"""The identification problem: data, registration, parametrisation and gauge, residual, Jacobian.

Build, inspect, then solve (:mod:`calib.identification`)::

    problem = build_problem(robot, measurements)         # registration + gauge
    problem.names(problem.identifiable), problem.jacobian(y)
    result = problem.solve()

Parametrisation and gauge (docs/error-model.md, "Gauge"):

- :attr:`IdentificationProblem.solved` is the *complete* parametrisation
  (:func:`calib.parametrisation.structural_parameters`): every parameter but the exact aliases that
  hold at every geometry, so that the model can represent the real robot.
- Some combinations of the complete set still have no effect on any measurement: a motion of the
  second joint's frame that commutes with the first joint's motion is a constant motion of the
  instrument; a joint the campaign never moved merges with the next frame; with ``xy`` data the
  instrument's z does nothing. They are found by an order-preserving rank test of the Jacobian at
  a randomly perturbed geometry (so that only dependencies holding at every geometry count, not
  those of exactly parallel nominal axes), with the columns in the natural priority order:
  instrument frame first. The parameters kept are :attr:`IdentificationProblem.identifiable`,
  the only ones ever solved for; the others (:attr:`~IdentificationProblem.unresolved`) stay at
  their nominal value and their effect is carried by what absorbs them. So the instrument frame
  carries every motion indistinguishable from moving the instrument, and the joint origins of the
  calibrated URDF are right in the robot's own base frame: the solution is the one the convention
  names, not the solver's path.

The unknowns ``y`` of :meth:`residual` and :meth:`jacobian` are the deviations of the identifiable
parameters from their initial values; joint and base errors enter through exp6, so the Jacobian is
Pinocchio's kinematic regressor times Jexp6 (:mod:`calib.errormodel`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .errormodel import KinematicEvaluator, rotation_error_jacobians, rotation_errors
from .exceptions import DataError
from .identifiability import ColumnAnalysis, analyse_columns, gauge_columns
from .inputs import vector3
from .measurements import Measurements
from .parametrisation import gauge_order, parse_components, priority_order, structural_parameters
from .registration import kabsch
from .robot import Robot
from .solver import LOSSES
from .solver import fit as _fit

#: Size of the random perturbation of the geometry for the rank test [m] and [rad].
PERTURBATION = 1e-2
#: Relative tolerance of "dependent at the nominal geometry": URDFs write pi/2 to 9 or 10 digits,
#: so their parallel axes are parallel to ~1e-9 only.
NOMINAL_TOL = 1e-6
#: Poses per block of the block-wise QR (:meth:`IdentificationProblem.stacked_r`).
CHUNK = 8192
#: Candidate models (:meth:`IdentificationProblem.model_columns`).
MODELS = ("full", "offsets", "base-tool")
#: Default weight of a known-distance row ``w (|c_a - c_b| - d)`` of fixed-point data: a known
#: distance (a machined socket plate, micrometres) counts as a coordinate 10 times more precise
#: than the ball's seating; on the real Panda sockets 10 (and 100) predict held-out distances to
#: 0.22 mm RMS, 1 to 0.38 mm (benchmarks/ball_socket.py, docs/error-model.md).
DISTANCE_WEIGHT = 10.0
#: Weight of the scale convention's row without a known distance (a constraint in all but name:
#: the cost gained by shrinking is of the order of the noise).
SCALE_GAUGE_WEIGHT = 1e3


def _tool_rotation(R_pred: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """The measured frame's orientation on the tool link in closed form (chordal mean): log3 of the
    rotation R_t maximising sum_i tr(R_t^T R_pred_i^T R_meas_i), R_pred the frames predicted with
    no tool rotation (N x 3 x 3)."""
    U, _, Vt = np.linalg.svd(np.einsum("nba,nbc->ac", R_pred, R_meas))
    return pin.log3(U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt)


class IdentificationProblem:
    """A built identification problem: data, registration, gauge, residual, Jacobian.

    Residual rows, per pose: the measured components of every marker seen (predicted minus
    measured [m]) then, for pose data, ``w * log3(R_pred R_meas^T)`` with ``w = position_sigma /
    angular_sigma`` [m/rad], so that every row is in metres of the position noise.

    Args:
        robot: the nominal robot.
        measurements: the campaign: points (N x 3), markers (N x K x 3, NaN rows masked) or poses.
        components: measured axes of the instrument used, e.g. ``"xy"`` for planar data.
        fix_base: the instrument frame is known (``instrument_T_base``, default identity) and not
            identified; joint 1's error frame then becomes identifiable.
        instrument_T_base: initial (or, with ``fix_base``, known) instrument <- base transform.
            Default: closed-form registration of the nominal model's points to the measured ones.
        tool_offset: initial measured point in the tool link frame [m] (default: its origin).
        rank_tol: relative tolerance of the identifiability test.
        seed: seed of the random geometry perturbation used by the rank test.
        angular_sigma: noise of the measured orientation [rad] (pose data; default: estimated).
        position_sigma: noise of the measured position [m] (pose data; default: estimated). Only
            their ratio matters: it weighs rotation residuals against position residuals.
        model, prior, loss, drop_outliers: what :meth:`solve` does when called without them.
            ``model="auto"`` chooses the model and the prior by ``folds``-fold cross-validation
            (:func:`calib.selection.select_model`); the API default is ``"full"`` (the complete
            model, what precise data need), the command line's is ``"auto"``.
        folds: K of the cross-validation.
        distance_weight: fixed-point data: weight w of the known-distance rows ``w (|c_a - c_b| -
            d)`` (position noise over the distance's; default :data:`DISTANCE_WEIGHT`).
        tool_per_session: with several sessions (``measurements.session``), every session has its
            own tool parameters too (a different probe mount), not only its own instrument frame.

    Sessions (``measurements.session``, docs/error-model.md, "Sessions"): every session has its
    own instrument <- base transform, registered from its own poses (parameters ``base@<s>.*``
    beyond the first session's ``base.*``), the robot's parameters are shared; a pose's residual
    uses its session's transform (:meth:`_measure`).

    Fixed-point data (``measurements.point_id``): nothing is measured; the unknowns are the robot,
    the measured point on the tool and one point ``c`` per id in the robot base frame (parameters
    ``point<id>.x ..``); residual rows ``p_B(q_i) - c_{id(i)}`` (3 per pose) then one row per known
    distance. There is no instrument: ``instrument_T_base`` is the identity, not identified (as with
    ``fix_base``). The rigid motion of robot and points together is the points' (joint 1 keeps its
    URDF placement, :meth:`_fixed_point_gauge`); without a known distance the scale is held by the
    convention of :attr:`scale_gauge` (docs/error-model.md, "Fixed-point data").

    Raises:
        DataError: too few measured values for the identifiable parameters, degenerate data,
            unknown model or loss.
        UnknownJointError: the data's joint names do not match the robot.
    """

    def __init__(
        self,
        robot: Robot,
        measurements: Measurements,
        *,
        components: str = "xyz",
        fix_base: bool = False,
        instrument_T_base: pin.SE3 | np.ndarray | None = None,
        tool_offset: np.ndarray | None = None,
        rank_tol: float = 1e-9,
        seed: int = 0,
        angular_sigma: float | None = None,
        position_sigma: float | None = None,
        model: str = "full",
        prior: float | None = None,
        loss: str = "linear",
        drop_outliers: bool = False,
        folds: int = 5,
        distance_weight: float = DISTANCE_WEIGHT,
        tool_per_session: bool = False,
    ) -> None:
        self._cache: tuple | None = None  # the last evaluation with a Jacobian
        self._cache_r: tuple | None = None  # the last residual alone
        #: model evaluations so far (residual, with or without the Jacobian), for the result's nfev
        self.n_evaluations = 0
        self.options = {"model": model, "prior": prior, "loss": loss, "drop_outliers": drop_outliers,
                        "folds": folds}
        self.robot = robot
        self.measurements = measurements
        self.components = components
        self.mask = parse_components(components)
        #: fixed-point data: the measured point's unknown fixed points are parameters
        self.fixed_point = measurements.point_id is not None
        if self.fixed_point:
            if not self.mask.all():
                raise DataError("fixed-point data constrain all three axes: components must be xyz")
            if instrument_T_base is not None:
                raise DataError("fixed-point data have no instrument: instrument_T_base is the identity")
            if not (np.isfinite(distance_weight) and distance_weight > 0):
                raise DataError(f"distance_weight must be a finite number > 0, got {distance_weight}")
            fix_base = True
        self.fix_base = fix_base
        self.has_rotation = measurements.pose is not None
        self.n_markers = measurements.n_markers
        point_ids = tuple(np.unique(measurements.point_id).tolist()) if self.fixed_point else ()
        sessions = self._check_sessions(measurements, fix_base, instrument_T_base)
        self.tool_per_session = bool(tool_per_session) and len(sessions) > 1
        self.evaluator = KinematicEvaluator(robot, self.has_rotation, self.n_markers, point_ids, sessions,
                                            self.tool_per_session)
        self.layout = self.evaluator.layout
        lay = self.layout
        self.Q = robot.configurations(measurements.joint_names, measurements.q)
        self.all_rows = np.arange(len(self.Q))
        self.markers = np.asarray(measurements.markers)  # N x K x 3, NaN rows not seen
        if self.fixed_point:
            self.markers = np.zeros((len(self.Q), 1, 3))  # replaced by the points of x (_targets)
            #: per pose, the first column of its fixed point's coordinates
            self.point_columns = lay.point_slice().start + 3 * np.searchsorted(point_ids, measurements.point_id)
            dist = measurements.distances if measurements.distances is not None else np.zeros((0, 3))
            #: known distances: (column of c_a, column of c_b, d [m]) rows
            self.distance_pairs = [(lay.point_slice().start + 3 * point_ids.index(int(a)),
                                    lay.point_slice().start + 3 * point_ids.index(int(b)), float(d),
                                    float(distance_weight))
                                   for a, b, d in dist]
        else:
            self.distance_pairs = []
        self.targets = np.asarray(measurements.points)
        self.R_meas = None if not self.has_rotation else np.asarray(measurements.pose)[:, :3, :3]
        seen = ~np.isnan(self.markers).any(axis=2)  # N x K
        # per pose, a fixed-size row block: K x (measured axes), then 3 rotation rows
        k = int(self.mask.sum())
        self.row_valid = np.concatenate(
            [np.repeat(seen, k, axis=1), np.ones((len(measurements), 3 if self.has_rotation else 0), bool)], axis=1
        )
        self.rotation_weight = robot.reach  # until estimated: rad against m through the reach
        self._set_measurement_weights(position_sigma)

        self.x0 = np.zeros(lay.size)
        if tool_offset is not None:
            tool_offset = vector3(tool_offset, "tool_offset")
            for m in range(self.n_markers):
                self.x0[lay.marker_slice(m)] = tool_offset
        self.evaluator.set_parameters(self.x0, pin.SE3.Identity())
        if instrument_T_base is not None:
            T = instrument_T_base
            self.base0 = pin.SE3(T) if isinstance(T, pin.SE3) else pin.SE3(np.asarray(T, dtype=float))
        elif fix_base:
            self.base0 = pin.SE3.Identity()
        else:
            p_base = self.evaluator.measure(self.Q, jacobian=False)[0]
            self.base0 = self._register(p_base, seen)
        if fix_base or instrument_T_base is not None:
            self.session_base0 = [self.base0]
        if len(lay.sessions) > 1:
            self._start_sessions()
        elif self.has_rotation:
            # the measured frame's orientation on the tool link: closed form (chordal mean)
            self.evaluator.set_parameters(self.x0, self.base0)
            R_pred = self.evaluator.measure(self.Q, jacobian=False)[1]
            self.x0[lay.tool_rotation_slice()] = _tool_rotation(R_pred, self.R_meas)
        if self.fixed_point:
            # each fixed point starts at the mean of the nominal model's points of its poses
            p_base = self.evaluator.measure(self.Q, jacobian=False)[0][:, 0]
            for c in np.unique(self.point_columns):
                self.x0[c : c + 3] = p_base[self.point_columns == c].mean(axis=0)

        # rotations [rad] against translations [m]: rotation columns divided by the reach
        self.col_scale = np.where(lay.is_rotation, 1.0 / robot.reach, 1.0)
        order = priority_order(lay, robot, fix_base)
        #: every estimable parameter in the natural reporting order
        self.order = order
        # fixed-point data: the complete set of position data with an instrument frame (joint 1's
        # error frame is the instrument's), the fixed points in place of that frame
        with_instrument = fix_base and not self.fixed_point
        complete = set(structural_parameters(lay, robot, with_instrument).tolist()) - (
            set(range(6)) if self.fixed_point else set())
        #: the complete parametrisation, in the gauge's order (:func:`calib.parametrisation.gauge_order`)
        self.solved = np.array([i for i in gauge_order(lay, robot, with_instrument) if i in complete], int)
        #: exact aliases, never solved for (held at their initial values)
        self.aliases = np.array([i for i in order if i not in complete], int)
        self.seed, self.rank_tol = seed, rank_tol
        if not self.fixed_point:
            #: the gauge: rank test of the complete set at a perturbed geometry (module docstring)
            self.analysis = self.rank_test(self.x0, seed=seed, tol=rank_tol, gauge=True)
            #: the parameters solved for: the complete set less what has no effect on the data
            self.identifiable = self.solved[self.analysis.kept]
            #: complete-set parameters the data determine only in combination with identifiable ones
            self.unresolved = self.solved[self.analysis.dependent]
        else:
            self._fixed_point_gauge()
        #: fixed-point data without a known distance: the scale convention, ``(id_a, id_b, d0)``: the
        #: distance between the two fixed points farthest apart is held at its value under the URDF,
        #: d0 [m], by a row of weight :data:`SCALE_GAUGE_WEIGHT` (None otherwise)
        self.scale_gauge = None
        if self.fixed_point and not self.distance_pairs:
            ids = lay.point_ids
            c = self.x0[lay.point_slice()].reshape(-1, 3)
            dd = np.linalg.norm(c[:, None] - c[None], axis=2)
            a, b = np.unravel_index(int(np.argmax(dd)), dd.shape)
            self.scale_gauge = (ids[a], ids[b], float(dd[a, b]))
            s0 = lay.point_slice().start
            self.distance_pairs = [(s0 + 3 * int(a), s0 + 3 * int(b), float(dd[a, b]), SCALE_GAUGE_WEIGHT)]
            self._tangent_r = {}  # the gauge's rank tests were made without this row
        n_rows = int(self.row_valid.sum())
        if n_rows <= len(self.identifiable):
            raise DataError(
                f"{len(measurements)} poses give {n_rows} measured values, not more than the "
                f"{len(self.identifiable)} identifiable parameters; measure more poses"
            )
        if model != "auto":
            self.model_columns(model)
        if loss not in LOSSES:
            raise DataError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
        if self.has_rotation:
            self._set_rotation_weight(angular_sigma, position_sigma)

    def _fixed_point_gauge(self) -> None:
        """The gauge of fixed-point data (docs/error-model.md, "Fixed-point data"). A rigid motion of
        the robot together with its fixed points leaves every residual's length unchanged but, at a
        nonzero residual, not the residual itself (it turns it), so a rank test of this Jacobian
        does not see the rotations. The rank test is therefore made as for position data with an
        instrument frame, whose twist is that rigid motion: the instrument's six columns first, then
        the tool and the joints (:func:`calib.parametrisation.gauge_order`); what depends on them
        (joint 1's error frame, joint 2's components along joint 1's axis, ...) is held at its URDF
        value. The fixed points are then solved with what is kept, and a second rank test with
        their columns first holds whatever else the points absorb."""
        pts = np.arange(self.layout.point_slice().start, self.layout.size)
        rest = np.array([i for i in self.solved if i not in set(pts.tolist())], int)
        cols = np.concatenate([np.arange(6), rest])
        an = self.rank_test(self.x0, seed=self.seed, tol=self.rank_tol, gauge=True, columns=cols)
        kept, dep = cols[an.kept], cols[an.dependent]
        cand = np.concatenate([pts, kept[kept >= 6]])
        an2 = self.rank_test(self.x0, seed=self.seed, tol=self.rank_tol, gauge=True, columns=cand)
        self.analysis = an
        self.identifiable = cand[an2.kept]
        self.unresolved = np.array([i for i in self.solved if i not in set(self.identifiable.tolist())], int)
        del dep

    # -- sessions (docs/error-model.md, "Sessions") ----------------------------------------------
    def _check_sessions(self, measurements: Measurements, fix_base: bool, instrument_T_base) -> tuple[str, ...]:
        """The sessions' names (none without ``measurements.session``); several sessions need
        their instrument frames identified."""
        #: per pose, the index of its session among ``layout.sessions``
        self.session_index = measurements.session_index
        if measurements.session is None:
            return ()
        names = measurements.session_names
        if len(names) > 1 and (fix_base or instrument_T_base is not None):
            raise DataError("several sessions each have their own instrument frame, identified: fix_base and "
                            "instrument_T_base apply to one session")
        return names

    def _register(self, p_base: np.ndarray, seen: np.ndarray) -> pin.SE3:
        """Closed-form registration of the nominal points ``p_base`` (N x K x 3, base frame) to the
        measured ones, per session: keeps every session's in :attr:`session_base0` and returns the
        first session's."""
        #: per session, the registration its instrument twist ``base@<s>.*`` is around
        self.session_base0 = []
        for s in range(max(len(self.layout.sessions), 1)):
            ok = seen & (self.session_index == s)[:, None]
            self.session_base0.append(kabsch(p_base[ok], self.markers[ok], self.mask))
        return self.session_base0[0]

    def _start_sessions(self) -> None:
        """Initial tool parameters of every session: the first session's; for pose data the measured
        frame's orientation on the tool link by the chordal mean of each session's (one for all
        without ``tool_per_session``)."""
        lay = self.layout
        for s in range(1, len(lay.sessions)):
            self.x0[lay.session_tool(s)] = self.x0[lay.session_tool(0)]
        if not self.has_rotation:
            return
        R_pred = self._measure(self.x0, self.all_rows, jacobian=False)[1]
        groups = [self.session_index == s for s in range(len(lay.sessions))] if self.tool_per_session else \
            [np.ones(len(self.Q), bool)]
        rot = lay.tool_rotation_slice()
        for s, at in enumerate(groups):
            self.x0[lay.session_tool(s)[rot.start - lay.tool_slice().start:][:3]] = _tool_rotation(R_pred[at],
                                                                                                 self.R_meas[at])

    def session_instrument_T_base(self, x: np.ndarray, s: int) -> pin.SE3:
        """Session ``s``'s instrument <- base transform at ``x`` (0: ``base.*``)."""
        return self.session_base0[s] * pin.exp6(x[self.layout.session_base(s)])

    def _measure(self, x: np.ndarray, rows: np.ndarray, *, jacobian: bool = True, tangent: bool = False,
                 joints: bool = True) -> tuple:
        """:meth:`calib.errormodel.KinematicEvaluator.measure` of the poses ``rows`` at ``x``, every
        session's poses with its own instrument frame (and tool): the evaluator is given the session's
        parameters in the places of the first session's, and the Jacobian columns it returns for
        those are the session's own (the first session's are zero on its rows)."""
        lay = self.layout
        if len(lay.sessions) < 2:
            self.evaluator.set_parameters(x, self.base0)
            return self.evaluator.measure(self.Q[rows], tangent=tangent, jacobian=jacobian, joints=joints)
        rows = np.asarray(rows)
        sess = self.session_index[rows]
        N, K, P = len(rows), self.n_markers, lay.size
        p = np.empty((N, K, 3))
        R = np.empty((N, 3, 3)) if self.has_rotation else None
        Jp = np.empty((N, K, 3, P)) if jacobian else None
        Jr = np.empty((N, 3, P)) if jacobian and self.has_rotation else None
        own_base, own_tool = lay.session_base(0), lay.session_tool(0)
        for s in np.unique(sess):
            at = np.flatnonzero(sess == s)
            base, tool = lay.session_base(s), lay.session_tool(s)
            xs = np.array(x, dtype=float, copy=True)
            xs[own_base], xs[own_tool] = x[base], x[tool]
            self.evaluator.set_parameters(xs, self.session_base0[s])
            ps, Rs, Jps, Jrs = self.evaluator.measure(self.Q[rows[at]], tangent=tangent, jacobian=jacobian,
                                                      joints=joints)
            p[at] = ps
            if R is not None:
                R[at] = Rs
            if not jacobian:
                continue
            for J in (Jps, Jrs):
                if J is None or s == 0:
                    continue
                J[..., base] = J[..., own_base]
                J[..., own_base] = 0.0
                if self.tool_per_session:
                    J[..., tool] = J[..., own_tool]
                    J[..., own_tool] = 0.0
            Jp[at] = Jps
            if Jr is not None:
                Jr[at] = Jrs
        return p, R, Jp, Jr

    # -- inspection -----------------------------------------------------------------------------
    def names(self, indices: np.ndarray) -> list[str]:
        return [self.layout.names[i] for i in indices]

    def full_parameters(self, y: np.ndarray) -> np.ndarray:
        """Full parameter vector from the identifiable parameters' deviations ``y``."""
        x = self.x0.copy()
        x[self.identifiable] += y
        return x

    def model_columns(self, model: str) -> np.ndarray:
        """Parameters (indices into x) free in a candidate model (priority order).

        - ``"full"``: the gauge-fixed complete parametrisation :attr:`identifiable`;
        - ``"base-tool"``: the instrument frame (unless ``fix_base``; for fixed-point data, the
          fixed points) and the tool parameters;
        - ``"offsets"``: base-tool plus one offset per joint of the chain: rotation about a
          revolute joint's own axis (translation along a prismatic one), in its error frame, for
          every joint after the first (the first one's is the base's, unless ``fix_base``) and
          before the last (the last one's moves exactly into the tool point or frame).

        Every candidate is restricted to what the data can determine: :attr:`identifiable` for
        the complete set; for the reduced ones, whose joints keep their nominal alignments, the
        gauge's rank test at the nominal geometry itself (on the seed's SCARA, whose axes are
        exactly parallel, the tool's height is the instrument's z), so no candidate has a
        direction the data cannot see.

        Raises:
            DataError: unknown model name.
        """
        lay = self.layout
        # fixed points first: they, not joint 1, carry the rigid motion of robot and points
        base = list(range(lay.point_slice().start, lay.size)) + (
            [] if self.fix_base else lay.instrument_parameters().tolist())
        tool = lay.tool_parameters().tolist()
        if model == "full":
            return self.identifiable.copy()
        if model == "base-tool":
            cols = np.array(base + tool, int)
        elif model == "offsets":
            offs = []
            for k, j in enumerate(self.robot.chain):
                # joint 1's offset is the instrument's (or, for fixed-point data, the rotation of the
                # robot and the points together: the base-placement gauge); the last's is the tool's
                if (k == 0 and (not self.fix_base or self.fixed_point)) or k == len(self.robot.chain) - 1:
                    continue
                a = int(np.argmax(np.abs(j.axis)))
                offs.append(lay.joint_slice(k).start + (a if j.kind == "prismatic" else 3 + a))
            cols = np.array(base + offs + tool, int)
        else:
            raise DataError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
        if not hasattr(self, "_reduced"):
            self._reduced = {}
        if model not in self._reduced:
            an = self.rank_test(self.x0, columns=cols, gauge=True, perturb=False, tol=NOMINAL_TOL)
            self._reduced[model] = cols[an.kept]
        return self._reduced[model].copy()

    def rank_test(
        self,
        x: np.ndarray,
        *,
        seed: int | None = None,
        tol: float | None = None,
        perturb: bool = True,
        columns: np.ndarray | None = None,
        rows: np.ndarray | None = None,
        gauge: bool = False,
    ) -> ColumnAnalysis:
        """Rank test of ``columns`` (default: the complete set), scaled, in tangent directions
        (exact aliases exact), at a geometry randomly perturbed by :data:`PERTURBATION` around
        ``x`` (default) or exactly at ``x`` (``perturb=False``): order-preserving
        (:func:`calib.identifiability.analyse_columns`), or with ``gauge`` the choice of held
        columns that does not depend on the perturbation (:func:`~calib.identifiability.gauge_columns`)."""
        cols = self.solved if columns is None else np.asarray(columns, int)
        rng = np.random.default_rng(self.seed if seed is None else seed)
        x = np.array(x, dtype=float, copy=True)
        if perturb:
            x[self.solved] += PERTURBATION * rng.standard_normal(len(self.solved))
        if rows is None:
            W = self.tangent_r(x)[:, cols]
        else:
            W = self.stacked_r(lambda chunk: self.tangent_jacobian(x, chunk)[:, cols] * self.col_scale[cols], rows)
        return (gauge_columns if gauge else analyse_columns)(W, self.rank_tol if tol is None else tol)

    def tangent_r(self, x: np.ndarray) -> np.ndarray:
        """R (P x P) of a QR of the scaled tangent Jacobian (:meth:`tangent_jacobian` times
        :attr:`col_scale`) at ``x`` over every pose, kept for the last few geometries: R[:, cols]
        has the Gram matrix of J[:, cols], so the rank tests of every candidate model and the
        natural report at one geometry share one kinematics pass."""
        key = (np.asarray(x, float).tobytes(), getattr(self, "rotation_weight", None))
        cache = self.__dict__.setdefault("_tangent_r", {})
        if key not in cache:
            if len(cache) >= 4:
                cache.pop(next(iter(cache)))
            x = np.array(x, dtype=float, copy=True)
            cache[key] = self.stacked_r(lambda chunk: self.tangent_jacobian(x, chunk) * self.col_scale)
        return cache[key]

    def stacked_r(self, block, rows: np.ndarray | None = None) -> np.ndarray:
        """R of a QR of the matrix stacked from ``block(chunk)`` over chunks of :data:`CHUNK` poses
        of ``rows`` (default all): what a rank test or a projection needs of an N-row matrix
        (column inner products), in O(CHUNK p) memory. ``block`` returns the rows of its poses as
        :meth:`evaluate` stacks them, so for fixed-point data followed by the known-distance rows:
        those are kept once, with the last chunk."""
        rows = self.all_rows if rows is None else np.asarray(rows)
        R = None
        extra = len(self.distance_pairs) if self.fixed_point else 0  # rows every block ends with
        for s in range(0, max(len(rows), 1), CHUNK):
            B = block(rows[s : s + CHUNK])
            if extra and s + CHUNK < len(rows):
                B = B[:-extra]  # fixed-point data: the known-distance rows once, with the last chunk
            R = B if R is None else np.vstack([R, B])
            if R.shape[0] > R.shape[1]:
                R = np.linalg.qr(R, mode="r")
        return R

    # -- evaluation -----------------------------------------------------------------------------
    def tangent_jacobian(self, x: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Jacobian at ``x`` (all parameters) with base and joint columns in tangent directions
        (twists on the current placements, no exp6 chain rule): the directions in which exact
        aliases are exact at every geometry."""
        rows = self.all_rows if rows is None else np.asarray(rows)
        return self._stack(*self._measure(x, rows, tangent=True), rows)[1]

    def tangent_to_coordinates(self, J: np.ndarray, x: np.ndarray, inverse: bool = False) -> np.ndarray:
        """Columns of a Jacobian at ``x`` (... x P) mapped from tangent directions to the
        coordinates x (the exp6 chain rule: every instrument twist's and joint error's 6 columns
        times ``Jexp6`` of its coordinates), or back with ``inverse``; a new array. The mapping is
        linear in the columns, so it serves J itself or R of its QR."""
        lay = self.layout
        out = np.array(J, dtype=float, copy=True)
        blocks = [lay.session_base(s) for s in range(max(len(lay.sessions), 1))]
        blocks += [np.arange(lay.joint_slice(k).start, lay.joint_slice(k).stop) for k in range(lay.n_joints)]
        for b in blocks:
            M = pin.Jexp6(x[b])
            out[..., b] = out[..., b] @ (np.linalg.inv(M) if inverse else M)
        return out

    def _targets(self, rows: np.ndarray) -> np.ndarray:
        """What the poses' points should be (N x K x 3): the measurements, or for fixed-point data
        the fixed points of the parameters last set."""
        if not self.fixed_point:
            return self.markers[rows]
        c = self.point_columns[rows][:, None] + np.arange(3)
        return self.evaluator.parameters[c][:, None, :]

    def _distance_rows(self, jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Known-distance rows ``w (|c_a - c_b| - d)`` [m] and their Jacobian (K x P), from the
        parameters last set: d/dc_a = w u^T, d/dc_b = -w u^T, u the unit vector from c_b to c_a."""
        x = self.evaluator.parameters
        r = np.empty(len(self.distance_pairs))
        J = np.zeros((len(r), self.layout.size)) if jacobian else None
        for k, (a, b, d, w) in enumerate(self.distance_pairs):
            v = x[a : a + 3] - x[b : b + 3]
            n = float(np.linalg.norm(v))
            r[k] = w * (n - d)
            if jacobian:
                u = v / max(n, 1e-300)
                J[k, a : a + 3], J[k, b : b + 3] = w * u, -w * u
        return r, J

    def _stack(self, p, R, Jp, Jr, rows) -> tuple[np.ndarray, np.ndarray]:
        """Residual vector and Jacobian (all parameters) of the given poses' valid rows (then, for
        fixed-point data, the known-distance rows)."""
        if self.fixed_point:
            r, J = self._stack_poses(p, R, Jp, Jr, rows)
            rd, Jd = self._distance_rows(True)
            return np.concatenate([r, rd]), np.vstack([J, Jd])
        return self._stack_poses(p, R, Jp, Jr, rows)

    def _stack_poses(self, p, R, Jp, Jr, rows) -> tuple[np.ndarray, np.ndarray]:
        n = len(rows)
        if self.fixed_point:  # d (p - c) / d c = -I
            c = self.point_columns[rows]
            for a in range(3):
                Jp[np.arange(n), 0, a, c + a] = -1.0
        d = self._pose_residuals(p, R, rows)
        # every axis measured: a view, not a copy (the Jacobian is the largest array here)
        J = Jp if self.mask.all() else Jp[:, :, self.mask, :]
        J = J.reshape(n, -1, Jp.shape[-1])
        if self.position_weights is not None:
            J = J * self.position_weights[rows][:, :, None]
        if self.has_rotation:
            w = self._rotation_row_weights(rows)
            Jl = rotation_error_jacobians(R, self.R_meas[rows])
            whole = J.base
            if whole is not None and whole is Jr.base and whole.shape == (n, J.shape[1] + 3, J.shape[2]):
                # the evaluator's one array of every row (J and Jr are views of it): rotation rows in place
                np.multiply(np.matmul(Jl, Jr), w[:, :, None], out=Jr)
                J = whole
            else:
                out = np.empty((n, J.shape[1] + 3, J.shape[2]))
                out[:, : J.shape[1]] = J
                np.matmul(Jl, Jr, out=out[:, J.shape[1] :])
                out[:, J.shape[1] :] *= w[:, :, None]
                J = out
        valid = self.row_valid[rows]
        if valid.all():
            return np.nan_to_num(d.reshape(-1)), J.reshape(-1, J.shape[-1])
        return np.nan_to_num(d[valid]), J[valid]

    def _pose_residuals(self, p, R, rows) -> np.ndarray:
        """The weighted residual rows of the poses ``rows`` (len(rows) x rows per pose; NaN for a
        marker not seen): the measured components of every marker, then the rotation rows."""
        d = (p - self._targets(rows))[:, :, self.mask].reshape(len(rows), -1)
        if self.position_weights is not None:
            d = d * self.position_weights[rows]
        if self.has_rotation:
            d = np.concatenate([d, self._rotation_row_weights(rows) * rotation_errors(R, self.R_meas[rows])], axis=1)
        return d

    def _stack_residual(self, p, R, rows) -> np.ndarray:
        r = np.nan_to_num(self._pose_residuals(p, R, rows)[self.row_valid[rows]])
        return np.concatenate([r, self._distance_rows(False)[0]]) if self.fixed_point else r

    def evaluate(self, x: np.ndarray, rows: np.ndarray, jacobian: bool = True, joints: bool = True) -> tuple:
        """Data residual and full-parameter Jacobian (None unless ``jacobian``) at ``x`` for the
        given poses; ``joints=False``: the joint columns are left zero (no regressor: for fits of
        the other parameters). The last evaluation is cached (scipy asks for fun and jac at the
        same x)."""
        c = self._cache
        if (c is not None and c[0] is rows and np.array_equal(c[1], x)
                and (not jacobian or c[3] is not None and (c[4] or not joints))):
            return c[2], c[3]
        if not jacobian:  # kept apart: a residual alone never evicts the last Jacobian
            c = self._cache_r
            if c is not None and c[0] is rows and np.array_equal(c[1], x):
                return c[2], None
            self.n_evaluations += 1
            p, R, _, _ = self._measure(x, rows, jacobian=False)
            r = self._stack_residual(p, R, rows)
            self._cache_r = (rows, np.array(x, copy=True), r)
            return r, None
        self._cache = None  # free the last Jacobian before computing the next one
        self.n_evaluations += 1
        p, R, Jp, Jr = self._measure(x, rows, jacobian=True, joints=joints)
        r, J = self._stack(p, R, Jp, Jr, rows)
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

    def errors(self, x: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Per pose: position error [m] (RMS over the markers seen of the distance over the
        measured axes) and, for pose data, rotation error angle [rad]."""
        rows = self.all_rows if rows is None else rows
        p, R, _, _ = self._measure(x, rows, jacobian=False)
        d2 = np.sum((p - self._targets(rows))[:, :, self.mask] ** 2, axis=2)  # N x K, NaN unseen
        pos = np.sqrt(np.nanmean(d2, axis=1))
        rot = None
        if self.has_rotation:
            rot = np.linalg.norm(rotation_errors(R, self.R_meas[rows]), axis=1)
        return pos, rot

    def row_layout(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For every stacked residual row of the poses ``rows``: the pose (position in ``rows``),
        the marker (-1 for rotation rows) and whether it is a rotation row. Known-distance rows
        (fixed-point data, last) belong to no pose: owner -1 (cross-validation keeps them in every
        training fold)."""
        rows = self.all_rows if rows is None else np.asarray(rows)
        valid = self.row_valid[rows]
        k = int(self.mask.sum())
        n_cols = valid.shape[1]
        col = np.arange(n_cols)
        is_rot = col >= self.n_markers * k
        marker = np.where(is_rot, -1, col // max(k, 1))
        owner = np.repeat(np.arange(len(rows))[:, None], n_cols, axis=1)[valid]
        marker, is_rot = np.broadcast_to(marker, valid.shape)[valid], np.broadcast_to(is_rot, valid.shape)[valid]
        n_d = len(self.distance_pairs)
        if n_d:
            owner = np.concatenate([owner, np.full(n_d, -1)])
            marker = np.concatenate([marker, np.zeros(n_d, int)])
            is_rot = np.concatenate([is_rot, np.zeros(n_d, bool)])
        return owner, marker, is_rot

    def row_weights(self, rows: np.ndarray | None = None) -> np.ndarray:
        """The weight of every stacked residual row of the poses ``rows`` (:meth:`row_layout`'s
        order): what a row was multiplied by, so that ``r / w`` is in metres or radians."""
        rows = self.all_rows if rows is None else np.asarray(rows)
        n, K, k = len(rows), self.n_markers, int(self.mask.sum())
        parts = [np.ones((n, K * k)) if self.position_weights is None else self.position_weights[rows]]
        if self.has_rotation:
            parts.append(self._rotation_row_weights(rows))
        w = np.concatenate(parts, axis=1)[self.row_valid[rows]]
        return np.concatenate([w, np.ones(len(self.distance_pairs))]) if self.fixed_point else w

    def errors_from_residual(self, r, owner, marker, is_rot, poses, weights) -> tuple[np.ndarray, np.ndarray | None]:
        """Per pose of ``poses`` (positions in the rows ``owner`` refers to), the errors of
        :meth:`errors` computed from stacked residual rows ``r`` (with :meth:`row_layout`'s
        ``owner``, ``marker``, ``is_rot`` and :meth:`row_weights`): position RMS over the markers
        seen [m], rotation angle [rad]."""
        r = r / weights
        poses = np.asarray(poses)
        order = np.argsort(poses, kind="stable")
        at = order[np.searchsorted(poses[order], owner)]
        n, K = len(poses), self.n_markers
        d2 = np.zeros((n, K))
        seen = np.zeros((n, K), bool)
        pos_rows = ~is_rot
        np.add.at(d2, (at[pos_rows], marker[pos_rows]), r[pos_rows] ** 2)
        seen[at[pos_rows], marker[pos_rows]] = True
        pos = np.sqrt(np.sum(d2, axis=1) / np.maximum(seen.sum(axis=1), 1))
        rot = None
        if self.has_rotation:
            e2 = np.zeros(n)
            np.add.at(e2, at[is_rot], r[is_rot] ** 2)
            rot = np.sqrt(e2)
        return pos, rot

    def rows_by_kind(self, r: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Split stacked residual rows into (position rows, rotation rows)."""
        rows = self.all_rows if rows is None else rows
        valid = self.row_valid[rows]
        kind = np.zeros(valid.shape, bool)
        if self.has_rotation:
            kind[:, -3:] = True
        kind = kind[valid]
        return r[~kind], r[kind]

    def _set_measurement_weights(self, position_sigma: float | None) -> None:
        """Weights from the measurements' own standard deviations (``extras["position_std"]``, N x
        3 [m], and ``extras["orientation_std"]``, N x 3 [rad], e.g. a laser tracker's per-point
        std columns): every position row is multiplied by ``sigma_ref / sigma_i`` and, for pose
        data with both, every rotation row by ``sigma_ref / sigma_rot_i`` [m/rad], sigma_ref the
        median position std, so that rows stay in metres of the typical noise (a weighted least
        squares, the maximum-likelihood fit for Gaussian noise). ``noise_reference`` is sigma_ref
        (or the given ``position_sigma``): it makes the result's chi-square per degree of freedom
        meaningful. Without std columns every row weighs 1, as before.

        Raises:
            DataError: std arrays of the wrong shape, not finite or not > 0.
        """
        ex, n = self.measurements.extras, len(self.measurements)
        pos_std, rot_std = ex.get("position_std"), ex.get("orientation_std")
        for name, a in (("position_std", pos_std), ("orientation_std", rot_std)):
            if a is not None and (np.shape(a) != (n, 3) or not np.all(np.isfinite(a)) or not np.all(np.asarray(a) > 0)):
                raise DataError(f"{name} must be N x 3 finite numbers > 0 (one std per measured component)")
        #: the noise the weights refer to [m], when the data or the user state it (else None)
        self.noise_reference = None if position_sigma is None else float(position_sigma)
        #: per pose and position row (markers x measured axes), the row weight, or None
        self.position_weights = None
        self._rotation_weights = None
        if pos_std is not None:
            ref = float(np.median(pos_std))
            self.noise_reference = ref
            w = (ref / np.asarray(pos_std, float))[:, self.mask]
            self.position_weights = np.tile(w, (1, self.n_markers))
            if self.has_rotation and rot_std is not None:
                self._rotation_weights = ref / np.asarray(rot_std, float)

    def _rotation_row_weights(self, rows: np.ndarray) -> np.ndarray:
        """The rotation rows' weights (len(rows) x 3) [m/rad]."""
        if self._rotation_weights is not None:
            return self._rotation_weights[rows]
        return np.full((len(rows), 3), self.rotation_weight)

    def _set_rotation_weight(self, angular_sigma: float | None, position_sigma: float | None) -> None:
        """w = position_sigma / angular_sigma [m/rad]; missing ones from a base-tool fit weighted
        by the reach."""
        if angular_sigma is not None and angular_sigma <= 0 or position_sigma is not None and position_sigma <= 0:
            raise DataError("angular_sigma and position_sigma must be > 0")
        if self._rotation_weights is not None:  # the data's own std weigh rotation against position
            self.position_sigma = self.noise_reference
            self.angular_sigma = float(np.median(self.noise_reference / self._rotation_weights))
            self.rotation_weight = self.position_sigma / self.angular_sigma  # the typical one, for reports
            return
        #: which of the two noises were estimated (so that a better fit may re-estimate them)
        self.estimated_sigmas = {k for k, v in (("position", position_sigma), ("angular", angular_sigma)) if v is None}
        if angular_sigma is None or position_sigma is None:
            self.rotation_weight = self.robot.reach
            cols = self.model_columns("base-tool")
            sp, sa = self._noises(self.fit(cols), cols, self.all_rows)
            position_sigma = position_sigma or sp
            angular_sigma = angular_sigma or sa
        self.position_sigma, self.angular_sigma = float(position_sigma), float(angular_sigma)
        self.rotation_weight = self.position_sigma / self.angular_sigma
        self.forget()

    def _noises(self, x: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> tuple[float, float]:
        """Position [m] and angular [rad] noise from the residual at ``x`` of a fit of ``cols`` on
        ``rows`` (RMS per row kind, corrected for the degrees of freedom; at least 1e-12)."""
        r, _ = self.evaluate(x, rows, jacobian=False)
        dof = max(len(r) - len(cols), 1) / len(r)
        r_pos, r_rot = self.rows_by_kind(r, rows)
        sp = float(np.sqrt(np.mean(r_pos**2) / dof))
        sa = float(np.sqrt(np.mean((r_rot / self.rotation_weight) ** 2) / dof))
        return max(sp, 1e-12), max(sa, 1e-12)

    def reestimate_rotation_weight(self, x: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> bool:
        """Pose data whose noises were estimated from the base-tool fit (dominated by the joint
        errors it does not model): estimate them again from the residual of a better fit ``x`` (free
        parameters ``cols``) on ``rows``. Returns whether the rotation weight changed by more than
        10 % (then the fits before it should be redone)."""
        if not self.has_rotation or not getattr(self, "estimated_sigmas", None):
            return False
        sp, sa = self._noises(x, cols, rows)
        if "position" in self.estimated_sigmas:
            self.position_sigma = sp
        if "angular" in self.estimated_sigmas:
            self.angular_sigma = sa
        w = self.position_sigma / self.angular_sigma
        changed = abs(w / self.rotation_weight - 1) > 0.1
        self.rotation_weight = w
        self.forget()
        return changed

    # -- fitting (calib.solver) and solving (calib.identification) ------------------------------
    def fit(self, cols: np.ndarray, prior: float = 0.0, rows: np.ndarray | None = None, **options) -> np.ndarray:
        """:func:`calib.solver.fit` of this problem; returns the full parameter vector and keeps
        the :class:`calib.solver.Fit` in ``self.last_fit``."""
        self.last_fit = _fit(self, cols, prior, rows, **options)
        return self.last_fit.x

    def fit_model(self, model: str = "full", prior: float = 0.0, rows: np.ndarray | None = None,
                  **options) -> np.ndarray:
        """Fit a candidate model (:meth:`model_columns`), started from the base-tool fit (which
        starts from the registration)."""
        bt = self.model_columns("base-tool")
        x = self.fit(bt, 0.0, rows, **{k: v for k, v in options.items() if k in ("tol", "max_nfev")})
        if model != "base-tool" or options.get("loss", "linear") != "linear":
            x = self.fit(self.model_columns(model), prior, rows, start=x, **options)
        return x

    def solve(self, max_nfev: int | None = None, **options):
        """Solve and report: :func:`calib.identification.solve` (options as there)."""
        from .identification import solve

        return solve(self, max_nfev=max_nfev, **options)
