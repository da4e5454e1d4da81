"""Identification: build the least-squares problem, inspect it, solve it with scipy.

Build, then solve::

    problem = build_problem(robot, measurements)      # registration + identifiability analysis
    problem.kept_names, problem.jacobian(y)           # inspect
    result = problem.solve()                          # scipy.optimize.least_squares, analytic J

The problem is solved in a *complete* parametrisation: every parameter that is not an exact alias
at a randomly perturbed geometry is kept (see :mod:`calib.identifiability`). The unknowns ``y`` are
the kept parameters' deviations from their initial values; joint and base errors enter through
exp6, so the Jacobian is Pinocchio's kinematic regressor times Jexp6 (:mod:`calib.errormodel`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from .errormodel import KinematicEvaluator, ParameterLayout
from .exceptions import DataError, IdentificationError
from .identifiability import ColumnAnalysis, analyse_columns
from .measurements import Measurements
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
#: Singular values below this fraction of the largest are reported as weak directions.
WEAK_RATIO = 1e-2
#: Trust-region scale of the solver's unknowns: 1 cm, and 1 cm at the reach for rotations.
STEP_SCALE = 1e-2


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
    """Indices of the complete parametrisation: everything but the exact aliases (DESIGN.md).

    Removed, because they hold at every geometry and for every data set:

    - the first joint's error frame, absorbed by the instrument frame (unless ``fix_base``);
    - for every revolute or continuous joint, rotation about and translation along its own axis
      (they commute with its motion and move into the next frame or the tool point);
    - for every prismatic joint, its three translations and rotation about its axis.

    For an axis not aligned with a joint-frame axis, the coordinates most aligned with it are the
    ones removed. That leaves 4 per revolute, 2 per prismatic, 6 for the instrument, 3 for the tool.
    """
    keep: list[int] = [] if fix_base else list(range(6))
    for k, j in enumerate(robot.chain):
        if k == 0 and not fix_base:
            continue
        s = layout.joint_slice(k).start
        a = int(np.argmax(np.abs(j.axis)))
        drop = {a, 3 + a} if j.kind != "prismatic" else {0, 1, 2, 3 + a}
        keep += [s + i for i in range(6) if i not in drop]
    keep += list(range(layout.tool_slice().start, layout.tool_slice().stop))
    return np.array(keep, int)


def priority_order(layout: ParameterLayout, robot: Robot, fix_base: bool = False) -> np.ndarray:
    """Reporting order: what users want determined comes first, aliases after what absorbs them.

    Instrument frame (6), joint offsets (rotation about each revolute joint's own axis), the tool
    point, joint translations ("link lengths"), then the remaining joint rotations. With
    ``fix_base`` the instrument frame is known and left out.
    """
    order: list[int] = [] if fix_base else list(range(6))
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
    tool = list(range(layout.tool_slice().start, layout.tool_slice().stop))
    return np.array(order + offsets + tool + translations + rotations, int)


class IdentificationProblem:
    """A built identification problem: data, registration, identifiable set, residual, Jacobian.

    Args:
        robot: the nominal robot.
        measurements: the campaign (position data; for pose data the measured frame's origin).
        components: measured axes of the instrument used, e.g. ``"xy"`` for planar data.
        fix_base: the instrument frame is known (``instrument_T_base``, default identity) and not
            identified; joint 1's error frame then becomes identifiable.
        instrument_T_base: initial (or, with ``fix_base``, known) instrument <- base transform.
            Default: closed-form registration of the nominal model's points to the measured ones.
        tool_offset: initial measured point in the tool link frame [m] (default: its origin).
        rank_tol: relative tolerance of the identifiability test.
        seed: seed of the random geometry perturbation used by the rank test.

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
    ) -> None:
        self.robot = robot
        self.measurements = measurements
        self.components = components
        self.mask = parse_components(components)
        self.fix_base = fix_base
        self.evaluator = KinematicEvaluator(robot)
        self.layout = self.evaluator.layout
        lay = self.layout
        self.Q = robot.configurations(measurements.joint_names, measurements.q)
        self.targets = np.asarray(measurements.points)

        self.x0 = np.zeros(lay.size)
        if tool_offset is not None:
            self.x0[lay.tool_slice()] = np.asarray(tool_offset, dtype=float)
        self.evaluator.set_parameters(self.x0, pin.SE3.Identity())
        if instrument_T_base is not None:
            T = instrument_T_base
            self.base0 = pin.SE3(T) if isinstance(T, pin.SE3) else pin.SE3(np.asarray(T, dtype=float))
        elif fix_base:
            self.base0 = pin.SE3.Identity()
        else:
            self.base0 = kabsch(self.evaluator.base_positions(self.Q), self.targets, self.mask)

        # rotations [rad] against translations [m]: rotation columns divided by the reach
        self.col_scale = np.where(lay.is_rotation, 1.0 / robot.reach, 1.0)
        order = priority_order(lay, robot, fix_base)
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
        n_rows = int(self.mask.sum()) * len(measurements)
        if n_rows <= len(self.identifiable):
            raise DataError(
                f"{len(measurements)} poses give {n_rows} measured values, not more than the "
                f"{len(self.identifiable)} identifiable parameters; measure more poses"
            )
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    # -- inspection -----------------------------------------------------------------------------
    def names(self, indices: np.ndarray) -> list[str]:
        return [self.layout.names[i] for i in indices]

    def full_parameters(self, y: np.ndarray) -> np.ndarray:
        """Full parameter vector from the solved parameters' deviations ``y``."""
        x = self.x0.copy()
        x[self.solved] += y
        return x

    def _analyse(
        self, seed: int, tol: float, around: np.ndarray | None = None, perturb: bool = True
    ) -> ColumnAnalysis:
        """Rank test of the solved columns in tangent directions (exact aliases exact), at a
        randomly perturbed geometry (default) or exactly at ``around``."""
        rng = np.random.default_rng(seed)
        x = (self.x0 if around is None else around).copy()
        if perturb:
            x[self.solved] += PERTURBATION * rng.standard_normal(len(self.solved))
        self.evaluator.set_parameters(x, self.base0)
        _, J = self.evaluator.positions_and_jacobian(self.Q, tangent=True)
        W = self._rows(J)[:, self.solved] * self.col_scale[self.solved]
        return analyse_columns(W, tol)

    def _rows(self, J: np.ndarray) -> np.ndarray:
        """Stack the measured components of an N x 3 x P Jacobian into (N k) x P."""
        return J[:, self.mask, :].reshape(-1, J.shape[-1])

    def _evaluate(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._cache is not None and np.array_equal(self._cache[0], y):
            return self._cache[1], self._cache[2]
        self.evaluator.set_parameters(self.full_parameters(y), self.base0)
        p, J = self.evaluator.positions_and_jacobian(self.Q)
        r = (p - self.targets)[:, self.mask].ravel()
        Js = self._rows(J)[:, self.solved]
        self._cache = (np.array(y, copy=True), r, Js)
        return r, Js

    def residual(self, y: np.ndarray) -> np.ndarray:
        """Predicted minus measured, measured components stacked per pose [m]."""
        return self._evaluate(y)[0]

    def jacobian(self, y: np.ndarray) -> np.ndarray:
        """d residual / d y (analytic, from Pinocchio's regressor)."""
        return self._evaluate(y)[1]

    def full_jacobian(self, x: np.ndarray) -> np.ndarray:
        """d residual / d x for the full parameter vector at ``x`` ((N k) x P)."""
        self.evaluator.set_parameters(x, self.base0)
        self._cache = None
        return self._rows(self.evaluator.positions_and_jacobian(self.Q)[1])

    def point_errors(self, x: np.ndarray) -> np.ndarray:
        """Per pose, the distance between predicted and measured point over measured axes [m]."""
        self.evaluator.set_parameters(x, self.base0)
        self._cache = None
        d = (self.evaluator.positions(self.Q) - self.targets)[:, self.mask]
        return np.linalg.norm(d, axis=1)

    # -- solve ----------------------------------------------------------------------------------
    def solve(self, max_nfev: int | None = None) -> CalibrationResult:
        """Solve by nonlinear least squares and report what the data determine.

        ``scipy.optimize.least_squares`` (trust-region reflective, exact SVD-based subproblem, so
        the dependencies left in the complete parametrisation are handled by the damped,
        minimum-norm steps) with the analytic Jacobian. The identifiability analysis is then
        redone at the solution geometry (randomly perturbed) for the report.

        Raises:
            IdentificationError: the solver did not converge, produced non-finite values, or a
                joint error beyond physically sane bounds.
        """
        lay = self.layout
        before = self.point_errors(self.x0)
        try:
            sol = least_squares(
                self.residual,
                np.zeros(len(self.solved)),
                jac=self.jacobian,
                method="trf",
                tr_solver="exact",
                x_scale=STEP_SCALE * self.col_scale[self.solved],
                ftol=1e-15,
                xtol=1e-15,
                gtol=1e-15,
                max_nfev=max_nfev or 100 * (len(self.solved) + 1),
            )
        except (ValueError, np.linalg.LinAlgError) as e:
            raise IdentificationError(f"least-squares solver failed: {e}") from e
        if not np.all(np.isfinite(sol.x)) or not np.all(np.isfinite(sol.fun)):
            raise IdentificationError("the solver produced non-finite values (diverged)")
        if sol.status <= 0:
            raise IdentificationError(f"the solver did not converge: {sol.message}")
        x = self.full_parameters(sol.x)
        self._check_sane(x)

        # What the data determine: the rank test near the solution (perturbed, so that
        # exact-at-every-geometry dependencies are found), or at the solution itself when that
        # finds more (a robot whose axes really are exactly parallel, as the seed's simulated one).
        near = self._analyse(self._seed, self._rank_tol, around=x)
        at = self._analyse(self._seed, EXACT_TOL, around=x, perturb=False)
        self.analysis = at if len(at.kept) <= len(near.kept) else near
        self.identifiable = self.solved[self.analysis.kept]
        self.unresolved = self.solved[self.analysis.dependent]

        after = self.point_errors(x)
        r = self.residual(sol.x)
        J = self.full_jacobian(x)
        Ji = J[:, self.identifiable]
        m, n = Ji.shape
        sigma = float(np.sqrt(r @ r / max(m - n, 1)))
        s_id = self.col_scale[self.identifiable]
        _, S, Vt = np.linalg.svd(Ji * s_id, full_matrices=False)
        cond = float(S[0] / S[-1]) if S[-1] > 0 else float("inf")
        std_id = sigma * np.sqrt(np.sum((Vt.T / S) ** 2, axis=1)) * s_id

        weak = []
        for i in np.argsort(S)[:5]:
            rel = S[i] / S[0]
            if rel >= WEAK_RATIO and weak:
                break
            v = Vt[i]
            top = np.argsort(-np.abs(v))[:4]
            comps = {lay.names[self.identifiable[t]]: float(v[t]) for t in top if abs(v[t]) > 0.1}
            weak.append(WeakDirection(float(rel), float(sigma / S[i]), comps))

        absorbed = self._absorbed_by(J)
        std_full = dict(zip(self.identifiable.tolist(), std_id.tolist(), strict=True))
        params = [
            ParameterEstimate(
                name=name,
                value=float(x[i]),
                unit=lay.units[i],
                std=std_full.get(i),
                identifiable=i in std_full,
                absorbed_by=absorbed.get(i, {}),
                initial=float(self.x0[i]),
            )
            for i, name in enumerate(lay.names)
        ]
        T = self.base0 * pin.exp6(x[lay.base_slice()])
        return CalibrationResult(
            robot=self.robot.name,
            urdf_path=str(Path(self.robot.urdf_path).resolve()) if self.robot.urdf_path else None,
            tool=self.robot.tool,
            joint_names=list(self.measurements.joint_names),
            components=self.components,
            instrument_T_base=T.homogeneous,
            parameters=params,
            rms_before=_rms(before),
            max_before=float(before.max()),
            rms_after=_rms(after),
            max_after=float(after.max()),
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
            residuals=after,
        )

    def _absorbed_by(self, J: np.ndarray) -> dict[int, dict[str, float]]:
        """For every parameter that is not identifiable, the identifiable ones that absorb it:
        ``J[:, dep] = J[:, identifiable] @ beta`` at the solution (coefficients in natural units)."""
        dep = np.concatenate([self.unresolved, self.aliases]).astype(int)
        if len(dep) == 0:
            return {}
        Ji = J[:, self.identifiable]
        beta, *_ = np.linalg.lstsq(Ji, J[:, dep], rcond=None)
        out = {}
        for c, d in enumerate(dep):
            # significance judged in scaled units (m against m)
            b_scaled = beta[:, c] * self.col_scale[self.identifiable] / self.col_scale[d]
            out[int(d)] = {
                self.layout.names[self.identifiable[k]]: float(beta[k, c])
                for k in np.argsort(-np.abs(b_scaled))
                if abs(b_scaled[k]) > 1e-6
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


def build_problem(robot: Robot, measurements: Measurements, **options) -> IdentificationProblem:
    """Build (but do not solve) the identification problem; see :class:`IdentificationProblem`."""
    return IdentificationProblem(robot, measurements, **options)


def identify(robot: Robot, measurements: Measurements, **options) -> CalibrationResult:
    """Identify the error model from a campaign; options as for :class:`IdentificationProblem`."""
    return build_problem(robot, measurements, **options).solve()
