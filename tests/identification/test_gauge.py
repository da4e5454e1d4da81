"""The gauge and the engine on realistic data: the calibrated URDF right on its own, no drift,
nothing undetermined exported, no refusal of legitimate data (docs/error-model.md, "Gauge").

Reference answers are independent of the engine: the simulated truth, a byte-level change of the
input (1e-12 m, other units), and an oracle choice of prior made on held-out poses.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT, benchmark

import calib
from calib.calibration import MEASURED_LINK, calibrated_urdf, identified_evaluator
from calib.model.evaluator import KinematicEvaluator
from calib.model.layout import ParameterLayout
from calib.robot import robot_from_xml

DATA = ROOT / "data" / "ur10-camera"


def _urdf_alone(robot, result, q):
    """The tool point in the robot base frame through the exported URDF alone (what ROS loads)."""
    r = robot_from_xml(calibrated_urdf(robot, result), tool=MEASURED_LINK)
    m, d = r.model, r.model.createData()
    out = []
    for qi in r.configurations(robot.chain_names, q):
        pin.forwardKinematics(m, d, qi)
        out.append(pin.updateFramePlacement(m, d, r.tool_frame_id).translation.copy())
    return np.array(out)


@pytest.fixture(scope="module")
def ur10_far():
    """Simulated UR10 with errors on joints 3-6 and the tool only (nothing a pure base ambiguity),
    the instrument 2 m away and rotated 2 rad about z, 80 poses over +-pi, 20 um noise."""
    robot = calib.load_robot(robot="ur10")
    lay = ParameterLayout.for_robot(robot)
    rng = np.random.default_rng(0)
    x = np.zeros(lay.size)
    for k in range(2, 6):
        x[lay.joint_slice(k)] = 1e-3 * rng.standard_normal(6)
    x[lay.tool_slice()] = 0.05 * rng.uniform(-1, 1, 3)
    T = pin.SE3(pin.exp3(np.array([0.0, 0.0, 2.0])), np.array([1.5, -1.2, 0.6]))
    q = rng.uniform(-np.pi, np.pi, (80, 6))
    ev = KinematicEvaluator(robot)
    ev.set_parameters(x, T)
    p = ev.positions(robot.configurations(robot.chain_names, q)) + 20e-6 * rng.standard_normal((80, 3))
    qt = rng.uniform(-np.pi, np.pi, (200, 6))
    ev.set_parameters(x, pin.SE3.Identity())
    truth_base = ev.positions(robot.configurations(robot.chain_names, qt))
    return robot, calib.Measurements(q=q, joint_names=tuple(robot.chain_names), position=p), qt, truth_base


@pytest.mark.parametrize("model", ["full", "auto"])
def test_calibrated_urdf_alone_is_right_in_the_base_frame(ur10_far, model):
    robot, meas, qt, truth_base = ur10_far
    result = calib.identify(robot, meas, model=model)
    err = np.linalg.norm(_urdf_alone(robot, result, qt) - truth_base, axis=1)
    assert np.sqrt(np.mean(err**2)) <= 1e-4, np.sqrt(np.mean(err**2))
    # the first two joints were exact: what commutes with joint 1 went to the instrument frame
    for name in robot.chain_names[:2]:
        s = ParameterLayout.for_robot(robot).joint_slice(robot.chain_names.index(name))
        assert np.abs(result.values[s]).max() < 1e-3, (name, result.values[s])


def _ur10_real():
    return calib.load_robot(DATA / "ur10_robot.urdf", tool="wrist_3_link"), calib.load_measurements(
        DATA / "calibration.csv")


def _exported(robot, result, meas):
    """Instrument-frame prediction and the base-frame point of the exported model at the poses."""
    ev = identified_evaluator(robot, result)
    Q = robot.configurations(meas.joint_names, meas.q)
    return ev.positions(Q), ev.base_positions(Q)


def test_no_drift_on_real_data_under_round_off_and_units(tmp_path):
    """The real UR10 data moved by 1e-12 m, or written in millimetres and degrees, give the same
    exported model to 1e-6 m (default settings)."""
    robot, meas = _ur10_real()
    ref = _exported(robot, calib.identify(robot, meas, model="auto"), meas)
    rng = np.random.default_rng(0)
    pose = meas.pose.copy()
    pose[:, :3, 3] += 1e-12 * rng.standard_normal((len(meas), 3))
    moved = dataclasses.replace(meas, pose=pose)
    text = (DATA / "calibration.csv").read_text().splitlines()
    header, rows = text[0], [np.array(r.split(","), float) for r in text[1:]]
    mm = tmp_path / "mm.csv"
    mm.write_text("\n".join([header] + [",".join(repr(float(v)) for v in np.r_[1e3 * r[:3], np.degrees(r[3:])])
                                        for r in rows]) + "\n")
    in_mm = calib.load_measurements(mm, units="mm", angles="deg", robot=robot)
    for other in (moved, in_mm):
        got = _exported(robot, calib.identify(robot, other, model="auto"), meas)
        for a, b in zip(got, ref, strict=True):
            assert np.abs(a - b).max() <= 1e-6, np.abs(a - b).max()


def test_what_the_grid_does_not_determine_stays_nominal(scara):
    """The seed's planar 36-point grid: the quill's tilt, the tool's height and the joint-2
    translation that is a base rotation are exported at nominal, and what is identifiable does not
    depend on the noise (link 1's length error stays identified at 20 um)."""
    reports = []
    for noise in (0.0, 2e-5):
        meas = calib.simulate(scara, errors="seed", grid=(6, 6, 1), noise=noise, seed=1)
        result = calib.identify(scara, meas, model="auto")
        for name in ("joint3.rx", "joint3.ry", "tool.z", "joint2.ty"):
            p = result.parameter(name)
            assert p.value == p.initial and not p.free, (noise, name, p.value)
        reports.append(result.identifiability)
        assert "joint2.tx" in result.identifiability["identifiable"]
        assert abs(result.parameter("joint2.tx").value - 0.005) < 1e-3  # Table 2: 5 mm
    assert reports[0]["identifiable"] == reports[1]["identifiable"]


@pytest.mark.parametrize("components", ["xy", "xz", "yz"])
def test_planar_components_on_a_3d_arm(robots, components):
    """Two measured axes of a 6-axis arm (simulated, 1 mm / 1 mrad errors, noise-free): the fit is
    exact on the measured axes and the report says the missing axis leaves the instrument's
    translation along it undetermined."""
    robot = robots["ur5"]
    meas = calib.simulate(robot, 60, errors="random", seed=3)
    result = calib.identify(robot, meas, components=components, model="auto")
    assert result.rms_after < 1e-9
    # one translation of the instrument (along its unmeasured axis) moves nothing that was measured:
    # exactly one base translation is held, at its initial value, and the report counts two
    held = [n for n in ("base.tx", "base.ty", "base.tz") if not result.parameter(n).identifiable]
    assert len(held) == 1 and result.parameter(held[0]).value == result.parameter(held[0]).initial, held
    assert sum(n.startswith("base.t") for n in result.identifiability["identifiable"]) == 2
    assert result.n_identifiable == calib.build_problem(robot, meas).identifiable.size - 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_narrow_noisy_campaign_is_never_refused_and_matches_a_well_regularised_fit(seed):
    """The open reproduction of a real humanoid campaign (TALOS torso + left arm: 43 poses within
    +-0.25 rad of mid-range, 0.5 mm noise, an unmodelled 2 mrad sin(2q) transmission error). The
    default is held against an oracle: the full model with the prior that is best on the held-out
    poses themselves."""
    robot, train, test = benchmark("scenarios").narrow_campaign(seed)
    result = calib.identify(robot, train, model="auto")

    def held_out(res):
        p = identified_evaluator(robot, res).positions(robot.configurations(test.joint_names, test.q))
        return float(np.sqrt(np.mean(np.sum((p - test.points) ** 2, axis=1))))

    problem = calib.build_problem(robot, train)
    oracle = min(held_out(problem.solve(model="full", prior=lam)) for lam in (0.0, 1e-3, 1e-2, 1e-1, 1.0, 10.0))
    base_tool = held_out(problem.solve(model="base-tool"))
    got = held_out(result)
    assert got <= 1.1 * oracle, (got, oracle)
    assert got < base_tool, (got, base_tool)
