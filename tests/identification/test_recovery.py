"""Exact recovery of known errors from noise-free simulated campaigns.

Held-out configurations are drawn independently of the training campaign and the identified model
is compared with the *true* robot (its true errors and instrument frame), through the Python API,
through the exported calibrated URDF, and through the command line.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import held_out_joints, identified_positions, scara_held_out, true_positions

import calib
from calib.cli.entry import main

TOL = 1e-9  # [m] noise-free recovery
CASES = {
    # name: (simulate kwargs, CLI simulate args)
    "scara": (dict(errors="seed", grid=(6, 6, 1)), ["--errors", "seed", "--grid", "6x6x1"]),
    "ur5": (dict(n_poses=60, errors="random", seed=11), ["--errors", "random", "--poses", "60", "--seed", "11"]),
    "panda": (dict(n_poses=60, errors="random", seed=12), ["--errors", "random", "--poses", "60", "--seed", "12"]),
}


def _held_out(robot, name, n=50):
    return scara_held_out(robot, n, 1) if name == "scara" else held_out_joints(robot, n, 1)


@pytest.fixture(scope="module")
def solved(robots):
    """Per robot: (campaign, result) of the noise-free identification, solved once."""
    out = {}
    for name, (kwargs, _) in CASES.items():
        robot = robots[name]
        meas = calib.simulate(robot, **kwargs)
        out[name] = (meas, calib.identify(robot, meas))
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_exact_recovery_python_api(robots, solved, name):
    robot = robots[name]
    meas, result = solved[name]
    assert result.solver_success
    assert result.rms_before > 1e-3  # there was something to calibrate
    assert result.rms_after <= TOL and result.max_after <= TOL
    qv = _held_out(robot, name)
    err = np.linalg.norm(identified_positions(robot, result, qv) - true_positions(robot, meas, qv), axis=1)
    assert err.max() <= TOL, err.max()


@pytest.mark.parametrize("name", list(CASES))
def test_exact_recovery_through_calibrated_urdf(robots, solved, name, tmp_path):
    robot = robots[name]
    meas, result = solved[name]
    calib.save_calibration(tmp_path / "out", robot, result)
    cal = calib.load_calibration(tmp_path / "out")
    qv = _held_out(robot, name)
    err = np.linalg.norm(cal.positions(robot.chain_names, qv) - true_positions(robot, meas, qv), axis=1)
    assert err.max() <= TOL, err.max()


@pytest.mark.parametrize("name", list(CASES))
def test_exact_recovery_through_cli(robots, name, tmp_path, capsys):
    robot = robots[name]
    data, out = tmp_path / "campaign.npz", tmp_path / "out"
    assert main(["simulate", "--robot", name, *CASES[name][1], "--out", str(data)]) == 0
    assert main(["identify", "--robot", name, "--data", str(data), "--out", str(out)]) == 0
    meas = calib.load_measurements(data)
    # the CLI campaign is the API campaign: same truth
    ref = calib.simulate(robot, **CASES[name][0])
    np.testing.assert_array_equal(meas.extras["true_parameters"], ref.extras["true_parameters"])
    cal = calib.load_calibration(out)
    qv = _held_out(robot, name)
    err = np.linalg.norm(cal.positions(robot.chain_names, qv) - true_positions(robot, meas, qv), axis=1)
    assert err.max() <= TOL, err.max()
    assert cal.result.rms_after <= TOL


def test_scara_seed_errors_match_paper(scara):
    """The seed's Table 2 errors, instrument = base: about 88 mm RMS before calibration (docs/seed-experiment.md),
    and the fit with the instrument frame known (fix_base) removes it entirely."""
    meas = calib.simulate(scara, errors="seed", grid=(6, 6, 1))
    assert len(meas) == 36
    np.testing.assert_allclose(meas.q[:, 2], -0.1)
    result = calib.identify(scara, meas, fix_base=True)
    assert result.rms_before == pytest.approx(0.088, abs=0.001)
    assert result.rms_after <= TOL
    # the translations of joint 1's error frame are the paper's (1 mm, 2 mm), exactly
    assert result.parameter("joint1.tx").value == pytest.approx(0.001, abs=1e-12)
    assert result.parameter("joint1.ty").value == pytest.approx(0.002, abs=1e-12)
    qv = scara_held_out(scara, 50, 2)
    err = np.linalg.norm(identified_positions(scara, result, qv) - true_positions(scara, meas, qv), axis=1)
    assert err.max() <= TOL


def test_continuous_joint_robot_exact_recovery(arm_continuous):
    robot = arm_continuous
    meas = calib.simulate(robot, 40, errors="random", seed=13)
    result = calib.identify(robot, meas)
    qv = held_out_joints(robot, 40, 3)
    err = np.linalg.norm(identified_positions(robot, result, qv) - true_positions(robot, meas, qv), axis=1)
    assert result.rms_before > 1e-4
    assert err.max() <= TOL, err.max()


def test_reported_std_matches_error_scale(ur5):
    """With noise, the noise estimate is close to the simulated sigma (dof-corrected)."""
    sigma = 20e-6
    meas = calib.simulate(ur5, 100, errors="random", noise=sigma, seed=21)
    result = calib.identify(ur5, meas)
    assert result.noise_estimate == pytest.approx(sigma, rel=0.15)
    for p in result.parameters:
        assert (p.std is None) == (not p.identifiable)
        if p.std is not None:
            assert np.isfinite(p.std) and p.std > 0


def test_too_few_poses_is_refused(ur5):
    meas = calib.simulate(ur5, 8, errors="random", seed=0)  # 24 values < 27 identifiable
    with pytest.raises(calib.DataError, match="measure more poses"):
        calib.build_problem(ur5, meas)
