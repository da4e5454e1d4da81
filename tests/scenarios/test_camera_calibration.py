"""Camera calibration end to end on rendered images (calib simulate --camera ... --images, calib images,
calib identify, calib report, calib compensate): the detection against the rendered truth, eye to hand and eye
in hand against the true robot, calibrated.urdf's camera link through Pinocchio and yourdfpy, and every bad
input of docs/camera.md (one line, exit 2, nothing written)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pinocchio as pin
import pytest
from conftest import camera_setup, predicted_frames, refused

import calib
from calib.cli.entry import main
from calib.data.intrinsics import camera_info_yaml

cv2 = pytest.importorskip("cv2")

BOARD = ["--board", "charuco", "--squares", "7x5", "--square", "0.03", "--marker", "0.022", "--dictionary",
         "DICT_5X5_100"]
N = 12


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """Both mounts rendered at 480 x 360 (12 images each) with their camera.yaml."""
    d = tmp_path_factory.mktemp("camera")
    cam, _ = camera_setup(480, 360)
    (d / "camera.yaml").write_text(camera_info_yaml(cam))
    for mount in ("eye-to-hand", "eye-in-hand"):
        assert main(["simulate", "--robot", "ur5", "--camera", str(d / "camera.yaml"), *BOARD, "--mount", mount,
                     "--images", str(d / mount), "--poses", str(N), "--seed", "2", "--blur", "1.0",
                     "--image-noise", "4"]) == 0
        assert main(["images", "--images", str(d / mount), "--joints", str(d / mount / "joints.csv"), "--intrinsics",
                     str(d / "camera.yaml"), *BOARD, "--mount", mount, "--out", str(d / f"{mount}.npz")]) == 0
    return d


def test_detection_finds_the_rendered_corners(rendered, capsys):
    truth = np.load(rendered / "eye-to-hand" / "truth.npz")
    meas = calib.load_measurements(rendered / "eye-to-hand.npz")
    c = meas.corners
    at = [list(truth["image"]).index(s) for s in c.images]
    err = np.sqrt(np.nansum((c.pixels - truth["true_corners"][at]) ** 2, axis=2))
    assert len(c.images) >= N - 3 and np.nanmax(err) < 0.5 and np.sqrt(np.nanmean(err**2)) < 0.15
    # a corner the truth puts out of the image is never detected
    assert not np.any(c.seen & np.isnan(truth["true_corners"][at]).any(axis=2))
    assert np.all(c.pnp_rms < 0.3) and c.image_dir == str((rendered / "eye-to-hand").resolve())


@pytest.mark.parametrize("kind, squares, square", [("chessboard", "8x5", "0.03"), ("circles", "4x11", "0.02")])
def test_chessboard_and_circle_grid_in_their_order(tmp_path, kind, squares, square):
    cam, _ = camera_setup(480, 360)
    (tmp_path / "c.yaml").write_text(camera_info_yaml(cam))
    board = ["--board", kind, "--squares", squares, "--square", square]
    assert main(["simulate", "--robot", "ur5", "--camera", str(tmp_path / "c.yaml"), *board, "--mount",
                 "eye-to-hand", "--images", str(tmp_path / "i"), "--poses", "4", "--seed", "3"]) == 0
    assert main(["images", "--images", str(tmp_path / "i"), "--joints", str(tmp_path / "i" / "joints.csv"),
                 "--intrinsics", str(tmp_path / "c.yaml"), *board, "--mount", "eye-to-hand", "--out",
                 str(tmp_path / "c.npz")]) == 0
    truth = np.load(tmp_path / "i" / "truth.npz")
    c = calib.load_measurements(tmp_path / "c.npz").corners
    at = [list(truth["image"]).index(s) for s in c.images]
    assert len(at) >= 2  # the corners in the board's order, not turned: within a fraction of a pixel
    assert np.nanmax(np.linalg.norm(c.pixels - truth["true_corners"][at], axis=2)) < 0.5


def _held_out(robot, rendered, mount, n=8, seed=11):
    from calib.simulation.rendering import Scene, draw_views

    t = np.load(rendered / mount / "truth.npz")
    cam, board = camera_setup(480, 360)
    scene = Scene(t["true_parameters"], pin.SE3(t["true_instrument_T_base"]), cam, board, mount)
    return (*draw_views(robot, scene, n, np.random.default_rng(seed), partly_out=0.0), board)


def test_eye_to_hand_predicts_the_board_and_compensates(rendered, tmp_path, ur5, capsys):
    out = tmp_path / "cal"
    assert main(["identify", "--robot", "ur5", "--data", str(rendered / "eye-to-hand.npz"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "reprojection RMS" in text and "camera (eye-to-hand)" in text and "world -> camera_optical_frame" in text
    result = calib.load_calibration(out).result
    # no joint-space term is a candidate of the default for camera data (docs/camera.md)
    assert result.model_selection and not any(c["terms"] for c in result.model_selection["candidates"])
    cam = result.camera
    assert cam["reprojection_rms"] < 0.2 and np.allclose(np.linalg.inv(cam["base_T_camera"]["matrix"]),
                                                         result.instrument_T_base)
    q, T, board = _held_out(ur5, rendered, "eye-to-hand")
    c = np.array([*(np.array(board.extent) / 2), 0.0])
    H = predicted_frames(ur5, result, q)
    err = np.linalg.norm(H[:, :3, :3] @ c + H[:, :3, 3] - (T[:, :3, :3] @ c + T[:, :3, 3]), axis=1)
    assert np.sqrt(np.mean(err**2)) < 5e-4  # the nominal robot misses by millimetres
    # compensate: targets for the board's origin in the camera frame; the true robot reaches them
    np.savez(tmp_path / "targets.npz", position=T[:, :3, 3])
    assert main(["compensate", "--calibration", str(out), "--targets", str(tmp_path / "targets.npz"), "--out",
                 str(tmp_path / "cmd.npz")]) == 0
    cmd = np.load(tmp_path / "cmd.npz")
    from calib.simulation.rendering import Scene, true_board_poses

    t = np.load(rendered / "eye-to-hand" / "truth.npz")
    scene = Scene(t["true_parameters"], pin.SE3(t["true_instrument_T_base"]), *camera_setup(480, 360), "eye-to-hand")
    reached = true_board_poses(ur5, scene, cmd["q"])[:, :3, 3]
    assert np.abs(reached - T[:, :3, 3]).max() < 1e-3
    # the report: per-image reprojection errors and one image with its corners
    assert main(["report", "--calibration", str(out), "--data", str(rendered / "eye-to-hand.npz"), "--out",
                 str(tmp_path / "rep")]) == 0
    assert {"report.html", "reprojection.png", "corners.png", "parameters.png"} <= {
        p.name for p in (tmp_path / "rep").iterdir()}
    assert "image_0" in (tmp_path / "rep" / "report.html").read_text()
    # the camera for tf: its optical frame in the base frame, result.json's base_T_camera
    assert main(["export", "--calibration", str(out), "--format", "static-transform", "--out",
                 str(tmp_path / "camera.launch.py")]) == 0
    (line,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.lstrip().startswith("ros2 run")]
    args = line.split()
    value = {a[2:]: float(args[k + 1]) for k, a in enumerate(args[:-4]) if a.startswith("--")}
    assert args[-4:] == ["--frame-id", "world", "--child-frame-id", "camera_optical_frame"]
    M = pin.XYZQUATToSE3(np.array([value[k] for k in ("x", "y", "z", "qx", "qy", "qz", "qw")]))
    np.testing.assert_allclose(M.homogeneous, cam["base_T_camera"]["matrix"], atol=1e-12)


def test_eye_in_hand_urdf_carries_the_camera(rendered, tmp_path, ur5):
    out = tmp_path / "cal"
    assert main(["identify", "--robot", "ur5", "--data", str(rendered / "eye-in-hand.npz"), "--out", str(out),
                 "--model", "full"]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["measurement"] == "corners" and "tool_T_camera" in result["camera"]
    robot = calib.load_robot(out / "calibrated.urdf", tool="camera_optical_frame")
    q, T, _ = _held_out(ur5, rendered, "eye-in-hand")
    board_T_base = pin.SE3(np.array(result["instrument_T_base"]))
    m, d = robot.model, robot.model.createData()
    fid = m.getFrameId("camera_optical_frame")
    urdf_names = robot.chain_names
    Q = robot.configurations(urdf_names, q)
    got = []
    for qi in Q:
        pin.framesForwardKinematics(m, d, qi)
        got.append((board_T_base * d.oMf[fid]).homogeneous)
    got = np.array(got)
    want = np.linalg.inv(T)  # board_T_camera, true
    assert np.abs(got[:, :3, 3] - want[:, :3, 3]).max() < 2e-3
    yourdfpy = pytest.importorskip("yourdfpy")
    urdf = yourdfpy.URDF.load(str(out / "calibrated.urdf"), load_meshes=False, build_scene_graph=True)
    urdf.update_cfg(dict(zip(urdf_names, q[0], strict=True)))
    base = m.frames[1].name
    assert np.abs(urdf.get_transform("camera_optical_frame", base) - (board_T_base.inverse().homogeneous @ got[0])
                  ).max() < 1e-9


def _images_copy(rendered, tmp_path, mount="eye-to-hand"):
    dst = tmp_path / "imgs"
    shutil.copytree(rendered / mount, dst, ignore=shutil.ignore_patterns("truth.npz", "calib-manifest.json"))
    return dst


def _detect(tmp_path, imgs, *extra, intrinsics=None, board=BOARD):
    return ["images", "--images", str(imgs), "--joints", str(imgs / "joints.csv"), "--intrinsics",
            str(intrinsics or imgs.parent / "camera.yaml"), *board, "--mount", "eye-to-hand", "--out",
            str(tmp_path / "out.npz"), *extra]


@pytest.fixture
def imgs(rendered, tmp_path):
    d = _images_copy(rendered, tmp_path)
    shutil.copy(rendered / "camera.yaml", tmp_path / "camera.yaml")
    return d


def _rewrite(imgs, fn):
    for p in sorted(imgs.glob("*.png")):
        cv2.imwrite(str(p), fn(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)))


def _keep(imgs, n):
    """Only the first ``n`` images and their rows."""
    for p in sorted(imgs.glob("*.png"))[n:]:
        p.unlink()
    lines = (imgs / "joints.csv").read_text().splitlines()
    (imgs / "joints.csv").write_text("\n".join(lines[: n + 1]) + "\n")


def test_bad_images_no_board(imgs, tmp_path, capsys):
    rng = np.random.default_rng(0)
    _keep(imgs, 3)
    _rewrite(imgs, lambda img: np.clip(128 + 10 * rng.standard_normal(img.shape), 0, 255).astype(np.uint8))
    refused(capsys, _detect(tmp_path, imgs), "no charuco board found in any of the 3 images")
    assert not (tmp_path / "out.npz").exists()


def test_bad_images_wrong_dictionary(imgs, tmp_path, capsys):
    _keep(imgs, 5)
    board = [*BOARD[:-1], "DICT_4X4_50"]
    refused(capsys, _detect(tmp_path, imgs, board=board), "DICT_5X5_100", ": wrong --dictionary?")
    assert not (tmp_path / "out.npz").exists()


def test_bad_images_square_in_millimetres(imgs, tmp_path, capsys):
    board = [*BOARD[:5], "30", "--marker", "22", *BOARD[-2:]]
    refused(capsys, _detect(tmp_path, imgs, board=board), "millimetres given for metres")


def test_bad_images_names_and_joints_rows(imgs, tmp_path, capsys):
    lines = (imgs / "joints.csv").read_text().splitlines()
    (imgs / "joints.csv").write_text("\n".join(lines[:-1]) + "\n")
    refused(capsys, _detect(tmp_path, imgs), f"image 'image_{N - 1:03d}.png' has no row in")
    (imgs / "joints.csv").write_text("\n".join([*lines, "gone.png," + lines[1].split(",", 1)[1]]) + "\n")
    refused(capsys, _detect(tmp_path, imgs), "names image 'gone.png', which is not in the images' folder")
    assert not (tmp_path / "out.npz").exists()


def test_bad_images_intrinsics_of_another_resolution(imgs, tmp_path, capsys):
    cam, _ = camera_setup(640, 480)
    (tmp_path / "other.yaml").write_text(camera_info_yaml(cam))
    refused(capsys, _detect(tmp_path, imgs, intrinsics=tmp_path / "other.yaml"),
            "every image is 480 x 360 px but the intrinsics are for 640 x 480")


def test_bad_images_mirrored_board(imgs, tmp_path, capsys):
    _keep(imgs, 5)
    _rewrite(imgs, lambda img: cv2.flip(img, 1))
    refused(capsys, _detect(tmp_path, imgs), "printed mirrored")


def test_bad_images_one_image_repeated(imgs, tmp_path, capsys):
    shutil.copy(imgs / "image_003.png", imgs / "image_003_copy.png")
    lines = (imgs / "joints.csv").read_text().splitlines()
    (imgs / "joints.csv").write_text("\n".join([*lines, "image_003_copy.png," + lines[2].split(",", 1)[1]]) + "\n")
    refused(capsys, _detect(tmp_path, imgs), "'image_003.png' and 'image_003_copy.png' are the same image")


def test_bad_campaign_board_moved(rendered, tmp_path, capsys):
    arrays = dict(np.load(rendered / "eye-to-hand.npz"))
    arrays["corners"] = arrays["corners"].copy()
    arrays["corners"][len(arrays["corners"]) // 2:] += [5.0, -3.0]  # the board slid on the flange half-way
    np.savez(tmp_path / "moved.npz", **arrays)
    refused(capsys, ["identify", "--robot", "ur5", "--data", str(tmp_path / "moved.npz"), "--out",
                     str(tmp_path / "cal"), "--model", "full"], "does not close", "moved")
    assert not (tmp_path / "cal").exists()


def test_benchmark_runs_small(capsys):
    from conftest import benchmark

    assert benchmark("camera").main(["--small"]) == 0
    out = capsys.readouterr().out
    assert out.count("corners / PnP poses") == 2 and "refined intrinsics minus the truth" in out


def test_calibrate_intrinsics_from_the_same_images(rendered, tmp_path, capsys):
    out = tmp_path / "c.npz"
    assert main(["images", "--images", str(rendered / "eye-in-hand"), "--joints",
                 str(rendered / "eye-in-hand" / "joints.csv"), "--calibrate-intrinsics", *BOARD, "--mount",
                 "eye-in-hand", "--out", str(out)]) == 0
    assert "intrinsics estimated from the images" in capsys.readouterr().out
    cam, _ = camera_setup(480, 360)
    got = calib.load_measurements(out).corners.camera
    assert abs(got.matrix[0, 0] / cam.matrix[0, 0] - 1) < 0.02
    assert np.abs(got.matrix[:2, 2] - cam.matrix[:2, 2]).max() < 5
