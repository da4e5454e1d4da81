"""Loading a robot: URDF text -> Pinocchio model, the measured chain and the tool frame.

A :class:`Robot` is the nominal robot: the kinematic model Pinocchio builds from the URDF (no
geometry, so missing meshes never matter), the tool link whose point or frame is measured, and the
moving joints on the path from the URDF root to that tool (the *chain*, the joints calibrated).
"""

from __future__ import annotations

import functools
import importlib.metadata
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import DataError, UnknownFrameError, UnknownJointError, UnknownRobotError, URDFError

#: Folder of the URDFs shipped with calib: ``robots/`` of the source tree (a clone, an editable
#: install: ``--urdf robots/scara.urdf``). A wheel installs the same files as data into
#: ``<prefix>/share/calib/robots`` (:data:`SHARED_ROBOTS`, found through the installed distribution).
ROBOTS_DIR = Path(__file__).resolve().parent.parent / "robots"
#: Where a wheel's data files put the shipped robots, under its install prefix (pyproject's data-files).
SHARED_ROBOTS = ("share", "calib", "robots")

#: Robots known by name: shipped ones and example-robot-data's, with their default tool link.
#: Values are (file name, default tool link or None for "the unique tip").
_KNOWN_ROBOTS: dict[str, tuple[str, str | None]] = {
    "scara": ("scara.urdf", None),
    "ur3": ("ur3_robot.urdf", "tool0"),
    "ur5": ("ur5_robot.urdf", "tool0"),
    "ur10": ("ur10_robot.urdf", "tool0"),
    "panda": ("panda.urdf", "panda_hand_tcp"),
    "xarm7": ("xarm7.urdf", None),
    "kinova": ("kinova.urdf", "j2s6s200_end_effector"),
    "z1": ("z1.urdf", None),
    "so100": ("so100.urdf", None),
    "talos_left_arm": ("talos_left_arm.urdf", "wrist_left_ft_tool_link"),
}

# Pinocchio joint models calib can calibrate, by kind.
_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_CONTINUOUS = {
    "JointModelRUBX",
    "JointModelRUBY",
    "JointModelRUBZ",
    "JointModelRevoluteUnboundedUnaligned",
}
_PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}

_HOSTILE_XML = re.compile(r"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)


@functools.cache
def _example_robot_data_urdfs() -> dict[str, Path]:
    """URDF files of the installed example-robot-data distribution, by file name (no network; read
    once per process: its file list is read from the distribution's RECORD)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return {}
    found: dict[str, Path] = {}
    for f in dist.files or []:
        s = str(f)
        if s.endswith(".urdf") and "/robots/" in s:
            found.setdefault(Path(s).name, Path(dist.locate_file(f)))
    return found


def shipped_robots_dir() -> Path:
    """The folder of the URDFs shipped with calib: :data:`ROBOTS_DIR` in a source tree, else where
    the installed wheel put them (:data:`SHARED_ROBOTS` under its prefix), else :data:`ROBOTS_DIR`."""
    if (ROBOTS_DIR / _KNOWN_ROBOTS["scara"][0]).is_file():
        return ROBOTS_DIR
    return _installed_robots_dir() or ROBOTS_DIR


@functools.cache
def _installed_robots_dir() -> Path | None:
    """The shipped robots' folder of the installed calib distribution (its RECORD lists the wheel's
    data files as ``../../../share/calib/robots/scara.urdf``), or None."""
    try:
        dist = importlib.metadata.distribution("calib")
    except importlib.metadata.PackageNotFoundError:
        return None
    for f in dist.files or []:
        parts = Path(str(f)).parts
        if parts[-1].endswith(".urdf") and tuple(parts[-4:-1]) == SHARED_ROBOTS:
            found = Path(dist.locate_file(f)).resolve().parent
            if found.is_dir():
                return found
    return None


def known_robots() -> dict[str, Path]:
    """Robots that ``--robot NAME`` accepts, mapped to their URDF path.

    Names are the short names of :data:`_KNOWN_ROBOTS` plus the file stem of every URDF that the
    installed ``example-robot-data`` package ships (e.g. ``ur5_joint_limited_robot``).
    """
    erd = _example_robot_data_urdfs()
    robots: dict[str, Path] = {p.stem: p for p in erd.values()}
    shipped = shipped_robots_dir()
    for path in sorted(shipped.glob("*.urdf")):
        robots[path.stem] = path
    for name, (fname, _tool) in _KNOWN_ROBOTS.items():
        if (shipped / fname).exists():
            robots[name] = shipped / fname
        elif fname in erd:
            robots[name] = erd[fname]
    return robots


def read_urdf_text(path: str | Path) -> str:
    """Read a URDF file, refusing DTDs and entity declarations before any XML parsing.

    Raises:
        InputFileError: the file is missing, unreadable, not UTF-8, not a regular file or larger
            than :data:`calib._util.files.MAX_TEXT_BYTES`.
        URDFError: it declares a DTD or entities (refused: no entity expansion).
    """
    from ._util.files import read_text

    path = Path(path)
    text = read_text(path)
    check_urdf_text(text, str(path))
    return text


def check_urdf_text(text: str, where: str = "URDF") -> ET.Element:
    """Return the parsed root ``<robot>`` element of URDF text, refusing hostile or malformed XML."""
    if _HOSTILE_XML.search(text):
        raise URDFError(f"{where}: contains a DTD or entity declaration; refused (no entity expansion)")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise URDFError(f"{where}: malformed XML: {e}") from e
    if root.tag != "robot":
        raise URDFError(f"{where}: root element is <{root.tag}>, expected <robot>")
    return root


@dataclass(frozen=True)
class JointInfo:
    """A moving joint on the calibrated chain.

    Attributes:
        name: URDF joint name.
        joint_id: index in the Pinocchio model.
        kind: ``"revolute"``, ``"continuous"`` or ``"prismatic"``.
        axis: unit axis of the motion in the joint frame (the URDF ``<axis>``).
    """

    name: str
    joint_id: int
    kind: str
    axis: np.ndarray


@dataclass(frozen=True, eq=False)
class Robot:
    """The nominal robot: Pinocchio model, calibrated chain and tool link.

    Treat ``model`` as read-only: evaluators that change joint placements work on copies.

    Attributes:
        name: robot name (URDF ``<robot name>``).
        urdf_xml: the URDF text the model was built from.
        urdf_path: the file it came from, if any.
        model: nominal Pinocchio model (kinematics only).
        tool: name of the tool link (the link the measured point or frame is attached to).
        tool_frame_id: Pinocchio frame index of that link.
        chain: moving joints from the root to the tool, in order.
        reach: characteristic length of the chain [m] (sum of the joint offsets along it), used to
            put rotations [rad] and translations [m] on a common scale.
    """

    name: str
    urdf_xml: str
    urdf_path: Path | None
    model: pin.Model
    tool: str
    tool_frame_id: int
    chain: tuple[JointInfo, ...]
    reach: float
    links: tuple[str, ...] = field(default=())
    #: URDF ``<mimic>`` couplings: mimic joint -> (primary joint, multiplier, offset), meaning
    #: q_mimic = multiplier * q_primary + offset [rad or m]
    mimics: dict[str, tuple[str, float, float]] = field(default_factory=dict)

    @property
    def joint_names(self) -> list[str]:
        """Names of all the model's moving joints, in model order."""
        return [self.model.names[j] for j in range(1, self.model.njoints)]

    @property
    def chain_names(self) -> list[str]:
        return [j.name for j in self.chain]

    def check_joint_names(self, joint_names: list[str] | tuple[str, ...]) -> list[str]:
        """The names as a list, each a moving joint of the model, none repeated.

        Raises:
            UnknownJointError: listing the offending and the valid names.
        """
        names = list(joint_names)
        valid = self.joint_names
        unknown = [n for n in names if n not in valid]
        if unknown:
            raise UnknownJointError(unknown, valid)
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise UnknownJointError(dup, valid, reason="duplicated")
        return names

    def configurations(self, joint_names: list[str] | tuple[str, ...], values: np.ndarray) -> np.ndarray:
        """Pinocchio configurations (N x nq) from user joint values (N x n, rad or m).

        Joints not named keep their neutral value. Continuous joints (nq = 2 in Pinocchio) take an
        angle and are stored as (cos, sin). A ``<mimic>`` joint always follows its primary:
        ``q_mimic = multiplier * q_primary + offset`` (the primary at 0 when it is not named); a
        value given for it is overwritten (:func:`calib.data.checks.check_campaign` refuses values
        that disagree with the coupling).

        Raises:
            UnknownJointError: a name is not a moving joint of the model, or is repeated.
            DataError: ``values`` is not N x len(joint_names).
        """
        values = np.asarray(values, dtype=float)
        names = self.check_joint_names(joint_names)
        if values.ndim != 2 or values.shape[1] != len(names):
            raise DataError(f"joint values must be N x {len(names)} (one column per joint name: {', '.join(names)}), "
                            f"got shape {values.shape}")
        model = self.model
        qs = np.tile(pin.neutral(model), (values.shape[0], 1))
        given = {n: values[:, col] for col, n in enumerate(names)}
        given.update(self.mimic_values(given, values.shape[0]))
        for n, v in given.items():
            jid = model.getJointId(n)
            idx, nq = model.idx_qs[jid], model.nqs[jid]
            if nq == 1:
                qs[:, idx] = v
            elif nq == 2:
                qs[:, idx] = np.cos(v)
                qs[:, idx + 1] = np.sin(v)
            else:  # pragma: no cover - rejected at load time for the chain
                raise UnknownJointError([n], self.joint_names, reason="multi-DOF (unsupported)")
        return qs

    def mimic_values(self, given: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
        """Values (n each) of every ``<mimic>`` joint from the named ``given`` values (a primary
        not given is at 0; a mimic of a mimic follows the chain of couplings)."""
        out: dict[str, np.ndarray] = {}

        def value(name: str, depth: int = 0) -> np.ndarray:
            if name in self.mimics and depth <= len(self.mimics):
                if name not in out:
                    primary, mult, off = self.mimics[name]
                    out[name] = mult * value(primary, depth + 1) + off
                return out[name]
            return np.asarray(given.get(name, np.zeros(n)), dtype=float)

        for m in self.mimics:
            value(m)
        return out

    def chain_origins(self) -> dict:
        """The chain's kinematics as its URDF gives it: ``{"joints": {name: [x, y, z, roll, pitch,
        yaw]}, "tool": [...]}`` [m, rad], each chain joint's placement in its parent joint's frame
        (the fixed joints before it merged: Pinocchio's ``jointPlacements``) and the tool frame's in
        its joint's (what ``result.json`` records of the nominal URDF, :func:`origins_gap`)."""

        def six(M: pin.SE3) -> list[float]:
            return [float(v) for v in (*M.translation, *pin.rpy.matrixToRpy(M.rotation))]

        m = self.model
        return {"joints": {j.name: six(m.jointPlacements[j.joint_id]) for j in self.chain},
                "tool": six(m.frames[self.tool_frame_id].placement)}

    def joint_limits(self, joint_names: list[str] | tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits (rad or m) of the named joints, +-pi for continuous joints."""
        lo, hi = [], []
        for n in joint_names:
            jid = self.model.getJointId(n)
            idx = self.model.idx_qs[jid]
            if self.model.nqs[jid] == 2:
                lo.append(-np.pi)
                hi.append(np.pi)
            else:
                lo.append(float(self.model.lowerPositionLimit[idx]))
                hi.append(float(self.model.upperPositionLimit[idx]))
        return np.array(lo), np.array(hi)


def origin_se3(six) -> pin.SE3:
    """The placement of ``[x, y, z, roll, pitch, yaw]`` [m, rad] (:meth:`Robot.chain_origins`)."""
    return pin.SE3(pin.rpy.rpyToMatrix(*np.asarray(six[3:], float)), np.asarray(six[:3], float))


def origins_gap(a: pin.SE3, b: pin.SE3, reach: float) -> float:
    """How far apart two placements are [m]: the larger of their translation's and their rotation
    angle's times ``reach``."""
    d = pin.log6(a.inverse() * b)
    return max(float(np.linalg.norm(d.linear)), float(np.linalg.norm(d.angular)) * reach)


def _joint_axis(model: pin.Model, jid: int) -> np.ndarray:
    """Axis of a 1-DOF joint in its own frame, read from its motion subspace (no parsing)."""
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    J = np.asarray(pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL)).reshape(6, model.nv)
    s = J[:, model.idx_vs[jid]]  # (Pinocchio returns a flat 6-vector when nv == 1)
    return s[:3] if np.linalg.norm(s[:3]) > 0.5 else s[3:]


def _leaf_links(root: ET.Element) -> list[str]:
    links = [e.get("name") for e in root.findall("link")]
    parents = {e.find("parent").get("link") for e in root.findall("joint") if e.find("parent") is not None}
    return [n for n in links if n not in parents]


def load_robot(
    urdf: str | Path | None = None,
    *,
    robot: str | None = None,
    tool: str | None = None,
) -> Robot:
    """Load a robot from a URDF file, URDF text or by name.

    Args:
        urdf: path of a URDF file, or URDF text (a string starting with ``<``, as
            :func:`robot_from_xml`).
        robot: name of a known robot (see :func:`known_robots`) instead of ``urdf``.
        tool: tool link whose point or frame is measured. Default: the robot's known default tool,
            else the URDF's unique tip link (a leaf link moved by at least one joint).

    Raises:
        UnknownRobotError, InputFileError, URDFError, UnknownFrameError.
    """
    if (urdf is None) == (robot is None):
        raise URDFError("give exactly one of a URDF path or a robot name")
    default_tool = None
    if robot is not None:
        robots = known_robots()
        if robot not in robots:
            raise UnknownRobotError(robot, robots)
        urdf = robots[robot]
        default_tool = _KNOWN_ROBOTS.get(robot, (None, None))[1]
    if isinstance(urdf, str) and urdf.lstrip().startswith("<"):
        return robot_from_xml(urdf, tool=tool)
    path = Path(urdf)
    text = read_urdf_text(path)
    return robot_from_xml(text, tool=tool or default_tool, path=path)


def robot_from_xml(text: str, *, tool: str | None = None, path: Path | None = None) -> Robot:
    """Build a :class:`Robot` from URDF text (see :func:`load_robot`)."""
    where = str(path) if path else "URDF"
    root = check_urdf_text(text, where)
    try:
        model = pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as e:
        if "xacro:" in text:
            raise URDFError(f"{where}: a xacro file, not a URDF (its macros are not expanded): expand it first, xacro "
                            "FILE > robot.urdf (docs/ros.md)") from e
        raise URDFError(f"{where}: Pinocchio cannot build a model: {' '.join(str(e).split())}") from e
    if model.njoints <= 1:
        if "xacro" in text:
            raise URDFError(f"{where}: a xacro file, not a URDF (its macros are not expanded, so it has no moving "
                            "joints): expand it first, xacro FILE > robot.urdf (docs/ros.md)")
        raise URDFError(f"{where}: the robot has no moving joints; nothing to calibrate")
    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]

    if tool is None:
        tips = [n for n in _leaf_links(root) if model.existFrame(n)]
        tips = [n for n in tips if model.frames[model.getFrameId(n)].parentJoint != 0]
        if len(tips) != 1:
            raise UnknownFrameError(
                "<default>", tips, reason="cannot be chosen: the URDF has several tip links; pass --tool"
            )
        tool = tips[0]
    if tool not in links:
        raise UnknownFrameError(tool, links)
    fid = model.getFrameId(tool, pin.FrameType.BODY)
    last = model.frames[fid].parentJoint
    if last == 0:
        raise UnknownFrameError(tool, links, reason="is not moved by any joint (it is on the fixed base)")

    chain = []
    for jid in list(model.supports[last])[1:]:
        short = model.joints[jid].shortname()
        name = model.names[jid]
        if short in _REVOLUTE:
            kind = "revolute"
        elif short in _CONTINUOUS:
            kind = "continuous"
        elif short in _PRISMATIC:
            kind = "prismatic"
        else:
            raise URDFError(f"{where}: joint {name!r} ({short}) is not revolute, continuous or prismatic")
        chain.append(JointInfo(name, jid, kind, _joint_axis(model, jid)))

    mimics = {}
    for e in root.findall("joint"):
        m = e.find("mimic")
        if m is None or not model.existJointName(e.get("name", "")):
            continue
        try:
            mimics[e.get("name")] = (m.get("joint"), float(m.get("multiplier", "1")), float(m.get("offset", "0")))
        except ValueError as err:
            raise URDFError(f"{where}: joint {e.get('name')!r}: <mimic> multiplier/offset must be numbers") from err
        if not model.existJointName(m.get("joint") or "") or model.nqs[model.getJointId(e.get("name"))] != 1:
            raise URDFError(f"{where}: joint {e.get('name')!r} mimics {m.get('joint')!r}, which is not a moving "
                            "joint of the model (or the mimic joint is continuous)")

    reach = sum(np.linalg.norm(model.jointPlacements[j.joint_id].translation) for j in chain)
    reach += np.linalg.norm(model.frames[fid].placement.translation)
    return Robot(
        name=root.get("name", "robot"),
        urdf_xml=text,
        urdf_path=path,
        model=model,
        tool=tool,
        tool_frame_id=fid,
        chain=tuple(chain),
        reach=float(max(reach, 0.1)),
        links=tuple(links),
        mimics=mimics,
    )
