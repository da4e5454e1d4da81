"""Real Franka Panda, instrument-free (data/panda-ball-socket): a ball on the flange put into two
sockets 50 mm apart, the socket plate at 9 placements. Held-out accuracy of the candidate models.

Random splits of the placements: fit on ``--train`` placements (their 2 sockets each are fixed
points, the 50 mm between them known distances), test on the others. For a held-out placement the
fitted model (robot + ball offset) predicts the ball centre of each configuration in the robot base
frame; reported, pooled over the held-out placements and the splits:

- spread: RMS distance [mm] of the held-out configurations' ball centres from their socket's
  centre (the mean of those of the same socket: the data have nothing else to compare with);
- distance: RMS and max |d - 50 mm| [mm] of the distance between the two socket centres of a
  held-out placement;

for the nominal model (URDF, ball at ``ball_link``), ``base-tool`` (nominal joints; ball offset and
fixed points fitted), ``full`` (the complete model) and the default (``--model auto``: the model
choice on the training placements only). Every fit is ``calib.build_problem(robot,
train).solve(model=...)``.

    python benchmarks/ball_socket.py [--splits N] [--train K] [--distance-weight W] [--small]
"""

from __future__ import annotations

import argparse
import time
from functools import partial
from pathlib import Path

import numpy as np

import calib
from calib.data.sockets import load_sockets, placements
from calib.identification.pipeline import build_problem
from calib.identification.problem import DISTANCE_WEIGHT
from calib.model.evaluator import KinematicEvaluator

DATA = Path(__file__).resolve().parents[1] / "data" / "panda-ball-socket"
DISTANCE = 0.05
MODELS = ("nominal", "base-tool", "full", "auto")


def base_points(cal: calib.Calibration, meas) -> np.ndarray:
    """The ball centre (N x 3) [m] in the robot's base frame as the calibration predicts it (with
    joint-space terms, the model's)."""
    T = cal.instrument_T_base.inverse()
    return cal.positions(meas.joint_names, meas.q) @ T.rotation.T + T.translation


def nominal_points(robot, ev: KinematicEvaluator, meas) -> np.ndarray:
    """The ball centre (N x 3) [m] in the base frame of the nominal robot."""
    return ev.base_positions(robot.configurations(meas.joint_names, meas.q))


def held_out(robot, points, meas) -> tuple[np.ndarray, np.ndarray]:
    """Per configuration, its ball centre's distance from its socket centre [m]; per placement,
    |d - 50 mm| [m] (sockets 2k, 2k+1 of ``meas``); ``points(meas)``: the ball centres (N x 3)."""
    p = points(meas)
    ids = np.unique(meas.point_id)
    c = {i: p[meas.point_id == i].mean(axis=0) for i in ids}
    spread = np.array([np.linalg.norm(p[k] - c[i]) for k, i in enumerate(meas.point_id)])
    dist = np.array([abs(np.linalg.norm(c[a] - c[b]) - d) for a, b, d in meas.distances])
    return spread, dist


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--splits", type=int, default=5)
    ap.add_argument("--train", type=int, default=6, help="placements to train on (of 9)")
    ap.add_argument("--distance-weight", type=float, default=None, help="weight of the known-distance rows")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--small", action="store_true", help="one split, 3 training placements, no auto (a smoke run)")
    args = ap.parse_args(argv)
    models = MODELS[:-1] if args.small else MODELS
    if args.small:
        args.splits, args.train = 1, 3
    robot = calib.load_robot(DATA / "panda.urdf", tool="ball_link")
    names = [name for name, _ in placements(DATA)]
    sets = {n: load_sockets(DATA / n, robot.chain_names, DISTANCE) for n in names}
    rng = np.random.default_rng(args.seed)
    opts = {} if args.distance_weight is None else {"distance_weight": args.distance_weight}
    spread = {m: [] for m in models}
    dist = {m: [] for m in models}
    chosen, t0 = [], time.perf_counter()
    for _ in range(args.splits):
        order = rng.permutation(len(names))
        train_names, test_names = [names[i] for i in order[: args.train]], [names[i] for i in order[args.train:]]
        train = load_sockets_many(DATA, train_names, robot)
        problem = build_problem(robot, train, **opts)
        evs = {"nominal": partial(nominal_points, robot, KinematicEvaluator(robot))}
        for m in models[1:]:
            res = problem.solve(model=m)
            evs[m] = partial(base_points, calib.Calibration.of(robot, res))
            if m == "auto":
                chosen.append(f"{res.model}" + (f" {res.prior:g}" if res.model == "full" else ""))
        for m, ev in evs.items():
            for n in test_names:
                s, d = held_out(robot, ev, sets[n])
                spread[m].append(s)
                dist[m].append(d)
    elapsed = time.perf_counter() - t0
    print(f"Panda ball-in-socket, {args.splits} splits: train on {args.train} placements (of {len(names)}), "
          f"test on {len(names) - args.train}; distance weight "
          f"{args.distance_weight if args.distance_weight is not None else DISTANCE_WEIGHT:g}")
    print(f"{'model':12s} {'spread RMS':>11s} {'distance RMS':>13s} {'distance max':>13s}   (held out, mm)")
    for m in models:
        s, d = np.concatenate(spread[m]), np.concatenate(dist[m])
        print(f"{m:12s} {1e3 * np.sqrt(np.mean(s**2)):11.3f} {1e3 * np.sqrt(np.mean(d**2)):13.3f} "
              f"{1e3 * d.max():13.3f}")
    print(f"auto chose: {', '.join(chosen) or '-'}; {elapsed:.1f} s")
    return 0


def load_sockets_many(root: Path, names: list[str], robot) -> calib.Measurements:
    """The fixed-point campaign of several placements (sockets 2k, 2k+1 of placement k)."""
    parts = [load_sockets(root / n, robot.chain_names, DISTANCE) for n in names]
    q = np.vstack([p.q for p in parts])
    ids = np.concatenate([p.point_id + 2 * k for k, p in enumerate(parts)])
    dist = np.vstack([p.distances + [2 * k, 2 * k, 0] for k, p in enumerate(parts)])
    return calib.Measurements(q=q, joint_names=parts[0].joint_names, point_id=ids, distances=dist)


if __name__ == "__main__":
    raise SystemExit(main())
