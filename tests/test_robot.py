"""Loading robots and measurements: example-robot-data offline, continuous joints, bad input."""

from __future__ import annotations

import importlib.metadata
import socket

import numpy as np
import pinocchio as pin
import pytest
from conftest import arm_urdf

import calib
from calib.model.sampling import sample_joints


@pytest.fixture
def no_network(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("network access attempted")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    monkeypatch.setattr(socket, "getaddrinfo", refuse)


def test_ur5_from_example_robot_data_offline(no_network):
    robot = calib.load_robot(robot="ur5")
    dist = importlib.metadata.distribution("example-robot-data")
    root = dist.locate_file("").resolve()
    assert robot.urdf_path.is_file()
    assert root in robot.urdf_path.resolve().parents
    assert robot.urdf_path.name == "ur5_robot.urdf"
    assert robot.tool == "tool0"
    assert robot.chain_names == ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                                 "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
    assert all(j.kind == "revolute" for j in robot.chain)
    # independent check of the model: a UR5 at zero points its tool0 along the arm, ~0.95 m out
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, pin.neutral(robot.model))
    p = data.oMf[robot.tool_frame_id].translation
    assert np.linalg.norm(p) == pytest.approx(np.linalg.norm([0.81725, 0.19145, -0.005491]), abs=1e-3)


def test_known_robots_offline(no_network):
    robots = calib.known_robots()
    for name in ("scara", "ur5", "panda", "ur10"):
        assert robots[name].is_file(), name
    assert calib.load_robot(robot="panda").tool == "panda_hand_tcp"


def test_unknown_robot_error_keeps_the_names():
    with pytest.raises(calib.UnknownRobotError) as e:
        calib.load_robot(robot="no_such_bot")
    assert "ur5" in e.value.known and e.value.name == "no_such_bot"


def test_continuous_joint_angles_map_to_cos_sin(arm_continuous):
    robot = arm_continuous
    model = robot.model
    jid = model.getJointId("j2")
    assert model.nqs[jid] == 2 and model.nvs[jid] == 1
    rng = np.random.default_rng(0)
    values = rng.uniform(-np.pi, np.pi, size=(7, 3))
    Q = robot.configurations(["j1", "j2", "j3"], values)
    assert Q.shape == (7, 4)
    i = model.idx_qs[jid]
    np.testing.assert_allclose(Q[:, i], np.cos(values[:, 1]), atol=1e-15)
    np.testing.assert_allclose(Q[:, i + 1], np.sin(values[:, 1]), atol=1e-15)
    j3 = model.getJointId("j3")
    assert model.joints[j3].shortname() == "JointModelRevoluteUnaligned"
    np.testing.assert_allclose(robot.chain[2].axis, [0, 0.6, 0.8], atol=1e-15)
    # column order of the user's data does not matter
    Q2 = robot.configurations(["j3", "j2", "j1"], values[:, ::-1])
    np.testing.assert_array_equal(Q, Q2)


def test_continuous_joint_kinematics_equal_revolute_twin(arm_continuous):
    """Same geometry with the middle joint revolute: identical positions for the same angles."""
    twin = calib.robot.robot_from_xml(arm_urdf(continuous=False))
    assert twin.model.nq == 3
    qv = sample_joints(arm_continuous, 20, np.random.default_rng(1))
    ev_c, ev_r = calib.KinematicEvaluator(arm_continuous), calib.KinematicEvaluator(twin)
    p_c = ev_c.positions(arm_continuous.configurations(arm_continuous.chain_names, qv))
    p_r = ev_r.positions(twin.configurations(twin.chain_names, qv))
    np.testing.assert_allclose(p_c, p_r, rtol=0, atol=1e-14)
    lo, hi = arm_continuous.joint_limits(["j2"])
    assert lo[0] == -np.pi and hi[0] == np.pi


def test_configurations_reject_unknown_and_duplicate_names(arm_continuous):
    with pytest.raises(calib.UnknownJointError) as e:
        arm_continuous.configurations(["j1", "jx", "j3"], np.zeros((1, 3)))
    assert e.value.names == ["jx"] and e.value.valid == ["j1", "j2", "j3"]
    with pytest.raises(calib.UnknownJointError, match="duplicated"):
        arm_continuous.configurations(["j1", "j1", "j3"], np.zeros((1, 3)))


def test_default_tool_is_unique_tip(arm_continuous, scara):
    assert arm_continuous.tool == "tip"
    assert scara.tool == "tool"
    assert [j.kind for j in scara.chain] == ["revolute", "revolute", "prismatic"]


def test_hostile_and_malformed_urdf_refused(tmp_path):
    path = tmp_path / "x.urdf"
    path.write_text('<?xml version="1.0"?>\n<!DOCTYPE robot SYSTEM "file:///etc/passwd">\n<robot name="x"/>')
    with pytest.raises(calib.URDFError, match="DTD or entity"):
        calib.load_robot(path)
    path.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(calib.URDFError, match="malformed"):
        calib.load_robot(path)
    path.write_text("<robot name='x'><link name='a'/></robot>")
    with pytest.raises(calib.URDFError, match="no moving joints"):
        calib.load_robot(path)
    with pytest.raises(calib.InputFileError, match="no such file"):
        calib.load_robot(tmp_path / "missing.urdf")


def test_measurements_round_trip_and_refusals(tmp_path, scara):
    meas = calib.simulate(scara, 10, errors="random", seed=0)
    path = tmp_path / "m.npz"
    calib.save_measurements(path, meas)
    back = calib.load_measurements(path)
    np.testing.assert_array_equal(back.q, meas.q)
    np.testing.assert_array_equal(back.position, meas.position)
    assert back.joint_names == meas.joint_names
    np.testing.assert_array_equal(back.extras["true_parameters"], meas.extras["true_parameters"])
    with pytest.raises(calib.OutputExistsError):
        calib.save_measurements(path, meas)
    assert not back.q.flags.writeable
    bad = tmp_path / "bad.npz"
    np.savez(bad, q=np.zeros((4, 3)), joint_names=np.array(["joint1", "joint2", "joint3"]),
             position=np.full((4, 3), np.nan))
    with pytest.raises(calib.DataError, match="NaN"):
        calib.load_measurements(bad)
    np.savez(bad, q=np.zeros((4, 3)), joint_names=np.array(["joint1", "joint2"]), position=np.zeros((4, 3)))
    with pytest.raises(calib.DataError, match="joint_names"):
        calib.load_measurements(bad)
    np.savez(bad, q=np.zeros((4, 3)), joint_names=np.array(["joint1", "joint2", "joint3"]))
    with pytest.raises(calib.DataError, match="no measurements"):
        calib.load_measurements(bad)
    bad.write_bytes(b"not a zip")
    with pytest.raises(calib.InputFileError):
        calib.load_measurements(bad)
