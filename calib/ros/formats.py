"""``calib export``: a calibration in the files ROS users load (see docs/ros.md).

Three formats, each written from the calibration folder's ``calibrated.urdf`` (the corrected joint
origins ``origin_j' = origin_j exp6(x_j)`` as identify wrote them, at full precision):

- ``ur-kinematics``: ur_description's kinematics parameters file (:mod:`calib.ros.urkinematics`), for a
  calibration made on a URDF expanded from its ``ur.urdf.xacro``;
- ``urdf``: the calibrated URDF itself, for ``robot_description`` (robot_state_publisher, MoveIt);
- ``joint-origins``: every calibrated joint's corrected origin, ``<joint>: {parent, child, xyz, rpy}``
  (xyz [m], rpy [rad], URDF convention, in the parent link's frame), for a xacro of one's own;
- ``static-transform``: the instrument frame beside ``calibrated.urdf`` for tf, as a ROS 2 launch file
  (``.launch.py``) of ``tf2_ros``'s ``static_transform_publisher`` holding the equivalent ``ros2 run``
  line: the instrument's pose in the URDF's root link, ``result.json``'s ``instrument_T_base`` inverted
  (one transform per session, ``instrument_<session>``).

What a file cannot hold is said in :attr:`Export.notes`, not dropped: the measured point (in
``result.json`` and the calibrated URDF's ``measured_point`` link) is in neither YAML file; a
joint-space term (``result.json``'s ``joint_terms``) is in none of the three. Files are
written atomically (:func:`calib._util.output.write_file`), marked as calib's, and never over an input or
a file calib did not write.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from ..exceptions import ExportError

#: ``--format`` -> the output file suffixes accepted for it.
FORMATS = {"ur-kinematics": (".yaml", ".yml"), "urdf": (".urdf", ".xml"), "joint-origins": (".yaml", ".yml"),
           "static-transform": (".py",)}
#: The tf frame of the instrument (with sessions, ``instrument_<session>``).
INSTRUMENT_FRAME = "instrument"


@dataclass(frozen=True)
class Export:
    """What :func:`export_calibration` wrote.

    Attributes:
        path: the file written.
        what: one line saying what it holds and how it is loaded.
        notes: one line each: what the file does not hold, where the hash came from.
    """

    path: Path
    what: str
    notes: list[str]
    #: commands the file stands for, to print (``static-transform``: its ``ros2 run`` lines)
    commands: list[str] = field(default_factory=list)


def _header(fmt: str, directory: Path) -> list[str]:
    """The first comment line (:data:`calib._util.output.CSV_MARK` without its ``# ``: calib's mark)."""
    from .. import __version__
    from .._util.output import CSV_MARK

    name = "".join(c if c.isprintable() else "?" for c in directory.name)  # a comment stays one line
    return [f"{CSV_MARK[2:]} {__version__} (calib export --format {fmt}) from the calibration {name}/"]


def _tool_note(cal, directory: Path, fmt: str) -> str:
    r = cal.result
    point = "measured point" if r.n_markers == 1 else f"{r.n_markers} measured points"
    frame = " and frame" if r.measurement == "pose" else ""
    return (f"the {point}{frame} (on link {r.tool!r}) is not in a {fmt} file: it stays in {directory}/result.json "
            f"(tool.*) and as the measured_point link of {directory}/calibrated.urdf")


def _ur_kinematics(cal, directory: Path, out: Path, robot_hash: str | None) -> tuple[str, str, list[str]]:
    from .urkinematics import NO_HASH, kinematics_yaml, ur_origins, urdf_hash

    prefix, origins = ur_origins(cal.robot.urdf_xml, cal.robot.chain_names)
    if robot_hash is not None:
        note = (f"hash {robot_hash} (--hash): UR's driver compares it with the connected robot's own calibration "
                "hash at start-up and logs an error if they differ")
    elif (robot_hash := urdf_hash(cal.robot.urdf_xml)) is not None:
        note = (f"hash {robot_hash}: the calibrated URDF's kinematics/hash parameter (the robot its nominal "
                "description was extracted for); --hash gives another")
    else:
        robot_hash = NO_HASH
        note = (f"hash {NO_HASH!r}: UR's driver will log that the robot's calibration does not match the file (it "
                "compares the hash with the robot's own); give --hash, the 'hash' of the file ur_calibration "
                "extracted from this robot")
    header = _header("ur-kinematics", directory) + [
        f"The calibrated joint origins of the UR arm ({prefix}shoulder_pan_joint ... {prefix}wrist_3_joint), for "
        "ur_description:",
        "  xacro ur.urdf.xacro ur_type:=<the arm's type> kinematics_params:=<this file>",
        "(kinematics_params_file:= in ur_robot_driver's launch files). See calib's docs/ros.md.",
    ]
    what = (f"ur_description kinematics parameters: the calibrated origins of the {len(origins)} joints of "
            f"{prefix}shoulder_pan_joint ... {prefix}wrist_3_joint; xacro ur.urdf.xacro ur_type:=<type> "
            f"kinematics_params:={out}")
    return kinematics_yaml(origins, robot_hash, header), what, [note]


def _joint_origins(cal, directory: Path) -> tuple[str, str]:
    from .urkinematics import joint_link, joint_origin
    from .yamltext import yaml_key, yaml_list, yaml_string

    joints = {j.get("name"): j for j in ET.fromstring(cal.robot.urdf_xml).findall("joint")}
    lines = [f"# {h}" for h in _header("joint-origins", directory) + [
        "The corrected <origin> of every calibrated joint: xyz [m], rpy [rad] (URDF: R = Rz(yaw) Ry(pitch) Rx(roll)),",
        "the joint frame in its parent link's frame."]]
    for name in cal.robot.chain_names:
        j = joints[name]
        xyz, rpy = joint_origin(j)
        lines += [f"{yaml_key(name)}:", f"  parent: {yaml_string(joint_link(j, 'parent'))}",
                  f"  child: {yaml_string(joint_link(j, 'child'))}", f"  xyz: {yaml_list(xyz)}",
                  f"  rpy: {yaml_list(rpy)}"]
    what = f"the corrected origins of {len(cal.robot.chain)} joints ({', '.join(cal.robot.chain_names)})"
    return "\n".join(lines) + "\n", what


def static_transform_arguments(cal) -> list[tuple[str, list[str]]]:
    """Per session of the calibration (one without sessions), its tf child frame and the arguments of
    ``static_transform_publisher``: ``--x --y --z`` [m] and ``--qx --qy --qz --qw`` (Eigen's order, scalar
    last) of the instrument in the URDF's root link, ``base_T_instrument = instrument_T_base^-1`` with
    ``instrument_T_base`` the frame of ``calibrated.urdf``, 17 significant digits; ``--frame-id`` the root
    link, ``--child-frame-id`` the instrument: ``instrument``, or for a camera fixed in the world (camera
    data, eye to hand) its optical frame ``camera_optical_frame`` (REP 103; result.json's
    ``camera.base_T_camera``)."""
    import pinocchio as pin

    from ..calibration import CAMERA_LINK

    r = cal.result
    instrument = CAMERA_LINK if r.camera and r.camera.get("mount") == "eye-to-hand" else INSTRUMENT_FRAME
    names = [s["name"] for s in r.sessions or []] or [None]
    root = _root_link(cal.robot.urdf_xml)
    out = []
    for name in names:
        M = r.instrument_T_base_se3(name).inverse()  # base_T_instrument: the instrument in the base frame
        values = [*M.translation, *pin.Quaternion(M.rotation).coeffs()]
        child = instrument if len(names) == 1 else f"{instrument}_{_frame_name(name)}"
        args = [a for k, v in zip(("x", "y", "z", "qx", "qy", "qz", "qw"), values, strict=True)
                for a in (f"--{k}", f"{float(v):.17g}")]
        out.append((child, [*args, "--frame-id", root, "--child-frame-id", child]))
    return out


def _root_link(urdf_xml: str) -> str:
    """The URDF's root link: the one no joint has as its child."""
    root = ET.fromstring(urdf_xml)
    children = {j.find("child").get("link") for j in root.findall("joint") if j.find("child") is not None}
    return next(link.get("name") for link in root.findall("link") if link.get("name") not in children)


def _frame_name(session: str) -> str:
    """A session's name as a tf frame id: letters, digits and ``_``."""
    return "".join(c if c.isalnum() or c == "_" else "_" for c in str(session))


def _static_transform(cal, directory: Path) -> tuple[str, str, list[str]]:
    frames = static_transform_arguments(cal)
    lines = [f"# {h}" for h in _header("static-transform", directory) + [
        "The instrument frame beside calibrated.urdf, for tf: the instrument's pose in the URDF's root link",
        "(result.json's instrument_T_base inverted; x y z [m], quaternion qx qy qz qw). As one command:"]]
    lines += [f"#   ros2 run tf2_ros static_transform_publisher {' '.join(args)}" for _, args in frames]
    lines += ["# As a launch file: ros2 launch <this file>, or include it in yours. See calib's docs/ros.md.",
              "from launch import LaunchDescription", "from launch_ros.actions import Node", "", "",
              "def generate_launch_description():", "    return LaunchDescription(["]
    for child, args in frames:
        lines += [f'        Node(package="tf2_ros", executable="static_transform_publisher", name="calib_{child}",',
                  f"             arguments={args!r}),"]
    lines += ["    ])"]
    what = (f"a ROS 2 launch file of tf2_ros's static_transform_publisher: {len(frames)} instrument frame(s) in "
            f"{frames[0][1][-3]} ({', '.join(c for c, _ in frames)})")
    notes = []
    if cal.result.joint_terms:
        notes.append("the transform is the one that goes with calibrated.urdf (result.json's instrument_T_base), not "
                     "the model's own with its joint-space terms (instrument_T_base_with_terms)")
    return "\n".join(lines) + "\n", what, notes


def _urdf(cal) -> tuple[str, str]:
    from .. import __version__
    from .._util.output import XML_MARK

    body = cal.robot.urdf_xml.lstrip()
    if body.startswith("<?xml"):  # calib's own declaration goes first, with the mark after it
        body = body[body.index("?>") + 2:].lstrip("\n")
    # (no "--" inside an XML comment)
    text = f"{XML_MARK} {__version__} (calib export, format urdf): the calibrated URDF -->\n{body}"
    return text, "the calibrated URDF (robot_description: robot_state_publisher, MoveIt)"


def export_calibration(directory: str | Path, fmt: str, out: str | Path, *, force: bool = False,
                       robot_hash: str | None = None) -> Export:
    """Write the calibration of folder ``directory`` as ``fmt`` (a key of :data:`FORMATS`) to ``out``.

    Args:
        directory: a folder written by ``calib identify`` (:func:`calib.load_calibration`).
        fmt: ``"ur-kinematics"``, ``"urdf"``, ``"joint-origins"`` or ``"static-transform"`` (see the module
            docstring).
        out: the output file (``.yaml``/``.yml``, ``.urdf``/``.xml`` for ``urdf``, ``.py`` (``x.launch.py``)
            for ``static-transform``).
        force: replace an existing ``out`` that calib wrote.
        robot_hash: ``ur-kinematics`` only: the robot's own calibration hash (``calib_`` and digits).

    Raises:
        ExportError: unknown format, ``robot_hash`` for another format or not of UR's form, a suffix
            that is not the format's, a robot the format cannot describe.
        InputFileError: the calibration folder cannot be read.
        OutputExistsError, OutputError: see :func:`calib._util.output.check_output_path`.
    """
    from .._util.output import check_output_path, sign_text, write_file
    from ..calibration import load_calibration
    from .urkinematics import check_hash

    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r}; formats: {', '.join(FORMATS)}")
    if robot_hash is not None:
        if fmt != "ur-kinematics":
            raise ExportError(f"--hash applies to --format ur-kinematics, not {fmt}")
        check_hash(robot_hash)
    if Path(out).suffix.lower() not in FORMATS[fmt]:
        raise ExportError(f"{out}: --format {fmt} writes a {' or '.join(FORMATS[fmt])} file; give such a name")
    directory = Path(directory)
    cal = load_calibration(directory)
    notes = []  # the file's text first: a robot the format cannot describe is said before the output's state
    if fmt == "ur-kinematics":
        text, what, notes = _ur_kinematics(cal, directory, Path(out), robot_hash)
    elif fmt == "joint-origins":
        text, what = _joint_origins(cal, directory)
    elif fmt == "static-transform":
        text, what, notes = _static_transform(cal, directory)
    else:
        text, what = _urdf(cal)
    if fmt in ("ur-kinematics", "joint-origins"):
        notes.append(_tool_note(cal, directory, fmt))
    r = cal.result
    if r.joint_terms and fmt != "static-transform":  # no URDF or YAML of joint origins holds joint-space terms
        alone = "" if r.rms_after_urdf is None else (f", {1e3 * r.rms_after_urdf:.3f} mm RMS on the campaign against "
                                                     f"{1e3 * r.rms_after:.3f} mm with the terms")
        notes.append(f"the calibration's {len(r.joint_terms)} joint-space term(s) are not in a {fmt} file: it gives "
                     f"the geometric robot of calibrated.urdf, the closest to the model with the terms{alone} "
                     f"(the terms stay in {directory}/result.json)")
    # the nominal URDF is an input too
    check_output_path(out, [directory, cal.result.urdf_path, cal.nominal_path], force=force, kind=fmt)
    signed = sign_text(text, kind=fmt)  # the mark holds a digest of the rest: a user's edited copy is not calib's
    write_file(out, lambda tmp: tmp.write_text(signed, encoding="utf-8"), force=force, kind=fmt)
    commands = [f"ros2 run tf2_ros static_transform_publisher {' '.join(args)}"
                for _, args in static_transform_arguments(cal)] if fmt == "static-transform" else []
    return Export(path=Path(out), what=what, notes=notes, commands=commands)
