"""The solver: nonlinear least squares of one candidate model, with scipy's ``least_squares``.

Contract: given a built :class:`calib.IdentificationProblem`, the free parameters (indices
into the full vector ``x``), the poses, a prior strength and a loss, :func:`fit` returns the full
parameter vector at the minimum and scipy's result. It never decides *which* parameters are free
(that is the problem's gauge, :attr:`~calib.IdentificationProblem.identifiable`, and the
model choice); it only minimises

    sum rho(r_i(x)^2) + prior * |D (x_J - x0_J)|^2

over the free parameters, with the analytic Jacobian (Pinocchio's regressor, :mod:`calib.model.evaluator`).

Method: MINPACK's Levenberg-Marquardt (``method="lm"``) for least squares, TRF for the robust losses.

Stopping rule: the free parameters are a full-rank set (the gauge removed every exact dependency),
so Gauss-Newton steps converge quadratically to an isolated minimum; the solver stops once a step
lowers the cost by less than ``tol`` relative to it (``ftol``) or moves the parameters by less than
``tol`` relative to them (``xtol``): round-off of the noise level, not a walk along a flat valley.
Noise-free data still fit to ~1e-16 m (the cost falls by orders of magnitude per step until then).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..exceptions import IdentificationError
from . import gauss_newton

#: Relative decrease of the cost (and relative step) below which the solver stops.
TOL = 1e-10
#: Trust-region scale of the solver's unknowns: 1 cm, and 1 cm at the reach for rotations.
STEP_SCALE = 1e-2
LOSSES = ("linear", "soft_l1", "huber")
#: A direction whose standard deviation exceeds this fraction of the reach [m] (rotations times the
#: reach) is not one a calibration can use: no step moves along it (:mod:`calib.identification.gauss_newton`),
#: and the data do not determine it (:func:`calib.identification.analysis.prune_undetermined`): it is held at
#: its URDF value. On FIGAROH's TIAGo data a wrist tilt of 5.0 % (std 96 mm at the 1.93 m reach) freed by a 5 %
#: bound half-truncated the fit (3.22 mm held out on other days where any bound of 2-4 % gives 2.80-2.81 mm).
MAX_STD_FRACTION = 0.025
#: Evaluation budget of a least-squares fit (each a residual and its Jacobian).
MAX_NFEV = 200
#: Poses a joint's lever arm is averaged over (:func:`lever_arms`), and its least value, a fraction of
#: the reach (a joint whose origin is at the measured point still has its rotations held by the prior).
LEVER_POSES = 200
MIN_LEVER = 0.05


@dataclass(frozen=True)
class Fit:
    """One solved candidate.

    Attributes:
        x: the full parameter vector at the minimum.
        cols: the free parameters (indices into x).
        cost: sum of squared data residuals at x [m^2] (prior rows excluded, linear loss).
        nfev, status, message, success: scipy's.
    """

    x: np.ndarray
    cols: np.ndarray
    cost: float
    nfev: int
    status: int
    message: str
    success: bool


def fit(
    problem,
    cols: np.ndarray,
    prior: float = 0.0,
    rows: np.ndarray | None = None,
    start: np.ndarray | None = None,
    loss: str = "linear",
    f_scale: float = 1.0,
    tol: float = TOL,
    max_nfev: int | None = None,
) -> Fit:
    """Least-squares fit of the parameters ``cols`` of ``problem`` on the poses ``rows``.

    Minimises ``sum rho(r_i^2) + prior * |D (x_J - x0_J)|^2`` over the free joint parameters
    x_J, with D = 1 for translations and the reach [m] for rotations: a Gaussian prior (MAP,
    Tikhonov) of std ``sigma / sqrt(prior)`` [m] on joint translations and that over the reach
    [rad] on joint rotations, sigma the noise. The prior enters as extra residual rows
    ``sqrt(prior) D (x_J - x0_J)``, never robustified, so the analytic Jacobian stays.

    Args:
        problem: a built :class:`calib.IdentificationProblem`.
        cols: free parameters (indices into the full vector); the others stay at ``start``.
        prior: lambda >= 0.
        rows: poses (default all).
        start: full parameter vector to start from (default the problem's initial values).
        loss: ``"linear"``, ``"soft_l1"`` or ``"huber"`` (scipy), applied to the data rows.
        f_scale: scipy's soft margin of the robust loss [m].
        tol: relative cost decrease and relative step below which the solver stops.
        max_nfev: evaluation budget (default :data:`MAX_NFEV` for least squares, 100 (p + 1) for
            the robust losses). A fit still improving when it is spent returns its best point with
            ``status`` 0 (the caller warns), never an error.

    Raises:
        IdentificationError: the solver failed or diverged (non-finite values).
    """
    rows = problem.all_rows if rows is None else np.asarray(rows)
    cols = np.asarray(cols, int)
    obj = _Objective(problem, cols, prior, rows, (problem.x0 if start is None else start).copy())
    if len(cols) == 0:
        r = problem.evaluate(obj.x_start, rows, jacobian=False)[0]
        return Fit(obj.x_start, cols, float(r @ r), 1, 1, "nothing to fit", True)
    if loss == "linear":
        # calib's rank-revealing Gauss-Newton: no step along a direction this campaign cannot determine
        try:
            sol = gauss_newton.solve(lambda y: (obj.fun(y), obj.jac(y)), len(cols), problem.col_scale[cols],
                                     n_prior=obj.n_prior, usable_std=MAX_STD_FRACTION * problem.robot.reach,
                                     tol=tol, max_nfev=max_nfev or MAX_NFEV)
        except (ValueError, np.linalg.LinAlgError) as e:
            raise IdentificationError(f"least-squares solver failed: {e}") from e
        if not np.all(np.isfinite(sol.y)) or not np.isfinite(sol.cost):
            raise IdentificationError("the solver produced non-finite values (diverged)")
        return obj.result(sol.y, sol.nfev, sol.status, sol.message, sol.success)
    n_data = int(problem.row_valid[rows].sum())
    sol = _least_squares(obj.fun, len(cols), jac=obj.jac, method="trf", tr_solver="exact",
                         loss=_data_only_loss(loss, n_data) if obj.n_prior else loss, f_scale=f_scale,
                         x_scale=STEP_SCALE * problem.col_scale[cols], ftol=tol, xtol=tol, gtol=tol,
                         max_nfev=max_nfev or 100 * (len(cols) + 1))
    if sol.status < 0:
        raise IdentificationError(f"the solver did not converge: {sol.message}")
    return obj.result(sol.x, int(sol.nfev), int(sol.status), str(sol.message), bool(sol.success))


class _Objective:
    """The residual of :func:`fit` in its unknowns ``y`` (the free parameters' deviations from
    ``x_start``): the data rows, then the prior rows ``sqrt(prior) D (x_J - x0_J)``."""

    def __init__(self, problem, cols: np.ndarray, prior: float, rows: np.ndarray, x_start: np.ndarray) -> None:
        self.problem, self.cols, self.rows, self.x_start = problem, cols, rows, x_start
        scale = prior_scale(problem, cols) if prior > 0 else np.zeros(len(cols))  # no prior: no prior rows
        self.joint = np.flatnonzero(scale)
        self.D = scale[self.joint]
        self.sq = np.sqrt(prior) if prior > 0 else 0.0
        self.n_prior = len(self.joint) if self.sq else 0
        self.dx0 = (x_start - problem.x0)[cols[self.joint]]
        # a fit of no joint parameter (the instrument and tool frames) needs no kinematic regressor
        self.joints = any(problem.layout.is_joint(int(c)) for c in cols)

    def x_of(self, y: np.ndarray) -> np.ndarray:
        x = self.x_start.copy()
        x[self.cols] += y
        return x

    def fun(self, y: np.ndarray) -> np.ndarray:
        # residual and Jacobian in one pass of the kinematics: a solver asks for both at the same point
        r = self.problem.evaluate(self.x_of(y), self.rows, joints=self.joints)[0]
        return np.concatenate([r, self.sq * self.D * (self.dx0 + y[self.joint])]) if self.sq else r

    def jac(self, y: np.ndarray) -> np.ndarray:
        J = self.problem.evaluate(self.x_of(y), self.rows, joints=self.joints)[1][:, self.cols]
        if not self.sq:
            return J
        P = np.zeros((len(self.joint), len(self.cols)))
        P[np.arange(len(self.joint)), self.joint] = self.sq * self.D
        return np.vstack([J, P])

    def result(self, y: np.ndarray, nfev: int, status: int, message: str, success: bool) -> Fit:
        x = self.x_of(y)
        r = self.problem.evaluate(x, self.rows, jacobian=False)[0]
        return Fit(x, self.cols, float(r @ r), nfev, status, message, success)


def fit_linearised(problem, x: np.ndarray, cols: np.ndarray, rows: np.ndarray, loss: str, f_scale: float,
                   tol: float, max_iter: int = 100, max_linearisations: int = 5) -> np.ndarray:
    """The fit of ``cols`` with a robust ``loss`` on the problem linearised at ``x``, ``r(x) + J(x)
    d`` (:func:`robust_linear`): one Jacobian (usually the cached one of the fit that ended at
    ``x``) instead of one per iteration. Where the exact residual at its solution differs from the
    linear model's by more than ``tol`` [m] in a row (the fit moved far: many gross outliers pulled
    the starting fit), it is linearised again there, at most ``max_linearisations`` times in all.

    Raises:
        IdentificationError: the fit produced non-finite values.
    """
    rows, cols = np.asarray(rows), np.asarray(cols, int)
    x = np.array(x, dtype=float, copy=True)
    for _ in range(max_linearisations):
        r, J = problem.evaluate(x, rows)
        J = J[:, cols]
        d = robust_linear(r, J, loss, f_scale, problem.col_scale[cols], tol=TOL, max_iter=max_iter)
        predicted = r + J @ d
        x[cols] += d
        if np.abs(problem.evaluate(x, rows, jacobian=False)[0] - predicted).max() <= tol:
            break
    return x


def robust_linear(r: np.ndarray, J: np.ndarray, loss: str, f_scale: float, scale: np.ndarray,
                  tol: float = 1e-12, max_iter: int = 100) -> np.ndarray:
    """``argmin_d sum f^2 rho(((r + J d) / f)^2)`` for scipy's ``soft_l1`` (rho(z) = 2 (sqrt(1 + z) -
    1)) or ``huber`` loss, f = ``f_scale`` [m], by iteratively reweighted least squares: each
    iteration solves the least squares weighted by rho'(z) at the last residual (minimum norm in the
    columns scaled by ``scale``, directions below 1e-12 of the largest singular value left out).
    Both rho are concave in z, so every iteration lowers the cost (a majorise-minimise step) and, the
    cost being convex in d, it converges to its minimum: the one scipy's TRF finds (tests/
    test_selection.py), without importing scipy.optimize (0.2 s) in every run. Stops when the cost
    falls by less than ``tol`` relative to it, or after ``max_iter`` iterations.

    Raises:
        IdentificationError: non-finite values.
    """
    Js = J * scale
    d = np.zeros(J.shape[1])
    e = r
    cost = _robust_cost(e, loss, f_scale)
    for _ in range(max_iter):
        z = (e / f_scale) ** 2
        w = 1.0 / np.sqrt(1.0 + z) if loss == "soft_l1" else 1.0 / np.sqrt(np.maximum(z, 1.0))
        sw = np.sqrt(w)
        ds, *_ = np.linalg.lstsq(Js * sw[:, None], -(sw * r), rcond=gauss_newton.RCOND)
        d_new = ds * scale
        e_new = r + J @ d_new
        cost_new = _robust_cost(e_new, loss, f_scale)
        if not np.isfinite(cost_new):
            raise IdentificationError("the robust fit produced non-finite values (diverged)")
        if cost_new > cost:  # round-off at the minimum
            break
        converged = cost - cost_new <= tol * cost
        d, e, cost = d_new, e_new, cost_new
        if converged:
            break
    return d


def _robust_cost(e: np.ndarray, loss: str, f_scale: float) -> float:
    """``sum f^2 rho((e / f)^2)`` of scipy's ``soft_l1`` or ``huber`` loss."""
    z = (e / f_scale) ** 2
    rho = 2.0 * (np.sqrt(1.0 + z) - 1.0) if loss == "soft_l1" else np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0)
    return float(f_scale**2 * np.sum(rho))


def _least_squares(fun, n: int, **options):
    """scipy's ``least_squares`` of ``fun`` from ``n`` zeros.

    Raises:
        IdentificationError: the solver failed, or produced non-finite values (diverged).
    """
    from scipy.optimize import least_squares  # 0.2 s to import: only the robust fits need it

    try:
        sol = least_squares(fun, np.zeros(n), **options)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise IdentificationError(f"least-squares solver failed: {e}") from e
    if not np.all(np.isfinite(sol.x)) or not np.all(np.isfinite(sol.fun)):
        raise IdentificationError("the solver produced non-finite values (diverged)")
    return sol


def prior_scale(problem, cols: np.ndarray) -> np.ndarray:
    """D of the prior per free parameter ``cols``: 1 for joint translations, for a joint's rotations
    its lever arm [m] (:func:`lever_arms`: a rotation counts as the displacement it causes at the
    measured point), for a joint-space term the reach times its feature's RMS over the campaign (its
    RMS deflection counts as a rotation of the joint: ``1 / col_scale``), 0 for the instrument frame,
    the tool and the fixed points, which the prior leaves free (the blocks with
    :attr:`calib.model.layout.ParameterBlock.prior`)."""
    lay = problem.layout
    D = problem.prior_scales
    if D is None or len(D) != lay.size:  # once per layout (a problem with joint-space terms has its own)
        arm = lever_arms(problem)
        owner = np.zeros(lay.size, int)
        for k in range(lay.n_joints):
            owner[lay.joint_slice(k)] = k
        D = np.where(lay.prior_mask, np.where(lay.is_rotation, arm[owner] if len(arm) else 0.0, 1.0), 0.0)
        terms = lay.terms_indices()
        D[terms] = 1.0 / problem.col_scale[terms]
        problem.prior_scales = D
    return D[np.asarray(cols, int)]


def lever_arms(problem) -> np.ndarray:
    """Per joint of the chain, the RMS over the campaign (at most :data:`LEVER_POSES` of its poses,
    evenly spread) of the distance [m] from its error frame's origin to the measured point (marker 1,
    at the start ``problem.x0``), at least :data:`MIN_LEVER` of the reach: what a rotation error of
    that joint moves the point by, per radian. Computed once per problem (``problem.lever_arms``).

    The prior weighs a joint's rotation by this arm rather than by the robot's reach: scaled by the
    reach, a prior held a wrist 10-20 times harder than its effect on the point (on FIGAROH's TIAGo
    data it pulled real wrist errors of 2.8-4 std towards zero, and the calibration predicted other
    days 30 % worse)."""
    if problem.lever_arms is not None:
        return problem.lever_arms
    robot = problem.robot
    model, data = robot.model, robot.model.createData()
    t = problem.x0[problem.layout.marker_slice(0)]
    Q = np.asarray(problem.Q)[:: max(1, len(problem.Q) // LEVER_POSES)]
    links = [(model.parents[j.joint_id], model.jointPlacements[j.joint_id]) for j in robot.chain]
    points, origins = np.empty((len(Q), 3)), np.empty((len(Q), len(links), 3))
    for i, q in enumerate(Q):
        pin.forwardKinematics(model, data, q)
        points[i] = pin.updateFramePlacement(model, data, robot.tool_frame_id).act(t)
        for k, (parent, placement) in enumerate(links):
            origins[i, k] = (data.oMi[parent] * placement).translation
    sq = np.zeros(len(links))
    for d2 in np.sum((points[:, None, :] - origins) ** 2, axis=2):  # summed pose after pose
        sq += d2
    problem.lever_arms = np.maximum(np.sqrt(sq / max(len(Q), 1)), MIN_LEVER * robot.reach)
    return problem.lever_arms


def _data_only_loss(loss: str, n_data: int):
    """A scipy loss callable applying ``loss`` to the first ``n_data`` residuals (the data) and the
    linear loss to the rest (the prior rows)."""

    def rho(z: np.ndarray) -> np.ndarray:
        out = np.empty((3, len(z)))
        out[0], out[1], out[2] = z, 1.0, 0.0
        d = z[:n_data]
        if loss == "soft_l1":
            t = 1 + d
            out[0, :n_data], out[1, :n_data], out[2, :n_data] = 2 * (np.sqrt(t) - 1), t**-0.5, -0.5 * t**-1.5
        else:  # huber
            big = d > 1
            out[0, :n_data] = np.where(big, 2 * np.sqrt(d) - 1, d)
            out[1, :n_data] = np.where(big, np.sqrt(np.maximum(d, 1e-300)) ** -1, 1.0)
            out[2, :n_data] = np.where(big, -0.5 * np.maximum(d, 1e-300) ** -1.5, 0.0)
        return out

    return rho
