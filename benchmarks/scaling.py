"""Fit time and peak memory against the number of poses and the robot, and compensation throughput.

For each robot (SCARA from ``robots/scara.urdf``, UR5, Panda, TALOS torso + left arm) and each
campaign size (10 ... 100 000 poses, up to ``--max-poses``) a simulated campaign (random errors,
20 um noise) is identified with ``model="full"`` and ``model="auto"``: the table gives the fit's
wall time and, from a second run under tracemalloc (which slows allocations, so it is not timed),
the peak of the memory it allocated (the campaign itself excluded).
Then, per robot, ``calib.compensate`` solves a batch of targets on a calibration of 200 poses
(100 with ``--small``): targets per second. With matplotlib installed the times and memory are
also drawn to a PNG.

    python benchmarks/scaling.py                     # 10 ... 20 000 poses, every robot
    python benchmarks/scaling.py --max-poses 100000 --robot panda
    python benchmarks/scaling.py --small             # a quick run (used by the tests)
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

import calib
import calib.identification  # noqa: F401 - loaded before any fit is timed or traced
import calib.identification.selection.choice  # noqa: F401
from calib.model.sampling import sample_joints

REPO = Path(__file__).resolve().parents[1]
ROBOTS = {  # name: load_robot arguments
    "scara": {"urdf": REPO / "robots" / "scara.urdf"},
    "ur5": {"robot": "ur5"},
    "panda": {"robot": "panda"},
    "talos": {"robot": "talos_reduced", "tool": "arm_left_7_link"},
}
SIZES = [10, 30, 100, 300, 1000, 3000, 10_000, 20_000, 50_000, 100_000]
NOISE = 20e-6  # [m]


def load(name: str) -> calib.Robot:
    kw = dict(ROBOTS[name])
    urdf = kw.pop("urdf", None)
    return calib.load_robot(urdf, **kw) if urdf else calib.load_robot(**kw)


def fit_point(robot: calib.Robot, meas: calib.Measurements, model: str) -> dict:
    """Wall time of ``calib.identify``, and in a second, traced run the peak of the memory it
    allocates (tracemalloc: Python objects and numpy arrays; Pinocchio's own small C++ buffers are
    not traced). Tracing slows every allocation, so the time is never taken under it."""
    t = time.perf_counter()
    try:
        result = calib.identify(robot, meas, model=model)
    except calib.CalibError as e:
        return {"seconds": time.perf_counter() - t, "error": f"{type(e).__name__}: {e}"}
    seconds = time.perf_counter() - t
    tracemalloc.start()
    try:
        calib.identify(robot, meas, model=model)
        peak = tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()
    return {"seconds": seconds, "peak_mb": peak, "nfev": int(result.nfev), "rms_after": result.rms_after}


def compensation_rate(robot: calib.Robot, n_targets: int, n_poses: int = 200, seed: int = 0) -> float:
    """Targets per second of ``calib.compensate`` on a calibration of ``n_poses`` simulated poses,
    seeded with the joints the targets were made at (a planner's nominal solution is that close)."""
    meas = calib.simulate(robot, n_poses, errors="random", noise=NOISE, seed=seed)
    with tempfile.TemporaryDirectory() as d:
        calib.save_calibration(Path(d) / "cal", robot, calib.identify(robot, meas, model="full"))
        cal = calib.load_calibration(Path(d) / "cal")
    q = sample_joints(robot, n_targets, np.random.default_rng(seed + 1))
    targets = cal.positions(robot.chain_names, q) + 1e-4  # 0.1 mm away from the calibrated point
    t = time.perf_counter()
    calib.compensate(cal, targets, q_seed=q, joint_names=robot.chain_names)
    return n_targets / (time.perf_counter() - t)


def plot(rows: list[dict], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(11, 4.2))
    for key in sorted({(r["robot"], r["model"]) for r in rows}):
        pts = [r for r in rows if (r["robot"], r["model"]) == key and "error" not in r]
        n = [r["poses"] for r in pts]
        style = "-o" if key[1] == "full" else "--s"
        ax_t.loglog(n, [r["seconds"] for r in pts], style, label=f"{key[0]} {key[1]}", ms=4)
        ax_m.loglog(n, [max(r["peak_mb"], 0.1) for r in pts], style, label=f"{key[0]} {key[1]}", ms=4)
    ax_t.set(xlabel="poses", ylabel="fit time [s]", title="calib.identify")
    ax_m.set(xlabel="poses", ylabel="peak allocated [MB]", title="during the fit (tracemalloc)")
    for ax in (ax_t, ax_m):
        ax.grid(True, which="both", alpha=0.3)
    ax_t.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--max-poses", type=int, default=20_000, help="largest campaign (default 20000)")
    ap.add_argument("--robot", choices=list(ROBOTS), action="append", help="repeatable; default all")
    ap.add_argument("--model", choices=["full", "auto"], action="append", help="repeatable; default both")
    ap.add_argument("--targets", type=int, default=1000, help="compensation targets per robot")
    ap.add_argument("--png", type=Path, default=Path("scaling.png"), help="figure (needs matplotlib)")
    ap.add_argument("--small", action="store_true", help="quick run: SCARA and UR5, 50 poses")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    robots = args.robot or (["scara", "ur5"] if args.small else list(ROBOTS))
    models = args.model or ["full", "auto"]
    sizes = [50] if args.small else [n for n in SIZES if n <= args.max_poses]
    n_targets = 20 if args.small else args.targets

    rows = []
    print(f"{'robot':6s} {'model':5s} {'poses':>7s} {'fit [s]':>9s} {'poses/s':>9s} {'peak [MB]':>9s} "
          f"{'nfev':>5s} {'rms after':>10s}")
    for name in robots:
        robot = load(name)
        for n in sizes:
            meas = calib.simulate(robot, n, errors="random", noise=NOISE, seed=args.seed)
            for model in models:
                r = {"robot": name, "model": model, "poses": n, **fit_point(robot, meas, model)}
                rows.append(r)
                if "error" in r:
                    print(f"{name:6s} {model:5s} {n:7d} {r['seconds']:9.3f}  refused: {r['error'][:90]}")
                    continue
                print(f"{name:6s} {model:5s} {n:7d} {r['seconds']:9.3f} {n / r['seconds']:9.0f} {r['peak_mb']:9.1f} "
                      f"{r['nfev']:5d} {1e6 * r['rms_after']:8.1f} um", flush=True)
    print(f"\n{'robot':6s} {'targets':>7s} {'compensation':>14s}")
    for name in robots:
        rate = compensation_rate(load(name), n_targets, 100 if args.small else 200, args.seed)
        print(f"{name:6s} {n_targets:7d} {rate:8.0f} /s", flush=True)
    if not args.small and plot(rows, args.png):
        print(f"\nwrote {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
