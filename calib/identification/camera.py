"""Camera data at the solution: the camera's frame and its uncertainty, the reprojection errors per
image, the intrinsics, and whether the fit closes (``result.camera``, docs/camera.md).

The frames, in the conventions of ROS (REP 103, REP 105):

- eye to hand (the camera fixed in the world, the instrument): ``base_T_camera``, the camera's
  optical frame (``camera_optical_frame``: z forward, x right, y down, OpenCV's camera frame) in
  the robot's base frame (the URDF's root link), the inverse of ``instrument_T_base``; and
  ``tool_T_board``, the board on the tool link;
- eye in hand (the camera on the tool, the measured frame): ``tool_T_camera``, the camera's optical
  frame on the tool link (``calibrated.urdf``'s fixed link ``camera_optical_frame``), and
  ``base_T_board``, the board in the robot's base frame.

Their standard deviations come from the final fit's covariance: position [m] and rotation [rad]
(small-angle, about the parent frame's axes) of the camera frame in its parent frame.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..calibration import CAMERA_LINK
from ..data.corners import EYE_TO_HAND
from ..exceptions import DataError, IdentificationError
from .corners import refined_count

#: The camera's frame in calibrated.urdf and in the transforms calib writes (REP 103's optical frame).
CAMERA_FRAME = CAMERA_LINK
#: A fit whose corners stay farther from the model than this many times the corner noise each
#: image's own PnP leaves (and more than :data:`CLOSE_FLOOR` px) does not close: refused; beyond
#: :data:`CLOSE_WARN` times, a warning.
CLOSE_REFUSE = 4.0
CLOSE_WARN = 2.0
CLOSE_FLOOR = 1.0


def check_camera_options(problem, refine, fix_base: bool, instrument_T_base, tool_offset) -> None:
    """Set ``problem.refine_intrinsics``, what ``refine`` asks of its data: False, ``"pinhole"`` or ``"all"``
    (:func:`calib.identification.corners.refined_count`).

    Raises:
        DataError: options that do not apply to camera data, refined intrinsics without camera data.
    """
    problem.refine_intrinsics = refine = ("all" if refine == "all" else "pinhole") if refined_count(refine) else False
    if problem.measurements.corners is None:
        if refine:
            raise DataError("refine_intrinsics needs camera data (a corner campaign: calib images)")
        return
    if not problem.mask.all():
        raise DataError("camera data measure every corner's two pixel coordinates: components must be xyz")
    if fix_base or instrument_T_base is not None or tool_offset is not None:
        raise DataError("camera data start from the robot-world hand-eye calibration of their PnP poses: leave out "
                        "fix_base, instrument_T_base and tool_offset")


def intrinsics_scale(problem) -> np.ndarray:
    """The intrinsics' column scales at the start (:meth:`calib.identification.corners.CornerRows.column_scale`)."""
    p, R, _, _ = problem.kinematics.measure(problem.x0, problem.all_rows, jacobian=False)
    return problem.pose_blocks[0].column_scale(problem.x0, p, R)


def _pose(M: pin.SE3) -> dict:
    q = pin.Quaternion(M.rotation)
    return {"matrix": [[float(v) for v in row] for row in M.homogeneous],
            "xyz": [float(v) for v in M.translation],
            "quaternion_xyzw": [float(q.x), float(q.y), float(q.z), float(q.w)],
            "rpy": [float(v) for v in pin.rpy.matrixToRpy(M.rotation)]}


def _std(cov: np.ndarray, A: np.ndarray) -> tuple[list[float], list[float]]:
    """Position and rotation std (3 each) of a frame whose (position, rotation) perturbation is ``A``
    (6 x 6) times the parameters' of covariance ``cov``."""
    c = A @ cov @ A.T
    s = np.sqrt(np.maximum(np.diag(c), 0.0))
    return [float(v) for v in s[:3]], [float(v) for v in s[3:]]


def _block_covariance(cov: dict, idx: np.ndarray) -> np.ndarray:
    """The covariance of the parameters ``idx`` (zero rows for those not fitted)."""
    cols, C = cov["columns"], cov["matrix"]
    at = {int(c): k for k, c in enumerate(cols)}
    out = np.zeros((len(idx), len(idx)))
    for a, i in enumerate(idx):
        for b, j in enumerate(idx):
            if int(i) in at and int(j) in at:
                out[a, b] = C[at[int(i)], at[int(j)]]
    return out


def camera_section(problem, x: np.ndarray, rows: np.ndarray, covariance: dict | None, before: np.ndarray,
                   after: np.ndarray, outliers: list[int], x_urdf: np.ndarray | None = None) -> dict:
    """``result.camera`` (module docstring): frames with their std, intrinsics, per-image errors [px].
    The frames are those that go with ``calibrated.urdf`` (as ``instrument_T_base`` is): with joint-space
    terms, of the geometry it holds (``x_urdf``), the model's own then under ``*_with_terms``
    (``base_T_camera_with_terms``, ``tool_T_camera_with_terms``); their std are the model's."""
    lay, corners = problem.layout, problem.corners
    g = x if x_urdf is None else x_urdf  # the geometry of calibrated.urdf
    T_IB = problem.base0 * pin.exp6(g[lay.base_slice()])
    xt, rt = g[lay.tool_slice()], g[lay.tool_rotation_slice()]
    tool_T_frame = pin.SE3(pin.exp3(rt), xt)
    cov = {"columns": np.zeros(0, int), "matrix": np.zeros((0, 0))} if covariance is None else covariance
    root = problem.robot.model.frames[1].name if problem.robot.model.nframes > 1 else "base"
    out = {"mount": corners.mount, "frame": CAMERA_FRAME, "base_frame": root, "tool_link": problem.robot.tool}
    if corners.mount == EYE_TO_HAND:
        base_T_camera = T_IB.inverse()
        # base_T_camera' = exp6(-d) base_T_camera, d = Jexp6(x_B) dx_B: d p = -v + [p]x w, d theta = -w
        p = base_T_camera.translation
        A = np.block([[-np.eye(3), pin.skew(p)], [np.zeros((3, 3)), -np.eye(3)]]) @ pin.Jexp6(x[lay.base_slice()])
        pos, rot = _std(_block_covariance(cov, np.arange(6)), A)
        out["base_T_camera"] = {**_pose(base_T_camera), "std_xyz": pos, "std_rotation": rot}
        out["tool_T_board"] = _pose(tool_T_frame)
        if x_urdf is not None:
            out["base_T_camera_with_terms"] = _pose((problem.base0 * pin.exp6(x[lay.base_slice()])).inverse())
    else:
        idx = np.concatenate([np.arange(lay.tool_slice().start, lay.tool_slice().stop),
                              np.arange(lay.tool_rotation_slice().start, lay.tool_rotation_slice().stop)])
        A = np.zeros((6, 6))
        A[:3, :3] = np.eye(3)
        A[3:, 3:] = tool_T_frame.rotation @ pin.Jexp3(rt)
        pos, rot = _std(_block_covariance(cov, idx), A)
        out["tool_T_camera"] = {**_pose(tool_T_frame), "std_xyz": pos, "std_rotation": rot}
        out["base_T_board"] = _pose(T_IB.inverse())
        if x_urdf is not None:
            out["tool_T_camera_with_terms"] = _pose(pin.SE3(pin.exp3(x[lay.tool_rotation_slice()]),
                                                            x[lay.tool_slice()]))
    cam_idx = lay.camera_indices()
    given = corners.camera.intrinsics
    camera = corners.camera.with_intrinsics(np.concatenate([x[cam_idx], given[len(cam_idx):]]))
    std = np.sqrt(np.maximum(np.diag(_block_covariance(cov, cam_idx)), 0.0))
    # the refined intrinsics' std (the others were held as given), and the given ones
    out["intrinsics"] = {**camera.to_dict(), "refined": [camera.names[k] for k in range(len(cam_idx))],
                         "std": {n: float(v) for n, v in zip(camera.names, std, strict=False)},
                         "given": corners.camera.to_dict()}
    seen = corners.seen
    fitted = np.zeros(len(seen), bool)
    fitted[rows] = True
    n = seen.sum(axis=1)
    out["reprojection_rms"] = float(np.sqrt(np.sum(n[fitted] * after[fitted] ** 2) / n[fitted].sum()))
    out["reprojection_rms_before"] = float(np.sqrt(np.sum(n[fitted] * before[fitted] ** 2) / n[fitted].sum()))
    # the corner noise the images' own poses leave: RMS distance of a corner [px] (two coordinates)
    ref = problem.whitening.noise_reference
    out["corner_noise"] = None if ref is None else float(ref * np.sqrt(2.0))
    out["corners"] = int(n[fitted].sum())
    out["board"] = corners.board
    out["prediction_std"] = _prediction_std(problem, x, rows, cov)
    out["images"] = [{"name": name, "corners": int(n[i]), "rms_before": float(before[i]), "rms": float(after[i]),
                      "pnp_rms": None if corners.pnp_rms is None else float(corners.pnp_rms[i]),
                      "fitted": bool(fitted[i]), "outlier": i in set(outliers)}
                     for i, name in enumerate(corners.images)]
    return out


def _prediction_std(problem, x: np.ndarray, rows: np.ndarray, cov: dict) -> float:
    """RMS over the fitted images of the predicted std of the measured frame's origin (the board's, eye
    to hand; the camera's, eye in hand) in the instrument frame [m]: sqrt(trace(Jp_i C Jp_i^T))."""
    cols = np.asarray(cov["columns"], int)
    if not len(cols):
        return 0.0
    Jp = problem.kinematics.measure(x, rows)[2][:, 0][:, :, cols]  # n x 3 x p
    var = np.einsum("nip,pq,niq->n", Jp, cov["matrix"], Jp)
    return float(np.sqrt(np.mean(np.maximum(var, 0.0))))


def camera_warnings(result) -> list[str]:
    """Whether the fit of the corners closes: refused, or a warning, when the corners stay much farther
    from the model than the corner noise each image's own PnP leaves (module constants).

    Raises:
        IdentificationError: beyond :data:`CLOSE_REFUSE` times the noise and :data:`CLOSE_FLOOR` px.
    """
    cam = result.camera or {}
    noise, rms = cam.get("corner_noise"), cam.get("reprojection_rms")
    if not noise or rms is None:
        return []
    ratio = rms / noise
    what = (f"the fit does not close: the corners are {rms:.3g} px RMS from the identified model, {ratio:.3g} times "
            f"the {noise:.3g} px each image's own board pose leaves")
    why = ("the board (or the camera) moved during the campaign, joints.csv's rows are not the images' (shifted, "
           "another campaign), or the intrinsics are wrong (--refine-intrinsics)")
    if ratio > CLOSE_REFUSE and rms > CLOSE_FLOOR:
        raise IdentificationError(f"{what}: {why}")
    if ratio > CLOSE_WARN:
        return [f"{what}: {why}?"]
    return []
