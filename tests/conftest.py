"""Shared fixtures: robots loaded once per session, the true robot of a simulated campaign."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import calib
from calib.model.sampling import sample_joints
from calib.simulation.campaigns import random_errors, random_instrument

#: A 3-joint arm whose middle joint is continuous (Pinocchio: nq = 2, (cos, sin)) and whose last
#: joint's axis is not a coordinate axis (Pinocchio: JointModelRevoluteUnaligned). The axes and
#: origins are deliberately not aligned with each other so that no Jacobian column is trivial.
CONTINUOUS_URDF = """<?xml version="1.0"?>
<robot name="arm3c">
  <link name="base"/>
  <link name="l1"/>
  <link name="l2"/>
  <link name="l3"/>
  <link name="tip"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0.01 -0.02 0.3" rpy="0 0 0.2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="1"/>
  </joint>
  <joint name="j2" type="{j2_type}">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0.0 0.1" rpy="0.3 0 0"/>
    <axis xyz="0 1 0"/>
    {j2_limit}
  </joint>
  <joint name="j3" type="revolute">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0.35 0.02 0.0" rpy="0 0.1 0"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-2.0" upper="2.0" effort="10" velocity="1"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="l3"/><child link="tip"/>
    <origin xyz="0.25 0 0.03" rpy="0 0 0"/>
  </joint>
</robot>
"""


def arm_urdf(continuous: bool = True) -> str:
    """The test arm, its middle joint continuous or (same geometry) revolute with +-pi limits."""
    if continuous:
        return CONTINUOUS_URDF.format(j2_type="continuous", j2_limit="")
    return CONTINUOUS_URDF.format(
        j2_type="revolute", j2_limit='<limit lower="-3.14159" upper="3.14159" effort="10" velocity="1"/>'
    )

#: the repository (the tests read its data/, docs/ and benchmarks/)
ROOT = Path(__file__).resolve().parents[1]
#: the benchmark scripts (benchmarks/*.py)
BENCHMARKS = ROOT / "benchmarks"


def benchmark(name: str):
    """The benchmark script ``benchmarks/<name>.py`` as a module (loaded once; the folder is put on
    sys.path so that a script imports its neighbours, as when it is run)."""
    key = f"bench_{name}"
    if key not in sys.modules:
        if str(BENCHMARKS) not in sys.path:
            sys.path.append(str(BENCHMARKS))
        spec = importlib.util.spec_from_file_location(key, BENCHMARKS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[key] = module
        spec.loader.exec_module(module)
    return sys.modules[key]


@pytest.fixture(scope="session")
def scara() -> calib.Robot:
    return calib.load_robot(robot="scara")


@pytest.fixture(scope="session")
def ur5() -> calib.Robot:
    return calib.load_robot(robot="ur5")


@pytest.fixture(scope="session")
def panda() -> calib.Robot:
    return calib.load_robot(robot="panda")


@pytest.fixture(scope="session")
def arm_continuous(tmp_path_factory) -> calib.Robot:
    path = tmp_path_factory.mktemp("arm") / "arm3c.urdf"
    path.write_text(arm_urdf(continuous=True))
    return calib.load_robot(path)


@pytest.fixture(scope="session")
def robots(scara, ur5, panda, arm_continuous) -> dict[str, calib.Robot]:
    return {"scara": scara, "ur5": ur5, "panda": panda, "arm_continuous": arm_continuous}


def true_evaluator(robot: calib.Robot, meas: calib.Measurements) -> calib.KinematicEvaluator:
    """The simulated real robot of a campaign: its true errors and true instrument frame."""
    ev = calib.KinematicEvaluator(robot)
    ev.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
    return ev


def true_positions(robot: calib.Robot, meas: calib.Measurements, qv: np.ndarray) -> np.ndarray:
    """Measured point of the true robot in the instrument frame at chain joint values qv (N x n)."""
    return true_evaluator(robot, meas).positions(robot.configurations(robot.chain_names, qv))


def planning_campaign(robot: calib.Robot, q: np.ndarray, seed: int, tool: np.ndarray, noise: float):
    """A simulated real robot for the planning tests (random 1 mm / 1 mrad joint errors, the marker
    at ``tool``, an instrument 2 m away and rotated) measured at chain joint values q with ``noise``
    [m]: its evaluator and the campaign."""
    rng = np.random.default_rng(1000 + seed)
    x = random_errors(robot, rng)
    x[calib.ParameterLayout.for_robot(robot).tool_slice()] = tool
    truth = calib.KinematicEvaluator(robot)
    truth.set_parameters(x, random_instrument(rng))
    p = truth.positions(robot.configurations(robot.chain_names, q))
    p = p + noise * rng.standard_normal(p.shape)
    return truth, calib.Measurements(q=q, joint_names=tuple(robot.chain_names), position=p)


def held_out_rms(robot: calib.Robot, truth, result: calib.CalibrationResult, q: np.ndarray) -> float:
    """RMS distance [m] between the identified model (no URDF) and the true robot ``truth`` at chain
    joint values q."""
    Q = robot.configurations(robot.chain_names, q)
    e = calib.calibration.identified_evaluator(robot, result).positions(Q) - truth.positions(Q)
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def identified_positions(robot: calib.Robot, result: calib.CalibrationResult, qv: np.ndarray) -> np.ndarray:
    """Prediction of the identified model (Python API, no URDF) at chain joint values qv."""
    ev = calib.calibration.identified_evaluator(robot, result)
    return ev.positions(robot.configurations(robot.chain_names, qv))


def held_out_joints(robot: calib.Robot, n: int, seed: int) -> np.ndarray:
    """Random chain joint values within the limits, independent of any simulated campaign."""
    return sample_joints(robot, n, np.random.default_rng(10_000 + seed))


def scara_held_out(robot: calib.Robot, n: int, seed: int) -> np.ndarray:
    """SCARA held-out configurations at the quill height of the 6x6x1 grid (mid-range, -0.1 m):
    the grid never moves the quill, so its direction is not calibrated."""
    qv = held_out_joints(robot, n, seed)
    qv[:, robot.chain_names.index("joint3")] = -0.1
    return qv


def snapshot(folder) -> dict[str, bytes]:
    """Every file under folder (recursively, hidden ones included) with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}


#: the timed stage lines calib writes on stderr when it is not a terminal and a stage lasts over 5 s
#: (calib._util.progress): a slow or loaded machine prints them before any refusal or warning
PROGRESS_LINE = re.compile(r"calib: .*: (running for [\d.]+|running, \d+(/\d+)? after [\d.]+|done in [\d.]+"
                           r"|done, \d+(/\d+)? in [\d.]+) s$")


def without_progress(text: str) -> list[str]:
    """The lines of ``text`` (stderr) but the timed stage lines (:data:`PROGRESS_LINE`)."""
    return [line for line in text.strip().splitlines() if not PROGRESS_LINE.match(line)]


def refused(capsys, argv, *needles, code=2) -> str:
    """Run the CLI on argv: exit ``code``, one stderr line 'error: ...' containing needles (besides the
    timed stage lines of a slow machine), no traceback."""
    from calib.cli.entry import main

    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == code, (rc, out, err)
    lines = without_progress(err)
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in out + err
    for n in needles:
        assert n in err, (n, err)
    return err


PANDA_SOCKETS = calib.robot.ROBOTS_DIR.parent / "data" / "panda-ball-socket"


SCARA = calib.robot.ROBOTS_DIR / "scara.urdf"


SCARA_TEXT = SCARA.read_text()


def copy_calibration(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def campaign_csv(meas, names, units="m", angles="rad", robot=None) -> str:
    """A campaign as CSV text, points in ``units`` and revolute joints in ``angles``."""
    q = meas.q.copy()
    if angles == "deg":
        for c, n in enumerate(names):
            if robot.chain[robot.chain_names.index(n)].kind != "prismatic":
                q[:, c] = np.degrees(q[:, c])
    if units == "mm":
        for c, n in enumerate(names):
            if robot.chain[robot.chain_names.index(n)].kind == "prismatic":
                q[:, c] *= 1e3
    pos = meas.position * (1e3 if units == "mm" else 1.0)
    lines = [",".join([*names, "x", "y", "z"])]
    lines += [",".join(repr(float(v)) for v in [*qi, *pi]) for qi, pi in zip(q, pos, strict=True)]
    return "\n".join(lines) + "\n"


def identify_refused(capsys, tmp_path, data_writer, *needles, extra=(), urdf=None):
    """Write the inputs, run identify, assert the refusal and that nothing changed or appeared."""
    data = tmp_path / "data.npz"
    data_writer(data)
    before = snapshot(tmp_path)
    out = tmp_path / "out"
    robot = ["--urdf", str(urdf or SCARA)]
    err = refused(capsys, ["identify", *robot, "--data", str(data), "--out", str(out), *extra], *needles)
    assert not out.exists()
    assert snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(before)
    return err


def measure(robot, ev, q, names=None) -> np.ndarray:
    """The true robot's measured point at chain values q (named columns; missing joints at 0)."""
    names = list(names or robot.chain_names)
    full = np.zeros((len(q), len(robot.chain)))
    for c, n in enumerate(names):
        full[:, robot.chain_names.index(n)] = q[:, c]
    return ev.positions(robot.configurations(robot.chain_names, full))


def pose_campaign(robot, n, seed, n_markers=1, pose=False):
    """A simulated campaign of ``robot`` with pose data or several markers (known truth)."""
    from calib.model.sampling import sample_joints
    from calib.simulation.campaigns import random_errors, random_instrument

    rng = np.random.default_rng(seed)
    ev = calib.KinematicEvaluator(robot, tool_rotation=pose, n_markers=n_markers)
    lay0 = calib.ParameterLayout.for_robot(robot)
    x0 = random_errors(robot, rng)
    x = np.zeros(ev.layout.size)
    for k in range(lay0.n_joints):
        x[ev.layout.joint_slice(k)] = x0[lay0.joint_slice(k)]
    for m in range(n_markers):
        x[ev.layout.marker_slice(m)] = rng.uniform(-0.05, 0.05, 3)
    ev.set_parameters(x, random_instrument(rng))
    qv = sample_joints(robot, n, rng)
    p, R, _, _ = ev.measure(robot.configurations(robot.chain_names, qv), jacobian=False)
    names = tuple(robot.chain_names)
    if pose:
        T = np.tile(np.eye(4), (n, 1, 1))
        T[:, :3, :3], T[:, :3, 3] = R, p[:, 0]
        return calib.Measurements(q=qv, joint_names=names, pose=T)
    p[::4, 1] = np.nan  # marker 2 not seen at every 4th pose
    return calib.Measurements(q=qv, joint_names=names, position=p)


def save_npz(path, q, position, names=("joint1", "joint2", "joint3")):
    np.savez(path, q=q, joint_names=np.array(names), position=position)


@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    """The seed SCARA campaign identified by the command line: its calibration folder."""
    from calib.cli import main

    d = tmp_path_factory.mktemp("cal")
    assert main(["simulate", "--robot", "scara", "--errors", "seed", "--grid", "6x6x1", "--out", str(d / "m.npz")]) == 0
    assert main(["identify", "--robot", "scara", "--data", str(d / "m.npz"), "--out", str(d / "cal")]) == 0
    return d / "cal"


@pytest.fixture(scope="module")
def scara_camp():
    robot = calib.load_robot(SCARA)
    return robot, calib.simulate(robot, 30, noise=2e-5, seed=1)


@pytest.fixture(scope="module")
def scara_robot():
    return calib.load_robot(SCARA)


@pytest.fixture(scope="module")
def truth(scara_robot):
    """A random-error SCARA campaign (30 poses) and the true robot that measured it."""
    meas = calib.simulate(scara_robot, 30, errors="random", seed=1)
    ev = calib.KinematicEvaluator(scara_robot)
    ev.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
    return meas, ev


# -- camera data (issue 27) ------------------------------------------------------------------------
def camera_setup(width: int = 640, height: int = 480):
    """A 7x5 ChArUco board and a camera with plumb_bob distortion, ``width`` x ``height`` px."""
    from calib.data.boards import Board
    from calib.model.camera import CameraModel

    f = 1000.0 * width / 1280
    K = np.array([[f, 0.0, width / 2 - 3.5], [0.0, f, height / 2 + 2.2], [0.0, 0.0, 1.0]])
    return CameraModel(K, [-0.12, 0.08, 0.0005, -0.0003, -0.01], "plumb_bob", width, height), \
        Board("charuco", (7, 5), 0.03, 0.022, "DICT_5X5_100")


def corner_campaign(robot, mount: str, n: int, sigma: float, seed: int, n_test: int = 10):
    """A corner campaign without images (no OpenCV): the true corners of rendered views plus ``sigma``
    [px] of noise per coordinate, each view's true pose as its "PnP" pose; the scene and held-out
    configurations with their true camera_T_board."""
    from calib.data.corners import CornerObservations
    from calib.simulation.rendering import draw_views, make_scene, true_corners

    camera, board = camera_setup()
    rng = np.random.default_rng(seed)
    scene = make_scene(robot, camera, board, mount, rng)
    q, T = draw_views(robot, scene, n + n_test, rng, partly_out=0.0)
    uv = true_corners(scene, T[:n]) + sigma * rng.standard_normal((n, len(board.points), 2))
    pose = T[:n] if mount == "eye-to-hand" else np.linalg.inv(T[:n])
    corners = CornerObservations(uv, board.points, camera, mount, tuple(f"i{k}.png" for k in range(n)),
                                 board.to_dict(), np.full(n, sigma * np.sqrt(2)))
    meas = calib.Measurements(q=q[:n], joint_names=tuple(robot.chain_names), pose=pose, corners=corners)
    return meas, scene, q[n:], T[n:]


def predicted_frames(robot, result, q) -> np.ndarray:
    """The measured frame in the instrument frame (N x 4 x 4) that a calibration predicts."""
    p, R = calib.Calibration.of(robot, result).measure(robot.chain_names, q)
    H = np.tile(np.eye(4), (len(q), 1, 1))
    H[:, :3, :3], H[:, :3, 3] = R, p[:, 0]
    return H


def sessions_campaign(robot, n, seed, sessions, tools=None, noise=20e-6):
    """A simulated campaign of the robot with random errors, poses dealt to ``sessions`` in turn,
    each measured from its own instrument frame (2 m away, arbitrarily rotated) and, with ``tools``,
    with its own measured point. Returns the data, the true parameters, the sessions' frames and
    the base-frame evaluator of the truth (first tool)."""
    rng = np.random.default_rng(seed)
    x = random_errors(robot, rng)
    lay = calib.KinematicEvaluator(robot).layout
    if tools is not None:  # the last joint's errors move into the tool points: keep them out
        x[lay.joint_slice(lay.n_joints - 1)] = 0.0
    qv = sample_joints(robot, n, rng)
    Q = robot.configurations(robot.chain_names, qv)
    label = np.array([sessions[k % len(sessions)] for k in range(n)])
    frames = {s: random_instrument(rng) for s in sessions}
    p = np.empty((n, 3))
    ev = calib.KinematicEvaluator(robot)
    for k, s in enumerate(sessions):
        xs = x.copy()
        if tools is not None:
            xs[lay.tool_slice()] = tools[k]
        ev.set_parameters(xs, frames[s])
        p[label == s] = ev.positions(Q[label == s])
    p += noise * rng.standard_normal(p.shape)
    meas = calib.Measurements(q=qv, joint_names=robot.chain_names, position=p, session=label)
    truth = calib.KinematicEvaluator(robot)
    truth.set_parameters(np.where(np.arange(len(x)) < 6, 0.0, x), pin.SE3.Identity())
    return meas, x, frames, truth
