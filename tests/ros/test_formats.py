"""``calib export``: the calibrated URDF and the joint origins as files, the refusals (docs/bad-input.md),
outputs written as calib writes every output, the YAML floats, and the instrument frame for tf
(docs/ros.md). The UR kinematics file through xacro: tests/ros/test_ur_xacro.py."""

from __future__ import annotations

import json
import struct
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT, held_out_joints, identified_positions, refused, snapshot
from hypothesis import given
from hypothesis import strategies as st

import calib
from calib._util.output import XML_MARK
from calib.cli.entry import main
from calib.ros.yamltext import yaml_float, yaml_key

TOL = 1e-12  # [m], [rad]: the files hold the identified values at full precision


@pytest.fixture(scope="module")
def ur5_cal(ur5, tmp_path_factory):
    """A calibration of example-robot-data's UR5 (not ur_description's frames), instrument 2 m away."""
    meas = calib.simulate(ur5, 30, errors="random", noise=1e-5, seed=4)
    result = calib.identify(ur5, meas, model="full")
    return calib.save_calibration(tmp_path_factory.mktemp("ur5") / "cal", ur5, result), ur5, result


@pytest.fixture(scope="module")
def scara_cal(scara, tmp_path_factory):
    meas = calib.simulate(scara, errors="seed", grid=(6, 6, 1))
    return calib.save_calibration(tmp_path_factory.mktemp("scara") / "cal", scara, calib.identify(scara, meas))


def run_export(folder, fmt, out, *extra) -> int:
    return main(["export", "--calibration", str(folder), "--format", fmt, "--out", str(out), *extra])


def test_urdf_format_is_the_identified_robot(ur5_cal, tmp_path, capsys):
    """The written URDF, marked as calib's, predicts the measured point as the identified model does
    (independent of the URDF writer: the evaluator set to result.json's parameters)."""
    folder, robot, result = ur5_cal
    out = tmp_path / "ur5_calibrated.urdf"
    assert run_export(folder, "urdf", out) == 0
    assert "wrote" in capsys.readouterr().out
    text = out.read_text()
    assert text.startswith(XML_MARK)
    exported = calib.load_robot(out, tool=calib.calibration.MEASURED_LINK)
    cal = calib.calibration.Calibration(exported, result.instrument_T_base_se3(), result)
    qv = held_out_joints(robot, 20, 21)
    d = np.abs(cal.positions(robot.chain_names, qv) - identified_positions(robot, result, qv)).max()
    assert d <= 1e-9, d


def _origin(joint: ET.Element) -> pin.SE3:
    o = joint.find("origin")
    xyz = [float(v) for v in o.get("xyz").split()]
    rpy = [float(v) for v in o.get("rpy").split()]
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))


def test_joint_origins_are_the_nominal_origins_times_the_errors(ur5_cal, tmp_path, capsys):
    """Each joint's exported origin is its nominal URDF origin times exp6 of its identified twist."""
    yaml = pytest.importorskip("yaml", reason="PyYAML (the test extra) reads the exported YAML")
    folder, robot, result = ur5_cal
    out = tmp_path / "origins.yaml"
    assert run_export(folder, "joint-origins", out) == 0
    assert "measured point" in capsys.readouterr().err
    origins = yaml.safe_load(out.read_text())
    assert list(origins) == robot.chain_names
    nominal = {j.get("name"): j for j in ET.fromstring(robot.urdf_xml).findall("joint")}
    for name, entry in origins.items():
        x = np.array([result.parameter(f"{name}.{c}").value for c in ("tx", "ty", "tz", "rx", "ry", "rz")])
        want = _origin(nominal[name]) * pin.exp6(x)
        got = pin.SE3(pin.rpy.rpyToMatrix(*entry["rpy"]), np.array(entry["xyz"]))
        assert np.abs(pin.log6(want.inverse() * got).vector).max() <= TOL, name
        assert (entry["parent"], entry["child"]) == (nominal[name].find("parent").get("link"),
                                                     nominal[name].find("child").get("link"))


@pytest.mark.parametrize("fmt,name", [("urdf", "r.urdf"), ("joint-origins", "o.yaml")])
def test_outputs_are_protected(fmt, name, ur5_cal, tmp_path, capsys):
    """Replaced only with --force and only when calib wrote it; never a user's file, never inside
    the calibration folder; no temporaries left; the calibration untouched."""
    folder = ur5_cal[0]
    inputs = snapshot(folder)
    out = tmp_path / name
    out.write_bytes(b"precious")
    for force in ([], ["--force"]):
        refused(capsys, ["export", "--calibration", str(folder), "--format", fmt, "--out", str(out), *force],
                "not written by calib")
    assert out.read_bytes() == b"precious"
    out.unlink()
    assert run_export(folder, fmt, out) == 0
    capsys.readouterr()
    first = out.read_bytes()
    refused(capsys, ["export", "--calibration", str(folder), "--format", fmt, "--out", str(out)], "already exists")
    assert run_export(folder, fmt, out, "--force") == 0
    capsys.readouterr()
    assert out.read_bytes() == first
    refused(capsys, ["export", "--calibration", str(folder), "--format", fmt, "--out", str(folder / name)],
            "inside the input folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]
    assert snapshot(folder) == inputs


@pytest.mark.parametrize("case", ["scara", "erd-ur5", "hash-for-urdf", "bad-hash", "suffix-yaml", "suffix-urdf",
                                  "no-folder"])
def test_refusals(case, ur5_cal, scara_cal, tmp_path, capsys):
    folder = ur5_cal[0]
    fmt, out, extra = "ur-kinematics", tmp_path / "k.yaml", []
    needles = {
        "scara": ("no joint named like shoulder_pan_joint", "ur.urdf.xacro"),
        "erd-ur5": ("'shoulder_pan_joint' is a revolute joint from 'base_link' to 'shoulder_link'",
                    "'base_link_inertia'", "example-robot-data"),
        "hash-for-urdf": ("--hash applies to --format ur-kinematics",),
        "bad-hash": ("--hash '12345'", "calib_ followed by at most 20 digits"),
        "suffix-yaml": ("--format ur-kinematics writes a .yaml or .yml file",),
        "suffix-urdf": ("--format urdf writes a .urdf or .xml file",),
        "no-folder": ("no such calibration folder",),
    }[case]
    if case == "scara":
        folder = scara_cal
    elif case == "hash-for-urdf":
        fmt, out, extra = "urdf", tmp_path / "r.urdf", ["--hash", "calib_1"]
    elif case == "bad-hash":
        extra = ["--hash", "12345"]
    elif case == "suffix-yaml":
        out = tmp_path / "k.urdf"
    elif case == "suffix-urdf":
        fmt = "urdf"
    elif case == "no-folder":
        folder = tmp_path / "nope"
    before, inputs = snapshot(tmp_path), snapshot(ur5_cal[0])
    refused(capsys, ["export", "--calibration", str(folder), "--format", fmt, "--out", str(out), *extra], *needles)
    assert snapshot(tmp_path) == before and snapshot(ur5_cal[0]) == inputs


def test_joint_terms_are_said(tmp_path, capsys):
    """A calibration with joint-space terms (simulated UR10 compliance at 0 and 5 kg): each export
    says in one line what the file gives up (the URDF alone against the model with the terms, both
    on the campaign, as result.json has them), and the exported URDF is calibrated.urdf's geometry."""
    robot = calib.load_robot(robot="ur10", tool="tool0")
    payload = np.zeros((120, 4))
    payload[60:, 0] = 5.0
    meas = calib.simulate(robot, 120, noise=20e-6, seed=0, payload=payload,
                          compliance={"shoulder_lift_joint": 5e-6, "elbow_joint": 8e-6})
    res = calib.identify(robot, meas, model="full", terms="compliance")
    calib.save_calibration(tmp_path / "cal", robot, res)
    for fmt, name in (("urdf", "out.urdf"), ("joint-origins", "out.yaml")):
        assert run_export(tmp_path / "cal", fmt, tmp_path / name) == 0
        notes = [line for line in capsys.readouterr().err.splitlines() if "joint-space term" in line]
        assert len(notes) == 1, notes
        want = (f"{len(res.joint_terms)} joint-space term(s) are not in a {fmt} file",
                f"{1e3 * res.rms_after_urdf:.3f} mm RMS on the campaign against {1e3 * res.rms_after:.3f} mm "
                "with the terms")
        assert all(w in notes[0] for w in want), notes
    q = calib.simulate(robot, 5, seed=9).q
    tips = []
    for path in (tmp_path / "out.urdf", tmp_path / "cal" / "calibrated.urdf"):
        r = calib.load_robot(path, tool="tool0")
        ev = calib.KinematicEvaluator(r)
        ev.set_parameters(np.zeros(ev.layout.size), pin.SE3.Identity())
        tips.append(ev.positions(r.configurations(robot.chain_names, q)))
    np.testing.assert_allclose(tips[0], tips[1], rtol=0, atol=1e-12)


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_yaml_floats_read_back_bit_for_bit(v):
    yaml = pytest.importorskip("yaml", reason="PyYAML (the test extra) is the YAML 1.1 reader xacro uses")
    got = yaml.safe_load(f"v: {yaml_float(v)}")["v"]
    assert isinstance(got, float) and struct.pack("<d", got) == struct.pack("<d", v)


@pytest.mark.parametrize("key", ["shoulder_pan_joint", "yes", "a b", "j:1", "Null", "1j", "ünï"])
def test_yaml_keys_read_back(key):
    yaml = pytest.importorskip("yaml", reason="PyYAML (the test extra) reads the exported YAML")
    assert list(yaml.safe_load(f"{yaml_key(key)}: 1")) == [key]


def docs_block(needle: str) -> str:
    """The Python block of docs/ros.md that contains ``needle``."""
    text = (ROOT / "docs" / "ros.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    (block,) = [b for b in blocks if needle in b]
    return block


def test_instrument_frame_for_tf(ur5_cal, capsys):
    """docs/ros.md's lines print a static transform (world -> instrument) whose x y z and quaternion
    qx qy qz qw map the instrument-frame points calib predicts to the calibrated URDF's measured point
    in the base frame; scipy's scalar-last quaternion reads the rotation independently of Pinocchio."""
    from scipy.spatial.transform import Rotation

    folder, robot, _ = ur5_cal
    exec(docs_block("static_transform_publisher").replace("cal/result.json", str(folder / "result.json")), {})
    words = capsys.readouterr().out.split()
    assert words[:4] == ["ros2", "run", "tf2_ros", "static_transform_publisher"]
    args = dict(zip(words[4::2], words[5::2], strict=True))
    assert (args["--frame-id"], args["--child-frame-id"]) == ("world", "instrument")
    t = np.array([float(args[f"--{k}"]) for k in "xyz"])
    R = Rotation.from_quat([float(args[f"--{k}"]) for k in ("qx", "qy", "qz", "qw")]).as_matrix()
    cal = calib.load_calibration(folder)
    qv = held_out_joints(robot, 10, 22)
    model, data = cal.robot.model, cal.robot.model.createData()
    for qi, p in zip(cal.robot.configurations(robot.chain_names, qv), cal.positions(robot.chain_names, qv),
                     strict=True):
        pin.forwardKinematics(model, data, qi)
        p_base = pin.updateFramePlacement(model, data, cal.robot.tool_frame_id).translation
        assert np.abs(R @ p + t - p_base).max() <= 1e-9
    T = np.array(json.loads((folder / "result.json").read_text())["instrument_T_base"])
    assert np.linalg.norm(T[:3, 3]) > 0.5  # not vacuous: the instrument is away from the base


def _launch_nodes(path) -> list[dict]:
    """The Nodes of a ROS 2 Python launch file, run with stand-ins for ``launch`` and ``launch_ros``."""
    import sys
    import types

    nodes = []
    launch = types.ModuleType("launch")
    launch.LaunchDescription = lambda actions: list(actions)
    actions = types.ModuleType("launch_ros.actions")
    actions.Node = lambda **kw: nodes.append(kw) or kw
    saved = {k: sys.modules.get(k) for k in ("launch", "launch_ros", "launch_ros.actions")}
    sys.modules.update({"launch": launch, "launch_ros": types.ModuleType("launch_ros"), "launch_ros.actions": actions})
    try:
        scope = {}
        exec(compile(path.read_text(), str(path), "exec"), scope)
        assert len(scope["generate_launch_description"]()) == len(nodes)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return nodes


def test_static_transform_publishes_the_frame_beside_calibrated_urdf(tmp_path, capsys):
    """--format static-transform: a launch file of static_transform_publisher (one per session) and its
    ros2 run line, whose transform maps the instrument points calib predicts with calibrated.urdf alone
    to the URDF's measured point in its root link, with joint-space terms kept (the URDF's own frame,
    not the model's); scipy's scalar-last quaternion reads the rotation independently of Pinocchio."""
    import dataclasses

    from scipy.spatial.transform import Rotation

    ur10 = calib.load_robot(robot="ur10")
    meas = calib.simulate(ur10, 80, noise=2e-5, seed=4, compliance={"shoulder_lift_joint": 2e-5, "elbow_joint": 2e-5},
                          payload_range=(0.0, 5.0), payload=1.0)
    meas = dataclasses.replace(meas, session=np.where(np.arange(len(meas)) % 2, "tue", "mon"))
    result = calib.identify(ur10, meas, model="full", terms="compliance")
    folder = calib.save_calibration(tmp_path / "cal", ur10, result)
    out = tmp_path / "tf.launch.py"
    assert run_export(folder, "static-transform", out) == 0
    printed = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.startswith("ros2 run")]
    nodes = _launch_nodes(out)
    assert [n["executable"] for n in nodes] == ["static_transform_publisher"] * 2 and len(printed) == 2
    cal = calib.load_calibration(folder)
    qv = held_out_joints(ur10, 10, 23)
    model, data = cal.robot.model, cal.robot.model.createData()
    base = []
    for qi in cal.robot.configurations(ur10.chain_names, qv):
        pin.forwardKinematics(model, data, qi)
        base.append(pin.updateFramePlacement(model, data, cal.robot.tool_frame_id).translation)
    for node, words, session in zip(nodes, printed, ("mon", "tue"), strict=True):
        assert words[4:] == node["arguments"]
        args = dict(zip(node["arguments"][::2], node["arguments"][1::2], strict=True))
        assert (args["--frame-id"], args["--child-frame-id"]) == ("world", f"instrument_{session}")
        t = np.array([float(args[f"--{k}"]) for k in "xyz"])
        R = Rotation.from_quat([float(args[f"--{k}"]) for k in ("qx", "qy", "qz", "qw")]).as_matrix()
        p = cal.positions(ur10.chain_names, qv, session=session, terms=False)
        assert np.abs(p @ R.T + t - np.array(base)).max() <= 1e-9
        wrong = result.instrument_T_base_se3(session, terms=True)  # the model's frame misses by more
        assert np.abs(np.array([wrong.actInv(pi) for pi in p]) - np.array(base)).max() > 1e-5
    assert out.read_text().startswith("# written by calib")
    refused(capsys, ["export", "--calibration", str(folder), "--format", "static-transform", "--out",
                     str(tmp_path / "tf.yaml")], "writes a .py file")
