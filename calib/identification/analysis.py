"""Analysis of a solution: what the data determine, how well, and whether it is physically sane.

Contract: functions of a built :class:`calib.IdentificationProblem`, a full parameter
vector ``x`` at a minimum and the free parameters of the fit. Nothing here fits; everything is
computed from the Jacobian at ``x`` and the residual there.

- :func:`weak_at_nominal`: which gauge-fixed parameters are determined only through the real
  robot's deviation from the nominal geometry's exact alignments (exactly parallel axes), and
  :func:`significant`: whether freeing them lowers the cost by more than the noise would.
- :func:`prune_undetermined`: parameters whose std exceeds a fraction of the reach.
- :func:`uncertainty`: covariance, std, condition number, weak directions, correlations and the
  predicted position std, with or without a prior.
- :func:`natural_identifiability`: the identifiability report in the natural order (joint offsets
  and link lengths before their aliases), and :func:`absorbed_by`.
- :func:`outliers`, :func:`robust_sigma`, :func:`check_sane`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..exceptions import IdentificationError
from ..model.identifiability import analyse_columns, triangular
from ..result import WeakDirection
from .gauge import NOMINAL_TOL
from .residuals import POSITION, ROTATION
from .rows import row_weights
from .solver import MAX_STD_FRACTION, prior_scale

#: At a given geometry only exact dependencies (round-off level) count.
EXACT_TOL = 1e-12
#: A reported alias must reproduce the dependent column to this relative residual at the solution.
ALIAS_RESIDUAL = 1e-6
#: Relative singular-value cut-off of the "absorbed by" least squares.
ABSORBED_RCOND = 1e-6
#: Singular values below this fraction of the largest are reported as weak directions.
WEAK_RATIO = 1e-2
#: Parameter pairs more correlated than this are listed in the result.
CORRELATION_THRESHOLD = 0.95
#: Confidence of the F-test that decides whether weakly determined parameters are freed.
SIGNIFICANCE = 0.999
#: A fit whose RMS residual is below this [m] fits to round-off: nothing more is significant.
ROUND_OFF = 1e-12
#: A joint error is insane when it exceeds these bounds by more than 3 standard deviations:
#: translation [m] as a fraction of the reach (and at most MAX_JOINT_TRANSLATION), rotation [rad].
MAX_TRANSLATION_FRACTION = 0.1
MAX_JOINT_TRANSLATION = 0.25
MAX_JOINT_ROTATION = np.pi / 4


def nominal_joints(problem, x: np.ndarray) -> np.ndarray:
    """``x`` with the joint errors reset to their initial values (instrument frame and tool kept)."""
    x_nom = x.copy()
    joints = np.array([i for i in range(len(x)) if problem.layout.is_joint(i)], int)
    x_nom[joints] = problem.x0[joints]
    return x_nom


def weak_at_nominal(problem, x: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Parameters of ``cols`` that are dependent (to :data:`calib.identification.gauge.NOMINAL_TOL`; the F-test
    decides what is freed) at the *nominal* joint geometry (the
    joint errors of ``x`` reset to their initial values, the instrument frame and tool kept): they
    are determined only through the real robot's deviation from the URDF's exact alignments
    (exactly parallel or intersecting axes), a property of the model and the poses, not of the
    noise. A UR5's parallel axes make two such directions, the planar SCARA grid the tool's height
    (the instrument's z is the same motion)."""
    an = problem.rank_test(nominal_joints(problem, x), tol=NOMINAL_TOL, perturb=False, columns=cols)
    return np.asarray(cols)[an.dependent]


def significant(cost_small: float, cost_big: float, n_extra: int, m: int, p_big: int) -> bool:
    """F-test: does the larger model (``n_extra`` more parameters, ``p_big`` in all, ``m`` data
    rows) lower the cost more than noise would, at :data:`SIGNIFICANCE`? A model that already fits
    to round-off needs nothing more."""
    if n_extra <= 0 or np.sqrt(cost_small / max(m, 1)) < ROUND_OFF:
        return False
    from scipy.special import fdtri  # the F quantile (scipy.stats costs 0.4-1 s to import, this 0.2 s: only here)

    dof = max(m - p_big, 1)
    noise = max(cost_big / dof, (ROUND_OFF**2))
    F = (cost_small - cost_big) / n_extra / noise
    return bool(F > fdtri(n_extra, dof, SIGNIFICANCE))


def prune_undetermined(problem, J: np.ndarray, fitted: np.ndarray, r: np.ndarray,
                       linearised: bool = False) -> np.ndarray:
    """Drop from ``fitted`` parameters whose standard deviation exceeds ``MAX_STD_FRACTION`` of
    the robot's reach (in scaled units, rotations times the reach): a direction the data
    separate only by noise is not determined, whatever the rank test said. Of the offending
    parameters the last in the natural order goes first, then the test is redone.

    The noise is the RMS of ``r`` (at a minimum of the ``fitted`` parameters), or with
    ``linearised`` what the problem linearised at ``J`` cannot fit (the residual of its least
    squares over ``fitted``): where a fit starts, ``r`` is mostly misfit, not noise."""
    rank = {int(i): k for k, i in enumerate(problem.order)}
    fitted = np.asarray(fitted, int)
    m = J.shape[0]
    # the std need only the columns' Gram matrix: R of the scaled columns serves every subset
    R = triangular(J[:, fitted] * problem.col_scale[fitted])
    if linearised and m > len(fitted):
        rho = abs(float(np.linalg.qr(np.column_stack([J[:, fitted] * problem.col_scale[fitted], r]),
                                     mode="r")[-1, -1]))
        r = np.array([rho])  # only |r| is used below
    at = {int(c): k for k, c in enumerate(fitted)}
    while len(fitted):
        A = R[:, [at[int(c)] for c in fitted]]
        n = A.shape[1]
        sigma = np.sqrt(r @ r / max(m - n, 1))
        _, S, Vt = np.linalg.svd(A, full_matrices=False)
        with np.errstate(divide="ignore"):
            std = sigma * np.sqrt(np.sum((Vt.T / S) ** 2, axis=1))
        bad = np.flatnonzero(~(std <= MAX_STD_FRACTION * problem.robot.reach))
        if len(bad) == 0:
            return fitted
        worst = max(bad, key=lambda b: rank.get(int(fitted[b]), len(rank)))
        fitted = np.delete(fitted, worst)
    return fitted


@dataclass
class Uncertainty:
    """Uncertainty of a fit (:func:`uncertainty`); std in the parameters' units."""

    noise: float
    std: dict[int, float]
    condition_number: float
    chi2_per_dof: float | None = None
    weak: list[WeakDirection] = field(default_factory=list)
    correlations: list[dict] = field(default_factory=list)
    prediction_std_rms: float = 0.0
    #: the fitted parameters' covariance in natural units (m, rad, rad/(N m), px for intrinsics):
    #: ``{"columns": the fitted indices into x, "matrix": p x p}``, None when nothing is fitted
    covariance: dict | None = None


def uncertainty(problem, J: np.ndarray, r: np.ndarray, fitted: np.ndarray, prior: float,
                rows: np.ndarray) -> Uncertainty:
    """Covariance of the ``fitted`` parameters from the Jacobian ``J`` (data rows, all parameters)
    and the residual ``r`` at the solution: ``sigma^2 (A^T A + prior P)^-1`` in scaled units, with
    sigma^2 = |r|^2 / (m - effective number of parameters)."""
    lay = problem.layout
    s_id = problem.col_scale[fitted]
    A = J[:, fitted] * s_id
    joint = lay.prior_mask[fitted]
    m, n = A.shape
    if prior > 0:
        # posterior covariance: the prior rows sqrt(prior) D (calib.identification.solver.prior_scale), in scaled units
        A_aug = np.vstack([A, np.sqrt(prior) * np.diag(prior_scale(problem, fitted) * s_id)[joint]])
        n_eff = float(np.trace(np.linalg.solve(A_aug.T @ A_aug, A.T @ A)))
    else:
        A_aug, n_eff = A, float(n)
    sigma = float(np.sqrt(r @ r / max(m - n_eff, 1)))
    # rows in metres of the stated noise (weights): chi-square per degree of freedom, ~1 if it is right
    chi2 = None if not getattr(problem, "noise_reference", None) else (sigma / problem.noise_reference) ** 2
    if n == 0:
        return Uncertainty(sigma, {}, 1.0, chi2)
    _, S, Vt = np.linalg.svd(triangular(A_aug), full_matrices=False)  # R: the same S and V, p x p
    cond = float(S[0] / S[-1]) if S[-1] > 0 else float("inf")
    with np.errstate(divide="ignore"):
        V_S = Vt.T / S
    std = sigma * np.sqrt(np.sum(V_S**2, axis=1)) * s_id
    correlations = _correlations(V_S @ V_S.T, [lay.names[i] for i in fitted])
    weak = []
    for i in np.argsort(S)[:5]:
        rel = S[i] / S[0]
        if rel >= WEAK_RATIO and weak:
            break
        v = Vt[i]
        top = np.argsort(-np.abs(v))[:4]
        comps = {lay.names[fitted[t]]: float(v[t]) for t in top if abs(v[t]) > 0.1}
        weak.append(WeakDirection(float(rel), float(sigma / S[i]), comps))
    root = sigma * s_id[:, None] * np.where(np.isfinite(V_S), V_S, 0.0)  # covariance = root root^T
    return Uncertainty(sigma, dict(zip(fitted.tolist(), std.tolist(), strict=True)), cond, chi2, weak, correlations,
                       _prediction_std(problem, A, V_S, rows, sigma),
                       {"columns": np.asarray(fitted), "matrix": root @ root.T})


def _prediction_std(problem, A, V_S, rows, sigma) -> float:
    """RMS over the poses of sigma sqrt(trace(J_i (A^T A)^-1 J_i^T)) for the first marker's
    measured axes [m]: the predicted position uncertainty of the model at the measured poses."""
    valid = problem.row_valid[rows]
    first = np.broadcast_to((problem.row_marker == 0) & (problem.row_kind == POSITION), valid.shape)
    first = np.concatenate([first[valid], np.zeros(A.shape[0] - int(valid.sum()), bool)])  # global rows
    owner = np.repeat(np.arange(len(rows))[:, None], valid.shape[1], axis=1)[valid]
    # rows of J_i (A^T A)^-1/2, J_i in metres: the weighted rows divided by their weights
    B = (A[first] / row_weights(problem, rows)[first][:, None]) @ V_S
    var = np.bincount(owner[first[: len(owner)]], weights=np.sum(B**2, axis=1), minlength=len(rows))
    return float(sigma * np.sqrt(np.mean(var)))


def _correlations(cov: np.ndarray, names: list[str], threshold: float = CORRELATION_THRESHOLD) -> list[dict]:
    """Pairs of fitted parameters with |correlation| > threshold, strongest first (at most 20)."""
    d = np.sqrt(np.diag(cov))
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = cov / np.outer(d, d)
    iu = np.triu_indices(len(names), 1)
    vals = np.nan_to_num(rho[iu])
    pick = np.flatnonzero(np.abs(vals) > threshold)
    pick = pick[np.argsort(-np.abs(vals[pick]))][:20]
    return [{"a": names[iu[0][p]], "b": names[iu[1][p]], "rho": float(vals[p])} for p in pick]


def absorbed_by(problem, J: np.ndarray, kept: np.ndarray, dep: np.ndarray) -> dict[int, dict[str, float]]:
    """For every parameter in ``dep``, the ``kept`` ones that absorb it: ``J[:, dep] = J[:, kept] @
    beta`` at the solution (coefficients in natural units)."""
    if len(dep) == 0 or len(kept) == 0:
        return {int(d): {} for d in dep}
    # In scaled units (rotations times the reach, so m against m), truncating directions the
    # kept columns barely separate: nearly parallel axes would otherwise give coefficients of 1e9.
    s_i, s_d = problem.col_scale[kept], problem.col_scale[dep]
    beta_s, *_ = np.linalg.lstsq(J[:, kept] * s_i, J[:, dep] * s_d, rcond=ABSORBED_RCOND)
    beta = beta_s * s_i[:, None] / s_d[None, :]  # J_dep = J_kept @ beta, natural units
    out = {}
    for c, d in enumerate(dep):
        out[int(d)] = {
            problem.layout.names[kept[k]]: float(beta[k, c])
            for k in np.argsort(-np.abs(beta_s[:, c]))
            if abs(beta_s[k, c]) > 1e-6
        }
    return out


def natural_identifiability(problem, x: np.ndarray, fitted: np.ndarray, nominal: bool = False,
                            solution_r: np.ndarray | None = None) -> dict:
    """What the fit determined, reported in the natural order (instrument frame, joint offsets,
    tool, link translations, other rotations) over *every* parameter, so that joint offsets and
    link lengths come before their aliases, whichever member the exported parametrisation keeps.

    A parameter's direction (tangent column at ``x``) is *determined* when it lies in the span of
    the fitted parameters' columns (to :data:`ALIAS_RESIDUAL`): then, in natural order, it is
    identifiable if independent of the ones kept before it, else absorbed by them. A direction
    outside that span was held at nominal (weakly determined: the data separate it only through
    the real robot's deviation from the nominal alignments, not significantly here).

    With ``nominal`` (the complete fit freed no weakly determined parameter: the data do not tell
    the robot's alignments from the URDF's), the report is made at the nominal joint
    geometry (:func:`nominal_joints`), so that noise-level tilts do not decide it: what is
    identifiable is a property of the model and the poses, not of the noise. The "absorbed by"
    coefficients are always those at ``x`` (the identified link lengths).

    ``solution_r``: R of a QR of the Jacobian at ``x`` over every pose and parameter, if the
    caller has it (then the solution's geometry costs no kinematics pass here).

    Returns:
        ``{"order": "natural", "identifiable": [names], "absorbed_by": {name: {name: coef}},
        "weakly_determined": [names]}``.
    """
    fitted = np.asarray(fitted, int)
    x_sol, x = x, (nominal_joints(problem, x) if nominal else x)
    cols = np.array(list(problem.order) + [i for i in problem.solved if i not in set(problem.order.tolist())], int)
    names = problem.layout.names
    # Everything below needs only inner products of the columns: work on R of a QR of
    # [fitted (exp coordinates) | every parameter (tangent)], scaled; O(p^2) memory. The tangent
    # Jacobian's R serves for both blocks (the exp coordinates are its columns times the chain rule).
    nf = len(fitted)
    scale = problem.col_scale
    R_T = problem.tangent_r(x)
    F = problem.tangent_to_coordinates(R_T / scale, x)[:, fitted] * scale[fitted]
    R = np.linalg.qr(np.hstack([F, R_T]), mode="r")
    T = R[:, nf:]
    norm = np.linalg.norm(T[:, cols], axis=0)
    miss = np.linalg.norm(T[nf:, cols], axis=0)  # what the fitted columns do not span
    in_span = (miss <= ALIAS_RESIDUAL * np.maximum(norm, 1e-300)) | (norm <= EXACT_TOL * max(np.linalg.norm(T, 2),
                                                                                             1e-300))
    inside, outside = cols[in_span], cols[~in_span]
    an = analyse_columns(T[:, inside], problem.rank_tol)
    kept, dep = inside[an.kept], inside[an.dependent]
    # the coefficients are those of the solution's own geometry (the real link lengths), in natural
    # units: absorbed_by scales the columns itself
    if x is x_sol:
        T_sol = T / scale
    elif solution_r is not None:
        T_sol = problem.tangent_to_coordinates(solution_r, x_sol, inverse=True)  # the same Gram as J_tangent's
    else:
        T_sol = problem.stacked_r(lambda chunk: problem.tangent_jacobian(x_sol, chunk))
    absorbed = absorbed_by(problem, T_sol, kept, dep)
    return {
        "order": "natural",
        "identifiable": [names[i] for i in kept],
        "absorbed_by": {names[d]: absorbed.get(int(d), {}) for d in dep},
        "weakly_determined": [names[d] for d in outside],
    }


def robust_sigma(problem, x: np.ndarray, rows: np.ndarray) -> float:
    """1.4826 * median |residual row| [m]: a noise estimate that outliers do not inflate."""
    r, _ = problem.evaluate(x, rows, jacobian=False)
    return float(max(1.4826 * np.median(np.abs(r)), 1e-15))


def outliers(problem, x: np.ndarray, rows: np.ndarray, sigma: float, threshold: float) -> list[int]:
    """Indices of the poses with a residual row beyond ``threshold`` robust sigmas (``sigma``; for
    pose data each kind of row, position and rotation, against its own robust sigma)."""
    r, _ = problem.evaluate(x, rows, jacobian=False)
    valid = problem.row_valid[rows]
    full = np.zeros(valid.shape)
    full[valid] = r[: int(valid.sum())]  # fixed-point data: the known-distance rows are no pose's
    scale = np.full(valid.shape[1], float(sigma))
    if len(set(problem.row_kind.tolist())) > 1:
        # position and rotation rows are on the same scale only if the rotation weight is right: each
        # kind is judged against its own robust sigma
        for name in (ROTATION, POSITION):
            kind = problem.row_kind == name
            vals = np.abs(full[:, kind][valid[:, kind]])
            if vals.size:
                scale[kind] = max(1.4826 * np.median(vals), 1e-15)
    ratio = np.abs(full) / scale
    bad = ratio.max(axis=1) > threshold
    # noise-free data: round-off is not an outlier
    bad &= np.abs(full).max(axis=1) > 1e-9
    return [int(i) for i in np.asarray(rows)[bad]]


def check_sane(problem, x: np.ndarray, std: dict[int, float]) -> None:
    """Refuse joint errors that are, beyond their uncertainty, larger than a real robot's: wrong
    URDF, joint order, units or tool link. A direction the data barely determine (large std) is not
    held against the model: how far it went says nothing of the robot.

    Bounds: translation ``min(MAX_TRANSLATION_FRACTION * reach, MAX_JOINT_TRANSLATION)`` [m],
    rotation ``MAX_JOINT_ROTATION`` [rad], each exceeded by more than 3 standard deviations (norms
    over the joint's three components; a parameter without std counts with std 0).

    Raises:
        IdentificationError: naming the joint and its error.
    """
    lay = problem.layout
    max_t = min(MAX_TRANSLATION_FRACTION * problem.robot.reach, MAX_JOINT_TRANSLATION)
    for k, name in enumerate(problem.robot.chain_names):
        s = lay.joint_slice(k)
        xj = x[s] - problem.x0[s]
        sj = np.array([std.get(i, 0.0) for i in range(s.start, s.stop)])
        t, r = np.linalg.norm(xj[:3]), np.linalg.norm(xj[3:])
        if t - 3 * np.linalg.norm(sj[:3]) > max_t or r - 3 * np.linalg.norm(sj[3:]) > MAX_JOINT_ROTATION:
            terms = lay.terms_indices()
            why = ("with joint-space terms the campaign does not tell apart from the geometry (narrow joint "
                   "ranges?): identify with fewer terms (--terms none)" if np.any(x[terms] != 0) else
                   "wrong URDF (not the measured robot's?), joint order, units, or tool link?")
            raise IdentificationError(
                f"identified error of {name} ({1e3 * t:.1f} mm, {r:.3f} rad) is beyond sane bounds "
                f"({1e3 * max_t:.0f} mm = 10 % of the reach (at most 250 mm), {MAX_JOINT_ROTATION:.3f} rad, by more "
                f"than 3 std): {why}"
            )
