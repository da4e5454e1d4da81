"""What the command line says of inputs that are legitimate in form but likely mistaken (round 3,
item 16): each gets a message that names the mistake, or a note, in one line."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import ROOT, refused

import calib
from calib.cli.entry import main
from calib.identification.diagnosis import orientation_convention
from calib.model.jointterms import check_payload
from calib.ros.urkinematics import check_hash


def _usage_error(capsys, argv, *needles):
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and "Traceback" not in err
    for n in needles:
        assert n in err, (n, err)


def test_option_values_that_cannot_be_meant(tmp_path, capsys):
    """--sigma 1e-20 was accepted; --terms '' meant none silently; --terms harmonics,none said
    "got 'none'"; a 30-digit --hash was accepted (UR's are calib_ and at most 20 digits)."""
    ident = ["identify", "--robot", "scara", "--data", str(tmp_path / "m.npz"), "--out", str(tmp_path / "o")]
    _usage_error(capsys, [*ident, "--sigma", "1e-20"], "at least 1e-09 m", "a unit mistake?")
    _usage_error(capsys, [*ident, "--terms", ""], "terms must be 'none' or among compliance, harmonics", "got ''")
    _usage_error(capsys, [*ident, "--terms", "harmonics,none"], "'none' cannot go with other kinds")
    with pytest.raises(calib.ExportError, match="at most 20 digits"):
        check_hash("calib_" + "1" * 30)
    assert check_hash("calib_" + "1" * 19)


def test_identify_notes_and_hints(tmp_path, capsys):
    """--tool-per-session on data without sessions said nothing; an unexpanded .xacro said "no
    moving joints"; the tracker file read without --euler got no orientation hint."""
    meas = calib.simulate(calib.load_robot(robot="scara"), 30, seed=1, noise=1e-5)
    calib.save_measurements(tmp_path / "m.npz", meas)
    assert main(["identify", "--robot", "scara", "--data", str(tmp_path / "m.npz"), "--out", str(tmp_path / "o"),
                 "--model", "full", "--tool-per-session"]) == 0
    assert "note: --tool-per-session changes nothing: the data have one session" in capsys.readouterr().err
    xacro = tmp_path / "arm.urdf.xacro"
    xacro.write_text('<?xml version="1.0"?>\n<robot name="arm" xmlns:xacro="http://www.ros.org/wiki/xacro">\n'
                     '  <xacro:include filename="arm_macro.xacro"/>\n  <xacro:arm prefix=""/>\n  <link name="world"/>\n'
                     "</robot>\n")
    refused(capsys, ["simulate", "--urdf", str(xacro), "--out", str(tmp_path / "s.npz")],
            "a xacro file, not a URDF", "expand it first", "docs/ros.md")
    columns = {"x": "measurement_x", "y": "measurement_y", "z": "measurement_z", "rx": "measurement_rx",
               "ry": "measurement_ry", "rz": "measurement_rz"}
    ur10 = calib.load_robot(robot="ur10", tool="tool0")
    tracker = ROOT / "data" / "ur10-laser-tracker" / "measurements_grid.csv"
    meas = calib.load_measurements(tracker, robot=ur10, units="mm", angles="deg", joint_angles="rad", columns=columns)
    hint = orientation_convention(ur10, meas.subset(np.arange(0, 3000, 10)))
    assert hint and "do not turn as the robot does" in hint and "--euler XYZ is intrinsic" in hint
    read = calib.load_measurements(tracker, robot=ur10, units="mm", angles="deg", joint_angles="rad", euler="XYZ",
                                   columns=columns)
    assert orientation_convention(ur10, read.subset(np.arange(0, 3000, 10))) is None


def test_compensate_messages(calibration, tmp_path, capsys):
    """Targets in millimetres said "1569 m left" with no hint; "0.00500989 m left" stood beside
    "largest miss 5.01 mm"; --session was ignored with --nominal-joints; --calibration file.npz said
    "no such calibration folder"; a calibration of one instrument frame said "session=None"."""
    meas = calib.load_measurements(calibration.parent / "m.npz")
    np.savez(tmp_path / "mm.npz", position=meas.position[:3] * 1000)
    out = ["--out", str(tmp_path / "c.npz")]
    refused(capsys, ["compensate", "--calibration", str(calibration), "--targets", str(tmp_path / "mm.npz"), *out],
            "the targets look like millimetres; give them in metres")
    np.savez(tmp_path / "far.npz", position=meas.position[:2] + [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    assert main(["compensate", "--calibration", str(calibration), "--targets", str(tmp_path / "far.npz"), *out]) == 0
    report = capsys.readouterr().out  # 3 significant digits in the unit the length reads best in, as the head line
    assert re.search(r"target 1: not reached, \d\.\d\d m left", report), report
    np.savez(tmp_path / "traj.npz", q=meas.q[:3], joint_names=np.array(meas.joint_names))
    refused(capsys, ["compensate", "--calibration", str(calibration), "--nominal-joints", str(tmp_path / "traj.npz"),
                     "--session", "0", *out, "--force"], "--session applies to --targets")
    refused(capsys, ["compensate", "--calibration", str(tmp_path / "mm.npz"), "--targets", str(tmp_path / "mm.npz"),
                     "--out", str(tmp_path / "d.npz")], "is a file, not a calibration folder")
    cal = calib.load_calibration(calibration)
    with pytest.raises(calib.UnknownSessionError) as e:
        cal.positions(meas.joint_names, meas.q[:1], session="a")
    assert "session=None" not in str(e.value) and "it has one instrument frame (give no session)" in str(e.value)


def test_simulate_and_fleet_say_what_they_did(tmp_path, capsys):
    """The simulate summary omitted --compliance and --payload; the fleet table said "full" when
    compliance was kept."""
    data = tmp_path / "fleet"
    data.mkdir()
    assert main(["simulate", "--robot", "ur10", "--tool", "tool0", "--poses", "120", "--noise", "2e-5",
                 "--compliance", "shoulder_lift_joint=5e-6,elbow_joint=8e-6", "--payload-range", "0,5",
                 "--out", str(data / "arm1.npz")]) == 0
    said = capsys.readouterr().out
    assert "compliance shoulder_lift_joint 5e-06, elbow_joint 8e-06 rad/(N m), payload 0 .. 5 kg" in said
    assert main(["identify", "--robot", "ur10", "--tool", "tool0", "--data", str(data), "--terms", "compliance",
                 "--model", "full", "--jobs", "1", "--out", str(tmp_path / "out")]) == 0
    table = capsys.readouterr().out
    assert "full+compliance" in table and "full+compliance" in (tmp_path / "out" / "fleet.csv").read_text()


def test_simulated_terms_that_cannot_be_meant(tmp_path, capsys):
    """A compliance with no effect (the SCARA's vertical joints, even with a payload) or an absurd one
    was simulated silently, and --terms compliance on it blamed a missing <inertial>; a NaN payload
    was "a shape problem" without its row."""
    sim = ["simulate", "--out", str(tmp_path / "s.npz")]
    refused(capsys, [*sim, "--robot", "scara", "--compliance", "joint1=1e-4", "--payload", "5"],
            "the compliance of joint1 has no effect", "their axes are along gravity")
    refused(capsys, [*sim, "--robot", "ur10", "--tool", "tool0", "--compliance", "shoulder_lift_joint=1",
                     "--payload", "5"], "no joint is that soft")
    assert main([*sim, "--robot", "scara", "--payload", "5", "--poses", "30"]) == 0
    capsys.readouterr()
    refused(capsys, ["identify", "--robot", "scara", "--data", str(tmp_path / "s.npz"), "--terms", "compliance",
                     "--out", str(tmp_path / "o")], "their axes are along gravity")
    with pytest.raises(calib.DataError, match=r"payload contains NaN or inf \(at pose 3, index 2"):
        check_payload(np.array([[1.0, 0, 0, 0]] * 2 + [[np.nan, 0, 0, 0]]), 3)
