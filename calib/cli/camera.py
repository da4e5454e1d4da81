"""The camera commands: ``calib images`` (a board detected in images -> a corner campaign) and
``calib simulate --camera ... --images`` (a camera campaign rendered from a known robot); OpenCV is
imported by these alone (the ``camera`` extra)."""

from __future__ import annotations

from ..exceptions import CalibError, DataError
from .args import load_robot_of, robot_file

#: the board's options (args attributes)
BOARD_OPTIONS = ("board", "squares", "square", "marker", "dictionary", "mount")


def require_opencv() -> None:
    """Raises: CalibError: OpenCV is not installed (the ``camera`` extra)."""
    try:
        import cv2  # noqa: F401
    except ImportError:
        raise CalibError("the camera commands need OpenCV: pip install 'calib[camera]' (opencv-python-headless)") \
            from None


def board_of(args):
    """The board of the options.

    Raises:
        DataError: an option missing.
    """
    from ..data.boards import Board

    missing = [f"--{k}" for k in ("board", "squares", "square", "mount") if getattr(args, k) is None]
    if missing:
        raise DataError(f"a camera campaign needs {', '.join(missing)} (the printed board and how it is mounted)")
    return Board(args.board, args.squares, args.square, args.marker, args.dictionary)


def images(args) -> int:
    """``calib images``: detect the board in every image, write the corner campaign."""
    from .._util.files import check_input_file
    from .._util.output import check_output_path
    from ..data.detection import detect_board
    from ..data.intrinsics import load_intrinsics
    from ..data.npz import save_measurements

    check_output_path(args.out, [args.images, args.joints, args.intrinsics], force=args.force, kind="campaign")
    if str(args.out).lower().endswith(".csv"):
        raise DataError(f"{args.out}: a camera campaign is written as .npz")
    board = board_of(args)
    require_opencv()
    camera = None if args.calibrate_intrinsics else load_intrinsics(check_input_file(args.intrinsics))
    det = detect_board(args.images, check_input_file(args.joints), board, args.mount, camera,
                       calibrate_intrinsics=args.calibrate_intrinsics)
    save_measurements(args.out, det.measurements, force=args.force)
    print(det.report())
    print(f"wrote {args.out}: calib identify --robot ... --data {args.out}")
    return 0


def simulate_images(args) -> int:
    """``calib simulate --camera camera.yaml --board ... --mount ... --images OUT``."""
    from .._util.files import check_input_file
    from .._util.output import check_output_path
    from ..data.intrinsics import load_intrinsics

    if not args.camera or not args.images:
        raise DataError("a camera campaign needs --camera (the intrinsics) and --images (the output folder)")
    if args.out is not None or args.grid is not None or args.joints is not None:
        raise DataError("a camera campaign writes --images FOLDER (images, joints.csv, truth.npz): leave out --out, "
                        "--grid and --joints")
    if args.compliance or args.harmonics or args.payload is not None or args.payload_range is not None:
        raise DataError("a camera campaign simulates geometric joint errors only: leave out the joint-space terms")
    check_output_path(args.images, [robot_file(args), args.camera], force=args.force, folder=True, kind="images")
    board = board_of(args)
    require_opencv()
    camera = load_intrinsics(check_input_file(args.camera))
    robot = load_robot_of(args)
    if args.errors != "random":
        raise DataError("a camera campaign draws random joint errors (--errors random)")
    from ..simulation.rendering import render_campaign

    n = 40 if args.poses is None else args.poses
    render_campaign(robot, camera, board, args.mount, n, args.images, seed=args.seed, blur=args.blur,
                    image_noise=args.image_noise, force=args.force)
    print(f"wrote {args.images}: {n} images of a {board.kind} board ({args.mount}) on {robot.name}, joints.csv and "
          f"truth.npz (seed {args.seed}, blur {args.blur:g} px, image noise {args.image_noise:g}); then calib images "
          f"--images {args.images} --joints {args.images}/joints.csv ...")
    return 0


def report(args) -> int:
    """``calib report`` of a camera calibration on a corner campaign."""
    import numpy as np

    from ..report.camerapage import worst_image, write_camera_report

    d = write_camera_report(args.out, args.calibration, args.data, urdf=args.urdf, force=args.force)
    k = worst_image(d)
    print(f"{len(d.detected)} images, {int(d.measurements.corners.n_corners)} corners: reprojection RMS before "
          f"{d.overall(d.before):.4g} px, after {d.overall(d.after):.4g} px (worst image "
          f"{d.measurements.corners.images[k]}: {float(np.nanmax(d.per_image(d.after))):.4g} px)")
    print(f"wrote {args.out}/report.html, reprojection.png, corners.png and parameters.png")
    return 0
