"""Experiment design: the poses worth measuring for the accuracy wanted where the robot works.

:func:`plan_poses` samples candidate configurations where poses may be measured (the joint limits
and the :class:`Constraints`), chooses N of them, optionally on top of poses already measured, by
one of two criteria, orders them by a short joint tour and predicts (:mod:`calib.planning.accuracy`) the
accuracy of the plan, of the D-optimal design and of N random candidates, over the targets and
over the whole workspace (and, when constrained, over where poses may be measured).

**Targets** are where the accuracy is wanted: configurations, or tool positions in the robot base
frame turned into configurations by IK (:mod:`calib.planning.targets`); by default, random configurations
within the joint limits (the whole workspace).

**Criteria.** ``"workspace"`` (:mod:`calib.planning.ioptimal`, the default with targets): the poses that
minimise the predicted mean squared error over the targets, trace(J_T (J_D^T J_D)^+ J_T^T) / |T|
(I- or V-optimality); ``"d"`` (:mod:`calib.planning.doptimal`, the default without): the poses that
maximise det(J_D^T J_D), the information over all the parameters, wherever the robot works.

**Geometry.** The Jacobians are taken at a :class:`calib.planning.design.Geometry`: the nominal one with
the expected tool offset, or the identified one of a campaign already measured or of a calibration.

**What cannot be planned is refused** (:class:`calib.exceptions.DataError`): candidates that
cannot determine what moves the targets (a joint range of 0 or 1e-6 rad, a joint that never moves
where poses may be measured while the targets move it), planned poses that do not determine it,
too few poses for the directions to determine, constraints no candidate satisfies.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._util.output import npz_mark, write_file
from .._util.progress import progress, stage
from ..exceptions import DataError
from ..robot import Robot
from . import doptimal, ioptimal
from .accuracy import SINGULAR_TOL, WORKSPACE, Accuracy, accuracy, check_noise, point_std
from .design import Constraints, DesignModel, Geometry, sample_configurations
from .targets import check_limits, configurations_from_positions

#: Candidates whose Jacobians are computed per progress step.
JACOBIAN_CHUNK = 5000
#: Random designs whose median (by RMS over the targets) is reported beside a plan.
RANDOM_DRAWS = 5
#: Selection criteria: prediction-optimal over the targets, D-optimal.
CRITERIA = ("workspace", "d")
#: Candidates whose directions join the sample the design basis is computed on.
BASIS_CANDIDATES = 500
#: Row order of the printed designs, and the printed name of each region.
DESIGNS = ("measured", "planned", "D-optimal", "random")
REGIONS = {"targets": "targets", "workspace": "workspace", "region": "where measured"}


@dataclass(frozen=True)
class Plan:
    """A planned campaign.

    Attributes:
        q: the poses to measure (N x n_chain) [rad or m], in tour order.
        joint_names: the chain joints (columns of ``q``).
        predictions: design -> region -> :class:`Accuracy`. Designs (:data:`DESIGNS`): ``planned``
            (with the poses already measured, if any), ``random`` (those plus N random candidates:
            the median by RMS over the targets of a few draws), ``D-optimal`` (with the workspace
            criterion), ``measured`` (the poses already measured alone). Regions: ``targets``,
            ``workspace`` (the whole workspace, when the targets are not), ``region`` (where poses may
            be measured, when the constraints restrict it).
        regions: region -> what its configurations are.
        n_candidates: candidates the poses were chosen from.
        parameters: names of the identifiable parameters the design is for.
        motion: total joint motion along the tour [rad or m] (max over joints per move), and
            ``motion_unordered`` in selection order.
        pose_points: the measured point at each planned pose, planning geometry, base frame [m].
        target_q: the targets' configurations (T x n_chain) [rad or m].
        settings: noise, components, fix_base, seed, n_measured, criterion, geometry (also written
            to ``plan.npz``).
    """

    q: np.ndarray
    joint_names: tuple[str, ...]
    predictions: dict[str, dict[str, Accuracy]]
    regions: dict[str, str]
    n_candidates: int
    parameters: tuple[str, ...]
    motion: float
    motion_unordered: float
    pose_points: np.ndarray
    target_q: np.ndarray
    settings: dict = field(default_factory=dict)

    @property
    def accuracy(self) -> Accuracy:
        """The planned campaign's predicted accuracy over the targets."""
        return self.predictions["planned"]["targets"]

    @property
    def random(self) -> Accuracy:
        """That of the random designs (median), over the targets."""
        return self.predictions["random"]["targets"]

    @property
    def measured(self) -> Accuracy | None:
        """That of the poses already measured alone, over the targets (None if none)."""
        return self.predictions["measured"]["targets"] if "measured" in self.predictions else None

    def report(self, robot: Robot) -> str:
        """The printed summary: where the Jacobians are taken, the targets, the predicted accuracy
        of the plan beside the D-optimal and random designs, over each region."""
        s = self.settings
        n, m = len(self.q), s.get("n_measured", 0)
        crit = ("workspace criterion: the mean predicted error over the targets" if s["criterion"] == "workspace"
                else "D-optimal")
        lines = [
            f"{robot.name} (tool {robot.tool}): {len(self.parameters)} identifiable parameters, noise "
            f"{1e6 * s['noise']:g} um per axis, components {s['components']}"
            + (", instrument = base" if s["fix_base"] else ""),
            f"Jacobians at {s['geometry']}",
            *[f"{REGIONS[k]}: {v}" for k, v in self.regions.items()],
            f"{n} poses chosen from {self.n_candidates} candidates ({crit}; greedy + exchange)"
            + (f", added to {m} measured" if m else ""),
            "predicted error of the measured point, RMS and max [um]:",
        ]
        lines.append(f"  {'':<20s}" + "".join(f" {REGIONS[k]:^17s}" for k in self.regions))
        lines.append(f"  {'campaign':<20s}" + "".join(f" {'RMS':>8s} {'max':>8s}" for _ in self.regions)
                     + f" {'cond':>9s} {'D-opt':>9s} {'sigma_min':>9s} {'O4':>9s}")
        for d in DESIGNS:
            if d not in self.predictions:
                continue
            label = {"measured": f"{m} measured"}.get(d, f"{m} + {n} {d}" if m else f"{n} {d}")
            accs = self.predictions[d]
            a = accs["targets"]
            cells = "".join(f" {_um(accs[k].rms):>8s} {_um(accs[k].max):>8s}" for k in self.regions)
            lines.append(f"  {label:<20s}{cells} {a.condition_number:9.3g} {a.d_optimality:9.3g} "
                         f"{a.min_singular_value:9.3g} {a.noise_amplification:9.3g}")
        lines.append("  (cond, D-opt, sigma_min, O4 = sigma_min^2/sigma_max of the Jacobian, rotations x reach; "
                     f"random: median of {RANDOM_DRAWS} draws)")
        lines.append(f"joint motion along the tour: {self.motion:.3g} (selection order {self.motion_unordered:.3g}), "
                     "sum over moves of max |dq| [rad or m]")
        return "\n".join(lines)

    def arrays(self) -> dict[str, np.ndarray]:
        """What ``plan.npz`` holds (no object arrays): ``q``, ``joint_names``, ``target_q``, the
        settings, and per design (``predicted``, ``random``, ``doptimal``, ``measured``) its
        ``*_rms``, ``*_max`` [m] and observability indices over the targets, and ``*_workspace_rms``,
        ``*_region_rms`` (and ``_max``) over the other regions."""
        out = {"q": self.q, "joint_names": np.array(self.joint_names, dtype=str), "target_q": self.target_q}
        prefix = {"planned": "predicted", "random": "random", "D-optimal": "doptimal", "measured": "measured"}
        for d, accs in self.predictions.items():
            p = prefix[d]
            for region, acc in accs.items():
                infix = "" if region == "targets" else f"_{region}"
                out[f"{p}{infix}_rms"] = np.array(acc.rms)
                out[f"{p}{infix}_max"] = np.array(acc.max)
            for key in ("d_optimality", "condition_number", "min_singular_value", "noise_amplification"):
                out[f"{p}_{key}"] = np.array(getattr(accs["targets"], key))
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
                np.savez(f, **arrays, **npz_mark(arrays, kind="plan"))  # marked: a later --force may replace it

        write_file(path, write, force=force, kind="plan")


def _um(v: float) -> str:
    return f"{1e6 * v:.2f}" if np.isfinite(v) else "inf"


def _sample(robot: Robot, n: int | np.ndarray, constraints: Constraints | None, seed: int,
            tool_offset: np.ndarray | None) -> np.ndarray:
    """``n`` configurations sampled within the constraints, or ``n`` itself (configurations)."""
    if np.ndim(n) == 0:
        return sample_configurations(robot, int(n), constraints, seed, tool_offset)
    return np.atleast_2d(np.asarray(n, dtype=float))


def _undetermined(robot: Robot, who: str, cq: np.ndarray, n_bad: int, n_targets: int) -> DataError:
    """The refusal of targets that ``who`` (the candidates, the planned poses) cannot determine,
    with the likely cause read from the spread of the candidates."""
    width = np.ptp(cq, axis=0)
    held = [robot.chain_names[c] for c in np.flatnonzero(width <= 1e-12)]
    where = f"{who} cannot determine what moves the measured point at {n_bad} of {n_targets} targets"
    if len(held) == len(width):
        return DataError(f"{where}: every candidate is the same configuration (a joint range of 0?); no campaign "
                         "there determines the model: widen --joint-range")
    if held:
        return DataError(f"{where}: joint(s) {', '.join(map(repr, held))} never move where poses may be measured "
                         "(a joint range of 0?), and the targets need what their motion determines: widen their "
                         "--joint-range, or give targets that hold them too")
    return DataError(f"{where}: the candidates vary too little (by at most {width.max():.3g} rad or m per "
                     "joint, or by too little together); widen --joint-range or relax the constraints"
                     + (", or plan more poses" if who != "the candidates" else ""))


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
    targets: np.ndarray | None = None,
    target_positions: np.ndarray | None = None,
    criterion: str | None = None,
    geometry: Geometry | None = None,
    target_source: str = "",
    max_passes: int = 10,
    seed: int = 0,
) -> Plan:
    """Choose ``n_poses`` poses among random candidates for the accuracy wanted at the targets.

    Args:
        robot: the nominal robot.
        n_poses: poses to choose (to add, with ``measured``).
        noise: instrument std per measured axis [m].
        candidates: number of random candidates within the limits and the constraints (seed
            ``seed``), or the candidates themselves (N x n_chain).
        constraints: where poses may be measured (joint box, workspace box, instrument distance).
        components, fix_base, tool_offset, geometry: as for :class:`calib.planning.design.DesignModel`.
        measured: chain joint values already measured (kept; the plan adds the poses that help most).
        workspace: the whole workspace: number of random configurations within the joint limits
            (seed ``seed + 1``), or the configurations.
        targets: where the accuracy is wanted, chain configurations (T x n_chain); default the workspace.
        target_positions: or tool positions (T x 3) in the robot base frame [m], to configurations
            by IK from ``constraints.home`` (default mid-range).
        criterion: ``"workspace"`` or ``"d"`` (default: ``"workspace"`` with targets, else ``"d"``).
        target_source: where the targets come from, for the summary (e.g. ``"from region.npz"``).
        max_passes: bound on the exchange passes; seed: of the candidates, workspace (+1), random designs (+2).

    Raises:
        DataError: constraints that no candidate satisfies, targets that the candidates or the
            planned poses cannot determine, too few poses, bad sizes, noise or criterion.
        JointLimitError: a target configuration outside the joint limits.
    """
    noise = check_noise(noise)
    if n_poses < 1:
        raise DataError(f"the number of poses must be positive, got {n_poses}")
    given = targets is not None or target_positions is not None
    criterion = _criterion(criterion, given, targets is not None and target_positions is not None)
    geometry = geometry or Geometry.nominal(robot, tool_offset)
    constraints = constraints or Constraints()
    with stage("sampling the candidates"):
        cq = _sample(robot, candidates, constraints, seed, tool_offset)
        if n_poses > len(cq):
            raise DataError(f"cannot choose {n_poses} poses from {len(cq)} candidates; ask for more candidates")
        wq, regions = _regions(robot, geometry, constraints, workspace, targets, target_positions, seed, tool_offset)
        tq = regions["targets"]
    old = np.zeros((0, len(robot.chain))) if measured is None else _measured(robot, measured)
    with stage(f"the design model ({len(cq)} candidates)"):
        d = _Design(robot, DesignModel(robot, np.vstack([*_distinct(regions, wq), old, cq[:BASIS_CANDIDATES]]),
                                       components=components, fix_base=fix_base, geometry=geometry, seed=seed),
                    cq, old, regions, wq, n_poses, noise)
    with stage(f"choosing {n_poses} poses ({criterion} criterion)"):
        chosen, d_chosen = ioptimal.choose(d.A, d.A_old, d.B["targets"], n_poses, criterion == "workspace",
                                           SINGULAR_TOL, max_passes)
    with stage("the predicted accuracy"):
        predictions = {"measured": d.predict(None)} if len(old) else {}
        predictions["planned"] = d.predict(chosen)
        std = predictions["planned"]["targets"].point_std
        if not np.all(np.isfinite(std)):
            raise _undetermined(robot, f"the {n_poses} planned poses", cq, int(np.sum(~np.isfinite(std))), len(tq))
        if d_chosen is not None:
            predictions["D-optimal"] = d.predict(d_chosen)
        predictions["random"] = d.predict(d.median_random(n_poses, seed + 2))
    return _plan(robot, d.model, cq, chosen, old, constraints, predictions, regions,
                 _label(len(tq), given, target_positions is not None, target_source), criterion,
                 {"noise": noise, "components": components, "fix_base": fix_base, "seed": seed})


def _regions(robot: Robot, geometry, constraints: Constraints, workspace, targets, target_positions, seed: int,
             tool_offset) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The whole workspace's configurations and the regions predicted over: the targets (the
    workspace by default), the workspace beside given targets, where poses may be measured."""
    wq = _sample(robot, workspace, None, seed + 1, tool_offset)
    given = targets is not None or target_positions is not None
    tq = _targets(robot, geometry, constraints, targets, target_positions) if given else wq
    regions = {"targets": tq} | ({"workspace": wq} if given else {})
    if constraints.restricts:
        regions["region"] = _sample(robot, workspace if np.ndim(workspace) == 0 else len(wq), constraints, seed + 1,
                                    tool_offset)
    return wq, regions


def _label(n: int, given: bool, positions: bool, source: str) -> str:
    """What the given targets are, for the summary ("" for the default ones)."""
    src = f" {source}" if source else ""
    if not given:
        return ""
    if positions:
        return f"{n} positions of the measured point{src} (robot base frame), configurations by IK from the home"
    return f"{n} configurations{src}"


def _criterion(criterion: str | None, given: bool, both: bool) -> str:
    """The selection criterion: as given, else ``"workspace"`` with targets and ``"d"`` without.

    Raises:
        DataError: an unknown criterion, or targets given both ways.
    """
    if both:
        raise DataError("give the targets as configurations or as positions, not both")
    criterion = criterion or ("workspace" if given else "d")
    if criterion not in CRITERIA:
        raise DataError(f"criterion must be one of {', '.join(CRITERIA)}, got {criterion!r}")
    return criterion


def _targets(robot: Robot, geometry: Geometry, constraints: Constraints, targets: np.ndarray | None,
             positions: np.ndarray | None) -> np.ndarray:
    """The target configurations: given (checked against the limits), or by IK from the home
    (default mid-range) for tool positions.

    Raises:
        DataError, JointLimitError: wrong columns, outside the limits, positions out of reach.
    """
    if positions is not None:
        home = constraints.home if constraints.home is not None else np.mean(constraints.joint_bounds(robot), axis=0)
        return configurations_from_positions(robot, geometry, positions, home)[0]
    tq = np.atleast_2d(np.asarray(targets, dtype=float))
    if tq.ndim != 2 or tq.shape[1] != len(robot.chain) or len(tq) == 0:
        raise DataError(f"targets need {len(robot.chain)} columns ({', '.join(robot.chain_names)}) and a row, "
                        f"got shape {tq.shape}")
    if not np.all(np.isfinite(tq)):
        i = int(np.argwhere(~np.isfinite(tq))[0][0])
        raise DataError(f"targets contain NaN or inf (target {i + 1}, index {i})")
    return check_limits(robot, tq, "target")


def _measured(robot: Robot, measured) -> np.ndarray:
    """The chain configurations already measured, N x n_chain finite numbers.

    Raises:
        DataError: another shape, NaN or inf.
    """
    q = np.atleast_2d(np.asarray(measured, dtype=float))
    if q.ndim != 2 or q.shape[1] != len(robot.chain):
        raise DataError(f"measured needs {len(robot.chain)} columns ({', '.join(robot.chain_names)}), got shape "
                        f"{q.shape}")
    if not np.all(np.isfinite(q)):
        i = int(np.argwhere(~np.isfinite(q))[0][0])
        raise DataError(f"measured contains NaN or inf (pose {i + 1}, index {i})")
    return q


def _distinct(regions: dict[str, np.ndarray], wq: np.ndarray) -> list[np.ndarray]:
    """The whole workspace, then the other regions' configurations (the targets unless they are it)."""
    return [wq, *(v for v in regions.values() if v is not wq)]


class _Design:
    """The blocks of the candidates, of the poses already measured and of every region in one
    design basis, and the predictions of a design over the regions.

    Raises:
        DataError: too few poses for the directions to determine, or targets that the candidates
            (with the poses already measured) cannot determine.
    """

    def __init__(self, robot: Robot, model: DesignModel, cq: np.ndarray, old: np.ndarray,
                 regions: dict[str, np.ndarray], wq: np.ndarray, n_poses: int, noise: float) -> None:
        self.model, self.old, self.regions, self.noise = model, old, regions, noise
        if (len(old) + n_poses) * model.k <= model.r:
            raise DataError(f"{len(old) + n_poses} poses give {(len(old) + n_poses) * model.k} measured values, "
                            f"not more than the {model.r} directions to determine; plan at least "
                            f"{model.r // model.k + 1 - len(old)} poses")
        blocks, offset, by_id = model.sample_blocks(), 0, {}
        for v in _distinct(regions, wq):  # the sample's order
            by_id[id(v)] = blocks[offset : offset + len(v)]
            offset += len(v)
        self.B = {k: by_id[id(v)] for k, v in regions.items()}
        # the candidates' Jacobians, a chunk per progress step (200 000 candidates: tens of seconds)
        chunks = range(0, len(cq), JACOBIAN_CHUNK)
        self.A = np.concatenate([model.blocks(cq[s : s + JACOBIAN_CHUNK])
                                 for s in progress(chunks, total=len(chunks), label="the candidates' Jacobians")])
        self.A_old = model.blocks(old).reshape(-1, model.r)
        bad = ~np.isfinite(point_std(np.vstack([self.A.reshape(-1, model.r), self.A_old]), self.B["targets"], 1.0))
        if bad.any():
            raise _undetermined(robot, "the candidates", cq, int(bad.sum()), len(regions["targets"]))
        self.points = {k: model.points(v) for k, v in regions.items()}

    def median_random(self, n: int, seed: int) -> np.ndarray:
        """The candidates of the median (by RMS over the targets) of :data:`RANDOM_DRAWS` random designs."""
        rng = np.random.default_rng(seed)
        draws = [rng.choice(len(self.A), n, replace=False) for _ in range(RANDOM_DRAWS)]
        rms = [self.predict(rows, ("targets",))["targets"].rms for rows in draws]
        return draws[int(np.argsort(rms)[RANDOM_DRAWS // 2])]

    def predict(self, rows: np.ndarray | None, regions=None) -> dict[str, Accuracy]:
        """The accuracy over each region of the poses measured and the candidates ``rows``."""
        design = self.A_old if rows is None else np.vstack([self.A_old, self.A[rows].reshape(-1, self.model.r)])
        n = len(self.old) + (0 if rows is None else len(rows))
        return {k: accuracy(design, n, self.regions[k], self.B[k], self.points[k], self.noise)
                for k in regions or self.regions}


def _plan(robot, model, cq, chosen, old, constraints, predictions, regions, label, criterion, settings) -> Plan:
    """The :class:`Plan` of the chosen candidates, in tour order."""
    q_sel = cq[chosen]
    start = old[-1] if len(old) else constraints.home
    order = doptimal.tour(q_sel, start=start)
    where = "the constraints (where poses may be measured)"
    n_w = len(regions["workspace"] if "workspace" in regions else regions["targets"])
    describe = {"targets": label or f"{n_w} random configurations within the joint limits "
                "(the whole workspace)", "workspace": f"{n_w} random configurations within the joint limits",
                "region": f"{len(regions.get('region', []))} random configurations within {where}"}
    return Plan(
        q=q_sel[order],
        joint_names=tuple(robot.chain_names),
        predictions=predictions,
        regions={k: describe[k] for k in regions},
        n_candidates=len(cq),
        parameters=tuple(model.names),
        motion=doptimal.path_length(q_sel[order]),
        motion_unordered=doptimal.path_length(q_sel),
        pose_points=model.points(q_sel[order]),
        target_q=regions["targets"],
        settings={**settings, "n_measured": len(old), "criterion": criterion, "geometry": model.geometry.source},
    )
