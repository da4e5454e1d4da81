"""calib against FIGAROH, FIGAROH run as its own examples run it (issue 11; fair and labelled: issue 17).

Two groups, reported apart.

FIGAROH's own example data (real measurements, copied into ``data/`` with their provenance):

- ``ur10-camera``: ``data/ur10-camera/calibration.csv``, FIGAROH's UR10 camera example (23 poses of a
  checkerboard seen by a camera, 6-D pose; sha256 31d5a3d5... as in FIGAROH's own protocol file).
  FIGAROH as in figaroh-examples ``examples/ur10`` (``ur10_unified_config.yaml``,
  ``UR10Calibration``): ``full_params``, every pose component measured, the body-frame SE(3) log
  residual weighted 1 (position, m) and 0.5 (orientation, rad), ``solve()``'s defaults (MINPACK LM,
  finite differences, outlier threshold 0.02 m). Held out as FIGAROH's own UR10 protocol
  (``hand_eye_protocol.yaml``): 5 folds of ``numpy.random.default_rng(0).permutation(23)``, each fit
  on 4/5 of the poses and scored on the other 1/5 with the training frames carried over.
- ``tiago-mocap``: ``data/tiago-mocap``, FIGAROH's TIAGo motion-capture example: fit on the session
  of 2021-11-30 15:44 (37 postures), scored on the three other sessions of FIGAROH's frozen protocol
  (2021-11-26: 62, 2021-11-30 14:03: 63 and 15:04: 59 postures), all in the same base frame; marker 1
  (``x1, y1, z1``) as FIGAROH uses it. FIGAROH as in ``examples/tiago``
  (``tiago_unified_config.yaml``, ``TiagoCalibration``): ``full_params`` (the
  config's level; ``joint_offset``, its documentation's reference, on an extra row), the body-frame
  log residual unweighted, outlier threshold 0.05 m. Robot: example-robot-data's
  ``tiago_no_hand.urdf`` with the two joint origins where it differs from the
  ``tiago_48_schunk.urdf`` of FIGAROH's example (``arm_2_joint`` y 0.0195 m, ``arm_3_joint`` z
  -0.0015 m; that URDF's licence does not allow copying it); with them FIGAROH reproduces its
  published numbers (``full_params`` 31 parameters, 1.64 mm training, 3.07 / 2.83 / 2.44 mm on the
  three sessions; ``joint_offset`` 2.88 and 4.23 / 4.09 / 3.83 mm).

Simulated campaigns on example-robot-data models (not FIGAROH's data; position data, FIGAROH with
the residual of its position-data examples): ``tiago-sim`` (``tiago_no_hand``, torso + arm, 34
poses) and ``talos-sim`` (``talos_reduced``, torso + left arm, 61 poses); random mm/mrad errors,
0.2 mm noise, 500 held-out poses compared with the true robot. ``tiago-sim-full`` (not in ``all``):
the TIAGo campaign on the whole 48-joint ``tiago.urdf``, which earlier versions of this benchmark
gave FIGAROH.

Both tools read the same training CSV and are scored the same way: training and held-out error are
the RMS over poses of the 3-D distance between the predicted and the measured point [m] (and, for
pose data, the RMS of the geodesic angle between predicted and measured rotation [rad]).

Times:

- ``fit`` (in-process, per fit, best of ``--repeat``): from the training CSV on disk to the fitted
  model; imports done and the robot model built beforehand. calib: ``calib.load_measurements`` and
  ``calib.identify(robot, meas, model=...)`` (identifiability analysis, gauge, uncertainty and, for
  ``auto``, the cross-validated model choice included). FIGAROH: the calibration object from its
  YAML config, ``initialize()`` (reads the CSV, its structural parameter selection, the drop of
  parameters the frames absorb) and ``solve(enable_logging=False)`` as its held-out scripts call it
  (fit, evaluation, standard deviations, quality report, printed to a buffer).
- ``whole run`` (one process each, median of ``--runs``, interleaved; FIGAROH's own data only), on
  the whole training file: ``calib identify --urdf ... --data ... --out ...`` (writes its output
  folder) against a script that does what FIGAROH's example does to calibrate: imports, the model
  from the URDF (without meshes: the example loads them too), config, ``initialize()``, ``solve()``
  with its defaults (logging and quality report on; output discarded for both).

Evaluations: calib's ``result.nfev`` (every kinematics pass; Jacobians analytic); FIGAROH's calls
of its cost function (scipy's finite-difference columns included).

    python benchmarks/vs_figaroh.py                          # every case
    python benchmarks/vs_figaroh.py --case examples --runs 5 # FIGAROH's own data, with whole runs
    python benchmarks/vs_figaroh.py --case simulated --repeat 5
    python benchmarks/vs_figaroh.py --case tiago-sim-full --cost-calls   # the 48-joint tiago.urdf
    python benchmarks/vs_figaroh.py --case tiago-mocap --models full,auto,offsets,base-tool
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import logging
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import types
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

import calib
from calib.model.sampling import sample_joints
from calib.robot import known_robots

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenarios import TIAGO_HELD_OUT, TIAGO_JOINTS, TIAGO_TRAIN, tiago_urdf  # noqa: E402  (the shared TIAGo data)

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "data"  # holds ur10-camera/ and tiago-mocap/
UR10_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
               "wrist_3_joint"]
NOISE = 2e-4  # [m] simulated campaigns
HELD_OUT = 500  # simulated held-out poses

try:  # FIGAROH is optional: pip install figaroh (or calib[bench])
    import yaml
    from figaroh.calibration.base_calibration import BaseCalibration
    from figaroh.calibration.calibration_tools import calc_updated_fkm

    FIGAROH_ERROR = None
except Exception as e:  # noqa: BLE001 - any import failure is a reason to print
    FIGAROH_ERROR = f"figaroh not importable ({type(e).__name__}: {e}); pip install figaroh"


# -- cases -----------------------------------------------------------------------------------------
@dataclass
class Poses:
    """Joint values and what was measured there: the point [m] and, for pose data, the rotation;
    ``group`` labels the session of each pose when several are pooled."""

    joint_names: list[str]
    q: np.ndarray
    p: np.ndarray
    R: np.ndarray | None = None
    group: np.ndarray | None = None


@dataclass
class Fold:
    label: str
    train_csv: Path  # what both tools read
    train: Poses
    held_out: Poses


@dataclass
class Case:
    name: str
    title: str
    group: str  # "example" (FIGAROH's own data) or "simulated"
    urdf: Path  # the URDF both tools load
    tool: str  # FIGAROH's tool frame, calib's tool link
    marker_joint: str  # FIGAROH's reference joint of the marker
    pose: bool  # 6-D pose data (else the position of a point)
    outlier: float  # FIGAROH's outlier threshold [m], as in its example's config
    levels: tuple[str, ...]  # FIGAROH calibration levels to run, the config's first
    folds: list[Fold]
    whole_csv: Path | None = None  # the whole training file, for the whole-run times
    robot: calib.Robot = field(init=False)

    def __post_init__(self):
        self.robot = calib.load_robot(self.urdf, tool=self.tool)


def _write_rows(path: Path, header: list[str], rows: list[list[str]]) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
    return path


def _read(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def _poses(header: list[str], rows: list[list[str]], joints: list[str], pose: bool) -> Poses:
    col = {n: i for i, n in enumerate(header)}
    a = np.array([[float(r[col[n]]) for n in [*joints, "x1", "y1", "z1"]] for r in rows])
    R = None
    if pose:
        rpy = np.array([[float(r[col[n]]) for n in ("phix1", "phiy1", "phiz1")] for r in rows])
        R = np.array([pin.rpy.rpyToMatrix(v) for v in rpy])
    return Poses(joints, a[:, : len(joints)], a[:, len(joints):], R)


def ur10_case(data: Path, tmp: Path, kind: str = "pose", k: int = 5, seed: int = 0) -> Case:
    """FIGAROH's UR10 camera example, in the folds of FIGAROH's own protocol for these data."""
    header, rows = _read(data / "calibration.csv")
    pose = kind == "pose"
    if not pose:  # the position of the measured frame only
        keep = [i for i, n in enumerate(header) if not n.startswith("phi")]
        header, rows = [header[i] for i in keep], [[r[i] for i in keep] for r in rows]
    parts = np.array_split(np.random.default_rng(seed).permutation(len(rows)), k)
    folds = []
    for i, held in enumerate(parts):
        train = sorted(int(j) for m, p in enumerate(parts) if m != i for j in p)
        held = sorted(int(j) for j in held)
        path = _write_rows(tmp / f"ur10_{kind}_fold{i}.csv", header, [rows[j] for j in train])
        folds.append(Fold(f"fold {i}", path, _poses(header, [rows[j] for j in train], UR10_JOINTS, pose),
                          _poses(header, [rows[j] for j in held], UR10_JOINTS, pose)))
    whole = _write_rows(tmp / f"ur10_{kind}.csv", header, rows)
    title = (f"UR10 camera (FIGAROH's example data): {len(rows)} poses, {'6-D pose' if pose else 'position only'}, "
             f"{k} folds of FIGAROH's protocol")
    return Case("ur10-camera", title, "example", data / "ur10_robot.urdf", "wrist_3_link", "wrist_3_joint", pose,
                0.02, ("full_params",), folds, whole)


def tiago_case(data: Path, tmp: Path) -> Case:
    """FIGAROH's TIAGo mocap example: one session fitted, its three other sessions held out."""
    cols = ["x1", "y1", "z1", *TIAGO_JOINTS]  # marker 1 and the joints, values as in the files

    def read(name: str) -> list[list[str]]:
        header, rows = _read(data / name)
        idx = [header.index(c) for c in cols]
        return [[r[i] for i in idx] for r in rows]

    train = read(TIAGO_TRAIN)
    held = {label: read(name) for label, name in TIAGO_HELD_OUT.items()}
    pooled = _poses(cols, [r for rows in held.values() for r in rows], TIAGO_JOINTS, False)
    pooled.group = np.array([label for label, rows in held.items() for _ in rows])
    path = _write_rows(tmp / "tiago_train.csv", cols, train)
    fold = Fold("2021-11-30 15:44 -> three other sessions", path, _poses(cols, train, TIAGO_JOINTS, False), pooled)
    sizes = ", ".join(f"{k}: {len(v)}" for k, v in held.items())
    title = (f"TIAGo motion capture (FIGAROH's example data): {len(train)} postures of 2021-11-30 15:44 fitted, "
             f"{len(pooled.q)} of three other sessions held out ({sizes}), marker 1")
    return Case("tiago-mocap", title, "example", tiago_urdf(tmp), "wrist_ft_tool_link", "arm_7_joint", False,
                0.05, ("full_params", "joint_offset"), [fold], path)


def simulated_case(name: str, robot_name: str, tool: str, n_poses: int, seed: int, tmp: Path) -> Case:
    """A simulated campaign on an example-robot-data model, held out against the true robot."""
    robot = calib.load_robot(robot=robot_name, tool=tool)
    meas = calib.simulate(robot, n_poses, errors="random", noise=NOISE, seed=seed)
    truth = calib.KinematicEvaluator(robot)
    truth.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
    q_test = sample_joints(robot, HELD_OUT, np.random.default_rng(seed + 1000))
    p_test = truth.positions(robot.configurations(robot.chain_names, q_test))
    names = list(meas.joint_names)
    P = np.asarray(meas.points)
    rows = [[repr(float(v)) for v in (*P[i], *np.asarray(meas.q)[i])] for i in range(len(P))]
    path = _write_rows(tmp / f"{name}.csv", ["x1", "y1", "z1", *names], rows)
    fold = Fold("simulated", path, Poses(names, np.asarray(meas.q), P),
                Poses(list(robot.chain_names), q_test, p_test))
    title = (f"{name}: simulated on example-robot-data's {robot_name} ({len(robot.chain)} joints, {n_poses} poses), "
             f"{HELD_OUT} held-out poses against the true robot")
    return Case(name, title, "simulated", known_robots()[robot_name], tool, robot.chain_names[-1], False, 10.0,
                ("full_params",), [fold])


# -- scoring ---------------------------------------------------------------------------------------
@dataclass
class Fit:
    seconds: float  # best of the repeats
    evaluations: int
    train: float  # training position RMS [m]
    held_out: np.ndarray  # per held-out pose: position error [m]
    held_out_rot: np.ndarray | None  # per held-out pose: rotation error [rad] (pose data)
    parameters: int
    note: str = ""


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(v))))


def _angles(R_pred: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    return np.array([np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(R_meas, R_pred, strict=True)])


def _errors(predict, poses: Poses) -> tuple[np.ndarray, np.ndarray | None]:
    """Per pose: position error [m] and, for pose data, rotation error [rad] of ``predict``."""
    p, R = predict(poses)
    e = np.linalg.norm(p - poses.p, axis=1)
    return e, (None if poses.R is None or R is None else _angles(R, poses.R))


# -- calib -----------------------------------------------------------------------------------------
def calib_fit(case: Case, fold: Fold, model: str) -> tuple[float, object]:
    """One timed calib fit from the training CSV; (seconds, result) or (seconds, refusal text)."""
    t = time.perf_counter()
    try:
        meas = calib.load_measurements(fold.train_csv, robot=case.robot)  # as `calib identify` reads it
        result = calib.identify(case.robot, meas, model=model)
    except calib.CalibError as e:
        return time.perf_counter() - t, f"refused: {type(e).__name__}: {e}"
    return time.perf_counter() - t, result


def calib_score(case: Case, fold: Fold, result, seconds: float) -> Fit:
    with tempfile.TemporaryDirectory() as d:  # the calibration as its folder gives it back (nominal.urdf read there)
        calib.save_calibration(Path(d) / "cal", case.robot, result)
        cal = calib.load_calibration(Path(d) / "cal")

        def predict(poses: Poses):
            p, R = cal.measure(poses.joint_names, poses.q)
            return p[:, 0], R

        train, _ = _errors(predict, fold.train)
        held, rot = _errors(predict, fold.held_out)
    chosen = f"{result.model}" + (f", prior {result.prior:g}" if result.model == "full" and result.prior else "")
    chosen += "".join(f" + {t}" for t in (result.model_selection or {}).get("terms", []))
    n = sum(1 for p in result.parameters if p.identifiable and p.free)  # what the chosen model solved for
    return Fit(seconds, int(result.nfev), _rms(train), held, rot, n, chosen)


# -- FIGAROH ---------------------------------------------------------------------------------------
_CLASSES: dict[str, type] = {}


def _figaroh_class(pose: bool) -> type:
    """BaseCalibration with the cost function of FIGAROH's examples: ``UR10Calibration``'s for pose
    data (body-frame log residual, weights 1 and 0.5), ``TiagoCalibration``'s for a point (the same,
    unweighted); the calls are counted in ``calls``."""
    key = "pose" if pose else "point"
    if key not in _CLASSES:

        class Example(BaseCalibration):
            calls = 0

            def cost_function(self, var):
                type(self).calls += 1
                PEEe = calc_updated_fkm(self.model, self.data, var, self.q_measured, self.calib_config)
                res = self._compute_logmap_residuals(self.PEE_measured, PEEe)
                return self.apply_measurement_weighting(res, pos_weight=1.0, orient_weight=0.5) if pose else res

        _CLASSES[key] = Example
    return _CLASSES[key]


def figaroh_config(case: Case, csv_path: Path, level: str, out: Path) -> Path:
    """FIGAROH's unified YAML config of the case's example (the fields its calibration reads)."""
    config = {"tasks": {"calibration": {
        "enabled": True,
        "type": "kinematic_calibration",
        "parameters": {"calibration_level": level, "include_non_geometric": False,
                       "outlier_threshold": case.outlier},
        "kinematics": {"base_frame": "universe", "tool_frame": case.tool},
        "measurements": {
            "markers": [{"name": "marker", "reference_joint": case.marker_joint,
                         "measurable_dof": [True] * 3 + [case.pose] * 3}],
            "poses": {"base_pose": [0.0] * 6, "tool_pose": [0.0] * 6},  # 1.0.2 starts from a closed form
        },
        "data": {"source_file": str(csv_path), "number_of_samples": 0},
    }}}
    out.write_text(yaml.safe_dump(config))
    return out


def figaroh_fit(case: Case, fold: Fold, level: str, config: Path, model: pin.Model) -> tuple[float, object]:
    """One timed FIGAROH calibration as its examples run it; (seconds, calibration object).

    Raises:
        RuntimeError: FIGAROH is missing or failed (the message says why).
    """
    if FIGAROH_ERROR:
        raise RuntimeError(FIGAROH_ERROR)
    cls = _figaroh_class(case.pose)
    handle = types.SimpleNamespace(model=model, data=model.createData(), q0=pin.neutral(model))
    pin.seed(0)  # its structural parameter selection draws random configurations
    np.random.seed(0)  # noqa: NPY002 - FIGAROH draws from the legacy global generator
    cls.calls = 0
    logging.getLogger("figaroh").setLevel(logging.ERROR)
    try:
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = time.perf_counter()
            cal = cls(handle, str(config))
            cal.calib_config["known_baseframe"] = False  # as its examples set them
            cal.calib_config["known_tipframe"] = False
            cal.initialize()
            cal.solve(enable_logging=False)
            seconds = time.perf_counter() - t
    except Exception as e:  # noqa: BLE001 - report FIGAROH's own reason
        raise RuntimeError(f"FIGAROH failed: {type(e).__name__}: {e}") from e
    cal.calls = cls.calls
    return seconds, cal


def figaroh_score(case: Case, fold: Fold, cal, model: pin.Model, seconds: float) -> Fit:
    def predict(poses: Poses):
        Q = np.tile(pin.neutral(model), (len(poses.q), 1))
        for k, n in enumerate(poses.joint_names):
            if model.existJointName(n):
                Q[:, model.joints[model.getJointId(n)].idx_q] = poses.q[:, k]
        cfg = dict(cal.calib_config, NbSample=len(Q))
        out = np.asarray(calc_updated_fkm(model, model.createData(), cal.LM_result.x, Q, cfg))
        out = out.reshape(cfg["calibration_index"], -1).T
        R = np.array([pin.rpy.rpyToMatrix(v) for v in out[:, 3:6]]) if case.pose else None
        return out[:, :3], R

    train, _ = _errors(predict, fold.train)
    held, rot = _errors(predict, fold.held_out)
    return Fit(seconds, int(cal.calls), _rms(train), held, rot, len(cal.LM_result.x), str(cal.STATUS).lower())


# -- in-process: every solver on every fold, interleaved --------------------------------------------
def run_case(case: Case, repeat: int, tmp: Path, models: tuple[str, ...] = ("full", "auto")
             ) -> dict[str, list[Fit | str]]:
    """Per solver label, one Fit (or the reason it has none) per fold; calib with each of ``models``."""
    labels = [f"calib {m}" for m in models] + [f"FIGAROH {lv}" for lv in case.levels]
    out: dict[str, list[Fit | str]] = {k: [] for k in labels}
    model = pin.buildModelFromUrdf(str(case.urdf))
    for i, fold in enumerate(case.folds):
        best: dict[str, float] = {k: np.inf for k in labels}
        last: dict[str, object] = {}
        configs = {}
        if not FIGAROH_ERROR:
            configs = {lv: figaroh_config(case, fold.train_csv, lv, tmp / f"{case.name}_{i}_{lv}.yaml")
                       for lv in case.levels}
        for _ in range(repeat):
            for label in labels:
                if label.startswith("calib"):
                    s, r = calib_fit(case, fold, label.split()[1])
                elif FIGAROH_ERROR:
                    s, r = np.inf, f"not run: {FIGAROH_ERROR}"
                else:
                    try:
                        s, r = figaroh_fit(case, fold, label.split()[1], configs[label.split()[1]], model)
                    except RuntimeError as e:
                        s, r = np.inf, f"not run: {e}"
                best[label] = min(best[label], s)
                last[label] = r
        for label in labels:
            r = last[label]
            if isinstance(r, str):
                out[label].append(r)
            elif label.startswith("calib"):
                out[label].append(calib_score(case, fold, r, best[label]))
            else:
                out[label].append(figaroh_score(case, fold, r, model, best[label]))
    return out


def cost_calls(case: Case, tmp: Path, rounds: int = 20, calls: int = 30) -> dict[str, float]:
    """Seconds per call of FIGAROH's cost function at its ``full_params`` solution (median of
    ``rounds`` interleaved rounds of ``calls`` calls): the residual of its examples and the one
    earlier versions of this benchmark timed (world-frame position, ``apply_measurement_weighting``
    with its default weights). The cost is what FIGAROH pays for every evaluation, finite-difference
    columns included, so it shows what the model's size costs it.
    """
    fold = case.folds[0]
    model = pin.buildModelFromUrdf(str(case.urdf))
    config = figaroh_config(case, fold.train_csv, "full_params", tmp / f"{case.name}_cost.yaml")
    _, cal = figaroh_fit(case, fold, "full_params", config, model)
    x = cal.LM_result.x

    def examples(var):
        return type(cal).cost_function(cal, var)

    def earlier(var):
        PEEe = calc_updated_fkm(cal.model, cal.data, var, cal.q_measured, cal.calib_config)
        res = cal._compute_logmap_residuals(cal.PEE_measured, PEEe, position_frame="world")
        return cal.apply_measurement_weighting(res)

    times: dict[str, list[float]] = {"examples": [], "earlier": []}
    for _ in range(rounds):
        for name, f in (("examples", examples), ("earlier", earlier)):
            t = time.perf_counter()
            for _ in range(calls):
                f(x)
            times[name].append((time.perf_counter() - t) / calls)
    out = {k: statistics.median(v) for k, v in times.items()}
    n = len(fold.train.q)
    per_pose = 1e6 * out["examples"] / n
    print(f"  FIGAROH cost call ({model.njoints - 1} joints, {model.nframes} frames, {n} poses): "
          f"its examples' residual {1e3 * out['examples']:.2f} ms ({per_pose:.0f} us a pose), "
          f"the earlier benchmark's {1e3 * out['earlier']:.2f} ms ({out['earlier'] / out['examples']:.2f}x)")
    return out


# -- whole runs --------------------------------------------------------------------------------------
FIGAROH_SCRIPT = '''\
import sys, types
import pinocchio as pin
from figaroh.calibration.base_calibration import BaseCalibration
from figaroh.calibration.calibration_tools import calc_updated_fkm

POSE = {pose}


class Example(BaseCalibration):  # the cost function of its examples (UR10 for pose data, TIAGo else)
    def cost_function(self, var):
        PEEe = calc_updated_fkm(self.model, self.data, var, self.q_measured, self.calib_config)
        res = self._compute_logmap_residuals(self.PEE_measured, PEEe)
        return self.apply_measurement_weighting(res, pos_weight=1.0, orient_weight=0.5) if POSE else res


model = pin.buildModelFromUrdf(sys.argv[1])  # the example loads its meshes too
robot = types.SimpleNamespace(model=model, data=model.createData(), q0=pin.neutral(model))
calibration = Example(robot, sys.argv[2])
calibration.calib_config["known_baseframe"] = False
calibration.calib_config["known_tipframe"] = False
calibration.initialize()
calibration.solve()
'''


def _calib_command() -> list[str]:
    script = shutil.which("calib", path=str(Path(sys.executable).parent))
    return [script] if script else [sys.executable, "-c", "import sys; from calib.cli import main; sys.exit(main())"]


def _timed(cmd: list[str]) -> float:
    t = time.perf_counter()
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seconds = time.perf_counter() - t
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:3])} ... failed ({done.returncode}): {done.stderr.strip()[-300:]}")
    return seconds


def whole_runs(case: Case, runs: int, tmp: Path) -> dict[str, list[float] | str]:
    """Whole-process wall times on the whole training file, the tools interleaved run by run."""
    cmds: dict[str, list[str]] = {}
    for model in ("full", "auto"):
        cmds[f"calib {model}"] = [*_calib_command(), "identify", "--urdf", str(case.urdf), "--tool", case.tool,
                                  "--data", str(case.whole_csv), "--out", str(tmp / f"out_{case.name}_{model}"),
                                  "--force", "--model", model]
    if not FIGAROH_ERROR:
        script = tmp / f"figaroh_{'pose' if case.pose else 'point'}.py"
        script.write_text(FIGAROH_SCRIPT.format(pose=case.pose))
        for lv in case.levels:
            config = figaroh_config(case, case.whole_csv, lv, tmp / f"{case.name}_whole_{lv}.yaml")
            cmds[f"FIGAROH {lv}"] = [sys.executable, str(script), str(case.urdf), str(config)]
    times: dict[str, list[float] | str] = {k: [] for k in cmds}
    for _ in range(runs):
        for label, cmd in cmds.items():
            if isinstance(times[label], list):
                try:
                    times[label].append(_timed(cmd))
                except RuntimeError as e:
                    times[label] = str(e)
    if FIGAROH_ERROR:
        times.update({f"FIGAROH {lv}": f"not run: {FIGAROH_ERROR}" for lv in case.levels})
    return times


# -- report ----------------------------------------------------------------------------------------
def _load() -> str:
    try:
        return "load average " + " / ".join(f"{v:.2f}" for v in __import__("os").getloadavg())
    except OSError:
        return "load average unknown"


def summarise(case: Case, fits: dict[str, list[Fit | str]], whole: dict | None) -> list[dict]:
    """Print one line per solver (pooled over the folds) and return them as rows."""
    print(f"\n{case.title}")
    print(f"  {'':18s} {'fit, in-process':>16s} {'evals':>6s} {'params':>6s} {'train':>9s} {'held-out':>9s}"
          + ("   held-out rot" if case.pose else "") + ("   whole run (median, min)" if whole else ""))
    rows = []
    for label, per_fold in fits.items():
        bad = [f for f in per_fold if isinstance(f, str)]
        line = f"  {label:18s} "
        row: dict = {"case": case.name, "solver": label}
        if bad:
            line += bad[0]
        else:
            sec = float(np.mean([f.seconds for f in per_fold]))
            held = np.concatenate([f.held_out for f in per_fold])
            row.update(seconds=sec, evaluations=float(np.mean([f.evaluations for f in per_fold])),
                       train=float(np.mean([f.train for f in per_fold])), held_out=_rms(held),
                       notes=sorted({f.note for f in per_fold}))
            n = sorted({f.parameters for f in per_fold})
            row["parameters"] = str(n[0]) if len(n) == 1 else f"{n[0]}-{n[-1]}"
            line += (f"{sec:14.3f} s {row['evaluations']:6.0f} {row['parameters']:>6s} {1e3 * row['train']:6.2f} mm "
                     f"{1e3 * row['held_out']:6.2f} mm")
            if case.pose:
                row["held_out_rot"] = _rms(np.concatenate([f.held_out_rot for f in per_fold]))
                line += f"   {1e3 * row['held_out_rot']:8.2f} mrad"
        if whole:
            w = whole.get(label)
            if isinstance(w, list) and w:
                row["whole_median"], row["whole_min"] = statistics.median(w), min(w)
                line += f"   {row['whole_median']:8.2f} s, {row['whole_min']:.2f} s"
            elif isinstance(w, str):
                line += f"   {w}"
        print(line + (f"   ({', '.join(row['notes'])})" if row.get("notes") and label.startswith("calib") else ""))
        group = case.folds[0].held_out.group
        if not bad and group is not None and len(case.folds) == 1:
            row["by_session"] = {g: _rms(held[group == g]) for g in dict.fromkeys(group)}
            print("  " + " " * 19 + "held-out by session: "
                  + ", ".join(f"{g} {1e3 * v:.2f}" for g, v in row["by_session"].items()) + " mm")
        rows.append(row)
    by = {r["solver"]: r for r in rows}
    fg = by.get(f"FIGAROH {case.levels[0]}", {})
    for model in ("full", "auto"):
        c = by.get(f"calib {model}", {})
        if "seconds" in fg and "seconds" in c:
            text = (f"  FIGAROH {case.levels[0]} / calib {model}: fit {fg['seconds'] / c['seconds']:.1f}x, "
                    f"held-out {fg['held_out'] / c['held_out']:.2f}")
            if "whole_median" in fg and "whole_median" in c:
                text += f", whole run {fg['whole_median'] / c['whole_median']:.1f}x"
            print(text)
    return rows


def per_fold(case: Case, fits: dict[str, list[Fit | str]]) -> None:
    """Print every fold's held-out RMS [mm] per solver."""
    print("  per fold, held-out position RMS [mm]: " + "; ".join(
        f"{label} " + " ".join("-" if isinstance(f, str) else f"{1e3 * _rms(f.held_out):.2f}" for f in folds)
        for label, folds in fits.items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="all",
                    choices=["all", "examples", "simulated", "ur10-camera", "tiago-mocap", "tiago-sim", "talos-sim",
                             "tiago-sim-full"])
    ap.add_argument("--data", type=Path, default=DATA, help="folder holding ur10-camera/ and tiago-mocap/")
    ap.add_argument("--ur10-kind", choices=["pose", "position"], default="pose",
                    help="UR10 data as FIGAROH's example fits them (pose, default) or their position only")
    ap.add_argument("--repeat", type=int, default=3, help="fits per solver and fold; the best time is kept")
    ap.add_argument("--runs", type=int, default=0, help="whole-process runs per solver (FIGAROH's own data)")
    ap.add_argument("--models", default="full,auto",
                    help="calib models, comma-separated (full, auto, offsets, base-tool; default full,auto)")
    ap.add_argument("--folds", action="store_true", help="also print every fold's held-out error")
    ap.add_argument("--cost-calls", action="store_true",
                    help="also time FIGAROH's cost function per call (its examples' residual, the earlier one)")
    ap.add_argument("--seed", type=int, default=0, help="simulated campaigns")
    args = ap.parse_args(argv)
    want = {"all": ["ur10-camera", "tiago-mocap", "tiago-sim", "talos-sim"],
            "examples": ["ur10-camera", "tiago-mocap"], "simulated": ["tiago-sim", "talos-sim"]}.get(
        args.case, [args.case])
    models = tuple(m.strip() for m in args.models.split(",") if m.strip())
    if not set(models) <= {"full", "auto", "offsets", "base-tool"}:
        ap.error(f"--models: unknown model in {args.models!r}")
    print(f"FIGAROH: {FIGAROH_ERROR or 'installed'}; {_load()}")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        cases: list[Case] = []
        for name, folder, make in (("ur10-camera", "ur10-camera", lambda p: ur10_case(p, tmp, args.ur10_kind)),
                                   ("tiago-mocap", "tiago-mocap", lambda p: tiago_case(p, tmp))):
            if name in want:
                marker = "calibration.csv" if name == "ur10-camera" else TIAGO_TRAIN  # the others are checked on read
                if (args.data / folder / marker).is_file():
                    cases.append(make(args.data / folder))
                else:
                    print(f"{name}: skipped, {args.data / folder / marker} not found (pass --data)")
        if "tiago-sim" in want:
            cases.append(simulated_case("tiago-sim", "tiago_no_hand", "wrist_ft_tool_link", 34, args.seed + 1, tmp))
        if "tiago-sim-full" in want:  # the whole 48-joint tiago.urdf, as earlier versions of this benchmark
            cases.append(simulated_case("tiago-sim-full", "tiago", "wrist_ft_tool_link", 34, args.seed + 1, tmp))
        if "talos-sim" in want:
            cases.append(simulated_case("talos-sim", "talos_reduced", "arm_left_7_link", 61, args.seed + 2, tmp))
        for group, heading in (("example", "FIGAROH's own example data"),
                               ("simulated", "Simulated campaigns on example-robot-data models")):
            todo = [c for c in cases if c.group == group]
            if todo:
                print(f"\n== {heading} ==")
            for case in todo:
                fits = run_case(case, max(args.repeat, 1), tmp, models)
                whole = whole_runs(case, args.runs, tmp) if args.runs > 0 and case.whole_csv else None
                summarise(case, fits, whole)
                if args.folds and len(case.folds) > 1:
                    per_fold(case, fits)
                if args.cost_calls and not FIGAROH_ERROR:
                    cost_calls(case, tmp)
                print(f"  ({_load()})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
