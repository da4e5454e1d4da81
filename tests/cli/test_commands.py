"""The command line, in-process: success paths, and every refusal is one line with exit code 2,
no traceback, no output left behind and inputs untouched."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import arm_urdf, refused, snapshot

import calib
from calib._util.text import length
from calib.cli.entry import main


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """A SCARA campaign written by the CLI (seed errors, 6x6x1 grid)."""
    path = tmp_path_factory.mktemp("campaign") / "scara.npz"
    assert main(["simulate", "--robot", "scara", "--errors", "seed", "--grid", "6x6x1", "--out", str(path)]) == 0
    return path


def test_simulate_and_identify(tmp_path, capsys):
    data, out = tmp_path / "m.npz", tmp_path / "out"
    assert main(["simulate", "--robot", "ur5", "--poses", "40", "--noise", "1e-5", "--seed", "3",
                 "--out", str(data)]) == 0
    stdout = capsys.readouterr().out
    assert data.is_file() and "40 poses" in stdout
    meas = calib.load_measurements(data)
    assert len(meas) == 40 and meas.position.shape == (40, 3)
    assert float(meas.extras["noise"]) == 1e-5

    assert main(["identify", "--robot", "ur5", "--data", str(data), "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert (out / "calibrated.urdf").is_file() and (out / "result.json").is_file()
    result = calib.CalibrationResult.load(out / "result.json")
    assert "residual RMS before" in stdout and "after" in stdout
    assert f"before {length(result.rms_before)}" in stdout
    assert f"after {length(result.rms_after)}" in stdout
    assert result.rms_after < 2e-5 < 1e-3 < result.rms_before


def test_identify_scara_with_urdf_path(campaign, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["identify", "--urdf", str(calib.robot.ROBOTS_DIR / "scara.urdf"), "--data", str(campaign),
                 "--out", str(out), "--fix-base"]) == 0
    stdout = capsys.readouterr().out
    result = calib.CalibrationResult.load(out / "result.json")
    assert result.fix_base and result.rms_after < 1e-9
    assert "residual RMS before 88." in stdout  # the seed's 88 mm, instrument = base


def test_robots_lists_known(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    names = {line.split()[0] for line in out.splitlines()}
    assert {"scara", "ur5", "panda"} <= names


def test_existing_output_refused_without_force(campaign, tmp_path, capsys):
    """An output calib wrote is replaced only with --force; one it did not write never."""
    inputs = snapshot(campaign.parent)
    # simulate: an existing file calib did not write, then one it wrote
    target = tmp_path / "exists.npz"
    target.write_bytes(b"precious")
    for force in ([], ["--force"]):
        refused(capsys, ["simulate", "--robot", "scara", "--out", str(target), *force], "not written by calib")
    assert target.read_bytes() == b"precious"
    target.unlink()
    assert main(["simulate", "--robot", "scara", "--out", str(target)]) == 0
    refused(capsys, ["simulate", "--robot", "scara", "--out", str(target)], "already exists", "--force")
    assert main(["simulate", "--robot", "scara", "--seed", "1", "--out", str(target), "--force"]) == 0
    assert len(calib.load_measurements(target)) == 50
    # identify: an existing folder calib wrote
    out = tmp_path / "out"
    assert main(["identify", "--robot", "scara", "--data", str(campaign), "--out", str(out)]) == 0
    before = snapshot(out)
    capsys.readouterr()
    refused(capsys, ["identify", "--robot", "scara", "--data", str(campaign), "--out", str(out)], "already exists")
    assert snapshot(out) == before
    assert main(["identify", "--robot", "scara", "--data", str(campaign), "--out", str(out), "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["calib-manifest.json", "calibrated.urdf", "nominal.urdf",
                                                     "result.json"]
    assert snapshot(campaign.parent) == inputs
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists.npz", "out"]  # no temporaries


def test_unknown_robot_lists_known_robots(tmp_path, capsys):
    err = refused(capsys, ["simulate", "--robot", "no_such_bot", "--out", str(tmp_path / "m.npz")],
                   "no_such_bot", "scara", "ur5", "panda")
    assert "known robots" in err
    assert list(tmp_path.iterdir()) == []


# -- refused inputs: each leaves no output and the inputs byte-identical ----------------------------


def _write_pickled(path):
    np.savez(path, q=np.array([[0.0, 0.1, -0.1]] * 5, dtype=object),
             joint_names=np.array(["joint1", "joint2", "joint3"]), position=np.zeros((5, 3)))


def _write_renamed(path, campaign):
    meas = calib.load_measurements(campaign)
    np.savez(path, q=meas.q, joint_names=np.array(["joint1", "elbow", "joint3"]), position=meas.position)


HOSTILE = """<?xml version="1.0"?>
<!DOCTYPE robot [ <!ENTITY len "0.45"> ]>
<robot name="evil"><link name="a"/><link name="b"/>
<joint name="j" type="revolute"><parent link="a"/><child link="b"/><origin xyz="&len; 0 0"/>
<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>
"""

BRANCHED = """<?xml version="1.0"?>
<robot name="branched"><link name="base"/><link name="a"/><link name="b"/>
<joint name="ja" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
<joint name="jb" type="revolute"><parent link="base"/><child link="b"/><origin xyz="0.1 0 0"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>
"""


@pytest.mark.parametrize(
    "case",
    ["pickled", "missing_data", "doctype", "entity_only", "tool_on_base", "tool_unknown", "several_tips",
     "unknown_joints", "missing_urdf", "bad_components"],
)
def test_refused_input_leaves_nothing(case, campaign, tmp_path, capsys):
    data = tmp_path / "data.npz"
    urdf = tmp_path / "robot.urdf"
    data.write_bytes(campaign.read_bytes())
    urdf.write_text(arm_urdf())
    robot_args = ["--urdf", str(urdf)]
    needles: tuple[str, ...] = ()
    extra: list[str] = []
    if case == "pickled":
        _write_pickled(data)
        robot_args, needles = ["--robot", "scara"], ("pickle",)
    elif case == "missing_data":
        data.unlink()
        data = tmp_path / "nope.npz"
        robot_args, needles = ["--robot", "scara"], ("nope.npz", "no such file")
    elif case == "doctype":
        urdf.write_text(HOSTILE)
        needles = ("DTD or entity",)
    elif case == "entity_only":
        urdf.write_text(arm_urdf().replace("<robot name", '<!ENTITY x "1">\n<robot name', 1))
        needles = ("DTD or entity",)
    elif case == "tool_on_base":
        extra, needles = ["--tool", "base"], ("'base'", "not moved by any joint")
    elif case == "tool_unknown":
        extra, needles = ["--tool", "flange"], ("'flange'", "tip", "l3")  # lists the valid links
    elif case == "several_tips":
        urdf.write_text(BRANCHED)
        needles = ("several tip links", "--tool")
    elif case == "unknown_joints":
        _write_renamed(data, campaign)
        robot_args, needles = ["--robot", "scara"], ("'elbow'", "joint1", "joint2", "joint3")
    elif case == "missing_urdf":
        urdf.unlink()
        urdf = tmp_path / "missing.urdf"
        robot_args, needles = ["--urdf", str(urdf)], ("missing.urdf", "no such file")
    elif case == "bad_components":
        robot_args, needles, extra = ["--robot", "scara"], ("components",), ["--components", "xq"]
    before = snapshot(tmp_path)
    out = tmp_path / "out"
    refused(capsys, ["identify", *robot_args, *extra, "--data", str(data), "--out", str(out)], *needles)
    assert not out.exists()
    assert snapshot(tmp_path) == before  # inputs byte-identical, no temporaries
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(before)


def test_failed_identification_leaves_nothing(tmp_path, capsys):
    """UR10 data identified with the UR5 model (same joint names): an insane solution is refused."""
    data, out = tmp_path / "ur10.npz", tmp_path / "out"
    assert main(["simulate", "--robot", "ur10", "--poses", "40", "--out", str(data)]) == 0
    capsys.readouterr()
    before = data.read_bytes()
    err = refused(capsys, ["identify", "--robot", "ur5", "--data", str(data), "--out", str(out)])
    assert "beyond sane bounds" in err or "did not converge" in err
    assert not out.exists() and data.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ur10.npz"]


def test_simulate_seed_errors_need_the_scara(tmp_path, capsys):
    refused(capsys, ["simulate", "--robot", "ur5", "--errors", "seed", "--out", str(tmp_path / "m.npz")],
             "--errors random")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv", [["simulate", "--robot", "scara", "--poses", "0"],
                                  ["simulate", "--robot", "scara", "--noise", "-1"],
                                  ["simulate", "--robot", "scara", "--grid", "6xa"]])
def test_argument_validation(argv, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main([*argv, "--out", str(tmp_path / "m.npz")])
    assert e.value.code == 2
    assert "Traceback" not in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
