"""What is likely wrong: checks of a result against what real instruments and robots give, and the
likely causes named on a refusal.

- :func:`result_warnings`: a result that may be wrong (orientation residuals beyond any instrument,
  joint errors beyond any manufacturing tolerance, an RMS carried by a few outlier poses), one line
  each, or a refusal where calib is sure; :func:`calib.identification.checked.check_result` calls it.
- :func:`check_frames`: refusals before solving that name their cause (``--fix-base`` on data in an
  instrument frame, socket distances in millimetres).
- :func:`likely_causes`: what the data themselves suggest when a campaign is refused (a single
  socket, radians read as degrees, a joint counted the other way, joints after the tool).

Thresholds, from what real instruments and robots give:

- orientation: a laser tracker's 6-DOF probe measures about 0.1 mrad, cameras and motion capture a
  few mrad (the shipped UR10 camera data: 5.8-9.0 mrad RMS after; the laser tracker: 1.0 mrad). An
  RMS above :data:`ROTATION_RMS_WARN` (50 mrad, 3 deg) gets a warning, above :data:`ROTATION_RMS_MAX`
  (0.3 rad, 17 deg: no rigid tool measured by any instrument leaves that) a refusal; a wrong Euler
  order, angle unit or quaternion order leaves 0.5-2 rad (the tracker export: 495-2062 mrad);
- joint errors: manufacturing tolerances are a fraction of a millimetre and a few mrad per joint,
  encoder zero offsets up to about 0.1 rad (the seed paper's Table 2). In calibrated.urdf's
  parametrisation a zero offset moves the next joint's origin by the offset times its distance from
  the axis: the seed SCARA's 0.1 rad gives 48.5 mm on joint2 (3.7 % of its 1.3 m reach), the
  largest legitimate one measured; the real Panda ball-in-socket data give 8.2 mm and 21.5 mrad.
  A joint error beyond :data:`JOINT_TRANSLATION_WARN` (5 % of the reach, half the refusal bound)
  or :data:`JOINT_ROTATION_WARN` (0.15 rad) by more than 3 std gets a warning (UR5 data identified
  as a UR10: 187.5 mm, 10.0 % of the UR10's reach); beyond 10 % of the reach (at most 250 mm) or
  pi/4 it is refused (:func:`calib.identification.analysis.check_sane`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..data.measurements import Measurements
from ..exceptions import DataError, IdentificationError
from ..model.jointterms import term_warnings
from ..model.parametrisation import parse_components
from ..model.registration import kabsch
from ..result import CalibrationResult
from ..robot import Robot

#: Orientation RMS after identification [rad] above which the orientation data are suspect (warning).
ROTATION_RMS_WARN = 0.05
#: ... and above which they are refused: no instrument and rigid tool leave that.
ROTATION_RMS_MAX = 0.3
#: Identified joint translation error beyond 3 std, as a fraction of the reach, that no manufacturing
#: tolerance or zero offset explains.
JOINT_TRANSLATION_WARN = 0.05
#: Identified joint rotation error [rad] beyond 3 std that no tolerance or zero offset explains.
JOINT_ROTATION_WARN = 0.15
#: The per-pose residual's RMS of Gaussian 3-D noise is this multiple of its median (chi, 3 dof:
#: sqrt(3) / 1.538): an RMS judged robustly.
MEDIAN_TO_RMS = 1.126
#: Outlier poses that are at most this fraction of the campaign may explain a misfit by themselves.
OUTLIER_FRACTION = 0.2
#: Largest known distance between two sockets, as a multiple of the reach (both are within reach).
MAX_DISTANCE_REACH = 2.0
#: With ``fix_base``, points on average farther than this fraction of the reach from the nominal
#: model's, and ``FIX_BASE_RATIO`` times farther than once an instrument frame is registered, are in
#: an instrument frame (the seed SCARA grid measured in its base frame: 84 mm against 17 mm, ratio 5;
#: UR5 points in an instrument frame: 0.93 m against 0.042 m).
FIX_BASE_REACH = 0.1
FIX_BASE_RATIO = 10.0
#: Measured points whose spread differs from the nominal model's by more than this factor either way
#: are in another unit (1000 for mm against m; the tool offset and the robot's errors change the
#: spread by tens of percent at most).
SCALE_RATIO = 20.0
#: Revolute joints that all stay within this [rad] (2 pi degrees read as radians) were likely read
#: as degrees while written in radians.
TINY_ANGLE = 2 * np.pi * np.pi / 180

_CONVENTION = ("likely read in the wrong convention: Euler order (--euler XYZ is intrinsic, xyz extrinsic), "
               "angle unit (--angles deg) or quaternion order (calib reads qx, qy, qz, qw: scalar last)")


def result_warnings(robot: Robot, result: CalibrationResult, rms_limit: float) -> list[str]:
    """Warnings on a result that may be wrong (module docstring), or a refusal where calib is sure.

    Args:
        rms_limit: the largest RMS residual [m] a model explaining its data may leave
            (:data:`calib.identification.checked.MAX_RMS_FRACTION` of the reach).

    Raises:
        IdentificationError: orientation residuals beyond :data:`ROTATION_RMS_MAX`; an RMS residual
            beyond ``rms_limit`` that a robust loss does not explain by a few outlier poses.
    """
    if result.measurement == "corners":  # residuals in px: does the fit close (calib.identification.camera)
        from .camera import camera_warnings

        warnings = camera_warnings(result)
    else:
        warnings = _residual_warnings(result, rms_limit)
    rot = result.rotation_rms_after
    if rot is not None and np.isfinite(rot) and rot > ROTATION_RMS_WARN:
        text = (f"the orientation residuals are {1e3 * rot:.4g} mrad RMS after identification, far beyond what any "
                "instrument gives (0.1 mrad for a laser tracker's 6-DOF probe, a few mrad for cameras and motion "
                f"capture): the orientation columns are {_CONVENTION}")
        if rot > ROTATION_RMS_MAX:
            raise IdentificationError(text + f" (refused above {ROTATION_RMS_MAX:g} rad)")
        warnings.append(text)
    joint = _joint_warning(robot, result)
    return warnings + ([joint] if joint else []) + term_warnings(result.joint_terms, result.gravity)


def _residual_warnings(result: CalibrationResult, rms_limit: float) -> list[str]:
    """Refuse an RMS beyond ``rms_limit`` unless a few outlier poses carry it and the loss is robust."""
    if np.isfinite(result.rms_after) and result.rms_after <= rms_limit:
        return []
    r = np.asarray(result.residuals if result.residuals is not None else [], float)
    robust = MEDIAN_TO_RMS * float(np.median(r)) if r.size and np.all(np.isfinite(r)) else float("inf")
    what = f"the identified model still misses the data by {result.rms_after * 1e3:.4g} mm RMS"
    outliers = f"{len(result.outliers)} outlier pose(s) (> 4 robust sigma: {', '.join(map(str, result.outliers[:8]))}" \
        f"{' ...' if len(result.outliers) > 8 else ''})" if result.outliers else "a few outlier poses"
    if robust > rms_limit:
        few = result.outliers and len(result.outliers) <= OUTLIER_FRACTION * max(result.n_poses, 1)
        cause = f"{outliers} may pull the whole fit: --drop-outliers refits without them; else " if few else ""
        raise IdentificationError(
            f"{what} (more than {rms_limit * 1e3:.3g} mm, 1 % of the reach; {robust * 1e3:.4g} mm judged by the "
            f"median pose): {cause}wrong robot, joint order or units?")
    if result.loss == "linear":
        raise IdentificationError(
            f"{what} (more than {rms_limit * 1e3:.3g} mm, 1 % of the reach), but its median pose only by "
            f"{robust * 1e3:.4g} mm: {outliers} carry the misfit; --drop-outliers refits without them "
            "(or --loss soft_l1)")
    return [f"{what} (more than 1 % of the reach), but by {robust * 1e3:.4g} mm judged by the median pose: "
            f"{outliers} carry it and the robust loss {result.loss} discounts them; --drop-outliers refits without "
            "them"]


def _joint_warning(robot: Robot, result: CalibrationResult) -> str | None:
    """The largest joint error beyond :data:`JOINT_TRANSLATION_WARN` of the reach / :data:`JOINT_ROTATION_WARN`
    by more than 3 std (norms over the joint's components), if any."""
    ps = {p.name: p for p in result.parameters}
    worst: tuple[float, str] | None = None
    for j in robot.chain_names:
        for axes, limit, unit in ((("tx", "ty", "tz"), JOINT_TRANSLATION_WARN * robot.reach, "m"),
                                  (("rx", "ry", "rz"), JOINT_ROTATION_WARN, "rad")):
            got = [ps[f"{j}.{a}"] for a in axes if f"{j}.{a}" in ps]
            v = float(np.linalg.norm([p.value - p.initial for p in got]))
            s = float(np.linalg.norm([p.std or 0.0 for p in got]))
            excess = (v - 3 * s) / limit
            if excess > 1 and (worst is None or excess > worst[0]):
                size = f"{1e3 * v:.4g} mm" if unit == "m" else f"{v:.3g} rad ({np.degrees(v):.3g} deg)"
                worst = (excess, f"{j} {size}, std {1e3 * s:.2g} {'mm' if unit == 'm' else 'mrad'}")
    if worst is None:
        return None
    pose = ("; with pose data, check the orientation's convention too: Euler order, angle unit, quaternion order "
            "(a quaternion written w first under qx, qy, qz, qw is absorbed by the last joint)"
            if result.measurement == "pose" else "")
    return (f"the largest identified joint error ({worst[1]}) is far beyond manufacturing tolerances (a fraction of "
            "a millimetre and a few mrad per joint): is the URDF the measured robot's (UR5 data identified as a "
            f"UR10?), and are the joint order, units and tool link right?{pose}")


def check_frames(robot: Robot, meas: Measurements, *, fix_base: bool = False, components: str = "xyz",
                 tool_offset=None) -> None:
    """Refusals before solving that name their cause: ``fix_base`` with points far from the nominal
    model's in the base frame (they are in an instrument frame), a known socket distance beyond twice
    the reach (millimetres given for metres).

    Raises:
        DataError: naming the cause.
    """
    if meas.distances is not None:
        far = float(np.max(meas.distances[:, 2]))
        if far > MAX_DISTANCE_REACH * robot.reach:
            raise DataError(f"a known distance between sockets is {far:.4g} m, more than twice the robot's reach "
                            f"({robot.reach:.3g} m): millimetres given for metres? give the distance in metres")
    if not fix_base or meas.kind == "fixed-point":
        return
    mask = parse_components(components)
    seen = np.all(np.isfinite(meas.points), axis=1)
    if seen.sum() < 4:
        return
    gap = float(np.mean(np.linalg.norm((_nominal_points(robot, meas, tool_offset) - meas.points)[seen][:, mask],
                                       axis=1)))
    registered = _registered_rms(robot, meas, meas.q, mask, tool_offset)
    if gap > max(FIX_BASE_REACH * robot.reach, FIX_BASE_RATIO * registered):
        raise DataError(f"with --fix-base the measured points must be in the robot base frame, but they are "
                        f"{gap:.3g} m on average from the nominal model's, {registered:.3g} m RMS once an instrument "
                        "frame is registered: they are in the instrument's frame; leave out --fix-base")


def check_scale(robot: Robot, meas: Measurements, *, components: str = "xyz", tool_offset=None) -> None:
    """Refuse points whose spread (RMS distance from their centroid) differs from the nominal model's
    at the same joint values by more than :data:`SCALE_RATIO` either way: the instrument measures
    the same motion, so a factor of 1000 is a unit read wrongly (metres read as millimetres or the
    reverse). Only for data measuring x, y and z.

    Raises:
        DataError: naming both spreads and the likely unit mistake.
    """
    if meas.kind == "fixed-point" or components != "xyz" or len(meas) < 3:
        return
    seen = np.all(np.isfinite(meas.points), axis=1)
    if seen.sum() < 3:
        return
    p = meas.points[seen]
    nom = _nominal_points(robot, meas, tool_offset)[seen]
    spread = float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))
    nominal = float(np.sqrt(np.mean(np.sum((nom - nom.mean(axis=0)) ** 2, axis=1))))
    if nominal < 0.01 * robot.reach or spread <= 0:  # the nominal point barely moves: refused elsewhere
        return
    ratio = spread / nominal
    if ratio > SCALE_RATIO or ratio < 1 / SCALE_RATIO:
        guess = "metres read as millimetres (--units mm)" if ratio < 1 else "millimetres read as metres (--units mm)"
        raise DataError(f"the measured points spread over {spread:.4g} m (RMS about their centre) where the nominal "
                        f"model's spread over {nominal:.4g} m at the same joint values ({ratio:.3g} times): "
                        f"{guess}? read the data in their unit")


def _nominal_points(robot: Robot, meas: Measurements, tool_offset=None, q: np.ndarray | None = None) -> np.ndarray:
    """The nominal model's measured point (N x 3, base frame [m]) at the data's joint values (or ``q``)."""
    from ..model.evaluator import KinematicEvaluator

    ev = KinematicEvaluator(robot)
    x = np.zeros(ev.layout.size)
    if tool_offset is not None:
        x[ev.layout.tool_slice()] = tool_offset
    ev.set_parameters(x, pin.SE3.Identity())
    return ev.base_positions(robot.configurations(meas.joint_names, meas.q if q is None else q))


def likely_causes(robot: Robot, meas: Measurements, *, components: str = "xyz", tool_offset=None) -> list[str]:
    """What the data suggest when their campaign is refused (one phrase each, for the error line)."""
    causes = []
    if meas.kind == "fixed-point" and len(np.unique(meas.point_id)) == 1:
        causes.append("fixed-point data of a single socket: the point and the tool offset can slide along the chain; "
                      "put the ball in at least 2 sockets and give their distance (calib sockets --distance)")
    if meas.kind == "fixed-point":
        reused = _reused_point_id(robot, meas, tool_offset)
        if reused:
            causes.append(reused)
    kinds = {j.name: j.kind for j in robot.chain}
    rev = [c for c, n in enumerate(meas.joint_names) if kinds.get(n) in ("revolute", "continuous")]
    if rev and len(meas) > 1 and float(np.abs(meas.q[:, rev]).max()) < TINY_ANGLE:
        causes.append(f"every revolute joint stays within +-{TINY_ANGLE:.3g} rad (2 pi degrees): radians read as "
                      "degrees (--angles deg / --joint-angles deg)?")
    after = _joints_after_tool(robot, meas)
    if after:
        causes.append(f"the data move {', '.join(after)}, which come(s) after tool {robot.tool!r} and do(es) not move "
                      "it: wrong --tool?")
    if meas.kind != "fixed-point":
        flip = _flipped_joint(robot, meas, components, tool_offset)
        if flip:
            causes.append(flip)
    return causes


#: Pose data whose orientations turn between pairs of poses by angles that differ from the nominal
#: model's by more than this [rad] and this fraction of those angles (medians) are read in another
#: convention (the shipped tracker file read as rotation vectors: 0.055 rad, 15 %; as its Euler XYZ
#: angles: 0.001 rad; the camera data: 0.006 rad of 1.6).
CONVENTION_GAP, CONVENTION_FRACTION = 0.02, 0.05


def orientation_convention(robot: Robot, meas: Measurements) -> str | None:
    """Pose data whose measured orientations do not turn as the robot does: the angle of the
    rotation between two poses (pose i and pose i + N/2), which neither the instrument frame nor the
    measured frame's offset on the tool changes (``R_i^T R_j`` is conjugated by both), differs from
    the nominal model's by more than :data:`CONVENTION_GAP` and :data:`CONVENTION_FRACTION` of it
    (medians): their convention is not the one read."""
    from ..model.evaluator import KinematicEvaluator
    from ..model.so3 import rotation_errors

    if meas.pose is None or len(meas) < 3:
        return None
    ev = KinematicEvaluator(robot, tool_rotation=True)
    ev.set_parameters(np.zeros(ev.layout.size), pin.SE3.Identity())
    R_nom = ev.measure(robot.configurations(meas.joint_names, meas.q), jacobian=False)[1]
    R_meas = np.asarray(meas.pose)[:, :3, :3]
    j = (np.arange(len(meas)) + len(meas) // 2) % len(meas)
    turn = [np.linalg.norm(rotation_errors(R, R[j]), axis=1) for R in (R_nom, R_meas)]
    gap = float(np.median(np.abs(turn[0] - turn[1])))
    if gap <= max(CONVENTION_GAP, CONVENTION_FRACTION * float(np.median(turn[0]))):
        return None
    return (f"the measured orientations do not turn as the robot does (the rotation between two poses differs "
            f"from the nominal model's by {gap:.3g} rad, median): {_CONVENTION}")


def _reused_point_id(robot: Robot, meas: Measurements, tool_offset) -> str | None:
    """A fixed point whose configurations put the nominal point far farther apart than the others'
    (beyond 10 % of the reach and 5 times the median id's spread): one id given to two sockets."""
    ids = np.asarray(meas.point_id)
    uniq = np.unique(ids)
    if len(uniq) < 2:
        return None
    p = _nominal_points(robot, meas, tool_offset)
    spread = np.array([float(np.max(np.linalg.norm(p[ids == i] - p[ids == i].mean(axis=0), axis=1))) for i in uniq])
    k = int(np.argmax(spread))
    if spread[k] > 0.1 * robot.reach and spread[k] > 5 * float(np.median(spread)):
        return (f"the nominal model puts point id {int(uniq[k])}'s configurations up to {spread[k]:.3g} m from their "
                f"centre (the median id: {np.median(spread):.3g} m): one id given to two sockets (ids reused across "
                "placements?)")
    return None


def _joints_after_tool(robot: Robot, meas: Measurements) -> list[str]:
    """Data joints off the tool's chain whose motion is downstream of the chain's last joint."""
    model = robot.model
    chain = set(robot.chain_names)
    last = model.getJointId(robot.chain_names[-1])
    out = []
    for n in meas.joint_names:
        if n in chain or not model.existJointName(n):
            continue
        if last in list(model.supports[model.getJointId(n)]):
            out.append(repr(n))
    return out


def _registered_rms(robot: Robot, meas: Measurements, q: np.ndarray, mask: np.ndarray, tool_offset) -> float:
    p_nom = _nominal_points(robot, meas, tool_offset, q)
    seen = np.all(np.isfinite(meas.points), axis=1)
    T = kabsch(p_nom[seen], meas.points[seen], mask)
    d = (p_nom[seen] @ T.rotation.T + T.translation - meas.points[seen])[:, mask]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _flipped_joint(robot: Robot, meas: Measurements, components: str, tool_offset) -> str | None:
    """A joint whose values, negated, make the registered nominal model fit twice as well."""
    mask = parse_components(components)
    if len(meas) < 4 or not np.all(np.isfinite(meas.points).any(axis=1)):
        return None
    base = _registered_rms(robot, meas, meas.q, mask, tool_offset)
    best = None
    for c, n in enumerate(meas.joint_names):
        if n not in robot.chain_names or np.ptp(meas.q[:, c]) == 0:
            continue
        q = meas.q.copy()
        q[:, c] = -q[:, c]
        rms = _registered_rms(robot, meas, q, mask, tool_offset)
        if rms < 0.5 * base and (best is None or rms < best[1]):
            best = (n, rms)
    if best is None:
        return None
    return (f"with joint {best[0]!r} negated the nominal model fits {base / best[1]:.3g} times better "
            f"({best[1] * 1e3:.4g} mm against {base * 1e3:.4g} mm RMS): is that joint counted the other way "
            "(sign-flipped)?")
