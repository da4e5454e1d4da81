"""Experiment design: poses needed for a target predicted accuracy, planned against random, and the
prediction checked on simulated campaigns.

For each robot: the smallest number of poses whose predicted post-calibration error (RMS over the
workspace, :func:`calib.predict_accuracy`) reaches the target, with D-optimal poses
(:func:`calib.plan_poses`) and with random ones (median of several draws); then campaigns at those
poses are simulated on robots with known random errors (1 mm / 1 mrad per joint component, the
marker at TOOL, the instrument 2 m away and rotated, white noise), identified by
``calib.identify(..., model="full")``, and their held-out error (measured point, instrument frame,
against the noise-free truth at the workspace configurations) is compared with the prediction.

    python benchmarks/plan.py                 # SCARA, UR5, Panda; 20000 candidates, 16 seeds
    python benchmarks/plan.py --robot ur5 --target 12e-6
    python benchmarks/plan.py --small         # quick run (used by the tests)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import calib
from calib.errormodel import KinematicEvaluator, ParameterLayout
from calib.export import identified_evaluator
from calib.plan import sample_configurations
from calib.simulate import random_errors, random_instrument

NOISE = 20e-6  # [m], a laser tracker
TOOL = np.array([0.03, -0.02, 0.05])  # [m], the marker in the tool link frame (known to the planner)
RANDOM_DRAWS = 9


def smallest(predicted, lo: int, hi: int, target: float) -> int:
    """Smallest n in [lo, hi] with predicted(n) <= target (bisection; predicted decreases with n)."""
    if predicted(hi) > target:
        return -1
    while lo < hi:
        mid = (lo + hi) // 2
        if predicted(mid) <= target:
            hi = mid
        else:
            lo = mid + 1
    return lo


def achieved(robot, q, wq, seeds) -> tuple[list[float], int]:
    """Held-out RMS error [m] of campaigns at q identified by calib.identify, and the failures."""
    names = robot.chain_names
    Qw = robot.configurations(names, wq)
    out, failed = [], 0
    for seed in seeds:
        rng = np.random.default_rng(1000 + seed)
        x = random_errors(robot, rng)
        x[ParameterLayout.for_robot(robot).tool_slice()] = TOOL
        truth = KinematicEvaluator(robot)
        truth.set_parameters(x, random_instrument(rng))
        p = truth.positions(robot.configurations(names, q))
        meas = calib.Measurements(q=q, joint_names=tuple(names), position=p + NOISE * rng.standard_normal(p.shape))
        try:
            result = calib.identify(robot, meas, model="full")
        except calib.IdentificationError:
            failed += 1
            continue
        e = identified_evaluator(robot, result).positions(Qw) - truth.positions(Qw)
        out.append(float(np.sqrt(np.mean(np.sum(e**2, axis=1)))))
    return out, failed


def run(name: str, target: float, candidates: int, workspace: int, seeds: int, held_out: int) -> dict:
    robot = calib.load_robot(robot=name)
    wq = sample_configurations(robot, workspace, seed=1)
    cq = sample_configurations(robot, candidates, seed=0)
    plans: dict[int, calib.Plan] = {}

    def planned(n: int) -> float:
        if n not in plans:
            plans[n] = calib.plan_poses(robot, n, NOISE, candidates=cq, workspace=wq, tool_offset=TOOL)
        return plans[n].accuracy.rms

    randoms: dict[int, tuple[float, np.ndarray]] = {}

    def random(n: int) -> float:
        if n not in randoms:
            rng = np.random.default_rng(n)
            draws = []
            for _ in range(RANDOM_DRAWS):
                q = cq[rng.choice(len(cq), n, replace=False)]
                draws.append((calib.predict_accuracy(robot, q, NOISE, workspace=wq, tool_offset=TOOL).rms, q))
            randoms[n] = sorted(draws, key=lambda d: d[0])[RANDOM_DRAWS // 2]
        return randoms[n][0]

    model = calib.plan.DesignModel(robot, wq, tool_offset=TOOL)
    n_min = model.r // model.k + 1
    t = time.perf_counter()
    n_plan = smallest(planned, n_min, 400, target)
    n_rand = smallest(random, n_min, 1000, target)
    t_search = time.perf_counter() - t
    t = time.perf_counter()
    calib.plan_poses(robot, n_plan, NOISE, candidates=candidates, tool_offset=TOOL, workspace=workspace, seed=5)
    t_plan = time.perf_counter() - t
    wq_check = wq[:held_out]
    a_plan, f_plan = achieved(robot, plans[n_plan].q, wq_check, range(seeds))
    a_rand, f_rand = achieved(robot, randoms[n_rand][1], wq_check, range(seeds))
    # the prediction over the same held-out configurations as the check
    p_plan = calib.predict_accuracy(robot, plans[n_plan].q, NOISE, workspace=wq_check, tool_offset=TOOL).rms
    p_rand = calib.predict_accuracy(robot, randoms[n_rand][1], NOISE, workspace=wq_check, tool_offset=TOOL).rms
    return {
        "robot": name, "params": len(model.names), "n_plan": n_plan, "n_rand": n_rand,
        "pred_plan": p_plan, "ach_plan": float(np.sqrt(np.mean(np.square(a_plan)))), "fail_plan": f_plan,
        "pred_rand": p_rand, "ach_rand": float(np.sqrt(np.mean(np.square(a_rand)))), "fail_rand": f_rand,
        "t_plan": t_plan, "t_search": t_search, "candidates": candidates,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", choices=["scara", "ur5", "panda"], action="append",
                   help="robot to run (repeatable; default all three)")
    p.add_argument("--target", type=float, default=15e-6, help="target predicted RMS error [m] (default 15e-6)")
    p.add_argument("--candidates", type=int, default=20000, help="candidate configurations (default 20000)")
    p.add_argument("--seeds", type=int, default=16, help="simulated campaigns per design (default 16)")
    p.add_argument("--small", action="store_true", help="quick run: SCARA only, 1000 candidates, 3 seeds")
    args = p.parse_args(argv)
    if args.small:
        robots, candidates, workspace, seeds, held_out = ["scara"], 1000, 300, 3, 200
    else:
        robots, candidates, workspace, seeds, held_out = args.robot or ["scara", "ur5", "panda"], args.candidates, \
            2000, args.seeds, 500
    print(f"noise {1e6 * NOISE:g} um per axis, target predicted RMS {1e6 * args.target:g} um, marker at "
          f"{TOOL.tolist()} m, {seeds} simulated campaigns per design (calib.identify, model full)")
    cols = f"{'predicted':>9s} {'achieved':>8s} {'ratio':>5s} {'fail':>4s}"
    print(f"{'robot':6s} {'params':>6s} | {'planned':>7s} {cols} | {'random':>6s} {cols} | plan time")
    for name in robots:
        r = run(name, args.target, candidates, workspace, seeds, held_out)
        plan, rand = (f"{1e6 * r['pred_' + k]:6.2f} um {1e6 * r['ach_' + k]:5.2f} um "
                      f"{r['ach_' + k] / r['pred_' + k]:5.2f} {r['fail_' + k]:4d}" for k in ("plan", "rand"))
        print(f"{name:6s} {r['params']:6d} | {r['n_plan']:7d} {plan} | {r['n_rand']:6d} {rand} | "
              f"{r['t_plan']:.1f} s ({r['candidates']} candidates)")
    print("poses: smallest number whose predicted RMS over the workspace reaches the target (random: median of "
          f"{RANDOM_DRAWS} draws); achieved: RMS over the seeds of the held-out error; fail: identifications refused")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
