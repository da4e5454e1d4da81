"""Checks of a campaign against the robot before anything is solved: joint names, the chain the
data move, units that look wrong (degrees, millimetres), joint limits, mimic joints, repeated poses.

Each check raises a :class:`calib.exceptions.CalibError` leaf carrying the offending values, or
returns the warnings it found (strings, one line each) for the caller to print.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..exceptions import DataError, JointLimitError
from ..model.parametrisation import parse_components
from ..robot import Robot
from .measurements import Measurements

#: Positions spread over more than ``MM_FACTOR * reach + MM_SLACK`` metres look like millimetres.
MM_FACTOR = 10.0
MM_SLACK = 1.0
#: Angles beyond ``DEGREES_FACTOR * max(2 pi, |limits|)`` look like degrees.
DEGREES_FACTOR = 1.5
#: Tolerance on the joint limits [rad or m] (round-off of the user's files).
LIMIT_TOL = 1e-9
#: A mimic joint's column may differ from multiplier * primary + offset by this much [rad or m].
MIMIC_TOL = 1e-6


def _unit(kind: str) -> str:
    return "m" if kind == "prismatic" else "rad"


def check_campaign(
    robot: Robot,
    meas: Measurements,
    *,
    components: str = "xyz",
    strict: bool = False,
) -> list[str]:
    """Check a campaign against the robot before anything is solved.

    Refused: no poses; unknown or repeated joint names; data that move none of the chain's joints
    (the tool is not on their chain); all poses identical, or the measured point not moving; angles
    that look like degrees (beyond 1.5 x max(2 pi, limits)), positions or prismatic values that look
    like millimetres (spread beyond 10 x the robot's reach + 1 m); with ``strict``, any value
    outside the URDF limits.

    Returns:
        Warnings: joint values outside the limits (without ``strict``), chain joints missing from
        the data (held at 0).

    Raises:
        UnknownJointError, JointLimitError, DataError.
    """
    if len(meas) == 0:
        raise DataError("the campaign holds no poses; a campaign needs measured poses")
    mask = parse_components(components)
    names = robot.check_joint_names(meas.joint_names)
    warnings = _check_chain(robot, meas, names)
    n = len(meas)
    if n >= 2 and np.all(np.ptp(meas.q, axis=0) == 0):
        raise DataError(f"all {n} poses have the same joint values: nothing can be identified; measure varied poses")
    pts = meas.points[:, mask]
    if n >= 2 and np.all(np.ptp(pts, axis=0) == 0):
        raise DataError(f"the measured point is the same at all {n} poses: the instrument or the tool link is wrong")
    for col, name in enumerate(names):
        warnings += _check_joint_values(robot, meas, col, name, strict)
    warnings += duplicate_warnings(meas)
    if n >= 2:
        spread = float(np.linalg.norm(pts - pts.mean(axis=0), axis=1).max())
        limit = MM_FACTOR * robot.reach + MM_SLACK
        if spread > limit:
            raise DataError(
                f"the measured points spread over {spread:.4g} (m), more than {MM_FACTOR:g} x the robot's reach "
                f"({robot.reach:.3g} m): they look like millimetres; give metres (convert, or --units mm where "
                "available)"
            )
    return warnings


def _check_chain(robot: Robot, meas: Measurements, names: Sequence[str]) -> list[str]:
    """Refuse data that move none of the tool's chain, or mimic columns that disagree with their
    ``<mimic>``; warn about chain joints missing from the data."""
    chain = robot.chain_names
    driven = set(names) | {m for m, (p, _, _) in robot.mimics.items() if p in names}  # mimics follow
    on_chain = [n for n in chain if n in driven]
    if not on_chain:
        raise DataError(
            f"the data move none of the joints from the root to tool {robot.tool!r} "
            f"(chain: {', '.join(chain)}; data: {', '.join(names) or 'none'}); wrong --tool or robot?"
        )
    warnings = [
        f"chain joint {n!r} is not in the data; it is held at 0 for every pose"
        for n in chain if n not in names and n not in robot.mimics
    ]
    mimic = robot.mimic_values({n: meas.q[:, c] for c, n in enumerate(names)}, len(meas))
    for c, n in enumerate(names):
        if n in mimic:
            gap = np.abs(meas.q[:, c] - mimic[n])
            if gap.max() > MIMIC_TOL:
                row = int(np.argmax(gap))
                primary, mult, off = robot.mimics[n]
                raise DataError(
                    f"joint {n!r} mimics {primary!r} ({n} = {mult:g} {primary} + {off:g} in the URDF), but its values "
                    f"differ from that by up to {gap.max():.3g} (at {meas.where(row)}); leave the column {n!r} out "
                    "(it follows its primary) or fix the URDF's <mimic>"
                )
    return warnings


def _joint_kind(robot: Robot, name: str) -> str:
    """``revolute``, ``continuous`` or ``prismatic`` (a joint off the chain: from the model)."""
    kind = {j.name: j.kind for j in robot.chain}.get(name)
    if kind is None:
        jid = robot.model.getJointId(name)
        if robot.model.nqs[jid] != 1:
            return "continuous"
        short = robot.model.joints[jid].shortname()
        kind = "prismatic" if short.startswith("JointModelP") else "revolute"
    return kind


def _check_joint_values(robot: Robot, meas: Measurements, col: int, name: str, strict: bool) -> list[str]:
    """Refuse a joint column that looks like degrees or millimetres (or, with ``strict``, leaves the
    limits); warn about values outside the limits."""
    kind = _joint_kind(robot, name)
    lo, hi = robot.joint_limits([name])
    lo, hi = float(lo[0]), float(hi[0])
    v = meas.q[:, col]
    vmax = float(np.abs(v).max()) if len(meas) else 0.0
    bounded = np.isfinite(lo) and np.isfinite(hi) and lo < hi and kind != "continuous"
    if kind in ("revolute", "continuous"):
        scale = max(2 * np.pi, abs(lo), abs(hi)) if bounded else 2 * np.pi
        if vmax > DEGREES_FACTOR * scale:
            raise DataError(
                f"joint {name!r} reaches |q| = {vmax:.4g}, far beyond 2 pi: the angles look like degrees; "
                "give radians (convert, or --angles deg where available)"
            )
    else:
        scale = max(robot.reach, abs(lo), abs(hi)) if bounded else robot.reach
        if vmax > MM_FACTOR * scale + MM_SLACK:
            raise DataError(
                f"prismatic joint {name!r} reaches |q| = {vmax:.4g} m: the values look like millimetres; "
                "give metres (convert, or --units mm where available)"
            )
    if not bounded:
        return []
    out = np.flatnonzero((v < lo - LIMIT_TOL) | (v > hi + LIMIT_TOL))
    if not len(out):
        return []
    row = int(out[0])
    if strict:
        raise JointLimitError(name, v[row], lo, hi, row=row, unit=_unit(kind), where=meas.where(row))
    return [f"joint {name!r}: {len(out)} value(s) outside its limits [{lo:.6g}, {hi:.6g}] {_unit(kind)} "
            f"(first {v[row]:.6g} at {meas.where(row)}); wrong limits or data? --strict refuses"]


def duplicate_warnings(meas: Measurements) -> list[str]:
    """A warning when poses repeat an earlier one exactly (same joint values and measurement):
    a duplicated row weighs twice in the fit, and a copy in another cross-validation fold makes
    the held-out error look better than it is (:meth:`calib.Measurements.duplicate_groups`)."""
    groups = meas.duplicate_groups()
    n_dup = len(groups) - len(np.unique(groups))
    if not n_dup:
        return []
    first_of = {}
    for i, g in enumerate(groups):
        if g in first_of:
            return [f"{n_dup} pose(s) repeat an earlier pose exactly (first: {meas.where(i)} = "
                    f"{meas.where(first_of[g])}): duplicated rows? they weigh twice in the fit, and a copy "
                    "in another cross-validation fold makes the held-out error look better than it is"]
        first_of[g] = i
    return []  # pragma: no cover
