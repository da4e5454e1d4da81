"""The command line's commands: each parses nothing (:mod:`calib.cli.parser` did), calls the Python
API and prints. Imports are local to each command: ``calib --help`` loads no numerical stack."""

from __future__ import annotations

import os
import sys

from ..exceptions import CalibError
from .args import length, load_robot_of, note_ignored, reading_options, robot_file


def cmd_simulate(args) -> int:
    from .._util.files import check_input_file
    from .._util.output import check_output_path
    from ..data.npz import save_measurements
    from ..exceptions import DataError
    from ..simulation.campaigns import simulate

    if args.camera or args.images:  # a camera campaign: images rendered (calib.simulation.rendering)
        from .camera import simulate_images

        return simulate_images(args)
    from .camera import BOARD_OPTIONS

    given = [f"--{k.replace('_', '-')}" for k in BOARD_OPTIONS if getattr(args, k) is not None]
    if given:
        raise DataError(f"{', '.join(given)} describe the board of a camera campaign: give --camera and --images too")
    if args.out is None:
        raise DataError("give --out meas.npz (or, for a camera campaign, --camera camera.yaml and --images FOLDER)")
    if str(args.out).endswith(("/", os.sep)):  # it wrote a file named like the folder
        from ..exceptions import OutputError

        raise OutputError(args.out, "names a folder; simulate writes one file: give a file name (.npz, or .csv)")
    check_output_path(args.out, [robot_file(args), args.joints], force=args.force, kind="campaign")
    if args.joints and (args.poses is not None or args.grid is not None):
        raise DataError("--joints gives the configurations: leave out --poses and --grid")
    from ..model.jointterms import check_gravity, gravity_warnings

    gravity = None if args.gravity is None else check_gravity(args.gravity, args.any_gravity)
    robot = load_robot_of(args)
    joints = None
    if args.joints:
        from ..planning.targets import chain_values, check_limits, read_targets

        tf = read_targets(check_input_file(args.joints), robot)
        if tf.q is None:
            raise DataError(f"{args.joints}: --joints needs joint values (q and joint_names, or joint columns), "
                            "not positions")
        joints = check_limits(robot, chain_values(robot, tf.joint_names, tf.q), "pose")
    meas = simulate(robot, 50 if args.poses is None else args.poses, errors=args.errors, noise=args.noise,
                    seed=args.seed, grid=args.grid, joints=joints, compliance=args.compliance,
                    harmonics=args.harmonics, payload=args.payload, payload_range=args.payload_range,
                    gravity=gravity)
    save_measurements(args.out, meas, force=args.force)
    for w in gravity_warnings(gravity):
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {args.out}: {len(meas)} poses of {robot.name} (tool {robot.tool})"
          + (f" at the configurations of {args.joints}" if args.joints else "")
          + f", errors {args.errors}, noise {args.noise * 1e6:g} um, seed {args.seed}" + _terms_summary(args))
    return 0


def cmd_images(args) -> int:
    from .camera import images

    return images(args)


def _terms_summary(args) -> str:
    """What ``calib simulate``'s joint-space truth was: compliance, harmonics, payload, gravity."""
    parts = []
    if args.compliance:
        parts.append("compliance " + ", ".join(f"{j} {v:g}" for j, v in args.compliance.items()) + " rad/(N m)")
    if args.harmonics is not None:
        parts.append(f"harmonics of amplitude {args.harmonics:g} rad")
    if args.payload is not None or args.payload_range is not None:
        lo, hi = args.payload_range or (args.payload[0], args.payload[0])
        mass = f"{lo:g}" if lo == hi else f"{lo:g} .. {hi:g}"
        com = ", ".join(f"{v:g}" for v in (args.payload[1:] if args.payload is not None else (0, 0, 0)))
        parts.append(f"payload {mass} kg at ({com}) m")
    if args.gravity is not None:
        parts.append("gravity " + ",".join(f"{v:g}" for v in args.gravity) + " m/s^2")
    return "".join(f", {p}" for p in parts)


def cmd_identify(args) -> int:
    from pathlib import Path

    if Path(args.data).is_dir():
        return cmd_fleet(args)
    from .._util.files import check_input_file
    from .._util.output import check_output_path
    from .._util.progress import stage
    from ..calibration import save_calibration
    from ..data.npz import load_measurements
    from ..identification.checked import identify_checked
    from ..report.text import summary

    check_output_path(args.out, [args.data, args.columns, robot_file(args)], force=args.force, folder=True,
                      kind="calibration")
    robot = load_robot_of(args)
    reading = {"units": args.units, "angles": args.angles, **reading_options(args)}
    with stage(f"reading {args.data}"):
        meas = load_measurements(check_input_file(args.data), robot=robot, **reading)
    try:
        result = identify_checked(robot, meas, warn=lambda w: print(w, file=sys.stderr), **identify_options(args))
    except CalibError as e:  # a refusal stays one line: what was ignored may explain it (a misspelt joint)
        if not meas.ignored_columns:
            raise
        raise CalibError(f"{e} (note: ignored columns {', '.join(meas.ignored_columns)}: neither measurements nor "
                         "joints of the robot)") from e
    note_ignored(meas)
    result.data_options = reading
    with stage(f"writing {args.out}"):
        save_calibration(args.out, robot, result, force=args.force)
    if result.model_selection:
        from ..identification.selection.choice import Selection

        print(Selection.from_dict(result.model_selection).table(pixels=result.measurement == "corners") + "\n")
    print(summary(result))
    print(f"\nwrote {args.out}/calibrated.urdf and {args.out}/result.json")
    return 0


def identify_options(args) -> dict:
    """The :func:`calib.identification.identify_checked` keywords of ``calib identify`` (one campaign or a
    fleet)."""
    return {"strict": args.strict, "components": args.components, "fix_base": args.fix_base,
            "tool_offset": args.tool_offset, "model": args.model, "prior": args.prior, "loss": args.loss,
            "drop_outliers": args.drop_outliers, "angular_sigma": args.angular_sigma, "position_sigma": args.sigma,
            "tool_per_session": args.tool_per_session, "terms": args.terms, "payload": args.payload,
            "gravity": args.gravity, "any_gravity": args.any_gravity,
            **({"refine_intrinsics": args.refine_intrinsics} if args.refine_intrinsics else {})}


def cmd_fleet(args) -> int:
    """``calib identify --data FOLDER``: every campaign of the folder, in ``--jobs`` processes."""
    from .._util.output import check_output_path
    from .fleet import SUMMARY, campaign_files, identify_fleet, table

    files = campaign_files(args.data)
    check_output_path(args.out, [args.data, *files, args.columns, robot_file(args)], force=args.force, folder=True,
                      kind="fleet")
    robot = load_robot_of(args)  # refuse a bad URDF or tool once, before any work
    source = {"urdf": args.urdf, "tool": robot.tool} if args.urdf else {"robot": args.robot, "tool": robot.tool}
    options = {"units": args.units, "angles": args.angles, **reading_options(args), **identify_options(args)}
    rows = identify_fleet(source, args.data, args.out, options, jobs=args.jobs, force=args.force)
    print(table(rows))
    failed = [r for r in rows if r.status != "ok"]
    print(f"\nwrote {args.out}/: {len(rows) - len(failed)} calibration folder(s) and {SUMMARY}")
    if failed:
        print(f"error: {len(failed)} of {len(rows)} campaigns failed (see {args.out}/{SUMMARY})", file=sys.stderr)
        return 1
    return 0


def cmd_sockets(args) -> int:
    from .._util.output import check_output_path
    from ..data.npz import save_measurements
    from ..data.sockets import load_sockets
    from ..exceptions import DataError
    from ..identification.diagnosis import MAX_DISTANCE_REACH

    check_output_path(args.out, [robot_file(args)], force=args.force, kind="campaign")
    robot = load_robot_of(args)
    if args.distance is not None and args.distance > MAX_DISTANCE_REACH * robot.reach:
        raise DataError(f"--distance {args.distance:g} m is more than twice the robot's reach ({robot.reach:.3g} m): "
                        "millimetres given for metres? give the distance in metres")
    meas = load_sockets(args.folder, robot.chain_names, args.distance)
    save_measurements(args.out, meas, force=args.force)
    n_d = 0 if meas.distances is None else len(meas.distances)
    print(f"wrote {args.out}: {len(meas)} configurations, {len(set(meas.point_id.tolist()))} fixed points, "
          f"{n_d} known distances")
    return 0


def cmd_compensate(args) -> int:
    from pathlib import Path

    from .._util.output import check_output_path
    from ..calibration import load_calibration
    from ..compensation.correction import compensate, nominal_targets
    from ..compensation.files import load_joint_targets
    from ..exceptions import DataError, InputFileError, OutputError

    if Path(args.out).suffix.lower() == ".csv":
        raise OutputError(args.out, "compensate writes an .npz (q, joint_names, converged, residual, ...); "
                          "give a .npz name")
    inputs = [args.calibration, args.targets, args.nominal_joints, args.urdf]
    cal = load_calibration(args.calibration)  # first: its nominal URDF is an input too
    check_output_path(args.out, [*inputs, cal.result.urdf_path, cal.nominal_path], force=args.force, kind="commands")
    nominal = cal.nominal(args.urdf)
    if args.nominal_joints:
        if args.session is not None:
            raise DataError("--session applies to --targets: the targets of --nominal-joints are the nominal model's, "
                            "in the calibration's (first session's) instrument frame; leave --session out")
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
    payload = _compensation_payload(args, cal)
    res = compensate(cal, targets, q_seed=q, joint_names=names, nominal=nominal, trajectory=trajectory,
                     tol=args.tol, max_iter=args.max_iter, components=args.components,
                     session=None if args.nominal_joints else args.session, payload=payload)
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(res.report())
    if args.strict and not res.all_converged:
        print(f"error: {len(res.failed)} target(s) not reached (--strict); nothing written", file=sys.stderr)
        return 1
    res.save(args.out, force=args.force)
    print(f"wrote {args.out}: {len(res)} commands for {', '.join(res.joint_names)}")
    return 0


def _compensation_payload(args, cal):
    """The payload of ``calib compensate``: ``--payload``, else the targets' (or nominal joints')
    ``payload`` array or columns; what it changes said.

    Raises:
        DataError: both ``--payload`` and a payload in the file.
    """
    from ..compensation.files import load_target_payload
    from ..exceptions import DataError
    from ..model.jointterms import COMPLIANCE

    source = args.nominal_joints or args.targets
    given, misnamed = load_target_payload(source)
    if misnamed:
        print(f"warning: {source}: ignored array(s) {', '.join(misnamed)}: the payload is read from the array "
              "'payload' (N x 4: mass [kg], centre of mass x, y, z [m] in the tool link's frame)", file=sys.stderr)
    if args.payload is not None and given is not None:
        raise DataError(f"{source} holds a payload per target and --payload is given too, which would replace it; "
                        "leave out one of the two")
    payload = args.payload if args.payload is not None else given
    if payload is not None and not any(t["term"] == COMPLIANCE for t in cal.result.joint_terms):
        has = "joint-space terms without a compliance" if cal.result.joint_terms else "no joint-space terms"
        print(f"note: --payload / the targets' payload change nothing: the calibration has no compliance ({has})",
              file=sys.stderr)
    return payload


def cmd_report(args) -> int:
    from pathlib import Path

    import numpy as np

    from .._util.output import check_output_path
    from ..calibration import load_calibration
    from ..report.page import PLOTS, write_report

    inputs = [args.calibration, args.data, args.urdf, args.columns]
    cal = load_calibration(args.calibration)  # first: its nominal URDF is an input too
    if cal.result.measurement == "corners":  # a camera calibration: reprojection errors [px]
        from .camera import report

        return report(args)
    check_output_path(args.out, [*inputs, cal.result.urdf_path, cal.nominal_path], force=args.force, folder=True,
                      kind="report")
    d = write_report(args.out, args.calibration, args.data, urdf=args.urdf, force=args.force,
                     units=args.units, angles=args.angles, reading=reading_options(args), other_urdf=args.other_urdf)
    note_ignored(d.measurements)
    for w in d.warnings:
        print(f"warning: {w}", file=sys.stderr)
    nb, na = d.pose_norm(d.error_before), d.pose_norm(d.error_after)  # per pose, as identify reports
    points = (f" ({len(d.measured)} points, {d.n_markers} markers; per pose the RMS over its markers)"
              if d.n_markers > 1 else "")
    print(f"{len(d.measurements)} poses{points}: error RMS before {length(np.sqrt(np.mean(nb**2)))}, "
          f"after {length(np.sqrt(np.mean(na**2)))} (max {length(float(na.max()))})")
    if d.rotation_before is not None:
        print(f"orientation error RMS before {1e3 * np.sqrt(np.mean(d.rotation_before**2)):.4g} mrad, "
              f"after {1e3 * np.sqrt(np.mean(d.rotation_after**2)):.4g} mrad")
    if d.urdf_alone is not None:
        nu = d.pose_norm(d.urdf_alone - d.measured)
        print(f"with its {len(cal.result.joint_terms)} joint-space terms; calibrated.urdf alone: error RMS "
              f"{length(np.sqrt(np.mean(nu**2)))}")
    drawn = [f"{n}.png" for n in PLOTS if (Path(args.out) / f"{n}.png").is_file()]
    print(f"wrote {args.out}/report.html and {', '.join(drawn)}")
    return 0


def cmd_verify(args) -> int:
    """``calib verify``: exit 0 when the calibration holds, 1 when it changed (as ``diff``), 2 on bad input."""
    from .._util.output import check_output_path
    from ..calibration import load_calibration
    from ..verification.check import verify
    from ..verification.files import read_check, write_verification
    from ..verification.text import verification_summary

    cal = load_calibration(args.calibration)  # first: its nominal URDF is an input too
    check_output_path(args.out, [args.calibration, args.data, args.columns, cal.result.urdf_path, cal.nominal_path],
                      force=args.force, folder=True, kind="verification")
    meas = read_check(cal, args.data, args.units, args.angles, reading_options(args))
    note_ignored(meas)
    v = verify(cal, meas, same_instrument=args.same_instrument, payload=args.payload)
    write_verification(args.out, v, str(args.calibration), force=args.force)
    print(verification_summary(v, f"{args.calibration}/"))
    print(f"wrote {args.out}/verify.json, {args.out}/verify.csv and {args.out}/verify.svg")
    return 0 if v.holds else 1


#: ``plan --measured``: a campaign whose fit leaves a noise estimate beyond this many times ``--noise``
#: is not fitted by the model (the Cramér-Rao prediction assumes it is).
MISFIT = 3.0


def _plan_geometry(args, robot):
    """Where ``calib plan`` takes its Jacobians (``--calibration``, else the identified geometry of
    a ``--measured`` campaign with measured positions, else None: the nominal one), and the chain
    joint values already measured (None without ``--measured``)."""
    from .._util.files import check_input_file
    from ..exceptions import DataError
    from ..planning.design import Geometry
    from ..planning.targets import chain_values, read_targets

    geometry = None
    if args.calibration:
        from ..calibration import load_calibration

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
        from ..data.npz import load_measurements
        from ..identification.checked import identify_checked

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
            if result.noise_estimate > MISFIT * args.noise:
                print(f"warning: the identified model misses {args.measured} by {length(result.rms_after)} RMS (noise "
                      f"estimate {length(result.noise_estimate)}), more than {MISFIT:g} times --noise "
                      f"{length(args.noise)}: the model does not fit these data (unmodelled errors, outliers, or a "
                      "larger noise), and the predicted accuracy, which assumes it does, is optimistic; give the "
                      "noise the campaign shows, or find what the model misses", file=sys.stderr)
            return Geometry.from_result(robot, result, f"the identified geometry of {args.measured} (calib identify "
                                        f"--model full: {len(meas)} poses, RMS after "
                                        f"{length(result.rms_after)})"), measured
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
    from .._util.files import check_input_file
    from ..planning.targets import chain_values, read_targets

    tf = read_targets(check_input_file(args.targets), robot)
    if tf.ignored:
        print(f"note: ignored columns {', '.join(tf.ignored)} of {args.targets} (neither joints nor x, y, z)",
              file=sys.stderr)
    if tf.q is not None:
        return chain_values(robot, tf.joint_names, tf.q), None
    return None, tf.position


def cmd_plan(args) -> int:
    from pathlib import Path

    from .._util.output import check_output_path
    from ..exceptions import DataError, OutputError
    from ..planning.design import Constraints
    from ..planning.plan import plan_poses

    if Path(args.out).suffix.lower() == ".csv":  # it wrote an npz under the .csv name
        raise OutputError(args.out, "plan writes an .npz (q, joint_names, the prediction); give a .npz name")
    if args.map and Path(args.map).suffix.lower() != ".png":  # it wrote PNG bytes under any name
        raise OutputError(args.map, "--map writes a PNG image; give a .png name")
    inputs = [robot_file(args), args.measured, args.targets, args.calibration]
    check_output_path(args.out, inputs, force=args.force, kind="plan")
    if args.map:
        check_output_path(args.map, [*inputs, args.out], force=args.force, kind="map")
    if args.box is not None and args.box.shape != (6,):
        raise DataError(f"--box needs 6 values xmin,ymin,zmin,xmax,ymax,zmax [m], got {args.box.size}")
    if args.min_distance and args.instrument is None:
        raise DataError("--min-distance needs --instrument x,y,z (the instrument in the robot base frame [m])")
    robot = load_robot_of(args)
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
        from .._util.output import png_mark, write_file
        from ..report.page import plot_accuracy_map

        png = plot_accuracy_map(plan.accuracy, f"{robot.name}: predicted error over the targets, {len(plan.q)} "
                                "planned poses", poses=plan.pose_points, label="planned poses")
        write_file(args.map, lambda tmp: tmp.write_bytes(png_mark(png, kind="map")), force=args.force, kind="map")
    plan.save(args.out, force=args.force)
    print(f"wrote {args.out}" + (f" and {args.map}" if args.map else ""))
    return 0


def cmd_demo(args) -> int:
    from .demo import run_demo

    for line in run_demo(args.out, force=args.force, seed=args.seed):
        print(line)
    return 0


def cmd_export(args) -> int:
    from ..ros.formats import export_calibration

    done = export_calibration(args.calibration, args.format, args.out, force=args.force, robot_hash=args.hash)
    for note in done.notes:
        print(f"note: {note}", file=sys.stderr)
    print(f"wrote {args.out}: {done.what}")
    for line in done.commands:
        print(line)
    return 0


def cmd_robots(args) -> int:
    from ..robot import known_robots

    for name, path in sorted(known_robots().items()):
        print(f"{name:32s} {path}")
    return 0
