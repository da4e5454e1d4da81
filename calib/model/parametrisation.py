"""The parametrisations of the error model: which parameters exist for a campaign, which are exact
aliases (never solved for), and the order in which they are reported.

See docs/error-model.md ("What is solved for, and what is reported"): the solver works in the *complete*
parametrisation of :func:`structural_parameters`, which removes only what is an alias at every
geometry; what users want to read first (joint offsets, link lengths) is the *natural order* of
:func:`priority_order`, used by the identifiability report.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import DataError
from ..robot import Robot
from .layout import ParameterLayout


def parse_components(components: str) -> np.ndarray:
    """Boolean mask of the measured axes from a string such as ``"xyz"`` or ``"xy"``.

    Raises:
        DataError: empty, repeated or unknown letters.
    """
    s = components.lower()
    if not s or any(c not in "xyz" for c in s) or len(set(s)) != len(s):
        raise DataError(f"components must be distinct letters among x, y, z (e.g. 'xy'), got {components!r}")
    return np.array([c in s for c in "xyz"])


def structural_parameters(layout: ParameterLayout, robot: Robot, fix_base: bool = False) -> np.ndarray:
    """Indices of the complete parametrisation: everything but the exact aliases (docs/error-model.md).

    Removed, because they hold at every geometry and for every data set:

    - the first joint's error frame, absorbed by the instrument frame (unless ``fix_base``);
    - for every revolute or continuous joint, rotation about and translation along its own axis
      (they commute with its motion and move into the next frame or the tool point);
    - for every prismatic joint, its three translations and rotation about its axis.

    For an axis not aligned with a joint-frame axis, the coordinates most aligned with it are the
    ones removed. That leaves 4 per revolute, 2 per prismatic, 6 for the instrument, 3 for the tool
    (6 with pose data, 3 more per extra marker); 6 more per session beyond the first (and its tool's
    with ``tool_per_session``); and every joint-space term.
    """
    keep: list[int] = [] if fix_base else layout.instrument_parameters().tolist()
    for k, j in enumerate(robot.chain):
        if k == 0 and not fix_base:
            continue
        s = layout.joint_slice(k).start
        a = int(np.argmax(np.abs(j.axis)))
        drop = {a, 3 + a} if j.kind != "prismatic" else {0, 1, 2, 3 + a}
        keep += [s + i for i in range(6) if i not in drop]
    keep += layout.tool_parameters().tolist()
    keep += layout.camera_indices().tolist()  # a camera's intrinsics: no exact alias
    keep += list(range(layout.point_slice().start, layout.point_slice().stop))
    keep += layout.terms_indices().tolist()  # a term's alias is the data's to find (the gauge's rank test)
    return np.array(keep, int)


def priority_order(layout: ParameterLayout, robot: Robot, fix_base: bool = False) -> np.ndarray:
    """Reporting order: what users want determined comes first, aliases after what absorbs them.

    Instrument frame (6), joint offsets (rotation about each revolute joint's own axis), the tool
    point, joint translations ("link lengths"), then the remaining joint rotations. With
    ``fix_base`` the instrument frame is known and left out. (Joint-space terms are reported apart,
    ``result.joint_terms``.)
    """
    order: list[int] = [] if fix_base else layout.instrument_parameters().tolist()
    order += list(range(layout.point_slice().start, layout.point_slice().stop))  # fixed points: the instrument
    offsets, translations, rotations = [], [], []
    for k, j in enumerate(robot.chain):
        s = layout.joint_slice(k).start
        translations += [s, s + 1, s + 2]
        rot = [s + 3 + int(i) for i in np.argsort(-np.abs(j.axis), kind="stable")]
        if j.kind in ("revolute", "continuous"):
            offsets.append(rot[0])
            rotations += rot[1:]
        else:
            rotations += rot
    tool = layout.tool_parameters().tolist() + layout.camera_indices().tolist()
    return np.array(order + offsets + tool + translations + rotations, int)


def gauge_order(layout: ParameterLayout, robot: Robot, fix_base: bool = False) -> np.ndarray:
    """Order of the gauge's rank test (calib.identification.gauge): the instrument frame, the tool, then the
    joints from the last to the first (translations, then rotations), then the joint-space terms.

    A column dependent on the ones before it is held at nominal, so every exact dependency is
    resolved in favour of what comes first: a motion indistinguishable from moving the instrument
    (the second joint's components that commute with the first joint's motion, and whatever later
    joints need to express it) is carried by the instrument frame and the *earliest* joint involved
    keeps its nominal value, so the URDF's joint origins stay right in its own base frame; a joint
    the campaign never moved keeps its nominal origin and the frames after it carry the error.
    """
    # every session's instrument frame first: joint 1 keeps its URDF placement in each session
    order: list[int] = [] if fix_base else layout.instrument_parameters().tolist()
    # fixed points (fixed-point data) first, like the instrument frame: the rigid motion of the robot
    # and its points together is theirs, so joint 1 keeps its URDF placement
    order += list(range(layout.point_slice().start, layout.point_slice().stop))
    order += layout.tool_parameters().tolist()
    order += layout.camera_indices().tolist()  # a camera's intrinsics: the instrument's, before the joints
    for k in reversed(range(len(robot.chain))):
        order += list(range(layout.joint_slice(k).start, layout.joint_slice(k).stop))
    # joint-space terms last: a term the geometry (or the data) cannot tell apart is held, the
    # geometric parameter it aliases keeps the value
    order += layout.terms_indices().tolist()
    return np.array(order, int)
