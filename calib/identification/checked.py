"""The checked identification pipeline ``calib identify`` runs: :func:`identify_checked` is
:func:`calib.identify` with every check around it (the campaign against the robot, the campaign
against what it can identify, the result against physical sense)::

    result = identify_checked(robot, meas, strict=False, warn=print)

Each check raises a :class:`calib.exceptions.CalibError` leaf carrying the offending values, or
returns the warnings it found (strings, one line each) for the caller to print.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..data.checks import check_campaign
from ..data.measurements import Measurements
from ..exceptions import DataError, IdentificationError
from ..model.parametrisation import parse_components
from ..result import CalibrationResult
from ..robot import Robot

#: An identified model that still misses by more than this fraction of the reach (RMS) does not
#: explain the data: outliers, wrong joint order, wrong robot.
MAX_RMS_FRACTION = 0.01


def generic_identifiable(robot: Robot, *, components: str = "xyz", fix_base: bool = False, seed: int = 0,
                         tool_offset: np.ndarray | None = None) -> list[str]:
    """Names of the parameters that a varied campaign (random poses within the limits, every chain
    joint moving, the measured point at ``tool_offset`` [m] on the tool link) identifies: the most
    any campaign of this robot and instrument can determine. The campaign is made in the base
    frame, so no registration is needed (a point on the joint axes could not be registered)."""
    import pinocchio as pin

    from ..model.evaluator import KinematicEvaluator
    from ..model.sampling import sample_joints
    from .pipeline import build_problem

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
    fixed_point = problem.fixed_point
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
    """Check a result against physical sense (:func:`calib.identification.diagnosis.result_warnings`): refuse
    one that does not explain its data or holds non-finite values, warn about one that may be wrong.

    Returns:
        Warnings (one line each): orientation residuals beyond what any instrument gives, joint
        errors beyond manufacturing tolerances, an RMS carried by outlier poses a robust loss discounts.

    Raises:
        IdentificationError: non-finite parameters; an RMS residual after identification above
            :data:`MAX_RMS_FRACTION` of the robot's reach (judged by the median pose for a robust
            loss; with the plain loss the message says when a few outliers carry it and suggests
            ``--drop-outliers``); orientation residuals beyond
            :data:`calib.identification.diagnosis.ROTATION_RMS_MAX`.
    """
    from .diagnosis import result_warnings

    bad = [p.name for p in result.parameters if not np.isfinite(p.value)]
    if bad or not np.all(np.isfinite(result.instrument_T_base)):
        raise IdentificationError(f"non-finite identified values ({', '.join(bad) or 'instrument_T_base'})")
    return result_warnings(robot, result, MAX_RMS_FRACTION * robot.reach)


def terms_notes(problem, result: CalibrationResult, options: dict) -> tuple[list[str], list[str]]:
    """Notes and warnings on the joint-space terms (:mod:`calib.model.jointterms`): with the default
    (``model="auto"``, no ``terms``), which terms were not tried and why (the campaign does not cover
    their feature); forced terms the campaign does not cover (they extrapolate over the rest of the
    joint ranges: a warning); a payload given to a model that never has a compliance."""
    from ..model.jointterms import COMPLIANCE, JointTerms, no_torque_reason, not_covered, parse_kinds
    from .assembly import terms_loads

    terms = options.get("terms")
    tried = bool(problem.term_candidates)  # the default's candidates (none for camera data)
    kinds = tuple(problem.term_candidates) if tried else parse_kinds(terms) if terms is not None else ()
    notes, warnings = [], []
    if options.get("tool_per_session") and not problem.tool_per_session:
        notes.append("--tool-per-session changes nothing: the data have one session (no session column or array, or "
                     "one label)")
    if options.get("payload") is not None and COMPLIANCE not in kinds:
        notes.append("the payload given changes nothing: the model has no compliance (--terms compliance, or --model "
                     "auto, to have one)")
    if not kinds:
        return notes, warnings
    loads, gravity = terms_loads(problem.robot, problem.measurements, options.get("payload"), options.get("gravity"))
    cover = JointTerms.for_campaign(problem.robot, problem.Q, kinds, loads, gravity, covered=True)
    # no gravity torque anywhere (no mass, vertical axes): no compliance term has one, none was left out
    idle = COMPLIANCE in kinds and not np.any(cover.phi[:, cover.of_kinds([COMPLIANCE])]) and not any(
        t == COMPLIANCE for _, t, _, _ in cover.skipped)
    if tried:
        why = [not_covered(cover.skipped)] if cover.skipped else []
        if idle:
            why.append(f"compliance ({no_torque_reason(problem.robot, loads)})")
        if why:
            notes.append(f"joint-space terms not tried: {'; '.join(why)}")
    else:
        fitted = {(t["joint"], t["term"]) for t in result.joint_terms}
        out = [s for s in cover.skipped if (s[0], s[1]) in fitted]
        if out:
            warnings.append(f"forced joint-space terms the campaign does not cover: {not_covered(out)}; fitted where "
                            "their feature barely varies, they extrapolate over the rest of the joint ranges (the "
                            "default, --model auto without --terms, tries only the covered ones)")
    return notes, warnings


def identify_checked(
    robot: Robot,
    meas: Measurements,
    *,
    strict: bool = False,
    warn: Callable[[str], None] | None = None,
    components: str = "xyz",
    fix_base: bool = False,
    tool_offset: Sequence[float] | np.ndarray | None = None,
    any_gravity: bool = False,
    **options,
) -> CalibrationResult:
    """:func:`calib.identify` with :func:`check_campaign`, :func:`check_problem` and
    :func:`check_result` around it.

    A ``gravity`` option must be the Earth's (:func:`calib.model.jointterms.check_gravity`) unless
    ``any_gravity``.

    ``warn`` receives, once the result has passed the checks, each warning (``"warning: ..."``) and
    note (``"note: ..."``), one line each. Each stage that lasts is logged on stderr when it is not
    a terminal (:func:`calib._util.progress.stage`); a failed identification carries the warnings in its
    message instead, so that every refusal stays one line.

    Raises:
        CalibError leaves: see the checks, and :class:`calib.IdentificationProblem`.
    """
    from .._util.progress import stage
    from ..model.jointterms import check_gravity, gravity_warnings
    from .diagnosis import check_frames, check_scale, likely_causes, orientation_convention
    from .pipeline import build_problem

    with stage(f"checking {len(meas)} poses"):
        warnings = check_campaign(robot, meas, components=components, strict=strict)
        if options.get("gravity") is not None:
            warnings += gravity_warnings(check_gravity(options["gravity"], any_gravity))
        check_frames(robot, meas, fix_base=fix_base, components=components, tool_offset=tool_offset)
        check_scale(robot, meas, components=components, tool_offset=tool_offset)
        convention = orientation_convention(robot, meas)
        warnings += [convention] if convention else []
    try:
        with stage("registration and identifiability"):
            problem = build_problem(robot, meas, components=components, fix_base=fix_base, tool_offset=tool_offset,
                                    **options)
        with stage("what the campaign determines"):
            notes = [f"note: {n}" for n in check_problem(problem)]
        with stage("identification (model selection and fit)"):
            result = problem.solve()
        warnings += check_result(robot, result)
        more_notes, more_warnings = terms_notes(problem, result, options)
        notes += [f"note: {n}" for n in more_notes]
        warnings += more_warnings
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


def check_against_calibration(robot: Robot, meas: Measurements, result: CalibrationResult, path) -> None:
    """The checks identify made of its data, made of data read later for the calibration ``result``
    (``calib report``, ``calib verify``): identify's unit checks against ``robot`` (the nominal) and the
    points' spread against the nominal model's, naming how the calibration's own data were read.

    Raises:
        DataError: the data look like degrees or millimetres, or spread over another scale.
    """
    from .diagnosis import check_scale

    check_campaign(robot, meas, components=result.components)
    try:
        check_scale(robot, meas, components=result.components, tool_offset=result.tool_offset())
    except DataError as e:
        raise DataError(f"{path}: {e} (this calibration's data were read with "
                        f"--units {result.data_options.get('units', 'm')})") from e
