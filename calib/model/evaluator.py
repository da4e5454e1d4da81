"""The error model's kinematics: the measured point (or frame) of the real robot and its Jacobian.

The measured point of the real robot, in the instrument frame, is (docs/error-model.md, "Frames and the model")

    p_I(q) = instrument_T_base * [ M_1 E_1 X_1(q_1) ... M_n E_n X_n(q_n) * M_tool ] * t

with one rigid error E_j = exp6(x_j) right-multiplied on the placement M_j of every moving joint of
the chain (``model.jointPlacements[j] <- M_j * exp6(x_j)``, Pinocchio's kinematic-regressor
convention), the instrument <- base transform ``instrument_T_base = T0 * exp6(x_B)`` around an
initial registration T0, and the measured point ``t`` in the tool link frame. The full parameter
vector ``x`` is made of the parameter blocks of :mod:`calib.model.layout`; twists are in the joint frame
(the child frame of the URDF joint origin) for x_j and in the robot base frame for x_B.

The identification Jacobian comes from Pinocchio: ``computeFrameKinematicRegressor`` of the
measured point (an OP_FRAME of the model) gives d p / d(twist on each placement); the chain rule
through ``Jexp6`` (the right Jacobian of exp6) gives d p / d x_j. Nothing is differentiated by hand
or by finite differences.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import pinocchio as pin

from ..robot import Robot
from .layout import ParameterLayout
from .so3 import cross_columns, rmul, skew

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
MEASURED_FRAME = "calib_measured_point"


class KinematicEvaluator:
    """Owns a private copy of the robot's model with the errors applied, and evaluates it.

    ``set_parameters(x, instrument_T_base0)`` writes the errors into the copy's joint placements
    and the measured point into its OP_FRAME; ``positions`` and ``positions_and_jacobian`` then
    evaluate the measured point in the instrument frame at N configurations.

    ``model`` (and ``data``) stay in the robot base frame. The evaluation runs on a second private
    copy, reduced to the joints that move the measured frame (``pin.buildReducedModel`` locks the
    others), whose root joints' placements are pre-multiplied by ``instrument_T_base``: its world frame
    is the instrument frame, so one forward pass and one regressor call per pose give the measured
    frame and d p / d(twist on each placement) directly in instrument axes (the twists are still
    right-multiplied on the same placements, so the regressor's columns mean the same thing).
    """

    def __init__(self, robot: Robot, tool_rotation: bool = False, n_markers: int = 1,
                 point_ids: tuple[int, ...] = (), sessions: tuple[str, ...] = (),
                 tool_per_session: bool = False, terms=None, camera: tuple[tuple[str, str], ...] = ()) -> None:
        self.robot = robot
        # a camera's intrinsics (``camera``: (name, unit) each) are a block of the layout whose columns
        # the evaluator leaves zero: the camera's residual block writes them (calib.identification.corners)
        self.layout = ParameterLayout.for_robot(robot, tool_rotation, n_markers, point_ids, sessions,
                                                tool_per_session, () if terms is None else terms.spec, camera)
        #: the joint-space terms (:class:`calib.model.jointterms.JointTerms`), or None
        self.terms = terms
        self.model = robot.model.copy()
        tool = self.model.frames[robot.tool_frame_id]
        self._tool_placement = pin.SE3(tool.placement)
        self.frame_id = self.model.addFrame(
            pin.Frame(
                MEASURED_FRAME, tool.parentJoint, robot.tool_frame_id, pin.SE3(tool.placement), pin.FrameType.OP_FRAME
            )
        )
        self.marker_ids = [self.frame_id] + [
            self.model.addFrame(
                pin.Frame(
                    f"{MEASURED_FRAME}_{k + 1}",
                    tool.parentJoint,
                    robot.tool_frame_id,
                    pin.SE3(tool.placement),
                    pin.FrameType.OP_FRAME,
                )
            )
            for k in range(1, n_markers)
        ]
        self._nominal = [pin.SE3(robot.model.jointPlacements[j.joint_id]) for j in robot.chain]
        # The instrument-frame twin keeps only the joints that move the measured frame (a humanoid's
        # other limbs, a mobile base's wheels are locked out): its kinematics pass and its Data
        # cost what the chain costs. Its joints, frames and configuration entries are mapped by name.
        m = self.model
        support = set(m.supports[tool.parentJoint]) - {0}
        lock = [j for j in range(1, m.njoints) if j not in support]
        mI = pin.buildReducedModel(m, lock, pin.neutral(m)) if lock else m.copy()
        twin = {j: mI.getJointId(m.names[j]) for j in support}  # joint id in model -> in the twin
        self._q_I = None if not lock else np.concatenate(
            [np.arange(m.idx_qs[jf], m.idx_qs[jf] + m.nqs[jf])
             for jf in sorted(support, key=lambda jf: twin[jf])]).astype(int)
        # (by name and type: a URDF may have a link of the same name, a BODY frame)
        self._frames_I = [(fid, mI.getFrameId(m.frames[fid].name, pin.FrameType.OP_FRAME)) for fid in self.marker_ids]
        self._frame_I = self._frames_I[0][1]
        ids = [twin[j.joint_id] for j in robot.chain]
        # the chain's regressor columns: one contiguous slice when its joints are consecutive
        if ids == list(range(ids[0], ids[0] + len(ids))):
            self._cols: slice | np.ndarray = slice(6 * (ids[0] - 1), 6 * ids[-1])
        else:
            self._cols = np.concatenate([np.arange(6 * (j - 1), 6 * j) for j in ids])
        self._chain_ids = [(twin[j.joint_id], j.joint_id) for j in robot.chain]
        back = {v: k for k, v in twin.items()}
        self._roots = [(j, back[j]) for j in range(1, mI.njoints) if mI.parents[j] == 0]
        self._model_I = mI
        self._data_I = mI.createData()
        self._x = np.zeros(self.layout.size)
        self._base0 = pin.SE3.Identity()
        self.set_parameters(self._x, self._base0)

    @cached_property
    def data(self) -> pin.Data:
        """Data of ``model`` (base frame), made on first use: a large model's (a humanoid's
        50 joints) costs milliseconds, and the identification evaluates on the instrument twin."""
        return self.model.createData()

    # -- parameters -----------------------------------------------------------------------------
    def set_parameters(self, x: np.ndarray, instrument_T_base0: pin.SE3) -> None:
        """Apply the full parameter vector ``x`` around the registration ``instrument_T_base0``."""
        x = np.asarray(x, dtype=float)
        lay = self.layout
        self._x = x.copy()
        self._base0 = pin.SE3(instrument_T_base0)
        for k, j in enumerate(self.robot.chain):
            self.model.jointPlacements[j.joint_id] = self._nominal[k] * pin.exp6(x[lay.joint_slice(k)])
        r = x[lay.tool_rotation_slice()]
        R_t = pin.exp3(r) if lay.tool_rotation else np.eye(3)
        for k, fid in enumerate(self.marker_ids):
            R = R_t if k == 0 else np.eye(3)
            self.model.frames[fid].placement = self._tool_placement * pin.SE3(R, x[lay.marker_slice(k)])
        self.instrument_T_base = self._base0 * pin.exp6(x[lay.base_slice()])
        # the instrument-frame twin: same placements, root joints carried by instrument_T_base
        self._R_tool = R_t
        t0 = x[lay.marker_slice(0)]
        self._marker_offsets = [x[lay.marker_slice(k)] - t0 for k in range(len(self.marker_ids))]
        mI, T = self._model_I, self.instrument_T_base
        for j, jf in self._chain_ids:
            mI.jointPlacements[j] = self.model.jointPlacements[jf]
        for j, jf in self._roots:
            mI.jointPlacements[j] = T * self.model.jointPlacements[jf]
        for fid, f in self._frames_I:
            mI.frames[f].placement = self.model.frames[fid].placement

    @property
    def parameters(self) -> np.ndarray:
        """The full parameter vector last applied by :meth:`set_parameters` (read-only copy)."""
        x = self._x.view()
        x.setflags(write=False)
        return x

    # -- evaluation -----------------------------------------------------------------------------
    def base_positions(self, Q: np.ndarray) -> np.ndarray:
        """Measured point in the robot base frame (N x 3) at Pinocchio configurations Q (N x nq)."""
        out = np.empty((Q.shape[0], 3))
        for i, q in enumerate(Q):
            pin.forwardKinematics(self.model, self.data, q)
            out[i] = pin.updateFramePlacement(self.model, self.data, self.frame_id).translation
        return out

    def positions(self, Q: np.ndarray) -> np.ndarray:
        """Measured point in the instrument frame (N x 3) [m]."""
        return self.measure(Q, jacobian=False)[0][:, 0]

    def positions_and_jacobian(self, Q: np.ndarray, tangent: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Instrument-frame positions (N x 3) and d p / d x for the full parameter vector (N x 3 x P).

        The measured point is the first marker (``tool.x .. tool.z``); the columns of the other
        markers and of the measured frame's rotation are zero.

        With ``tangent=True`` the base and joint columns are derivatives with respect to twists
        right-multiplied on the *current* placements (the regressor itself, without the exp6
        chain rule): the directions in which exact aliases are exact at every geometry.
        """
        p, _, Jp, _ = self.measure(Q, tangent=tangent)
        return p[:, 0], Jp[:, 0]

    def _forward(
        self, Q: np.ndarray, lin: np.ndarray | None = None, ang: np.ndarray | None = None
    ) -> np.ndarray:
        """One pass of Pinocchio calls per pose on the instrument-frame twin.

        Returns the measured frame's placement in the instrument frame (N x 4 x 4). With ``lin``
        (and ``ang``), N x 3 x 6n arrays or views, writes rows 0:3 (and 3:6) of the frame's
        LOCAL_WORLD_ALIGNED kinematic regressor, restricted to the chain's columns, into them.
        """
        m, d, fid = self._model_I, self._data_I, self._frame_I
        if self._q_I is not None:
            Q = Q[:, self._q_I]
        N = Q.shape[0]
        H = np.empty((N, 4, 4))
        fk = pin.forwardKinematics
        if lin is None:
            update = pin.updateFramePlacement
            for i in range(N):
                fk(m, d, Q[i])
                H[i] = update(m, d, fid).homogeneous
            return H
        regressor, cols = pin.computeFrameKinematicRegressor, self._cols
        oMf = d.oMf[fid]  # a reference into ``d``: the regressor call below updates it
        for i in range(N):
            fk(m, d, Q[i])
            W = regressor(m, d, fid, LWA)
            lin[i] = W[:3, cols]
            if ang is not None:
                ang[i] = W[3:, cols]
            H[i] = oMf.homogeneous
        if N and not np.array_equal(H[-1], d.oMf[fid].homogeneous):  # pragma: no cover
            raise RuntimeError("pinocchio's data.oMf[i] is not a reference any more: calib cannot read it")
        return H

    def _chain_rule(self, J: np.ndarray, joints: bool = True) -> None:
        """Map the base and joint columns of J (..., P) in place from tangent coordinates to x:
        the twist block of each, times Jexp6 of its coordinates (one (rows x 6) @ (6 x 6) each)."""
        lay, flat = self.layout, J.reshape(-1, J.shape[-1])
        for s in [lay.base_slice()] + [lay.joint_slice(j) for j in range(lay.n_joints if joints else 0)]:
            flat[:, s] = flat[:, s] @ pin.Jexp6(self._x[s])

    def measure(
        self, Q: np.ndarray, tangent: bool = False, jacobian: bool = True, joints: bool = True,
        phi: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """Every marker and (for pose data) the measured frame's rotation, with their Jacobians.

        ``tangent`` as for :meth:`positions_and_jacobian` (base and joint columns without Jexp6);
        ``jacobian=False``: forward kinematics only, ``Jp`` and ``Jr`` are None; ``joints=False``:
        the joint columns are left zero (forward kinematics only: a fit of the instrument and tool
        frames needs no regressor). With joint-space terms (:mod:`calib.model.jointterms`), ``Q`` are the
        configurations the terms turned and ``phi`` (N x T) their features at these poses: a term's
        column is its joint's own-axis twist column times phi.

        Markers 2..K sit on the same link as the first: p_k = p_1 + R_link (t_k - t_1), and a
        twist that turns the link at w moves them by d p_k = d p_1 + w x (p_k - p_1), so one
        regressor call per pose serves every marker. The base and joint columns are built in tangent
        coordinates and mapped to x by :meth:`_chain_rule`.

        Returns:
            ``p`` (N x K x 3) markers in the instrument frame [m]; ``R`` (N x 3 x 3) rotation of the
            measured frame in the instrument frame, or None without ``tool_rotation``; ``Jp`` (N x K x
            3 x P) d p / d x; ``Jr`` (N x 3 x P) the instrument-axes angular velocity of the
            measured frame per unit x (rows 3:6 of the regressor, chain rule through Jexp6/Jexp3),
            or None. ``Jp`` and ``Jr`` are views of one (N x (3K + 3) x P) array (``Jp.base``).
        """
        lay = self.layout
        N, K, P, nj = Q.shape[0], len(self.marker_ids), lay.size, lay.n_joints
        js = slice(6, 6 + 6 * nj)  # the joints' columns follow the base's
        Jp = Jr = w = None
        if jacobian:
            # one array for every row of a pose: the markers' 3K, then (pose data) 3 rotation rows;
            # Jp and Jr are views of it, so the problem stacks them without a copy
            rows = np.zeros((N, 3 * K + (3 if lay.tool_rotation else 0), P))
            Jp = rows[:, : 3 * K].reshape(N, K, 3, P)
            if lay.tool_rotation:
                Jr = rows[:, 3 * K :]
                w = Jr[:, :, js]
            elif K > 1:
                w = np.empty((N, 3, 6 * nj))
            H = self._forward(Q, Jp[:, 0, :, js], w) if joints else self._forward(Q)
        else:
            H = self._forward(Q)
        p0 = H[:, :3, 3]
        R0 = H[:, :3, :3]  # the measured frame, instrument axes
        R_link = rmul(R0, self._R_tool.T) if lay.tool_rotation else R0
        p = np.empty((N, K, 3))
        p[:, 0] = p0
        for k in range(1, K):
            p[:, k] = p0 + rmul(R_link, self._marker_offsets[k][:, None])[..., 0]
        R = np.ascontiguousarray(R0) if lay.tool_rotation else None
        if not jacobian:
            return p, R, None, None

        for k in range(1, K if joints else 1):
            # d p_k = d p_1 + w x (p_k - p_1) = d p_1 - (p_k - p_1) x w
            Jp[:, k, :, js] = Jp[:, 0, :, js] - cross_columns(p[:, k] - p0, w)
        # base: p_I = T0 exp6(x_B) p_B; a right twist (v, w) moves p_I by R (v + w x p_B),
        # and R (w x p_B) = (R w) x (p_I - t) = -[p_I - t]x R w
        T = self.instrument_T_base
        RI = T.rotation
        Jp[..., :3] = RI
        Jp[..., 3:6] = -rmul(skew(p - T.translation), RI)
        for k in range(K):  # tool points, expressed in the tool link frame
            Jp[:, k, :, lay.marker_slice(k)] = R_link
        if Jr is not None:
            Jr[..., 3:6] = RI
            Jr[..., lay.tool_rotation_slice()] = rmul(R0, pin.Jexp3(self._x[lay.tool_rotation_slice()]))
        if joints and self.terms is not None and len(self.terms.joint):
            self._term_columns(rows, phi)
        if not tangent:
            self._chain_rule(rows, joints)  # the markers' and the rotation rows at once
        return p, R, Jp, Jr

    def _term_columns(self, rows: np.ndarray, phi: np.ndarray) -> None:
        """The joint-space terms' columns of ``rows`` (N x W x P), from its joint columns in tangent
        coordinates: d/d q_k = the joint's rotation twist columns times its axis; d/d theta_t =
        d/d q_k(t) phi_t."""
        t, start = self.terms, self.layout.terms_indices()[0]
        for k in np.unique(t.joint):  # a joint's terms are consecutive columns
            at = np.flatnonzero(t.joint == k)
            r = 6 + 6 * int(k) + 3
            a = t.axis[k]  # d/d q_k: its own-axis twist column (N x W)
            dq = sum(rows[:, :, r + c] * a[c] for c in range(3) if a[c] != 0.0)
            rows[:, :, start + at[0] : start + at[-1] + 1] = dq[:, :, None] * phi[:, None, at]
