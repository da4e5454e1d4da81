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

import numpy as np
import pinocchio as pin

from .robot import Robot

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
TWIST_COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")
POINT_COMPONENTS = ("x", "y", "z")
MEASURED_FRAME = "calib_measured_point"


@dataclass(frozen=True)
class ParameterLayout:
    """Names, units and groups of the full parameter vector of a robot's error model.

    Attributes:
        names: ``base.tx`` ... ``base.rz``, ``<joint>.tx`` ... ``<joint>.rz`` per chain joint, then
            ``tool.x``, ``tool.y``, ``tool.z``.
        units: ``"m"`` or ``"rad"`` per parameter.
        is_rotation: True for the rad parameters.
        group: ``"base"``, the joint name, or ``"tool"``, per parameter.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    is_rotation: np.ndarray
    group: tuple[str, ...]
    n_joints: int
    tool_rotation: bool = False
    n_markers: int = 1

    @classmethod
    def for_robot(cls, robot: Robot, tool_rotation: bool = False, n_markers: int = 1) -> ParameterLayout:
        """Layout for position data (default), pose data (``tool_rotation``) or K markers."""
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
        rot = np.array([u == "rad" for u in units])
        return cls(tuple(names), tuple(units), rot, tuple(group), len(robot.chain), tool_rotation, n_markers)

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
        """Indices of every tool parameter (points, frame rotation, markers)."""
        return np.arange(self.tool_slice().start, self.size)

    def index(self, name: str) -> int:
        return self.names.index(name)


class KinematicEvaluator:
    """Owns a private copy of the robot's model with the errors applied, and evaluates it.

    ``set_parameters(x, instrument_T_base0)`` writes the errors into the copy's joint placements
    and the measured point into its OP_FRAME; ``positions`` and ``positions_and_jacobian`` then
    evaluate the measured point in the instrument frame at N configurations.
    """

    def __init__(self, robot: Robot, tool_rotation: bool = False, n_markers: int = 1) -> None:
        self.robot = robot
        self.layout = ParameterLayout.for_robot(robot, tool_rotation, n_markers)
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
        self.data = self.model.createData()
        self._nominal = [pin.SE3(robot.model.jointPlacements[j.joint_id]) for j in robot.chain]
        self._cols = np.concatenate([np.arange(6 * (j.joint_id - 1), 6 * j.joint_id) for j in robot.chain])
        self._x = np.zeros(self.layout.size)
        self._base0 = pin.SE3.Identity()
        self.set_parameters(self._x, self._base0)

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
        T = self.instrument_T_base
        return self.base_positions(Q) @ T.rotation.T + T.translation

    def positions_and_jacobian(self, Q: np.ndarray, tangent: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Instrument-frame positions (N x 3) and d p / d x for the full parameter vector (N x 3 x P).

        With ``tangent=True`` the base and joint columns are derivatives with respect to twists
        right-multiplied on the *current* placements (the regressor itself, without the exp6
        chain rule): the directions in which exact aliases are exact at every geometry.
        """
        lay = self.layout
        N = Q.shape[0]
        nj = lay.n_joints
        p_base = np.empty((N, 3))
        R_tool = np.empty((N, 3, 3))
        reg = np.empty((N, 3, 6 * nj))
        for i, q in enumerate(Q):
            pin.computeJointJacobians(self.model, self.data, q)
            pin.updateFramePlacements(self.model, self.data)
            W = pin.computeFrameKinematicRegressor(self.model, self.data, self.frame_id, LWA)
            reg[i] = W[:3, self._cols]
            oMf = self.data.oMf[self.frame_id]
            p_base[i] = oMf.translation
            R_tool[i] = oMf.rotation
        T = self.instrument_T_base
        R = T.rotation
        J = np.empty((N, 3, lay.size))
        # joints: chain rule through the right Jacobian of exp6
        for k in range(nj):
            Jexp = np.eye(6) if tangent else pin.Jexp6(self._x[lay.joint_slice(k)])
            J[:, :, lay.joint_slice(k)] = np.einsum("ab,nbc,cd->nad", R, reg[:, :, 6 * k : 6 * k + 6], Jexp)
        # base: p_I = T0 exp6(x_B) p_B; a right twist (v, w) moves p_I by R (v + w x p_B)
        Jb = np.zeros((N, 3, 6))
        Jb[:, :, :3] = np.eye(3)
        Jb[:, :, 3:] = -_skew(p_base)
        Jexp_b = np.eye(6) if tangent else pin.Jexp6(self._x[lay.base_slice()])
        J[:, :, lay.base_slice()] = np.einsum("ab,nbc,cd->nad", R, Jb, Jexp_b)
        # tool point, expressed in the tool link frame
        J[:, :, lay.tool_slice()] = np.einsum("ab,nbc->nac", R, R_tool)
        return p_base @ R.T + T.translation, J

    def measure(
        self, Q: np.ndarray, tangent: bool = False, jacobian: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """Every marker and (for pose data) the measured frame's rotation, with their Jacobians.

        ``tangent`` as for :meth:`positions_and_jacobian` (base and joint columns without Jexp6);
        ``jacobian=False``: forward kinematics only, ``Jp`` and ``Jr`` are None.

        Returns:
            ``p`` (N x K x 3) markers in the instrument frame [m]; ``R`` (N x 3 x 3) rotation of the
            measured frame in the instrument frame, or None without ``tool_rotation``; ``Jp`` (N x K x
            3 x P) d p / d x; ``Jr`` (N x 3 x P) the instrument-axes angular velocity of the
            measured frame per unit x (rows 3:6 of the regressor, chain rule through Jexp6/Jexp3),
            or None.
        """
        lay = self.layout
        N, K, P, nj = Q.shape[0], len(self.marker_ids), lay.size, lay.n_joints
        T = self.instrument_T_base
        RI = T.rotation
        if not jacobian:
            p_base = np.empty((N, K, 3))
            R_frame = np.empty((N, 3, 3))
            for i, q in enumerate(Q):
                pin.forwardKinematics(self.model, self.data, q)
                for k, fid in enumerate(self.marker_ids):
                    M = pin.updateFramePlacement(self.model, self.data, fid)
                    p_base[i, k] = M.translation
                    if k == 0:
                        R_frame[i] = M.rotation
            p = p_base @ RI.T + T.translation
            return p, (RI @ R_frame if lay.tool_rotation else None), None, None
        p_base = np.empty((N, K, 3))
        R_frame = np.empty((N, 3, 3))
        R_link = np.empty((N, 3, 3))
        reg = np.empty((N, K, 3, 6 * nj))
        reg_w = np.empty((N, 3, 6 * nj))
        for i, q in enumerate(Q):
            pin.computeJointJacobians(self.model, self.data, q)
            pin.updateFramePlacements(self.model, self.data)
            for k, fid in enumerate(self.marker_ids):
                W = pin.computeFrameKinematicRegressor(self.model, self.data, fid, LWA)
                reg[i, k] = W[:3, self._cols]
                p_base[i, k] = self.data.oMf[fid].translation
                if k == 0:
                    reg_w[i] = W[3:, self._cols]
                    R_frame[i] = self.data.oMf[fid].rotation
            R_link[i] = self.data.oMf[self.robot.tool_frame_id].rotation
        Jp = np.zeros((N, K, 3, P))
        Jr = np.zeros((N, 3, P))
        for j in range(nj):
            sl = lay.joint_slice(j)
            Jexp = np.eye(6) if tangent else pin.Jexp6(self._x[sl])
            Jp[..., sl] = np.einsum("ab,nkbc,cd->nkad", RI, reg[..., 6 * j : 6 * j + 6], Jexp)
            Jr[..., sl] = np.einsum("ab,nbc,cd->nad", RI, reg_w[..., 6 * j : 6 * j + 6], Jexp)
        Jexp_b = np.eye(6) if tangent else pin.Jexp6(self._x[lay.base_slice()])
        Jb = np.zeros((N, K, 3, 6))
        Jb[..., :3] = np.eye(3)
        Jb[..., 3:] = -_skew(p_base)
        Jp[..., lay.base_slice()] = np.einsum("ab,nkbc,cd->nkad", RI, Jb, Jexp_b)
        Jr[..., lay.base_slice()] = (RI @ Jexp_b[3:])[None]
        for k in range(K):
            Jp[:, k, :, lay.marker_slice(k)] = np.einsum("ab,nbc->nac", RI, R_link)
        p = p_base @ RI.T + T.translation
        if not lay.tool_rotation:
            return p, None, Jp, None
        Jexp3 = pin.Jexp3(self._x[lay.tool_rotation_slice()])
        Jr[..., lay.tool_rotation_slice()] = np.einsum("ab,nbc,cd->nad", RI, R_frame, Jexp3)
        return p, RI @ R_frame, Jp, Jr


def rotation_errors(R_pred: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """``log3(R_pred R_meas^T)`` per pose (N x 3) [rad], the rotation error in instrument axes."""
    return np.array([pin.log3(a @ b.T) for a, b in zip(R_pred, R_meas, strict=True)])


def rotation_error_jacobians(R_pred: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """d log3(R_pred R_meas^T) / d omega for a left (instrument-axes) perturbation of R_pred:
    ``Jlog3(E) E^T`` with E = R_pred R_meas^T (N x 3 x 3)."""
    out = np.empty((len(R_pred), 3, 3))
    for i, (a, b) in enumerate(zip(R_pred, R_meas, strict=True)):
        E = a @ b.T
        out[i] = pin.Jlog3(E) @ E.T
    return out


def _skew(p: np.ndarray) -> np.ndarray:
    """Batch of skew matrices [p]x for p of shape (N, 3)."""
    S = np.zeros(p.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -p[..., 2], p[..., 1]
    S[..., 1, 0], S[..., 1, 2] = p[..., 2], -p[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -p[..., 1], p[..., 0]
    return S
