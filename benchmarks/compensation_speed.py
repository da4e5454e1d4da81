"""Compensation throughput: targets per second of the IK on the calibrated model.

For each robot: a simulated campaign with random errors is identified, then a batch of reachable
targets (the true robot at random joints) is solved twice, by the nominal model's IK (the planner's
commands, :meth:`PointIK.solve_many` seeded at the true joints) and by :func:`calib.compensate`
seeded from them; then a smooth joint path of as many targets (a straight line in joint space
between two of the random configurations) is compensated as a trajectory (``trajectory=True``, each
target seeded from the previous solution plus the nominal increment). Prints targets/s of each.

    python benchmarks/compensation_speed.py            # UR5 and Panda, 2000 targets
    python benchmarks/compensation_speed.py --robot ur5 --targets 5000
    python benchmarks/compensation_speed.py --small    # quick run (used by the tests)
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import calib
from calib.compensation.correction import compensate
from calib.compensation.ik import PointIK
from calib.model.evaluator import KinematicEvaluator
from calib.model.sampling import sample_joints


def run(name: str, n_targets: int, n_poses: int, seed: int = 0) -> dict[str, float]:
    robot = calib.load_robot(robot=name)
    meas = calib.simulate(robot, n_poses, errors="random", noise=20e-6, seed=seed)
    with tempfile.TemporaryDirectory() as d:
        calib.save_calibration(Path(d) / "cal", robot, calib.identify(robot, meas))
        cal = calib.load_calibration(Path(d) / "cal")
    truth = KinematicEvaluator(robot)
    truth.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
    names = robot.chain_names
    q_true = sample_joints(robot, n_targets, np.random.default_rng(seed + 1))
    targets = truth.positions(robot.configurations(names, q_true))

    nominal = PointIK.for_nominal(cal, robot)
    t = time.perf_counter()
    q_nominal = nominal.solve_many(targets, q_true)[0]
    t_nominal = time.perf_counter() - t

    t = time.perf_counter()
    res = compensate(cal, targets, q_seed=q_nominal, joint_names=names)
    t_comp = time.perf_counter() - t
    miss = np.linalg.norm(truth.positions(robot.configurations(names, res.q)) - targets, axis=1)
    miss_nominal = np.linalg.norm(truth.positions(robot.configurations(names, q_nominal)) - targets, axis=1)

    s = np.linspace(0.0, 1.0, n_targets)[:, None]
    path = q_true[0] + s * (q_true[1] - q_true[0])
    path_targets = truth.positions(robot.configurations(names, path))
    t = time.perf_counter()
    traj = compensate(cal, path_targets, q_seed=path, joint_names=names, trajectory=True)
    t_traj = time.perf_counter() - t
    return {
        "nominal_rate": n_targets / t_nominal,
        "rate": n_targets / t_comp,
        "trajectory_rate": n_targets / t_traj,
        "trajectory_converged": float(traj.converged.mean()),
        "converged": float(res.converged.mean()),
        "iterations": float(res.iterations.mean()),
        "miss_nominal_rms": float(np.sqrt(np.mean(miss_nominal**2))),
        "miss_rms": float(np.sqrt(np.mean(miss**2))),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", choices=["ur5", "panda"], action="append",
                   help="robot to run (repeatable; default both)")
    p.add_argument("--targets", type=int, default=2000, help="targets per robot (default 2000)")
    p.add_argument("--poses", type=int, default=100, help="poses of the identification campaign")
    p.add_argument("--small", action="store_true", help="quick run: 100 targets, 60 poses")
    args = p.parse_args(argv)
    n_targets, n_poses = (100, 60) if args.small else (args.targets, args.poses)
    print(f"{'robot':6s} {'targets':>7s} {'nominal IK':>16s} {'compensation':>16s} {'converged':>9s} "
          f"{'iter':>5s} {'miss before':>11s} {'miss after':>10s} {'trajectory':>16s} {'converged':>9s}")
    for name in args.robot or ["ur5", "panda"]:
        r = run(name, n_targets, n_poses)
        print(f"{name:6s} {n_targets:7d} {r['nominal_rate']:9.0f} targets/s {r['rate']:9.0f} targets/s "
              f"{100 * r['converged']:8.1f}% {r['iterations']:5.1f} {1e3 * r['miss_nominal_rms']:8.3f} mm "
              f"{1e6 * r['miss_rms']:7.1f} um {r['trajectory_rate']:9.0f} targets/s "
              f"{100 * r['trajectory_converged']:8.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
