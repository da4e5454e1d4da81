"""Regression harness: every output of the regression scenarios, to compare two versions of calib.

Runs the command line (in process) and the public API on the scenarios below and records what a
user gets: the printed summaries, ``result.json``, ``calibrated.urdf``, the compensated commands,
the plan, the exports and held-out predictions of the shipped real data. A change that must not
change behaviour (a move, a refactoring) keeps every one of them bit-identical; a change that does
is read against them.

    python benchmarks/regression.py --out before.json            # record
    python benchmarks/regression.py --compare before.json        # record again and compare

Scenarios: SCARA (seed grid), UR5, Panda, UR10 with compliance under payloads, multi-marker, pose,
sessions, per-measurement weights, fixed points (the shipped ball-in-socket data), outliers (with
``--drop-outliers`` and with a robust loss), a narrow TALOS campaign, the real UR10 camera and
laser-tracker data. Only the public API (``calib.*``) and ``calib.cli.main`` are used, so that the
harness runs unchanged on any version that keeps them.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import calib
from calib.cli.entry import main as cli

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
TRACKER_COLUMNS = {"x": "measurement_x", "y": "measurement_y", "z": "measurement_z",
                   "rx": "measurement_rx", "ry": "measurement_ry", "rz": "measurement_rz"}


def run(tmp: Path, *argv: str) -> dict:
    """``calib argv`` in process: exit code and printed text (the temporary folder written <tmp>)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli([str(a) for a in argv])
    clean = lambda s: s.replace(str(tmp), "<tmp>")  # noqa: E731
    return {"argv": clean(" ".join(map(str, argv))), "rc": rc, "stdout": clean(out.getvalue()),
            "stderr": "\n".join(line for line in clean(err.getvalue()).splitlines() if " s]" not in line)}


def folder(path: Path) -> dict:
    """Every text file calib wrote in a calibration or report folder (the manifest excepted)."""
    out = {}
    for p in sorted(path.rglob("*")):
        if p.is_file() and p.suffix in (".json", ".urdf", ".csv", ".yaml", ".txt") and p.name != "calib-manifest.json":
            out[p.name] = json.loads(p.read_text()) if p.suffix == ".json" else p.read_text()
    return out


def arrays(path: Path) -> dict:
    """The arrays of an ``.npz`` calib wrote, as lists."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k].tolist() for k in sorted(z.files)}


def campaign(robot, n: int, seed: int, *, n_markers: int = 1, pose: bool = False, noise: float = 2e-5,
             sessions: int = 0) -> calib.Measurements:
    """A simulated campaign with public names only: 1 mm / 1 mrad joint errors, markers within 5 cm,
    an instrument 2 m away; ``sessions`` > 0 deals the poses to that many instrument frames."""
    rng = np.random.default_rng(seed)
    ev = calib.KinematicEvaluator(robot, tool_rotation=pose, n_markers=n_markers)
    lay = ev.layout
    x = np.zeros(lay.size)
    for k in range(lay.n_joints):
        x[lay.joint_slice(k)] = np.concatenate([1e-3 * rng.standard_normal(3), 1e-3 * rng.standard_normal(3)])
    for m in range(n_markers):
        x[lay.marker_slice(m)] = rng.uniform(-0.05, 0.05, 3)
    lo, hi = robot.joint_limits(robot.chain_names)
    qv = rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), size=(n, len(lo)))
    Q = robot.configurations(robot.chain_names, qv)
    frames = [frame(rng) for _ in range(max(sessions, 1))]
    label = np.arange(n) % max(sessions, 1)
    p = np.empty((n, n_markers, 3))
    R = np.empty((n, 3, 3))
    for s, T in enumerate(frames):
        ev.set_parameters(x, T)
        ps, Rs, _, _ = ev.measure(Q[label == s], jacobian=False)
        p[label == s] = ps
        if pose:
            R[label == s] = Rs
    p = p + noise * rng.standard_normal(p.shape)
    names = tuple(robot.chain_names)
    extra = {"session": np.array([f"s{k}" for k in label])} if sessions else {}
    if pose:
        T = np.tile(np.eye(4), (n, 1, 1))
        T[:, :3, :3], T[:, :3, 3] = R, p[:, 0]
        return calib.Measurements(q=qv, joint_names=names, pose=T, **extra)
    if n_markers > 1:
        p[::4, 1] = np.nan
        return calib.Measurements(q=qv, joint_names=names, position=p, **extra)
    return calib.Measurements(q=qv, joint_names=names, position=p[:, 0], **extra)


def frame(rng):
    import pinocchio as pin

    axis = rng.standard_normal(3)
    t = rng.standard_normal(3)
    return pin.SE3(pin.exp3(rng.uniform(-np.pi, np.pi) * axis / np.linalg.norm(axis)), 2.0 * t / np.linalg.norm(t))


def identify(tmp: Path, name: str, data: Path, *robot_args: str, extra: tuple = ()) -> dict:
    out = tmp / name
    rec = {"identify": run(tmp, "identify", *robot_args, "--data", data, "--out", out, *extra)}
    if out.is_dir():
        rec["files"] = folder(out)
    return rec


def held_out(robot, cal_dir: Path, test: calib.Measurements) -> list:
    cal = calib.load_calibration(cal_dir)
    p, R = cal.measure(test.joint_names, test.q)
    return [p.tolist(), None if R is None else R.tolist()]


def scenarios(tmp: Path) -> dict:
    rec = {}
    scara = ROOT / "robots" / "scara.urdf"
    # SCARA: the seed campaign, identify, compensate, plan
    m = tmp / "scara.npz"
    r = {"simulate": run(tmp, "simulate", "--urdf", scara, "--errors", "seed", "--grid", "6x6x1", "--noise", "2e-5",
                         "--seed", "1", "--out", m)}
    r.update(identify(tmp, "scara", m, "--urdf", scara))
    targets = tmp / "targets.npz"
    np.savez(targets, position=np.array([[0.4, 0.1, 0.0], [0.3, -0.2, 0.0], [0.5, 0.2, -0.05]]))
    r["compensate"] = run(tmp, "compensate", "--calibration", tmp / "scara", "--targets", targets, "--out",
                          tmp / "cmd.npz")
    if (tmp / "cmd.npz").exists():
        r["commands"] = arrays(tmp / "cmd.npz")
    r["plan"] = run(tmp, "plan", "--urdf", scara, "--poses", "12", "--noise", "2e-5", "--candidates", "2000",
                    "--out", tmp / "plan.npz")
    if (tmp / "plan.npz").exists():
        r["plan_arrays"] = arrays(tmp / "plan.npz")
    r["export"] = run(tmp, "export", "--calibration", tmp / "scara", "--format", "joint-origins", "--out",
                      tmp / "scara.yaml")
    if (tmp / "scara.yaml").exists():
        r["joint_origins"] = (tmp / "scara.yaml").read_text()
    rec["scara"] = r
    # UR5 and Panda: random poses, 20 um
    for name, n, seed in (("ur5", 60, 1), ("panda", 80, 2)):
        m = tmp / f"{name}.npz"
        r = {"simulate": run(tmp, "simulate", "--robot", name, "--poses", n, "--noise", "2e-5", "--seed", seed,
                             "--out", m)}
        r.update(identify(tmp, name, m, "--robot", name))
        rec[name] = r
    # UR10 with compliance under 0-5 kg payloads: the default's terms choice
    m = tmp / "ur10terms.npz"
    r = {"simulate": run(tmp, "simulate", "--robot", "ur10", "--poses", "120", "--noise", "2e-5", "--seed", "3",
                         "--compliance", "shoulder_lift_joint=2e-6,elbow_joint=3e-6", "--payload-range", "0,5",
                         "--out", m)}
    r.update(identify(tmp, "ur10terms", m, "--robot", "ur10"))
    rec["ur10_terms"] = r
    ur5 = calib.load_robot(robot="ur5")
    for name, meas, extra in (
        ("markers", campaign(ur5, 50, 3, n_markers=2), ()),
        ("pose", campaign(ur5, 50, 4, pose=True), ()),
        ("sessions", campaign(ur5, 60, 5, sessions=3), ()),
    ):
        m = tmp / f"{name}.npz"
        calib.save_measurements(m, meas)
        rec[name] = identify(tmp, name, m, "--robot", "ur5", extra=extra)
    # per-measurement weights: a std per row, two noise levels
    meas = campaign(ur5, 50, 6)
    std = np.where(np.arange(50)[:, None] % 2 == 0, 2e-5, 1e-4) * np.ones((50, 3))
    rng = np.random.default_rng(60)
    pos = meas.position + std * rng.standard_normal(std.shape)
    m = tmp / "weights.npz"
    calib.save_measurements(m, calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=pos,
                                                  extras={"position_std": std}))
    rec["weights"] = identify(tmp, "weights", m, "--robot", "ur5")
    # outliers: five poses 5 mm off
    meas = campaign(ur5, 60, 7)
    pos = meas.position.copy()
    pos[[3, 17, 29, 41, 55]] += 5e-3
    m = tmp / "outliers.npz"
    calib.save_measurements(m, calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=pos))
    rec["outliers_drop"] = identify(tmp, "outliers_drop", m, "--robot", "ur5", extra=("--drop-outliers",))
    rec["outliers_soft_l1"] = identify(tmp, "outliers_soft", m, "--robot", "ur5", extra=("--loss", "soft_l1"))
    # fixed points: the shipped Panda ball-in-socket data
    socket = DATA / "panda-ball-socket"
    m = tmp / "sockets.npz"
    r = {"sockets": run(tmp, "sockets", "--urdf", socket / "panda.urdf", "--tool", "panda_link8", socket,
                        "--out", m)}
    if m.exists():
        r.update(identify(tmp, "sockets", m, "--urdf", socket / "panda.urdf", "--tool", "panda_link8"))
    rec["fixed_points"] = r
    # a narrow humanoid campaign: TALOS torso and arm, +-0.25 rad, 0.5 mm noise, a transmission error
    talos = calib.load_robot(robot="talos_reduced", tool="gripper_left_base_link")
    meas = calib.simulate(talos, 83, errors="random", noise=5e-4, seed=0, joint_span=0.25, transmission=2e-3,
                          rotation_error=2e-3)
    train = meas.subset(np.arange(43))
    m = tmp / "talos.npz"
    calib.save_measurements(m, train)
    r = identify(tmp, "talos", m, "--robot", "talos_reduced", "--tool", "gripper_left_base_link")
    if (tmp / "talos").is_dir():
        r["held_out"] = held_out(talos, tmp / "talos", meas.subset(np.arange(43, 83)))
    rec["narrow_talos"] = r
    # the real UR10 camera data, as shipped
    cam = DATA / "ur10-camera"
    rec["camera"] = identify(tmp, "camera", cam / "calibration.csv", "--urdf", cam / "ur10_robot.urdf",
                             "--tool", "wrist_3_link")
    # the real laser tracker: every 27th row (442 poses), pose data
    ur10 = calib.load_robot(robot="ur10", tool="tool0")
    meas = calib.load_measurements(DATA / "ur10-laser-tracker" / "measurements_grid.csv", robot=ur10, units="mm",
                                   angles="deg", joint_angles="rad", euler="XYZ", columns=TRACKER_COLUMNS)
    m = tmp / "tracker.npz"
    calib.save_measurements(m, meas.subset(np.arange(0, len(meas), 27)))
    r = identify(tmp, "tracker", m, "--robot", "ur10", "--tool", "tool0")
    if (tmp / "tracker").is_dir():
        r["held_out"] = held_out(ur10, tmp / "tracker", meas.subset(np.arange(13, len(meas), 270)))
    rec["tracker"] = r
    return rec


def differences(a, b, path="") -> list[str]:
    """Where two records differ (exactly: floats bit for bit, text character for character)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}/{k}: only in {'before' if k in a else 'after'}" for k in sorted(set(a) ^ set(b))]
        for k in sorted(set(a) & set(b)):
            out += differences(a[k], b[k], f"{path}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} -> {len(b)}"]
        out = []
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            out += differences(x, y, f"{path}[{i}]")
        return out[:5]
    if isinstance(a, float) and isinstance(b, float) and (a == b or (math.isnan(a) and math.isnan(b))):
        return []
    if a != b:
        if isinstance(a, str) and isinstance(b, str):
            la, lb = a.splitlines(), b.splitlines()
            k = next((i for i, (x, y) in enumerate(zip(la, lb, strict=False)) if x != y), min(len(la), len(lb)))
            return [f"{path}: line {k + 1}: {la[k] if k < len(la) else '<end>'!r} -> "
                    f"{lb[k] if k < len(lb) else '<end>'!r}"]
        return [f"{path}: {a!r} -> {b!r}"]
    return []


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="write the record (JSON)")
    ap.add_argument("--compare", help="a record to compare with: prints every difference, exit 1 if any")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        rec = scenarios(Path(tmp))
    print(f"{len(rec)} scenarios in {time.perf_counter() - t0:.1f} s")
    if args.out:
        Path(args.out).write_text(json.dumps(rec, indent=1, sort_keys=True))
    if args.compare:
        before = json.loads(Path(args.compare).read_text())
        diff = differences(before, json.loads(json.dumps(rec)))
        for line in diff:
            print(line)
        print(f"{len(diff)} difference(s)" if diff else "identical")
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
