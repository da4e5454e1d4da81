"""A pinhole camera with OpenCV's lens distortion: the projection of points in the camera frame to
pixels, and its analytic Jacobians (with respect to the points and to the intrinsics).

The camera frame is OpenCV's (and ROS's optical frame, REP 103): z forward along the optical axis,
x right, y down in the image. A point X = (X, Y, Z) [m] in that frame projects to

    x = X / Z,  y = Y / Z,  r2 = x^2 + y^2
    s = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
    x' = x s + 2 p1 x y + p2 (r2 + 2 x^2),   y' = y s + p1 (r2 + 2 y^2) + 2 p2 x y
    u = fx x' + cx,  v = fy y' + cy   [px]

which is OpenCV's ``projectPoints`` without the thin-prism and tilt terms: the ``plumb_bob`` model
(k1, k2, p1, p2, k3; k4 = k5 = k6 = 0) and ``rational_polynomial`` (k1, k2, p1, p2, k3, k4, k5, k6)
that ROS's ``camera_calibration`` writes. Pixel (0, 0) is the centre of the top-left pixel (OpenCV's
convention).

The intrinsics, as a vector ``theta``, are ``fx, fy, cx, cy`` [px] then the model's distortion
coefficients (dimensionless): what ``--refine-intrinsics`` identifies
(:mod:`calib.identification.corners`). Nothing is differentiated numerically.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import DataError

PLUMB_BOB, RATIONAL = "plumb_bob", "rational_polynomial"
#: each distortion model's coefficients, in OpenCV's order
DISTORTION = {PLUMB_BOB: ("k1", "k2", "p1", "p2", "k3"), RATIONAL: ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")}
#: the pinhole intrinsics before the distortion coefficients in ``theta``
PINHOLE = ("fx", "fy", "cx", "cy")
#: A point nearer to the camera plane than this [m] (or behind it) has no projection.
MIN_DEPTH = 1e-6


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A calibrated camera: pinhole intrinsics, lens distortion and image size.

    Attributes:
        matrix: 3 x 3 camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px] (no skew).
        distortion: the coefficients of ``model`` (5 for plumb_bob, 8 for rational_polynomial).
        model: :data:`PLUMB_BOB` or :data:`RATIONAL`.
        width, height: the image size [px].

    Raises:
        DataError: an unknown model, a matrix with skew or non-positive focal lengths, the wrong
            number of coefficients, non-finite values, a size not > 0.
    """

    matrix: np.ndarray
    distortion: np.ndarray
    model: str
    width: int
    height: int

    def __post_init__(self) -> None:
        if self.model not in DISTORTION:
            raise DataError(f"distortion model must be {' or '.join(DISTORTION)}, got {self.model!r}")
        K = np.array(self.matrix, dtype=float)
        d = np.array(self.distortion, dtype=float).reshape(-1)
        n = len(DISTORTION[self.model])
        if d.size < n and self.model == PLUMB_BOB and d.size == 4:  # k3 left out: zero
            d = np.concatenate([d, [0.0]])
        if d.size > n and not np.any(d[n:]):  # trailing zeros (OpenCV writes 8 or 14)
            d = d[:n]
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or not np.all(np.isfinite(d)):
            raise DataError("the camera matrix must be 3 x 3 finite numbers, the distortion coefficients finite")
        if d.size != n:
            raise DataError(f"the {self.model} model has {n} distortion coefficients "
                            f"({', '.join(DISTORTION[self.model])}), got {d.size}")
        if not (K[0, 0] > 0 and K[1, 1] > 0) or K[0, 1] != 0 or K[1, 0] != 0 or np.any(K[2] != [0, 0, 1]):
            raise DataError(f"the camera matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got "
                            f"{K.tolist()}")
        w, h = int(self.width), int(self.height)
        if w != self.width or h != self.height or w <= 0 or h <= 0:
            raise DataError(f"the image size must be two integers > 0 [px], got {self.width} x {self.height}")
        for a in (K, d):
            a.setflags(write=False)
        object.__setattr__(self, "matrix", K)
        object.__setattr__(self, "distortion", d)
        object.__setattr__(self, "width", w)
        object.__setattr__(self, "height", h)

    @property
    def names(self) -> tuple[str, ...]:
        """The intrinsics' names, in the order of :attr:`intrinsics`."""
        return PINHOLE + DISTORTION[self.model]

    @property
    def units(self) -> tuple[str, ...]:
        return ("px",) * 4 + ("1",) * len(DISTORTION[self.model])

    @property
    def intrinsics(self) -> np.ndarray:
        """``theta``: fx, fy, cx, cy [px], then the distortion coefficients."""
        K = self.matrix
        return np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], self.distortion])

    def with_intrinsics(self, theta: np.ndarray) -> CameraModel:
        """The same camera with the intrinsics ``theta``."""
        theta = np.asarray(theta, dtype=float)
        K = np.array([[theta[0], 0.0, theta[2]], [0.0, theta[1], theta[3]], [0.0, 0.0, 1.0]])
        return CameraModel(K, theta[4:], self.model, self.width, self.height)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        return self.width, self.height

    def to_dict(self) -> dict:
        return {"model": self.model, "width": self.width, "height": self.height,
                "camera_matrix": [[float(v) for v in row] for row in self.matrix],
                "distortion": [float(v) for v in self.distortion]}

    def project(self, X: np.ndarray, theta: np.ndarray | None = None, jacobian: bool = False):
        """Pixels of the points ``X`` (... x 3, camera frame [m]): ``uv`` (... x 2) [px]; with
        ``jacobian`` also ``d uv / d X`` (... x 2 x 3) [px/m] and ``d uv / d theta`` (... x 2 x T).

        ``theta``: the intrinsics to project with (default :attr:`intrinsics`). A point at depth below
        :data:`MIN_DEPTH` projects to NaN.
        """
        return project(X, self.intrinsics if theta is None else np.asarray(theta, float), self.model, jacobian)


def project(X: np.ndarray, theta: np.ndarray, model: str, jacobian: bool = False):
    """:meth:`CameraModel.project` with the intrinsics ``theta`` of ``model`` (module docstring)."""
    X = np.asarray(X, dtype=float)
    fx, fy, cx, cy = theta[:4]
    k = np.zeros(8)
    d = theta[4:]
    k[: len(d)] = d  # k1 k2 p1 p2 k3 [k4 k5 k6]
    k1, k2, p1, p2, k3, k4, k5, k6 = k
    Z = X[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        iz = np.where(Z > MIN_DEPTH, 1.0 / Z, np.nan)
    x, y = X[..., 0] * iz, X[..., 1] * iz
    r2 = x * x + y * y
    a = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    b = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    s = a / b
    xy = x * y
    xd = x * s + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
    yd = y * s + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
    uv = np.stack([fx * xd + cx, fy * yd + cy], axis=-1)
    if not jacobian:
        return uv
    # d s / d r2
    da = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    db = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
    ds = (da * b - a * db) / (b * b)
    # d (x', y') / d (x, y)
    dxx = s + 2.0 * x * x * ds + 2.0 * p1 * y + 6.0 * p2 * x
    dxy = 2.0 * xy * ds + 2.0 * p1 * x + 2.0 * p2 * y
    dyx = dxy
    dyy = s + 2.0 * y * y * ds + 6.0 * p1 * y + 2.0 * p2 * x
    # d (x, y) / d X: [[1/Z, 0, -x/Z], [0, 1/Z, -y/Z]]
    J = np.zeros(X.shape[:-1] + (2, 3))
    J[..., 0, 0] = fx * dxx * iz
    J[..., 0, 1] = fx * dxy * iz
    J[..., 0, 2] = -fx * (dxx * x + dxy * y) * iz
    J[..., 1, 0] = fy * dyx * iz
    J[..., 1, 1] = fy * dyy * iz
    J[..., 1, 2] = -fy * (dyx * x + dyy * y) * iz
    n = len(DISTORTION[model])
    T = np.zeros(X.shape[:-1] + (2, 4 + n))
    T[..., 0, 0] = xd
    T[..., 1, 1] = yd
    T[..., 0, 2] = 1.0
    T[..., 1, 3] = 1.0
    radial = [r2, r2 * r2, r2 * r2 * r2]  # d s / d k1, k2, k3 times b
    cols = {"k1": radial[0] / b, "k2": radial[1] / b, "k3": radial[2] / b,
            "k4": -a * radial[0] / (b * b), "k5": -a * radial[1] / (b * b), "k6": -a * radial[2] / (b * b)}
    for c, name in enumerate(DISTORTION[model], start=4):
        if name == "p1":
            T[..., 0, c], T[..., 1, c] = fx * 2.0 * xy, fy * (r2 + 2.0 * y * y)
        elif name == "p2":
            T[..., 0, c], T[..., 1, c] = fx * (r2 + 2.0 * x * x), fy * 2.0 * xy
        else:
            T[..., 0, c], T[..., 1, c] = fx * x * cols[name], fy * y * cols[name]
    return uv, J, T
