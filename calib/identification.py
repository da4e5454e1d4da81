"""Identification: build the least-squares problem, inspect it, solve it with scipy.

Build, then solve::

    problem = build_problem(robot, measurements)      # registration + identifiability analysis
    problem.names(problem.solved), problem.jacobian(y)  # inspect
    result = problem.solve()                          # scipy.optimize.least_squares, analytic J

The problem is solved in a *complete* parametrisation (:func:`structural_parameters`): every
parameter but the exact aliases that hold at every geometry, so that the model can represent the
real robot. The unknowns ``y`` are the solved parameters' deviations from their initial values;
joint and base errors enter through exp6, so the Jacobian is Pinocchio's kinematic regressor times
Jexp6 (:mod:`calib.errormodel`). What the data determine is decided by a rank test near and at the
solution (:mod:`calib.identifiability`), reported both in the exported parametrisation and in the
natural order (:meth:`IdentificationProblem.natural_identifiability`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from .errormodel import KinematicEvaluator, rotation_error_jacobians, rotation_errors
from .exceptions import DataError, IdentificationError
from .identifiability import ColumnAnalysis, analyse_columns
from .measurements import Measurements
from .parametrisation import parse_components, priority_order, structural_parameters
from .registration import kabsch
from .result import CalibrationResult, ParameterEstimate, WeakDirection
from .robot import Robot

#: Size of the random perturbation of the solved parameters for the rank test [m] and [rad].
PERTURBATION = 1e-2
#: A joint error beyond these bounds is not a calibration but a wrong model [m], [rad].
MAX_JOINT_TRANSLATION = 0.25
MAX_JOINT_ROTATION = np.pi / 4
#: At the solution itself only exact dependencies (round-off level) count: near ones are the
#: real robot's weakly determined directions, reported as such, not removed.
EXACT_TOL = 1e-12
#: A parameter whose std exceeds this fraction of the reach [m] (rotations times the reach) is
#: reported as not determined: the data separate it from its neighbours only by noise.
MAX_STD_FRACTION = 0.05
#: A reported alias must reproduce the dependent column to this relative residual at the solution.
ALIAS_RESIDUAL = 1e-6
#: Relative singular-value cut-off of the "absorbed by" least squares.
ABSORBED_RCOND = 1e-6
#: Singular values below this fraction of the largest are reported as weak directions.
WEAK_RATIO = 1e-2
#: Candidate models (:meth:`IdentificationProblem.model_columns`) and robust losses.
MODELS = ("full", "offsets", "base-tool")
LOSSES = ("linear", "soft_l1", "huber")
#: Poses with a residual row beyond this many robust sigmas are reported as outliers.
OUTLIER_THRESHOLD = 4.0
#: Parameter pairs more correlated than this are listed in the result.
CORRELATION_THRESHOLD = 0.95
#: Trust-region scale of the solver's unknowns: 1 cm, and 1 cm at the reach for rotations.
STEP_SCALE = 1e-2


class IdentificationProblem:
    """A built identification problem: data, registration, identifiable set, residual, Jacobian.

    Residual rows, per pose: the measured components of every marker seen (predicted minus
    measured [m]) then, for pose data, ``w * log3(R_pred R_meas^T)`` with ``w = position_sigma /
    angular_sigma`` [m/rad], so that every row is in metres of the position noise.

    Args:
        robot: the nominal robot.
        measurements: the campaign: points (N x 3), markers (N x K x 3, NaN rows masked) or poses.
        components: measured axes of the instrument used, e.g. ``"xy"`` for planar data.
        fix_base: the instrument frame is known (``instrument_T_base``, default identity) and not
            identified; joint 1's error frame then becomes identifiable.
        instrument_T_base: initial (or, with ``fix_base``, known) instrument <- base transform.
            Default: closed-form registration of the nominal model's points to the measured ones.
        tool_offset: initial measured point in the tool link frame [m] (default: its origin).
        rank_tol: relative tolerance of the identifiability test.
        seed: seed of the random geometry perturbation used by the rank test.
        angular_sigma: noise of the measured orientation [rad] (pose data; default: estimated).
        position_sigma: noise of the measured position [m] (pose data; default: estimated). Only
            their ratio matters: it weighs rotation residuals against position residuals.
        model, prior, loss, drop_outliers: what :meth:`solve` does when called without them.
            ``model="auto"`` chooses the model and the prior by ``folds``-fold cross-validation
            (:func:`calib.selection.select_model`); the API default is ``"full"`` (the complete
            model, what precise data need), the command line's is ``"auto"``.
        folds: K of the cross-validation.

    Raises:
        DataError: too few measured values for the identifiable parameters, degenerate data.
        UnknownJointError: the data's joint names do not match the robot.
    """

    def __init__(
        self,
        robot: Robot,
        measurements: Measurements,
        *,
        components: str = "xyz",
        fix_base: bool = False,
        instrument_T_base: pin.SE3 | np.ndarray | None = None,
        tool_offset: np.ndarray | None = None,
        rank_tol: float = 1e-9,
        seed: int = 0,
        angular_sigma: float | None = None,
        position_sigma: float | None = None,
        model: str = "full",
        prior: float | None = None,
        loss: str = "linear",
        drop_outliers: bool = False,
        folds: int = 5,
    ) -> None:
        self._cache: tuple | None = None
        self.options = {"model": model, "prior": prior, "loss": loss, "drop_outliers": drop_outliers,
                        "folds": folds}
        self.robot = robot
        self.measurements = measurements
        self.components = components
        self.mask = parse_components(components)
        self.fix_base = fix_base
        self.has_rotation = measurements.pose is not None
        self.n_markers = measurements.n_markers
        self.evaluator = KinematicEvaluator(robot, self.has_rotation, self.n_markers)
        self.layout = self.evaluator.layout
        lay = self.layout
        self.Q = robot.configurations(measurements.joint_names, measurements.q)
        self.markers = np.asarray(measurements.markers)  # N x K x 3, NaN rows not seen
        self.targets = np.asarray(measurements.points)
        self.R_meas = None if not self.has_rotation else np.asarray(measurements.pose)[:, :3, :3]
        seen = ~np.isnan(self.markers).any(axis=2)  # N x K
        # per pose, a fixed-size row block: K x (measured axes), then 3 rotation rows
        k = int(self.mask.sum())
        self._row_valid = np.concatenate(
            [np.repeat(seen, k, axis=1), np.ones((len(measurements), 3 if self.has_rotation else 0), bool)], axis=1
        )
        self.rotation_weight = robot.reach  # until estimated: rad against m through the reach

        self.x0 = np.zeros(lay.size)
        if tool_offset is not None:
            for m in range(self.n_markers):
                self.x0[lay.marker_slice(m)] = np.asarray(tool_offset, dtype=float)
        self.evaluator.set_parameters(self.x0, pin.SE3.Identity())
        if instrument_T_base is not None:
            T = instrument_T_base
            self.base0 = pin.SE3(T) if isinstance(T, pin.SE3) else pin.SE3(np.asarray(T, dtype=float))
        elif fix_base:
            self.base0 = pin.SE3.Identity()
        else:
            p_base = self.evaluator.measure(self.Q)[0]
            self.base0 = kabsch(p_base[seen], self.markers[seen], self.mask)
        if self.has_rotation:
            # the measured frame's orientation on the tool link: closed form (chordal mean)
            self.evaluator.set_parameters(self.x0, self.base0)
            R_pred = self.evaluator.measure(self.Q)[1]
            U, _, Vt = np.linalg.svd(np.einsum("nba,nbc->ac", R_pred, self.R_meas))
            R_t = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
            self.x0[lay.tool_rotation_slice()] = pin.log3(R_t)

        # rotations [rad] against translations [m]: rotation columns divided by the reach
        self.col_scale = np.where(lay.is_rotation, 1.0 / robot.reach, 1.0)
        order = priority_order(lay, robot, fix_base)
        #: every estimable parameter in the natural reporting order
        self.order = order
        complete = set(structural_parameters(lay, robot, fix_base).tolist())
        #: the complete parametrisation, solved for (priority order)
        self.solved = np.array([i for i in order if i in complete], int)
        #: exact aliases, never solved for (held at their initial values)
        self.aliases = np.array([i for i in order if i not in complete], int)
        self._seed, self._rank_tol = seed, rank_tol
        self.analysis = self._analyse(seed, rank_tol)
        #: solved parameters the data determine
        self.identifiable = self.solved[self.analysis.kept]
        #: solved parameters the data determine only in combination with identifiable ones
        self.unresolved = self.solved[self.analysis.dependent]
        n_rows = int(self._row_valid.sum())
        if n_rows <= len(self.identifiable):
            raise DataError(
                f"{len(measurements)} poses give {n_rows} measured values, not more than the "
                f"{len(self.identifiable)} identifiable parameters; measure more poses"
            )
        if model != "auto":
            self.model_columns(model)
        if loss not in LOSSES:
            raise DataError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
        if self.has_rotation:
            self._set_rotation_weight(angular_sigma, position_sigma)

    # -- inspection -----------------------------------------------------------------------------
    def names(self, indices: np.ndarray) -> list[str]:
        return [self.layout.names[i] for i in indices]

    def full_parameters(self, y: np.ndarray) -> np.ndarray:
        """Full parameter vector from the solved parameters' deviations ``y``."""
        x = self.x0.copy()
        x[self.solved] += y
        return x

    def model_columns(self, model: str) -> np.ndarray:
        """Parameters (indices into x) free in a candidate model (priority order).

        - ``"full"``: the complete parametrisation :attr:`solved`;
        - ``"base-tool"``: the instrument frame (unless ``fix_base``) and the tool parameters;
        - ``"offsets"``: base-tool plus one offset per joint of the chain: rotation about a
          revolute joint's own axis (translation along a prismatic one), in its error frame, for
          every joint after the first (the first one's is the base's, unless ``fix_base``) and
          before the last (the last one's moves exactly into the tool point or frame).

        Raises:
            DataError: unknown model name.
        """
        lay = self.layout
        base = [] if self.fix_base else list(range(6))
        tool = lay.tool_parameters().tolist()
        if model == "full":
            return self.solved.copy()
        if model == "base-tool":
            return np.array(base + tool, int)
        if model == "offsets":
            offs = []
            for k, j in enumerate(self.robot.chain):
                if (k == 0 and not self.fix_base) or k == len(self.robot.chain) - 1:
                    continue
                a = int(np.argmax(np.abs(j.axis)))
                offs.append(lay.joint_slice(k).start + (a if j.kind == "prismatic" else 3 + a))
            return np.array(base + offs + tool, int)
        raise DataError(f"model must be one of {', '.join(MODELS)}, got {model!r}")

    def _analyse(
        self,
        seed: int,
        tol: float,
        around: np.ndarray | None = None,
        perturb: bool = True,
        columns: np.ndarray | None = None,
    ) -> ColumnAnalysis:
        """Rank test of ``columns`` (default: the solved ones) in tangent directions (exact aliases
        exact), at a randomly perturbed geometry (default) or exactly at ``around``."""
        cols = self.solved if columns is None else columns
        rng = np.random.default_rng(seed)
        x = (self.x0 if around is None else around).copy()
        if perturb:
            x[self.solved] += PERTURBATION * rng.standard_normal(len(self.solved))
        self.evaluator.set_parameters(x, self.base0)
        W = self._stack(*self._measure_tangent(x))[1][:, cols] * self.col_scale[cols]
        return analyse_columns(W, tol)

    def natural_identifiability(self, x: np.ndarray) -> dict:
        """What the data determine, reported in the natural order (instrument frame, joint offsets,
        tool, link translations, other rotations) over *every* parameter, so that joint offsets and
        link lengths come before their aliases, whichever member the exported parametrisation keeps.

        Returns:
            ``{"order": "natural", "identifiable": [names], "absorbed_by": {name: {name: coef}},
            "weakly_determined": [names]}`` with coefficients at the solution ``x`` (``J`` the full
            Jacobian there); weakly determined: dependent in the rank test near the solution but
            not exactly at it (nearly parallel axes).
        """
        cols = np.array(list(self.order) + [i for i in self.solved if i not in set(self.order.tolist())], int)
        near = self._analyse(self._seed, self._rank_tol, around=x, columns=cols)
        at = self._analyse(self._seed, EXACT_TOL, around=x, perturb=False, columns=cols)
        an = at if len(at.kept) <= len(near.kept) else near
        kept, dep = cols[an.kept], cols[an.dependent]
        # relations between tangent directions at the solution: aliases are exact there
        self.evaluator.set_parameters(x, self.base0)
        J = self._stack(*self._measure_tangent(x))[1]
        self._cache = None
        # A relation that does not hold at the solution itself (the rank decision was made near it,
        # and nearly parallel axes make it tolerance-sensitive) is not reported as an alias: those
        # parameters are weakly determined, not determined only in combination.
        A, B = J[:, kept] * self.col_scale[kept], J[:, dep] * self.col_scale[dep]
        beta, *_ = np.linalg.lstsq(A, B, rcond=ABSORBED_RCOND)
        miss = np.linalg.norm(A @ beta - B, axis=0) / np.maximum(np.linalg.norm(B, axis=0), 1e-300)
        exact = dep[miss <= ALIAS_RESIDUAL]
        absorbed = self._absorbed_by(J, kept, exact)
        names = self.layout.names
        return {
            "order": "natural",
            "identifiable": [names[i] for i in kept],
            "absorbed_by": {names[d]: absorbed.get(int(d), {}) for d in exact},
            "weakly_determined": [names[d] for d in dep[miss > ALIAS_RESIDUAL]],
        }

    def _measure_tangent(self, x: np.ndarray) -> tuple:
        """Model and Jacobian at ``x`` with base and joint columns in tangent directions (no exp6
        chain rule): the directions in which exact aliases are exact at every geometry."""
        self.evaluator.set_parameters(x, self.base0)
        return (*self.evaluator.measure(self.Q, tangent=True), self._all)

    def _stack(self, p, R, Jp, Jr, rows) -> tuple[np.ndarray, np.ndarray]:
        """Residual vector and Jacobian (all parameters) of the given poses' valid rows."""
        n = len(rows)
        d = (p - self.markers[rows])[:, :, self.mask].reshape(n, -1)
        J = Jp[:, :, self.mask, :].reshape(n, -1, Jp.shape[-1])
        if self.has_rotation:
            e = rotation_errors(R, self.R_meas[rows])
            Je = np.einsum("nab,nbp->nap", rotation_error_jacobians(R, self.R_meas[rows]), Jr)
            d = np.concatenate([d, self.rotation_weight * e], axis=1)
            J = np.concatenate([J, self.rotation_weight * Je], axis=1)
        valid = self._row_valid[rows]
        return np.nan_to_num(d[valid]), J[valid]

    def _evaluate_x(self, x: np.ndarray, rows: np.ndarray, jacobian: bool = True) -> tuple:
        """Data residual and full-parameter Jacobian (None unless ``jacobian``) at ``x`` for the
        given poses. The last evaluation is cached (scipy asks for fun and jac at the same x)."""
        c = self._cache
        if c is not None and c[0] is rows and np.array_equal(c[1], x) and (c[3] is not None or not jacobian):
            return c[2], c[3]
        self.evaluator.set_parameters(x, self.base0)
        p, R, Jp, Jr = self.evaluator.measure(self.Q[rows], jacobian=jacobian)
        if jacobian:
            r, J = self._stack(p, R, Jp, Jr, rows)
        else:
            r, J = self._stack_residual(p, R, rows), None
        self._cache = (rows, np.array(x, copy=True), r, J)
        return r, J

    def _stack_residual(self, p, R, rows) -> np.ndarray:
        n = len(rows)
        d = (p - self.markers[rows])[:, :, self.mask].reshape(n, -1)
        if self.has_rotation:
            d = np.concatenate([d, self.rotation_weight * rotation_errors(R, self.R_meas[rows])], axis=1)
        return np.nan_to_num(d[self._row_valid[rows]])

    def residual(self, y: np.ndarray) -> np.ndarray:
        """Predicted minus measured, measured rows stacked per pose [m] (solved parameters ``y``)."""
        return self._evaluate_x(self.full_parameters(y), self._all, jacobian=False)[0]

    def jacobian(self, y: np.ndarray) -> np.ndarray:
        """d residual / d y (analytic, from Pinocchio's regressor)."""
        return self._evaluate_x(self.full_parameters(y), self._all)[1][:, self.solved]

    @property
    def _all(self) -> np.ndarray:
        if not hasattr(self, "_all_rows"):
            self._all_rows = np.arange(len(self.Q))
        return self._all_rows

    def full_jacobian(self, x: np.ndarray) -> np.ndarray:
        """d residual / d x for the full parameter vector at ``x`` ((rows) x P)."""
        self._cache = None
        return self._evaluate_x(x, self._all)[1]

    def errors(self, x: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Per pose: position error [m] (RMS over the markers seen of the distance over the
        measured axes) and, for pose data, rotation error angle [rad]."""
        rows = self._all if rows is None else rows
        self.evaluator.set_parameters(x, self.base0)
        self._cache = None
        p, R, _, _ = self.evaluator.measure(self.Q[rows], jacobian=False)
        d2 = np.sum((p - self.markers[rows])[:, :, self.mask] ** 2, axis=2)  # N x K, NaN unseen
        pos = np.sqrt(np.nanmean(d2, axis=1))
        rot = None
        if self.has_rotation:
            rot = np.linalg.norm(rotation_errors(R, self.R_meas[rows]), axis=1)
        return pos, rot

    def _set_rotation_weight(self, angular_sigma: float | None, position_sigma: float | None) -> None:
        """w = position_sigma / angular_sigma [m/rad]; missing ones from a base-tool fit weighted
        by the reach."""
        if angular_sigma is not None and angular_sigma <= 0 or position_sigma is not None and position_sigma <= 0:
            raise DataError("angular_sigma and position_sigma must be > 0")
        if angular_sigma is None or position_sigma is None:
            self.rotation_weight = self.robot.reach
            x = self.fit(self.model_columns("base-tool"))
            r, _ = self._evaluate_x(x, self._all)
            dof = max(len(r) - len(self.model_columns("base-tool")), 1) / len(r)
            r_pos, r_rot = self._rows_by_kind(r)
            sp = float(np.sqrt(np.mean(r_pos**2) / dof))
            sa = float(np.sqrt(np.mean((r_rot / self.rotation_weight) ** 2) / dof))
            position_sigma = position_sigma or max(sp, 1e-12)
            angular_sigma = angular_sigma or max(sa, 1e-12)
        self.position_sigma, self.angular_sigma = float(position_sigma), float(angular_sigma)
        self.rotation_weight = self.position_sigma / self.angular_sigma
        self._cache = None

    def _rows_by_kind(self, r: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Split stacked residual rows into (position rows, rotation rows)."""
        rows = self._all if rows is None else rows
        valid = self._row_valid[rows]
        kind = np.zeros(valid.shape, bool)
        if self.has_rotation:
            kind[:, -3:] = True
        kind = kind[valid]
        return r[~kind], r[kind]

    # -- fitting --------------------------------------------------------------------------------
    def fit(
        self,
        cols: np.ndarray,
        prior: float = 0.0,
        rows: np.ndarray | None = None,
        start: np.ndarray | None = None,
        loss: str = "linear",
        f_scale: float = 1.0,
        tol: float = 1e-15,
        max_nfev: int | None = None,
        strict: bool = True,
    ) -> np.ndarray:
        """Least-squares fit of the parameters ``cols`` (indices into x) on the poses ``rows``.

        Minimises ``sum rho(r_i^2) + prior * |D (x_J - x0_J)|^2`` over the free joint parameters
        x_J, with D = 1 for translations and the reach [m] for rotations: a Gaussian prior (MAP,
        Tikhonov) of std ``sigma / sqrt(prior)`` [m] on joint translations and that over the reach
        [rad] on joint rotations, sigma the noise. The prior enters as extra residual rows
        ``sqrt(prior) D (x_J - x0_J)``, never robustified, so the analytic Jacobian stays.

        Returns:
            the full parameter vector; ``self.last_solution`` holds scipy's result.

        Raises:
            IdentificationError: the solver failed, diverged or (``strict``: reaching
                ``max_nfev`` counts) did not converge.
        """
        rows = self._all if rows is None else np.asarray(rows)
        cols = np.asarray(cols, int)
        x_start = (self.x0 if start is None else start).copy()
        joint = np.array([c for c in range(len(cols)) if self.layout.group[cols[c]] not in ("base", "tool")], int)
        D = np.where(self.layout.is_rotation[cols[joint]], self.robot.reach, 1.0)
        sq = np.sqrt(prior) if prior > 0 else 0.0
        dx0 = (x_start - self.x0)[cols[joint]]

        def x_of(y):
            x = x_start.copy()
            x[cols] += y
            return x

        def fun(y):
            r = self._evaluate_x(x_of(y), rows, jacobian=False)[0]
            return np.concatenate([r, sq * D * (dx0 + y[joint])]) if sq else r

        def jac(y):
            J = self._evaluate_x(x_of(y), rows)[1][:, cols]
            if not sq:
                return J
            P = np.zeros((len(joint), len(cols)))
            P[np.arange(len(joint)), joint] = sq * D
            return np.vstack([J, P])

        n_data = int(self._row_valid[rows].sum())
        loss_fn = loss if loss == "linear" or not sq else _data_only_loss(loss, n_data)
        try:
            sol = least_squares(
                fun,
                np.zeros(len(cols)),
                jac=jac,
                method="trf",
                tr_solver="exact",
                x_scale=STEP_SCALE * self.col_scale[cols],
                loss=loss_fn,
                f_scale=f_scale,
                ftol=tol,
                xtol=tol,
                gtol=tol,
                max_nfev=max_nfev or 100 * (len(cols) + 1),
            )
        except (ValueError, np.linalg.LinAlgError) as e:
            raise IdentificationError(f"least-squares solver failed: {e}") from e
        if not np.all(np.isfinite(sol.x)) or not np.all(np.isfinite(sol.fun)):
            raise IdentificationError("the solver produced non-finite values (diverged)")
        if sol.status < 0 or (strict and sol.status == 0):
            raise IdentificationError(f"the solver did not converge: {sol.message}")
        self.last_solution = sol
        return x_of(sol.x)

    def fit_model(
        self,
        model: str = "full",
        prior: float = 0.0,
        rows: np.ndarray | None = None,
        loss: str = "linear",
        f_scale: float = 1.0,
        tol: float = 1e-15,
        max_nfev: int | None = None,
    ) -> np.ndarray:
        """Fit a candidate model (:meth:`model_columns`). ``full`` starts from the initial values
        (the registration), as the complete model always has: in directions the data do not
        determine, the damped minimum-norm steps keep the start's values. The reduced models
        start from the base-tool fit."""
        if model == "full":
            return self.fit(self.model_columns(model), prior, rows, loss=loss, f_scale=f_scale, tol=tol,
                            max_nfev=max_nfev)
        x = self.fit(self.model_columns("base-tool"), 0.0, rows, tol=tol)
        if model != "base-tool" or loss != "linear":
            x = self.fit(self.model_columns(model), prior, rows, start=x, loss=loss, f_scale=f_scale,
                         tol=tol, max_nfev=max_nfev)
        return x

    # -- solve ----------------------------------------------------------------------------------
    def solve(
        self,
        max_nfev: int | None = None,
        *,
        model: str | None = None,
        prior: float | None = None,
        loss: str | None = None,
        drop_outliers: bool | None = None,
        outlier_threshold: float = OUTLIER_THRESHOLD,
    ) -> CalibrationResult:
        """Solve by nonlinear least squares and report what the data determine.

        ``scipy.optimize.least_squares`` (trust-region reflective, exact SVD-based subproblem, so
        the dependencies left in the complete parametrisation are handled by the damped,
        minimum-norm steps) with the analytic Jacobian (:meth:`fit_model`). The
        identifiability analysis is then redone at the solution geometry for the report.

        Arguments left as None take the problem's options (see the class).

        Args:
            model: ``"full"`` (complete parametrisation), ``"offsets"``, ``"base-tool"``
                (:meth:`model_columns`) or ``"auto"`` (cross-validated choice; a given ``prior``
                is then the only one tried for ``full``).
            prior: strength lambda >= 0 of the prior on the joint errors (:meth:`fit`).
            loss: ``"linear"``, ``"soft_l1"`` or ``"huber"``; robust losses use
                ``f_scale = 2 sigma``, sigma the robust (MAD) noise estimate of a linear fit.
            drop_outliers: refit without the poses flagged as outliers (else only reported).
            outlier_threshold: a pose is an outlier when one of its residual rows exceeds this
                many robust sigmas.

        Raises:
            IdentificationError: the solver did not converge, produced non-finite values, or a
                joint error beyond physically sane bounds.
            DataError: unknown model or loss, negative prior.
        """
        o = self.options
        model = o["model"] if model is None else model
        prior = o["prior"] if prior is None else prior
        loss = o["loss"] if loss is None else loss
        drop_outliers = o["drop_outliers"] if drop_outliers is None else drop_outliers
        selection = None
        if model == "auto":
            from .selection import select_model

            # the complete model must fit all the data sanely: a reduced model would hide a wrong
            # URDF, joint order or units
            self._check_sane(self.fit_model("full", max_nfev=max_nfev))
            sel = select_model(self, folds=o["folds"], priors=None if prior is None else [prior])
            model, prior, selection = sel.model, sel.prior, sel.to_dict()
        prior = 0.0 if prior is None else float(prior)
        if loss not in LOSSES:
            raise DataError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
        if not prior >= 0 or not np.isfinite(prior):
            raise DataError(f"prior must be a finite number >= 0, got {prior}")
        lay = self.layout
        cols = self.model_columns(model)
        before_pos, before_rot = self.errors(self.x0)
        x = self.fit_model(model, prior, max_nfev=max_nfev)
        sigma_rob = self._robust_sigma(x, self._all)
        if loss != "linear":
            x = self.fit(cols, prior, start=x, loss=loss, f_scale=2 * sigma_rob, max_nfev=max_nfev)
            sigma_rob = self._robust_sigma(x, self._all)
        # outliers are judged on a robust fit (a linear fit spreads an outlier onto its neighbours)
        x_det, main_solution = x, self.last_solution
        if loss == "linear" and len(self._all) > len(cols):
            try:
                x_det = self.fit(cols, prior, start=x, loss="soft_l1", f_scale=2 * sigma_rob, tol=1e-10,
                                 max_nfev=50, strict=False)
            except IdentificationError:
                x_det = x
            self.last_solution = main_solution
        sigma_det = self._robust_sigma(x_det, self._all)
        outliers = self._outliers(x_det, self._all, sigma_det, outlier_threshold)
        rows = self._all
        dropped: list[int] = []
        if drop_outliers and outliers:
            rows = np.array([i for i in self._all if i not in set(outliers)], int)
            if int(self._row_valid[rows].sum()) <= len(cols):
                raise DataError(f"dropping {len(outliers)} outlier poses leaves too few measured values")
            dropped = list(outliers)
            x = self.fit(cols, prior, rows=rows, start=x, loss=loss, f_scale=2 * sigma_rob, max_nfev=max_nfev)
        sol = self.last_solution
        self._check_sane(x)

        # What the data determine: the rank test near the solution (perturbed, so that
        # exact-at-every-geometry dependencies are found), or at the solution itself when that
        # finds more (a robot whose axes really are exactly parallel, as the seed's simulated one).
        near = self._analyse(self._seed, self._rank_tol, around=x)
        at = self._analyse(self._seed, EXACT_TOL, around=x, perturb=False)
        self.analysis = at if len(at.kept) <= len(near.kept) else near
        self.identifiable = self.solved[self.analysis.kept]
        self.unresolved = self.solved[self.analysis.dependent]

        after_pos, after_rot = self.errors(x)
        self._cache = None
        r, J = self._evaluate_x(x, rows)
        if model == "full":
            fitted = self.identifiable
            if prior == 0:
                fitted = self._prune_undetermined(J, fitted, r)
                pruned = np.array([i for i in self.identifiable if i not in set(fitted.tolist())], int)
                self.identifiable = fitted
                self.unresolved = np.concatenate([self.unresolved, pruned]).astype(int)
        else:
            sub = analyse_columns(J[:, cols] * self.col_scale[cols], EXACT_TOL)
            fitted = cols[sub.kept]
        s_id = self.col_scale[fitted]
        A = J[:, fitted] * s_id
        joint = np.array([lay.group[i] not in ("base", "tool") for i in fitted])
        m, n = A.shape
        if prior > 0:
            # posterior covariance: in scaled units the prior rows are sqrt(prior) * identity
            A_aug = np.vstack([A, np.sqrt(prior) * np.diag(joint.astype(float))[joint]])
            n_eff = float(np.trace(np.linalg.solve(A_aug.T @ A_aug, A.T @ A)))
        else:
            A_aug, n_eff = A, float(n)
        sigma = float(np.sqrt(r @ r / max(m - n_eff, 1)))
        _, S, Vt = np.linalg.svd(A_aug, full_matrices=False)
        cond = float(S[0] / S[-1]) if S[-1] > 0 else float("inf")
        V_S = Vt.T / S
        std_id = sigma * np.sqrt(np.sum(V_S**2, axis=1)) * s_id
        cov_scaled = V_S @ V_S.T  # (A^T A)^-1 in scaled units, times sigma^2 below
        correlations = _correlations(cov_scaled, [lay.names[i] for i in fitted])
        pred_std = self._prediction_std(J, A, V_S, rows, sigma)

        weak = []
        for i in np.argsort(S)[:5]:
            rel = S[i] / S[0]
            if rel >= WEAK_RATIO and weak:
                break
            v = Vt[i]
            top = np.argsort(-np.abs(v))[:4]
            comps = {lay.names[fitted[t]]: float(v[t]) for t in top if abs(v[t]) > 0.1}
            weak.append(WeakDirection(float(rel), float(sigma / S[i]), comps))

        J_full = self.full_jacobian(x)
        absorbed = self._absorbed_by(J_full)
        natural = self.natural_identifiability(x)
        std_full = dict(zip(fitted.tolist(), std_id.tolist(), strict=True))
        free = set(cols.tolist())
        # identifiable: fitted here, or (held by the model) determined in the complete model
        ident = set(fitted.tolist()) | (set(self.identifiable.tolist()) - free)
        params = [
            ParameterEstimate(
                name=name,
                value=float(x[i]),
                unit=lay.units[i],
                std=std_full.get(i),
                identifiable=i in ident,
                absorbed_by=absorbed.get(i, {}),
                initial=float(self.x0[i]),
                free=i in free,
            )
            for i, name in enumerate(lay.names)
        ]
        T = self.base0 * pin.exp6(x[lay.base_slice()])
        w = self.rotation_weight if self.has_rotation else None
        return CalibrationResult(
            robot=self.robot.name,
            urdf_path=str(Path(self.robot.urdf_path).resolve()) if self.robot.urdf_path else None,
            tool=self.robot.tool,
            joint_names=list(self.measurements.joint_names),
            joint_ranges={
                str(n): [float(c.min()), float(c.max())]
                for n, c in zip(self.measurements.joint_names, np.asarray(self.measurements.q).T, strict=True)
            },
            components=self.components,
            instrument_T_base=T.homogeneous,
            parameters=params,
            rms_before=_rms(before_pos),
            max_before=float(before_pos.max()),
            rms_after=_rms(after_pos),
            max_after=float(after_pos.max()),
            n_poses=len(self.measurements),
            n_identifiable=n,
            condition_number=cond,
            noise_estimate=sigma,
            solver_status=int(sol.status),
            solver_message=str(sol.message),
            solver_success=bool(sol.success),
            nfev=int(sol.nfev),
            weak_directions=weak,
            fix_base=self.fix_base,
            measurement="pose" if self.has_rotation else "position",
            n_markers=self.n_markers,
            model=model,
            prior=float(prior),
            loss=loss,
            rotation_rms_before=None if before_rot is None else _rms(before_rot),
            rotation_rms_after=None if after_rot is None else _rms(after_rot),
            angular_noise_estimate=None if w is None else sigma / w,
            correlations=correlations,
            prediction_std_rms=pred_std,
            outliers=outliers,
            dropped=dropped,
            model_selection=selection,
            identifiability=natural,
            residuals=after_pos,
        )

    def _prune_undetermined(self, J: np.ndarray, fitted: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Drop from ``fitted`` parameters whose standard deviation exceeds ``MAX_STD_FRACTION`` of
        the robot's reach (in scaled units, rotations times the reach): a direction the data
        separate only by noise, as on a robot with exactly parallel axes, is not determined,
        whatever the rank test said. Of the offending parameters the last in the natural order
        goes first, then the test is redone."""
        rank = {int(i): k for k, i in enumerate(self.order)}
        fitted = np.asarray(fitted, int)
        while len(fitted):
            A = J[:, fitted] * self.col_scale[fitted]
            m, n = A.shape
            sigma = np.sqrt(r @ r / max(m - n, 1))
            _, S, Vt = np.linalg.svd(A, full_matrices=False)
            with np.errstate(divide="ignore"):
                std = sigma * np.sqrt(np.sum((Vt.T / S) ** 2, axis=1))
            bad = np.flatnonzero(~(std <= MAX_STD_FRACTION * self.robot.reach))
            if len(bad) == 0:
                return fitted
            worst = max(bad, key=lambda b: rank.get(int(fitted[b]), len(rank)))
            fitted = np.delete(fitted, worst)
        return fitted

    def _robust_sigma(self, x: np.ndarray, rows: np.ndarray) -> float:
        """1.4826 * median |residual row| [m]: a noise estimate that outliers do not inflate."""
        r, _ = self._evaluate_x(x, rows, jacobian=False)
        return float(max(1.4826 * np.median(np.abs(r)), 1e-15))

    def _outliers(self, x: np.ndarray, rows: np.ndarray, sigma: float, threshold: float) -> list[int]:
        """Indices of the poses with a residual row beyond ``threshold`` robust sigmas."""
        r, _ = self._evaluate_x(x, rows, jacobian=False)
        valid = self._row_valid[rows]
        full = np.zeros(valid.shape)
        full[valid] = r
        bad = np.abs(full).max(axis=1) > threshold * sigma
        # noise-free data: round-off is not an outlier
        bad &= np.abs(full).max(axis=1) > 1e-9
        return [int(i) for i in np.asarray(rows)[bad]]

    def _prediction_std(self, J, A, V_S, rows, sigma) -> float:
        """RMS over the poses of sigma sqrt(trace(J_i (A^T A)^-1 J_i^T)) for the first marker's
        measured axes [m]: the predicted position uncertainty of the model at the measured poses."""
        k = int(self.mask.sum())
        valid = self._row_valid[rows]
        first = np.zeros(valid.shape, bool)
        first[:, :k] = True
        first = first[valid]
        owner = np.repeat(np.arange(len(rows))[:, None], valid.shape[1], axis=1)[valid]
        B = A[first] @ V_S  # rows of J_i (A^T A)^-1/2
        var = np.bincount(owner[first], weights=np.sum(B**2, axis=1), minlength=len(rows))
        return float(sigma * np.sqrt(np.mean(var)))

    def _absorbed_by(
        self, J: np.ndarray, kept: np.ndarray | None = None, dep: np.ndarray | None = None
    ) -> dict[int, dict[str, float]]:
        """For every parameter in ``dep`` (default: not identifiable), the ``kept`` ones (default:
        identifiable) that absorb it: ``J[:, dep] = J[:, kept] @ beta`` at the solution
        (coefficients in natural units)."""
        if kept is None:
            kept = self.identifiable
        if dep is None:
            dep = np.concatenate([self.unresolved, self.aliases]).astype(int)
        if len(dep) == 0:
            return {}
        # In scaled units (rotations times the reach, so m against m), truncating directions the
        # identifiable columns barely separate: nearly parallel axes would otherwise give
        # coefficients of 1e9 that mean nothing.
        s_i, s_d = self.col_scale[kept], self.col_scale[dep]
        beta_s, *_ = np.linalg.lstsq(J[:, kept] * s_i, J[:, dep] * s_d, rcond=ABSORBED_RCOND)
        beta = beta_s * s_i[:, None] / s_d[None, :]  # J_dep = J_id @ beta, natural units
        out = {}
        for c, d in enumerate(dep):
            out[int(d)] = {
                self.layout.names[kept[k]]: float(beta[k, c])
                for k in np.argsort(-np.abs(beta_s[:, c]))
                if abs(beta_s[k, c]) > 1e-6
            }
        return out

    def _check_sane(self, x: np.ndarray) -> None:
        lay = self.layout
        for k, name in enumerate(self.robot.chain_names):
            xj = x[lay.joint_slice(k)]
            if np.linalg.norm(xj[:3]) > MAX_JOINT_TRANSLATION or np.linalg.norm(xj[3:]) > MAX_JOINT_ROTATION:
                raise IdentificationError(
                    f"identified error of {name} ({1e3 * np.linalg.norm(xj[:3]):.1f} mm, "
                    f"{np.linalg.norm(xj[3:]):.3f} rad) is beyond sane bounds "
                    f"({1e3 * MAX_JOINT_TRANSLATION:.0f} mm, {MAX_JOINT_ROTATION:.3f} rad): wrong URDF, "
                    "joint order, units, or tool link?"
                )


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(d**2)))


def _correlations(cov: np.ndarray, names: list[str], threshold: float = CORRELATION_THRESHOLD) -> list[dict]:
    """Pairs of fitted parameters with |correlation| > threshold, strongest first (at most 20)."""
    d = np.sqrt(np.diag(cov))
    rho = cov / np.outer(d, d)
    iu = np.triu_indices(len(names), 1)
    pick = np.flatnonzero(np.abs(rho[iu]) > threshold)
    pick = pick[np.argsort(-np.abs(rho[iu][pick]))][:20]
    return [{"a": names[iu[0][p]], "b": names[iu[1][p]], "rho": float(rho[iu][p])} for p in pick]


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


def build_problem(robot: Robot, measurements: Measurements, **options) -> IdentificationProblem:
    """Build (but do not solve) the identification problem; see :class:`IdentificationProblem`."""
    return IdentificationProblem(robot, measurements, **options)


def identify(robot: Robot, measurements: Measurements, **options) -> CalibrationResult:
    """Identify the error model from a campaign; options as for :class:`IdentificationProblem`
    (``model="auto"`` for the cross-validated choice of model and prior; default ``"full"``)."""
    return build_problem(robot, measurements, **options).solve()
