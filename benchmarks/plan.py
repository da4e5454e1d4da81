"""Experiment design: random, D-optimal and workspace-optimal campaigns, with the accuracy wanted
everywhere and in a region, predicted and achieved on simulated campaigns.

For each robot and each target set (``everywhere``: random configurations within the joint limits;
``region``: within +-0.3 rad (SCARA quill: +-0.05 m) of a working pose), poses are chosen among
20 000 candidates within the joint limits (the poses are free to be measured anywhere):

- ``random``: N random candidates (a new draw per simulated campaign);
- ``D-optimal``: :func:`calib.plan_poses` with ``criterion="d"``;
- ``workspace``: :func:`calib.plan_poses` with ``criterion="workspace"`` and the target set.

At a fixed pose count N, campaigns are simulated on robots with known random errors (1 mm / 1 mrad
per joint component, the marker at TOOL, the instrument 2 m away and rotated, white noise),
identified by ``calib.identify(..., model="full")``, and their held-out error (measured point,
instrument frame, against the noise-free truth) over held-out configurations of the target set
(drawn apart from the targets the plan saw) is compared with the prediction there. Then the
smallest number of poses whose predicted RMS over the target set reaches the target accuracy,
for each design (random: median of several draws), and the time to plan 20 000 candidates against
2 000 targets.

    python benchmarks/plan.py                 # SCARA, UR5, Panda; 20000 candidates, 60 seeds
    python benchmarks/plan.py --robot ur5 --target 12e-6
    python benchmarks/plan.py --small         # quick run (used by the tests)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import calib
from calib.calibration import identified_evaluator
from calib.model.evaluator import KinematicEvaluator
from calib.model.layout import ParameterLayout
from calib.planning import doptimal, ioptimal
from calib.planning.design import Constraints, DesignModel, sample_configurations
from calib.simulation.campaigns import random_errors, random_instrument

NOISE = 20e-6  # [m], a laser tracker
TOOL = np.array([0.03, -0.02, 0.05])  # [m], the marker in the tool link frame (known to the planner)
RANDOM_DRAWS = 9
#: per robot: poses at the fixed count, the working pose of the region and its half-widths [rad or m]
CASES = {
    "scara": (12, [0.5, 1.0, -0.1], [0.3, 0.3, 0.05]),
    "ur5": (25, [0.0, -1.57, 1.57, -1.57, -1.57, 0.0], 0.3),
    "panda": (40, [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785], 0.3),
}
DESIGNS = ("random", "D-optimal", "workspace")


def smallest(predicted, lo: int, hi: int, target: float) -> int:
    """Smallest n in [lo, hi] with predicted(n) <= target (-1 if none): doubling from lo, then
    bisection (predicted decreases with n; large designs are the costly ones, so they come last)."""
    n = lo
    while predicted(n) > target:
        if n >= hi:
            return -1
        lo, n = n + 1, min(2 * n, hi)
    hi = n
    while lo < hi:
        mid = (lo + hi) // 2
        if predicted(mid) <= target:
            hi = mid
        else:
            lo = mid + 1
    return lo


def achieved(robot, q, check_q, seed: int) -> float | None:
    """Held-out RMS error [m] of one campaign at q identified by calib.identify (None: refused)."""
    names = robot.chain_names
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
        return None
    Q = robot.configurations(names, check_q)
    e = identified_evaluator(robot, result).positions(Q) - truth.positions(Q)
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def target_sets(robot, name: str, n: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per target set: the targets the planner sees and held-out configurations of the same set."""
    _, home, width = CASES[name]
    region = Constraints(home=np.array(home), joint_range=np.array(width, dtype=float))
    return {
        "everywhere": (sample_configurations(robot, n, seed=1), sample_configurations(robot, n, seed=11)),
        "region": (sample_configurations(robot, n, region, seed=3), sample_configurations(robot, n, region, seed=13)),
    }


def scatter(model: DesignModel, designs: list[np.ndarray], check_blocks: np.ndarray) -> float:
    """Relative 1-sigma scatter, from the noise of a finite number of campaigns, of the RMS of their
    held-out errors: with the parameter error e ~ N(0, sigma^2 M^-1), a campaign's mean squared error
    over the check set is a quadratic form e^T Z e of mean sigma^2 tr(Z M^-1) and variance
    2 sigma^4 tr((Z M^-1)^2), so the RMS over campaigns s scatters by
    sqrt(sum_s 2 tr(K_s^2)) / (2 sum_s tr K_s), K_s = Z M_s^-1 (a few percent when the error spreads
    over many directions, 9 % for 20 campaigns whose error lies in 3)."""
    B = check_blocks.reshape(-1, model.r)
    Z = B.T @ B / len(check_blocks)
    tr, tr2 = 0.0, 0.0
    for q in designs:
        A = model.blocks(q).reshape(-1, model.r)
        K = Z @ np.linalg.inv(A.T @ A)
        tr, tr2 = tr + np.trace(K), tr2 + np.trace(K @ K)
    return float(np.sqrt(2 * tr2) / (2 * tr))


def fixed_count(robot, n: int, cq, tq, check, seeds: int) -> dict[str, tuple[float, float, int, float]]:
    """Per design: predicted and achieved (RMS over the campaigns) held-out error, failures, and the
    scatter of the achieved from the finite number of campaigns (:func:`scatter`)."""
    plan_w = calib.plan_poses(robot, n, NOISE, candidates=cq, workspace=tq, targets=tq, tool_offset=TOOL)
    plan_d = calib.plan_poses(robot, n, NOISE, candidates=cq, workspace=tq, criterion="d", tool_offset=TOOL)
    model = DesignModel(robot, np.vstack([check, cq[:500]]), tool_offset=TOOL)
    check_blocks = model.blocks(check)
    rng = np.random.default_rng(7)
    out = {}
    for design in DESIGNS:
        pred, ach, used, failed = [], [], [], 0
        for seed in range(seeds):
            q = {"D-optimal": plan_d.q, "workspace": plan_w.q}.get(design)
            if q is None:  # a new random campaign every time
                q = cq[rng.choice(len(cq), n, replace=False)]
            if design == "random" or seed == 0:
                pred.append(calib.predict_accuracy(robot, q, NOISE, workspace=check, tool_offset=TOOL).rms)
            a = achieved(robot, q, check, seed)
            failed += a is None
            if a is not None:
                ach.append(a)
                used.append(q)
        out[design] = (float(np.sqrt(np.mean(np.square(pred)))), float(np.sqrt(np.mean(np.square(ach)))), failed,
                       scatter(model, used, check_blocks))
    return out


def poses_needed(robot, cq, tq, target: float) -> dict[str, int]:
    """Per design: the smallest number of poses whose predicted RMS over the targets reaches ``target``."""
    model = DesignModel(robot, np.vstack([tq, cq[:500]]), tool_offset=TOOL)
    A, B = model.blocks(cq), model.blocks(tq).reshape(-1, model.r)
    Z = B.T @ B / len(tq)

    def rms(rows) -> float:
        J = A[rows].reshape(-1, model.r)
        w = np.linalg.eigvalsh(J.T @ J)
        return NOISE * np.sqrt(np.trace(np.linalg.solve(J.T @ J, Z))) if w[0] > 1e-14 * w[-1] else np.inf

    def random(n: int) -> float:
        rng = np.random.default_rng(n)
        return float(np.median([rms(rng.choice(len(cq), n, replace=False)) for _ in range(RANDOM_DRAWS)]))

    n_min = model.r // model.k + 1
    return {
        "random": smallest(random, n_min, 1000, target),
        "D-optimal": smallest(lambda n: rms(doptimal.select(A, n)[0]), n_min, 400, target),
        "workspace": smallest(lambda n: rms(ioptimal.select(A, n, Z)[0]), n_min, 400, target),
    }


def plan_time(robot, cq, tq, repeats: int) -> float:
    """Best time [s] of calib.plan_poses (workspace criterion) for the candidates against the targets."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        calib.plan_poses(robot, CASES["ur5"][0], NOISE, candidates=len(cq), targets=tq, tool_offset=TOOL, seed=5)
        times.append(time.perf_counter() - t)
    return min(times)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", choices=list(CASES), action="append", help="robot to run (repeatable; default all)")
    p.add_argument("--target", type=float, default=15e-6, help="target predicted RMS error [m] (default 15e-6)")
    p.add_argument("--candidates", type=int, default=20000, help="candidate configurations (default 20000)")
    p.add_argument("--seeds", type=int, default=60, help="simulated campaigns per design (default 60)")
    p.add_argument("--small", action="store_true", help="quick run: SCARA only, 1000 candidates, 3 seeds")
    args = p.parse_args(argv)
    if args.small:
        robots, candidates, n_targets, seeds = ["scara"], 1000, 300, 3
    else:
        robots, candidates, n_targets, seeds = args.robot or list(CASES), args.candidates, 2000, args.seeds
    print(f"noise {1e6 * NOISE:g} um per axis, marker at {TOOL.tolist()} m, {candidates} candidates within the joint "
          f"limits, {n_targets} targets, {seeds} simulated campaigns per design (calib.identify, model full)")
    print(f"{'robot':6s} {'targets':10s} {'N':>3s} | {'design':9s} {'predicted':>9s} {'achieved':>8s} {'ratio':>5s} "
          f"{'+-':>5s} {'fail':>4s} | poses for {1e6 * args.target:g} um")
    ratios = []
    for name in robots:
        robot = calib.load_robot(robot=name)
        n = CASES[name][0]
        cq = sample_configurations(robot, candidates, seed=0)
        for label, (tq, check) in target_sets(robot, name, n_targets).items():
            held = check[: n_targets // 4]
            res = fixed_count(robot, n, cq, tq, held, seeds)
            need = poses_needed(robot, cq, tq, args.target)
            for design in DESIGNS:
                pred, ach, fail, spread = res[design]
                print(f"{name:6s} {label:10s} {n:3d} | {design:9s} {1e6 * pred:6.2f} um {1e6 * ach:5.2f} um "
                      f"{ach / pred:5.2f} {spread:5.2f} {fail:4d} | {need[design]:5d}")
            ach = {d: res[d][1] for d in DESIGNS}
            ratios.append(f"{name} {label}: workspace / random {ach['workspace'] / ach['random']:.2f}x, workspace / "
                          f"D-optimal {ach['workspace'] / ach['D-optimal']:.2f}x, D-optimal / random "
                          f"{ach['D-optimal'] / ach['random']:.2f}x")
    print("achieved held-out error ratios (RMS over the campaigns):")
    for line in ratios:
        print(f"  {line}")
    ur5 = calib.load_robot(robot="ur5")
    tq = target_sets(ur5, "ur5", n_targets)["region"][0]
    t = plan_time(ur5, sample_configurations(ur5, candidates, seed=0), tq, 1 if args.small else 3)
    print(f"plan time (ur5, {CASES['ur5'][0]} poses, workspace criterion): {candidates} candidates against "
          f"{len(tq)} targets in {t:.2f} s (best of {1 if args.small else 3})")
    print("predicted: RMS over the campaigns of the prediction over the held-out configurations of the target set "
          "(random: one draw per campaign); achieved: RMS of the held-out error; +-: the 1-sigma scatter of the ratio "
          "that the noise of that many campaigns gives; poses: smallest number whose predicted RMS over the targets "
          f"reaches the target (random: median of {RANDOM_DRAWS} draws)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
