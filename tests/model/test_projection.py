"""The camera model (calib.model.camera): OpenCV's projection with its distortion, and analytic Jacobians
against central differences."""

from __future__ import annotations

import numpy as np
import pytest

from calib.exceptions import DataError
from calib.model.camera import CameraModel

K = np.array([[1000.0, 0.0, 640.0], [0.0, 1010.0, 480.0], [0.0, 0.0, 1.0]])
MODELS = {"plumb_bob": [-0.2, 0.08, 0.001, -0.0005, -0.01],
          "rational_polynomial": [0.3, -0.1, 0.001, -0.0005, 0.02, 0.6, -0.05, 0.03]}


def _points(n=60, seed=0):
    return np.random.default_rng(seed).uniform([-0.4, -0.3, 0.8], [0.4, 0.3, 1.5], (n, 3))


@pytest.mark.parametrize("model", sorted(MODELS))
def test_projection_is_opencv_s(model):
    cv2 = pytest.importorskip("cv2")
    cam = CameraModel(K, MODELS[model], model, 1280, 960)
    X = _points()
    ref = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, np.array(MODELS[model]))[0].reshape(-1, 2)
    assert np.abs(cam.project(X) - ref).max() < 1e-9


@pytest.mark.parametrize("model", sorted(MODELS))
def test_jacobians_match_central_differences(model):
    cam = CameraModel(K, MODELS[model], model, 1280, 960)
    X, h = _points(seed=1), 1e-6
    uv, J, T = cam.project(X, jacobian=True)
    Jn = np.stack([(cam.project(X + h * e) - cam.project(X - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)
    th = cam.intrinsics
    Tn = np.stack([(cam.project(X, th + h * e) - cam.project(X, th - h * e)) / (2 * h) for e in np.eye(len(th))],
                  axis=-1)
    assert np.abs(J - Jn).max() < 1e-6 * np.abs(J).max()
    assert np.abs(T - Tn).max() < 1e-6 * np.abs(T).max()
    assert T.shape[-1] == len(cam.names) == 4 + len(MODELS[model])


def test_intrinsics_round_trip_and_points_behind():
    cam = CameraModel(K, MODELS["plumb_bob"], "plumb_bob", 1280, 960)
    assert np.array_equal(cam.with_intrinsics(cam.intrinsics).intrinsics, cam.intrinsics)
    assert np.isnan(cam.project(np.array([[0.1, 0.1, -1.0]]))).all()


@pytest.mark.parametrize("kwargs, needle", [
    (dict(model="fisheye"), "distortion model"),
    (dict(distortion=[0.1, 0.2, 0.0]), "5 distortion coefficients"),
    (dict(matrix=np.array([[1000.0, 1.0, 640], [0, 1000, 480], [0, 0, 1]])), "fx, fy > 0"),
    (dict(width=0), "image size"),
])
def test_bad_camera_models_are_refused(kwargs, needle):
    args = dict(matrix=K, distortion=MODELS["plumb_bob"], model="plumb_bob", width=1280, height=960) | kwargs
    with pytest.raises(DataError, match=needle):
        CameraModel(**args)
