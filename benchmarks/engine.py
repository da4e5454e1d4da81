"""The engine's goals (issue 17): a measured point on the last joint's axis, whole-process times,
the default against one full fit, and the evaluations per fit.

Campaigns (written to ``--work``, default a temporary folder):

- ``flat``: Panda, the measured point 0.1 m along ``panda_hand``'s z axis (on joint 7's axis: the
  joint's tilt and its shift across the axis are one motion), joint errors of about 1 mm and 2 mrad,
  the instrument 1.2 m away and turned 0.7 rad, 20 um noise, ``--poses`` poses (default 5000);
- ``panda``: ``calib simulate --robot panda --errors random --poses 5000 --noise 20e-6 --seed 0``;
- ``tracker``: ``--tracker-rows`` random rows (seed 0, default 442) of the real laser-tracker file,
  as ``calib identify`` reads it (pose data).

For each, ``--pairs`` interleaved whole-process runs of ``calib identify`` with ``--model full``
and with the default (and the default with ``--terms none``), the median wall time and the
default/full ratio pair by pair; then, in-process, the model evaluations of every least-squares fit
of the default and of ``--model full``.

    python benchmarks/engine.py [--pairs 10] [--poses 5000] [--tracker-rows 442] [--cases flat,panda,tracker]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import calib
from calib.model.layout import ParameterLayout

sys.path.insert(0, str(Path(__file__).resolve().parent))
from laser_tracker import COLUMNS  # noqa: E402  (the tracker file's columns, as benchmarks/laser_tracker.py maps them)
from laser_tracker import DATA as TRACKER  # noqa: E402


def flat_campaign(n: int) -> tuple[calib.Robot, calib.Measurements]:
    """The Panda campaign with the measured point on joint 7's axis (module docstring)."""
    robot = calib.load_robot(robot="panda", tool="panda_hand")
    rng = np.random.default_rng(0)
    lay = ParameterLayout.for_robot(robot)
    x = np.zeros(lay.size)
    for k in range(lay.n_joints):
        x[lay.joint_slice(k)] = np.concatenate([1e-3 * rng.standard_normal(3), 2e-3 * rng.standard_normal(3)])
    x[lay.tool_slice()] = [0.0, 0.0, 0.1]
    T = pin.SE3(pin.exp3(0.7 * np.array([0.6, 0.0, 0.8])), np.array([1.2, 0.0, 0.0]))
    return robot, calib.simulate(robot, n, errors=x, noise=20e-6, seed=1, instrument_T_base=T)


def cases(work: Path, args) -> dict[str, list[str]]:
    """Per case, the ``calib identify`` arguments (data written to ``work``)."""
    out = {}
    if "flat" in args.cases:
        _, meas = flat_campaign(args.poses)
        calib.save_measurements(work / "flat.npz", meas)
        out["flat"] = ["--robot", "panda", "--tool", "panda_hand", "--data", str(work / "flat.npz")]
    if "panda" in args.cases:
        robot = calib.load_robot(robot="panda")
        calib.save_measurements(work / "panda.npz", calib.simulate(robot, 5000, errors="random", noise=20e-6, seed=0))
        out["panda"] = ["--robot", "panda", "--data", str(work / "panda.npz")]
    if "tracker" in args.cases:
        lines = TRACKER.read_text(encoding="utf-8").splitlines()
        rows = np.sort(np.random.default_rng(0).choice(len(lines) - 1, args.tracker_rows, replace=False)) + 1
        (work / "tracker.csv").write_text("\n".join([lines[0]] + [lines[i] for i in rows]) + "\n", encoding="utf-8")
        (work / "tracker.map").write_text("".join(f"{k} = {v}\n" for k, v in COLUMNS.items()), encoding="utf-8")
        out["tracker"] = ["--robot", "ur10", "--tool", "tool0", "--data", str(work / "tracker.csv"), "--units", "mm",
                          "--angles", "deg", "--joint-angles", "rad", "--euler", "XYZ", "--columns",
                          str(work / "tracker.map")]
    return out


def whole_process(args_: list[str], work: Path, pairs: int) -> dict[str, list[float]]:
    """Interleaved wall times [s] of ``calib identify`` with --model full, the default, and the
    default with --terms none."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    runs = {"full": ["--model", "full"], "default": [], "default, --terms none": ["--terms", "none"]}
    out: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(pairs):
        for name, extra in runs.items():
            cmd = [sys.executable, "-m", "calib.cli", "identify", *args_, "--out", str(work / "out"), "--force", *extra]
            t = time.perf_counter()
            subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
            out[name].append(time.perf_counter() - t)
    return out


def evaluations(args_: list[str], model: str) -> list[int]:
    """Model evaluations of every least-squares fit of ``calib identify`` (in-process)."""
    import calib.identification.problem as problem_module

    calls: list[int] = []
    fit = problem_module.AssembledProblem.fit

    def counted(self, *a, **k):
        n0 = self.n_evaluations
        x = fit(self, *a, **k)
        calls.append(self.n_evaluations - n0)
        return x

    problem_module.AssembledProblem.fit = counted
    try:
        from calib.cli.entry import main

        with tempfile.TemporaryDirectory() as d, open(os.devnull, "w") as null:
            stdout, stderr = sys.stdout, sys.stderr
            sys.stdout = sys.stderr = null
            try:
                main(["identify", *args_, "--out", str(Path(d) / "o"), "--model", model])
            finally:
                sys.stdout, sys.stderr = stdout, stderr
    finally:
        problem_module.AssembledProblem.fit = fit
    return calls


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=10, help="interleaved whole-process runs (default 10)")
    ap.add_argument("--poses", type=int, default=5000, help="poses of the flat campaign (default 5000)")
    ap.add_argument("--tracker-rows", type=int, default=442, help="rows of the laser-tracker file (default 442)")
    ap.add_argument("--cases", default="flat,panda,tracker")
    ap.add_argument("--work", type=Path, default=None, help="folder for the campaigns (default: a temporary one)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        print(f"whole process, {args.pairs} interleaved runs each, OPENBLAS_NUM_THREADS=1 "
              f"(load average {os.getloadavg()[0]:.2f})")
        print(f"{'case':8s} {'full [s]':>9s} {'default [s]':>12s} {'default/full':>13s} {'--terms none [s]':>17s} "
              f"{'/full':>6s}   evaluations per fit: default | full")
        for name, a in cases(work, args).items():
            t = whole_process(a, work, args.pairs)
            ratio = [d / f for d, f in zip(t["default"], t["full"], strict=True)]
            ratio_none = [d / f for d, f in zip(t["default, --terms none"], t["full"], strict=True)]
            ev_default, ev_full = evaluations(a, "auto"), evaluations(a, "full")
            print(f"{name:8s} {statistics.median(t['full']):9.3f} {statistics.median(t['default']):12.3f} "
                  f"{statistics.median(ratio):13.2f} {statistics.median(t['default, --terms none']):17.3f} "
                  f"{statistics.median(ratio_none):6.2f}   {ev_default} | {ev_full}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
