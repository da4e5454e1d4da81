"""Issue 27's goals on rendered images: a camera and a printed board, side by side on the same images.

A UR5 with 1 mm / 2 mrad joint errors per component, a 1280 x 960 camera (plumb_bob distortion) and
a 7 x 5 ChArUco board (3 cm squares, DICT_5X5_100), eye to hand (camera fixed, board on tool0) and
eye in hand (camera on tool0, board on the table). The true set-up is the same for every seed; each
seed draws its own 40 training views (rendered, blur 1.5 px, image noise 16 grey levels: about 0.3 px of
corner noise) and 20 held-out configurations (predicted against the truth, no image needed).

Printed per mount and seed, the held-out error [mm] of the board's centre in the camera frame (eye
to hand) or of the camera's position in the board frame (eye in hand):

- ``corners``: ``calib identify`` on the corner campaign (the reprojection error of every corner);
- ``PnP poses``: ``calib identify`` on the per-image PnP board poses as pose data (the route before);
- ``OpenCV``: OpenCV's ``calibrateRobotWorldHandEye`` (Shah) on the nominal kinematics;
- ``refined``: intrinsics off by 1 % (focal) and 2 px (centre), ``--refine-intrinsics`` (focal lengths and
  centre); ``off``: the same intrinsics not refined; and the held-out corners' pixels of both against their
  true pixels [px] (what the camera sees: a focal length's error is a depth error in millimetres);
- beside them ``--refine-intrinsics`` started at the true intrinsics on the same images, and the predicted std
  of the measured frame with the intrinsics free over that with them held: what the views themselves
  determine (no start can do better than the campaign's information);

then the goals: corners <= 0.7 x PnP poses and <= 0.3 x OpenCV; refined within 10 % of corners; the
reprojection RMS after the fit against the rendered corner noise (detected minus true corners) within
10 %; the predicted std of the camera frame (eye to hand: base_T_camera; eye in hand: tool0_T_camera)
against its spread over the seeds within 30 %; and, whole process on seed 0, ``calib images`` under 5 s
and ``calib identify`` under 2 s (timed with OPENBLAS_NUM_THREADS=1).

    OPENBLAS_NUM_THREADS=1 python benchmarks/camera.py [--seeds 5] [--mount eye-in-hand] [--small]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import calib
from calib.data.boards import Board
from calib.data.detection import detect_board
from calib.data.intrinsics import camera_info_yaml
from calib.model.camera import CameraModel
from calib.model.evaluator import KinematicEvaluator
from calib.simulation.rendering import draw_views, make_scene, render_campaign

MOUNTS = ("eye-to-hand", "eye-in-hand")
BOARD = Board("charuco", (7, 5), 0.03, 0.022, "DICT_5X5_100")
BOARD_ARGS = ["--board", "charuco", "--squares", "7x5", "--square", "0.03", "--marker", "0.022", "--dictionary",
              "DICT_5X5_100"]
BLUR, IMAGE_NOISE = 1.5, 16.0


def camera_model(width: int, height: int) -> CameraModel:
    f = 1000.0 * width / 1280
    K = np.array([[f, 0.0, width / 2 - 3.5], [0.0, f, height / 2 + 2.2], [0.0, 0.0, 1.0]])
    return CameraModel(K, [-0.12, 0.08, 0.0005, -0.0003, -0.01], "plumb_bob", width, height)


def perturbed(cam: CameraModel) -> CameraModel:
    """1 % on the focal lengths, 2 px on the centre."""
    t = cam.intrinsics.copy()
    t[:2] *= 1.01
    t[2:4] += 2.0
    return cam.with_intrinsics(t)


def measured_frames(result: calib.CalibrationResult, robot, q: np.ndarray) -> np.ndarray:
    """The measured frame in the instrument frame (N x 4 x 4) predicted by a calibration."""
    p, R = calib.Calibration.of(robot, result).measure(robot.chain_names, q)
    H = np.tile(np.eye(4), (len(q), 1, 1))
    H[:, :3, :3], H[:, :3, 3] = R, p[:, 0]
    return H


def held_out_error(mount: str, predicted: np.ndarray, true_camera_T_board: np.ndarray) -> float:
    """RMS [m]: eye to hand the board's centre in the camera frame, eye in hand the camera in the board frame."""
    if mount == "eye-to-hand":
        c = np.array([*(np.array(BOARD.extent) / 2), 0.0])
        got = predicted[:, :3, :3] @ c + predicted[:, :3, 3]
        want = true_camera_T_board[:, :3, :3] @ c + true_camera_T_board[:, :3, 3]
    else:
        got, want = predicted[:, :3, 3], np.linalg.inv(true_camera_T_board)[:, :3, 3]
    return float(np.sqrt(np.mean(np.sum((got - want) ** 2, axis=1))))


def held_out_pixels(result: calib.CalibrationResult, predicted: np.ndarray, true_camera_T_board: np.ndarray,
                    camera: CameraModel) -> float:
    """RMS distance [px] of the held-out views' corners predicted (the calibration's frames and intrinsics)
    from their true pixels (the true frames through the true camera)."""
    i = result.camera["intrinsics"]
    cam = CameraModel(i["camera_matrix"], i["distortion"], i["model"], i["width"], i["height"])
    mount = result.camera["mount"]
    H = predicted if mount == "eye-to-hand" else np.linalg.inv(predicted)
    c = BOARD.points
    got = cam.project(np.einsum("nij,kj->nki", H[:, :3, :3], c) + H[:, None, :3, 3])
    T = true_camera_T_board
    want = camera.project(np.einsum("nij,kj->nki", T[:, :3, :3], c) + T[:, None, :3, 3])
    return float(np.sqrt(np.mean(np.sum((got - want) ** 2, axis=2))))


def opencv_hand_eye(robot, meas: calib.Measurements) -> tuple[pin.SE3, pin.SE3]:
    """OpenCV's robot-world hand-eye on the nominal kinematics: (instrument_T_base, tool_T_measured)."""
    import cv2

    ev = KinematicEvaluator(robot, tool_rotation=True)
    ev.set_parameters(np.zeros(ev.layout.size), pin.SE3.Identity())
    p, R, _, _ = ev.measure(robot.configurations(meas.joint_names, meas.q), jacobian=False)
    A = np.tile(np.eye(4), (len(p), 1, 1))
    A[:, :3, :3], A[:, :3, 3] = R, p[:, 0]
    Ai, Bi = np.linalg.inv(A), np.linalg.inv(meas.pose)  # OpenCV: cTw = cTg gTb bTw
    def rt(H):
        return [np.ascontiguousarray(h[:3, :3]) for h in H], [np.ascontiguousarray(h[:3, 3:4]) for h in H]

    R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(*rt(Bi), *rt(Ai))
    Y = pin.SE3(np.asarray(R_bw), np.asarray(t_bw).reshape(3))
    X = pin.SE3(np.asarray(R_gc), np.asarray(t_gc).reshape(3)).inverse()
    return Y, X


def predict_hand_eye(robot, Y: pin.SE3, X: pin.SE3, q: np.ndarray) -> np.ndarray:
    ev = KinematicEvaluator(robot, tool_rotation=True)
    ev.set_parameters(np.zeros(ev.layout.size), pin.SE3.Identity())
    p, R, _, _ = ev.measure(robot.configurations(robot.chain_names, q), jacobian=False)
    out = np.empty((len(q), 4, 4))
    for i in range(len(q)):
        out[i] = (Y * pin.SE3(R[i], p[i, 0]) * X).homogeneous
    return out


def camera_frame(result: calib.CalibrationResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera frame (4 x 4) and its predicted position [m] and rotation [rad] std."""
    cam = result.camera
    f = cam["base_T_camera"] if "base_T_camera" in cam else cam["tool_T_camera"]
    return np.array(f["matrix"]), np.array(f["std_xyz"]), np.array(f["std_rotation"])


def run_seed(robot, scene, mount: str, seed: int, n: int, n_test: int, folder: Path, blur: float = BLUR,
             image_noise: float = IMAGE_NOISE, model: str = "auto") -> dict:
    """One seed: render, detect, identify by every route, score on held-out configurations."""
    rng = np.random.default_rng(1000 + seed)
    imgs = folder / f"{mount}-{seed}"
    truth = render_campaign(robot, scene.camera, BOARD, mount, n, imgs, seed=seed, blur=blur, image_noise=image_noise,
                            scene=scene, force=True)
    q_test, T_test = draw_views(robot, scene, n_test, rng, partly_out=0.0)
    det = detect_board(imgs, imgs / "joints.csv", BOARD, mount, scene.camera)
    meas = det.measurements
    c = meas.corners
    at = [list(truth["image"]).index(s) for s in c.images]
    noise = float(np.sqrt(np.nanmean(np.sum((c.pixels - truth["true_corners"][at]) ** 2, axis=2))))
    out = {"images": len(c.images), "corners": c.n_corners, "corner_noise": noise}
    res = calib.identify(robot, meas, model=model)
    H = measured_frames(res, robot, q_test)
    out["corners_err"] = held_out_error(mount, H, T_test)
    out["corners_px"] = held_out_pixels(res, H, T_test, scene.camera)
    out["rms_after"] = res.camera["reprojection_rms"]
    out["frame"] = camera_frame(res)
    poses = calib.Measurements(q=meas.q, joint_names=meas.joint_names, pose=meas.pose)
    res_p = calib.identify(robot, poses, model=model)
    out["pnp_err"] = held_out_error(mount, measured_frames(res_p, robot, q_test), T_test)
    Y, X = opencv_hand_eye(robot, poses)
    out["opencv_err"] = held_out_error(mount, predict_hand_eye(robot, Y, X, q_test), T_test)
    off = detect_board(imgs, imgs / "joints.csv", BOARD, mount, perturbed(scene.camera)).measurements
    out["off_err"] = held_out_error(mount, measured_frames(calib.identify(robot, off, model=model), robot, q_test),
                                    T_test)
    res_t = calib.identify(robot, meas, model=model, refine_intrinsics=True)  # the same images, started at the truth
    out["refined_true_err"] = held_out_error(mount, measured_frames(res_t, robot, q_test), T_test)
    out["std_ratio"] = res_t.camera["prediction_std"] / res.camera["prediction_std"]
    res_r = calib.identify(robot, off, model=model, refine_intrinsics=True)
    H = measured_frames(res_r, robot, q_test)
    out["refined_err"] = held_out_error(mount, H, T_test)
    out["refined_px"] = held_out_pixels(res_r, H, T_test, scene.camera)
    K = np.array(res_r.camera["intrinsics"]["camera_matrix"])
    out["refined_K"] = (K[0, 0] - scene.camera.matrix[0, 0], K[0, 2] - scene.camera.matrix[0, 2])
    return out


def whole_process(mount: str, folder: Path, camera: CameraModel) -> tuple[float, float]:
    """Seconds of ``calib images`` and ``calib identify`` as processes on seed 0's images."""
    imgs = folder / f"{mount}-0"
    yaml = folder / "camera.yaml"
    yaml.write_text(camera_info_yaml(camera))
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    cli = [sys.executable, "-m", "calib.cli"]
    t0 = time.perf_counter()
    subprocess.run([*cli, "images", "--images", str(imgs), "--joints", str(imgs / "joints.csv"), "--intrinsics",
                    str(yaml), *BOARD_ARGS, "--mount", mount, "--out", str(folder / "c.npz"), "--force"], check=True,
                   env=env, stdout=subprocess.DEVNULL)
    t1 = time.perf_counter()
    subprocess.run([*cli, "identify", "--robot", "ur5", "--data", str(folder / "c.npz"), "--out", str(folder / "r"),
                    "--force"], check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return t1 - t0, time.perf_counter() - t1


def spread(frames: list) -> tuple[float, float, float, float]:
    """RMS over components of the spread over seeds of the camera frame (position [m], rotation [rad])
    and of its predicted std."""
    T = np.array([f[0] for f in frames])
    p = T[:, :3, 3]
    R0 = T[0, :3, :3]
    w = np.array([pin.log3(R @ R0.T) for R in T[:, :3, :3]])
    sp = float(np.sqrt(np.mean(np.var(p, axis=0, ddof=1))))
    sw = float(np.sqrt(np.mean(np.var(w, axis=0, ddof=1))))
    pp = float(np.sqrt(np.mean([f[1] ** 2 for f in frames])))
    pw = float(np.sqrt(np.mean([f[2] ** 2 for f in frames])))
    return sp, pp, sw, pw


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--images", type=int, default=40)
    ap.add_argument("--held-out", type=int, default=20)
    ap.add_argument("--mount", choices=MOUNTS, help="one mount only (default both)")
    ap.add_argument("--small", action="store_true", help="480 x 360, 8 images, 1 seed, lighter noise, --model full, "
                    "no timing (the test)")
    a = ap.parse_args(argv)
    size, n, seeds, n_test = ((480, 360), 8, 1, 4) if a.small else ((1280, 960), a.images, a.seeds, a.held_out)
    look = dict(blur=1.0, image_noise=4.0, model="full") if a.small else {}
    robot = calib.load_robot(robot="ur5")
    camera = camera_model(*size)
    rng = np.random.default_rng(7)
    # 1 mm / 2 mrad per component on every joint, the same true robot and set-up for every seed
    lay = calib.ParameterLayout.for_robot(robot)
    errors = np.concatenate([1e-3 * rng.standard_normal((len(robot.chain), 3)),
                             2e-3 * rng.standard_normal((len(robot.chain), 3))], axis=1)
    x = np.zeros(lay.size)
    x[lay.joint_slice(0).start : lay.tool_slice().start] = errors.reshape(-1)
    print(f"UR5, 1 mm / 2 mrad joint errors, {size[0]} x {size[1]} camera, 7x5 ChArUco, {n} training images, "
          f"{n_test} held-out configurations, blur {look.get('blur', BLUR)} px, image noise "
          f"{look.get('image_noise', IMAGE_NOISE):g}, --model {look.get('model', 'auto')}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for mount in MOUNTS if a.mount is None else (a.mount,):
            scene = make_scene(robot, camera, BOARD, mount, np.random.default_rng(3), errors=x)
            rows = [run_seed(robot, scene, mount, s, n, n_test, folder, **look) for s in range(seeds)]
            _print(mount, rows, n)
            if not a.small:
                t_det, t_id = whole_process(mount, folder, camera)
                print(f"  whole process on seed 0: calib images {t_det:.2f} s (goal < 5), calib identify "
                      f"{t_id:.2f} s (goal < 2)")
    return 0


def _print(mount: str, rows: list[dict], n: int) -> None:
    print(f"\n{mount}: held-out error [mm] per seed (images used, corners detected; the routes; the rendered corner "
          "noise and the fit's reprojection RMS [px])")
    print(f"  {'seed':>4s} {'images':>6s} {'corners':>8s} {'corners':>8s} {'PnP poses':>10s} {'OpenCV':>8s} "
          f"{'off':>8s} "
          f"{'refined':>8s} {'noise px':>9s} {'fit px':>7s}")
    for s, r in enumerate(rows):
        print(f"  {s:4d} {r['images']:6d} {r['corners']:8d} {1e3 * r['corners_err']:8.3f} {1e3 * r['pnp_err']:10.3f} "
              f"{1e3 * r['opencv_err']:8.3f} {1e3 * r['off_err']:8.3f} {1e3 * r['refined_err']:8.3f} "
              f"{r['corner_noise']:9.3f} {r['rms_after']:7.3f}")
    mean = {k: float(np.mean([r[k] for r in rows])) for k in ("corners_err", "pnp_err", "opencv_err", "refined_err",
                                                                "corner_noise", "rms_after", "corners_px",
                                                                "refined_px")}
    print(f"  corners / PnP poses {mean['corners_err'] / mean['pnp_err']:.2f} (goal <= 0.7), corners / OpenCV "
          f"{mean['corners_err'] / mean['opencv_err']:.2f} (goal <= 0.3), refined / corners "
          f"{mean['refined_err'] / mean['corners_err']:.2f} (goal <= 1.1), fit RMS / corner noise "
          f"{mean['rms_after'] / mean['corner_noise']:.3f} (goal 0.9 .. 1.1)")
    print(f"  held-out corners' pixels [px], true intrinsics {mean['corners_px']:.4f}, refined "
          f"{mean['refined_px']:.4f} "
          f"(ratio {mean['refined_px'] / mean['corners_px']:.2f})")
    bound = float(np.mean([r["refined_true_err"] for r in rows]))
    print(f"  refined from the true intrinsics on the same images {1e3 * bound:.4f} mm (refined / that "
          f"{mean['refined_err'] / bound:.2f}); predicted std with the intrinsics free / held "
          f"{np.mean([r['std_ratio'] for r in rows]):.2f}: what {n} views determine of the focal length")
    dK = np.array([r["refined_K"] for r in rows])
    print(f"  refined intrinsics minus the truth: fx {np.abs(dK[:, 0]).mean():.3f} px, cx "
          f"{np.abs(dK[:, 1]).mean():.3f} "
          "px (started 1 % and 2 px off)")
    if len(rows) > 2:
        sp, pp, sw, pw = spread([r["frame"] for r in rows])
        print(f"  camera frame over {len(rows)} seeds: position spread {1e3 * sp:.4f} mm, predicted std {1e3 * pp:.4f} "
              f"mm (ratio {sp / pp:.2f}); rotation spread {1e3 * sw:.4f} mrad, predicted {1e3 * pw:.4f} mrad (ratio "
              f"{sw / pw:.2f}); goal 0.7 .. 1.3")


if __name__ == "__main__":
    sys.exit(main())
