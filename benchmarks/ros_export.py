"""The UR kinematics file through xacro, on every UR type of ur_description (data/ur-description).

Per type: expand ``ur.urdf.xacro`` (PyPI's xacro, as ROS does), simulate a campaign on it (1 mm /
1 mrad errors on every joint, the instrument 2 m away, ``--noise`` per axis), ``calib identify`` it
(the default model choice), ``calib export --format ur-kinematics``, expand the xacro again with the
exported file and compare, at ``--configs`` random configurations:

- ``file vs urdf``: tool0 of the re-expanded xacro against the calibrated URDF's (largest distance
  [m] and rotation [rad]): what the file loses (nothing: the goal is 1e-9);
- ``nominal``: tool0 of the nominal xacro against the calibrated URDF's [mm]: what the file changes;
- ``truth``: the measured point of the simulated real robot against the re-expanded xacro's tool0
  carrying result.json's measured point, seen from result.json's ``instrument_T_base`` (the static
  transform of docs/ros.md), in the instrument frame (RMS and max [um]): the accuracy a ROS user gets
  from the file at configurations the campaign did not measure. (In the robot base frame alone the
  truth's joint-1 error is the instrument's by the gauge, docs/error-model.md: not comparable.)

Needs the test extra (xacro). ``--small``: two types, 30 poses.

    python benchmarks/ros_export.py [--types ur10,ur5e] [--poses 60] [--noise 2e-5] [--configs 200] [--small]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import calib
from calib.cli.entry import main as calib_main
from calib.model.evaluator import KinematicEvaluator
from calib.model.sampling import sample_joints

DESCRIPTION = Path(__file__).resolve().parents[1] / "data" / "ur-description"


def frames(robot: calib.Robot, names, qv, link: str = "tool0") -> list[pin.SE3]:
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId(link, pin.FrameType.BODY)
    out = []
    for q in robot.configurations(names, qv):
        pin.forwardKinematics(model, data, q)
        out.append(pin.updateFramePlacement(model, data, fid).copy())
    return out


def one_type(xacro, root: Path, work: Path, ur_type: str, args) -> str:
    """The table row of one UR type."""
    def expand(kinematics=None):
        m = {"ur_type": ur_type, "name": "ur", **({"kinematics_params": str(kinematics)} if kinematics else {})}
        return xacro.process(str(root / "urdf" / "ur.urdf.xacro"), mappings=m)

    t0 = time.perf_counter()
    (work / f"{ur_type}.urdf").write_text(expand())
    t_xacro = time.perf_counter() - t0
    robot = calib.load_robot(work / f"{ur_type}.urdf", tool="tool0")
    meas = calib.simulate(robot, args.poses, errors="random", noise=args.noise, seed=args.seed)
    result = calib.identify(robot, meas)
    folder = calib.save_calibration(work / f"{ur_type}-cal", robot, result, force=True)
    out = work / f"{ur_type}.yaml"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert calib_main(["export", "--calibration", str(folder), "--format", "ur-kinematics", "--out", str(out),
                           "--force"]) == 0
    again = calib.load_robot(expand(out), tool="tool0")
    target = calib.load_robot(folder / "calibrated.urdf", tool="tool0")
    names = robot.chain_names
    qv = sample_joints(robot, args.configs, np.random.default_rng(args.seed + 1))
    a, b, c = frames(again, names, qv), frames(target, names, qv), frames(robot, names, qv)
    dt = max(np.linalg.norm(x.translation - y.translation) for x, y in zip(a, b, strict=True))
    dr = max(np.linalg.norm(pin.log3(x.rotation.T @ y.rotation)) for x, y in zip(a, b, strict=True))
    dn = max(np.linalg.norm(x.translation - y.translation) for x, y in zip(c, b, strict=True))
    truth = KinematicEvaluator(robot)
    truth.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
    p_true = truth.positions(robot.configurations(names, qv))
    T = result.instrument_T_base_se3()
    p_file = np.array([(T * M).act(result.tool_offset()) for M in a])
    e = np.linalg.norm(p_true - p_file, axis=1) * 1e6
    return (f"{ur_type:6s} {args.poses:5d} {result.model:9s} {result.rms_after * 1e6:10.2f} {dt:12.2e} {dr:12.2e} "
            f"{dn * 1e3:9.2f} {np.sqrt(np.mean(e**2)):9.1f} {e.max():9.1f} {t_xacro:8.3f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--types", help="comma-separated UR types (default: every one of config/)")
    ap.add_argument("--poses", type=int, default=60)
    ap.add_argument("--noise", type=float, default=2e-5, help="instrument noise per axis [m]")
    ap.add_argument("--configs", type=int, default=200, help="random configurations compared")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--small", action="store_true", help="ur10 and ur5e, 30 poses, 20 configurations")
    args = ap.parse_args(argv)
    try:
        import xacro
    except ImportError:
        print("xacro is not installed (pip install -e '.[test]'); nothing measured")
        return 0
    types = sorted(p.name for p in (DESCRIPTION / "config").iterdir() if (p / "default_kinematics.yaml").is_file())
    if args.small:
        types, args.poses, args.configs = ["ur10", "ur5e"], 30, 20
    elif args.types:
        types = args.types.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ur_description"
        shutil.copytree(DESCRIPTION, root)
        for f in root.rglob("*.xacro"):  # no ROS: $(find ur_description) is the copy's own path
            f.write_text(f.read_text().replace("$(find ur_description)", str(root)))
        print(f"noise {args.noise * 1e6:g} um per axis, {args.configs} configurations compared")
        print(f"{'type':6s} {'poses':>5s} {'model':9s} {'rms [um]':>10s} {'file-urdf m':>12s} {'file-urdf rad':>12s} "
              f"{'nom. [mm]':>9s} {'truth rms':>9s} {'max [um]':>9s} {'xacro s':>8s}")
        for t in types:
            print(one_type(xacro, root, Path(tmp), t, args), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
