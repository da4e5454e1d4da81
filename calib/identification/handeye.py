"""The robot-world hand-eye calibration in closed form: where a camera campaign's identification starts.

Given, per image i, the tool link's frame in the robot base frame ``A_i`` (nominal kinematics) and the
measured frame in the instrument frame ``B_i`` (a per-image PnP board pose), find the instrument <-
base transform ``Y`` and the measured frame on the tool link ``X`` with ``B_i = Y A_i X`` (the problem
OpenCV's ``calibrateRobotWorldHandEye`` solves; Shah's method, 2013):

- rotations: ``R_Y R_Ai = R_Bi R_X^T`` is linear in (vec R_Y, vec R_X^T): the right singular vector of
  the stacked ``[R_Ai^T kron I, -(I kron R_Bi)]`` with the smallest singular value, scaled to
  determinant 1 and projected onto SO(3);
- translations: ``t_Bi = R_Y (R_Ai t_X + t_Ai) + t_Y`` is linear in (t_X, t_Y): least squares.

The nonlinear fit of the corners (:mod:`calib.identification.corners`) then starts from it, within its
basin: a PnP pose is a few millimetres off, the hand-eye solution on the nominal kinematics about one.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def _rotation(M: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``M`` (3 x 3) in the Frobenius norm."""
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def robot_world_hand_eye(A: np.ndarray, B: np.ndarray) -> tuple[pin.SE3, pin.SE3]:
    """``(Y, X)`` with ``B_i = Y A_i X`` in least squares (module docstring); ``A``, ``B``: N x 4 x 4.

    Raises:
        ValueError: fewer than 3 poses.
    """
    if len(A) < 3:
        raise ValueError("the robot-world hand-eye calibration needs at least 3 poses")
    I3 = np.eye(3)
    K = np.concatenate([np.hstack([np.kron(Ra.T, I3), -np.kron(I3, Rb)]) for Ra, Rb in zip(A[:, :3, :3], B[:, :3, :3],
                                                                                          strict=True)])
    v = np.linalg.svd(K)[2][-1]
    Y = v[:9].reshape(3, 3, order="F")
    W = v[9:].reshape(3, 3, order="F")
    d = np.linalg.det(Y)
    scale = np.sign(d) * abs(d) ** (-1.0 / 3.0)
    R_Y, R_X = _rotation(scale * Y), _rotation(scale * W).T
    # translations: [R_Y R_Ai, I] (t_X, t_Y) = t_Bi - R_Y t_Ai
    M = np.concatenate([np.hstack([R_Y @ Ra, I3]) for Ra in A[:, :3, :3]])
    rhs = (B[:, :3, 3] - A[:, :3, 3] @ R_Y.T).reshape(-1)
    t = np.linalg.lstsq(M, rhs, rcond=None)[0]
    return pin.SE3(R_Y, t[3:]), pin.SE3(R_X, t[:3])


def camera_start(problem) -> None:
    """The start of a camera campaign's problem (nothing for other data): its instrument
    registration and the measured frame on the tool from :func:`robot_world_hand_eye` of the
    nominal kinematics and the PnP poses, the intrinsics (refined) as given; sets
    ``problem.kinematics.session_base0``, the tool and camera blocks of ``problem.x0`` and the
    intrinsics' ``problem.col_scale``."""
    if problem.corners is None:
        return
    lay, kin = problem.layout, problem.kinematics
    x = problem.x0.copy()
    x[lay.tool_slice()] = 0.0
    x[lay.tool_rotation_slice()] = 0.0
    kin.session_base0 = [pin.SE3.Identity()]
    p, R, _, _ = kin.measure(x, problem.all_rows, jacobian=False)  # the tool link's frames, base frame
    A = np.tile(np.eye(4), (len(p), 1, 1))
    A[:, :3, :3], A[:, :3, 3] = R, p[:, 0]
    Y, X = robot_world_hand_eye(A, np.asarray(problem.measurements.pose))
    kin.session_base0 = [Y]
    x[lay.base_slice()] = 0.0
    x[lay.tool_slice()] = X.translation
    x[lay.tool_rotation_slice()] = pin.log3(X.rotation)
    x[lay.camera_indices()] = problem.corners.camera.intrinsics[: len(lay.camera_indices())]  # as given
    problem.x0 = x
    if len(lay.camera_indices()):
        from .camera import intrinsics_scale

        problem.col_scale[lay.camera_indices()] = intrinsics_scale(problem)
