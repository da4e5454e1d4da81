"""The camera's residual block: the reprojection error of every detected corner [px].

Camera data (:mod:`calib.data.corners`) are fitted as pose data are parametrised: the instrument frame
and the measured frame on the tool are the camera and the board (eye to hand: the camera is the
instrument, ``base.*`` its frame, and the board the measured frame, ``tool.*``; eye in hand: the board
is the instrument and the camera the measured frame). The kinematics pass gives, per image, the
measured frame in the instrument frame, ``(R, p)``, and its Jacobians ``Jp`` (d p / d x) and ``Jr``
(its angular velocity in instrument axes per unit x). Corner k, at ``c_k`` in the board frame, is in
the camera frame at

    eye to hand:  X_k = R c_k + p,          dX_k = Jp - [R c_k]x Jr
    eye in hand:  X_k = R^T (c_k - p),      dX_k = R^T ([c_k - p]x Jr - Jp)

and its residual is ``pi(X_k; theta) - m_k`` [px], ``pi`` the camera's projection with its distortion
(:mod:`calib.model.camera`, whose Jacobians d pi / d X and d pi / d theta are analytic) and ``m_k`` the
detected corner: two rows per corner of the board, those of a corner not detected left out. With
``--refine-intrinsics`` the intrinsics ``theta`` are one more parameter block (``camera.fx ..``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data.corners import EYE_TO_HAND, CornerObservations
from ..model.so3 import skew

PIXEL = "pixel"
#: What ``refine_intrinsics`` identifies: ``pinhole`` the focal lengths and the centre (fx, fy, cx, cy;
#: ``True`` means this), ``all`` the distortion coefficients too.
REFINE = ("pinhole", "all")


def refined_count(refine) -> int:
    """How many intrinsics (from fx, in :attr:`calib.model.camera.CameraModel.names`' order) ``refine``
    identifies: 0 (False or None), 4 (True, ``pinhole``) or all (``all``).

    Raises:
        DataError: another value.
    """
    from ..exceptions import DataError

    if refine is None or refine is False or (isinstance(refine, int) and refine == 0):
        return 0
    if refine is True or refine == "pinhole":
        return 4
    if refine == "all":
        return 99
    raise DataError(f"refine_intrinsics must be False, True, 'pinhole' or 'all', got {refine!r}")


@dataclass
class CornerRows:
    """Reprojection rows of every board corner, 2 per corner (u, v) [px].

    Attributes:
        corners: the campaign's observations.
        columns: the intrinsics' indices in x (refined), or None (held at the campaign's camera).
    """

    corners: CornerObservations
    columns: np.ndarray | None = None

    kind = PIXEL

    def __post_init__(self) -> None:
        C = len(self.corners.board_points)
        self.width = 2 * C
        self.valid = np.repeat(self.corners.seen, 2, axis=1)
        #: per row, its corner (the "marker" of calib.identification.rows: per-image errors are RMS over corners)
        self.marker = np.repeat(np.arange(C), 2)
        self.eye_to_hand = self.corners.mount == EYE_TO_HAND
        self._pixels = np.nan_to_num(self.corners.pixels)

    def theta(self, x: np.ndarray) -> np.ndarray:
        """The intrinsics at ``x`` (those not refined as given)."""
        theta = self.corners.camera.intrinsics
        if self.columns is None:
            return theta
        return np.concatenate([x[self.columns], theta[len(self.columns):]])

    def camera_points(self, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        """The board's corners in the camera frame (n x C x 3) [m], from the measured frames (R, p)."""
        c = self.corners.board_points
        if self.eye_to_hand:
            return np.einsum("nij,kj->nki", R, c) + p[:, 0, None, :]
        return np.einsum("nji,nkj->nki", R, c[None] - p[:, 0, None, :])

    def predicted(self, x, p, R) -> np.ndarray:
        """The corners' predicted pixels (n x C x 2)."""
        cam = self.corners.camera
        return cam.project(self.camera_points(p, R), self.theta(x))

    def residual(self, x, p, R, rows) -> np.ndarray:
        return (self.predicted(x, p, R) - self._pixels[rows]).reshape(len(rows), -1)

    def residual_and_jacobian(self, x, p, R, Jp, Jr, rows) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`residual` and :meth:`jacobian` of one kinematics pass."""
        return self.residual(x, p, R, rows), self.jacobian(x, p, R, Jp, Jr, rows)

    def jacobian(self, x, p, R, Jp, Jr, rows) -> np.ndarray:
        """n x 2C x P: d pi / d X times d X / d x, and the intrinsics' columns."""
        cam = self.corners.camera
        X = self.camera_points(p, R)
        _, D, T = cam.project(X, self.theta(x), jacobian=True)  # n x C x 2 x 3, n x C x 2 x nt
        J0 = Jp[:, 0]  # n x 3 x P
        if self.eye_to_hand:
            Rc = np.einsum("nij,kj->nki", R, self.corners.board_points)
            DA, DB = D, -D @ skew(Rc)  # dX = Jp - [Rc]x Jr
        else:
            DRt = D @ np.swapaxes(R, 1, 2)[:, None]  # D R^T
            DA, DB = -DRt, DRt @ skew(self.corners.board_points[None] - p[:, 0, None, :])
        J = np.einsum("nkij,njp->nkip", DA, J0) + np.einsum("nkij,njp->nkip", DB, Jr)
        if self.columns is not None:
            J[..., self.columns] = T[..., : len(self.columns)]
        return np.nan_to_num(J.reshape(len(rows), self.width, -1))

    def errors(self, x, p, R, rows) -> np.ndarray:
        """Per image, the RMS over its detected corners of the reprojection distance [px]."""
        d2 = np.sum((self.predicted(x, p, R) - self.corners.pixels[rows]) ** 2, axis=2)  # NaN: not detected
        return np.sqrt(np.nanmean(d2, axis=1))

    def column_scale(self, x, p, R) -> np.ndarray:
        """The scale of each intrinsic's column (:attr:`calib.identification.problem.AssembledProblem.col_scale`,
        which divides a rotation's by the reach, the displacement a unit rotation makes there): one over
        the RMS pixel motion of the corners per unit intrinsic times their depth over the focal length,
        i.e. over the lateral displacement [m] at the board that a unit change looks like."""
        cam = self.corners.camera
        X = self.camera_points(p, R)
        _, _, T = cam.project(X, self.theta(x), jacobian=True)
        T = T[..., : len(self.columns)]
        seen = self.corners.seen
        f = 0.5 * (cam.matrix[0, 0] + cam.matrix[1, 1])
        lateral = np.linalg.norm(T, axis=2) * (X[..., 2] / f)[..., None]  # n x C x nt [m per unit]
        s = np.sqrt(np.mean(lateral[seen] ** 2, axis=0))
        return 1.0 / np.where(s > 0, s, 1.0)
