"""The command line's options, as a table: per command its help, its function in
:mod:`calib.cli.commands` and its options (flags and ``argparse`` keywords); :func:`build_parser` reads it.

A row of options is ``(flags, keywords)``; :data:`ROBOT` adds ``--urdf | --robot`` and ``--tool``;
``(READING, default)`` the CSV reading options; ``(EXCLUSIVE, rows)`` a required choice of one.
"""

from __future__ import annotations

import argparse

from .. import __version__
from . import args as t

ROBOT, READING, EXCLUSIVE = "robot", "reading", "exclusive"
#: the printed board's options (calib images, calib simulate --images; docs/camera.md)
BOARD = [
    (("--board",), dict(choices=["charuco", "chessboard", "circles"], help="the printed board: charuco, chessboard, "
                        "or circles (OpenCV's asymmetric circle grid)")),
    (("--squares",), dict(type=t.board_squares, help="columns x rows of the board's squares, e.g. 7x5 (circles: "
                          "circles per row x rows, e.g. 4x11)")),
    (("--square",), dict(type=t.positive_float, help="side of a square [m], e.g. 0.03 (circles: the grid's unit, half "
                         "the distance between circles in a row)")),
    (("--marker",), dict(type=t.positive_float, help="charuco: side of the ArUco markers [m]; circles: the circles' "
                         "diameter [m] (default 0.7 --square)")),
    (("--dictionary",), dict(help="charuco: the markers' ArUco dictionary, e.g. DICT_5X5_100")),
    (("--mount",), dict(choices=["eye-to-hand", "eye-in-hand"], help="eye-to-hand: the camera is fixed and the board "
                        "on the tool; eye-in-hand: the camera is on the tool and the board fixed")),
]
_FORCE = (("--force",), dict(action="store_true", help="replace an existing output calib wrote"))

_IDENTIFY = [
    ROBOT,
    (("--data",), dict(required=True, help="measurements (.npz: q, joint_names, position or pose; or .csv, see "
                       "docs/real-data.md); a folder: every .npz/.csv in it is one campaign (a fleet), identified "
                       "in parallel")),
    (("--out",), dict(required=True, help="output folder (calibrated.urdf, result.json; for a fleet, one folder "
                      "per campaign and fleet.csv)")),
    (("--jobs",), dict(type=t.positive_int, help="processes for a fleet (default: the number of cores)")),
    (("--components",), dict(default="xyz", help="measured axes of the instrument, e.g. xy (default xyz)")),
    (("--fix-base",), dict(action="store_true", help="the data are already in the robot base frame: do not "
                           "identify instrument_T_base")),
    (("--tool-offset",), dict(type=t.vector3, help="initial measured point in the tool link frame, x,y,z [m]")),
    (("--tool-per-session",), dict(action="store_true", help="data with a session column/array: every session has "
                                   "its own tool offset too (a different probe mount), not only its own instrument "
                                   "frame")),
    (("--strict",), dict(action="store_true", help="refuse joint values outside the URDF limits (default: warn)")),
    (("--model",), dict(choices=["auto", "full", "offsets", "base-tool"], default="auto",
                        help="error model: auto (default: chosen on held-out poses: generalised cross-validation, "
                             "or each session left out), full, offsets, base-tool")),
    (("--prior",), dict(type=t.nonneg_float, help="prior strength lambda on the joint errors, (noise / prior std)^2 "
                        "(default: chosen with --model auto, 0 otherwise)")),
    (("--terms",), dict(type=t.terms, help="joint-space error terms beside the geometry: compliance, harmonics, "
                        "both (compliance,harmonics) or none (default: with --model auto, kept only when they predict "
                        "held-out poses better; none otherwise); see docs/error-model.md")),
    (("--payload",), dict(type=t.payload, help="payload on the tool link for the compliance: M [kg] or M,x,y,z "
                          "(centre of mass in the tool link's frame [m]); default: the data's payload columns, else "
                          "none")),
    (("--gravity",), dict(type=t.gravity, help="gravity in the robot base frame, gx,gy,gz [m/s^2] (default 0,0,-9.81; "
                          "a wall or ceiling mount says otherwise)")),
    (("--any-gravity",), dict(action="store_true", help="accept a --gravity whose length is not the Earth's 9.81 m/s^2 "
                              "(a test rig, a centrifuge)")),
    (("--loss",), dict(choices=["linear", "soft_l1", "huber"], default="linear",
                       help="least-squares loss (robust: soft_l1, huber; default linear)")),
    (("--drop-outliers",), dict(action="store_true", help="refit without the poses flagged as outliers (> 4 robust "
                                "sigma); default: only report them")),
    (("--units",), dict(choices=["m", "mm"], default="m", help="CSV positions and prismatic joints (default m)")),
    (("--angles",), dict(choices=["rad", "deg"], default="rad",
                         help="CSV orientation angles and revolute joints (default rad)")),
    (READING, "sniffed, or calib's conventions"),
    (("--sigma",), dict(type=t.sigma, help="position noise of the instrument [m]: the result reports the "
                        "chi-square per degree of freedom against it (per-measurement std columns of a CSV weigh "
                        "every row instead)")),
    (("--angular-sigma",), dict(type=t.nonneg_float, help="orientation noise of pose data [rad] (default: "
                                "estimated)")),
    (("--refine-intrinsics",), dict(nargs="?", const="pinhole", choices=["pinhole", "all"],
                                    help="camera data (calib images): identify the camera's focal lengths and centre "
                                         "(pinhole, the default) or these and its distortion (all) with the robot")),
    (("--force",), dict(action="store_true", help="replace an existing output folder")),
]

_SOCKETS = [
    ROBOT,
    (("folder",), dict(help="a placement folder of socket files (hole_0.csv, ...: joint values, no header), or a "
                       "folder of such folders")),
    (("--distance",), dict(type=t.positive_float, help="known distance [m] between the sockets of one placement "
                           "(default: none; the scale is then held by a convention)")),
    (("--out",), dict(required=True, help="output .npz file (q, joint_names, point_id, distances)")),
    (("--force",), dict(action="store_true", help="replace an existing output file")),
]

_SIMULATE = [
    ROBOT,
    (("--errors",), dict(choices=["seed", "random"], default="random",
                         help="seed: the paper's Table 2 (SCARA); random: 1 mm / 1 mrad per component")),
    (("--poses",), dict(type=t.pose_count, help="number of random poses (default 50)")),
    (("--grid",), dict(type=t.grid, help="full-range grid, counts per chain joint, e.g. 6x6x1")),
    (("--joints",), dict(help="measure exactly these configurations: a plan (.npz with q, joint_names) or a CSV of "
                         "joint columns")),
    (("--noise",), dict(type=t.noise, default=0.0, help="instrument noise per axis [m] (default 0)")),
    (("--compliance",), dict(type=t.joint_values, metavar="JOINT=VALUE,...",
                             help="joint compliance of the simulated robot [rad/(N m)], e.g. "
                                  "shoulder_lift_joint=5e-6,elbow_joint=8e-6")),
    (("--harmonics",), dict(type=t.nonneg_float, metavar="AMPLITUDE",
                            help="joint-angle harmonics of the simulated robot: every sin/cos(q), sin/cos(2q) term "
                                 "of every revolute joint drawn with this std [rad]")),
    (("--payload",), dict(type=t.payload, help="payload on the tool link: M [kg] or M,x,y,z [m], written with the "
                          "campaign")),
    (("--payload-range",), dict(type=t.mass_range, metavar="LO,HI",
                                help="a payload mass per pose drawn uniformly in LO,HI [kg] (centre of mass that of "
                                     "--payload)")),
    (("--gravity",), dict(type=t.gravity, help="gravity in the robot base frame, gx,gy,gz [m/s^2] (default "
                          "0,0,-9.81)")),
    (("--any-gravity",), dict(action="store_true", help="accept a --gravity whose length is not the Earth's "
                              "9.81 m/s^2")),
    (("--seed",), dict(type=t.nonneg_int, default=0, help="random seed (default 0)")),
    (("--out",), dict(help="output file: .npz (with the truth arrays), or .csv (without them); a camera "
                      "campaign (--camera) writes --images instead")),
    (("--camera",), dict(help="render a camera campaign: the camera's intrinsics (ROS camera_info or OpenCV YAML); "
                         "with the board's options and --images")),
    *BOARD,
    (("--images",), dict(help="with --camera: output folder of the rendered images, joints.csv and truth.npz")),
    (("--image-noise",), dict(type=t.nonneg_float, default=2.0, help="with --camera: image noise, std in grey levels "
                              "of 255 (default 2)")),
    (("--blur",), dict(type=t.nonneg_float, default=0.8, help="with --camera: Gaussian blur, std [px] (default 0.8)")),
    (("--force",), dict(action="store_true", help="replace an existing output file")),
]

_IMAGES = [
    (("--images",), dict(required=True, help="folder of the board's images (png, jpg, ...)")),
    (("--joints",), dict(required=True, help="joints.csv: a column 'image' (file names) and one column per joint "
                         "(URDF names, rad or m)")),
    (EXCLUSIVE, [
        (("--intrinsics",), dict(help="the camera's intrinsics: ROS camera_info YAML or OpenCV FileStorage YAML")),
        (("--calibrate-intrinsics",), dict(action="store_true", help="estimate the intrinsics from the same images "
                                           "(OpenCV's calibrateCamera, plumb_bob)")),
    ]),
    *BOARD,
    (("--out",), dict(required=True, help="output campaign (.npz: corners, joint values, camera, board)")),
    _FORCE,
]

_COMPENSATE = [
    (("--calibration",), dict(required=True, help="folder written by 'calib identify'")),
    (EXCLUSIVE, [
        (("--targets",), dict(help="targets (.npz: position N x 3 [m], instrument frame; optional q, joint_names, "
                              "payload N x 4; or .csv: x, y, z, the joints by name, payload_mass, payload_x, "
                              "payload_y, payload_z)")),
        (("--nominal-joints",), dict(help="nominal joint trajectory (.npz: q, joint_names): make the real robot trace "
                                     "its nominal path")),
    ]),
    (("--out",), dict(required=True, help="output .npz (q, joint_names, converged, residual, iterations)")),
    (("--urdf",), dict(help="nominal URDF (default: urdf_path of result.json), for seeding and --nominal-joints")),
    (("--trajectory",), dict(action="store_true",
                             help="the targets are an ordered path: seed each from the previous solution")),
    (("--tol",), dict(type=t.positive_float, help="tolerance on the distance [m] (default: the calibration's noise "
                      "estimate, at least 1e-10)")),
    (("--max-iter",), dict(type=t.positive_int, default=100, help="IK iterations per target (default 100)")),
    (("--components",), dict(help="instrument axes to reach, e.g. xy (default: those the calibration measured)")),
    (("--session",), dict(help="a calibration from several sessions: the session whose instrument frame the targets "
                          "are in (required then, with --targets)")),
    (("--payload",), dict(type=t.payload, help="a calibration with compliance: the payload the robot carries, M [kg] "
                          "or M,x,y,z [m] (default: the targets' payload array, else none)")),
    (("--strict",), dict(action="store_true", help="exit 1 and write nothing if a target is not reached")),
    (("--force",), dict(action="store_true", help="replace an existing output file")),
]

_REPORT = [
    (("--calibration",), dict(required=True, help="folder written by 'calib identify'")),
    (("--data",), dict(required=True, help="measurements (.npz or .csv): the campaign or a validation one")),
    (("--out",), dict(required=True, help="output folder (report.html and PNGs)")),
    (("--urdf",), dict(help="nominal URDF (default: the calibration's nominal.urdf, else urdf_path of result.json)")),
    (("--other-urdf",), dict(action="store_true", help="accept a --urdf that is not the calibration's nominal one "
                             "('before' is then that robot's)")),
    (("--units",), dict(choices=["m", "mm"], help="CSV positions and prismatic joints (default: as identify read its "
                        "data, from result.json)")),
    (("--angles",), dict(choices=["rad", "deg"],
                         help="CSV orientation angles and revolute joints (default: as identify read its data)")),
    (READING, "as identify read its data"),
    (("--force",), dict(action="store_true", help="replace an existing output folder")),
]

_PLAN = [
    ROBOT,
    (("--poses",), dict(type=t.pose_count, required=True, help="poses to plan (to add, with --measured)")),
    (("--noise",), dict(type=t.noise, required=True,
                        help="instrument std per axis [m] (laser tracker 10e-6..30e-6, mocap 0.5e-3..2e-3)")),
    (("--out",), dict(required=True, help="output .npz (q, joint_names, predicted accuracy)")),
    (("--candidates",), dict(type=t.pose_count, default=20000, help="random candidate configurations (default 20000)")),
    (("--components",), dict(default="xyz", help="measured axes of the instrument, e.g. xy (default xyz)")),
    (("--fix-base",), dict(action="store_true", help="measurements in the robot base frame (instrument known)")),
    (("--tool-offset",), dict(type=t.vector3, help="expected measured point in the tool link frame, x,y,z [m]")),
    (("--home",), dict(type=t.float_list, help="chain joint values the joint range is around (default mid-range)")),
    (("--joint-range",), dict(type=t.float_list, help="half-width of the joint box around --home [rad or m]: one value "
                              "or one per chain joint")),
    (("--box",), dict(type=t.float_list, help="box the measured point must stay in, robot base frame: "
                      "xmin,ymin,zmin,xmax,ymax,zmax [m]")),
    (("--instrument",), dict(type=t.vector3, help="instrument position in the robot base frame, x,y,z [m]")),
    (("--min-distance",), dict(type=t.nonneg_float, help="smallest distance from the instrument [m]")),
    (("--measured",), dict(help="poses already measured (.npz with q, joint_names, or CSV joint columns): add the "
                           "--poses that help most; with measured positions, the Jacobians are taken at their "
                           "identified geometry")),
    (("--targets",), dict(help="where the accuracy is wanted: configurations (.npz with q, joint_names, or CSV joint "
                          "columns) or tool positions in the robot base frame (.npz position, or CSV x, y, z [m]); "
                          "default: random configurations within the joint limits")),
    (("--criterion",), dict(choices=["workspace", "d"], help="workspace: least predicted error over the targets "
                            "(default with --targets); d: D-optimal (default without)")),
    (("--calibration",), dict(help="folder written by 'calib identify': take the Jacobians at its geometry")),
    (("--workspace",), dict(type=t.pose_count, default=2000, help="random configurations of the whole workspace (and "
                            "of the default targets) (default 2000)")),
    (("--map",), dict(help="write a PNG of the predicted error over the targets (needs the plot extra)")),
    (("--seed",), dict(type=t.nonneg_int, default=0, help="random seed (default 0)")),
    (("--force",), dict(action="store_true", help="replace existing output files")),
]

_VERIFY = [
    (("--calibration",), dict(required=True, help="folder written by 'calib identify'")),
    (("--data",), dict(required=True, help="the check campaign, measured later (.npz or .csv: position, pose or "
                       "marker data of the calibration's kind; a session column: every session its own instrument "
                       "frame)")),
    (("--out",), dict(required=True, help="output folder (verify.json, verify.csv, verify.svg)")),
    (("--same-instrument",), dict(action="store_true", help="the check was measured from the calibration's "
                                  "instrument frame (not moved since): keep it instead of fitting it")),
    (("--payload",), dict(type=t.payload, help="a calibration with compliance: what the tool carries, M [kg] or "
                          "M,x,y,z [m] (default: the data's payload columns, else none)")),
    (("--units",), dict(choices=["m", "mm"], help="CSV positions and prismatic joints (default: as identify read its "
                        "data, from result.json)")),
    (("--angles",), dict(choices=["rad", "deg"],
                         help="CSV orientation angles and revolute joints (default: as identify read its data)")),
    (READING, "as identify read its data"),
    _FORCE,
]

_DEMO = [
    (("--out",), dict(default="calib-demo", help="output folder (default calib-demo)")),
    (("--seed",), dict(type=t.nonneg_int, default=0, help="random seed (default 0)")),
    (("--force",), dict(action="store_true", help="replace an existing output folder calib wrote")),
]

_EXPORT = [
    (("--calibration",), dict(required=True, help="folder written by 'calib identify'")),
    (("--format",), dict(required=True, choices=["ur-kinematics", "urdf", "joint-origins", "static-transform"],
                         help="ur-kinematics: ur_description's kinematics parameters file (kinematics_params:=FILE) "
                              "of a calibration made on a URDF expanded from its ur.urdf.xacro; urdf: the "
                              "calibrated URDF; joint-origins: YAML of every calibrated joint's corrected origin "
                              "(xyz, rpy); static-transform: a ROS 2 launch file (.launch.py) of tf2_ros's "
                              "static_transform_publisher with the instrument frame beside calibrated.urdf (and "
                              "its ros2 run line)")),
    (("--out",), dict(required=True, help="output file (.yaml; .urdf for --format urdf; .launch.py for "
                      "static-transform)")),
    (("--hash",), dict(help="ur-kinematics: the robot's own calibration hash (calib_<digits>: the 'hash' of the file "
                       "ur_calibration extracted from it), which UR's driver checks; default: the calibrated URDF's "
                       "kinematics/hash parameter, else one matching no robot")),
    _FORCE,
]

#: command -> (help, function of calib.cli.commands, options)
COMMANDS: dict[str, tuple[str, str, list]] = {
    "identify": ("identify the errors from measurements, write a calibrated URDF", "cmd_identify", _IDENTIFY),
    "sockets": ("ball-in-socket files as they come (one per socket) -> fixed-point .npz", "cmd_sockets", _SOCKETS),
    "simulate": ("write a synthetic campaign with known errors (or, with --camera, render a camera campaign)",
                 "cmd_simulate", _SIMULATE),
    "images": ("detect a printed board in images with OpenCV -> a camera campaign (.npz) for identify", "cmd_images",
               _IMAGES),
    "compensate": ("corrected joint commands for targets, by IK on the calibrated model", "cmd_compensate",
                   _COMPENSATE),
    "report": ("plots and a self-contained HTML report of a calibration on a campaign", "cmd_report", _REPORT),
    "verify": ("whether a calibration still holds on a check campaign measured later (exit 0 holds, 1 changed)",
               "cmd_verify", _VERIFY),
    "plan": ("choose the poses to measure (for the accuracy over targets, or D-optimal) and predict the accuracy",
             "cmd_plan", _PLAN),
    "demo": ("the main job on the shipped SCARA: simulate the seed campaign, identify, compensate, report, into one "
             "folder", "cmd_demo", _DEMO),
    "export": ("write a calibration where ROS loads it: a UR kinematics file, the URDF, the joint origins",
               "cmd_export", _EXPORT),
    "robots": ("list the robots known by name", "cmd_robots", []),
}


def _reading_args(p: argparse.ArgumentParser, default: str) -> None:
    """How a CSV is read (identify: the defaults; report: ``default`` says they come from result.json)."""
    p.add_argument("--joint-angles", choices=["rad", "deg"],
                   help=f"CSV revolute joints when they differ from --angles (default: {default})")
    p.add_argument("--delimiter", type=t.delimiter, help=f"CSV delimiter: ',', ';' or tab (default: {default})")
    p.add_argument("--decimal", choices=[".", ","], help=f"CSV decimal mark (default: {default})")
    p.add_argument("--columns", metavar="FILE",
                   help="column mapping file, one 'key = header name' a line (see docs/data-formats.md)")
    p.add_argument("--column", action="append", type=t.column, metavar="KEY=NAME",
                   help="map one of calib's column keys to a header name, e.g. x=measurement_x (repeatable; "
                        "over --columns)")
    p.add_argument("--euler", type=t.euler, metavar="ORDER",
                   help="the orientation angle columns are Euler angles: XYZ ... intrinsic, xyz ... extrinsic "
                        f"(default: {default})")


def _robot_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--urdf", help="URDF file of the robot")
    g.add_argument("--robot", help="name of a known robot (see 'calib robots')")
    p.add_argument("--tool", help="tool link whose point is measured (default: the URDF's unique tip)")


def _add(p: argparse.ArgumentParser, rows: list) -> None:
    for row in rows:
        if row == ROBOT:
            _robot_args(p)
        elif row[0] == READING:
            _reading_args(p, row[1])
        elif row[0] == EXCLUSIVE:
            g = p.add_mutually_exclusive_group(required=True)
            for flags, kw in row[1]:
                g.add_argument(*flags, **kw)
        else:
            p.add_argument(*row[0], **row[1])


def build_parser() -> argparse.ArgumentParser:
    """The ``calib`` parser, from :data:`COMMANDS`; each subcommand's ``func`` is its command."""
    parser = argparse.ArgumentParser(prog="calib", description="Kinematic calibration of serial robots (Pinocchio).")
    parser.add_argument("--version", action="version", version=f"calib {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (text, func, rows) in COMMANDS.items():
        p = sub.add_parser(name, help=text)
        _add(p, rows)
        p.set_defaults(func=_command(func))
    return parser


def _command(name: str):
    """The command ``name`` of :mod:`calib.cli.commands`, imported when it runs (not by ``--help``)."""

    def run(args) -> int:
        from . import commands

        return getattr(commands, name)(args)

    return run
