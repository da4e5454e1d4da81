"""The error model: parameters, their names and units, and the kinematics that depend on them.

The measured point of the real robot, in the instrument frame, is (DESIGN.md)

    p_I(q) = instrument_T_base * [ M_1 E_1 X_1(q_1) ... M_n E_n X_n(q_n) * M_tool ] * t

with one rigid error E_j = exp6(x_j) right-multiplied on the placement M_j of every moving joint of
the chain (``model.jointPlacements[j] <- M_j * exp6(x_j)``, Pinocchio's kinematic-regressor
convention), the instrument <- base transform ``instrument_T_base = T0 * exp6(x_B)`` around an
initial registration T0, and the measured point ``t`` in the tool link frame.

The full parameter vector is ``x = [x_B (6), x_1 (6), ..., x_n (6), t (3)]``, followed, for pose
data, by the measured frame's rotation vector on the tool link ``tool.rx, tool.ry, tool.rz`` (its
orientation is ``exp3(r)`` in the tool link frame) and, for K > 1 markers, by the offsets of markers
2..K, ``marker2.x ... markerK.z``. Twists are Pinocchio
``Motion`` coordinates: linear part (tx, ty, tz) [m] then angular part (rx, ry, rz) [rad], in the
joint frame (the child frame of the URDF joint origin) for x_j and in the robot base frame for x_B.

The identification Jacobian comes from Pinocchio: ``computeFrameKinematicRegressor`` of the
measured point (an OP_FRAME of the model) gives d p / d(twist on each placement); the chain rule
through ``Jexp6`` (the right Jacobian of exp6) gives d p / d x_j. Nothing is differentiated by hand
or by finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from .robot import Robot

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
TWIST_COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")
POINT_COMPONENTS = ("x", "y", "z")
MEASURED_FRAME = "calib_measured_point"
#: Parameter groups that are not joints (no prior, no sanity bound on joint errors).
NON_JOINT_GROUPS = ("base", "tool", "points")


@dataclass(frozen=True)
class ParameterLayout:
    """Names, units and groups of the full parameter vector of a robot's error model.

    Attributes:
        names: ``base.tx`` ... ``base.rz``, ``<joint>.tx`` ... ``<joint>.rz`` per chain joint, then
            ``tool.x``, ``tool.y``, ``tool.z``.
        units: ``"m"`` or ``"rad"`` per parameter.
        is_rotation: True for the rad parameters.
        group: ``"base"``, the joint name, ``"tool"``, or ``"points"``, per parameter.
        point_ids: for fixed-point data, the ids of the unknown fixed points; their coordinates in
            the robot base frame, ``point<id>.x .. point<id>.z`` [m], come last (group ``"points"``).
        sessions: the measurement sessions' names (docs/error-model.md, "Sessions"); the first
            session's instrument frame is ``base.*``, every other session ``s`` has its own,
            ``base@s.tx .. base@s.rz`` (group ``"base"``), after the markers, and with
            ``tool_per_session`` a copy of every tool parameter, ``tool@s.x`` ... (group ``"tool"``).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    is_rotation: np.ndarray
    group: tuple[str, ...]
    n_joints: int
    tool_rotation: bool = False
    n_markers: int = 1
    point_ids: tuple[int, ...] = ()
    sessions: tuple[str, ...] = ()
    tool_per_session: bool = False

    @classmethod
    def for_robot(cls, robot: Robot, tool_rotation: bool = False, n_markers: int = 1,
                  point_ids: tuple[int, ...] = (), sessions: tuple[str, ...] = (),
                  tool_per_session: bool = False) -> ParameterLayout:
        """Layout for position data (default), pose data (``tool_rotation``), K markers,
        fixed-point data (``point_ids``: 3 coordinates per fixed point after the tool), or several
        measurement ``sessions`` (an instrument frame, and with ``tool_per_session`` a tool, per
        session beyond the first)."""
        names, units, group = [], [], []
        for owner in ["base", *robot.chain_names]:
            for c in TWIST_COMPONENTS:
                names.append(f"{owner}.{c}")
                units.append("rad" if c.startswith("r") else "m")
                group.append(owner)
        for c in POINT_COMPONENTS:
            names.append(f"tool.{c}")
            units.append("m")
            group.append("tool")
        if tool_rotation:
            for c in ("rx", "ry", "rz"):
                names.append(f"tool.{c}")
                units.append("rad")
                group.append("tool")
        for k in range(2, n_markers + 1):
            for c in POINT_COMPONENTS:
                names.append(f"marker{k}.{c}")
                units.append("m")
                group.append("tool")
        n_tool = len(names) - 6 * (len(robot.chain) + 1)
        tool_names, tool_units = names[-n_tool:], units[-n_tool:]
        for name in sessions[1:]:
            for c in TWIST_COMPONENTS:
                names.append(f"base@{name}.{c}")
                units.append("rad" if c.startswith("r") else "m")
                group.append("base")
            if tool_per_session:
                for t, u in zip(tool_names, tool_units, strict=True):
                    owner, c = t.split(".")
                    names.append(f"{owner}@{name}.{c}")
                    units.append(u)
                    group.append("tool")
        for i in point_ids:
            for c in POINT_COMPONENTS:
                names.append(f"point{i}.{c}")
                units.append("m")
                group.append("points")
        rot = np.array([u == "rad" for u in units])
        return cls(tuple(names), tuple(units), rot, tuple(group), len(robot.chain), tool_rotation, n_markers,
                   tuple(int(i) for i in point_ids), tuple(str(s) for s in sessions), bool(tool_per_session))

    @property
    def size(self) -> int:
        return len(self.names)

    def base_slice(self) -> slice:
        return slice(0, 6)

    def joint_slice(self, k: int) -> slice:
        """Slice of the k-th chain joint's twist."""
        return slice(6 + 6 * k, 12 + 6 * k)

    def tool_slice(self) -> slice:
        """The (first) measured point in the tool link frame."""
        return slice(6 + 6 * self.n_joints, 9 + 6 * self.n_joints)

    def tool_rotation_slice(self) -> slice:
        """Rotation vector of the measured frame on the tool link (empty without pose data)."""
        s = 9 + 6 * self.n_joints
        return slice(s, s + 3 if self.tool_rotation else s)

    def marker_slice(self, k: int) -> slice:
        """Offset of marker k (0-based; marker 0 is ``tool.x .. tool.z``) in the tool link frame."""
        if k == 0:
            return self.tool_slice()
        s = self.tool_rotation_slice().stop + 3 * (k - 1)
        return slice(s, s + 3)

    def tool_parameters(self) -> np.ndarray:
        """Indices of every tool parameter (points, frame rotation, markers; and the other
        sessions' with ``tool_per_session``)."""
        own = np.arange(self.tool_slice().start, self._sessions_start())
        extra = range(1, len(self.sessions)) if self.tool_per_session else ()
        return np.concatenate([own, *(self.session_tool(s) for s in extra)])

    def _sessions_start(self) -> int:
        return self.tool_rotation_slice().stop + 3 * (self.n_markers - 1)

    def _session_block(self) -> int:
        return 6 + (self._sessions_start() - self.tool_slice().start if self.tool_per_session else 0)

    def session_base(self, s: int) -> np.ndarray:
        """Indices of session ``s``'s instrument twist (0-based among :attr:`sessions`; 0: ``base.*``)."""
        if s == 0:
            return np.arange(6)
        start = self._sessions_start() + (s - 1) * self._session_block()
        return np.arange(start, start + 6)

    def session_tool(self, s: int) -> np.ndarray:
        """Indices of session ``s``'s tool parameters, in the order of the first session's
        (:meth:`tool_slice`, rotation, markers); the first session's without ``tool_per_session``."""
        own = np.arange(self.tool_slice().start, self._sessions_start())
        if s == 0 or not self.tool_per_session:
            return own
        start = self._sessions_start() + (s - 1) * self._session_block() + 6
        return np.arange(start, start + len(own))

    def instrument_parameters(self) -> np.ndarray:
        """Indices of every session's instrument twist (``base.*`` first)."""
        return np.concatenate([self.session_base(s) for s in range(max(len(self.sessions), 1))])

    def point_slice(self) -> slice:
        """The fixed points' coordinates (3 per id of :attr:`point_ids`; empty without them)."""
        return slice(self.size - 3 * len(self.point_ids), self.size)

    def is_joint(self, i: int) -> bool:
        """Whether parameter ``i`` is a joint error (not instrument, tool or fixed point)."""
        return self.group[i] not in NON_JOINT_GROUPS

    def index(self, name: str) -> int:
        return self.names.index(name)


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
                 tool_per_session: bool = False) -> None:
        self.robot = robot
        self.layout = ParameterLayout.for_robot(robot, tool_rotation, n_markers, point_ids, sessions,
                                                tool_per_session)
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

    def joint_placement_errors(self, x: np.ndarray) -> list[pin.SE3]:
        """The error frames E_j = exp6(x_j) of the chain joints."""
        return [pin.exp6(x[self.layout.joint_slice(k)]) for k in range(self.layout.n_joints)]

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
        self, Q: np.ndarray, tangent: bool = False, jacobian: bool = True, joints: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """Every marker and (for pose data) the measured frame's rotation, with their Jacobians.

        ``tangent`` as for :meth:`positions_and_jacobian` (base and joint columns without Jexp6);
        ``jacobian=False``: forward kinematics only, ``Jp`` and ``Jr`` are None; ``joints=False``:
        the joint columns are left zero (forward kinematics only: a fit of the instrument and tool
        frames needs no regressor).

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
        R_link = _rmul(R0, self._R_tool.T) if lay.tool_rotation else R0
        p = np.empty((N, K, 3))
        p[:, 0] = p0
        for k in range(1, K):
            p[:, k] = p0 + _rmul(R_link, self._marker_offsets[k][:, None])[..., 0]
        R = np.ascontiguousarray(R0) if lay.tool_rotation else None
        if not jacobian:
            return p, R, None, None

        for k in range(1, K if joints else 1):
            # d p_k = d p_1 + w x (p_k - p_1) = d p_1 - (p_k - p_1) x w
            Jp[:, k, :, js] = Jp[:, 0, :, js] - _cross(p[:, k] - p0, w)
        # base: p_I = T0 exp6(x_B) p_B; a right twist (v, w) moves p_I by R (v + w x p_B),
        # and R (w x p_B) = (R w) x (p_I - t) = -[p_I - t]x R w
        T = self.instrument_T_base
        RI = T.rotation
        Jp[..., :3] = RI
        Jp[..., 3:6] = -_rmul(_skew(p - T.translation), RI)
        for k in range(K):  # tool points, expressed in the tool link frame
            Jp[:, k, :, lay.marker_slice(k)] = R_link
        if Jr is not None:
            Jr[..., 3:6] = RI
            Jr[..., lay.tool_rotation_slice()] = _rmul(R0, pin.Jexp3(self._x[lay.tool_rotation_slice()]))
        if not tangent:
            self._chain_rule(rows, joints)  # the markers' and the rotation rows at once
        return p, R, Jp, Jr


# -- SO(3) log and its Jacobian, batched --------------------------------------------------------
# Pinocchio's log3 and Jlog3 (pinocchio/src/spatial/log.hxx, pin 3.x/4.x) evaluated on N rotations
# at once with the same formulas, branches and thresholds; the near-pi branch (rotation errors of
# almost half a turn) is left to Pinocchio itself, pose by pose.
_EPS = np.finfo(float).eps
_PREC2 = _EPS ** (1.0 / 3.0)  # TaylorSeriesExpansion<double>::precision<2>()
_PREC3 = _EPS ** (1.0 / 4.0)  # TaylorSeriesExpansion<double>::precision<3>()


def _log3(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``pin.log3`` of each rotation of R (N x 3 x 3): (log (N x 3), theta (N,), near_pi mask (N,))."""
    # renormalize_rotation_matrix
    c0 = R[:, :, 0] / np.sqrt(np.einsum("ni,ni->n", R[:, :, 0], R[:, :, 0]))[:, None]
    c1 = R[:, :, 1] / np.sqrt(np.einsum("ni,ni->n", R[:, :, 1], R[:, :, 1]))[:, None]
    c2 = np.cross(c0, c1)
    c0 = np.cross(c1, c2)
    tr = c0[:, 0] + c1[:, 1] + c2[:, 2]
    cos_value = (tr - 1.0) / 2.0
    acos_expansion = np.sqrt(2.0 * (1.0 - cos_value) + _EPS * _EPS)
    with np.errstate(invalid="ignore"):
        theta = np.where(
            tr <= 3.0 - _PREC2,
            np.where(tr >= -1.0 + _PREC2, np.arccos(np.clip(cos_value, -1.0, 1.0)), np.pi - acos_expansion),
            acos_expansion,
        )
    antisym = 0.5 * np.stack([c1[:, 2] - c2[:, 1], c2[:, 0] - c0[:, 2], c0[:, 1] - c1[:, 0]], axis=1)
    n2 = np.einsum("ni,ni->n", antisym, antisym)
    small = theta < _PREC2
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(small, 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0, theta / np.sin(theta))
    return t[:, None] * antisym, theta, cos_value < -1.0 + _PREC2


def rotation_errors(R_pred: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """``log3(R_pred R_meas^T)`` per pose (N x 3) [rad], the rotation error in instrument axes."""
    E = np.matmul(R_pred, np.swapaxes(R_meas, -1, -2))
    w, _, near_pi = _log3(E)
    for i in np.flatnonzero(near_pi):
        w[i] = pin.log3(E[i])
    return w


def rotation_error_jacobians(R_pred: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """d log3(R_pred R_meas^T) / d omega for a left (instrument-axes) perturbation of R_pred:
    ``Jlog3(E) E^T`` with E = R_pred R_meas^T (N x 3 x 3)."""
    E = np.matmul(R_pred, np.swapaxes(R_meas, -1, -2))
    w, theta, near_pi = _log3(E)
    st, ct = np.sin(theta), np.cos(theta)
    small = theta < _PREC3
    with np.errstate(invalid="ignore", divide="ignore"):
        st_1mct = st / (1.0 - ct)
        alpha = np.where(small, 1.0 / 12.0 + theta * theta / 720.0, 1.0 / (theta * theta) - st_1mct / (2.0 * theta))
        diag = np.where(small, 0.5 * (2.0 - theta * theta / 6.0), 0.5 * (theta * st_1mct))
    Jlog = alpha[:, None, None] * (w[:, :, None] * w[:, None, :])
    Jlog[:, [0, 1, 2], [0, 1, 2]] += diag[:, None]
    h = 0.5 * w
    Jlog[:, 0, 1] -= h[:, 2]
    Jlog[:, 0, 2] += h[:, 1]
    Jlog[:, 1, 0] += h[:, 2]
    Jlog[:, 1, 2] -= h[:, 0]
    Jlog[:, 2, 0] -= h[:, 1]
    Jlog[:, 2, 1] += h[:, 0]
    for i in np.flatnonzero(near_pi):
        Jlog[i] = pin.Jlog3(E[i])
    return np.matmul(Jlog, np.swapaxes(E, -1, -2))


def _rmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` for a stack of matrices A (..., m, n) and one matrix B (n, k), as one 2-D product."""
    return (A.reshape(-1, A.shape[-1]) @ B).reshape(A.shape[:-1] + (B.shape[-1],))


def _cross(d: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``d x X[:, :, c]`` for every column c: d (N, 3), X (N, 3, C) -> (N, 3, C)."""
    out = np.empty_like(X)
    d0, d1, d2 = d[:, 0, None], d[:, 1, None], d[:, 2, None]
    out[:, 0] = d1 * X[:, 2] - d2 * X[:, 1]
    out[:, 1] = d2 * X[:, 0] - d0 * X[:, 2]
    out[:, 2] = d0 * X[:, 1] - d1 * X[:, 0]
    return out


def _skew(p: np.ndarray) -> np.ndarray:
    """Batch of skew matrices [p]x for p of shape (N, 3)."""
    S = np.zeros(p.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -p[..., 2], p[..., 1]
    S[..., 1, 0], S[..., 1, 2] = p[..., 2], -p[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -p[..., 1], p[..., 0]
    return S
