"""Camera files (calib.data.intrinsics, calib.data.corners, calib.data.boards): ROS camera_info and OpenCV
FileStorage intrinsics, the corner campaign's npz round trip and its validation, the boards' checks."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import camera_setup, corner_campaign

import calib
from calib.data.boards import Board
from calib.data.intrinsics import camera_info_yaml, load_intrinsics
from calib.exceptions import DataError, InputFileError
from calib.model.camera import CameraModel


def test_ros_camera_info_round_trips(tmp_path):
    cam, _ = camera_setup()
    p = tmp_path / "camera.yaml"
    p.write_text(camera_info_yaml(cam))
    got = load_intrinsics(p)
    assert got.model == "plumb_bob" and got.size == cam.size and np.array_equal(got.intrinsics, cam.intrinsics)


def test_ros_rational_polynomial_as_camera_calibration_writes_it(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("image_width: 1280\nimage_height: 960\ncamera_name: narrow_stereo\ncamera_matrix:\n  rows: 3\n"
                 "  cols: 3\n  data: [1000.5, 0, 640.2, 0, 1001.5, 479.8, 0, 0, 1]\n"
                 "distortion_model: rational_polynomial\ndistortion_coefficients:\n  rows: 1\n  cols: 8\n"
                 "  data: [0.1, -0.2, 0.001, 0.002, 0.01, 0.3, -0.1, 0.02]\n")
    cam = load_intrinsics(p)
    assert cam.model == "rational_polynomial" and cam.matrix[1, 1] == 1001.5 and cam.distortion[5] == 0.3


def test_opencv_filestorage(tmp_path):
    cv2 = pytest.importorskip("cv2")
    cam, _ = camera_setup()
    p = tmp_path / "ost.yaml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", cam.width)
    fs.write("image_height", cam.height)
    fs.write("camera_matrix", cam.matrix)
    fs.write("distortion_coefficients", cam.distortion.reshape(1, -1))
    fs.release()
    got = load_intrinsics(p)
    assert got.model == "plumb_bob" and np.abs(got.intrinsics - cam.intrinsics).max() < 1e-12


@pytest.mark.parametrize("text, needle", [
    ("image_width: 640\nimage_height: 480\ndistortion_coefficients: [0, 0, 0, 0, 0]\n", "no camera matrix"),
    ("image_width: 640\ncamera_matrix: [1, 0, 1, 0, 1, 1, 0, 0, 1]\ndistortion_coefficients: [0, 0, 0, 0, 0]\n",
     "no image height"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: [500, 0, 320, 0, 500, 240, 0, 0, 1]\n"
     "distortion_model: equidistant\ndistortion_coefficients: [0, 0, 0, 0]\n", "not supported"),
])
def test_bad_intrinsics_files(tmp_path, text, needle):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    with pytest.raises(DataError, match=needle):
        load_intrinsics(p)
    p.write_text("[1, 2")
    with pytest.raises(InputFileError, match="YAML"):
        load_intrinsics(p)


def test_corner_campaign_round_trips_and_loads_as_a_campaign(tmp_path, ur5):
    meas, *_ = corner_campaign(ur5, "eye-in-hand", 6, 0.2, seed=1, n_test=0)
    p = tmp_path / "corners.npz"
    calib.save_measurements(p, meas)
    got = calib.load_measurements(p)
    c, g = meas.corners, got.corners
    assert got.kind == "corners" and g.mount == "eye-in-hand" and g.images == c.images and g.board == c.board
    assert np.array_equal(g.pixels, c.pixels, equal_nan=True) and np.array_equal(got.pose, meas.pose)
    assert np.array_equal(g.camera.intrinsics, c.camera.intrinsics)
    sub = got.subset([1, 3])
    assert sub.corners.images == (c.images[1], c.images[3]) and len(sub) == 2
    with pytest.raises(DataError, match="camera data are written as .npz"):
        calib.save_measurements(tmp_path / "c.csv", meas)


def test_corner_campaign_validation(tmp_path, ur5):
    meas, *_ = corner_campaign(ur5, "eye-to-hand", 6, 0.2, seed=2, n_test=0)
    arrays = dict(np.load(_saved(tmp_path, meas)))
    for change, needle in (
        (dict(mount=np.array("on-the-wall")), "mount must be"),
        (dict(corners=arrays["corners"][:, :3]), "C >= 6"),
        (dict(image=arrays["image"][:3]), "names for 6 images"),
        (dict(corners=arrays["corners"] + 2000.0), "outside the 640 x 480 image"),
        (dict(board_points=arrays["board_points"] + [0, 0, 0.01]), "plane"),
    ):
        bad = tmp_path / "bad.npz"
        np.savez(bad, **{**arrays, **change})
        with pytest.raises(DataError, match=needle):
            calib.load_measurements(bad)
    few = arrays["corners"].copy()
    few[2, 3:] = np.nan
    np.savez(tmp_path / "few.npz", **{**arrays, "corners": few})
    with pytest.raises(DataError, match="has 3 corners"):
        calib.load_measurements(tmp_path / "few.npz")


def _saved(tmp_path, meas):
    p = tmp_path / "ok.npz"
    calib.save_measurements(p, meas, force=True)
    return p


@pytest.mark.parametrize("args, needle", [
    (("charuco", (7, 5), 30.0, 22.0, "DICT_5X5_100"), "millimetres given for metres"),
    (("charuco", (7, 5), 0.03, 0.04, "DICT_5X5_100"), "smaller than --square"),
    (("charuco", (7, 5), 0.03, 0.022, "DICT_9X9_1"), "unknown ArUco dictionary"),
    (("charuco", (12, 9), 0.03, 0.022, "DICT_4X4_50"), "more than DICT_4X4_50"),
    (("chessboard", (7, 5), 0.03), "looks the same turned by 180"),
    (("chessboard", (6, 6), 0.03), "turned by 90"),
    (("circles", (4, 10), 0.02), "odd number of rows"),
])
def test_bad_boards(args, needle):
    with pytest.raises(DataError, match=needle):
        Board(*args)


def test_board_points():
    b = Board("circles", (4, 11), 0.02)
    assert b.points.shape == (44, 3) and np.allclose(b.points[5], [0.06, 0.02, 0.0])  # row 1: x = (2 j + 1) s
    assert Board("chessboard", (8, 5), 0.03).points.shape == (28, 3)
    cam = CameraModel(np.eye(3) * [500, 500, 1] + [[0, 0, 320], [0, 0, 240], [0, 0, 0]], np.zeros(5), "plumb_bob",
                      640, 480)
    assert cam.size == (640, 480)
