"""Camera data: the corners of a printed board detected in every image, with the camera model and
the board's geometry (:class:`CornerObservations`), as ``calib images`` writes them into a campaign.

A corner campaign is a :class:`calib.data.measurements.Measurements` whose ``corners`` holds these
observations and whose ``pose`` holds, per image, the board pose a per-image PnP found (the start of
the identification, and what the campaign checks read): with the camera fixed in the world
(``eye-to-hand``) the camera is the instrument and ``pose`` the board's frame in the camera frame;
with the camera on the tool (``eye-in-hand``) the board is the instrument and ``pose`` the camera's
frame in the board frame. The camera frame is OpenCV's (z forward, x right, y down: ROS's optical
frame); the board frame has its origin at the board's first corner, z into the board
(:mod:`calib.data.boards`).

Keys of the ``.npz`` (with ``q``, ``joint_names`` and ``pose`` as for every campaign,
:mod:`calib.data.npz`): ``corners`` N x C x 2 [px] (NaN: not detected), ``board_points`` C x 3 [m],
``camera_matrix`` 3 x 3 [px], ``distortion`` and ``distortion_model`` (:mod:`calib.model.camera`),
``image_size`` (width, height) [px], ``mount``, ``image`` (N names), ``board`` (the board's
description, JSON text), ``pnp_rms`` (N, the per-image PnP reprojection RMS [px]) and optionally
``image_dir`` (where the images were read, for ``calib report``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import DataError
from ..model.camera import CameraModel

EYE_TO_HAND, EYE_IN_HAND = "eye-to-hand", "eye-in-hand"
MOUNTS = (EYE_TO_HAND, EYE_IN_HAND)
#: Corners an image needs to enter a campaign: a board pose needs 4, and a few more tell a misdetection.
MIN_CORNERS = 6
#: A detected corner may lie this far outside the image [px] (sub-pixel refinement at the border).
BORDER = 2.0
#: The npz keys of a corner campaign (besides q, joint_names and pose).
KEYS = ("corners", "board_points", "camera_matrix", "distortion", "distortion_model", "image_size", "mount",
        "image", "board", "pnp_rms")


@dataclass(frozen=True, eq=False)
class CornerObservations:
    """The corners detected in N images of a board (module docstring).

    Attributes:
        pixels: N x C x 2 detected corners [px] (NaN rows: corner not detected in that image).
        board_points: C x 3 corner coordinates in the board frame [m] (z = 0).
        camera: the camera model the corners were detected with (:class:`calib.model.camera.CameraModel`).
        mount: :data:`EYE_TO_HAND` (camera fixed, board on the tool) or :data:`EYE_IN_HAND`.
        images: N image names (as in ``joints.csv``).
        board: the board's description (``kind``, ``squares``, ``square`` [m], ...).
        pnp_rms: N per-image PnP reprojection RMS [px]: the corner noise each image shows alone.
        image_dir: the folder the images were read from ("" if unknown).

    Raises:
        DataError: shapes, values or names that do not make a campaign (one line, naming the image).
    """

    pixels: np.ndarray
    board_points: np.ndarray
    camera: CameraModel
    mount: str
    images: tuple[str, ...]
    board: dict = field(default_factory=dict)
    pnp_rms: np.ndarray | None = None
    image_dir: str = ""

    def __post_init__(self) -> None:
        uv = np.array(self.pixels, dtype=float)
        c = np.array(self.board_points, dtype=float)
        if uv.ndim != 3 or uv.shape[2] != 2 or uv.shape[1] < MIN_CORNERS:
            raise DataError(f"corners must be N x C x 2 pixel coordinates (C >= {MIN_CORNERS}), got shape {uv.shape}")
        n, C = uv.shape[:2]
        if c.shape != (C, 3) or not np.all(np.isfinite(c)):
            raise DataError(f"board_points must be {C} x 3 finite coordinates [m] (one per corner), got {c.shape}")
        if np.abs(c[:, 2]).max() > 1e-9:
            raise DataError("board_points must lie in the board's plane (z = 0)")
        if self.mount not in MOUNTS:
            raise DataError(f"mount must be {' or '.join(MOUNTS)}, got {self.mount!r}")
        names = tuple(str(s) for s in self.images)
        if len(names) != n:
            raise DataError(f"image: {len(names)} names for {n} images of corners")
        if len(set(names)) != n:
            dup = next(s for s in names if names.count(s) > 1)
            raise DataError(f"image {dup!r} appears twice in the campaign")
        nan = np.isnan(uv)
        if np.any(nan.any(axis=2) & ~nan.all(axis=2)) or np.isinf(uv).any():
            raise DataError("corners: a corner is partly NaN or inf (a corner not detected is a row of NaN)")
        seen = ~nan.any(axis=2)
        few = np.flatnonzero(seen.sum(axis=1) < MIN_CORNERS)
        if len(few):
            raise DataError(f"image {names[few[0]]!r} has {int(seen[few[0]].sum())} corners, fewer than "
                            f"{MIN_CORNERS}: leave it out")
        w, h = self.camera.size
        out = seen & ((uv[..., 0] < -0.5 - BORDER) | (uv[..., 0] > w - 0.5 + BORDER) | (uv[..., 1] < -0.5 - BORDER)
                      | (uv[..., 1] > h - 0.5 + BORDER))
        if out.any():
            i, k = (int(v) for v in np.argwhere(out)[0])
            raise DataError(f"image {names[i]!r}: corner {k} at ({uv[i, k, 0]:.1f}, {uv[i, k, 1]:.1f}) px is outside "
                            f"the {w} x {h} image of the camera model")
        rms = None if self.pnp_rms is None else np.array(self.pnp_rms, dtype=float).reshape(-1)
        if rms is not None and (rms.shape != (n,) or not np.all(np.isfinite(rms)) or np.any(rms < 0)):
            raise DataError(f"pnp_rms must be {n} finite numbers >= 0 [px]")
        for a in (uv, c) + (() if rms is None else (rms,)):
            a.setflags(write=False)
        object.__setattr__(self, "pixels", uv)
        object.__setattr__(self, "board_points", c)
        object.__setattr__(self, "images", names)
        object.__setattr__(self, "pnp_rms", rms)

    @property
    def seen(self) -> np.ndarray:
        """N x C: which corners were detected in each image."""
        return ~np.isnan(self.pixels).any(axis=2)

    @property
    def n_corners(self) -> int:
        """Corners detected over every image."""
        return int(self.seen.sum())

    def subset(self, rows) -> CornerObservations:
        """The images ``rows`` (indices or a boolean mask)."""
        return CornerObservations(self.pixels[rows], self.board_points, self.camera, self.mount,
                                  tuple(np.asarray(self.images, dtype=object)[rows].tolist()), self.board,
                                  None if self.pnp_rms is None else self.pnp_rms[rows], self.image_dir)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The npz arrays (module docstring)."""
        cam = self.camera
        out = {"corners": self.pixels, "board_points": self.board_points, "camera_matrix": cam.matrix,
               "distortion": cam.distortion, "distortion_model": np.array(cam.model),
               "image_size": np.array([cam.width, cam.height]), "mount": np.array(self.mount),
               "image": np.array(self.images, dtype=str), "board": np.array(json.dumps(self.board, sort_keys=True)),
               "pnp_rms": np.zeros(len(self.images)) if self.pnp_rms is None else self.pnp_rms}
        if self.image_dir:
            out["image_dir"] = np.array(self.image_dir)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> CornerObservations:
        """The observations from a campaign's npz arrays.

        Raises:
            DataError: a key missing or of the wrong type.
        """
        missing = [k for k in KEYS if k not in arrays]
        if missing:
            raise DataError(f"a corner campaign needs the arrays {', '.join(KEYS)}; missing {', '.join(missing)}")
        for k in ("corners", "board_points", "camera_matrix", "distortion", "image_size", "pnp_rms"):
            if arrays[k].dtype.kind not in "fiu":
                raise DataError(f"{k} must be numeric, got dtype {arrays[k].dtype}")
        for k in ("distortion_model", "mount", "board", "image"):
            if arrays[k].dtype.kind not in "US":
                raise DataError(f"{k} must be text, got dtype {arrays[k].dtype}")
        size = np.asarray(arrays["image_size"]).reshape(-1)
        if size.shape != (2,):
            raise DataError(f"image_size must be (width, height) [px], got shape {size.shape}")
        try:
            board = json.loads(str(arrays["board"]))
        except json.JSONDecodeError as e:
            raise DataError(f"board must be the board's description as JSON text: {e}") from None
        camera = CameraModel(arrays["camera_matrix"], arrays["distortion"], str(arrays["distortion_model"]),
                             size[0], size[1])
        return cls(arrays["corners"], arrays["board_points"], camera, str(arrays["mount"]),
                   tuple(str(s) for s in np.asarray(arrays["image"]).reshape(-1)), board if isinstance(board, dict)
                   else {}, arrays["pnp_rms"], str(arrays.get("image_dir", "")))
