"""Real UR10 data (camera + checkerboard, 23 samples): held-out accuracy of the candidate models.

Random 70/30 splits of data/ur10-camera/calibration.csv: fit on 70 %, RMS on the other
30 % of the position error (and, with ``--kind pose``, the orientation error) for

- nominal: the nominal model, tool point at the tool link origin, after closed-form (Kabsch)
  registration of the instrument on the training poses (the camera frame's offset on the flange
  is unknown to the nominal model, hence its large error);
- base-tool: the nominal joints, instrument frame and tool fitted;
- full (unregularised), and the automatic choice (the default model choice on the training part
  only: no peeking at the held-out 30 %).

Every fit is the whole pipeline of ``calib identify`` on the training poses alone (registration,
gauge, model choice): ``calib.build_problem(robot, train).solve(model=...)``; refusals are counted.

    python benchmarks/realdata.py [--splits N] [--kind position|pose]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import calib
from calib.identification.pipeline import build_problem
from calib.model.registration import kabsch
from calib.model.so3 import rotation_errors

DATA = Path(__file__).resolve().parents[1] / "data" / "ur10-camera"


def load(kind: str) -> tuple[calib.Robot, calib.Measurements]:
    robot = calib.load_robot(DATA / "ur10_robot.urdf", tool="wrist_3_link")
    meas = calib.load_measurements(DATA / "calibration.csv")
    if kind == "position":
        meas = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.points)
    return robot, meas


def split_errors(robot, meas, train, test, folds: int | None = None) -> dict[str, tuple]:
    """Held-out (position RMS [m], rotation RMS [rad] or None) per method for one split: every fit
    uses only the ``train`` poses; a refused fit scores (nan, nan)."""
    tr, te = meas.subset(train), meas.subset(test)
    out = {}
    problem = build_problem(robot, tr, folds=folds)
    ev = problem.evaluator
    ev.set_parameters(problem.x0, pin.SE3.Identity())
    Q_te = robot.configurations(te.joint_names, te.q)
    p_nom = ev.positions(problem.Q)
    T = kabsch(p_nom, problem.targets)
    d = ev.positions(Q_te) @ T.rotation.T + T.translation - te.points
    out["nominal"] = (float(np.sqrt(np.mean(np.sum(d**2, axis=1)))), None)
    for model in ("base-tool", "full", "auto"):
        try:
            res = problem.solve(model=model)
        except calib.CalibError:
            out[model] = (np.nan, None, "refused")
            continue
        p, R = calib.Calibration.of(robot, res).measure(te.joint_names, te.q)
        pos = np.linalg.norm(p[:, 0] - te.points, axis=1)
        rot = None if R is None else np.linalg.norm(rotation_errors(R, te.pose[:, :3, :3]), axis=1)
        name = res.model + (f" {res.prior:g}" if res.model == "full" else "")
        out[model] = (float(np.sqrt(np.mean(pos**2))), None if rot is None else float(np.sqrt(np.mean(rot**2))), name)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--splits", type=int, default=20)
    ap.add_argument("--kind", choices=["position", "pose"], default="position")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    robot, meas = load(args.kind)
    n = len(meas)
    rng = np.random.default_rng(args.seed)
    rows = {m: [] for m in ("nominal", "base-tool", "full", "auto")}
    chosen = []
    t0 = time.time()
    for _ in range(args.splits):
        perm = rng.permutation(n)
        k = int(round(0.7 * n))
        e = split_errors(robot, meas, np.sort(perm[:k]), np.sort(perm[k:]))
        for m in rows:
            rows[m].append(e[m][:2])
        chosen.append(e["auto"][2])
    print(f"UR10 camera data, {n} samples, {args.kind} data, {args.splits} random 70/30 splits "
          f"({time.time() - t0:.1f} s)")
    print(f"{'method':12s} {'held-out position RMS [mm]':>28s} {'orientation RMS [mrad]':>24s}")
    label = {"nominal": "nominal after registration", "base-tool": "instrument + tool frames only",
             "full": "full, unregularised", "auto": "automatic choice"}
    for m, v in rows.items():
        pos = np.array([a for a, _ in v])
        refused = int(np.isnan(pos).sum())
        pos = pos[~np.isnan(pos)]
        rot = [b for _, b in v]
        rot_s = "-" if rot[0] is None else f"{1e3 * np.sqrt(np.mean(np.square(rot))):.3f}"
        print(f"{m:12s} {1e3 * pos.mean():18.3f} +- {1e3 * pos.std() / np.sqrt(len(pos)):.3f} {rot_s:>20s}   "
              f"{label[m]}" + (f" ({refused} refused)" if refused else ""))
    names, counts = np.unique(chosen, return_counts=True)
    print("auto chose: " + ", ".join(f"{a} x{c}" for a, c in zip(names, counts, strict=True)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
