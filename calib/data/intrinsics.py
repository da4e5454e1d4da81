"""Camera intrinsics files: the ROS ``camera_info`` YAML that ``camera_calibration`` writes, and
OpenCV's FileStorage YAML (``%YAML:1.0``, ``!!opencv-matrix``); and the ROS file calib writes.

Read: ``camera_matrix`` (3 x 3, row-major ``data``), ``distortion_coefficients`` (``D``),
``distortion_model`` (``plumb_bob`` or ``rational_polynomial``; for OpenCV's files, from the number of
coefficients: 4 or 5 plumb_bob, 8 rational_polynomial) and the image size ``image_width``,
``image_height`` [px]. Thin-prism and tilted-sensor coefficients (OpenCV's 12 and 14) are refused.
Reading needs PyYAML (ROS files) or OpenCV (FileStorage files): the ``camera`` extra.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..exceptions import DataError, InputFileError
from ..model.camera import DISTORTION, PLUMB_BOB, RATIONAL, CameraModel

_MATRIX = ("camera_matrix", "K", "cameraMatrix", "camera_matrix_left")
_DIST = ("distortion_coefficients", "D", "dist_coeffs", "distCoeffs", "distortion")
_WIDTH = ("image_width", "width")
_HEIGHT = ("image_height", "height")


def load_intrinsics(path: str | Path) -> CameraModel:
    """The camera model of a ROS ``camera_info`` YAML or an OpenCV FileStorage YAML file.

    Raises:
        InputFileError: missing, unreadable, not YAML.
        DataError: a key missing, values of the wrong shape, an unsupported distortion model.
    """
    from .._util.files import MAX_TEXT_BYTES, read_text

    path = Path(path)
    text = read_text(path, MAX_TEXT_BYTES)
    if text.lstrip().startswith("%YAML") or "!!opencv-matrix" in text:
        values = _filestorage(path)
    else:
        values = _ros_yaml(path, text)
    try:
        return _camera(values)
    except DataError as e:
        raise DataError(f"{path}: {e}") from None


def _first(values: dict, keys: tuple[str, ...], what: str):
    for k in keys:
        if k in values and values[k] is not None:
            return values[k]
    raise DataError(f"no {what} ({' or '.join(keys)})")


def _camera(values: dict) -> CameraModel:
    K = np.asarray(_first(values, _MATRIX, "camera matrix"), dtype=float)
    if K.size != 9:
        raise DataError(f"the camera matrix must have 9 values, got {K.size}")
    d = np.asarray(_first(values, _DIST, "distortion coefficients"), dtype=float).reshape(-1)
    model = values.get("distortion_model")
    if model is None:
        model = RATIONAL if d.size == 8 else PLUMB_BOB if d.size in (4, 5) else None
        if model is None and d.size in (12, 14) and not np.any(d[8:]):
            model, d = RATIONAL, d[:8]
        if model is None:
            raise DataError(f"{d.size} distortion coefficients with thin-prism or tilt terms: calib supports "
                            f"{PLUMB_BOB} (5) and {RATIONAL} (8)")
    if model not in DISTORTION:
        raise DataError(f"distortion model {model!r} is not supported ({PLUMB_BOB}, {RATIONAL})")
    try:
        w, h = int(_first(values, _WIDTH, "image width")), int(_first(values, _HEIGHT, "image height"))
    except (TypeError, ValueError):
        raise DataError("the image width and height must be integers [px]") from None
    return CameraModel(K.reshape(3, 3), d, str(model), w, h)


def _ros_yaml(path: Path, text: str) -> dict:
    try:
        import yaml
    except ImportError:
        raise DataError("reading a camera_info YAML needs PyYAML: pip install 'calib[camera]'") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise InputFileError(path, f"not a YAML file: {' '.join(str(e).split())[:200]}") from None
    if not isinstance(doc, dict):
        raise InputFileError(path, "not a camera_info YAML (a mapping with camera_matrix, distortion_coefficients, "
                             "image_width, image_height)")
    out = dict(doc)
    for k in _MATRIX + _DIST:
        v = doc.get(k)
        if isinstance(v, dict):  # rows, cols, data
            out[k] = v.get("data")
    return out


def _filestorage(path: Path) -> dict:
    try:
        import cv2
    except ImportError:
        raise DataError("reading an OpenCV FileStorage file needs OpenCV: pip install 'calib[camera]'") from None
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise InputFileError(path, "not a readable OpenCV FileStorage file")
    out: dict = {}
    try:
        for k in _MATRIX + _DIST:
            node = fs.getNode(k)
            if not node.empty():
                out[k] = node.mat()
        for k in _WIDTH + _HEIGHT + ("distortion_model",):
            node = fs.getNode(k)
            if not node.empty():
                out[k] = node.string() if k == "distortion_model" else node.real()
        node = fs.getNode("image_size")
        if not node.empty() and node.isSeq() and node.size() == 2:
            out["image_width"], out["image_height"] = node.at(0).real(), node.at(1).real()
    finally:
        fs.release()
    return out


def camera_info_yaml(camera: CameraModel, name: str = "camera") -> str:
    """The ROS ``camera_info`` YAML of ``camera`` (what ``camera_calibration`` writes; 17 digits)."""
    def row(values) -> str:
        return "[" + ", ".join(repr(float(v)) for v in values) + "]"

    K = camera.matrix
    P = np.hstack([K, np.zeros((3, 1))])
    d = camera.distortion
    return (f"image_width: {camera.width}\nimage_height: {camera.height}\ncamera_name: {name}\n"
            f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: {row(K.reshape(-1))}\n"
            f"distortion_model: {camera.model}\n"
            f"distortion_coefficients:\n  rows: 1\n  cols: {d.size}\n  data: {row(d)}\n"
            f"rectification_matrix:\n  rows: 3\n  cols: 3\n  data: {row(np.eye(3).reshape(-1))}\n"
            f"projection_matrix:\n  rows: 3\n  cols: 4\n  data: {row(P.reshape(-1))}\n")
