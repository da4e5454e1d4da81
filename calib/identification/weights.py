"""Whitening: one weight per stacked residual row, so that every row is in metres of the noise.

- Position rows weigh ``sigma_ref / sigma_i`` where the measurements carry their own standard
  deviations (``extras["position_std"]``, N x 3 [m], e.g. a laser tracker's per-point std columns),
  sigma_ref their median: a weighted least squares, the maximum-likelihood fit for Gaussian noise;
  else 1.
- Rotation rows (pose data) weigh ``sigma_ref / sigma_rot_i`` [m/rad] with ``extras["orientation_std"]``
  (N x 3 [rad]) as well, else the rotation weight ``w = position_sigma / angular_sigma`` [m/rad],
  given or estimated from the residual of a fit (:func:`estimate_rotation_weight`).

- Camera data's corner rows [px] (:mod:`calib.identification.corners`) weigh ``sigma_ref / max(sigma_i,
  sigma_ref)`` per image, sigma_i the noise per pixel coordinate its own PnP leaves (``pnp_rms / sqrt(2)``
  corrected for the 6 degrees of freedom of the pose) and sigma_ref their median
  (:meth:`Whitening.weigh_images`): an image
  noisier than the typical one (blurred, far, oblique) counts for what it holds, the others alike.

``noise_reference`` is sigma_ref (or the given ``position_sigma``; for camera data in px): it makes the
result's chi-square per degree of freedom meaningful. Known-distance rows (global rows) keep the weight
their block gives.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import DataError
from .corners import PIXEL
from .residuals import POSITION


class Whitening:
    """The row weights of a campaign (module docstring).

    Args:
        extras: the measurements' extras (``position_std``, ``orientation_std``).
        n_poses: N.
        mask: the measured axes.
        n_markers: K.
        has_rotation: pose data.
        position_sigma: the stated position noise [m] (None: not stated).
        reach: the robot's reach [m], the rotation weight until one is estimated.

    Raises:
        DataError: std arrays of the wrong shape, not finite or not > 0.
    """

    def __init__(self, extras: dict, n_poses: int, mask: np.ndarray, n_markers: int, has_rotation: bool,
                 position_sigma: float | None, reach: float) -> None:
        pos_std, rot_std = extras.get("position_std"), extras.get("orientation_std")
        for name, a in (("position_std", pos_std), ("orientation_std", rot_std)):
            if a is not None and (np.shape(a) != (n_poses, 3) or not np.all(np.isfinite(a))
                                  or not np.all(np.asarray(a) > 0)):
                raise DataError(f"{name} must be N x 3 finite numbers > 0 (one std per measured component)")
        #: the noise the weights refer to [m], when the data or the user state it (else None)
        self.noise_reference = None if position_sigma is None else float(position_sigma)
        #: per pose and position row (markers x measured axes), the row weight, or None
        self.position_weights = None
        #: per pose and rotation row, the row weight [m/rad], or None (then :attr:`rotation_weight`)
        self.rotation_weights = None
        #: rad against m: the reach until estimated
        self.rotation_weight = reach
        #: camera data: per image, the weight of its corner rows, or None (:meth:`weigh_images`)
        self.image_weights = None
        if pos_std is not None:
            ref = float(np.median(pos_std))
            self.noise_reference = ref
            w = (ref / np.asarray(pos_std, float))[:, mask]
            self.position_weights = np.tile(w, (1, n_markers))
            if has_rotation and rot_std is not None:
                self.rotation_weights = ref / np.asarray(rot_std, float)

    def weigh_images(self, corners) -> None:
        """Camera data (module docstring): every image's corner rows weigh ``sigma_ref / max(sigma_i,
        sigma_ref)`` [px/px], ``noise_reference`` is sigma_ref [px]."""
        if corners.pnp_rms is None or not np.any(corners.pnp_rms > 0):
            return
        m = 2 * corners.seen.sum(axis=1)
        # per pixel coordinate (pnp_rms is the RMS distance of a corner: two coordinates)
        sigma = corners.pnp_rms / np.sqrt(2.0) * np.sqrt(m / np.maximum(m - 6, 1))
        ref = float(np.median(sigma))
        self.noise_reference = ref
        self.image_weights = ref / np.maximum(sigma, ref)

    @property
    def ones(self) -> bool:
        """Position rows of weight 1 (no std columns): they need no multiplication."""
        return self.position_weights is None and self.image_weights is None

    def block_weights(self, kind: str, width: int, rows: np.ndarray) -> np.ndarray:
        """The weights of a residual block's rows at the poses ``rows`` (len(rows) x width)."""
        if kind == PIXEL:
            w = np.ones(len(rows)) if self.image_weights is None else self.image_weights[rows]
            return np.repeat(w[:, None], width, axis=1)
        if kind == POSITION:
            return np.ones((len(rows), width)) if self.position_weights is None else self.position_weights[rows]
        if self.rotation_weights is not None:
            return self.rotation_weights[rows]
        return np.full((len(rows), width), self.rotation_weight)


def estimate_rotation_weight(problem, angular_sigma: float | None, position_sigma: float | None) -> None:
    """Set ``problem.whitening.rotation_weight = position_sigma / angular_sigma`` [m/rad] (pose data),
    the missing noises estimated from the residual of the base-tool fit weighted by the reach; the
    data's own std columns, when given for both, set it instead. Records which noises were estimated
    (``problem.estimated_sigmas``) so that a better fit may estimate them again
    (:func:`reestimate_rotation_weight`).

    Raises:
        DataError: a given sigma not > 0.
    """
    if angular_sigma is not None and angular_sigma <= 0 or position_sigma is not None and position_sigma <= 0:
        raise DataError("angular_sigma and position_sigma must be > 0")
    wh = problem.whitening
    if wh.rotation_weights is not None:  # the data's own std weigh rotation against position
        problem.position_sigma = wh.noise_reference
        problem.angular_sigma = float(np.median(wh.noise_reference / wh.rotation_weights))
        wh.rotation_weight = problem.position_sigma / problem.angular_sigma  # the typical one, for reports
        return
    problem.estimated_sigmas = {k for k, v in (("position", position_sigma), ("angular", angular_sigma)) if v is None}
    if angular_sigma is None or position_sigma is None:
        wh.rotation_weight = problem.robot.reach
        cols = problem.model_columns("base-tool")
        sp, sa = noises(problem, problem.fit(cols), cols, problem.all_rows)
        position_sigma = position_sigma or sp
        angular_sigma = angular_sigma or sa
    problem.position_sigma, problem.angular_sigma = float(position_sigma), float(angular_sigma)
    wh.rotation_weight = problem.position_sigma / problem.angular_sigma
    problem.forget()


def noises(problem, x: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> tuple[float, float]:
    """Position [m] and angular [rad] noise from the residual at ``x`` of a fit of ``cols`` on
    ``rows`` (RMS per row kind, corrected for the degrees of freedom; at least 1e-12)."""
    r, _ = problem.evaluate(x, rows, jacobian=False)
    dof = max(len(r) - len(cols), 1) / len(r)
    r_pos, r_rot = problem.rows_by_kind(r, rows)
    sp = float(np.sqrt(np.mean(r_pos**2) / dof))
    sa = float(np.sqrt(np.mean((r_rot / problem.whitening.rotation_weight) ** 2) / dof))
    return max(sp, 1e-12), max(sa, 1e-12)


def reestimate_rotation_weight(problem, x: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> bool:
    """Pose data whose noises were estimated from the base-tool fit (dominated by the joint errors it
    does not model): estimate them again from the residual of a better fit ``x`` (free parameters
    ``cols``) on ``rows``. Returns whether the rotation weight changed by more than 10 % (then the
    fits before it should be redone)."""
    if not problem.has_rotation or not problem.estimated_sigmas:
        return False
    sp, sa = noises(problem, x, cols, rows)
    if "position" in problem.estimated_sigmas:
        problem.position_sigma = sp
    if "angular" in problem.estimated_sigmas:
        problem.angular_sigma = sa
    w = problem.position_sigma / problem.angular_sigma
    changed = abs(w / problem.whitening.rotation_weight - 1) > 0.1
    problem.whitening.rotation_weight = w
    problem.forget()
    return changed
