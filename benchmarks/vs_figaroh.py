"""calib against FIGAROH on the same campaigns, in one run (issue 11).

Cases (position data; every fit sees only its training poses):

- ``ur10-camera``: the real UR10 camera campaign shipped with the project (``data/ur10-camera``:
  23 poses, millimetre noise), random splits of 16 training / 7 held-out poses;
- ``tiago``: example-robot-data's TIAGo, torso lift + arm (8 joints), 34 simulated poses;
- ``talos``: example-robot-data's TALOS (``talos_reduced``), torso + left arm (9 joints), 61
  simulated poses — FIGAROH's example campaign sizes. Simulated: random errors (mm / mrad), 0.2 mm
  noise, 500 held-out poses compared with the true robot.

Per solver it prints the fit time (the best of ``--repeat`` runs, default 3, of the solve only:
imports, simulation and file writing excluded;
FIGAROH's time includes reading its CSV and building its parameter list, calib's includes its
identifiability analysis), the number of evaluations (calib: the solver's residual evaluations,
``result.nfev``, Jacobians are analytic; FIGAROH: calls of its cost function, which include the
finite-difference Jacobian columns of scipy's LM), the training residual and the held-out error
(RMS over poses of the 3-D distance [m]), and FIGAROH / calib ratios.

FIGAROH (``pip install figaroh``, the ``bench`` extra) is driven through its documented
``BaseCalibration`` (YAML config + CSV, ``full_params``, unknown base and tool frames, the
world-frame log-map residual of its documentation). When it cannot be installed or driven on a
case, the reason is printed and calib's numbers are still given.

    python benchmarks/vs_figaroh.py                      # every case
    python benchmarks/vs_figaroh.py --case tiago --splits 3
    python benchmarks/vs_figaroh.py --data /path/to/ur10-camera
"""

from __future__ import annotations

import argparse
import contextlib
import io
import logging
import tempfile
import time
import types
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

import calib
from calib.simulate import sample_joints

REPO = Path(__file__).resolve().parents[1]
#: the real UR10 camera campaign (ur10_robot.urdf + calibration.csv)
DATA = REPO / "data" / "ur10-camera"
NOISE = 2e-4  # [m] simulated campaigns
HELD_OUT = 500

try:  # FIGAROH is optional: pip install figaroh (or calib[bench])
    import pandas as pd
    import yaml
    from figaroh.calibration.base_calibration import BaseCalibration
    from figaroh.calibration.calibration_tools import calc_updated_fkm

    FIGAROH_ERROR = None
except Exception as e:  # noqa: BLE001 - any import failure is a reason to print
    FIGAROH_ERROR = f"figaroh not importable ({type(e).__name__}: {e}); pip install figaroh"


@dataclass
class Campaign:
    """Training measurements, and held-out joints with the positions they must reach."""

    name: str
    robot: calib.Robot
    train: calib.Measurements
    q_test: np.ndarray
    p_test: np.ndarray


@dataclass
class Fit:
    seconds: float
    evaluations: int
    residual: float  # training RMS [m]
    held_out: float  # held-out RMS [m]


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


# -- campaigns -------------------------------------------------------------------------------------
def simulated(name: str, robot_name: str, tool: str, n_poses: int, seed: int) -> Campaign:
    robot = calib.load_robot(robot=robot_name, tool=tool)
    meas = calib.simulate(robot, n_poses, errors="random", noise=NOISE, seed=seed)
    truth = calib.KinematicEvaluator(robot)
    truth.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
    q_test = sample_joints(robot, HELD_OUT, np.random.default_rng(seed + 1000))
    p_test = truth.positions(robot.configurations(robot.chain_names, q_test))
    train = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.points)
    return Campaign(f"{name} ({len(robot.chain)} joints, {n_poses} poses)", robot, train, q_test, p_test)


def ur10_splits(data: Path, splits: int, seed: int = 0) -> list[Campaign]:
    robot = calib.load_robot(data / "ur10_robot.urdf", tool="wrist_3_link")
    meas = calib.load_measurements(data / "calibration.csv")
    rng = np.random.default_rng(seed)
    out = []
    for s in range(splits):
        perm = rng.permutation(len(meas))
        tr, te = np.sort(perm[:16]), np.sort(perm[16:])
        train = calib.Measurements(q=meas.q[tr], joint_names=meas.joint_names, position=meas.points[tr])
        q_test = np.asarray(meas.q[te])[:, [list(meas.joint_names).index(n) for n in robot.chain_names]]
        out.append(Campaign(f"ur10-camera split {s} (6 joints, 16 + 7 poses)", robot, train, q_test,
                            np.asarray(meas.points[te])))
    return out


# -- calib -----------------------------------------------------------------------------------------
def fit_calib(c: Campaign, model: str, repeat: int = 1) -> Fit | str:
    """calib's fit (the best time of ``repeat`` runs), or the reason it refused."""
    seconds = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        try:
            result = calib.identify(c.robot, c.train, model=model)
        except calib.CalibError as e:
            return f"refused after {time.perf_counter() - t:.3f} s: {type(e).__name__}: {e}"
        seconds = min(seconds, time.perf_counter() - t)
    with tempfile.TemporaryDirectory() as d:
        calib.save_calibration(Path(d) / "cal", c.robot, result)
        cal = calib.load_calibration(Path(d) / "cal")
    names = list(c.train.joint_names)
    residual = _rms(cal.positions(names, c.train.q), c.train.points)
    held = _rms(cal.positions(c.robot.chain_names, c.q_test), c.p_test)
    return Fit(seconds, int(result.nfev), residual, held)


# -- FIGAROH ---------------------------------------------------------------------------------------
def fit_figaroh(c: Campaign, repeat: int = 1) -> Fit:
    """FIGAROH's full_params calibration of the same training poses (the best time of ``repeat``).

    Raises:
        RuntimeError: FIGAROH is missing or refused the case (the message says why).
    """
    if FIGAROH_ERROR:
        raise RuntimeError(FIGAROH_ERROR)
    robot = c.robot
    model = pin.buildModelFromXML(robot.urdf_xml)
    names = robot.chain_names
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        config = {"tasks": {"calibration": {
            "enabled": True,
            "type": "kinematic_calibration",
            "parameters": {"calibration_level": "full_params", "include_non_geometric": False,
                           "outlier_threshold": 10.0},  # [m]: no outlier removal
            "kinematics": {"base_frame": "universe", "tool_frame": robot.tool, "free_flying_base": False},
            "measurements": {
                "markers": [{"reference_joint": names[-1], "measurable_dof": [True] * 3 + [False] * 3}],
                "poses": {"base_pose": None, "tool_pose": None},
            },
            "data": {"source_file": str(d / "data.csv"), "number_of_samples": len(c.train)},
        }}}
        (d / "config.yaml").write_text(yaml.safe_dump(config))
        P = np.asarray(c.train.points)
        table = pd.DataFrame({"x1": P[:, 0], "y1": P[:, 1], "z1": P[:, 2]})
        for k, n in enumerate(c.train.joint_names):
            table[n] = np.asarray(c.train.q)[:, k]
        table.to_csv(d / "data.csv", index=False)

        counter = {"n": 0}

        class Calibration(BaseCalibration):
            def load_param(self, config_file, setting_type="calibration"):
                super().load_param(config_file, setting_type)
                self.calib_config["known_baseframe"] = False  # the instrument frame is unknown
                self.calib_config["known_tipframe"] = False  # and so is the measured point

            def cost_function(self, var):  # FIGAROH's documented world-frame position residual
                counter["n"] += 1
                PEEe = calc_updated_fkm(self.model, self.data, var, self.q_measured, self.calib_config)
                res = self._compute_logmap_residuals(self.PEE_measured, PEEe, position_frame="world")
                return self.apply_measurement_weighting(res)

        handle = types.SimpleNamespace(model=model, data=model.createData(), q0=pin.neutral(model))
        quiet = io.StringIO()
        logging.getLogger("figaroh").setLevel(logging.ERROR)
        seconds = np.inf
        try:
            with contextlib.redirect_stdout(quiet), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for _ in range(repeat):
                    counter["n"] = 0
                    t = time.perf_counter()
                    cal = Calibration(handle, str(d / "config.yaml"))
                    cal.initialize()
                    lm = cal.solve(enable_logging=False)
                    seconds = min(seconds, time.perf_counter() - t)
        except Exception as e:  # noqa: BLE001 - report FIGAROH's own reason
            raise RuntimeError(f"FIGAROH failed: {type(e).__name__}: {e}") from e

    def predict(q_chain: np.ndarray) -> np.ndarray:
        Q = robot.configurations(names, q_chain)
        cfg = dict(cal.calib_config, NbSample=len(Q))
        return np.asarray(calc_updated_fkm(model, model.createData(), lm.x, Q, cfg)).reshape(3, -1).T

    q_train = np.asarray(c.train.q)[:, [list(c.train.joint_names).index(n) for n in names]]
    return Fit(seconds, counter["n"], _rms(predict(q_train), P), _rms(predict(c.q_test), c.p_test))


# -- report ----------------------------------------------------------------------------------------
def _row(label: str, f: Fit | str) -> str:
    if isinstance(f, str):
        return f"  {label:14s} {f}"
    return (f"  {label:14s} {f.seconds:8.3f} s {f.evaluations:6d} evals   residual {1e3 * f.residual:8.4f} mm"
            f"   held-out {1e3 * f.held_out:8.4f} mm")


def run(campaigns: list[Campaign], repeat: int = 3) -> list[dict]:
    rows = []
    for c in campaigns:
        print(c.name)
        fits: dict[str, Fit | str] = {}
        for model in ("full", "auto"):
            fits[f"calib {model}"] = fit_calib(c, model, repeat)
        try:
            fits["figaroh"] = fit_figaroh(c, repeat)
        except RuntimeError as e:
            fits["figaroh"] = f"not run: {e}"
        for label, f in fits.items():
            print(_row(label, f))
        fg, full = fits["figaroh"], fits["calib full"]
        if isinstance(fg, Fit) and isinstance(full, Fit):
            print(f"  ratios FIGAROH / calib full: time {fg.seconds / full.seconds:.2f}, evaluations "
                  f"{fg.evaluations / max(full.evaluations, 1):.1f}, held-out {fg.held_out / full.held_out:.2f}")
        rows.append({"case": c.name, **fits})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", choices=["all", "ur10-camera", "tiago", "talos"], default="all")
    ap.add_argument("--splits", type=int, default=5, help="random splits of the real UR10 data")
    ap.add_argument("--data", type=Path, default=DATA, help="folder of the UR10 camera campaign")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3, help="runs per fit; the best time is printed (default 3)")
    args = ap.parse_args(argv)
    if FIGAROH_ERROR:
        print(f"FIGAROH: {FIGAROH_ERROR}")
    campaigns: list[Campaign] = []
    if args.case in ("all", "ur10-camera"):
        if (args.data / "calibration.csv").is_file():
            campaigns += ur10_splits(args.data, args.splits, args.seed)
        else:
            print(f"ur10-camera: skipped, {args.data / 'calibration.csv'} not found (pass --data)")
    if args.case in ("all", "tiago"):
        campaigns.append(simulated("tiago", "tiago", "arm_7_link", 34, args.seed + 1))
    if args.case in ("all", "talos"):
        campaigns.append(simulated("talos", "talos_reduced", "arm_left_7_link", 61, args.seed + 2))
    run(campaigns, max(args.repeat, 1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
