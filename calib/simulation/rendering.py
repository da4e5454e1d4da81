"""Camera campaigns with a known truth: images of a printed board rendered from the true robot through
the camera model (``calib simulate --camera ... --images OUT``), so that the whole path from pixels to
joint errors is tested against a known robot.

The geometry: eye to hand, the board is on the tool link, its printed face along the link's z (the
flange's), and the camera looks at the workspace in front of the robot; eye in hand, the camera is on
the tool link looking along its z and the board lies on the table in front of the robot, printed face
up. Every image's board pose in the camera frame is drawn (distance about the one at which the board
spans 45 % of the image width, +-35 %; tilted by up to 40 degrees; centred anywhere in the middle of the
image, or for :data:`PARTLY_OUT` of them near an edge so that some corners leave the view), and the
robot is put there by inverse kinematics of its nominal model; the truth is then the true robot's
pose at those joint values.

Each image is the board's picture (:meth:`calib.data.boards.Board.picture`) warped through the camera
model, distortion included (every pixel's ray, undistorted once per camera, meets the board's plane),
rendered at twice the resolution and averaged down (no aliasing), blurred (Gaussian, ``blur`` px)
and noised (Gaussian, ``image_noise`` grey levels of 255), 8 bits. Needs OpenCV (the ``camera`` extra).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..data.boards import Board
from ..data.corners import EYE_TO_HAND, MOUNTS
from ..exceptions import DataError
from ..model.camera import CameraModel
from ..model.evaluator import KinematicEvaluator
from ..model.layout import ParameterLayout
from ..model.sampling import sample_joints
from ..robot import Robot
from .campaigns import random_errors

#: Fraction of the images whose board is put near an edge of the view (some corners out of it).
PARTLY_OUT = 0.1
#: The board's largest tilt from facing the camera [rad].
MAX_TILT = np.radians(40.0)
#: Grey levels of the printed white and black, and of the background.
WHITE, BLACK, BACKGROUND = 225.0, 30.0, 120.0
#: Supersampling factor of the rendering.
SUPERSAMPLE = 2
#: The undistorted rays are computed every RAY_GRID fine pixels and interpolated.
RAY_GRID = 8


@dataclass
class Scene:
    """The true set-up of a rendered campaign.

    Attributes:
        x: the true parameter vector (pose layout: the tool block is the board's frame, eye to hand, or
            the camera's, eye in hand, on the tool link).
        instrument_T_base: the true camera <- base (eye to hand) or board <- base (eye in hand).
        camera, board, mount: the camera model, the board and the mount.
    """

    x: np.ndarray
    instrument_T_base: pin.SE3
    camera: CameraModel
    board: Board
    mount: str


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation of a camera frame (z forward, y down) at ``eye`` looking at ``target``."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, -up)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def distance(camera: CameraModel, board: Board) -> float:
    """The distance [m] at which the board spans 45 % of the image's width."""
    return float(camera.matrix[0, 0] * max(board.extent) / (0.45 * camera.width))


def make_scene(robot: Robot, camera: CameraModel, board: Board, mount: str, rng: np.random.Generator,
               errors: np.ndarray | None = None) -> Scene:
    """A true set-up (module docstring) with random joint errors (1 mm / 1 mrad per component, unless
    ``errors``: the joint errors as a vector of the position layout)."""
    if mount not in MOUNTS:
        raise DataError(f"mount must be {' or '.join(MOUNTS)}, got {mount!r}")
    lay = ParameterLayout.for_robot(robot, tool_rotation=True)
    x = np.zeros(lay.size)
    e = random_errors(robot, rng) if errors is None else np.asarray(errors, float)
    x[lay.joint_slice(0).start : lay.tool_slice().start] = e[lay.joint_slice(0).start : lay.tool_slice().start]
    D, r = distance(camera, board), robot.reach
    target = np.array([0.45 * r, 0.0, 0.3 * r])
    w, h = board.extent
    centre = np.array([w / 2, h / 2, 0.0])
    if mount == EYE_TO_HAND:
        # the board on the flange, printed face along the link's z: board z = -link z
        R = pin.rpy.rpyToMatrix(np.pi, 0.0, 0.0)
        x[lay.tool_slice()] = np.array([0.0, 0.0, 0.01]) - R @ centre
        x[lay.tool_rotation_slice()] = pin.log3(R)
        eye = target + D * np.array([0.8, 0.35, 0.5]) / np.linalg.norm([0.8, 0.35, 0.5])
        T = pin.SE3(_look_at(eye, target, np.array([0.0, 0.0, 1.0])), eye).inverse()  # camera <- base
    else:
        # the camera on the flange looking along its z, 5 cm off its axis
        x[lay.tool_slice()] = [0.05, 0.0, 0.03]
        x[lay.tool_rotation_slice()] = [0.0, 0.0, 0.3]
        # the board on the table, printed face up (board z down), centred at the target's foot
        R = pin.rpy.rpyToMatrix(np.pi, 0.0, 0.2)
        base_T_board = pin.SE3(R, np.array([target[0], target[1], 0.0]) - R @ centre)
        T = base_T_board.inverse()
    return Scene(x, T, camera, board, mount)


def _board_in_camera(scene: Scene, rng: np.random.Generator, partly: bool) -> pin.SE3:
    """A drawn camera_T_board (module docstring)."""
    cam, D = scene.camera, distance(scene.camera, scene.board)
    d = D * rng.uniform(0.65, 1.35)
    if partly:  # the centre near an edge: some corners out of view
        side = rng.integers(4)
        u = [0.03, 0.97, rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8)][side] * cam.width
        v = [rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8), 0.03, 0.97][side] * cam.height
    else:
        u, v = rng.uniform(0.35, 0.65) * cam.width, rng.uniform(0.35, 0.65) * cam.height
    ray = np.array([(u - cam.matrix[0, 2]) / cam.matrix[0, 0], (v - cam.matrix[1, 2]) / cam.matrix[1, 1], 1.0])
    c = d * ray / np.linalg.norm(ray)
    axis = rng.standard_normal(2)
    tilt = pin.exp3(np.array([*axis / np.linalg.norm(axis), 0.0]) * rng.uniform(0, MAX_TILT))
    R = tilt @ pin.rpy.rpyToMatrix(0.0, 0.0, rng.uniform(-np.pi / 2, np.pi / 2))
    w, h = scene.board.extent
    return pin.SE3(R, c - R @ np.array([w / 2, h / 2, 0.0]))


def _ik(robot: Robot, target: pin.SE3, rng: np.random.Generator, tries: int = 4) -> np.ndarray | None:
    """Chain joint values putting the tool link's frame at ``target`` (base frame) on the nominal model:
    damped least squares on log6 from random starts (so that the campaign's configurations are as varied
    as the robot allows: from the last view's solution they would all stay near one); None if none
    converges within the limits."""
    model, data, fid = robot.model, robot.model.createData(), robot.tool_frame_id
    lo, hi = robot.joint_limits(robot.chain_names)
    for _ in range(tries):
        qv = sample_joints(robot, 1, rng)[0]
        for _ in range(60):
            q = robot.configurations(robot.chain_names, qv[None])[0]
            pin.framesForwardKinematics(model, data, q)
            err = pin.log6(data.oMf[fid].actInv(target)).vector
            if np.linalg.norm(err) < 1e-9:
                break
            J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)
            J = J[:, [robot.model.joints[j.joint_id].idx_v for j in robot.chain]]
            qv = qv + J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), err)
        if np.linalg.norm(err) < 1e-6 and np.all(qv >= lo) and np.all(qv <= hi):
            return qv
    return None


def draw_views(robot: Robot, scene: Scene, n: int, rng: np.random.Generator,
               partly_out: float = PARTLY_OUT) -> tuple[np.ndarray, np.ndarray]:
    """``n`` chain configurations whose (nominal) board pose is drawn as in the module docstring, and
    the true camera_T_board at each (n x 4 x 4).

    Raises:
        DataError: the robot cannot reach the views (a camera or board the arm cannot face).
    """
    lay = ParameterLayout.for_robot(robot, tool_rotation=True)
    x0 = scene.x.copy()
    x0[lay.joint_slice(0).start : lay.tool_slice().start] = 0.0  # the nominal robot, the true tool
    tool = pin.SE3(pin.exp3(x0[lay.tool_rotation_slice()]), x0[lay.tool_slice()])
    base_T_inst = scene.instrument_T_base.inverse()
    qs, tries = [], 0
    while len(qs) < n:
        tries += 1
        if tries > 20 * n + 50:
            raise DataError(f"the robot reaches {len(qs)} of {n} drawn views of the board: a set-up it cannot face")
        cTb = _board_in_camera(scene, rng, partly=rng.uniform() < partly_out)
        # eye to hand: base_T_tool = base_T_cam cTb board_T_tool; eye in hand: base_T_board bTc cam_T_tool
        frame = cTb if scene.mount == EYE_TO_HAND else cTb.inverse()
        q = _ik(robot, base_T_inst * frame * tool.inverse(), rng)
        if q is not None:
            qs.append(q)
    Q = np.array(qs)
    return Q, true_board_poses(robot, scene, Q)


def true_board_poses(robot: Robot, scene: Scene, q: np.ndarray) -> np.ndarray:
    """The true camera_T_board (N x 4 x 4) at chain joint values ``q``."""
    ev = KinematicEvaluator(robot, tool_rotation=True)
    ev.set_parameters(scene.x, scene.instrument_T_base)
    p, R, _, _ = ev.measure(robot.configurations(robot.chain_names, np.atleast_2d(q)), jacobian=False)
    H = np.tile(np.eye(4), (len(p), 1, 1))
    H[:, :3, :3], H[:, :3, 3] = R, p[:, 0]
    return H if scene.mount == EYE_TO_HAND else np.linalg.inv(H)


def undistort(camera: CameraModel, uv: np.ndarray, steps: int = 4) -> np.ndarray:
    """The normalized image coordinates (x / z, y / z) of the pixels ``uv`` (n x 2): OpenCV's
    ``undistortPoints``, then Newton steps on the camera model's own projection and its analytic
    Jacobian (OpenCV's fixed-point iteration stops at ~1e-4 px near the corners of wide lenses)."""
    import cv2

    xy = cv2.undistortPoints(uv.reshape(-1, 1, 2).astype(np.float64), camera.matrix, camera.distortion).reshape(-1, 2)
    for _ in range(steps):
        X = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        p, J, _ = camera.project(X, jacobian=True)
        xy = xy + np.linalg.solve(J[:, :, :2], (uv - p)[..., None])[..., 0]
    return xy


class Renderer:
    """Renders a board through a camera (module docstring); the undistorted rays are made once."""

    def __init__(self, camera: CameraModel, board: Board) -> None:

        self.camera, self.board = camera, board
        s, g = SUPERSAMPLE, RAY_GRID
        W, H = camera.width * s, camera.height * s
        # the rays on a grid of every g-th fine pixel (and one beyond the last), then interpolated
        # (bilinear): the field is smooth, the interpolation off by < 1e-3 px
        v, u = np.mgrid[0 : H + g : g, 0 : W + g : g].astype(np.float64)
        pix = np.stack([(u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5], axis=-1)
        coarse = undistort(camera, pix.reshape(-1, 2)).reshape(pix.shape)
        i, a = np.divmod(np.arange(H), g)
        j, b = np.divmod(np.arange(W), g)
        a, b = (a / g)[:, None, None], (b / g)[None, :, None]
        rays = ((1 - a) * ((1 - b) * coarse[i][:, j] + b * coarse[i][:, j + 1])
                + a * ((1 - b) * coarse[i + 1][:, j] + b * coarse[i + 1][:, j + 1])).astype(np.float32)
        self.rays = np.concatenate([rays, np.ones((H, W, 1), np.float32)], axis=2)
        # the picture: a square's side a whole number of pixels, finer than the nearest view's pixels
        per_square = int(np.ceil(s * 1.5 * camera.matrix[0, 0] * board.square / (0.6 * distance(camera, board))))
        self.ppm = per_square / board.square
        picture, self.origin = board.picture(self.ppm, margin=1.2 * board.square)
        self.picture = (BLACK + (WHITE - BLACK) * picture.astype(np.float32) / 255.0).astype(np.float32)

    def _box(self, camera_T_board: np.ndarray) -> tuple[slice, slice] | None:
        """The fine pixels the board's picture (with 10 % around it) may cover, or None if none."""
        h, w = self.picture.shape
        o, ppm = self.origin, self.ppm
        u, v = np.meshgrid(np.linspace(-0.1, 1.1, 13), np.linspace(-0.1, 1.1, 13))
        B = np.stack([o + u.ravel() * w / ppm, o + v.ravel() * h / ppm, np.zeros(u.size)], axis=1)
        X = B @ camera_T_board[:3, :3].T + camera_T_board[:3, 3]
        if np.any(X[:, 2] <= 1e-3):
            return slice(None), slice(None)
        uv = (self.camera.project(X) + 0.5) * SUPERSAMPLE - 0.5
        H, W = self.rays.shape[:2]
        x0, y0 = np.clip(np.floor(uv.min(axis=0)).astype(int) - 2, 0, [W, H])
        x1, y1 = np.clip(np.ceil(uv.max(axis=0)).astype(int) + 3, 0, [W, H])
        return None if x0 >= x1 or y0 >= y1 else (slice(y0, y1), slice(x0, x1))

    def render(self, camera_T_board: np.ndarray, rng: np.random.Generator, blur: float, noise: float) -> np.ndarray:
        """The 8-bit image of the board at ``camera_T_board`` (4 x 4)."""
        import cv2

        R, t = camera_T_board[:3, :3].astype(np.float32), camera_T_board[:3, 3].astype(np.float32)
        fine = np.full(self.rays.shape[:2], BACKGROUND, np.float32)
        box = self._box(camera_T_board)
        if box is not None:  # only the fine pixels around the board's picture are warped
            rays = self.rays[box]
            n = R[:, 2]
            denom = rays @ n
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = np.where(denom > 1e-6, (n @ t) / denom, np.nan)
            X = rays * lam[..., None] - t  # camera frame, relative to the board's origin
            bx, by = X @ R[:, 0], X @ R[:, 1]
            mapx = np.where(np.isfinite(bx), (bx - self.origin) * self.ppm - 0.5, -1e6).astype(np.float32)
            mapy = np.where(np.isfinite(by), (by - self.origin) * self.ppm - 0.5, -1e6).astype(np.float32)
            fine[box] = cv2.remap(self.picture, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                  borderValue=BACKGROUND)
        img = cv2.resize(fine, (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA)
        if blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur)
        img = img + noise * rng.standard_normal(img.shape).astype(np.float32)
        return np.clip(np.round(img), 0, 255).astype(np.uint8)


def true_corners(scene: Scene, poses: np.ndarray) -> np.ndarray:
    """The board's corners' true pixels in every image (N x C x 2), NaN outside the image."""
    cam = scene.camera
    X = np.einsum("nij,kj->nki", poses[:, :3, :3], scene.board.points) + poses[:, None, :3, 3]
    uv = cam.project(X)
    out = (uv[..., 0] < 0) | (uv[..., 0] > cam.width - 1) | (uv[..., 1] < 0) | (uv[..., 1] > cam.height - 1)
    uv[out] = np.nan
    return uv


def render_campaign(robot: Robot, camera: CameraModel, board: Board, mount: str, n: int, out: str | Path, *,
                    seed: int = 0, blur: float = 0.8, image_noise: float = 2.0, errors: np.ndarray | None = None,
                    scene: Scene | None = None, force: bool = False) -> dict:
    """Render ``n`` images of a campaign into the folder ``out`` (module docstring): ``image_NNN.png``,
    ``joints.csv`` (``image`` and the chain's joints [rad or m]) and ``truth.npz`` (the true parameters
    in the pose layout, ``true_instrument_T_base``, ``true_poses`` (camera_T_board), ``true_corners``
    [px], ``q``, ``joint_names``, the camera, board and mount), atomically with calib's manifest.

    Returns:
        The truth's arrays.
    """
    import cv2

    from .._util.output import write_folder

    rng = np.random.default_rng(seed)
    scene = make_scene(robot, camera, board, mount, rng, errors) if scene is None else scene
    Q, poses = draw_views(robot, scene, n, rng)
    renderer = Renderer(camera, board)
    names = [f"image_{i:03d}.png" for i in range(n)]
    lay = ParameterLayout.for_robot(robot, tool_rotation=True)
    truth = {"true_parameters": scene.x, "true_parameter_names": np.array(lay.names, dtype=str),
             "true_instrument_T_base": scene.instrument_T_base.homogeneous, "true_poses": poses,
             "true_corners": true_corners(scene, poses), "q": Q, "joint_names": np.array(robot.chain_names, dtype=str),
             "image": np.array(names, dtype=str), "mount": np.array(mount), "camera_matrix": camera.matrix,
             "distortion": camera.distortion, "distortion_model": np.array(camera.model),
             "image_size": np.array(camera.size), "board": np.array(str(board.to_dict())), "blur": np.array(blur),
             "image_noise": np.array(image_noise), "seed": np.array(seed)}

    def write(tmp: Path) -> None:
        for name, pose in zip(names, poses, strict=True):
            cv2.imwrite(str(tmp / name), renderer.render(pose, rng, blur, image_noise))
        header = ",".join(["image", *robot.chain_names])
        rows = [",".join([name, *(repr(float(v)) for v in q)]) for name, q in zip(names, Q, strict=True)]
        (tmp / "joints.csv").write_text("\n".join([header, *rows]) + "\n", encoding="utf-8")
        np.savez(tmp / "truth.npz", **truth)

    write_folder(out, write, force=force, kind="images")
    return truth
