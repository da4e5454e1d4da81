"""The gauge: what is solved for, and who keeps a value the data cannot place (docs/error-model.md,
"Gauge").

- The *complete* parametrisation (:func:`calib.model.parametrisation.structural_parameters`): every
  parameter but the exact aliases that hold at every geometry, so that the model can represent the
  real robot (``problem.solved``, in the gauge's order).
- Some combinations of it still have no effect on any measurement: a motion of the second joint's
  frame that commutes with the first joint's motion is a constant motion of the instrument; a joint
  the campaign never moved merges with the next frame; with ``xy`` data the instrument's z does
  nothing. They are found by a rank test of the Jacobian at a randomly perturbed geometry (so that
  only dependencies holding at every geometry count, not those of exactly parallel nominal axes),
  with the columns in the gauge's order, instrument frame first (:func:`gauge_columns`). What is kept
  is ``problem.identifiable``, the only parameters ever solved for; the rest
  (``problem.unresolved``) stays at its nominal value, its effect carried by what absorbs it. So
  the instrument frame carries every motion indistinguishable from moving the instrument, and the
  joint origins of the calibrated URDF are right in the robot's own base frame.
- Fixed-point data (:func:`_fixed_point_gauge`): the rigid motion of robot and points together is
  the points'; without a known distance the scale is held by a row (:data:`SCALE_GAUGE_WEIGHT`).

Everything here works on the assembled problem's Jacobian in tangent directions (twists on the
current placements, where exact aliases are exact at every geometry) and on R of its QR.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..exceptions import DataError
from ..model.identifiability import ColumnAnalysis, analyse_columns, gauge_columns, triangular
from ..model.layout import INSTRUMENT, JOINTS, POINTS
from ..model.parametrisation import gauge_order, priority_order, structural_parameters

#: Size of the random perturbation of the geometry for the rank test [m] and [rad].
PERTURBATION = 1e-2
#: Relative tolerance of "dependent at the nominal geometry": URDFs write pi/2 to 9 or 10 digits,
#: so their parallel axes are parallel to ~1e-9 only.
NOMINAL_TOL = 1e-6
#: Poses per block of the block-wise QR (:func:`stacked_r`).
CHUNK = 8192
#: Candidate models (:func:`model_columns`).
MODELS = ("full", "offsets", "base-tool")
#: Weight of the scale convention's row without a known distance (a constraint in all but name:
#: the cost gained by shrinking is of the order of the noise).
SCALE_GAUGE_WEIGHT = 1e3


def fix_gauge(problem) -> None:
    """Set ``problem.order`` (the natural reporting order), ``solved``, ``aliases``, ``analysis``,
    ``identifiable``, ``unresolved`` and ``scale_gauge`` (module docstring)."""
    lay, robot, fix_base = problem.layout, problem.robot, problem.fix_base
    problem.order = priority_order(lay, robot, fix_base)
    fixed_point = bool(lay.of_kind(POINTS))
    # fixed-point data: the complete set of position data with an instrument frame (joint 1's
    # error frame is the instrument's), the fixed points in place of that frame
    with_instrument = fix_base and not fixed_point
    complete = set(structural_parameters(lay, robot, with_instrument).tolist()) - (
        set(range(6)) if fixed_point else set())
    terms = set(lay.terms_indices().tolist())
    problem.solved = np.array([i for i in gauge_order(lay, robot, with_instrument) if i in complete and i not in terms],
                              int)
    problem.aliases = np.array([i for i in problem.order if i not in complete], int)
    if not fixed_point:
        problem.analysis = rank_test(problem, problem.x0, seed=problem.seed, tol=problem.rank_tol, gauge=True)
        problem.identifiable = problem.solved[problem.analysis.kept]
        problem.unresolved = problem.solved[problem.analysis.dependent]
    else:
        _fixed_point_gauge(problem)
    problem.scale_gauge = None
    if fixed_point and not len(problem.distances):
        _hold_scale(problem)
    problem.identifiable_terms = terms_gauge(problem)


def terms_gauge(problem, x: np.ndarray | None = None) -> np.ndarray:
    """The joint-space terms the data can determine beside the gauge-fixed geometry: an
    order-preserving rank test of the identifiable parameters then the terms, at ``x`` (where the
    complete fit stands: its Jacobian then serves the cross-validation too), or without ``x`` at the
    gauge's perturbed geometry. A term that the geometry or the other terms make (exactly)
    redundant is held at 0: a compliance whose torque never varies (a vertical first axis), a
    harmonic of a joint that never moves, a last joint's terms with the measured point on its axis."""
    terms = problem.layout.terms_indices()
    if not len(terms):
        return np.zeros(0, int)
    cols = np.concatenate([problem.identifiable, terms])
    if x is None:
        an = rank_test(problem, problem.x0, seed=problem.seed, tol=problem.rank_tol, columns=cols)
    else:
        J = problem.evaluate(x, problem.all_rows)[1]
        an = analyse_columns(triangular(J[:, cols] * problem.col_scale[cols]), problem.rank_tol)
    kept = cols[an.kept]
    return kept[np.isin(kept, terms)]


def _fixed_point_gauge(problem) -> None:
    """A rigid motion of the robot together with its fixed points leaves every residual's length
    unchanged but, at a nonzero residual, not the residual itself (it turns it), so a rank test of
    this Jacobian does not see the rotations. The rank test is therefore made as for position data
    with an instrument frame, whose twist is that rigid motion: the instrument's six columns first,
    then the tool and the joints; what depends on them (joint 1's error frame, joint 2's components
    along joint 1's axis, ...) is held at its URDF value. The fixed points are then solved with
    what is kept, and a second rank test with their columns first holds whatever else they absorb."""
    sl = problem.layout.point_slice()
    pts = np.arange(sl.start, sl.stop)
    rest = np.array([i for i in problem.solved if i not in set(pts.tolist())], int)
    cols = np.concatenate([np.arange(6), rest])
    an = rank_test(problem, problem.x0, seed=problem.seed, tol=problem.rank_tol, gauge=True, columns=cols)
    kept = cols[an.kept]
    cand = np.concatenate([pts, kept[kept >= 6]])
    an2 = rank_test(problem, problem.x0, seed=problem.seed, tol=problem.rank_tol, gauge=True, columns=cand)
    problem.analysis = an
    problem.identifiable = cand[an2.kept]
    problem.unresolved = np.array([i for i in problem.solved if i not in set(problem.identifiable.tolist())], int)


def _hold_scale(problem) -> None:
    """Fixed-point data without a known distance: the distance between the two fixed points
    farthest apart is held at its value under the URDF, d0 [m], by a row of weight
    :data:`SCALE_GAUGE_WEIGHT`; ``problem.scale_gauge = (id_a, id_b, d0)``."""
    lay = problem.layout
    c = problem.x0[lay.point_slice()].reshape(-1, 3)
    dd = np.linalg.norm(c[:, None] - c[None], axis=2)
    a, b = np.unravel_index(int(np.argmax(dd)), dd.shape)
    problem.scale_gauge = (lay.point_ids[a], lay.point_ids[b], float(dd[a, b]))
    s0 = lay.point_slice().start
    problem.distances.pairs = [(s0 + 3 * int(a), s0 + 3 * int(b), float(dd[a, b]), SCALE_GAUGE_WEIGHT)]
    problem.rank_cache.clear()  # the gauge's rank tests were made without this row


def model_columns(problem, model: str) -> np.ndarray:
    """Parameters (indices into x) free in a candidate model (priority order).

    - ``"full"``: the gauge-fixed complete parametrisation ``problem.identifiable``;
    - ``"base-tool"``: the instrument frame (unless ``fix_base``; for fixed-point data, the
      fixed points) and the tool parameters;
    - ``"offsets"``: base-tool plus one offset per joint of the chain: rotation about a
      revolute joint's own axis (translation along a prismatic one), in its error frame, for
      every joint after the first (the first one's is the base's, unless ``fix_base``) and
      before the last (the last one's moves exactly into the tool point or frame).

    Every candidate is restricted to what the data can determine: ``identifiable`` for the complete
    set; for the reduced ones, whose joints keep their nominal alignments, the gauge's rank test at
    the nominal geometry itself (on the seed's SCARA, whose axes are exactly parallel, the tool's
    height is the instrument's z), so no candidate has a direction the data cannot see.

    Raises:
        DataError: unknown model name.
    """
    lay, robot = problem.layout, problem.robot
    fixed_point = bool(lay.of_kind(POINTS))
    # fixed points first: they, not joint 1, carry the rigid motion of robot and points
    base = list(range(lay.point_slice().start, lay.point_slice().stop)) + (
        [] if problem.fix_base else lay.instrument_parameters().tolist())
    tool = lay.tool_parameters().tolist() + lay.camera_indices().tolist()  # with a camera's intrinsics
    if model == "full":
        return problem.identifiable.copy()
    if model == "base-tool":
        cols = np.array(base + tool, int)
    elif model == "offsets":
        offs = []
        for k, j in enumerate(robot.chain):
            # joint 1's offset is the instrument's (or, for fixed-point data, the rotation of the
            # robot and the points together: the base-placement gauge); the last's is the tool's
            if (k == 0 and (not problem.fix_base or fixed_point)) or k == len(robot.chain) - 1:
                continue
            a = int(np.argmax(np.abs(j.axis)))
            offs.append(lay.joint_slice(k).start + (a if j.kind == "prismatic" else 3 + a))
        cols = np.array(base + offs + tool, int)
    else:
        raise DataError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
    reduced = problem.reduced_columns
    if model not in reduced:
        an = rank_test(problem, problem.x0, columns=cols, gauge=True, perturb=False, tol=NOMINAL_TOL)
        reduced[model] = cols[an.kept]
    return reduced[model].copy()


def rank_test(problem, x: np.ndarray, *, seed: int | None = None, tol: float | None = None, perturb: bool = True,
              columns: np.ndarray | None = None, rows: np.ndarray | None = None,
              gauge: bool = False) -> ColumnAnalysis:
    """Rank test of ``columns`` (default: the complete set), scaled, in tangent directions (exact
    aliases exact), at a geometry randomly perturbed by :data:`PERTURBATION` around ``x`` (default)
    or exactly at ``x`` (``perturb=False``): order-preserving
    (:func:`calib.model.identifiability.analyse_columns`), or with ``gauge`` the choice of held columns
    that does not depend on the perturbation (:func:`~calib.model.identifiability.gauge_columns`)."""
    cols = problem.solved if columns is None else np.asarray(columns, int)
    rng = np.random.default_rng(problem.seed if seed is None else seed)
    x = np.array(x, dtype=float, copy=True)
    if perturb:
        x[problem.solved] += PERTURBATION * rng.standard_normal(len(problem.solved))
    if rows is None:
        W = tangent_r(problem, x)[:, cols]
    else:
        W = stacked_r(problem, lambda chunk: tangent_jacobian(problem, x, chunk)[:, cols] * problem.col_scale[cols],
                      rows)
    return (gauge_columns if gauge else analyse_columns)(W, problem.rank_tol if tol is None else tol)


def tangent_r(problem, x: np.ndarray) -> np.ndarray:
    """R (P x P) of a QR of the scaled tangent Jacobian (:func:`tangent_jacobian` times
    ``col_scale``) at ``x`` over every pose, kept for the last few geometries: R[:, cols] has the
    Gram matrix of J[:, cols], so the rank tests of every candidate model and the natural report at
    one geometry share one kinematics pass."""
    key = (np.asarray(x, float).tobytes(), problem.whitening.rotation_weight)
    cache = problem.rank_cache
    if key not in cache:
        if len(cache) >= 4:
            cache.pop(next(iter(cache)))
        x = np.array(x, dtype=float, copy=True)
        cache[key] = stacked_r(problem, lambda chunk: tangent_jacobian(problem, x, chunk) * problem.col_scale)
    return cache[key]


def stacked_r(problem, block, rows: np.ndarray | None = None) -> np.ndarray:
    """R of a QR of the matrix stacked from ``block(chunk)`` over chunks of :data:`CHUNK` poses of
    ``rows`` (default all): what a rank test or a projection needs of an N-row matrix (column inner
    products), in O(CHUNK p) memory. ``block`` returns the rows of its poses as the problem stacks
    them, pose rows then the global rows (known distances): those are kept once, with the last chunk."""
    rows = problem.all_rows if rows is None else np.asarray(rows)
    R = None
    extra = len(problem.distances)  # rows every block ends with
    for s in range(0, max(len(rows), 1), CHUNK):
        B = block(rows[s : s + CHUNK])
        if extra and s + CHUNK < len(rows):
            B = B[:-extra]
        R = B if R is None else np.vstack([R, B])
        if R.shape[0] > R.shape[1]:
            R = np.linalg.qr(R, mode="r")
    return R


def tangent_jacobian(problem, x: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """Jacobian at ``x`` (all parameters) with base and joint columns in tangent directions (twists
    on the current placements, no exp6 chain rule): the directions in which exact aliases are exact
    at every geometry."""
    rows = problem.all_rows if rows is None else np.asarray(rows)
    return problem.stack(x, *problem.kinematics.measure(x, rows, tangent=True), rows)[1]


def tangent_to_coordinates(problem, J: np.ndarray, x: np.ndarray, inverse: bool = False) -> np.ndarray:
    """Columns of a Jacobian at ``x`` (... x P) mapped from tangent directions to the coordinates x
    (the exp6 chain rule: every instrument twist's and joint error's 6 columns times ``Jexp6`` of
    its coordinates), or back with ``inverse``; a new array. The mapping is linear in the columns,
    so it serves J itself or R of its QR."""
    lay = problem.layout
    out = np.array(J, dtype=float, copy=True)
    blocks = [b.indices for b in lay.of_kind(INSTRUMENT)]
    blocks += [np.arange(lay.joint_slice(k).start, lay.joint_slice(k).stop) for k in range(lay.n_joints)
               if lay.of_kind(JOINTS)]
    for b in blocks:
        M = pin.Jexp6(x[b])
        out[..., b] = out[..., b] @ (np.linalg.inv(M) if inverse else M)
    return out
