"""From images to a corner campaign: the board detected in every image with OpenCV, each image's
PnP board pose, and the joint values of ``joints.csv`` (``calib images``, :func:`detect_board`).

``joints.csv``: a header with a column ``image`` (the image's file name, with or without its folder)
and one column per joint (URDF names, rad or m: as ``calib identify`` reads joint columns), one row
per image. Every image of the folder must have its row and every row its image.

An image enters the campaign when at least :data:`calib.data.corners.MIN_CORNERS` corners are found
and its size is the intrinsics'; the others are listed with the reason (no board, too few corners,
another resolution). A board pose per image (``solvePnP``: IPPE, then Levenberg-Marquardt) gives the
corner noise each image shows alone (its reprojection RMS) and the identification's start. Needs
OpenCV (the ``camera`` extra), imported only here.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..exceptions import DataError, InputFileError
from ..model.camera import CameraModel
from .boards import CHARUCO, CHESSBOARD, CIRCLES, DICTIONARIES, Board
from .corners import EYE_TO_HAND, MIN_CORNERS, MOUNTS, CornerObservations
from .measurements import Measurements

#: Image files read, by suffix.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
#: A board farther than this from the camera [m] is not one an arm moves in front of it: the sizes
#: are likely in millimetres.
MAX_DISTANCE = 20.0
#: Images looked at for the likely cause when no image shows the board.
HINT_IMAGES = 5
#: Images --calibrate-intrinsics needs at least.
MIN_CALIBRATION_IMAGES = 8


@dataclass
class Detection:
    """What :func:`detect_board` found.

    Attributes:
        measurements: the corner campaign (:class:`calib.data.measurements.Measurements` with ``corners``).
        skipped: ``(image, reason)`` of every image left out.
        calibrated: the intrinsics were estimated from the images (``calibrate_intrinsics``), with
            their reprojection RMS [px].
    """

    measurements: Measurements
    skipped: list[tuple[str, str]] = field(default_factory=list)
    calibrated: float | None = None

    def report(self) -> str:
        """What ``calib images`` prints: images and corners used, those skipped and why, the PnP RMS."""
        c = self.measurements.corners
        lines = [f"{len(c.images)} images, {c.n_corners} corners ({c.board.get('kind')}, {c.mount}); per-image PnP "
                 f"reprojection RMS {float(np.sqrt(np.mean(c.pnp_rms**2))):.3g} px (median "
                 f"{float(np.median(c.pnp_rms)):.3g}, max {float(c.pnp_rms.max()):.3g} in "
                 f"{c.images[int(np.argmax(c.pnp_rms))]})"]
        if self.calibrated is not None:
            K = c.camera.matrix
            lines.append(f"intrinsics estimated from the images: fx {K[0, 0]:.2f}, fy {K[1, 1]:.2f}, cx {K[0, 2]:.2f}, "
                         f"cy {K[1, 2]:.2f} px, reprojection RMS {self.calibrated:.3g} px")
        for name, why in self.skipped:
            lines.append(f"skipped {name}: {why}")
        return "\n".join(lines)


def image_files(folder: str | Path) -> list[Path]:
    """The images of ``folder`` (:data:`IMAGE_SUFFIXES`), sorted by name.

    Raises:
        InputFileError: not a folder, or no image in it.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(folder, "no such folder of images")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not files:
        raise InputFileError(folder, f"holds no image ({', '.join(IMAGE_SUFFIXES)})")
    return files


def read_joints(path: str | Path) -> tuple[list[str], tuple[str, ...], np.ndarray]:
    """``joints.csv``: image names (file names, folders left out), joint names and values (N x n).

    Raises:
        InputFileError: unreadable or not CSV.
        DataError: no ``image`` column, no joint column, a cell not a number, an image twice.
    """
    from .dialect import read_rows

    path = Path(path)
    rows, lines, dialect = read_rows(path)
    header = [h.strip() for h in rows[0]]
    if "image" not in header:
        raise DataError(f"{path}: needs a column 'image' (the image file names) and one column per joint; header: "
                        f"{', '.join(header)}")
    c_img = header.index("image")
    joints = [k for k, h in enumerate(header) if k != c_img]
    if not joints or len(rows) < 2:
        raise DataError(f"{path}: needs one column per joint and one row per image")
    names, q = [], np.empty((len(rows) - 1, len(joints)))
    for i, (r, line) in enumerate(zip(rows[1:], lines[1:], strict=True)):
        if len(r) != len(header):
            raise DataError(f"{path}: line {line} has {len(r)} cells, the header {len(header)}")
        names.append(Path(r[c_img].strip()).name)
        for a, k in enumerate(joints):
            try:
                q[i, a] = dialect.number(r[k])
            except ValueError:
                raise DataError(f"{path}: line {line}, column {header[k]!r}: {r[k].strip()!r} is not a number") \
                    from None
            if not np.isfinite(q[i, a]):
                raise DataError(f"{path}: line {line}, column {header[k]!r}: empty or not finite")
    dup = [n for n in names if names.count(n) > 1]
    if dup:
        raise DataError(f"{path}: image {dup[0]!r} has two rows")
    return names, tuple(header[k] for k in joints), q


def _match(files: list[Path], names: list[str], joints_path) -> list[int]:
    """Per image file, its row of ``joints.csv``.

    Raises:
        DataError: an image without its row, a row without its image.
    """
    at = {n: i for i, n in enumerate(names)}
    missing = [f.name for f in files if f.name not in at]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise DataError(f"image {missing[0]!r}{more} has no row in {joints_path}: every image needs its joint values")
    have = {f.name for f in files}
    orphans = [n for n in names if n not in have]
    if orphans:
        more = f" (and {len(orphans) - 1} more)" if len(orphans) > 1 else ""
        raise DataError(f"{joints_path} names image {orphans[0]!r}{more}, which is not in the images' folder")
    return [at[f.name] for f in files]


def _read(path: Path):
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputFileError(path, "not a readable image")
    return img


def detect_board(images: str | Path, joints: str | Path, board: Board | str, mount: str = EYE_TO_HAND,
                 intrinsics: CameraModel | str | Path | None = None, calibrate_intrinsics: bool = False,
                 **board_options) -> Detection:
    """Detect ``board`` in every image of the folder ``images`` and make the corner campaign with the
    joint values of ``joints`` (module docstring)::

        det = calib.detect_board("images/", "joints.csv", "charuco", "eye-to-hand", "camera.yaml",
                                 squares=(7, 5), square=0.03, marker=0.022, dictionary="DICT_5X5_100")
        calib.save_measurements("corners.npz", det.measurements); print(det.report())

    Args:
        images: the folder of images.
        joints: ``joints.csv``.
        board: the printed board (:class:`calib.data.boards.Board`), or its kind (``charuco``,
            ``chessboard``, ``circles``) with ``board_options``: ``squares`` (columns, rows), ``square``
            [m], ``marker`` [m], ``dictionary``.
        mount: ``eye-to-hand`` (camera fixed, board on the tool) or ``eye-in-hand``.
        intrinsics: the camera model, or its file (:func:`calib.data.intrinsics.load_intrinsics`), or
            None with ``calibrate_intrinsics`` (estimated from the same images: OpenCV's
            ``calibrateCamera``, plumb_bob).

    Raises:
        InputFileError: a folder or file missing or unreadable.
        DataError: images without joint values or the reverse, one image twice, no board in any image
            (with the likely cause: another ArUco dictionary, a mirrored board), intrinsics of another
            resolution than every image, board sizes in millimetres.
    """
    if isinstance(board, str):
        board = Board(board, board_options.get("squares", (0, 0)), board_options.get("square", 0.0),
                      board_options.get("marker"), board_options.get("dictionary"))
    if isinstance(intrinsics, (str, Path)):
        from .intrinsics import load_intrinsics

        intrinsics = load_intrinsics(intrinsics)
    if mount not in MOUNTS:
        raise DataError(f"--mount must be {' or '.join(MOUNTS)}, got {mount!r}")
    if (intrinsics is None) == (not calibrate_intrinsics):
        raise DataError("give the intrinsics (--intrinsics camera.yaml) or --calibrate-intrinsics, one of them")
    files = image_files(images)
    names, joint_names, q = read_joints(joints)
    order = _match(files, names, joints)
    found, skipped, sizes, seen_hash = [], [], {}, {}
    for f in files:
        img = _read(f)
        size = (img.shape[1], img.shape[0])
        sizes[f.name] = size
        if intrinsics is not None and size != intrinsics.size:
            skipped.append((f.name, f"{size[0]} x {size[1]} px, the intrinsics are for {intrinsics.width} x "
                                    f"{intrinsics.height}"))
            continue
        ids, uv = _detect(img, board)
        if len(ids) < MIN_CORNERS:
            skipped.append((f.name, "no board found" if not len(ids) else f"{len(ids)} corners, fewer than "
                                                                          f"{MIN_CORNERS}"))
            continue
        # one image under two names gives one board pose two sets of joint values
        digest = hashlib.sha1(img.tobytes() + str(img.shape).encode()).hexdigest()
        if digest in seen_hash:
            raise DataError(f"images {seen_hash[digest]!r} and {f.name!r} are the same image (identical pixels): one "
                            "image copied under two names gives one board pose two sets of joint values")
        seen_hash[digest] = f.name
        found.append((f, ids, uv))
    if not found:
        raise DataError(_nothing_found(files, skipped, board, intrinsics, sizes))
    if calibrate_intrinsics:
        intrinsics, calibrated = _calibrate(found, board, sizes)
    else:
        calibrated = None
    return _campaign(found, skipped, board, mount, intrinsics, calibrated, [order[files.index(f)] for f, _, _ in found],
                     joint_names, q, Path(images))


def _detect(img, board: Board) -> tuple[np.ndarray, np.ndarray]:
    """Corner ids (into ``board.points``) and their pixels (n x 2) found in a grey image."""
    import cv2

    if board.kind == CHARUCO:
        det = cv2.aruco.CharucoDetector(board.charuco())
        cc, ci, _, _ = det.detectBoard(img)
        if ci is None or not len(ci):
            return np.zeros(0, int), np.zeros((0, 2))
        return np.asarray(ci).reshape(-1).astype(int), np.asarray(cc, float).reshape(-1, 2)
    cols, rows = board.squares
    if board.kind == CIRCLES:
        ok, c = cv2.findCirclesGrid(img, (cols, rows), flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
        n = cols * rows
    else:
        pattern = (cols - 1, rows - 1)
        ok, c = cv2.findChessboardCorners(img, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                          | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if ok:
            c = cv2.cornerSubPix(img, c, (5, 5), (-1, -1),
                                 (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4))
            c = _chessboard_order(img, np.asarray(c, float).reshape(rows - 1, cols - 1, 2))
        n = (cols - 1) * (rows - 1)
    if not ok:
        return np.zeros(0, int), np.zeros((0, 2))
    return np.arange(n), np.asarray(c, float).reshape(-1, 2)


def _chessboard_order(img, c: np.ndarray) -> np.ndarray:
    """The corners (rows x cols x 2) in the board's order: the square between corners (0, 0) and
    (1, 1) is black (the board's second diagonal square, black as its top-left one); OpenCV returns
    either order of a board that is not symmetric."""
    def shade(a, d) -> float:  # the grey level at the centre of the square between corners a and d
        p = (c[a] + c[d]) / 2
        x, y = int(round(p[0])), int(round(p[1]))
        x, y = min(max(x, 0), img.shape[1] - 1), min(max(y, 0), img.shape[0] - 1)
        return float(img[y, x])

    first = shade((0, 0), (1, 1))
    beside = shade((0, 1), (1, 2))
    return c if first < beside else c[::-1, ::-1]


def _nothing_found(files, skipped, board: Board, intrinsics, sizes) -> str:
    """The one-line reason no image gave a board, with the likely cause."""
    if intrinsics is not None and all(sizes[f.name] != intrinsics.size for f in files):
        w, h = next(iter(sizes.values()))
        return (f"every image is {w} x {h} px but the intrinsics are for {intrinsics.width} x {intrinsics.height}: "
                "intrinsics of another camera or resolution (calibrate at this resolution, or --calibrate-intrinsics)")
    hint = ""
    if board.kind == CHARUCO:
        import cv2

        imgs = [_read(f) for f in files[:HINT_IMAGES]]
        if any(len(_detect(cv2.flip(img, 1), board)[0]) >= MIN_CORNERS for img in imgs):
            hint = ("; the board is found in the mirrored image: it was printed mirrored (or is seen through a "
                    "transparent sheet)")
        else:
            other = _other_dictionary(imgs, board)
            if other:
                hint = f"; its markers are of {other}: wrong --dictionary?"
    elif board.kind == CHESSBOARD:
        hint = f"; is it a {board.squares[0]}x{board.squares[1]} chessboard of squares (not of inner corners)?"
    return f"no {board.kind} board found in any of the {len(files)} images ({skipped[0][1]} in {skipped[0][0]}){hint}"


def _other_dictionary(imgs, board: Board) -> str | None:
    """The predefined ArUco dictionaries whose markers are in ``imgs``, when they are not ``board``'s (a
    family, DICT_5X5_50 ... DICT_5X5_1000, shares its first markers: named together)."""
    import cv2

    counts = {}
    for name in DICTIONARIES:
        if name == board.dictionary:
            continue
        det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)))
        counts[name] = sum(0 if ids is None else len(ids) for _, ids, _ in (det.detectMarkers(img) for img in imgs))
    best = max(counts.values())
    if best < 3:
        return None
    names = [n for n, c in counts.items() if c == best]
    return names[0] if len(names) == 1 else " or ".join(names)


def _calibrate(found, board: Board, sizes) -> tuple[CameraModel, float]:
    """The intrinsics from the images (OpenCV's ``calibrateCamera``, plumb_bob), and their RMS [px].

    Raises:
        DataError: fewer than :data:`MIN_CALIBRATION_IMAGES` images, or images of several sizes.
    """
    import cv2

    if len(found) < MIN_CALIBRATION_IMAGES:
        raise DataError(f"--calibrate-intrinsics needs at least {MIN_CALIBRATION_IMAGES} images with the board, got "
                        f"{len(found)}")
    size = {sizes[f.name] for f, _, _ in found}
    if len(size) > 1:
        raise DataError("--calibrate-intrinsics: the images have several sizes ("
                        f"{', '.join(f'{w}x{h}' for w, h in size)})")
    (w, h), = size
    obj = [board.points[ids].astype(np.float32) for _, ids, _ in found]
    img = [uv.astype(np.float32) for _, _, uv in found]
    rms, K, d, _, _ = cv2.calibrateCamera(obj, img, (w, h), None, None)
    return CameraModel(K, np.asarray(d).reshape(-1)[:5], "plumb_bob", w, h), float(rms)


def board_pose(points: np.ndarray, uv: np.ndarray, camera: CameraModel) -> tuple[np.ndarray, float]:
    """The board's pose in the camera frame (4 x 4, camera_T_board) from its corners ``points`` (n x
    3 [m]) seen at ``uv`` (n x 2 [px]): OpenCV's IPPE then Levenberg-Marquardt; and the reprojection
    RMS [px] (RMS distance of a corner)."""
    import cv2

    obj, img = points.astype(np.float64), uv.astype(np.float64)
    K, d = camera.matrix, camera.distortion
    ok, rv, tv = cv2.solvePnP(obj, img, K, d, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rv, tv = cv2.solvePnP(obj, img, K, d, flags=cv2.SOLVEPNP_ITERATIVE)
    rv, tv = cv2.solvePnPRefineLM(obj, img, K, d, rv, tv)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = cv2.Rodrigues(rv)[0], np.asarray(tv).reshape(3)
    X = obj @ T[:3, :3].T + T[:3, 3]
    r = camera.project(X) - img
    return T, float(np.sqrt(np.mean(np.sum(r**2, axis=1))))


def _campaign(found, skipped, board: Board, mount: str, camera: CameraModel, calibrated, rows, joint_names, q,
              folder: Path) -> Detection:
    """The corner campaign of the images ``found`` (with their PnP poses).

    Raises:
        DataError: boards farther than :data:`MAX_DISTANCE` (sizes in millimetres).
    """
    C = len(board.points)
    uv = np.full((len(found), C, 2), np.nan)
    poses, rms = np.empty((len(found), 4, 4)), np.empty(len(found))
    for i, (_, ids, pix) in enumerate(found):
        uv[i, ids] = pix
        T, rms[i] = board_pose(board.points[ids], pix, camera)
        poses[i] = T if mount == EYE_TO_HAND else np.linalg.inv(T)
    depth = np.array([np.linalg.norm(p[:3, 3]) for p in poses])
    if np.median(depth) > MAX_DISTANCE:
        raise DataError(f"the board is {np.median(depth):.4g} m from the camera (median over the images), farther than "
                        f"{MAX_DISTANCE:g} m: --square and --marker are in metres (0.03, not 30)")
    names = tuple(f.name for f, _, _ in found)
    corners = CornerObservations(uv, board.points, camera, mount, names, board.to_dict(), rms, str(folder.resolve()))
    meas = Measurements(q=q[rows], joint_names=joint_names, pose=poses, corners=corners)
    return Detection(meas, skipped, calibrated)
