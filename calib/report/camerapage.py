"""The report of a camera calibration on a corner campaign (``calib report``): per-image reprojection
errors, one image with the detected and the predicted corners drawn, the parameters, and a
self-contained ``report.html``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class CameraReport:
    """A camera calibration on a corner campaign (``calib report``).

    Attributes:
        calibration: the loaded calibration.
        measurements: the corner campaign reported on.
        detected: N x C x 2 detected corners [px] (NaN: not detected).
        before: N x C x 2 corners of the nominal model registered by the robot-world hand-eye of the
            campaign's PnP poses, with the campaign's intrinsics [px].
        after: N x C x 2 corners of the calibrated model with the calibration's intrinsics [px].
    """

    calibration: object
    measurements: object
    detected: np.ndarray
    before: np.ndarray
    after: np.ndarray

    def per_image(self, predicted: np.ndarray) -> np.ndarray:
        """Per image, the RMS over its detected corners of the reprojection distance [px]."""
        return np.sqrt(np.nanmean(np.sum((predicted - self.detected) ** 2, axis=2), axis=1))

    def overall(self, predicted: np.ndarray) -> float:
        return float(np.sqrt(np.nanmean(np.sum((predicted - self.detected) ** 2, axis=2))))


def _corners_of(frames: np.ndarray, corners, camera) -> np.ndarray:
    """Pixels of the board's corners given the measured frames in the instrument frame (N x 4 x 4)."""
    R, p = frames[:, :3, :3], frames[:, :3, 3]
    c = corners.board_points
    if corners.mount == "eye-to-hand":
        X = np.einsum("nij,kj->nki", R, c) + p[:, None]
    else:
        X = np.einsum("nji,nkj->nki", R, c[None] - p[:, None])
    return camera.project(X)


def camera_report_data(calibration_dir, data_path, urdf=None) -> CameraReport:
    """The calibrated and the nominal model's corners on a corner campaign.

    Raises:
        InputFileError: a file missing or invalid, the nominal URDF not found.
        DataError: the data are not a corner campaign of this camera, board and mount.
    """
    import pinocchio as pin

    from ..calibration import load_calibration
    from ..data.npz import load_measurements
    from ..exceptions import DataError, InputFileError
    from ..identification.handeye import robot_world_hand_eye
    from ..model.camera import CameraModel
    from ..model.evaluator import KinematicEvaluator

    cal = load_calibration(calibration_dir)
    cam = cal.result.camera
    meas = load_measurements(data_path)
    c = meas.corners
    if c is None:
        raise DataError(f"{data_path}: {meas.kind} data, but the calibration was made from camera data (a corner "
                        "campaign of calib images)")
    if c.mount != cam["mount"] or c.board != cam["board"] or c.camera.size != (cam["intrinsics"]["width"],
                                                                                 cam["intrinsics"]["height"]):
        raise DataError(f"{data_path}: another set-up than the calibration's (mount, board or image size differ)")
    nominal = cal.nominal(urdf)
    if nominal is None:
        raise InputFileError(cal.result.urdf_path or "result.json", "nominal URDF not found; pass --urdf")
    names = list(meas.joint_names)
    p, R = cal.measure(names, meas.q)
    after_frames = np.tile(np.eye(4), (len(p), 1, 1))
    after_frames[:, :3, :3], after_frames[:, :3, 3] = R, p[:, 0]
    i = cam["intrinsics"]
    camera = CameraModel(i["camera_matrix"], i["distortion"], i["model"], i["width"], i["height"])
    ev = KinematicEvaluator(nominal, tool_rotation=True)
    ev.set_parameters(np.zeros(ev.layout.size), pin.SE3.Identity())
    pn, Rn, _, _ = ev.measure(nominal.configurations(names, meas.q), jacobian=False)
    A = np.tile(np.eye(4), (len(pn), 1, 1))
    A[:, :3, :3], A[:, :3, 3] = Rn, pn[:, 0]
    Y, X = robot_world_hand_eye(A, meas.pose)
    before_frames = np.array([(Y * pin.SE3(a) * X).homogeneous for a in A])
    return CameraReport(cal, meas, c.pixels, _corners_of(before_frames, c, c.camera), _corners_of(after_frames, c,
                                                                                                   camera))


def plot_reprojection(d: CameraReport) -> bytes:
    """Per-image reprojection RMS before and after [px], log scale."""
    from .page import _figure, _png

    fig, ax = _figure(size=(10.0, 4.0))
    b, a = d.per_image(d.before), d.per_image(d.after)
    x = np.arange(len(a))
    ax = ax[0, 0]
    ax.bar(x - 0.2, b, 0.4, label=f"before (nominal + hand-eye): {d.overall(d.before):.3g} px RMS", color="tab:red")
    ax.bar(x + 0.2, a, 0.4, label=f"after (calibrated): {d.overall(d.after):.3g} px RMS", color="tab:blue")
    ax.set_yscale("log")
    ax.set_xlabel("image")
    ax.set_ylabel("reprojection RMS [px]")
    ax.set_title("reprojection error per image")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", alpha=0.3)
    return _png(fig)


def worst_image(d: CameraReport) -> int:
    """The image with the largest reprojection RMS after calibration."""
    return int(np.nanargmax(d.per_image(d.after)))


def plot_corners(d: CameraReport, k: int | None = None) -> bytes:
    """Image ``k`` (default the worst after calibration) with its detected corners (circles) and the
    calibrated model's (crosses), their differences drawn 100 times longer; over the image itself when
    its file is found (the campaign's ``image_dir``), else over a blank frame."""
    from pathlib import Path

    from .page import _figure, _png

    c = d.measurements.corners
    k = worst_image(d) if k is None else k
    w, h = c.camera.size
    fig, ax = _figure(size=(8.0, 8.0 * h / w + 0.6))
    ax = ax[0, 0]
    path = Path(c.image_dir) / c.images[k] if c.image_dir else None
    if path is not None and path.is_file():
        from matplotlib.image import imread

        img = imread(path)
        ax.imshow(img, cmap="gray", extent=(-0.5, w - 0.5, h - 0.5, -0.5))
        where = ""
    else:
        ax.set_facecolor("0.9")
        where = " (image file not found: blank frame)"
    det, pred = d.detected[k], d.after[k]
    seen = ~np.isnan(det).any(axis=1)
    ax.plot(det[seen, 0], det[seen, 1], "o", mfc="none", mec="tab:green", ms=8, label="detected")
    ax.plot(pred[seen, 0], pred[seen, 1], "+", color="tab:red", ms=8, label="calibrated model")
    for a, b in zip(det[seen], pred[seen], strict=True):
        e = a + 100 * (b - a)
        ax.plot([a[0], e[0]], [a[1], e[1]], "-", color="tab:red", lw=0.8)
    rms = float(np.sqrt(np.mean(np.sum((pred[seen] - det[seen]) ** 2, axis=1))))
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_title(f"{c.images[k]}: {seen.sum()} corners, {rms:.3g} px RMS (differences x100){where}", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    return _png(fig)


def camera_html(d: CameraReport, pngs: dict[str, bytes]) -> str:
    """A self-contained page: the summary's camera lines, the per-image table and the PNGs."""
    import base64
    import html

    from .text import summary

    r = d.calibration.result
    e = html.escape
    b, a = d.per_image(d.before), d.per_image(d.after)
    names = d.measurements.corners.images
    seen = d.measurements.corners.seen.sum(axis=1)
    table = "\n".join(f"<tr><td>{e(n)}</td><td>{s}</td><td>{x:.4g}</td><td>{y:.4g}</td></tr>"
                      for n, s, x, y in zip(names, seen, b, a, strict=True))
    imgs = "\n".join(
        f'<h2>{e(name)}</h2>\n<img alt="{e(name)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'
        for name, png in pngs.items())
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>calib report: {e(r.robot)} camera</title>
<style>body{{font-family:sans-serif;max-width:1150px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 8px;text-align:left;font-family:monospace}}img{{max-width:100%}}
pre{{font-size:12px}}</style>
</head><body>
<h1>Camera calibration report: {e(r.robot)}</h1>
<p>Reprojection errors [px]: predicted minus detected corners. Before: the nominal robot registered by the
robot-world hand-eye of the images' PnP poses; after: the calibrated robot and camera.</p>
<pre>{e(summary(r))}</pre>
<h2>per image</h2>
<table><tr><th>image</th><th>corners</th><th>before [px]</th><th>after [px]</th></tr>
{table}
</table>
{imgs}
</body></html>
"""


def write_camera_report(out, calibration_dir, data_path, urdf=None, force: bool = False) -> CameraReport:
    """``calib report`` of a camera calibration: ``reprojection.png``, ``corners.png``,
    ``parameters.png`` and ``report.html``, atomically.

    Raises:
        as :func:`camera_report_data`; OutputError, OutputExistsError.
    """
    from .._util.output import check_output_path, write_folder
    from .page import _figure, plot_parameters

    d = camera_report_data(calibration_dir, data_path, urdf)
    check_output_path(out, [calibration_dir, data_path, urdf, d.calibration.nominal_path], force=force, folder=True,
                      kind="report")
    _figure()

    def write(tmp) -> None:
        pngs = {"reprojection": plot_reprojection(d), "corners": plot_corners(d), "parameters": plot_parameters(d)}
        for name, png in pngs.items():
            (tmp / f"{name}.png").write_bytes(png)
        (tmp / "report.html").write_text(camera_html(d, pngs), encoding="utf-8")

    write_folder(out, write, force=force, kind="report")
    return d
