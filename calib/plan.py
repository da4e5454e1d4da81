"""Experiment design: predicted accuracy of a campaign, and the poses worth measuring.

**Prediction (Cramér–Rao).** With white instrument noise of std ``sigma`` [m] per measured axis, an
efficient estimator of the complete error model identified from poses with Jacobian ``J`` predicts
the measured point at an unseen configuration with covariance

    Sigma_w = sigma^2 J_w (J^T J)^+ J_w^T,

``J_w`` the Jacobian there. :func:`predict_accuracy` reports, over a dense seeded sample of the
workspace (random configurations within the same constraints), the RMS over the points of
``sqrt(trace Sigma_w)`` (over the measured axes) and its worst case. It is the error of the
*measured point in the instrument frame* at unseen configurations, the instrument <- base frame
being identified from the same data (unless ``fix_base``): what a held-out check against the
instrument measures, minus the noise of the held-out measurement itself.

**What the data determine.** The Jacobian is that of the complete parametrisation
(:func:`calib.parametrisation.structural_parameters`: only exact aliases removed), rotation columns
divided by the reach, evaluated at the nominal geometry with the given tool offset. The
identifiable parameters it reports are those an order-preserving rank test keeps at a randomly
perturbed geometry (:func:`calib.identifiability.analyse_columns`, as the identification does).
The design works in the orthonormal basis of the directions the workspace configurations excite
at the planning geometry (relative singular value above :data:`DETERMINED_TOL`), where the
pseudo-inverse above is an inverse. The prediction does not depend on which member of an aliased
set is kept, nor on the rank loss at exactly parallel nominal axes (tool point on the UR5 flange
axis: 25 directions instead of 27; the two missing ones are so weak on a real robot that the
prediction at a 1 mm / 1 mrad geometry agrees to 1e-4).

**Observability indices** of a design, from the singular values s_1 >= ... >= s_r of that scaled
Jacobian (N poses): ``d_optimality`` = (prod s_i)^(1/r) / sqrt(N) (Borm & Menq's O1, the
D-criterion per pose), ``condition_number`` = s_1 / s_r, ``min_singular_value`` = s_r (O3) and
``noise_amplification`` = s_r^2 / s_1 (Nahvi & Hollerbach's O4), all in [m] (rotations times reach).

**Planning.** :func:`plan_poses` samples candidate configurations within the joint limits and the
:class:`Constraints`, chooses N of them by greedy D-optimal selection with Fedorov exchanges
(:mod:`calib.doptimal`), optionally on top of poses already measured, orders them by a short joint
tour and predicts the accuracy of the plan and of N random candidates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import doptimal
from .errormodel import KinematicEvaluator
from .exceptions import DataError
from .identifiability import analyse_columns
from .inputs import vector3
from .output import npz_mark, write_file
from .parametrisation import parse_components, priority_order, structural_parameters
from .problem import PERTURBATION  # the identification's: plan and identify see the same aliases
from .robot import Robot

#: Relative singular value below which a direction counts as not determined by any candidate.
DETERMINED_TOL = 1e-9
#: A design whose information matrix has a relative eigenvalue below this (condition number of
#: the Jacobian above 1e7) does not determine the model: its predicted error is reported as inf.
SINGULAR_TOL = 1e-14
#: Configurations used for the rank test.
RANK_SAMPLE = 300
#: Workspace configurations of the prediction.
WORKSPACE = 2000
#: Random designs whose median is reported beside a plan.
RANDOM_DRAWS = 5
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

    def joint_bounds(self, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper chain joint values [rad or m]: the limits intersected with the box.

        Raises:
            DataError: wrong sizes, a home outside the limits, or an empty intersection.
        """
        names = robot.chain_names
        lo, hi = robot.joint_limits(names)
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
class Accuracy:
    """Predicted accuracy of a campaign (see the module docstring).

    Attributes:
        rms: RMS over the workspace of the predicted position error [m].
        max: its largest value over the workspace sample [m].
        point_std: per workspace configuration, sqrt(trace) of the predicted covariance [m].
        workspace_q: the workspace configurations (chain joint values [rad or m]).
        workspace_points: the measured point there, nominal model, robot base frame [m].
        n_poses: poses of the campaign.
        noise: instrument std per measured axis [m].
        d_optimality, condition_number, min_singular_value, noise_amplification: observability
            indices of the scaled Jacobian ([m], rotations times the reach).
        log_det: log det(J^T J) of the scaled Jacobian (the D-criterion itself).
    """

    rms: float
    max: float
    point_std: np.ndarray
    workspace_q: np.ndarray
    workspace_points: np.ndarray
    n_poses: int
    noise: float
    d_optimality: float
    condition_number: float
    min_singular_value: float
    noise_amplification: float
    log_det: float

    def line(self) -> str:
        """One line: RMS, max [um], condition number, D-optimality."""
        return (f"{1e6 * self.rms:8.2f} um RMS {1e6 * self.max:8.2f} um max   cond {self.condition_number:9.3g}   "
                f"D-opt {self.d_optimality:9.3g}")


class DesignModel:
    """The identification Jacobian that a planned campaign will have, pose by pose.

    Args:
        robot: the nominal robot.
        components: measured axes of the instrument, e.g. ``"xy"`` (instrument axes taken as the
            robot base axes for planning).
        fix_base: the instrument frame is known (measurements in the base frame).
        tool_offset: expected measured point in the tool link frame [m] (default its origin).
        sample_q: chain joint values spanning the configurations of interest (workspace): the
            rank test and the determined directions are computed on them.
        seed: seed of the rank test's perturbation.
    """

    def __init__(
        self,
        robot: Robot,
        sample_q: np.ndarray,
        *,
        components: str = "xyz",
        fix_base: bool = False,
        tool_offset: np.ndarray | None = None,
        seed: int = 0,
    ) -> None:
        self.robot = robot
        self.mask = parse_components(components)
        self.components = components
        self.fix_base = fix_base
        self.evaluator = KinematicEvaluator(robot)
        lay = self.evaluator.layout
        self.x0 = np.zeros(lay.size)
        if tool_offset is not None:
            self.x0[lay.tool_slice()] = vector3(tool_offset, "tool_offset")
        complete = set(structural_parameters(lay, robot, fix_base).tolist())
        solved = np.array([i for i in priority_order(lay, robot, fix_base) if i in complete], int)
        scale = np.where(lay.is_rotation, 1.0 / robot.reach, 1.0)
        # rank test at a perturbed geometry, tangent directions: only exact aliases go
        rng = np.random.default_rng(seed)
        x = self.x0.copy()
        x[solved] += PERTURBATION * rng.standard_normal(len(solved))
        self.evaluator.set_parameters(x, pin.SE3.Identity())
        Q = self.configurations(sample_q[:RANK_SAMPLE])
        _, _, Jp, _ = self.evaluator.measure(Q, tangent=True)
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
        self.evaluator.set_parameters(self.x0, pin.SE3.Identity())
        # directions the configurations of interest determine at the planning geometry
        _, s, Vt = np.linalg.svd(self._raw_blocks(sample_q).reshape(-1, len(self.columns)), full_matrices=False)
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

    def points(self, qv: np.ndarray) -> np.ndarray:
        """The measured point (nominal model, tool offset), robot base frame (N x 3) [m]."""
        p, _, _, _ = self.evaluator.measure(self.configurations(qv), jacobian=False)
        return p[:, 0]


def tool_points(robot: Robot, qv: np.ndarray, tool_offset: np.ndarray | None = None) -> np.ndarray:
    """The measured point (nominal model, ``tool_offset`` [m] in the tool link frame) in the robot
    base frame (N x 3) [m] at chain joint values ``qv``."""
    ev = KinematicEvaluator(robot)
    x = np.zeros(ev.layout.size)
    if tool_offset is not None:
        x[ev.layout.tool_slice()] = vector3(tool_offset, "tool_offset")
    ev.set_parameters(x, pin.SE3.Identity())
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


def _indices(A: np.ndarray, n_poses: int) -> dict[str, float]:
    """Observability indices and log det of a stacked design Jacobian ((n_poses k) x r)."""
    s = np.linalg.svd(A, compute_uv=False) if A.size else np.zeros(0)
    n_poses = max(n_poses, 1)
    with np.errstate(divide="ignore"):
        log_s = np.log(s)
    r = len(s)
    return {
        "d_optimality": float(np.exp(log_s.mean()) / np.sqrt(n_poses)) if r else 0.0,
        "condition_number": float(s[0] / s[-1]) if r and s[-1] > 0 else float("inf"),
        "min_singular_value": float(s[-1]) if r else 0.0,
        "noise_amplification": float(s[-1] ** 2 / s[0]) if r else 0.0,
        "log_det": float(2 * log_s.sum()),
    }


def _accuracy(model: DesignModel, A: np.ndarray, n_poses: int, workspace_q: np.ndarray, Bw: np.ndarray,
              points: np.ndarray, noise: float) -> Accuracy:
    """Accuracy of a design with stacked Jacobian A ((n_poses k) x r) over workspace blocks Bw."""
    ind = _indices(A, n_poses)
    M = A.T @ A
    w = np.linalg.eigvalsh(M) if M.size else np.zeros(0)
    std = np.full(len(workspace_q), np.inf)
    if len(w) and w[0] > SINGULAR_TOL * w[-1]:
        L = np.linalg.cholesky(M)
        X = np.linalg.solve(L, Bw.reshape(-1, model.r).T)  # r x (Nw k)
        std = noise * np.sqrt(np.sum(X**2, axis=0).reshape(len(workspace_q), -1).sum(axis=1))
    return Accuracy(
        rms=float(np.sqrt(np.mean(std**2))),
        max=float(np.max(std)),
        point_std=std,
        workspace_q=workspace_q,
        workspace_points=points,
        n_poses=n_poses,
        noise=float(noise),
        **ind,
    )


def _um(v: float) -> str:
    return f"{1e6 * v:.2f}" if np.isfinite(v) else "inf"


def _check_noise(noise: float) -> float:
    if not np.isfinite(noise) or noise <= 0:
        raise DataError(f"noise must be a positive std [m], got {noise}")
    return float(noise)


def predict_accuracy(
    robot: Robot,
    q: np.ndarray,
    noise: float,
    *,
    components: str = "xyz",
    fix_base: bool = False,
    tool_offset: np.ndarray | None = None,
    constraints: Constraints | None = None,
    workspace: int | np.ndarray = WORKSPACE,
    seed: int = 0,
) -> Accuracy:
    """Predicted post-calibration error of a campaign measured at chain joint values ``q``.

    Args:
        robot: the nominal robot.
        q: the campaign's chain joint values (N x n_chain) [rad or m], columns in
            ``robot.chain_names`` order.
        noise: instrument std per measured axis [m] (laser tracker 10-30e-6, mocap 0.5-2e-3).
        components, fix_base, tool_offset: as for :class:`DesignModel`.
        constraints: where the workspace sample is drawn (default: the joint limits).
        workspace: number of random workspace configurations, or the configurations themselves.
        seed: seed of the workspace sample (``seed + 1``) and of the rank test.

    Returns:
        The :class:`Accuracy` (errors in [m]); ``rms`` is inf when the poses do not determine
        a direction that moves the workspace points (relative eigenvalue of J^T J below
        :data:`SINGULAR_TOL`).

    Raises:
        DataError: bad noise, constraints or shapes.
    """
    noise = _check_noise(noise)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[1] != len(robot.chain):
        raise DataError(f"q needs {len(robot.chain)} columns ({', '.join(robot.chain_names)}), got {q.shape[1]}")
    wq = (sample_configurations(robot, int(workspace), constraints, seed + 1, tool_offset)
          if np.ndim(workspace) == 0 else np.atleast_2d(np.asarray(workspace, dtype=float)))
    model = DesignModel(robot, wq, components=components, fix_base=fix_base, tool_offset=tool_offset, seed=seed)
    A = model.blocks(q).reshape(-1, model.r)
    return _accuracy(model, A, len(q), wq, model.blocks(wq), model.points(wq), noise)


@dataclass(frozen=True)
class Plan:
    """A planned campaign.

    Attributes:
        q: the poses to measure (N x n_chain) [rad or m], in tour order.
        joint_names: the chain joints (columns of ``q``).
        accuracy: predicted accuracy of the campaign (with the poses already measured, if any).
        random: that of the measured poses plus N random candidates (median RMS of a few draws).
        measured: predicted accuracy of the poses already measured alone (None if none).
        n_candidates: candidates the poses were chosen from.
        parameters: names of the identifiable parameters the design is for.
        motion: total joint motion along the tour [rad or m] (max over joints per move), and
            ``motion_unordered`` in selection order.
        pose_points: the measured point at each planned pose, nominal model, base frame [m].
        settings: noise, components, fix_base, seed, n_measured (also written to ``plan.npz``).
    """

    q: np.ndarray
    joint_names: tuple[str, ...]
    accuracy: Accuracy
    random: Accuracy
    measured: Accuracy | None
    n_candidates: int
    parameters: tuple[str, ...]
    motion: float
    motion_unordered: float
    pose_points: np.ndarray
    settings: dict = field(default_factory=dict)

    def report(self, robot: Robot) -> str:
        """The printed summary: predicted accuracy of the plan beside random poses."""
        s = self.settings
        n, m = len(self.q), s.get("n_measured", 0)
        a = self.accuracy
        lines = [
            f"{robot.name} (tool {robot.tool}): {len(self.parameters)} identifiable parameters, noise "
            f"{1e6 * s['noise']:g} um per axis, components {s['components']}"
            + (", instrument = base" if s["fix_base"] else ""),
            f"{n} poses chosen from {self.n_candidates} candidates (D-optimal, greedy + exchange)"
            + (f", added to {m} measured" if m else ""),
            f"predicted error of the measured point over the workspace ({len(a.point_std)} configurations):",
            f"  {'campaign':<22s} {'RMS':>9s} {'max':>9s} {'cond':>9s} {'D-opt':>9s} {'sigma_min':>9s} {'O4':>9s}",
        ]
        rows = [] if self.measured is None else [(f"{m} measured", self.measured)]
        rows += [(f"{m} + {n} planned" if m else f"{n} planned", a),
                 (f"{m} + {n} random" if m else f"{n} random", self.random)]
        for label, acc in rows:
            lines.append(f"  {label:<22s} {_um(acc.rms):>9s} {_um(acc.max):>9s} {acc.condition_number:9.3g} "
                         f"{acc.d_optimality:9.3g} {acc.min_singular_value:9.3g} {acc.noise_amplification:9.3g}")
        lines.append("  (um; cond, D-opt, sigma_min, O4 = sigma_min^2/sigma_max of the Jacobian, rotations x reach; "
                     "random: median of 5 draws)")
        lines.append(f"joint motion along the tour: {self.motion:.3g} (selection order {self.motion_unordered:.3g}), "
                     "sum over moves of max |dq| [rad or m]")
        return "\n".join(lines)

    def arrays(self) -> dict[str, np.ndarray]:
        """What ``plan.npz`` holds (no object arrays)."""
        out = {"q": self.q, "joint_names": np.array(self.joint_names, dtype=str)}
        for prefix, acc in (("predicted", self.accuracy), ("random", self.random), ("measured", self.measured)):
            if acc is None:
                continue
            out[f"{prefix}_rms"] = np.array(acc.rms)
            out[f"{prefix}_max"] = np.array(acc.max)
            for key in ("d_optimality", "condition_number", "min_singular_value", "noise_amplification"):
                out[f"{prefix}_{key}"] = np.array(getattr(acc, key))
        out["parameters"] = np.array(self.parameters, dtype=str)
        out["n_candidates"] = np.array(self.n_candidates)
        out["motion"] = np.array(self.motion)
        for k, v in self.settings.items():
            out[k] = np.array(v)
        return out

    def save(self, path: str | Path, force: bool = False) -> None:
        """Write ``plan.npz`` atomically (see :meth:`arrays`).

        Raises:
            OutputExistsError: ``path`` exists and ``force`` is False.
        """
        arrays = self.arrays()

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays, **npz_mark(arrays))  # marked: a later --force may replace it

        write_file(path, write, force=force)


def plan_poses(
    robot: Robot,
    n_poses: int,
    noise: float,
    *,
    candidates: int | np.ndarray = 20000,
    constraints: Constraints | None = None,
    components: str = "xyz",
    fix_base: bool = False,
    tool_offset: np.ndarray | None = None,
    measured: np.ndarray | None = None,
    workspace: int | np.ndarray = WORKSPACE,
    max_passes: int = 10,
    seed: int = 0,
) -> Plan:
    """Choose ``n_poses`` poses among random candidates by D-optimal selection.

    Args:
        robot: the nominal robot.
        n_poses: poses to choose (to add, with ``measured``).
        noise: instrument std per measured axis [m].
        candidates: number of random candidate configurations (within the joint limits and the
            constraints, seed ``seed``), or the candidates themselves (N x n_chain).
        constraints: joint box around a home, workspace box, distance from the instrument.
        components, fix_base, tool_offset: as for :class:`DesignModel`.
        measured: chain joint values already measured (kept; the plan adds the poses that help most).
        workspace: workspace sample of the prediction (number, or configurations).
        max_passes: bound on the exchange passes.
        seed: seed of the candidates (``seed``), the workspace (``seed + 1``), the random designs.

    Raises:
        DataError: constraints that no candidate satisfies, too few poses for the parameters, bad
            sizes or noise.
    """
    noise = _check_noise(noise)
    if n_poses < 1:
        raise DataError(f"the number of poses must be positive, got {n_poses}")
    cq = (sample_configurations(robot, int(candidates), constraints, seed, tool_offset)
          if np.ndim(candidates) == 0 else np.atleast_2d(np.asarray(candidates, dtype=float)))
    if n_poses > len(cq):
        raise DataError(f"cannot choose {n_poses} poses from {len(cq)} candidates; ask for more candidates")
    wq = (sample_configurations(robot, int(workspace), constraints, seed + 1, tool_offset)
          if np.ndim(workspace) == 0 else np.atleast_2d(np.asarray(workspace, dtype=float)))
    model = DesignModel(robot, wq, components=components, fix_base=fix_base, tool_offset=tool_offset, seed=seed)
    n_old = 0 if measured is None else len(measured)
    if (n_old + n_poses) * model.k <= model.r:
        raise DataError(f"{n_old + n_poses} poses give {(n_old + n_poses) * model.k} measured values, not more than "
                        f"the {model.r} directions to determine; plan at least "
                        f"{model.r // model.k + 1 - n_old} poses")
    A = model.blocks(cq)
    A_old = model.blocks(measured).reshape(-1, model.r) if n_old else np.zeros((0, model.r))
    chosen, _ = doptimal.select(A, n_poses, M0=A_old.T @ A_old, max_passes=max_passes)
    Bw, points = model.blocks(wq), model.points(wq)

    def acc(rows: np.ndarray) -> Accuracy:
        return _accuracy(model, np.vstack([A_old, A[rows].reshape(-1, model.r)]), n_old + len(rows), wq, Bw,
                         points, noise)

    rng = np.random.default_rng(seed + 2)
    draws = [acc(rng.choice(len(cq), n_poses, replace=False)) for _ in range(RANDOM_DRAWS)]
    random = sorted(draws, key=lambda a: a.rms)[RANDOM_DRAWS // 2]
    q_sel = cq[chosen]
    start = measured[-1] if n_old else (constraints.home if constraints and constraints.home is not None else None)
    order = doptimal.tour(q_sel, start=start)
    return Plan(
        q=q_sel[order],
        joint_names=tuple(robot.chain_names),
        accuracy=acc(chosen),
        random=random,
        measured=_accuracy(model, A_old, n_old, wq, Bw, points, noise) if n_old else None,
        n_candidates=len(cq),
        parameters=tuple(model.names),
        motion=doptimal.path_length(q_sel[order]),
        motion_unordered=doptimal.path_length(q_sel),
        pose_points=model.points(q_sel[order]),
        settings={"noise": noise, "components": components, "fix_base": fix_base, "seed": seed,
                  "n_measured": n_old},
    )


def chain_values(robot: Robot, joint_names, q: np.ndarray) -> np.ndarray:
    """The chain joints' columns of ``q`` (N x n, named by ``joint_names``), in chain order.

    Raises:
        UnknownJointError: a name is not a joint of the robot, or is repeated.
        DataError: a chain joint is missing, or the shapes disagree.
    """
    names = robot.check_joint_names(joint_names)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[1] != len(names):
        raise DataError(f"q has {q.shape[1]} columns but there are {len(names)} joint names")
    missing = [n for n in robot.chain_names if n not in names]
    if missing:
        raise DataError(f"the poses do not give the chain joint(s) {', '.join(map(repr, missing))}")
    return q[:, [names.index(n) for n in robot.chain_names]]
