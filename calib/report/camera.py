"""Camera calibrations in the summary: its lines on the camera (its frame, the board's, the intrinsics,
the reprojection errors); the report's page is :mod:`calib.report.camerapage`."""

from __future__ import annotations

import numpy as np

from .._util.text import length


def pixels(v: float) -> str:
    """A pixel distance as people read it."""
    return f"{v:.3g} px"


def _frame(name: str, f: dict) -> str:
    xyz = ", ".join(f"{v:.6f}" for v in f["xyz"])
    q = ", ".join(f"{v:.6f}" for v in f["quaternion_xyzw"])
    std = ""
    if "std_xyz" in f:
        std = (f"; std {length(float(np.linalg.norm(f['std_xyz'])), 3)} and "
               f"{1e3 * float(np.linalg.norm(f['std_rotation'])):.3g} mrad")
    return f"  {name}: xyz ({xyz}) m, quaternion xyzw ({q}){std}"


def camera_lines(result) -> list[str]:
    """The summary's lines on a camera calibration (``result.camera``), none for other data."""
    cam = result.camera
    if not cam:
        return []
    lines = ["", f"camera ({cam['mount']}), frame {cam['frame']} (REP 103 optical: z forward, x right, y down):"]
    if "base_T_camera" in cam:
        lines.append(_frame(f"{cam['base_frame']} -> {cam['frame']}", cam["base_T_camera"]))
        lines.append(_frame(f"{cam['tool_link']} -> board", cam["tool_T_board"]))
    else:
        lines.append(_frame(f"{cam['tool_link']} -> {cam['frame']} (calibrated.urdf's link)", cam["tool_T_camera"]))
        lines.append(_frame(f"{cam['base_frame']} -> board", cam["base_T_board"]))
    intr = cam["intrinsics"]
    K = np.array(intr["camera_matrix"])
    how = f"{', '.join(intr['refined'])} refined" if intr["refined"] else "as given"
    lines.append(f"  intrinsics ({how}): fx {K[0, 0]:.3f}, fy {K[1, 1]:.3f}, cx {K[0, 2]:.3f}, cy {K[1, 2]:.3f} px, "
                 f"{intr['model']} " + ", ".join(f"{v:.4g}" for v in intr["distortion"]))
    worst = max((im for im in cam["images"] if im["fitted"]), key=lambda im: im["rms"])
    noise = "" if cam.get("corner_noise") is None else f"; each image's own PnP: {pixels(cam['corner_noise'])}"
    lines.append(f"  reprojection RMS {pixels(cam['reprojection_rms'])} over {cam['corners']} corners "
                 f"(before {pixels(cam['reprojection_rms_before'])}{noise}); worst image {worst['name']} "
                 f"{pixels(worst['rms'])}")
    return lines
