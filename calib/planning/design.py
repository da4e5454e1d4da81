"""What a planned campaign will measure: where the robot may go, and the identification Jacobian
it will have there, pose by pose, at a stated geometry.

**Where.** :class:`Constraints` (a joint box around a home, a box the measured point stays in, a
smallest distance from the instrument) and :func:`sample_configurations` (seeded rejection
sampling within them and the joint limits).

**The Jacobian.** :class:`DesignModel` is the identification Jacobian of the complete
parametrisation (:func:`calib.model.parametrisation.structural_parameters`: only exact aliases removed;
the instrument frame included unless ``fix_base``), rotation columns divided by the reach, over
the measured components, at a :class:`Geometry`: the nominal one with the expected tool offset,
or an identified one (:meth:`Geometry.from_result`: the joint errors, tool point and instrument
frame of a calibration). The identifiable parameters it reports are those an order-preserving rank
test keeps at a randomly perturbed geometry (:func:`calib.model.identifiability.analyse_columns`, as the
identification does). The design works in the orthonormal basis of the directions that its sample
configurations excite at that geometry (relative singular value above :data:`DETERMINED_TOL`): the
prediction does not depend on which member of an aliased set is kept, nor on the rank loss at
exactly parallel nominal axes (a tool point on the UR5 flange axis: 25 directions instead of 27;
the two missing ones are so weak on a real robot that the prediction at a 1 mm / 1 mrad geometry
agrees to 1e-4).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .._util.files import vector3
from ..exceptions import DataError
from ..identification.gauge import PERTURBATION
from ..model.evaluator import KinematicEvaluator
from ..model.identifiability import analyse_columns
from ..model.layout import ParameterLayout
from ..model.parametrisation import parse_components, priority_order, structural_parameters
from ..model.sampling import joint_box
from ..result import CalibrationResult
from ..robot import Robot

if TYPE_CHECKING:
    from ..calibration import Calibration

#: Relative singular value below which a direction counts as not excited by any configuration.
DETERMINED_TOL = 1e-9
#: Configurations used for the rank test.
RANK_SAMPLE = 300
#: Rejection sampling: at most this many configurations are drawn per one accepted.
MAX_DRAWS_PER_SAMPLE = 50


@dataclass(frozen=True)
class Constraints:
    """Where the robot may go during a campaign (besides the URDF joint limits).

    Attributes:
        home: chain joint values [rad or m] around which ``joint_range`` applies (default:
            mid-range of the limits).
        joint_range: half-width of the joint box around ``home`` [rad or m], one value or one per
            chain joint (e.g. 0.3 rad: a marker must stay visible); None: the limits only.
        box: ``(lower, upper)`` corners [m] of the box the measured point must stay in, robot base
            frame (nominal model).
        instrument: position of the instrument in the robot base frame [m], for ``min_distance``.
        min_distance: smallest allowed distance [m] from the measured point to ``instrument``.
    """

    home: np.ndarray | None = None
    joint_range: float | np.ndarray | None = None
    box: tuple[np.ndarray, np.ndarray] | None = None
    instrument: np.ndarray | None = None
    min_distance: float = 0.0

    @property
    def restricts(self) -> bool:
        """True when the constraints restrict more than the joint limits do."""
        return self.joint_range is not None or self.box is not None or self.min_distance > 0

    def joint_bounds(self, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper chain joint values [rad or m]: the limits
        (:func:`calib.model.sampling.joint_box`) intersected with the box.

        Raises:
            DataError: wrong sizes, a home outside the limits, or an empty intersection.
        """
        names = robot.chain_names
        lo, hi = joint_box(robot)
        n = len(names)
        if self.home is not None:
            home = np.asarray(self.home, dtype=float).ravel()
            if home.shape != (n,) or not np.all(np.isfinite(home)):
                raise DataError(f"home needs {n} finite values (one per chain joint: {', '.join(names)}), "
                                f"got {home.size}")
            out = np.flatnonzero((home < lo - 1e-9) | (home > hi + 1e-9))
            if len(out):
                k = out[0]
                raise DataError(f"home value {home[k]:.6g} of joint {names[k]!r} is outside its limits "
                                f"[{lo[k]:.6g}, {hi[k]:.6g}]")
        else:
            home = 0.5 * (lo + hi)
        if self.joint_range is not None:
            r = np.broadcast_to(np.asarray(self.joint_range, dtype=float), (n,)) if np.ndim(
                self.joint_range) == 0 else np.asarray(self.joint_range, dtype=float).ravel()
            if r.shape != (n,) or not np.all(np.isfinite(r)) or np.any(r < 0):
                raise DataError(f"joint range needs one value >= 0 or {n} (one per chain joint), got {r}")
            lo, hi = np.maximum(lo, home - r), np.minimum(hi, home + r)
        if self.box is not None:
            b_lo, b_hi = (np.asarray(v, dtype=float) for v in self.box)
            if b_lo.shape != (3,) or b_hi.shape != (3,) or np.any(b_lo >= b_hi):
                raise DataError(f"workspace box needs lower < upper corners (3 values each), got {b_lo}, {b_hi}")
        if self.min_distance < 0 or (self.min_distance > 0 and self.instrument is None):
            raise DataError("min_distance must be >= 0 and needs the instrument position")
        return lo, hi

    def admissible(self, points_base: np.ndarray) -> np.ndarray:
        """Mask of the measured points (N x 3, base frame [m]) that satisfy the workspace constraints."""
        ok = np.ones(len(points_base), bool)
        if self.box is not None:
            b_lo, b_hi = (np.asarray(v, dtype=float) for v in self.box)
            ok &= np.all((points_base >= b_lo) & (points_base <= b_hi), axis=1)
        if self.min_distance > 0:
            d = np.linalg.norm(points_base - np.asarray(self.instrument, dtype=float), axis=1)
            ok &= d >= self.min_distance
        return ok


@dataclass(frozen=True)
class Geometry:
    """The robot geometry at which a design's Jacobians are taken.

    Attributes:
        parameters: full parameter vector of ``ParameterLayout.for_robot(robot)`` (joint error
            twists, tool point [m]; the base twist is zero: ``instrument_T_base`` holds it).
        instrument_T_base: instrument <- base transform (identity: the instrument axes are the
            base axes, as for planning at the nominal geometry).
        source: what it is, for the printed summary (e.g. ``"the nominal geometry"``).
    """

    parameters: np.ndarray
    instrument_T_base: pin.SE3
    source: str = "the nominal geometry"

    @classmethod
    def nominal(cls, robot: Robot, tool_offset: np.ndarray | None = None) -> Geometry:
        """The URDF geometry with the measured point at ``tool_offset`` [m] (tool link frame)."""
        lay = ParameterLayout.for_robot(robot)
        x = np.zeros(lay.size)
        if tool_offset is not None:
            x[lay.tool_slice()] = vector3(tool_offset, "tool_offset")
        return cls(x, pin.SE3.Identity(), "the nominal geometry")

    @classmethod
    def from_result(cls, robot: Robot, result: CalibrationResult, source: str) -> Geometry:
        """The identified geometry of ``result`` (joint errors, tool point, instrument frame of
        the first session) on the nominal ``robot``.

        Raises:
            DataError: the result is not of this robot's chain and tool.
        """
        if result.tool != robot.tool:
            raise DataError(f"{source} is for the tool link {result.tool!r}, not {robot.tool!r}; "
                            f"pass --tool {result.tool}")
        lay = ParameterLayout.for_robot(robot)
        x = np.zeros(lay.size)
        for i, name in enumerate(lay.names):
            if name.startswith("base."):
                continue
            try:
                x[i] = result.parameter(name).value
            except KeyError:
                raise DataError(f"{source} is not a calibration of this robot: it has no parameter {name!r} "
                                f"(chain {', '.join(robot.chain_names)})") from None
        return cls(x, result.instrument_T_base_se3(terms=True), source)  # the frame of the model's values

    @classmethod
    def from_calibration(cls, robot: Robot, calibration: Calibration, source: str) -> Geometry:
        """The identified geometry of a calibration folder (:func:`calib.load_calibration`) on the
        nominal ``robot``, which must be the calibration's nominal URDF (when the folder has it).

        Raises:
            DataError: the calibration is of another robot, tool or nominal URDF.
        """
        nominal = calibration.nominal()
        if nominal is not None:
            same = nominal.chain_names == robot.chain_names and all(
                np.allclose(nominal.model.jointPlacements[a.joint_id].homogeneous,
                            robot.model.jointPlacements[b.joint_id].homogeneous, rtol=0, atol=1e-9)
                for a, b in zip(nominal.chain, robot.chain, strict=True))
            if not same:
                raise DataError(f"{source} is not a calibration of this robot: its nominal URDF "
                                f"({calibration.nominal_path}) differs from {robot.name}'s; give that URDF (--urdf)")
        return cls.from_result(robot, calibration.result, source)


class DesignModel:
    """The identification Jacobian that a planned campaign will have, pose by pose.

    Args:
        robot: the nominal robot.
        sample_q: chain joint values spanning every configuration of interest (where poses may
            be measured, the targets, the workspace): the rank test and the determined directions
            are computed on them.
        components: measured axes of the instrument, e.g. ``"xy"``.
        fix_base: the instrument frame is known (measurements in the base frame).
        tool_offset: expected measured point in the tool link frame [m] (default its origin), at
            the nominal geometry; ignored with ``geometry``.
        geometry: where the Jacobians are taken (default: the nominal one with ``tool_offset``).
        seed: seed of the rank test's perturbation.

    Raises:
        DataError: bad components.
    """

    def __init__(
        self,
        robot: Robot,
        sample_q: np.ndarray,
        *,
        components: str = "xyz",
        fix_base: bool = False,
        tool_offset: np.ndarray | None = None,
        geometry: Geometry | None = None,
        seed: int = 0,
    ) -> None:
        self.robot = robot
        self.mask = parse_components(components)
        self.components = components
        self.fix_base = fix_base
        self.geometry = geometry or Geometry.nominal(robot, tool_offset)
        self.evaluator = KinematicEvaluator(robot)
        lay = self.evaluator.layout
        self.x0 = np.array(self.geometry.parameters, dtype=float)
        T = self.geometry.instrument_T_base
        complete = set(structural_parameters(lay, robot, fix_base).tolist())
        solved = np.array([i for i in priority_order(lay, robot, fix_base) if i in complete], int)
        scale = np.where(lay.is_rotation, 1.0 / robot.reach, 1.0)
        sample_q = np.atleast_2d(np.asarray(sample_q, dtype=float))
        # rank test at a perturbed geometry, tangent directions: only exact aliases go
        rng = np.random.default_rng(seed)
        x = self.x0.copy()
        x[solved] += PERTURBATION * rng.standard_normal(len(solved))
        self.evaluator.set_parameters(x, T)
        _, _, Jp, _ = self.evaluator.measure(self.configurations(sample_q[:RANK_SAMPLE]), tangent=True)
        W = Jp[:, 0][:, self.mask, :].reshape(-1, lay.size)[:, solved] * scale[solved]
        analysis = analyse_columns(W)
        #: identifiable parameters (what a campaign in these configurations determines), natural order
        self.names = [lay.names[i] for i in solved[analysis.kept]]
        # The design works with every column of the complete parametrisation at the planning
        # geometry: which member of an aliased set the rank test keeps is decided at the perturbed
        # geometry, and at the nominal one (exactly parallel axes, a tool point on the last axis) the
        # kept columns can span less than the complete set does (UR5, marker off the flange: 25
        # against 27), so a prediction over the kept columns alone would miss directions.
        self.columns = solved
        self.scale = scale[solved]
        self.evaluator.set_parameters(self.x0, T)
        # directions the configurations of interest determine at the planning geometry
        self._sample_raw = self._raw_blocks(sample_q)
        _, s, Vt = np.linalg.svd(self._sample_raw.reshape(-1, len(self.columns)), full_matrices=False)
        self.basis = Vt[s > DETERMINED_TOL * s[0]].T

    @property
    def k(self) -> int:
        """Measured rows per pose."""
        return int(self.mask.sum())

    @property
    def r(self) -> int:
        """Determined directions (size of the design's information matrix)."""
        return self.basis.shape[1]

    def configurations(self, qv: np.ndarray) -> np.ndarray:
        """Pinocchio configurations from chain joint values (N x n_chain)."""
        return self.robot.configurations(self.robot.chain_names, np.atleast_2d(qv))

    def _raw_blocks(self, qv: np.ndarray) -> np.ndarray:
        _, _, Jp, _ = self.evaluator.measure(self.configurations(qv))
        return Jp[:, 0][:, self.mask, :][..., self.columns] * self.scale

    def blocks(self, qv: np.ndarray) -> np.ndarray:
        """Per pose, the measured rows of the scaled Jacobian in the determined basis (N x k x r)."""
        return self._raw_blocks(qv) @ self.basis

    def sample_blocks(self) -> np.ndarray:
        """:meth:`blocks` of the sample configurations given at construction (computed then)."""
        return self._sample_raw @ self.basis

    def points(self, qv: np.ndarray) -> np.ndarray:
        """The measured point at the planning geometry, robot base frame (N x 3) [m]."""
        return self.evaluator.base_positions(self.configurations(qv))


def tool_points(robot: Robot, qv: np.ndarray, tool_offset: np.ndarray | None = None) -> np.ndarray:
    """The measured point (nominal model, ``tool_offset`` [m] in the tool link frame) in the robot
    base frame (N x 3) [m] at chain joint values ``qv``."""
    ev = KinematicEvaluator(robot)
    ev.set_parameters(Geometry.nominal(robot, tool_offset).parameters, pin.SE3.Identity())
    return ev.base_positions(robot.configurations(robot.chain_names, np.atleast_2d(qv)))


def sample_configurations(
    robot: Robot,
    n: int,
    constraints: Constraints | None = None,
    seed: int = 0,
    tool_offset: np.ndarray | None = None,
) -> np.ndarray:
    """``n`` chain configurations (n x n_chain) [rad or m], uniform in the joint box, that satisfy the
    workspace constraints (rejection sampling with a fixed seed).

    Raises:
        DataError: the constraints are inconsistent, or the share of configurations that satisfy
            them is too small to find ``n`` in ``MAX_DRAWS_PER_SAMPLE * n`` draws (e.g. a box the
            tool cannot reach: refused after the first batch).
    """
    c = constraints or Constraints()
    lo, hi = c.joint_bounds(robot)
    if np.any(lo > hi):
        k = int(np.argmax(lo > hi))
        raise DataError(f"no configuration satisfies the joint limits and the joint range for joint "
                        f"{robot.chain_names[k]!r}")
    rng = np.random.default_rng(seed)
    if c.box is None and c.min_distance == 0:
        return rng.uniform(lo, hi, size=(n, len(lo)))
    out, drawn, got, batch = [], 0, 0, max(256, n)
    while got < n:
        q = rng.uniform(lo, hi, size=(batch, len(lo)))
        drawn += batch
        out.append(q[c.admissible(tool_points(robot, q, tool_offset))])
        got += len(out[-1])
        # give up as soon as the acceptance rate so far cannot reach n within the draw budget
        if got < n and (got == 0 or drawn * n / got > MAX_DRAWS_PER_SAMPLE * n):
            raise DataError(f"only {got} of {drawn} random configurations within the joint box satisfy the "
                            f"workspace box / minimum distance (needed {n}); relax the constraints")
    return np.concatenate(out)[:n]
