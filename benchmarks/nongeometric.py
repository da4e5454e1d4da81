"""Beyond geometry: joint-space terms on the real UR10 laser-tracker series, and a simulated
payload transfer.

Part 1, data/ur10-laser-tracker (11 911 poses of a real UR10, Series_A; position rows unless
``--kind pose``). Held-out position RMS of five models, each the whole ``calib.identify`` pipeline
on the training rows alone, with ``calib identify``'s default choice of the geometric model and prior
(``model="auto"``):

- geometric: ``terms="none"`` (the default before joint-space terms existed);
- +compliance, +harmonics, +both: those terms forced (``--terms compliance`` ...);
- default: ``calib identify``'s default settings (the cross-validation keeps a term only beyond 2
  standard errors).

on four kinds of split:

- random: ``--random`` random 70/30 splits;
- blocked: the workspace cut into 2 x 2 x 2 cubes at the medians of the measured points; train on
  seven cubes, test on the eighth (8 splits);
- cube: a random 70/30 split within each cube (8 splits: a narrow campaign, the robot used where it
  was calibrated);
- narrow: train on one cube, test on the seven others (8 splits: a narrow campaign, the robot used
  everywhere else: extrapolation);
- time: the first half of the series (in time) against the second, and the other way round.

Per kind: the mean held-out RMS, its mean change against the geometric model and the worst split's
change (positive: worse than geometric), the mean time per fit, and what the default kept. A forced
model the campaign cannot separate from the geometry is refused (counted, left out of its mean), as
is a prediction calib refuses (terms extrapolated to where the campaign does not determine them).

Part 2, simulated payload transfer (UR10 of example-robot-data with its URDF inertias; compliance
5e-6, 8e-6, 1e-5 rad/(N m) on shoulder lift, elbow and wrist 1; 20 um noise; 300 training poses
carrying random payloads of 0 to 5 kg, or half at 0 and half at 5 kg): the error against the truth
of 200 other poses carrying 8 kg, per seed.

    python benchmarks/nongeometric.py [--rows 0] [--random 3] [--kind position|pose] [--sim-seeds 3]
                                      [--kinds random,blocked,cube,narrow,time] [--skip-tracker] [--skip-sim]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import calib
from calib.model.sampling import sample_joints

sys.path.insert(0, str(Path(__file__).resolve().parent))
from laser_tracker import load  # noqa: E402  (the series as benchmarks/laser_tracker.py reads it)

#: calib identify's default model choice (the API's identify defaults to model="full") with the terms
#: forced, or (default) chosen
MODELS = {"geometric": {"model": "auto", "terms": "none"}, "+compliance": {"model": "auto", "terms": "compliance"},
          "+harmonics": {"model": "auto", "terms": "harmonics"},
          "+both": {"model": "auto", "terms": "compliance,harmonics"}, "default": {"model": "auto"}}
COMPLIANCE = {"shoulder_lift_joint": 5e-6, "elbow_joint": 8e-6, "wrist_1_joint": 1e-5}  # rad/(N m)
NOISE = 20e-6  # m


def rms(p: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((p - ref) ** 2, axis=1))))


def splits(meas: calib.Measurements, n_random: int, rng: np.random.Generator) -> dict[str, list]:
    """Per kind of split, its (train, test) index pairs."""
    n = len(meas)
    out: dict[str, list] = {"random": [], "blocked": [], "cube": [], "narrow": [], "time": []}
    for _ in range(n_random):
        perm = rng.permutation(n)
        k = int(round(0.7 * n))
        out["random"].append((np.sort(perm[:k]), np.sort(perm[k:])))
    p = meas.points
    cube = ((p > np.median(p, axis=0)) * [1, 2, 4]).sum(axis=1)  # 2 x 2 x 2 cubes at the medians
    for c in range(8):
        inside, outside = np.flatnonzero(cube == c), np.flatnonzero(cube != c)
        out["blocked"].append((outside, inside))
        perm = rng.permutation(inside)
        k = int(round(0.7 * len(inside)))
        out["cube"].append((np.sort(perm[:k]), np.sort(perm[k:])))
        out["narrow"].append((inside, outside))
    half = n // 2  # the rows are in time order (the file's timestamps)
    first, second = np.arange(half), np.arange(half, n)
    out["time"] = [(first, second), (second, first)]
    return out


def held_out(robot, result, test) -> float:
    """Held-out position RMS [m] of the calibration's prediction (with its joint-space terms); NaN
    where calib refuses to predict (terms extrapolated beyond what the campaign determines:
    calib.Calibration.extrapolation). Its warnings where terms extrapolate less are what this
    benchmark measures: not printed."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", calib.exceptions.CalibWarning)
        try:
            return rms(calib.Calibration.of(robot, result).positions(test.joint_names, test.q), test.points)
        except calib.DataError:
            return float("nan")


def kept(result) -> str:
    terms = (result.model_selection or {}).get("terms") or []
    return "+".join(terms) or "geometry"


def tracker(args) -> None:
    robot, meas = load(args.kind)
    rng = np.random.default_rng(args.seed)
    if args.rows and args.rows < len(meas):
        meas = meas.subset(np.sort(rng.choice(len(meas), args.rows, replace=False)))
    print(f"UR10 laser tracker (Series_A), {len(meas)} {args.kind} rows; held-out position RMS, each model "
          "the whole calib.identify on the training rows")
    print(f"{'split':8s} {'model':12s} {'held-out [mm]':>14s} {'vs geometric':>13s} {'worst split':>12s} "
          f"{'fit [s]':>8s}  default kept")
    for kind, pairs in splits(meas, args.random, rng).items():
        if kind not in args.kinds.split(","):
            continue
        err = {m: [] for m in MODELS}
        secs = {m: [] for m in MODELS}
        choices = []
        for train_idx, test_idx in pairs:
            train, test = meas.subset(train_idx), meas.subset(test_idx)
            for m, opts in MODELS.items():
                t0 = time.perf_counter()
                try:
                    res = calib.identify(robot, train, **opts)
                except calib.CalibError:  # forced terms the campaign cannot separate from the geometry
                    err[m].append(np.nan)
                    if m == "default":
                        choices.append("refused")
                    continue
                secs[m].append(time.perf_counter() - t0)
                err[m].append(held_out(robot, res, test))
                if m == "default":
                    choices.append(kept(res))
        geo = np.array(err["geometric"])
        names, counts = np.unique(choices, return_counts=True)
        chose = ", ".join(f"{a} x{c}" for a, c in zip(names, counts, strict=True))
        for m in MODELS:
            e = np.array(err[m])
            ok = np.isfinite(e)
            change = 100.0 * (e[ok] / geo[ok] - 1.0)
            cmp = "" if m == "geometric" else f"{change.mean():+12.1f}% {change.max():+11.1f}%"
            refused = f"  ({(~ok).sum()} refused)" if (~ok).any() else ""
            print(f"{kind:8s} {m:12s} {1e3 * e[ok].mean():14.4f} {cmp:>26s} {np.mean(secs[m]):8.2f}"
                  + (f"  {chose}" if m == "default" else "") + refused)
        print(f"{'':8s} ({len(pairs)} splits, {len(pairs[0][0])}/{len(pairs[0][1])} training/held-out rows in the "
              "first)")


def payload_transfer(args) -> None:
    robot = calib.load_robot(robot="ur10", tool="tool0")
    n = 300
    print(f"\nSimulated UR10, compliance {', '.join(f'{j} {v:g}' for j, v in COMPLIANCE.items())} rad/(N m), "
          f"{NOISE * 1e6:g} um noise, {n} training poses; error against the truth at 200 other poses carrying 8 kg")
    print(f"{'training payloads':18s} {'seed':>4s} {'geometric [um]':>15s} {'+compliance [um]':>17s} "
          f"{'default [um]':>13s}  default kept")
    for label in ("0 and 5 kg", "random 0-5 kg"):
        for seed in range(args.sim_seeds):
            if label == "0 and 5 kg":
                pl = np.zeros((n, 4))
                pl[n // 2:, 0] = 5.0
                train = calib.simulate(robot, n, noise=NOISE, seed=seed, compliance=COMPLIANCE, payload=pl)
            else:
                train = calib.simulate(robot, n, noise=NOISE, seed=seed, compliance=COMPLIANCE, payload_range=(0, 5))
            q = sample_joints(robot, 200, np.random.default_rng(1000 + seed))
            test = calib.simulate(robot, noise=0.0, seed=seed, compliance=COMPLIANCE, payload=8.0, joints=q)
            e = {}
            for m in ("geometric", "+compliance", "default"):
                res = calib.identify(robot, train, **MODELS[m])
                with warnings.catch_warnings():  # 8 kg, beyond the campaign's 0 .. 5: what is measured here
                    warnings.simplefilter("ignore", calib.exceptions.CalibWarning)
                    e[m] = rms(calib.Calibration.of(robot, res).positions(test.joint_names, test.q, payload=8.0),
                               test.position)
                if m == "default":
                    choice = kept(res)
            print(f"{label:18s} {seed:4d} {1e6 * e['geometric']:15.1f} {1e6 * e['+compliance']:17.1f} "
                  f"{1e6 * e['default']:13.1f}  {choice}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", type=int, default=0, help="random rows of the series used (default 0: all 11 911)")
    ap.add_argument("--random", type=int, default=3, help="random 70/30 splits (default 3)")
    ap.add_argument("--kind", choices=["position", "pose"], default="position")
    ap.add_argument("--kinds", default="random,blocked,cube,narrow,time", help="the kinds of split (default all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sim-seeds", type=int, default=3)
    ap.add_argument("--skip-tracker", action="store_true")
    ap.add_argument("--skip-sim", action="store_true")
    args = ap.parse_args(argv)
    if not args.skip_tracker:
        tracker(args)
    if not args.skip_sim:
        payload_transfer(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
