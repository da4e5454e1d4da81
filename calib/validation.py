"""Checks of user input that the loaders cannot make alone: data against the robot, the campaign
against what it can identify, the result against physical sense, outputs against inputs.

:func:`identify_checked` is :func:`calib.identify` with every check (``calib identify`` runs it)::

    result = calib.validation.identify_checked(robot, meas, strict=False, warn=print)

Each check raises a :class:`calib.exceptions.CalibError` leaf carrying the offending values, or
returns the warnings it found (strings, one line each) for the caller to print.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from . import inputs
from .exceptions import (
    DataError,
    IdentificationError,
    InputFileError,
    JointLimitError,
    OutputError,
)
from .measurements import Measurements
from .output import check_replaceable
from .parametrisation import parse_components
from .result import CalibrationResult
from .robot import Robot

#: Positions spread over more than ``MM_FACTOR * reach + MM_SLACK`` metres look like millimetres.
MM_FACTOR = 10.0
MM_SLACK = 1.0
#: Angles beyond ``DEGREES_FACTOR * max(2 pi, |limits|)`` look like degrees.
DEGREES_FACTOR = 1.5
#: Tolerance on the joint limits [rad or m] (round-off of the user's files).
LIMIT_TOL = 1e-9
#: A mimic joint's column may differ from multiplier * primary + offset by this much [rad or m].
MIMIC_TOL = 1e-6
#: An identified model that still misses by more than this fraction of the reach (RMS) does not
#: explain the data: outliers, wrong joint order, wrong robot.
MAX_RMS_FRACTION = 0.01
#: Largest uncompressed content of an input ``.npz`` [bytes] (a zip bomb is refused unread).
MAX_NPZ_BYTES = 2**30


def check_input_file(path: str | Path) -> Path:
    """An input data path that exists, is a regular file (not a device, FIFO or socket) of at most
    :data:`calib.inputs.MAX_DATA_BYTES` and can be opened.

    For ``.npz`` files, also refuse a declared uncompressed size over :data:`MAX_NPZ_BYTES`.

    Raises:
        InputFileError: missing, a folder, not a regular file, unreadable, or too large.
    """
    path = inputs.regular_file(path, inputs.MAX_DATA_BYTES)
    try:
        with open(path, "rb") as f:
            f.read(1)
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from e
    if zipfile.is_zipfile(path):
        try:
            with zipfile.ZipFile(path) as z:
                size = sum(i.file_size for i in z.infolist())
        except (zipfile.BadZipFile, OSError) as e:
            raise InputFileError(path, f"not a readable npz file: {e}") from e
        if size > MAX_NPZ_BYTES:
            raise InputFileError(path, f"holds {size / 2**30:.1f} GiB once uncompressed; refused")
    return path


def check_output_path(
    out: str | Path, inputs: Iterable[str | Path | None], force: bool = False, *, folder: bool = False
) -> None:
    """Refuse, before any work, an output that must not be written: one that exists (without
    ``force``), that calib did not write (whatever ``force``, :func:`calib.output.check_replaceable`),
    that is one of the inputs, a folder holding one or a path inside an input folder (a
    calibration folder), or whose folder cannot be created.

    Args:
        out: the output path.
        inputs: every file or folder the command reads (None entries are skipped): the data, the
            URDF (also the one ``--robot`` names), the calibration folder and the nominal URDF
            its ``result.json`` points to.
        force: replace an existing output calib wrote.
        folder: ``out`` is a folder (identify, report) rather than a file (simulate, compensate).

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is False.
        OutputError: naming the input that would be lost, or why ``out`` must not be replaced.
    """
    path = Path(out)
    real_out = Path(os.path.realpath(path))
    for p in inputs:
        if p is None:
            continue
        real_in = Path(os.path.realpath(p))
        if real_in == real_out or real_out in real_in.parents:
            raise OutputError(out, f"holds the input {p}; choose another output")
        if real_in.is_dir() and real_in in real_out.parents:
            raise OutputError(out, f"is inside the input folder {p}; choose another output")
    check_replaceable(path, force, folder=folder)
    parent = Path(os.path.abspath(path)).parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(out, f"cannot be written: {parent} is not a writable folder")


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


def generic_identifiable(robot: Robot, *, components: str = "xyz", fix_base: bool = False, seed: int = 0,
                         tool_offset: np.ndarray | None = None) -> list[str]:
    """Names of the parameters that a varied campaign (random poses within the limits, every chain
    joint moving, the measured point at ``tool_offset`` [m] on the tool link) identifies: the most
    any campaign of this robot and instrument can determine. The campaign is made in the base
    frame, so no registration is needed (a point on the joint axes could not be registered)."""
    import pinocchio as pin

    from .errormodel import KinematicEvaluator
    from .identification import build_problem
    from .simulate import sample_joints

    k = int(parse_components(components).sum())
    ev = KinematicEvaluator(robot)
    n = max(30, 3 * ev.layout.size // k + 10)
    qv = sample_joints(robot, n, np.random.default_rng(seed))
    x = np.zeros(ev.layout.size)
    if tool_offset is not None:
        x[ev.layout.tool_slice()] = tool_offset
    ev.set_parameters(x, pin.SE3.Identity())
    p = ev.positions(robot.configurations(robot.chain_names, qv))
    generic = Measurements(q=qv, joint_names=tuple(robot.chain_names), position=p)
    problem = build_problem(robot, generic, components=components, fix_base=fix_base, seed=seed,
                            instrument_T_base=np.eye(4), tool_offset=tool_offset)
    return problem.names(problem.identifiable)


def check_problem(problem) -> list[str]:
    """Check a built :class:`calib.IdentificationProblem` against a varied campaign of its robot.

    Refused: no more measured values than the parameters a varied campaign identifies (fewer
    poses than parameters); a campaign that determines no joint parameter at all.

    Returns:
        A note naming the parameters a varied campaign determines but these poses do not.

    Raises:
        DataError.
    """
    robot, meas = problem.robot, problem.measurements
    fixed_point = getattr(problem, "fixed_point", False)
    # fixed-point data: compared with position data with an instrument frame, whose six are the rigid
    # motion the fixed points carry (joint 1 then stays at its URDF placement either way)
    full = generic_identifiable(robot, components=problem.components, fix_base=problem.fix_base and not fixed_point,
                                tool_offset=problem.x0[problem.layout.tool_slice()])
    if fixed_point:
        full = [n for n in full if not n.startswith("base.")]
    k = int(problem.mask.sum())
    n_rows = k * len(meas)
    if n_rows <= len(full):
        raise DataError(
            f"{len(meas)} poses give {n_rows} measured values, not more than the {len(full)} parameters this "
            f"robot has to identify; measure at least {len(full) // k + 1} varied poses"
        )
    seen = set(problem.names(problem.identifiable))
    unseen = [n for n in full if n not in seen]
    joints = {n.split(".")[0] for n in seen} & set(robot.chain_names)
    generic_joints = {n.split(".")[0] for n in full} & set(robot.chain_names)
    if not generic_joints:  # e.g. a one-joint chain: its joint frame is absorbed by instrument_T_base
        return [f"no campaign of this chain determines a joint parameter ({len(robot.chain)} joint(s): their errors "
                "are absorbed by the instrument frame and the tool point); calibrating those"]
    if not joints:
        raise DataError(
            f"the {len(meas)} poses determine no joint parameter (only the instrument frame and the tool point); "
            f"not determined: {', '.join(unseen)}; measure poses that move every joint"
        )
    if unseen:
        return [f"these poses do not determine {len(unseen)} parameter(s) that varied poses would: "
                f"{', '.join(unseen)}"]
    return []


def check_result(robot: Robot, result: CalibrationResult) -> list[str]:
    """Check a result against physical sense (:func:`calib.diagnosis.result_warnings`): refuse
    one that does not explain its data or holds non-finite values, warn about one that may be wrong.

    Returns:
        Warnings (one line each): orientation residuals beyond what any instrument gives, joint
        errors beyond manufacturing tolerances, an RMS carried by outlier poses a robust loss discounts.

    Raises:
        IdentificationError: non-finite parameters; an RMS residual after identification above
            :data:`MAX_RMS_FRACTION` of the robot's reach (judged by the median pose for a robust
            loss; with the plain loss the message says when a few outliers carry it and suggests
            ``--drop-outliers``); orientation residuals beyond
            :data:`calib.diagnosis.ROTATION_RMS_MAX`.
    """
    from .diagnosis import result_warnings

    bad = [p.name for p in result.parameters if not np.isfinite(p.value)]
    if bad or not np.all(np.isfinite(result.instrument_T_base)):
        raise IdentificationError(f"non-finite identified values ({', '.join(bad) or 'instrument_T_base'})")
    return result_warnings(robot, result, MAX_RMS_FRACTION * robot.reach)


def identify_checked(
    robot: Robot,
    meas: Measurements,
    *,
    strict: bool = False,
    warn: Callable[[str], None] | None = None,
    components: str = "xyz",
    fix_base: bool = False,
    tool_offset: Sequence[float] | np.ndarray | None = None,
    **options,
) -> CalibrationResult:
    """:func:`calib.identify` with :func:`check_campaign`, :func:`check_problem` and
    :func:`check_result` around it.

    ``warn`` receives, once the result has passed the checks, each warning (``"warning: ..."``) and
    note (``"note: ..."``), one line each. Each stage that lasts is logged on stderr when it is not
    a terminal (:func:`calib.progress.stage`); a failed identification carries the warnings in its
    message instead, so that every refusal stays one line.

    Raises:
        CalibError leaves: see the checks, and :class:`calib.IdentificationProblem`.
    """
    from .diagnosis import check_frames, check_scale, likely_causes
    from .identification import build_problem
    from .progress import stage

    with stage(f"checking {len(meas)} poses"):
        warnings = check_campaign(robot, meas, components=components, strict=strict)
        check_frames(robot, meas, fix_base=fix_base, components=components, tool_offset=tool_offset)
        check_scale(robot, meas, components=components, tool_offset=tool_offset)
    try:
        with stage("registration and identifiability"):
            problem = build_problem(robot, meas, components=components, fix_base=fix_base, tool_offset=tool_offset,
                                    **options)
        with stage("what the campaign determines"):
            notes = [f"note: {n}" for n in check_problem(problem)]
        with stage("identification (model selection and fit)"):
            result = problem.solve()
        warnings += check_result(robot, result)
    except (DataError, IdentificationError) as e:
        if type(e) not in (DataError, IdentificationError):
            raise
        # what may explain the failure, on the same line
        extra = likely_causes(robot, meas, components=components, tool_offset=tool_offset)
        extra += [f"warning: {w}" for w in warnings]
        if extra:
            raise type(e)(f"{e} ({'; '.join(extra)})") from e
        raise
    result.warnings = warnings + result.warnings  # kept in result.json
    if warn is not None:
        for line in [f"warning: {w}" for w in result.warnings] + notes:
            warn(line)
    return result
