"""Pose data (SO(3) log residual, 6-DOF tool) and several markers on one tool (NaN = not seen)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import held_out_joints

import calib
from calib.model.evaluator import KinematicEvaluator
from calib.model.sampling import sample_joints
from calib.simulation.campaigns import random_errors, random_instrument

TOL = 1e-9  # [m] and [rad], noise-free recovery


def _truth(robot, seed, tool_rotation=False, n_markers=1):
    rng = np.random.default_rng(seed)
    ev = KinematicEvaluator(robot, tool_rotation, n_markers)
    x = np.zeros(ev.layout.size)
    base = random_errors(robot, rng)
    x[: len(base)] = base
    if tool_rotation:
        x[ev.layout.tool_rotation_slice()] = rng.uniform(-np.pi / 2, np.pi / 2, 3)
    for k in range(1, n_markers):
        x[ev.layout.marker_slice(k)] = 0.05 * rng.uniform(-1, 1, 3)
    T = random_instrument(rng)
    ev.set_parameters(x, T)
    return ev, rng


def _campaign(robot, ev, rng, n, noise=0.0):
    qv = sample_joints(robot, n, rng)
    p, R, _, _ = ev.measure(robot.configurations(robot.chain_names, qv), jacobian=False)
    return qv, p + noise * rng.standard_normal(p.shape), R


def _predict(robot, result, qv, tool_rotation=False, n_markers=1):
    ev = calib.calibration.identified_evaluator(robot, result)
    assert (ev.layout.tool_rotation, ev.layout.n_markers) == (tool_rotation, n_markers)
    p, R, _, _ = ev.measure(robot.configurations(robot.chain_names, qv), jacobian=False)
    return p, R


def test_pose_recovers_position_errors_and_tool_rotation(ur5):
    truth, rng = _truth(ur5, 1, tool_rotation=True)
    qv, p, R = _campaign(ur5, truth, rng, 40)
    pose = np.tile(np.eye(4), (len(qv), 1, 1))
    pose[:, :3, :3], pose[:, :3, 3] = R, p[:, 0]
    names = tuple(ur5.chain_names)
    res_pose = calib.identify(ur5, calib.Measurements(q=qv, joint_names=names, pose=pose))
    res_pos = calib.identify(ur5, calib.Measurements(q=qv, joint_names=names, position=p[:, 0]))
    assert res_pose.measurement == "pose" and res_pose.rotation_rms_after < TOL
    qt = held_out_joints(ur5, 30, 1)
    p_true, R_true, _, _ = truth.measure(ur5.configurations(ur5.chain_names, qt), jacobian=False)
    p_pose, R_pose = _predict(ur5, res_pose, qt, tool_rotation=True)
    p_pos, _ = _predict(ur5, res_pos, qt)
    assert np.abs(p_pose - p_true).max() < TOL
    assert np.abs(p_pos - p_true).max() < TOL  # the same errors as from position data
    ang = [np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(R_pose, R_true, strict=True)]
    assert max(ang) < TOL  # plus the measured frame's rotation on the tool
    assert "tool.rz" in [q.name for q in res_pose.parameters]


def test_pose_jacobian_matches_finite_differences(ur5):
    truth, rng = _truth(ur5, 2, tool_rotation=True)
    qv, p, R = _campaign(ur5, truth, rng, 6)
    pose = np.tile(np.eye(4), (len(qv), 1, 1))
    pose[:, :3, :3], pose[:, :3, 3] = R, p[:, 0]
    problem = calib.build_problem(ur5, calib.Measurements(q=qv, joint_names=tuple(ur5.chain_names), pose=pose))
    y = 1e-3 * np.random.default_rng(0).standard_normal(len(problem.identifiable))
    J = problem.jacobian(y)
    h = 1e-6
    fd = np.empty_like(J)
    for c in range(len(y)):
        e = np.zeros(len(y))
        e[c] = h
        fd[:, c] = (problem.residual(y + e) - problem.residual(y - e)) / (2 * h)
    assert np.abs(fd - J).max() < 1e-6 * max(1.0, np.abs(J).max())


@pytest.mark.parametrize("noise", [0.0, 1e-4])
def test_multi_marker_with_missing_markers(ur5, noise):
    truth, rng = _truth(ur5, 3, n_markers=3)
    qv, p, _ = _campaign(ur5, truth, rng, 40, noise)
    p = p.copy()
    hidden = rng.random(p.shape[:2]) < 0.25
    hidden[:, 0] &= np.arange(len(qv)) % 2 == 0  # every marker seen somewhere
    p[hidden] = np.nan
    meas = calib.Measurements(q=qv, joint_names=tuple(ur5.chain_names), position=p)
    assert meas.n_markers == 3
    res = calib.identify(ur5, meas)
    assert res.n_markers == 3 and "marker3.z" in [q.name for q in res.parameters]
    qt = held_out_joints(ur5, 30, 3)
    p_true = truth.measure(ur5.configurations(ur5.chain_names, qt), jacobian=False)[0]
    err = np.abs(_predict(ur5, res, qt, n_markers=3)[0] - p_true).max()
    assert err < (TOL if noise == 0 else 20 * noise), err


def test_partly_nan_marker_refused(ur5):
    p = np.zeros((5, 2, 3))
    p[1, 1, 0] = np.nan
    with pytest.raises(calib.DataError, match="partly NaN"):
        calib.Measurements(q=np.zeros((5, 6)), joint_names=tuple(ur5.chain_names), position=p)


def test_pose_without_any_marker_refused(ur5):
    p = np.zeros((5, 2, 3))
    p[3] = np.nan
    with pytest.raises(calib.DataError, match=r"no marker seen at pose 4 \(index 3\)"):
        calib.Measurements(q=np.zeros((5, 6)), joint_names=tuple(ur5.chain_names), position=p)


def test_pose_and_markers_exported_to_the_urdf(ur5, tmp_path):
    """The calibrated URDF carries the measured frame's rotation (pose data) and every marker."""
    truth, rng = _truth(ur5, 2, tool_rotation=True)
    qv, p, R = _campaign(ur5, truth, rng, 40)
    pose = np.tile(np.eye(4), (len(qv), 1, 1))
    pose[:, :3, :3], pose[:, :3, 3] = R, p[:, 0]
    res = calib.identify(ur5, calib.Measurements(q=qv, joint_names=tuple(ur5.chain_names), pose=pose))
    calib.save_calibration(tmp_path / "pose", ur5, res)
    cal = calib.load_calibration(tmp_path / "pose")
    qt = held_out_joints(ur5, 10, 3)
    p_true, R_true, _, _ = truth.measure(ur5.configurations(ur5.chain_names, qt), jacobian=False)
    model, data = cal.robot.model, cal.robot.model.createData()
    for q, pt, Rt in zip(ur5.configurations(ur5.chain_names, qt), p_true[:, 0], R_true, strict=True):
        pin.framesForwardKinematics(model, data, q)
        M = cal.instrument_T_base * data.oMf[cal.robot.tool_frame_id]
        assert np.abs(M.translation - pt).max() < TOL
        assert np.linalg.norm(pin.log3(M.rotation.T @ Rt)) < TOL

    truth3, rng3 = _truth(ur5, 3, n_markers=3)
    qv3, p3, _ = _campaign(ur5, truth3, rng3, 40)
    res3 = calib.identify(ur5, calib.Measurements(q=qv3, joint_names=tuple(ur5.chain_names), position=p3))
    calib.save_calibration(tmp_path / "markers", ur5, res3)
    text = (tmp_path / "markers" / "calibrated.urdf").read_text()
    robot3 = calib.robot.robot_from_xml(text, tool="measured_point_3")
    p_true3, _, _, _ = truth3.measure(ur5.configurations(ur5.chain_names, qt), jacobian=False)
    cal3 = calib.Calibration(robot3, res3.instrument_T_base_se3(), res3)
    assert np.abs(cal3.positions(ur5.chain_names, qt) - p_true3[:, 2]).max() < TOL


def test_clean_pose_data_have_no_outliers_and_the_right_noise(ur5):
    """20 um and 0.1 mrad of noise, nothing else: no pose is flagged (each kind of row is judged
    against its own robust sigma) and the noises estimated from the complete fit, not from the
    base-tool fit that the joint errors dominate, are within 25 % of the truth (27 of 80 poses
    were flagged and the position noise read 66 um before)."""
    ev, rng = _truth(ur5, 5, tool_rotation=True)
    qv, p, R = _campaign(ur5, ev, rng, 80, noise=20e-6)
    R = np.array([pin.exp3(1e-4 * rng.standard_normal(3)) @ Ri for Ri in R])
    pose = np.tile(np.eye(4), (80, 1, 1))
    pose[:, :3, :3], pose[:, :3, 3] = R, p[:, 0]
    res = calib.identify(ur5, calib.Measurements(q=qv, joint_names=ur5.chain_names, pose=pose), model="auto")
    assert res.outliers == []
    assert abs(res.noise_estimate / 20e-6 - 1) < 0.25, res.noise_estimate
    assert abs(res.angular_noise_estimate / 1e-4 - 1) < 0.25, res.angular_noise_estimate
