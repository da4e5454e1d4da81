"""Command line: ``calib simulate``, ``calib identify``, ``calib compensate``, ``calib robots``.

A thin layer over the Python API: it parses, calls, prints. Errors derived from
:class:`calib.exceptions.CalibError` become one line ``error: ...`` on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING

from . import __version__
from .exceptions import CalibError
from .output import Terminated

if TYPE_CHECKING:
    import numpy as np  # imported by the functions that use it: `calib --help` loads no numerical stack


def _length(v: float) -> str:
    """A length [m] in the unit its magnitude reads best in (m, mm, um, nm)."""
    from .summary import length

    return length(v)


def _int_at_least(minimum: int, what: str):
    """argparse type: an integer >= ``minimum``, refused with ``expected <what>``."""

    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {s!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {s!r}")
        return v

    return parse


_positive_int = _int_at_least(1, "a positive integer")
_nonneg_int = _int_at_least(0, "an integer >= 0")


#: Largest campaign ``simulate`` writes (poses, or grid points).
MAX_POSES = 1_000_000


def _pose_count(s: str) -> int:
    v = _positive_int(s)
    if v > MAX_POSES:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_POSES} poses, got {s!r}")
    return v


def _noise(s: str) -> float:
    v = _nonneg_float(s)
    if v >= 1.0:
        raise argparse.ArgumentTypeError(f"expected a noise below 1 m (in metres), got {s!r}")
    return v


def _nonneg_float(s: str) -> float:
    import numpy as np

    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not np.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {s!r}")
    return v


def _positive_float(s: str) -> float:
    import numpy as np

    try:
        v = float(s)
    except ValueError:
        v = float("nan")
    if not np.isfinite(v) or v <= 0:  # one message for 0 and -1 alike
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {s!r}")
    return v


def _grid(s: str) -> tuple[int, ...]:
    import numpy as np

    try:
        counts = tuple(int(c) for c in s.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected counts such as 6x6x1, got {s!r}") from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"expected positive counts such as 6x6x1, got {s!r}")
    if np.prod(counts, dtype=float) > MAX_POSES:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_POSES} grid points, got {s!r}")
    return counts


def _vector3(s: str) -> np.ndarray:
    import numpy as np

    try:
        v = np.array([float(c) for c in s.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y,z in metres, got {s!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.abs(v).max() > 10.0:
        raise argparse.ArgumentTypeError(f"expected x,y,z in metres (within 10 m), got {s!r}")
    return v


def _delimiter(s: str) -> str:
    from .csvdialect import parse_delimiter
    from .exceptions import DataError

    try:
        return parse_delimiter(s)
    except DataError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _euler(s: str) -> str:
    from .csvdata import check_euler
    from .exceptions import DataError

    try:
        return check_euler(s)
    except DataError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _column(s: str) -> tuple[str, str]:
    key, eq, name = (p.strip() for p in s.partition("="))
    if not eq or not key or not name:
        raise argparse.ArgumentTypeError(f"expected KEY=NAME (e.g. x=measurement_x), got {s!r}")
    return key, name


def _add_reading_args(p: argparse.ArgumentParser, default: str) -> None:
    """How a CSV is read (identify: the defaults; report: ``default`` says they come from result.json)."""
    p.add_argument("--joint-angles", choices=["rad", "deg"],
                   help=f"CSV revolute joints when they differ from --angles (default: {default})")
    p.add_argument("--delimiter", type=_delimiter, help=f"CSV delimiter: ',', ';' or tab (default: {default})")
    p.add_argument("--decimal", choices=[".", ","], help=f"CSV decimal mark (default: {default})")
    p.add_argument("--columns", metavar="FILE",
                   help="column mapping file, one 'key = header name' a line (see docs/data-formats.md)")
    p.add_argument("--column", action="append", type=_column, metavar="KEY=NAME",
                   help="map one of calib's column keys to a header name, e.g. x=measurement_x (repeatable; "
                        "over --columns)")
    p.add_argument("--euler", type=_euler, metavar="ORDER",
                   help="the orientation angle columns are Euler angles: XYZ ... intrinsic, xyz ... extrinsic "
                        f"(default: {default})")


def _reading(args) -> dict:
    """The reading options the command line gives (those not given left out)."""
    from .csvdialect import read_column_map

    columns = read_column_map(args.columns) if args.columns else {}
    columns.update(dict(args.column or ()))
    given = {"joint_angles": args.joint_angles, "delimiter": args.delimiter, "decimal": args.decimal,
             "columns": columns or None, "euler": args.euler}
    return {k: v for k, v in given.items() if v is not None}


def _note_ignored(meas) -> None:
    if meas.ignored_columns:
        print(f"note: ignored columns {', '.join(meas.ignored_columns)} (neither measurements nor joints of the "
              "robot)", file=sys.stderr)


def _add_robot_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--urdf", help="URDF file of the robot")
    g.add_argument("--robot", help="name of a known robot (see 'calib robots')")
    p.add_argument("--tool", help="tool link whose point is measured (default: the URDF's unique tip)")


def _load_robot(args):
    from .robot import load_robot

    return load_robot(args.urdf, tool=args.tool) if args.urdf else load_robot(robot=args.robot, tool=args.tool)


def _robot_file(args):
    """The URDF file the command reads: ``--urdf``, or the one ``--robot`` names (an input too)."""
    if args.urdf:
        return args.urdf
    from .robot import known_robots

    return known_robots().get(args.robot)


def _cmd_simulate(args) -> int:
    from .exceptions import DataError
    from .measurements import save_measurements
    from .simulate import simulate
    from .validation import check_input_file, check_output_path

    if str(args.out).endswith(("/", os.sep)):  # it wrote a file named like the folder
        from .exceptions import OutputError

        raise OutputError(args.out, "names a folder; simulate writes one file: give a file name (.npz, or .csv)")
    check_output_path(args.out, [_robot_file(args), args.joints], force=args.force)
    if args.joints and (args.poses is not None or args.grid is not None):
        raise DataError("--joints gives the configurations: leave out --poses and --grid")
    robot = _load_robot(args)
    joints = None
    if args.joints:
        from .targets import chain_values, check_limits, read_targets

        tf = read_targets(check_input_file(args.joints), robot)
        if tf.q is None:
            raise DataError(f"{args.joints}: --joints needs joint values (q and joint_names, or joint columns), "
                            "not positions")
        joints = check_limits(robot, chain_values(robot, tf.joint_names, tf.q), "pose")
    meas = simulate(robot, 50 if args.poses is None else args.poses, errors=args.errors, noise=args.noise,
                    seed=args.seed, grid=args.grid, joints=joints)
    save_measurements(args.out, meas, force=args.force)
    print(f"wrote {args.out}: {len(meas)} poses of {robot.name} (tool {robot.tool})"
          + (f" at the configurations of {args.joints}" if args.joints else "")
          + f", errors {args.errors}, noise {args.noise * 1e6:g} um, seed {args.seed}")
    return 0


def _cmd_identify(args) -> int:
    from pathlib import Path

    if Path(args.data).is_dir():
        return _cmd_fleet(args)
    from .export import save_calibration
    from .measurements import load_measurements
    from .progress import stage
    from .summary import summary
    from .validation import check_input_file, check_output_path, identify_checked

    check_output_path(args.out, [args.data, args.columns, _robot_file(args)], force=args.force, folder=True)
    robot = _load_robot(args)
    reading = {"units": args.units, "angles": args.angles, **_reading(args)}
    with stage(f"reading {args.data}"):
        meas = load_measurements(check_input_file(args.data), robot=robot, **reading)
    try:
        result = identify_checked(robot, meas, warn=lambda w: print(w, file=sys.stderr), **_identify_options(args))
    except CalibError as e:  # a refusal stays one line: what was ignored may explain it (a misspelt joint)
        if not meas.ignored_columns:
            raise
        raise CalibError(f"{e} (note: ignored columns {', '.join(meas.ignored_columns)}: neither measurements nor "
                         "joints of the robot)") from e
    _note_ignored(meas)
    result.data_options = reading
    with stage(f"writing {args.out}"):
        save_calibration(args.out, robot, result, force=args.force)
    if result.model_selection:
        from .selection import Selection

        print(Selection.from_dict(result.model_selection).table() + "\n")
    print(summary(result))
    print(f"\nwrote {args.out}/calibrated.urdf and {args.out}/result.json")
    return 0


def _identify_options(args) -> dict:
    """The ``calib.validation.identify_checked`` keywords of ``calib identify`` (one campaign or a fleet)."""
    return {"strict": args.strict, "components": args.components, "fix_base": args.fix_base,
            "tool_offset": args.tool_offset, "model": args.model, "prior": args.prior, "loss": args.loss,
            "drop_outliers": args.drop_outliers, "angular_sigma": args.angular_sigma, "position_sigma": args.sigma,
            "tool_per_session": args.tool_per_session}


def _cmd_fleet(args) -> int:
    """``calib identify --data FOLDER``: every campaign of the folder, in ``--jobs`` processes."""
    from .fleet import SUMMARY, campaign_files, identify_fleet, table
    from .validation import check_output_path

    files = campaign_files(args.data)
    check_output_path(args.out, [args.data, *files, args.columns, _robot_file(args)], force=args.force, folder=True)
    robot = _load_robot(args)  # refuse a bad URDF or tool once, before any work
    source = {"urdf": args.urdf, "tool": robot.tool} if args.urdf else {"robot": args.robot, "tool": robot.tool}
    options = {"units": args.units, "angles": args.angles, **_reading(args), **_identify_options(args)}
    rows = identify_fleet(source, args.data, args.out, options, jobs=args.jobs, force=args.force)
    print(table(rows))
    failed = [r for r in rows if r.status != "ok"]
    print(f"\nwrote {args.out}/: {len(rows) - len(failed)} calibration folder(s) and {SUMMARY}")
    if failed:
        print(f"error: {len(failed)} of {len(rows)} campaigns failed (see {args.out}/{SUMMARY})", file=sys.stderr)
        return 1
    return 0


def _cmd_sockets(args) -> int:
    from .diagnosis import MAX_DISTANCE_REACH
    from .exceptions import DataError
    from .measurements import save_measurements
    from .sockets import load_sockets
    from .validation import check_output_path

    check_output_path(args.out, [_robot_file(args)], force=args.force)
    robot = _load_robot(args)
    if args.distance is not None and args.distance > MAX_DISTANCE_REACH * robot.reach:
        raise DataError(f"--distance {args.distance:g} m is more than twice the robot's reach ({robot.reach:.3g} m): "
                        "millimetres given for metres? give the distance in metres")
    meas = load_sockets(args.folder, robot.chain_names, args.distance)
    save_measurements(args.out, meas, force=args.force)
    n_d = 0 if meas.distances is None else len(meas.distances)
    print(f"wrote {args.out}: {len(meas)} configurations, {len(set(meas.point_id.tolist()))} fixed points, "
          f"{n_d} known distances")
    return 0


def _cmd_compensate(args) -> int:
    from pathlib import Path

    from .compensation import compensate, load_joint_targets, nominal_targets
    from .exceptions import DataError, InputFileError, OutputError
    from .export import load_calibration
    from .validation import check_output_path

    if Path(args.out).suffix.lower() == ".csv":
        raise OutputError(args.out, "compensate writes an .npz (q, joint_names, converged, residual, ...); "
                          "give a .npz name")
    inputs = [args.calibration, args.targets, args.nominal_joints, args.urdf]
    cal = load_calibration(args.calibration)  # first: its nominal URDF is an input too
    check_output_path(args.out, [*inputs, cal.result.urdf_path, cal.nominal_path], force=args.force)
    nominal = cal.nominal(args.urdf)
    if args.nominal_joints:
        if nominal is None:
            raise InputFileError(cal.result.urdf_path or "result.json", "nominal URDF not found; pass --urdf")
        q, names, _ = load_joint_targets(args.nominal_joints, require_q=True)
        targets = nominal_targets(cal, nominal, names, q)
        trajectory = True
    else:
        q, names, targets = load_joint_targets(args.targets, require_q=False)
        trajectory = args.trajectory
        sessions = [str(x["name"]) for x in cal.result.sessions or []]
        if len(sessions) > 1 and args.session is None:
            raise DataError(f"the calibration is from {len(sessions)} sessions ({', '.join(sessions)}), each with its "
                            "own instrument frame: say which one the targets are in, --session NAME")
        if q is None and nominal is None:
            print("note: nominal URDF not found; seeding from the mid-range configuration", file=sys.stderr)
    res = compensate(cal, targets, q_seed=q, joint_names=names, nominal=nominal, trajectory=trajectory,
                     tol=args.tol, max_iter=args.max_iter, components=args.components,
                     session=None if args.nominal_joints else args.session)
    print(res.report())
    if args.strict and not res.all_converged:
        print(f"error: {len(res.failed)} target(s) not reached (--strict); nothing written", file=sys.stderr)
        return 1
    res.save(args.out, force=args.force)
    print(f"wrote {args.out}: {len(res)} commands for {', '.join(res.joint_names)}")
    return 0


def _cmd_report(args) -> int:
    import numpy as np

    from .export import load_calibration
    from .report import PLOTS, write_report
    from .validation import check_output_path

    inputs = [args.calibration, args.data, args.urdf, args.columns]
    cal = load_calibration(args.calibration)  # first: its nominal URDF is an input too
    check_output_path(args.out, [*inputs, cal.result.urdf_path, cal.nominal_path], force=args.force, folder=True)
    d = write_report(args.out, args.calibration, args.data, urdf=args.urdf, force=args.force,
                     units=args.units, angles=args.angles, reading=_reading(args), other_urdf=args.other_urdf)
    _note_ignored(d.measurements)
    nb, na = d.pose_norm(d.error_before), d.pose_norm(d.error_after)  # per pose, as identify reports
    points = (f" ({len(d.measured)} points, {d.n_markers} markers; per pose the RMS over its markers)"
              if d.n_markers > 1 else "")
    print(f"{len(d.measurements)} poses{points}: error RMS before {_length(np.sqrt(np.mean(nb**2)))}, "
          f"after {_length(np.sqrt(np.mean(na**2)))} (max {_length(float(na.max()))})")
    if d.rotation_before is not None:
        print(f"orientation error RMS before {1e3 * np.sqrt(np.mean(d.rotation_before**2)):.4g} mrad, "
              f"after {1e3 * np.sqrt(np.mean(d.rotation_after**2)):.4g} mrad")
    print(f"wrote {args.out}/report.html and {', '.join(f'{n}.png' for n in PLOTS)}")
    return 0


def _float_list(s: str) -> np.ndarray:
    """argparse type: comma-separated finite numbers."""
    import numpy as np

    try:
        v = np.array([float(c) for c in s.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {s!r}") from None
    if not np.all(np.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {s!r}")
    return v


def _plan_geometry(args, robot):
    """Where ``calib plan`` takes its Jacobians (``--calibration``, else the identified geometry of
    a ``--measured`` campaign with measured positions, else None: the nominal one), and the chain
    joint values already measured (None without ``--measured``)."""
    from .design import Geometry
    from .exceptions import DataError
    from .targets import chain_values, read_targets
    from .validation import check_input_file

    geometry = None
    if args.calibration:
        from .export import load_calibration

        cal = load_calibration(args.calibration)
        geometry = Geometry.from_calibration(robot, cal, f"the geometry of the calibration {args.calibration}")
    if not args.measured:
        return geometry, None
    tf = read_targets(check_input_file(args.measured), robot)
    if tf.q is None:
        raise DataError(f"{args.measured}: --measured needs the poses' joint values (q and joint_names, or joint "
                        "columns), not positions alone")
    measured = chain_values(robot, tf.joint_names, tf.q)
    if geometry is None and tf.measured:
        from .measurements import load_measurements
        from .validation import identify_checked

        try:
            meas = load_measurements(args.measured, robot=robot)
            result = identify_checked(robot, meas, warn=lambda w: print(w, file=sys.stderr), model="full",
                                      components=args.components, fix_base=args.fix_base,
                                      tool_offset=args.tool_offset)
        except CalibError as e:  # too few poses to identify, say: still a valid start for the plan
            print(f"warning: {args.measured} could not be identified ({' '.join(str(e).splitlines())}); planning "
                  "at the nominal geometry", file=sys.stderr)
            why = "could not be identified"
        else:
            return Geometry.from_result(robot, result, f"the identified geometry of {args.measured} (calib identify "
                                        f"--model full: {len(meas)} poses, RMS after "
                                        f"{_length(result.rms_after)})"), measured
    else:
        why = "holds no measured positions"
    if geometry is None:
        g = Geometry.nominal(robot, args.tool_offset)
        geometry = Geometry(g.parameters, g.instrument_T_base, f"the nominal geometry ({args.measured} {why})")
    return geometry, measured


def _plan_targets(args, robot):
    """``--targets``: (chain configurations, None) or (None, tool positions [m]), or (None, None)."""
    if not args.targets:
        return None, None
    from .targets import chain_values, read_targets
    from .validation import check_input_file

    tf = read_targets(check_input_file(args.targets), robot)
    if tf.ignored:
        print(f"note: ignored columns {', '.join(tf.ignored)} of {args.targets} (neither joints nor x, y, z)",
              file=sys.stderr)
    if tf.q is not None:
        return chain_values(robot, tf.joint_names, tf.q), None
    return None, tf.position


def _cmd_plan(args) -> int:
    from pathlib import Path

    from .exceptions import DataError, OutputError
    from .plan import Constraints, plan_poses
    from .validation import check_output_path

    if Path(args.out).suffix.lower() == ".csv":  # it wrote an npz under the .csv name
        raise OutputError(args.out, "plan writes an .npz (q, joint_names, the prediction); give a .npz name")
    inputs = [_robot_file(args), args.measured, args.targets, args.calibration]
    check_output_path(args.out, inputs, force=args.force)
    if args.map:
        check_output_path(args.map, [*inputs, args.out], force=args.force)
    if args.box is not None and args.box.shape != (6,):
        raise DataError(f"--box needs 6 values xmin,ymin,zmin,xmax,ymax,zmax [m], got {args.box.size}")
    if args.min_distance and args.instrument is None:
        raise DataError("--min-distance needs --instrument x,y,z (the instrument in the robot base frame [m])")
    robot = _load_robot(args)
    geometry, measured = _plan_geometry(args, robot)
    targets, positions = _plan_targets(args, robot)
    constraints = Constraints(
        home=args.home,
        joint_range=None if args.joint_range is None else (
            args.joint_range[0] if args.joint_range.size == 1 else args.joint_range),
        box=None if args.box is None else (args.box[:3], args.box[3:]),
        instrument=args.instrument,
        min_distance=args.min_distance or 0.0,
    )
    plan = plan_poses(robot, args.poses, args.noise, candidates=args.candidates, constraints=constraints,
                      components=args.components, fix_base=args.fix_base, tool_offset=args.tool_offset,
                      measured=measured, workspace=args.workspace, targets=targets, target_positions=positions,
                      criterion=args.criterion, geometry=geometry,
                      target_source=f"from {args.targets}" if args.targets else "", seed=args.seed)
    print(plan.report(robot))
    if args.map:
        from .output import write_file
        from .report import plot_accuracy_map

        png = plot_accuracy_map(plan.accuracy, f"{robot.name}: predicted error over the targets, {len(plan.q)} "
                                "planned poses", poses=plan.pose_points, label="planned poses")
        write_file(args.map, lambda tmp: tmp.write_bytes(png), force=args.force)
    plan.save(args.out, force=args.force)
    print(f"wrote {args.out}" + (f" and {args.map}" if args.map else ""))
    return 0


def _cmd_demo(args) -> int:
    from .demo import run_demo

    for line in run_demo(args.out, force=args.force, seed=args.seed):
        print(line)
    return 0


def _add_export(sub) -> None:
    """``calib export``: a calibration in the files ROS users load (see docs/ros.md)."""
    p = sub.add_parser("export", help="write a calibration where ROS loads it: a UR kinematics file, the URDF, "
                                      "the joint origins")
    p.add_argument("--calibration", required=True, help="folder written by 'calib identify'")
    p.add_argument("--format", required=True, choices=["ur-kinematics", "urdf", "joint-origins"],
                   help="ur-kinematics: ur_description's kinematics parameters file (kinematics_params:=FILE) of a "
                        "calibration made on a URDF expanded from its ur.urdf.xacro; urdf: the calibrated URDF; "
                        "joint-origins: YAML of every calibrated joint's corrected origin (xyz, rpy)")
    p.add_argument("--out", required=True, help="output file (.yaml, or .urdf for --format urdf)")
    p.add_argument("--hash", help="ur-kinematics: the robot's own calibration hash (calib_<digits>: the 'hash' of the "
                                  "file ur_calibration extracted from it), which UR's driver checks; default: the "
                                  "calibrated URDF's kinematics/hash parameter, else one matching no robot")
    p.add_argument("--force", action="store_true", help="replace an existing output file calib wrote")
    p.set_defaults(func=_cmd_export)


def _cmd_export(args) -> int:
    from .rosexport import export_calibration

    done = export_calibration(args.calibration, args.format, args.out, force=args.force, robot_hash=args.hash)
    for note in done.notes:
        print(f"note: {note}", file=sys.stderr)
    print(f"wrote {args.out}: {done.what}")
    return 0


def _cmd_robots(args) -> int:
    from .robot import known_robots

    for name, path in sorted(known_robots().items()):
        print(f"{name:32s} {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="calib", description="Kinematic calibration of serial robots (Pinocchio).")
    parser.add_argument("--version", action="version", version=f"calib {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("identify", help="identify the errors from measurements, write a calibrated URDF")
    _add_robot_args(p)
    p.add_argument("--data", required=True,
                   help="measurements (.npz: q, joint_names, position or pose; or .csv, see docs/real-data.md); "
                        "a folder: every .npz/.csv in it is one campaign (a fleet), identified in parallel")
    p.add_argument("--out", required=True, help="output folder (calibrated.urdf, result.json; for a fleet, one "
                                                "folder per campaign and fleet.csv)")
    p.add_argument("--jobs", type=_positive_int, help="processes for a fleet (default: the number of cores)")
    p.add_argument("--components", default="xyz", help="measured axes of the instrument, e.g. xy (default xyz)")
    p.add_argument("--fix-base", action="store_true",
                   help="the data are already in the robot base frame: do not identify instrument_T_base")
    p.add_argument("--tool-offset", type=_vector3, help="initial measured point in the tool link frame, x,y,z [m]")
    p.add_argument("--tool-per-session", action="store_true",
                   help="data with a session column/array: every session has its own tool offset too (a different "
                        "probe mount), not only its own instrument frame")
    p.add_argument("--strict", action="store_true", help="refuse joint values outside the URDF limits (default: warn)")
    p.add_argument("--model", choices=["auto", "full", "offsets", "base-tool"], default="auto",
                   help="error model: auto (default: chosen by 5-fold cross-validation), full, offsets, base-tool")
    p.add_argument("--prior", type=_nonneg_float,
                   help="prior strength lambda on the joint errors, (noise / prior std)^2 (default: chosen with "
                        "--model auto, 0 otherwise)")
    p.add_argument("--loss", choices=["linear", "soft_l1", "huber"], default="linear",
                   help="least-squares loss (robust: soft_l1, huber; default linear)")
    p.add_argument("--drop-outliers", action="store_true",
                   help="refit without the poses flagged as outliers (> 4 robust sigma); default: only report them")
    p.add_argument("--units", choices=["m", "mm"], default="m", help="CSV positions and prismatic joints (default m)")
    p.add_argument("--angles", choices=["rad", "deg"], default="rad",
                   help="CSV orientation angles and revolute joints (default rad)")
    _add_reading_args(p, "sniffed, or calib's conventions")
    p.add_argument("--sigma", type=_positive_float,
                   help="position noise of the instrument [m]: the result reports the chi-square per degree of "
                        "freedom against it (per-measurement std columns of a CSV weigh every row instead)")
    p.add_argument("--angular-sigma", type=_nonneg_float,
                   help="orientation noise of pose data [rad] (default: estimated)")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.set_defaults(func=_cmd_identify)

    p = sub.add_parser("sockets", help="ball-in-socket files as they come (one per socket) -> fixed-point .npz")
    _add_robot_args(p)
    p.add_argument("folder", help="a placement folder of socket files (hole_0.csv, ...: joint values, no header), "
                                  "or a folder of such folders")
    p.add_argument("--distance", type=_positive_float,
                   help="known distance [m] between the sockets of one placement (default: none; the scale is then "
                        "held by a convention)")
    p.add_argument("--out", required=True, help="output .npz file (q, joint_names, point_id, distances)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.set_defaults(func=_cmd_sockets)

    p = sub.add_parser("simulate", help="write a synthetic campaign with known errors")
    _add_robot_args(p)
    p.add_argument("--errors", choices=["seed", "random"], default="random",
                   help="seed: the paper's Table 2 (SCARA); random: 1 mm / 1 mrad per component")
    p.add_argument("--poses", type=_pose_count, help="number of random poses (default 50)")
    p.add_argument("--grid", type=_grid, help="full-range grid, counts per chain joint, e.g. 6x6x1")
    p.add_argument("--joints", help="measure exactly these configurations: a plan (.npz with q, joint_names) or a "
                   "CSV of joint columns")
    p.add_argument("--noise", type=_noise, default=0.0, help="instrument noise per axis [m] (default 0)")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="random seed (default 0)")
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("compensate", help="corrected joint commands for targets, by IK on the calibrated model")
    p.add_argument("--calibration", required=True, help="folder written by 'calib identify'")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--targets", help="targets (.npz: position N x 3 [m], instrument frame; optional q, joint_names)")
    g.add_argument("--nominal-joints",
                   help="nominal joint trajectory (.npz: q, joint_names): make the real robot trace its nominal path")
    p.add_argument("--out", required=True, help="output .npz (q, joint_names, converged, residual, iterations)")
    p.add_argument("--urdf", help="nominal URDF (default: urdf_path of result.json), for seeding and --nominal-joints")
    p.add_argument("--trajectory", action="store_true",
                   help="the targets are an ordered path: seed each from the previous solution")
    p.add_argument("--tol", type=_positive_float,
                   help="tolerance on the distance [m] (default: the calibration's noise estimate, at least 1e-10)")
    p.add_argument("--max-iter", type=_positive_int, default=100, help="IK iterations per target (default 100)")
    p.add_argument("--components", help="instrument axes to reach, e.g. xy (default: those the calibration measured)")
    p.add_argument("--session", help="a calibration from several sessions: the session whose instrument frame the "
                                     "targets are in (required then, with --targets)")
    p.add_argument("--strict", action="store_true", help="exit 1 and write nothing if a target is not reached")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.set_defaults(func=_cmd_compensate)

    p = sub.add_parser("report", help="plots and a self-contained HTML report of a calibration on a campaign")
    p.add_argument("--calibration", required=True, help="folder written by 'calib identify'")
    p.add_argument("--data", required=True, help="measurements (.npz or .csv): the campaign or a validation one")
    p.add_argument("--out", required=True, help="output folder (report.html and PNGs)")
    p.add_argument("--urdf", help="nominal URDF (default: the calibration's nominal.urdf, else urdf_path of "
                                  "result.json)")
    p.add_argument("--other-urdf", action="store_true",
                   help="accept a --urdf that is not the calibration's nominal one ('before' is then that robot's)")
    p.add_argument("--units", choices=["m", "mm"],
                   help="CSV positions and prismatic joints (default: as identify read its data, from result.json)")
    p.add_argument("--angles", choices=["rad", "deg"],
                   help="CSV orientation angles and revolute joints (default: as identify read its data)")
    _add_reading_args(p, "as identify read its data")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("plan", help="choose the poses to measure (for the accuracy over targets, or D-optimal) "
                       "and predict the accuracy")
    _add_robot_args(p)
    p.add_argument("--poses", type=_pose_count, required=True, help="poses to plan (to add, with --measured)")
    p.add_argument("--noise", type=_noise, required=True,
                   help="instrument std per axis [m] (laser tracker 10e-6..30e-6, mocap 0.5e-3..2e-3)")
    p.add_argument("--out", required=True, help="output .npz (q, joint_names, predicted accuracy)")
    p.add_argument("--candidates", type=_pose_count, default=20000,
                   help="random candidate configurations (default 20000)")
    p.add_argument("--components", default="xyz", help="measured axes of the instrument, e.g. xy (default xyz)")
    p.add_argument("--fix-base", action="store_true", help="measurements in the robot base frame (instrument known)")
    p.add_argument("--tool-offset", type=_vector3, help="expected measured point in the tool link frame, x,y,z [m]")
    p.add_argument("--home", type=_float_list, help="chain joint values the joint range is around (default mid-range)")
    p.add_argument("--joint-range", type=_float_list,
                   help="half-width of the joint box around --home [rad or m]: one value or one per chain joint")
    p.add_argument("--box", type=_float_list,
                   help="box the measured point must stay in, robot base frame: xmin,ymin,zmin,xmax,ymax,zmax [m]")
    p.add_argument("--instrument", type=_vector3, help="instrument position in the robot base frame, x,y,z [m]")
    p.add_argument("--min-distance", type=_nonneg_float, help="smallest distance from the instrument [m]")
    p.add_argument("--measured",
                   help="poses already measured (.npz with q, joint_names, or CSV joint columns): add the --poses "
                   "that help most; with measured positions, the Jacobians are taken at their identified geometry")
    p.add_argument("--targets", help="where the accuracy is wanted: configurations (.npz with q, joint_names, or "
                   "CSV joint columns) or tool positions in the robot base frame (.npz position, or CSV x, y, z "
                   "[m]); default: random configurations within the joint limits")
    p.add_argument("--criterion", choices=["workspace", "d"],
                   help="workspace: least predicted error over the targets (default with --targets); d: D-optimal "
                   "(default without)")
    p.add_argument("--calibration", help="folder written by 'calib identify': take the Jacobians at its geometry")
    p.add_argument("--workspace", type=_pose_count, default=2000,
                   help="random configurations of the whole workspace (and of the default targets) (default 2000)")
    p.add_argument("--map", help="write a PNG of the predicted error over the targets (needs the plot extra)")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="random seed (default 0)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    p.set_defaults(func=_cmd_plan)

    p = sub.add_parser("demo", help="the main job on the shipped SCARA: simulate the seed campaign, identify, "
                                     "compensate, report, into one folder")
    p.add_argument("--out", default="calib-demo", help="output folder (default calib-demo)")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="random seed (default 0)")
    p.add_argument("--force", action="store_true", help="replace an existing output folder calib wrote")
    p.set_defaults(func=_cmd_demo)
    _add_export(sub)

    p = sub.add_parser("robots", help="list the robots known by name")
    p.set_defaults(func=_cmd_robots)
    return parser


def _terminate(signum, frame):
    raise Terminated


def _value_options(parser: argparse.ArgumentParser) -> set[str]:
    """The option strings of every subcommand that take a value."""
    found = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                found |= _value_options(sub)
        if action.option_strings and action.nargs != 0:
            found |= set(action.option_strings)
    return found


def _negative_values(parser: argparse.ArgumentParser, argv: Sequence[str]) -> list[str]:
    """``--opt -0.03,0.02,0.05`` as ``--opt=-0.03,0.02,0.05`` for an option that takes a value:
    argparse takes a value starting with ``-`` for an option unless it is a single number, so
    negative first values of a list (``--tool-offset``, ``--home``, ``--box``) were refused with
    "expected one argument". No calib option starts with ``-`` and a digit or a point."""
    import re

    takes_value = _value_options(parser)
    out: list[str] = []
    for a in argv:
        if out and out[-1] in takes_value and re.match(r"^-\.?\d", a):
            out[-1] = f"{out[-1]}={a}"
        else:
            out.append(a)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad input or failed calibration, 130
    Ctrl-C, 143 SIGTERM: both leave nothing written)."""
    parser = build_parser()
    args = parser.parse_args(_negative_values(parser, sys.argv[1:] if argv is None else list(argv)))
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)  # clean up like Ctrl-C
    try:
        return args.func(args)
    except CalibError as e:
        from .exceptions import OutputExistsError

        text = e.for_command_line() if isinstance(e, OutputExistsError) else str(e)
        print(f"error: {' '.join(text.splitlines())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; nothing written", file=sys.stderr)
        return 130
    except Terminated:
        print("terminated; nothing written", file=sys.stderr)
        return 143
    except BrokenPipeError:  # stdout closed early (| head): outputs are complete or absent, stay quiet
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        except (OSError, ValueError, AttributeError):
            pass
        return 141
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
