"""Shared fixtures: robots loaded once per session, the true robot of a simulated campaign."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import calib
from calib.model.sampling import sample_joints
from calib.simulation import random_errors, random_instrument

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

#: the benchmark scripts (benchmarks/*.py)
BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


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


def refused(capsys, argv, *needles, code=2) -> str:
    """Run the CLI on argv: exit ``code``, one stderr line 'error: ...' containing needles, no traceback."""
    from calib.cli.entry import main

    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == code, (rc, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in out + err
    for n in needles:
        assert n in err, (n, err)
    return err

