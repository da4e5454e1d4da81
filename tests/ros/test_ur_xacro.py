"""``calib export --format ur-kinematics`` through the real consumer: ur_description's ``ur.urdf.xacro``
(``data/ur-description/``, expanded by PyPI's xacro as ROS does), given the exported kinematics file,
puts ``tool0`` where the calibrated URDF does, on every UR type of ``config/`` (docs/ros.md)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT, refused, snapshot

import calib
from calib.cli.entry import main
from calib.model.sampling import sample_joints
from calib.ros.urkinematics import NO_HASH

xacro = pytest.importorskip("xacro", reason="xacro (the test extra) expands ur_description's xacro")
yaml = pytest.importorskip("yaml", reason="PyYAML (the test extra, with xacro) reads the exported files")

DESCRIPTION = ROOT / "data" / "ur-description"
UR_TYPES = sorted(p.name for p in (DESCRIPTION / "config").iterdir() if (p / "default_kinematics.yaml").is_file())
TOL = 1e-9  # [m] and [rad]: the goal of issue 21


@pytest.fixture(scope="module")
def description(tmp_path_factory) -> Path:
    """A copy of the description whose ``$(find ur_description)`` is its own path (no ROS here)."""
    root = tmp_path_factory.mktemp("xacro") / "ur_description"
    shutil.copytree(DESCRIPTION, root)
    for f in root.rglob("*.xacro"):
        f.write_text(f.read_text().replace("$(find ur_description)", str(root)))
    return root


@pytest.fixture(scope="module")
def expand(description):
    """``expand(ur_type, kinematics=None, tf_prefix="")``: the URDF text ``xacro ur.urdf.xacro`` gives."""

    def run(ur_type: str, kinematics: Path | None = None, tf_prefix: str = "") -> str:
        args = {"ur_type": ur_type, "name": "ur", "tf_prefix": tf_prefix}
        if kinematics is not None:
            args["kinematics_params"] = str(kinematics)
        return xacro.process(str(description / "urdf" / "ur.urdf.xacro"), mappings=args)

    return run


@pytest.fixture(scope="module")
def calibrated(expand, tmp_path_factory):
    """``calibrated(ur_type, tf_prefix="")``: (calibration folder, nominal robot) of a noise-free
    simulated campaign (1 mm / 1 mrad errors on every joint) on the expanded URDF; cached."""
    cache = {}

    def run(ur_type: str, tf_prefix: str = "") -> tuple[Path, calib.Robot]:
        if (ur_type, tf_prefix) not in cache:
            d = tmp_path_factory.mktemp(f"{ur_type}{tf_prefix}")
            (d / "ur.urdf").write_text(expand(ur_type, tf_prefix=tf_prefix))
            robot = calib.load_robot(d / "ur.urdf", tool=f"{tf_prefix}tool0")
            meas = calib.simulate(robot, 30, errors="random", seed=UR_TYPES.index(ur_type))
            result = calib.identify(robot, meas, model="full")
            cache[ur_type, tf_prefix] = (calib.save_calibration(d / "cal", robot, result), robot)
        return cache[ur_type, tf_prefix]

    return run


def tool0(robot: calib.Robot, names: list[str], qv: np.ndarray, frame: str) -> list[pin.SE3]:
    """The frame ``frame`` (a link) of ``robot`` in its root frame at joint values qv (N x n)."""
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId(frame, pin.FrameType.BODY)
    out = []
    for q in robot.configurations(names, qv):
        pin.forwardKinematics(model, data, q)
        out.append(pin.updateFramePlacement(model, data, fid).copy())
    return out


def worst_gap(a: list[pin.SE3], b: list[pin.SE3]) -> tuple[float, float]:
    """Largest distance [m] and rotation angle [rad] between paired frames."""
    dt = max(float(np.linalg.norm(x.translation - y.translation)) for x, y in zip(a, b, strict=True))
    dr = max(float(np.linalg.norm(pin.log3(x.rotation.T @ y.rotation))) for x, y in zip(a, b, strict=True))
    return dt, dr


def export(folder: Path, out: Path, *extra: str) -> None:
    assert main(["export", "--calibration", str(folder), "--format", "ur-kinematics", "--out", str(out), *extra]) == 0


@pytest.mark.parametrize("ur_type", UR_TYPES)
def test_expanded_with_the_exported_file_is_the_calibrated_robot(ur_type, expand, calibrated, tmp_path, capsys):
    folder, nominal = calibrated(ur_type)
    out = tmp_path / "my_robot_calibration.yaml"
    export(folder, out)
    capsys.readouterr()
    values = yaml.safe_load(out.read_text())["kinematics"]
    assert all(isinstance(v, float) for k, seg in values.items() if k != "hash" for v in seg.values())
    expanded = calib.load_robot(expand(ur_type, out), tool="tool0")
    assert expanded.chain_names == nominal.chain_names
    assert [j.kind for j in expanded.chain] == [j.kind for j in nominal.chain]
    target = calib.load_robot(folder / "calibrated.urdf", tool="tool0")
    qv = sample_joints(nominal, 25, np.random.default_rng(100 + UR_TYPES.index(ur_type)))
    names = nominal.chain_names
    got, want = tool0(expanded, names, qv, "tool0"), tool0(target, names, qv, "tool0")
    dt, dr = worst_gap(got, want)
    assert dt <= TOL and dr <= TOL, (dt, dr)
    # not vacuous: the calibrated robot's tool0 is far from the nominal one's at these configurations
    dt_nominal, _ = worst_gap(tool0(nominal, names, qv, "tool0"), want)
    assert dt_nominal > 1e-3, dt_nominal


def test_tf_prefix(expand, calibrated, tmp_path, capsys):
    """An arm expanded with tf_prefix:=left_ (two-arm cells): the file has no prefix, the joints do."""
    folder, nominal = calibrated("ur5e", "left_")
    assert nominal.chain_names[0] == "left_shoulder_pan_joint"
    out = tmp_path / "left.yaml"
    export(folder, out)
    assert "left_shoulder_pan_joint" in capsys.readouterr().out
    expanded = calib.load_robot(expand("ur5e", out, tf_prefix="left_"), tool="left_tool0")
    qv = sample_joints(nominal, 20, np.random.default_rng(7))
    target = calib.load_robot(folder / "calibrated.urdf", tool="left_tool0")
    dt, dr = worst_gap(tool0(expanded, nominal.chain_names, qv, "left_tool0"),
                       tool0(target, nominal.chain_names, qv, "left_tool0"))
    assert dt <= TOL and dr <= TOL, (dt, dr)


def driver_hash(expand_root: Path, kinematics: Path) -> str:
    """The ``kinematics/hash`` hardware parameter as ur_robot_driver's ``ur.ros2_control.xacro`` reads
    it (``${xacro.load_yaml(file)['kinematics']['hash']}``), expanded by xacro."""
    f = expand_root / "hash.xacro"
    f.write_text(f"""<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r">
  <xacro:property name="sec_kinematics" value="${{xacro.load_yaml('{kinematics}')['kinematics']}}"/>
  <hardware><param name="kinematics/hash">${{sec_kinematics['hash']}}</param></hardware>
</robot>""")
    import xml.etree.ElementTree as ET

    return ET.fromstring(xacro.process(str(f))).find("hardware/param").text


def test_hash_given_kept_or_none(calibrated, tmp_path, capsys):
    """--hash is written as given; without it, the calibrated URDF's kinematics/hash parameter (a
    description expanded from the driver's xacro) is kept; else a hash that matches no robot, said."""
    folder, _ = calibrated("ur10")
    out = tmp_path / "given.yaml"
    export(folder, out, "--hash", "calib_17227329492635474227")
    assert "(--hash)" in capsys.readouterr().err
    assert driver_hash(tmp_path, out) == "calib_17227329492635474227"

    out = tmp_path / "none.yaml"
    export(folder, out)
    err = capsys.readouterr().err
    assert driver_hash(tmp_path, out) == NO_HASH
    notes = [line for line in err.splitlines() if line.startswith("note: hash")]
    assert len(notes) == 1 and "--hash" in notes[0] and "does not match" in notes[0], err

    # a calibration of a URDF with the driver's ros2_control block: its hash is the robot's
    copy = tmp_path / "with-hash"
    shutil.copytree(folder, copy)
    urdf = copy / "calibrated.urdf"
    block = '<ros2_control name="ur" type="system"><hardware><param name="kinematics/hash">calib_42</param>' \
            "</hardware></ros2_control>"
    urdf.write_text(urdf.read_text().replace("</robot>", block + "</robot>"))
    out = tmp_path / "kept.yaml"
    export(copy, out)
    assert "hash calib_42: the calibrated URDF's kinematics/hash" in capsys.readouterr().err
    assert driver_hash(tmp_path, out) == "calib_42"


def test_measured_point_is_said_not_dropped(calibrated, tmp_path, capsys):
    folder, _ = calibrated("ur10")
    export(folder, tmp_path / "k.yaml")
    notes = [line for line in capsys.readouterr().err.splitlines() if "measured point" in line]
    assert len(notes) == 1 and "result.json" in notes[0] and "measured_point" in notes[0], notes


def test_a_changed_macro_joint_is_refused(calibrated, expand, tmp_path, capsys):
    """A calibration of a URDF whose flange -> tool0 joint is not the macro's: the xacro would place
    tool0 elsewhere, so no kinematics file can say it; refused, nothing written, the input untouched.
    The same joint edited by hand in calibrated.urdf is refused as not the pair calib wrote."""
    text = expand("ur10")
    i = text.index('<joint name="flange-tool0"')
    j = text.index("</joint>", i)
    (tmp_path / "ur.urdf").write_text(text[:i] + text[i:j].replace('xyz="0 0 0"', 'xyz="0 0 0.1"') + text[j:])
    robot = calib.load_robot(tmp_path / "ur.urdf", tool="tool0")
    folder = calib.save_calibration(tmp_path / "cal", robot, calib.identify(robot, calib.simulate(robot, 30, seed=1),
                                                                           model="full"))
    before = snapshot(tmp_path)
    refused(capsys, ["export", "--calibration", str(folder), "--format", "ur-kinematics", "--out",
                     str(tmp_path / "k.yaml")], "fixed joint 'flange-tool0'", "tool0 elsewhere")
    assert snapshot(tmp_path) == before
    folder, _ = calibrated("ur10")
    copy = tmp_path / "edited"
    shutil.copytree(folder, copy)
    urdf = copy / "calibrated.urdf"
    text = urdf.read_text()
    i = text.index('<joint name="flange-tool0"')
    j = text.index("</joint>", i)
    urdf.write_text(text[:i] + text[i:j].replace('xyz="0 0 0"', 'xyz="0 0 0.1"') + text[j:])
    refused(capsys, ["export", "--calibration", str(copy), "--format", "ur-kinematics", "--out",
                     str(tmp_path / "k.yaml")], "the measured point differs by 100 mm", "edited by hand?")


def docs_block(language: str, needle: str) -> str:
    """The ``language`` block of docs/ros.md that contains ``needle``."""
    text = (ROOT / "docs" / "ros.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split(f"```{language}\n")[1:]]
    (block,) = [b for b in blocks if needle in b]
    return block


def test_the_check_of_the_docs_runs(description, calibrated, tmp_path, capsys):
    """docs/ros.md's five lines (xacro expansion, tool0 against the calibrated URDF) print < 1e-9 m."""
    folder, _ = calibrated("ur10e")
    out = tmp_path / "my_robot_calibration.yaml"
    export(folder, out)
    capsys.readouterr()
    code = docs_block("python", "xacro.process")
    assert code.count("\n") <= 6  # about five lines
    code = (code.replace('"ur.urdf.xacro"', repr(str(description / "urdf" / "ur.urdf.xacro")))
            .replace("my_robot_calibration.yaml", str(out))
            .replace("cal/calibrated.urdf", str(folder / "calibrated.urdf")))
    exec(code, {})
    printed = capsys.readouterr().out.split()
    assert printed[-1] == "m" and float(printed[0]) <= TOL, printed


def test_joint_origins_in_a_xacro_of_ones_own(expand, calibrated, tmp_path, capsys):
    """docs/ros.md's xacro macro, given the joint-origins file, in place of every joint's <origin> of
    the nominal URDF (made a xacro of one's own): xacro expands it to the calibrated robot."""
    folder, nominal = calibrated("ur10")
    out = tmp_path / "origins.yaml"
    assert main(["export", "--calibration", str(folder), "--format", "joint-origins", "--out", str(out)]) == 0
    capsys.readouterr()
    text = expand("ur10")
    for name in nominal.chain_names:  # the joint's own <origin .../> (its first after the name)
        i = text.index(f'<joint name="{name}"')
        j, k = text.index("<origin", i), text.index("/>", text.index("<origin", i)) + 2
        text = text[:j] + f'<xacro:calibrated_origin joint="{name}"/>' + text[k:]
    macro = docs_block("xml", "calibrated_origin").replace("origins.yaml", str(out))
    i = text.index(">", text.index("<robot")) + 1
    text = text[:i].replace("<robot", '<robot xmlns:xacro="http://www.ros.org/wiki/xacro"') + macro + text[i:]
    (tmp_path / "mine.urdf.xacro").write_text(text)
    mine = calib.load_robot(xacro.process(str(tmp_path / "mine.urdf.xacro")), tool="tool0")
    target = calib.load_robot(folder / "calibrated.urdf", tool="tool0")
    qv = sample_joints(nominal, 20, np.random.default_rng(8))
    dt, dr = worst_gap(tool0(mine, nominal.chain_names, qv, "tool0"), tool0(target, nominal.chain_names, qv, "tool0"))
    assert dt <= TOL and dr <= TOL, (dt, dr)


def test_the_benchmark_runs(capsys):
    """benchmarks/ros_export.py --small: its rows hold the goal; no timing asserted."""
    from conftest import benchmark

    assert benchmark("ros_export").main(["--small"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.startswith(("ur10 ", "ur5e "))]
    assert len(rows) == 2
    for r in rows:
        assert float(r[4]) <= TOL and float(r[5]) <= TOL  # the file loses nothing
        assert float(r[6]) > 1.0  # the nominal description is millimetres away
        assert float(r[7]) < 100.0  # the real robot through the file: tens of um with 20 um noise


@pytest.mark.parametrize("case", ["rail", "axis", "type", "renamed", "unchanged"])
def test_what_the_file_cannot_say_is_refused(case, expand):
    """ur_origins on edited expansions: a calibrated joint that is not one of the six (a rail under the
    arm), a joint not about z, a joint of another type, a joint missing; the expansion itself passes
    and gives back the kinematics file it was expanded with."""
    from calib.exceptions import ExportError
    from calib.ros.urkinematics import SEGMENTS, ur_origins

    text = expand("ur5e")
    six = [s[1] for s in SEGMENTS]
    chain, needle = six, None
    if case == "rail":
        chain, needle = ["base_joint", *six], "joint 'base_joint' is calibrated but is not one of the UR arm's six"
    elif case == "axis":
        i = text.index('<joint name="elbow_joint"')
        text = text[:i] + text[i:].replace('<axis xyz="0 0 1"/>', '<axis xyz="0 1 0"/>', 1)
        needle = "joint 'elbow_joint' turns about '0 1 0', not about z"
    elif case == "type":
        text = text.replace('name="wrist_1_joint" type="revolute"', 'name="wrist_1_joint" type="prismatic"')
        needle = "joint 'wrist_1_joint' is a prismatic joint from 'forearm_link' to 'wrist_1_link'"
    elif case == "renamed":
        text = text.replace('name="wrist_2_joint"', 'name="wrist_2"')
        needle = "the calibrated URDF has no joint 'wrist_2_joint'"
    if needle is None:
        prefix, origins = ur_origins(text, chain)
        default = yaml.safe_load((DESCRIPTION / "config" / "ur5e" / "default_kinematics.yaml").read_text())
        want = {k: ([v["x"], v["y"], v["z"]], [v["roll"], v["pitch"], v["yaw"]])
                for k, v in default["kinematics"].items() if k != "hash"}
        assert prefix == "" and origins == want
        return
    with pytest.raises(ExportError) as e:
        ur_origins(text, chain)
    assert needle in str(e.value) and "\n" not in str(e.value), str(e.value)
