"""Real UR10 measured by a laser tracker (data/ur10-laser-tracker, 11 911 6-D poses): held-out
accuracy and time of the candidate models on random 70/30 splits.

The file is read as it is (`;`, decimal commas, mm, intrinsic XYZ Euler angles in degrees, joints
in rad, timestamps and commanded poses ignored). For each split every method is the whole
``calib identify`` pipeline on the training rows alone; held-out position and orientation RMS on
the others. This series has no per-measurement std columns, so the weighted rows of issue 13 cannot
be shown on it (tests/identification/test_weights.py checks weighting against the Cramér-Rao bound instead).

    python benchmarks/laser_tracker.py [--rows 3000] [--splits 5] [--kind pose|position]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import calib
from calib.model.so3 import rotation_errors

DATA = Path(__file__).resolve().parents[1] / "data" / "ur10-laser-tracker" / "measurements_grid.csv"
COLUMNS = {"x": "measurement_x", "y": "measurement_y", "z": "measurement_z",
           "rx": "measurement_rx", "ry": "measurement_ry", "rz": "measurement_rz"}
METHODS = ("base-tool", "full", "auto")


def load(kind: str) -> tuple[calib.Robot, calib.Measurements]:
    robot = calib.load_robot(robot="ur10", tool="tool0")
    meas = calib.load_measurements(DATA, robot=robot, units="mm", angles="deg", joint_angles="rad", euler="XYZ",
                                   columns=COLUMNS)
    if kind == "position":
        meas = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.points)
    return robot, meas


def held_out(robot, result, test) -> tuple[float, float | None]:
    """Held-out position RMS [m] and, for pose data, orientation RMS [rad] (the calibration's
    prediction: with joint-space terms, the model's)."""
    p, R = calib.Calibration.of(robot, result).measure(test.joint_names, test.q)
    pos = float(np.sqrt(np.mean(np.sum((p[:, 0] - test.points) ** 2, axis=1))))
    if R is None:
        return pos, None
    return pos, float(np.sqrt(np.mean(np.sum(rotation_errors(R, test.pose[:, :3, :3]) ** 2, axis=1))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=3000, help="random rows of the file used (default 3000; 0: all)")
    ap.add_argument("--splits", type=int, default=5)
    ap.add_argument("--kind", choices=["pose", "position"], default="pose")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    robot, meas = load(args.kind)
    rng = np.random.default_rng(args.seed)
    if args.rows and args.rows < len(meas):
        meas = meas.subset(np.sort(rng.choice(len(meas), args.rows, replace=False)))
    n = len(meas)
    out = {m: [] for m in METHODS}
    chosen = []
    for _ in range(args.splits):
        perm = rng.permutation(n)
        k = int(round(0.7 * n))
        train, test = meas.subset(np.sort(perm[:k])), meas.subset(np.sort(perm[k:]))
        for m in METHODS:
            t0 = time.perf_counter()
            res = calib.identify(robot, train, model=m)
            dt = time.perf_counter() - t0
            out[m].append((*held_out(robot, res, test), dt))
            if m == "auto":
                terms = (res.model_selection or {}).get("terms") or []
                chosen.append(res.model + (f" {res.prior:g}" if res.model == "full" else "")
                              + "".join(f" + {t}" for t in terms))
    print(f"UR10 laser tracker, {n} {args.kind} rows, {args.splits} random 70/30 splits (held-out, mean +- se)")
    print(f"{'method':10s} {'position RMS [mm]':>20s} {'orientation [mrad]':>19s} {'fit [s]':>8s}")
    for m, v in out.items():
        a = np.array([[p, np.nan if r is None else r, t] for p, r, t in v])
        se = a[:, 0].std() / np.sqrt(len(a))
        rot = "-" if np.isnan(a[0, 1]) else f"{1e3 * a[:, 1].mean():.3f}"
        print(f"{m:10s} {1e3 * a[:, 0].mean():12.3f} +- {1e3 * se:.3f} {rot:>19s} {a[:, 2].mean():8.2f}")
    names, counts = np.unique(chosen, return_counts=True)
    print("auto chose: " + ", ".join(f"{a} x{c}" for a, c in zip(names, counts, strict=True)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
