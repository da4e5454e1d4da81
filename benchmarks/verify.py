"""``calib verify``'s goals (issue 25): does a calibration hold on a later check, and if not, what changed.

Simulated (``--seeds``, default 10): a UR10 (example-robot-data, tool ``tool0``, the measured point 0.1 m
off the flange) with 1 mm / 2 mrad errors on every joint (each translation and rotation component),
20 um noise per axis, 150 calibration poses identified with the default (``model="auto"``); then 30 check
poses of the same robot measured from another instrument placement (moved and turned), and the same 30
poses after a 0.2 mrad zero-offset drift of one joint (shoulder_lift, elbow, wrist_1, wrist_2 in turn:
the first joint's offset is the instrument's rotation once its frame is fitted again, the last's a move of
the tool point). Goals: no drift -> ``holds`` on at least 9 of 10; a drift -> ``changed`` 10 of 10, that
joint's zero offset first among the suspects with its offset within 25 %.

Real (``--real``): the shipped laser-tracker series A split by day (fitted 14-16 July 2020, 8 129 rows;
checked 17-18 July, 3 782 rows; the same tracker frame) and FIGAROH's TIAGo sessions (each fitted and
checked on the three others; the mocap frame is fixed to the base); with the instrument fitted again and
with ``same_instrument``. For each, ``rms`` against an independent re-registration of calib's own
prediction (``Calibration.measure``, then a Kabsch fit by SVD written here), and the verdict.

Time: ``calib verify`` on 30 check poses, the whole process (``--runs`` interleaved runs, median;
OPENBLAS_NUM_THREADS=1).

    python benchmarks/verify.py [--seeds 10] [--real] [--runs 5]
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
from laser_tracker import COLUMNS, DATA  # noqa: E402  (the tracker file, as benchmarks/laser_tracker.py reads it)
from scenarios import tiago_sessions  # noqa: E402

DRIFT = 2e-4  # [rad]
DRIFTED = ("shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint")
NOISE = 20e-6  # [m]


def truth(robot, seed: int) -> np.ndarray:
    """1 mm / 2 mrad on every component of every joint's error frame; the point 0.1 m off tool0."""
    rng = np.random.default_rng(seed)
    lay = ParameterLayout.for_robot(robot)
    x = np.zeros(lay.size)
    for k in range(lay.n_joints):
        x[lay.joint_slice(k)] = np.concatenate([1e-3 * rng.standard_normal(3), 2e-3 * rng.standard_normal(3)])
    x[lay.tool_slice()] = [0.02, -0.03, 0.1]
    return x


def drifted(robot, x: np.ndarray, joint: str) -> np.ndarray:
    """``x`` with the zero offset of ``joint`` (rotation about its own axis) moved by :data:`DRIFT`."""
    lay = ParameterLayout.for_robot(robot)
    k = robot.chain_names.index(joint)
    axis = int(np.argmax(np.abs(robot.chain[k].axis)))
    out = x.copy()
    out[lay.joint_slice(k).start + 3 + axis] += DRIFT * np.sign(robot.chain[k].axis[axis])
    return out


def simulated(seed: int, robot) -> dict:
    """One seed: the calibration, the check without and with a drift; what verify says of each."""
    x = truth(robot, seed)
    meas = calib.simulate(robot, 150, errors=x, noise=NOISE, seed=seed)
    result = calib.identify(robot, meas, model="auto")
    cal = calib.Calibration.of(robot, result)
    rng = np.random.default_rng(500 + seed)
    moved = pin.SE3(pin.exp3(rng.uniform(-1, 1, 3)), rng.uniform(-1.5, 1.5, 3))
    joint = DRIFTED[seed % len(DRIFTED)]
    out = {"joint": joint}
    for name, errors in (("none", x), ("drift", drifted(robot, x, joint))):
        check = calib.simulate(robot, 30, errors=errors, noise=NOISE, seed=1000 + seed, instrument_T_base=moved)
        t = time.perf_counter()
        v = calib.verify(cal, check)
        out[name] = (v, time.perf_counter() - t)
    return out


def report_simulated(seeds: int) -> None:
    robot = calib.load_robot(robot="ur10", tool="tool0")
    print(f"UR10, 1 mm / 2 mrad joint errors, {1e6 * NOISE:g} um noise, 150 calibration poses (default model), 30 "
          "check poses from a moved instrument; a 0.2 mrad zero-offset drift of one joint")
    print(f"{'seed':>4s} {'no drift: verdict, rms / expected [um], p':42s} {'drift: joint':22s} "
          f"{'verdict, rms [um], first suspect (offset [mrad])':52s}")
    alarms = found = first = within = 0
    for seed in range(seeds):
        r = simulated(seed, robot)
        v0, v1 = r["none"][0], r["drift"][0]
        alarms += v0.verdict == "changed"
        found += v1.verdict == "changed"
        s = v1.suspects[0] if v1.suspects else None
        zero = s is not None and s.joint == r["joint"] and s.zero_offset
        first += zero
        within += zero and abs(abs(s.offset) - DRIFT) <= 0.25 * DRIFT
        sus = "-" if s is None else f"{s.parameter} ({1e3 * s.offset:+.3f})"
        print(f"{seed:4d} {v0.verdict:8s} {1e6 * v0.rms:6.1f} / {1e6 * v0.expected.rms:5.1f}  p {v0.p_value:8.3g}"
              f"{'':9s} {r['joint']:22s} {v1.verdict:8s} {1e6 * v1.rms:6.1f}  {sus}")
    print(f"no drift: {seeds - alarms} of {seeds} hold ({alarms} false alarm(s); goal at most 1 in 10); drift: "
          f"changed {found} of {seeds}, the drifted joint's zero offset first {first} of {seeds}, its offset within "
          f"25 % {within} of {seeds} (goals 10 of 10)")


def kabsch_rms(p: np.ndarray, q: np.ndarray) -> float:
    """RMS of the 3-D distance after the rigid fit of ``p`` onto ``q`` (N x 3), by SVD (Kabsch)."""
    cp, cq = p.mean(axis=0), q.mean(axis=0)
    U, _, Vt = np.linalg.svd((p - cp).T @ (q - cq))
    R = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    return float(np.sqrt(np.mean(np.sum(((p - cp) @ R.T + cq - q) ** 2, axis=1))))


def real_case(label: str, robot, train, check) -> None:
    result = calib.identify(robot, train, model="auto")
    cal = calib.Calibration.of(robot, result)
    p = cal.measure(check.joint_names, check.q, payload=check.payload)[0][:, 0]
    independent = kabsch_rms(p, np.asarray(check.points))
    for same in (False, True):
        t = time.perf_counter()
        v = calib.verify(cal, check, same_instrument=same)
        dt = time.perf_counter() - t
        ratio = f"rms / Kabsch {v.rms / independent:.4f}" if not same else f"{'':19s}"
        sus = "" if not v.suspects else f"; first suspect {v.suspects[0].parameter} {1e3 * v.suspects[0].offset:+.3f}"
        print(f"  {label:28s} {'same frame' if same else 'fitted':10s} rms {1e3 * v.rms:7.4f} mm, expected "
              f"{1e3 * v.expected.rms:7.4f} (model error {1e3 * v.expected.model_error:.4f}), {ratio}, "
              f"{v.verdict} (p {v.p_value:.2g}, {dt:.2f} s){sus}")


def report_real(tmp: Path) -> None:
    print("\nreal data: rms against an independent Kabsch re-registration of calib's prediction (goal within 2 %)")
    robot = calib.load_robot(robot="ur10", tool="tool0")
    lines = DATA.read_text(encoding="utf-8").splitlines()
    early = [ln for ln in lines[1:] if ln[:8] in ("20200714", "20200715", "20200716")]
    late = [ln for ln in lines[1:] if ln[:8] in ("20200717", "20200718")]
    options = dict(robot=robot, units="mm", angles="deg", joint_angles="rad", euler="XYZ", columns=COLUMNS)
    parts = []
    for name, rows in (("early", early), ("late", late)):
        (tmp / f"{name}.csv").write_text("\n".join([lines[0], *rows]) + "\n", encoding="utf-8")
        m = calib.load_measurements(tmp / f"{name}.csv", **options)
        parts.append(calib.Measurements(q=m.q, joint_names=m.joint_names, position=m.points))
    real_case(f"tracker 14-16 -> 17-18 July ({len(parts[0])} -> {len(parts[1])})", robot, *parts)
    robot, sessions = tiago_sessions(tmp)
    for a, train in sessions.items():
        for b, check in sessions.items():
            if a != b:
                real_case(f"TIAGo {a} -> {b}", robot, train, check)


def whole_process(tmp: Path, runs: int) -> None:
    robot = calib.load_robot(robot="ur10", tool="tool0")
    x = truth(robot, 0)
    calib.save_measurements(tmp / "cal.npz", calib.simulate(robot, 150, errors=x, noise=NOISE, seed=0))
    calib.save_measurements(tmp / "check.npz", calib.simulate(robot, 30, errors=x, noise=NOISE, seed=1))
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    cli = [sys.executable, "-m", "calib.cli"]
    subprocess.run([*cli, "identify", "--robot", "ur10", "--tool", "tool0", "--data", str(tmp / "cal.npz"), "--out",
                    str(tmp / "cal")], env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        subprocess.run([*cli, "verify", "--calibration", str(tmp / "cal"), "--data", str(tmp / "check.npz"), "--out",
                        str(tmp / "ver"), "--force"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - t)
    print(f"\ncalib verify, 30 check poses, whole process: median {statistics.median(times):.3f} s, min "
          f"{min(times):.3f} s over {runs} runs (goal under 0.5 s; load average {os.getloadavg()[0]:.2f})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--real", action="store_true", help="also the real data (series A by day, the TIAGo sessions)")
    ap.add_argument("--runs", type=int, default=5, help="whole-process runs of calib verify (0: none)")
    args = ap.parse_args(argv)
    report_simulated(args.seeds)
    with tempfile.TemporaryDirectory() as d:
        if args.real:
            report_real(Path(d))
        if args.runs:
            whole_process(Path(d), args.runs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
