"""The calibrated URDF, and loading a calibration back for compensation or evaluation.

For a URDF-built model, ``jointPlacements[j]`` ends with the URDF origin of moving joint j (fixed
joints before it are merged into it), so the right-multiplied error changes only that origin:
``origin_j' = origin_j * E_j``, written back as xyz/rpy with 17 significant digits (``repr``).
The measured point becomes a fixed joint ``measured_point_joint`` and a link ``measured_point``
on the tool link (for pose data, with the measured frame's rotation; further markers become
``measured_point_2`` ...). A camera on the tool (camera data, eye in hand) is also the fixed link
``camera_optical_frame`` (REP 103's optical frame: z forward, x right, y down), the same frame as
``measured_point``. ``instrument_T_base`` is not part of the robot: it stays in ``result.json``.
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import CalibError, CalibWarning, DataError, InputFileError, URDFError
from .model.evaluator import KinematicEvaluator
from .model.jointterms import GRAVITY, deflections_at, extrapolation, shift_joints
from .model.layout import ParameterLayout
from .result import CalibrationResult
from .robot import Robot, check_urdf_text, origin_se3, origins_gap, read_urdf_text, robot_from_xml

MEASURED_LINK = "measured_point"
#: Eye in hand: the camera's optical frame on the tool (calib.identification.camera.CAMERA_FRAME).
CAMERA_LINK = "camera_optical_frame"
#: The nominal URDF, saved into every calibration folder so that it is self-contained.
NOMINAL_URDF = "nominal.urdf"


def _origin_se3(origin: ET.Element | None) -> pin.SE3:
    if origin is None:
        return pin.SE3.Identity()
    xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
    rpy = np.array([float(v) for v in origin.get("rpy", "0 0 0").split()])
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)


def _set_origin(elem: ET.Element, M: pin.SE3) -> None:
    origin = elem.find("origin")
    if origin is None:
        origin = ET.SubElement(elem, "origin")
    origin.set("xyz", " ".join(repr(float(v)) for v in M.translation))
    origin.set("rpy", " ".join(repr(float(v)) for v in pin.rpy.matrixToRpy(M.rotation)))


def calibrated_urdf(robot: Robot, result: CalibrationResult, values: np.ndarray | None = None) -> str:
    """URDF text of the calibrated robot (see the module docstring): of the geometry
    ``result.urdf_values`` (or ``values``, a parameter vector of ``result``'s layout).

    Raises:
        URDFError: the URDF already has a ``measured_point`` link or a chain joint is missing.
    """
    root = ET.fromstring(robot.urdf_xml, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    lay = result_layout(robot, result)
    x = result.urdf_values if values is None else values
    joints = {j.get("name"): j for j in root.findall("joint")}
    names = _marker_links(lay.n_markers)
    # eye in hand, the camera on the tool (its optical frame, REP 103) is a link too, where TF and MoveIt find it
    camera = bool(result.camera) and result.camera.get("mount") == "eye-in-hand"
    taken = [n for n in names + ([CAMERA_LINK] if camera else [])
             if any(link.get("name") == n for link in root.findall("link"))]
    if taken == [CAMERA_LINK]:
        raise URDFError(f"the URDF already has a link {CAMERA_LINK!r}: calib adds the calibrated camera's optical "
                        "frame under that name; rename or remove the URDF's")
    if taken:
        raise URDFError(
            f"the URDF already has a link {taken[0]!r} (a calibrated URDF?); "
            f"calibrate it with --tool {MEASURED_LINK} or start from the original URDF"
        )
    for k, name in enumerate(robot.chain_names):
        if name not in joints:
            raise URDFError(f"joint {name!r} not found in the URDF text")
        elem = joints[name]
        _set_origin(elem, _origin_se3(elem.find("origin")) * pin.exp6(x[lay.joint_slice(k)]))
    # the measured point(s), in the tool link's frame (the tool is a link: its body frame); for pose
    # data the measured frame's rotation too
    R = pin.exp3(x[lay.tool_rotation_slice()]) if lay.tool_rotation else np.eye(3)
    for k, link in enumerate(names + ([CAMERA_LINK] if camera else [])):
        ET.SubElement(root, "link", {"name": link})
        j = ET.SubElement(root, "joint", {"name": f"{link}_joint", "type": "fixed"})
        ET.SubElement(j, "parent", {"link": robot.tool})
        ET.SubElement(j, "child", {"link": link})
        _set_origin(j, pin.SE3(R, x[lay.marker_slice(min(k, lay.n_markers - 1))]))
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _marker_links(n_markers: int) -> list[str]:
    """The links of ``calibrated.urdf`` that carry the measured points, marker 1 first."""
    return [MEASURED_LINK] + [f"{MEASURED_LINK}_{k}" for k in range(2, n_markers + 1)]


@dataclass(frozen=True, eq=False)
class Calibration:
    """A calibrated robot loaded back from an output folder.

    Attributes:
        robot: the calibrated robot (``calibrated.urdf``), its tool the ``measured_point`` link.
        instrument_T_base: the identified instrument <- base transform that goes with :attr:`robot`
            (with joint-space terms the model's own frame is :attr:`terms_instrument_T_base`).
        result: the identification result (``result.json``).
        nominal_path: the nominal URDF: the folder's ``nominal.urdf`` (written since calib 0.1),
            else ``result.json``'s ``urdf_path`` when that file exists, else None.
    """

    robot: Robot
    instrument_T_base: pin.SE3
    result: CalibrationResult
    nominal_path: Path | None = None
    nominal_robot: Robot | None = None

    @classmethod
    def of(cls, robot: Robot, result: CalibrationResult) -> Calibration:
        """The calibration of ``robot`` (the nominal robot ``result`` was identified on) held in
        memory, as :func:`load_calibration` would give it back from the folder
        :func:`calib.save_calibration` writes: to predict with a result (joint-space terms included)
        without writing files.

        Raises:
            URDFError: as :func:`calibrated_urdf`.
            DataError: ``robot``'s chain is not the one ``result`` was identified on
                (:func:`check_nominal`: a UR5 given a UR10's result).
        """
        check_nominal(robot, result, f"the robot {robot.name!r} given")
        text = calibrated_urdf(robot, result)
        return cls(robot=robot_from_xml(text, tool=MEASURED_LINK), instrument_T_base=result.instrument_T_base_se3(),
                   result=result, nominal_robot=robot)

    def nominal(self, urdf: str | Path | None = None, checked: bool = True) -> Robot | None:
        """The nominal robot (tool as calibrated) from ``urdf`` or :attr:`nominal_path` (or the one
        :meth:`of` was given), or None; ``checked``: its chain must be the one the calibration was
        made on (:func:`check_nominal`).

        Raises:
            InputFileError, URDFError, UnknownFrameError: the nominal URDF cannot be used.
            DataError: its chain differs from what ``result.json`` records (an edited nominal URDF).
        """
        from .robot import load_robot

        if urdf is None and self.nominal_path is None and self.nominal_robot is not None:
            return self.nominal_robot
        path = urdf or self.nominal_path
        if path is None:
            return None
        robot = load_robot(path, tool=self.result.tool)
        if checked:
            check_nominal(robot, self.result, f"the nominal URDF {path}")
        return robot

    @cached_property
    def torque_model(self) -> Robot:
        """The robot whose inertias give the joint-space terms' gravity torques: the nominal one (as
        the identification had it), else the calibrated URDF with the calibrated tool link."""
        try:
            nominal = self.nominal()
        except CalibError:
            nominal = None
        return nominal if nominal is not None else robot_from_xml(self.robot.urdf_xml, tool=self.result.tool)

    def deflections(self, joint_names, q: np.ndarray, payload=None) -> np.ndarray:
        """The joint-space terms' deflections (N x n_chain) [rad] at joint values q with ``payload``
        (a mass [kg], (mass, x, y, z) in the tool link's frame, or N x 4; default none): what the
        real robot's joints add to the commanded values (:func:`calib.model.jointterms.deflections_at`);
        zero for a purely geometric calibration."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if not self.result.joint_terms:
            return np.zeros((len(q), len(self.robot.chain)))
        g = self.result.gravity or GRAVITY
        return deflections_at(self.torque_model, self.result.joint_terms, joint_names, q, payload, g)

    def extrapolation(self, joint_names, q: np.ndarray, payload=None) -> list[str]:
        """Where the joint-space terms would predict at joint values q carrying ``payload`` beyond
        what the campaign covered (:func:`calib.model.jointterms.extrapolation`): a warning line, or
        none (none for a purely geometric calibration).

        Raises:
            DataError: the terms' prediction there is more than 10 times as uncertain as the
                calibration's noise.
        """
        if not self.result.joint_terms:
            return []
        return extrapolation(self.torque_model, self.robot, self.result, joint_names, q, payload)

    @cached_property
    def terms_robot(self) -> Robot:
        """With joint-space terms, the robot of the identified model's own geometry (``result``'s
        parameters; ``calibrated.urdf`` holds the purely geometric robot closest to it,
        ``result.urdf_geometry``), its tool :attr:`robot`'s: what the predictions with the terms
        turn by the deflections. Without terms: :attr:`robot`.

        Raises:
            DataError: the nominal URDF is not available (the folder's nominal.urdf).
        """
        if not self.result.joint_terms:
            return self.robot
        nominal = self.nominal()
        if nominal is None:
            raise DataError("a calibration with joint-space terms predicts from its nominal URDF (nominal.urdf in "
                            "the calibration folder), which is missing")
        return robot_from_xml(calibrated_urdf(nominal, self.result, self.result.values), tool=self.robot.tool)

    @property
    def terms_instrument_T_base(self) -> pin.SE3:
        """The instrument <- base transform of :attr:`terms_robot` (the model with its joint-space
        terms); :attr:`instrument_T_base` without terms."""
        return self.result.instrument_T_base_se3(terms=True) if self.result.joint_terms else self.instrument_T_base

    def positions(self, joint_names, q: np.ndarray, session: str | int | None = None,
                  payload=None, terms: bool = True) -> np.ndarray:
        """Predicted measured point in the instrument frame (N x 3) [m] at joint values q; with
        ``session`` (a name of ``result.sessions``), in that session's instrument frame and, when
        each session had its own tool, at its tool point (default: the first session's, the URDF's).
        With joint-space terms (``result.joint_terms``) the joints are turned by their deflections
        at ``payload`` (:meth:`deflections`; left out, the payload is zero); ``terms=False`` predicts
        with ``calibrated.urdf`` alone (in its own instrument frame), what a URDF reader gets.
        Terms used beyond what the campaign covered (:meth:`extrapolation`) give a
        :class:`calib.exceptions.CalibWarning`.

        Raises:
            UnknownSessionError: no such session (a ``KeyError`` too).
            DataError: a session with its own tool, and the robot's tool is not one of the
                ``measured_point`` links (the session's points are known only there); terms
                extrapolated beyond what the calibration can predict (:meth:`extrapolation`).
        """
        T, offsets, _ = self._session_frame(session, urdf=not terms)
        if offsets is not None:  # the session's own point of the marker the robot's tool is
            links = _marker_links(len(offsets))
            if self.robot.tool not in links:
                raise DataError(f"session {session!r} has its own tool: its points are those of the "
                                f"{MEASURED_LINK} links, not of {self.robot.tool!r}")
            offsets = [offsets[links.index(self.robot.tool)]]
        return self._predict(joint_names, q, [self.robot.tool_frame_id], T, offsets, None, payload, terms)[0][:, 0]

    def _predict(self, joint_names, q: np.ndarray, fids: list[int], T: pin.SE3, offsets: list | None,
                 R_off: np.ndarray | None, payload=None, terms: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The frames ``fids`` of the calibrated robot at joint values q (turned by the joint-space
        terms at ``payload`` unless not ``terms``), seen from the instrument ``T``: their points (N x
        len(fids) x 3; with ``offsets``, each frame's point there) and the first one's rotation
        (times ``R_off`` if given)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if not np.all(np.isfinite(q)):
            i = int(np.argwhere(~np.isfinite(q))[0][0])
            raise DataError(f"joint values contain NaN or inf (row {i + 1}, index {i})")
        robot = self.terms_robot if terms else self.robot
        model, data = robot.model, robot.model.createData()
        if robot is not self.robot:  # frames by name: a calibrated.urdf with links added (a gripper) numbers them
            # otherwise than the model the terms turn, which Pinocchio would index out of range (a crash)
            fids = [model.getFrameId(self.robot.model.frames[f].name, pin.FrameType.BODY) for f in fids]
        Q = robot.configurations(joint_names, q)
        if terms and self.result.joint_terms:
            for line in self.extrapolation(joint_names, q, payload):
                warnings.warn(line, CalibWarning, stacklevel=3)
            Q = shift_joints(robot, Q, self.deflections(joint_names, q, payload))
        p = np.empty((Q.shape[0], len(fids), 3))
        R = np.empty((Q.shape[0], 3, 3))
        for i, qi in enumerate(Q):
            pin.forwardKinematics(model, data, qi)
            for k, fid in enumerate(fids):
                M = T * pin.updateFramePlacement(model, data, fid)
                p[i, k] = M.translation if offsets is None else M.act(offsets[k])
                if k == 0:
                    R[i] = M.rotation if R_off is None else M.rotation @ R_off
        return p, R

    def _session_frame(self, session: str | int | None, urdf: bool = False
                       ) -> tuple[pin.SE3, list[np.ndarray] | None, np.ndarray | None]:
        """The session's instrument <- base transform and, when each session had its own tool (its
        parameters ``tool@<s>.*``, ``marker<k>@<s>.*`` in ``result.parameters``): per marker, the
        session's point in the frame of that marker's link of ``calibrated.urdf``, and the rotation
        of its measured frame relative to the URDF's (pose data). None: the URDF's own."""
        if session is None:
            return self.instrument_T_base if urdf else self.terms_instrument_T_base, None, None
        entry = self.result.session(session)
        T = self.result.instrument_T_base_se3(session, terms=not urdf)
        if "tool_offset" not in entry or entry is self.result.sessions[0]:  # the first: the URDF's tool
            return T, None, None
        r, name = self.result, entry["name"]
        # the robot predicted from: the URDF's geometry, or (with joint-space terms) the model's own
        x = r.urdf_values if urdf else r.values
        at = {p.name: k for k, p in enumerate(r.parameters)}

        def values(owner: str, comps: tuple[str, ...]) -> np.ndarray:
            return np.array([x[at[f"{owner}.{c}"]] for c in comps])

        pose = r.measurement in ("pose", "corners")
        R0 = pin.exp3(values("tool", ("rx", "ry", "rz"))) if pose else np.eye(3)
        owners = ["tool"] + [f"marker{k}" for k in range(2, r.n_markers + 1)]
        # the URDF's marker links carry the URDF's tool rotation R0 at their points t_k: the session's
        # point t_k,s is R0^T (t_k,s - t_k) there
        offsets = [R0.T @ (values(f"{o}@{name}", ("x", "y", "z")) - values(o, ("x", "y", "z"))) for o in owners]
        R_off = R0.T @ pin.exp3(values(f"tool@{name}", ("rx", "ry", "rz"))) if pose else None
        return T, offsets, R_off

    def measure(self, joint_names, q: np.ndarray, session: str | int | None = None, payload=None,
                terms: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Every predicted marker (N x K x 3) [m] and, for pose data, the predicted rotation of the
        measured frame (N x 3 x 3), in the instrument frame (with ``session``, that session's, with
        its own tool if it had one), at joint values q carrying ``payload`` (as :meth:`positions`).

        Raises:
            UnknownSessionError: no such session (a ``KeyError`` too).
        """
        fids = [self.robot.model.getFrameId(n, pin.FrameType.BODY) for n in _marker_links(self.result.n_markers)]
        p, R = self._predict(joint_names, q, fids, *self._session_frame(session, urdf=not terms), payload, terms)
        return p, (R if self.result.measurement in ("pose", "corners") else None)


def load_calibration(directory: str | Path) -> Calibration:
    """Load ``calibrated.urdf`` and ``result.json`` from a ``calib identify`` output folder.

    Raises:
        InputFileError: the folder or one of its files is missing or invalid.
    """
    directory = Path(directory)
    if directory.is_file():
        raise InputFileError(directory, "is a file, not a calibration folder (give the folder calib identify --out "
                                        "wrote: calibrated.urdf, result.json)")
    if not directory.is_dir():
        raise InputFileError(directory, "no such calibration folder")
    result = CalibrationResult.load(directory / "result.json")
    text = read_urdf_text(directory / "calibrated.urdf")
    check_urdf_text(text, str(directory / "calibrated.urdf"))
    robot = robot_from_xml(text, tool=MEASURED_LINK, path=directory / "calibrated.urdf")
    for link in _marker_links(result.n_markers)[1:]:
        if link not in robot.links:
            raise InputFileError(directory / "calibrated.urdf", f"has no link {link}, but result.json "
                                 f"says {result.n_markers} markers; not the pair calib wrote")
    expected = list(result_layout(robot, result).names)
    names = [p.name for p in result.parameters]
    if names != expected:
        missing = [n for n in expected if n not in names] or [n for n in names if n not in expected]
        raise InputFileError(directory / "result.json", f"its parameters do not match calibrated.urdf's chain "
                             f"({len(names)} given, {len(expected)} expected; first difference: {missing[:1]}); "
                             "not the pair calib wrote")
    check_calibrated(robot, result, directory / "calibrated.urdf")
    nominal = directory / NOMINAL_URDF
    if not nominal.is_file():
        nominal = Path(result.urdf_path) if result.urdf_path and Path(result.urdf_path).is_file() else None
    return Calibration(robot=robot, instrument_T_base=result.instrument_T_base_se3(), result=result,
                       nominal_path=nominal)


#: A chain whose joint origins or tool frame differ from what a calibration recorded by more than
#: this [m] (rotations times the reach) is another robot's (a re-exported URDF's round-off passes).
ORIGINS_TOL = 1e-6


def _worst_gap(expected: dict, got: dict, reach: float) -> tuple[float, str]:
    """The largest :func:`calib.robot.origins_gap` between two ``{name: placement}`` and its name."""
    return max(((origins_gap(expected[n], got[n], reach), n) for n in expected), default=(0.0, ""))


def check_nominal(robot: Robot, result: CalibrationResult, what: str) -> None:
    """Refuse ``robot`` as the nominal robot of ``result`` when its chain (joint names, origins, tool
    frame) is not the one ``result.nominal_origins`` records (a ``result.json`` written before it:
    not checked).

    Raises:
        DataError: naming ``what``, the joint (or the tool) and how far it is off.
    """
    o = result.nominal_origins
    if o is None:
        return
    if list(o["joints"]) != robot.chain_names:
        raise DataError(f"{what} is not the robot this calibration was made on: its chain is "
                        f"{', '.join(robot.chain_names)}, the calibration's {', '.join(o['joints'])}")
    mine = robot.chain_origins()
    expected = {**{n: origin_se3(v) for n, v in o["joints"].items()}, "tool": origin_se3(o["tool"])}
    got = {**{n: origin_se3(v) for n, v in mine["joints"].items()}, "tool": origin_se3(mine["tool"])}
    gap, name = _worst_gap(expected, got, robot.reach)
    if gap > ORIGINS_TOL:
        where = f"the tool frame {result.tool!r}" if name == "tool" else f"joint {name!r}'s origin"
        raise DataError(f"{what} is not the URDF this calibration was made on: {where} differs by {1e3 * gap:.4g} mm "
                        "(rotations times the reach) from what its result.json records (nominal_origins); give the "
                        "nominal URDF it was made on, or calibrate this one")


def check_calibrated(robot: Robot, result: CalibrationResult, path: Path) -> None:
    """Refuse a ``calibrated.urdf`` (loaded as ``robot``, its tool the measured point) whose chain is
    not the nominal one ``result`` records corrected by ``result``'s geometry (an origin edited by
    hand; meshes, links or a gripper added elsewhere are the user's and pass).

    Raises:
        InputFileError: naming the joint (or the measured point) and how far it is off.
    """
    o = result.nominal_origins
    if o is None or list(o["joints"]) != robot.chain_names:
        return
    lay = result_layout(robot, result)
    x = result.urdf_values
    R = pin.exp3(x[lay.tool_rotation_slice()]) if lay.tool_rotation else np.eye(3)
    expected = {n: origin_se3(o["joints"][n]) * pin.exp6(x[lay.joint_slice(k)]) for k, n in
                enumerate(robot.chain_names)}
    expected[MEASURED_LINK] = origin_se3(o["tool"]) * pin.SE3(R, x[lay.marker_slice(0)])
    m = robot.model
    got = {j.name: m.jointPlacements[j.joint_id] for j in robot.chain}
    got[MEASURED_LINK] = m.frames[robot.tool_frame_id].placement
    gap, name = _worst_gap(expected, got, robot.reach)
    if gap > ORIGINS_TOL:
        where = "the measured point" if name == MEASURED_LINK else f"joint {name!r}'s origin"
        raise InputFileError(path, f"{where} differs by {1e3 * gap:.4g} mm (rotations times the reach) from the "
                             "calibration in result.json: edited by hand? calib uses the pair it wrote (meshes and "
                             "links added elsewhere are fine); identify again, or restore the file")


def result_layout(robot: Robot, result: CalibrationResult) -> ParameterLayout:
    """The parameter layout of ``result`` (position, pose or multi-marker data)."""
    sessions = tuple(s["name"] for s in result.sessions) if result.sessions else ()
    return ParameterLayout.for_robot(robot, tool_rotation=result.measurement in ("pose", "corners"),
                                     n_markers=result.n_markers,
                                     sessions=sessions, tool_per_session=result.tool_per_session)


def identified_evaluator(robot: Robot, result: CalibrationResult, urdf: bool = False) -> KinematicEvaluator:
    """The identified model of ``robot`` (before any URDF export), set to ``result``'s parameters
    (with ``urdf``, to the geometry ``calibrated.urdf`` holds: they differ with joint-space terms,
    which this evaluator leaves out: :meth:`Calibration.positions` includes them);
    ``result.instrument_T_base`` already holds the base twist, so that twist is zeroed."""
    lay = result_layout(robot, result)
    ev = KinematicEvaluator(robot, lay.tool_rotation, lay.n_markers, (), lay.sessions, lay.tool_per_session)
    x = (result.urdf_values if urdf else result.values).copy()
    x[lay.base_slice()] = 0.0
    ev.set_parameters(x, result.instrument_T_base_se3(terms=not urdf))
    return ev


def check_round_trip(robot: Robot, result: CalibrationResult, urdf_text: str, n: int = 20) -> float:
    """Largest distance [m] between the identified model and the reloaded calibrated URDF (plus
    ``instrument_T_base``) at ``n`` seeded random configurations of the chain."""
    from .model.sampling import sample_joints

    ev = identified_evaluator(robot, result, urdf=True)
    qv = sample_joints(robot, n, np.random.default_rng(0))
    expected = ev.positions(robot.configurations(robot.chain_names, qv))
    reloaded = robot_from_xml(urdf_text, tool=MEASURED_LINK)
    cal = Calibration(reloaded, result.instrument_T_base_se3(), result)
    # the URDF holds the geometry: compared without the joint-space terms, which it cannot hold
    got = cal._predict(robot.chain_names, qv, [reloaded.tool_frame_id], cal.instrument_T_base, None, None,
                       terms=False)[0][:, 0]
    return float(np.abs(got - expected).max())


def save_calibration(out: str | Path, robot: Robot, result: CalibrationResult, force: bool = False) -> Path:
    """Write ``calibrated.urdf``, ``result.json`` and the nominal URDF (``nominal.urdf``, so that
    the folder is self-contained) into folder ``out``, atomically (with ``calib-manifest.json``).

    The calibrated URDF is reloaded and checked against the identified model before anything is
    renamed into place.

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False.
        OutputError: ``out`` holds the robot's URDF file, or calib did not write it.
        URDFError: the exported URDF does not reproduce the identified model.
        DataError: ``robot`` is not the robot ``result`` was identified on (:func:`check_nominal`).
    """
    from ._util.output import check_output_path, write_folder

    check_output_path(out, [robot.urdf_path], force=force, folder=True, kind="calibration")  # never over the URDF read
    check_nominal(robot, result, f"the robot {robot.name!r} given")
    text = calibrated_urdf(robot, result)
    err = check_round_trip(robot, result, text)
    if err > 1e-9:
        raise URDFError(f"the calibrated URDF does not reproduce the identified model ({err:.3g} m)")

    def write(tmp: Path) -> None:
        (tmp / "calibrated.urdf").write_text(text, encoding="utf-8")
        (tmp / NOMINAL_URDF).write_text(robot.urdf_xml, encoding="utf-8")
        result.save(tmp / "result.json")

    return write_folder(out, write, force=force, kind="calibration")
