"""Residual blocks: one per kind of measurement, each giving its rows, residuals and Jacobian
blocks from one shared kinematics pass (as Ceres' ResidualBlock).

Two shapes of block:

- *pose rows* (:class:`MarkerRows`, :class:`FixedPointRows`, :class:`RotationRows`): a fixed number
  of rows per pose, ``width``, some of which may be missing (``valid``, N x width: a marker not
  seen); each row has a ``kind`` (``"position"`` [m] or ``"rotation"`` [rad]) and a ``marker``
  (-1 for rotation rows);
- *global rows* (:class:`DistanceRows`): rows that belong to no pose (a known distance between
  fixed points), after every pose's rows.

Residuals are unweighted (predicted minus measured, in the row's unit); the problem stacks them per
pose, whitens them (:mod:`calib.identification.weights`) and keeps the valid rows. The kinematics pass gives, per
pose, the markers ``p`` (N x K x 3, instrument frame [m]), the measured frame's rotation ``R`` (N x 3
x 3, pose data) and their Jacobians ``Jp`` (N x K x 3 x P) and ``Jr`` (N x 3 x P, instrument-axes
angular velocity per unit x) over the full parameter vector
(:meth:`calib.model.evaluator.KinematicEvaluator.measure`); a block's Jacobian is a view of the pass's
arrays where it can be, written in place otherwise (the pass allocates them for this evaluation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.so3 import rotation_errors, rotation_errors_and_jacobians

POSITION, ROTATION = "position", "rotation"


@dataclass
class MarkerRows:
    """The measured axes of every marker (instrument frame [m]): ``p_k(q_i) - m_ik`` over the axes
    of ``mask``, a marker not seen at a pose (a NaN row of ``markers``) giving no rows.

    Attributes:
        markers: N x K x 3 measured markers [m] (NaN rows not seen).
        mask: the measured axes (3 booleans).
    """

    markers: np.ndarray
    mask: np.ndarray

    kind = POSITION

    def __post_init__(self) -> None:
        K, k = self.markers.shape[1], int(self.mask.sum())
        self.width = K * k
        self.valid = np.repeat(~np.isnan(self.markers).any(axis=2), k, axis=1)
        self.marker = np.repeat(np.arange(K), k)

    def targets(self, x: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """What the markers should be at the poses ``rows`` (n x K x 3)."""
        return self.markers[rows]

    def residual(self, x, p, R, rows) -> np.ndarray:
        return (p - self.targets(x, rows))[:, :, self.mask].reshape(len(rows), -1)

    def jacobian(self, x, p, R, Jp, Jr, rows) -> np.ndarray:
        """n x width x P: a view of ``Jp`` when every axis is measured."""
        J = Jp if self.mask.all() else Jp[:, :, self.mask, :]
        return J.reshape(len(rows), -1, Jp.shape[-1])

    def residual_and_jacobian(self, x, p, R, Jp, Jr, rows) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`residual` and :meth:`jacobian` of one kinematics pass."""
        return self.residual(x, p, R, rows), self.jacobian(x, p, R, Jp, Jr, rows)

    def errors(self, x, p, R, rows) -> np.ndarray:
        """Per pose, the RMS over the markers seen of their distance over the measured axes [m]."""
        d2 = np.sum((p - self.targets(x, rows))[:, :, self.mask] ** 2, axis=2)  # n x K, NaN unseen
        return np.sqrt(np.nanmean(d2, axis=1))


@dataclass
class FixedPointRows(MarkerRows):
    """Fixed-point data: the measured point in the robot base frame against the unknown fixed point
    of its id, ``p(q_i) - c_{id(i)}`` [m] (3 rows per pose); ``c`` are parameters (``points`` block):
    d/dc = -I.

    Attributes:
        point_columns: per pose, the index in x of its fixed point's first coordinate.
    """

    point_columns: np.ndarray = None

    def targets(self, x: np.ndarray, rows: np.ndarray) -> np.ndarray:
        c = self.point_columns[rows][:, None] + np.arange(3)
        return x[c][:, None, :]

    def jacobian(self, x, p, R, Jp, Jr, rows) -> np.ndarray:
        n, c = len(rows), self.point_columns[rows]
        for a in range(3):  # in the pass's array: d (p - c) / d c = -I
            Jp[np.arange(n), 0, a, c + a] = -1.0
        return super().jacobian(x, p, R, Jp, Jr, rows)


@dataclass
class RotationRows:
    """Pose data: the measured frame's orientation error ``log3(R_pred R_meas^T)`` [rad], instrument
    axes, 3 rows per pose; its Jacobian ``Jlog3(E) E^T Jr`` (:func:`calib.so3.rotation_error_jacobians`).

    Attributes:
        R_meas: N x 3 x 3 measured rotations.
    """

    R_meas: np.ndarray

    kind = ROTATION
    width = 3

    def __post_init__(self) -> None:
        self.valid = np.ones((len(self.R_meas), 3), bool)
        self.marker = np.full(3, -1)

    def residual(self, x, p, R, rows) -> np.ndarray:
        return rotation_errors(R, self.R_meas[rows])

    def jacobian(self, x, p, R, Jp, Jr, rows) -> np.ndarray:
        """n x 3 x P, written into ``Jr`` (the pass's array)."""
        return self.residual_and_jacobian(x, p, R, Jp, Jr, rows)[1]

    def residual_and_jacobian(self, x, p, R, Jp, Jr, rows) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`residual` and :meth:`jacobian` from one rotation error and its log."""
        w, D = rotation_errors_and_jacobians(R, self.R_meas[rows])
        np.matmul(D, Jr, out=Jr)
        return w, Jr

    def errors(self, x, p, R, rows) -> np.ndarray:
        """Per pose, the rotation error angle [rad]."""
        return np.linalg.norm(rotation_errors(R, self.R_meas[rows]), axis=1)


@dataclass
class DistanceRows:
    """Known distances between fixed points: ``w (|c_a - c_b| - d)`` [m], one row each, weight w
    (a known distance against the ball's seating); d/dc_a = w u^T, d/dc_b = -w u^T, u the unit vector
    from c_b to c_a.

    Attributes:
        pairs: ``(column of c_a, column of c_b, d [m], w)`` per row.
    """

    pairs: list[tuple[int, int, float, float]]

    def __len__(self) -> int:
        return len(self.pairs)

    def residual(self, x: np.ndarray) -> np.ndarray:
        return self.rows(x, None)[0]

    def rows(self, x: np.ndarray, size: int | None) -> tuple[np.ndarray, np.ndarray | None]:
        """The residual rows and, with the parameter count ``size``, their Jacobian (len x size)."""
        r = np.empty(len(self.pairs))
        J = None if size is None else np.zeros((len(r), size))
        for k, (a, b, d, w) in enumerate(self.pairs):
            v = x[a : a + 3] - x[b : b + 3]
            n = float(np.linalg.norm(v))
            r[k] = w * (n - d)
            if J is not None:
                u = v / max(n, 1e-300)
                J[k, a : a + 3], J[k, b : b + 3] = w * u, -w * u
        return r, J
