"""Closed-form rigid registration of point sets (Kabsch / Horn), used to start the identification.

A linearised solver started at identity does not converge when the instrument is metres away and
arbitrarily rotated; the closed-form fit of the nominal model's points to the measured ones puts
the iterative solver in the basin of the solution from the start.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..exceptions import DataError


def kabsch(points_base: np.ndarray, points_instrument: np.ndarray, components: np.ndarray | None = None) -> pin.SE3:
    """The rigid transform ``T`` minimising sum |T * a_i - b_i|^2 over the measured components.

    Args:
        points_base: N x 3 points in the source frame (the robot base) [m].
        points_instrument: N x 3 points in the target frame (the instrument) [m].
        components: boolean mask of the measured axes of the target (default: all three). With two
            axes, the rotation is about the unmeasured axis and its translation component is 0; with
            one axis, only a translation along it.

    Returns:
        ``instrument_T_base`` as a ``pin.SE3`` (a proper rotation, det = +1).

    Raises:
        DataError: fewer than 3 points, the measured points (nearly) collinear, or the source points
            (the nominal model's) not spread like them (a measured point on the joint axes).
    """
    a = np.asarray(points_base, dtype=float)
    b = np.asarray(points_instrument, dtype=float)
    mask = np.ones(3, bool) if components is None else np.asarray(components, bool)
    if a.shape[0] < 3:
        raise DataError(f"need at least 3 poses to register the instrument, got {a.shape[0]}")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    k = int(mask.sum())
    R = np.eye(3)
    if k == 3:
        sa = np.linalg.svd(a - ca, compute_uv=False)
        sb = np.linalg.svd(b - cb, compute_uv=False)
        if sb[1] < 1e-9 * max(sb[0], 1e-300):
            raise DataError("the measured points are (nearly) collinear: the instrument frame cannot be registered")
        if sa[0] < 1e-6 * sb[0]:
            raise DataError(
                "the nominal model's measured point barely moves over these poses (with the initial tool offset it "
                "lies on or near the joint axes): give its position on the tool link, --tool-offset x,y,z [m]"
            )
        if sa[1] < 1e-6 * sb[1]:
            raise DataError(
                "the nominal model's points lie on a line over these poses (one prismatic joint moving?): the "
                "instrument's rotation about it cannot be registered; measure poses off that line, or give the "
                "instrument frame (--fix-base for data in the robot base frame)"
            )
        H = (a - ca).T @ (b - cb)
        U, s, Vt = np.linalg.svd(H)
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T
    elif k == 2:
        ax = np.flatnonzero(mask)
        H = (a[:, ax] - ca[ax]).T @ (b[:, ax] - cb[ax])
        U, _, Vt = np.linalg.svd(H)
        D = np.diag([1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R2 = Vt.T @ D @ U.T
        R[np.ix_(ax, ax)] = R2
        # keep a proper rotation: the unmeasured axis is left as is (det(R2) = +1)
    t = np.where(mask, cb - R @ ca, 0.0)
    return pin.SE3(R, t)
