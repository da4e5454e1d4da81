"""ur_description's kinematics parameters file: a calibrated UR arm where ROS users load it.

Universal Robots' ROS 2 description builds its URDF from ``urdf/ur.urdf.xacro`` and a *kinematics
parameters file* (``kinematics_params:=FILE``; ``kinematics_params_file:=`` in ur_robot_driver's launch
files). ``urdf/ur_macro.xacro`` writes each of the six joints' URDF ``<origin>`` from one entry of it,
``xyz="x y z" rpy="roll pitch yaw"`` (URDF convention: the child frame in the parent link's frame,
``R = Rz(yaw) Ry(pitch) Rx(roll)``):

    shoulder -> shoulder_pan_joint (base_link_inertia -> shoulder_link)
    upper_arm -> shoulder_lift_joint (shoulder_link -> upper_arm_link)
    forearm -> elbow_joint (upper_arm_link -> forearm_link)
    wrist_1, wrist_2, wrist_3 -> wrist_1_joint, wrist_2_joint, wrist_3_joint (... -> wrist_3_link)

and places the rest of the chain from ``base_link`` to ``tool0`` itself, whatever the file says:
``base_link -> base_link_inertia`` (rpy 0 0 pi), ``wrist_3_link -> flange`` (0 -pi/2 -pi/2),
``flange -> tool0`` (pi/2 0 pi/2). Every joint axis is z. calib's calibrated URDF changes only the
chain's joint origins (``origin_j' = origin_j exp6(x_j)``), so for a URDF expanded from that xacro
the file holding the corrected origins' xyz/rpy (as written in ``calibrated.urdf``, at full precision)
gives the calibrated robot back exactly, provided those fixed joints are still the macro's: checked
here, with the joint names, links and axes, before anything is written.

The file's ``hash`` is not a checksum of its numbers: ur_calibration writes there the connected
robot's own calibration hash (``"calib_"`` + ``std::hash`` of the DH parameters the controller
reports), and UR's driver (the ``kinematics/hash`` hardware parameter of its ros2_control xacro)
compares it with the robot's at start-up and only logs an error when they differ ("The calibration
parameters of the connected robot don't match the ones from the given kinematics config file").
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from ..exceptions import ExportError
from .yamltext import yaml_float, yaml_string

#: Kinematics file entry -> (URDF joint, parent link, child link), before the ``tf_prefix``.
SEGMENTS = (
    ("shoulder", "shoulder_pan_joint", "base_link_inertia", "shoulder_link"),
    ("upper_arm", "shoulder_lift_joint", "shoulder_link", "upper_arm_link"),
    ("forearm", "elbow_joint", "upper_arm_link", "forearm_link"),
    ("wrist_1", "wrist_1_joint", "forearm_link", "wrist_1_link"),
    ("wrist_2", "wrist_2_joint", "wrist_1_link", "wrist_2_link"),
    ("wrist_3", "wrist_3_joint", "wrist_2_link", "wrist_3_link"),
)
#: The fixed joints ``ur_macro.xacro`` places on the chain from base_link to tool0: (joint, parent,
#: child, rpy [rad]); their xyz is 0.
FIXED = (
    ("base_link-base_link_inertia", "base_link", "base_link_inertia", (0.0, 0.0, np.pi)),
    ("wrist_3-flange", "wrist_3_link", "flange", (0.0, -np.pi / 2, -np.pi / 2)),
    ("flange-tool0", "flange", "tool0", (np.pi / 2, 0.0, np.pi / 2)),
)
#: A fixed joint of the macro may differ from its value by this much [m, rad] (URDFs write pi to 16 digits).
FIXED_TOL = 1e-9
#: What UR's driver computes as a robot's calibration hash (``KinematicsInfo::toHash``).
HASH_FORM = re.compile(r"calib_[0-9]{1,20}\Z")  # std::hash of the DH parameters: a 64-bit size_t
#: The ``hash`` written when the robot's is not known: it matches no robot, so UR's driver logs that
#: the file is not the connected robot's calibration.
NO_HASH = "none: calib export was not given the robot's --hash"

_EXPECTED = ("expected a URDF expanded from ur_description's urdf/ur.urdf.xacro (ROS 2; example-robot-data's "
             "and ROS 1's UR URDFs have other link frames); --format urdf or joint-origins export any robot")


def joint_origin(joint: ET.Element) -> tuple[list[float], list[float]]:
    """The joint's URDF origin as written: xyz [m] and rpy [rad] (absent: zeros).

    Raises:
        ExportError: not three finite numbers each.
    """
    origin = joint.find("origin")
    out = []
    for key in ("xyz", "rpy"):
        text = "0 0 0" if origin is None else origin.get(key, "0 0 0")
        try:
            v = [float(c) for c in text.split()]
        except ValueError:
            v = []
        if len(v) != 3 or not all(np.isfinite(v)):
            raise ExportError(f"joint {joint.get('name')!r}: origin {key}={text!r} is not three finite numbers")
        out.append(v)
    return out[0], out[1]


def joint_link(joint: ET.Element, tag: str) -> str | None:
    """The ``link`` of the joint's ``<parent>`` or ``<child>`` (``tag``), or None."""
    elem = joint.find(tag)
    return None if elem is None else elem.get("link")


def _joint(joints: dict[str, ET.Element], name: str, parent: str, child: str, types: tuple[str, ...]) -> ET.Element:
    """The joint ``name``, refused unless it joins ``parent`` to ``child`` with one of ``types``."""
    if name not in joints:
        raise ExportError(f"the calibrated URDF has no joint {name!r}; {_EXPECTED}")
    j = joints[name]
    got = (j.get("type"), joint_link(j, "parent"), joint_link(j, "child"))
    if got[0] not in types or got[1:] != (parent, child):
        raise ExportError(f"joint {name!r} is a {got[0]} joint from {got[1]!r} to {got[2]!r}, not a {types[0]} joint "
                          f"from {parent!r} to {child!r}; {_EXPECTED}")
    return j


def ur_origins(urdf_xml: str, chain: list[str]) -> tuple[str, dict[str, tuple[list[float], list[float]]]]:
    """The six joint origins of a UR arm of ur_description, by kinematics file entry.

    Args:
        urdf_xml: the calibrated URDF's text.
        chain: the calibrated joints (root to tool); each must be one of the arm's six.

    Returns:
        The arm's ``tf_prefix`` and ``{entry: (xyz [m], rpy [rad])}`` for shoulder ... wrist_3, as
        written in the URDF.

    Raises:
        ExportError: not a UR arm of ur_description (names, links, joint types, axes, the macro's
            fixed joints), or a calibrated joint the file cannot hold.
    """
    root = ET.fromstring(urdf_xml)
    joints = {j.get("name"): j for j in root.findall("joint")}
    first = [n for n in chain if n.endswith("shoulder_pan_joint")]
    if not first:
        raise ExportError(f"the calibrated chain ({', '.join(chain)}) has no joint named like shoulder_pan_joint: not "
                          f"a UR arm; {_EXPECTED}")
    prefix = first[0][: -len("shoulder_pan_joint")]
    names = [prefix + s[1] for s in SEGMENTS]
    other = [n for n in chain if n not in names]
    if other:
        raise ExportError(f"joint {other[0]!r} is calibrated but is not one of the UR arm's six ({', '.join(names)}): "
                          "a kinematics file cannot hold it; --format urdf or joint-origins export it")
    origins = {}
    for entry, name, parent, child in SEGMENTS:
        types = ("revolute", "continuous") if entry == "wrist_3" else ("revolute",)
        j = _joint(joints, prefix + name, prefix + parent, prefix + child, types)
        axis = j.find("axis")
        text = "1 0 0" if axis is None else axis.get("xyz", "1 0 0")  # the URDF default axis is x
        try:
            ok = np.allclose([float(c) for c in text.split()], [0, 0, 1], rtol=0, atol=1e-12)
        except ValueError:
            ok = False
        if not ok:
            raise ExportError(f"joint {prefix + name!r} turns about {text!r}, not about z (0 0 1); {_EXPECTED}")
        origins[entry] = joint_origin(j)
    for name, parent, child, rpy in FIXED:
        j = _joint(joints, prefix + name, prefix + parent, prefix + child, ("fixed",))
        xyz, got = joint_origin(j)
        err = pin.log6(pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.zeros(3)).inverse()
                       * pin.SE3(pin.rpy.rpyToMatrix(*got), np.array(xyz))).vector
        if np.abs(err).max() > FIXED_TOL:
            raise ExportError(f"fixed joint {prefix + name!r} has origin xyz {xyz}, rpy {got}, not ur_macro.xacro's "
                              f"(0 0 0, {' '.join(f'{v:.6g}' for v in rpy)}): the xacro would place {prefix}tool0 "
                              "elsewhere")
    return prefix, origins


def urdf_hash(urdf_xml: str) -> str | None:
    """The ``kinematics/hash`` hardware parameter of a URDF expanded from ur_robot_driver's xacro
    (its ros2_control block: the hash of the kinematics file it was expanded with), if it has one."""
    params = ET.fromstring(urdf_xml).iter("param")
    hashes = {(p.text or "").strip() for p in params if p.get("name") == "kinematics/hash"}
    hashes = {h for h in hashes if HASH_FORM.match(h)}
    return hashes.pop() if len(hashes) == 1 else None


def check_hash(robot_hash: str) -> str:
    """``robot_hash`` if it has the form of UR's calibration hash (``calib_`` and digits).

    Raises:
        ExportError: another form (UR's driver would never find it equal to the robot's).
    """
    if not HASH_FORM.match(robot_hash) or int(robot_hash[6:]) >= 2**64:
        raise ExportError(f"--hash {robot_hash!r}: expected a UR robot's calibration hash, calib_ followed by at most "
                          "20 digits (a 64-bit std::hash: the 'hash' line of the file ur_calibration extracted from "
                          "the robot)")
    return robot_hash


def kinematics_yaml(origins: dict[str, tuple[list[float], list[float]]], robot_hash: str, header: list[str]) -> str:
    """The kinematics parameters file: ``kinematics: {<entry>: {x, y, z, roll, pitch, yaw}, hash}``,
    floats at full precision (:func:`calib.ros.yamltext.yaml_float`), after ``header`` comment lines."""
    lines = [f"# {h}" for h in header] + ["kinematics:"]
    for entry, _name, _parent, _child in SEGMENTS:
        xyz, rpy = origins[entry]
        lines.append(f"  {entry}:")
        lines += [f"    {k}: {yaml_float(v)}" for k, v in zip(("x", "y", "z", "roll", "pitch", "yaw"), xyz + rpy,
                                                                strict=True)]
    lines.append(f"  hash: {yaml_string(robot_hash)}")
    return "\n".join(lines) + "\n"
