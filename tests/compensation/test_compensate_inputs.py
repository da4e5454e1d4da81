"""``calib compensate``'s inputs: refusals in one line, CSV targets and joint tables (also for ``calib
plan``), and the targets' session.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SCARA, copy_calibration, refused, snapshot

import calib
import calib._util.files
from calib.cli.entry import main


@pytest.mark.parametrize(
    "case, needle",
    [
        ("no_folder", "no such calibration folder"),
        ("bad_json", "result.json"),
        ("hostile_urdf", "DTD or entity"),
        ("nan_targets", "NaN or inf"),
        ("targets_2d", "N x 3"),
    ],
)
def test_compensate_refusals(case, needle, calibration, tmp_path, capsys):
    cal = copy_calibration(calibration, tmp_path / "cal")
    targets = tmp_path / "t.npz"
    np.savez(targets, position=np.array([[0.5, 0.2, 0.3], [0.4, 0.1, 0.3]]))
    if case == "no_folder":
        cal = tmp_path / "none"
    elif case == "bad_json":
        (cal / "result.json").write_text("{ not json")
    elif case == "hostile_urdf":
        text = (cal / "calibrated.urdf").read_text()
        (cal / "calibrated.urdf").write_text(text.replace("<robot", '<!DOCTYPE r [<!ENTITY x "1">]>\n<robot', 1))
    elif case == "nan_targets":
        np.savez(targets, position=np.array([[0.5, np.nan, 0.3]]))
    elif case == "targets_2d":
        np.savez(targets, position=np.zeros((3, 2)))
    before = snapshot(tmp_path)
    out = tmp_path / "c.npz"
    refused(capsys, ["compensate", "--calibration", str(cal), "--targets", str(targets), "--out", str(out)], needle)
    assert not out.exists() and snapshot(tmp_path) == before


def test_compensate_and_plan_read_csv_targets_and_joints(tmp_path, capsys, scara_camp):
    robot, meas = scara_camp
    cal = tmp_path / "cal"
    calib.save_calibration(cal, robot, calib.identify(robot, meas))
    calib.save_measurements(tmp_path / "m.csv", meas)
    ref = tmp_path / "ref.csv"
    ref.write_text("joint1,joint2,joint3\n" + "\n".join(",".join(repr(float(v)) for v in q) for q in meas.q[:4]))
    assert main(["compensate", "--calibration", str(cal), "--nominal-joints", str(ref), "--out",
                 str(tmp_path / "c.npz")]) == 0
    assert len(np.load(tmp_path / "c.npz")["q"]) == 4
    assert main(["compensate", "--calibration", str(cal), "--targets", str(tmp_path / "m.csv"), "--out",
                 str(tmp_path / "t.npz")]) == 0
    assert main(["plan", "--urdf", str(SCARA), "--poses", "5", "--noise", "1e-5", "--candidates", "300",
                 "--workspace", "100", "--measured", str(tmp_path / "m.csv"), "--out", str(tmp_path / "p.npz")]) == 0
    capsys.readouterr()
    # a q / position row mismatch names both
    np.savez(tmp_path / "bad.npz", q=meas.q[:5], joint_names=np.array(meas.joint_names), position=meas.position[:4])
    refused(capsys, ["compensate", "--calibration", str(cal), "--targets", str(tmp_path / "bad.npz"), "--out",
                     str(tmp_path / "b.npz")], "q has 5 rows but position 4")


def test_compensate_uses_the_targets_session(tmp_path, capsys, ur5):
    from conftest import sessions_campaign

    meas, _, _, _ = sessions_campaign(ur5, 40, seed=6, sessions=["a", "b"])
    cal = tmp_path / "cal"
    calib.save_calibration(cal, ur5, calib.identify(ur5, meas, model="full"))
    at = np.flatnonzero(meas.session == "b")[:4]
    targets = tmp_path / "t.npz"  # measured in session b's instrument frame, seeded at the nominal joints
    np.savez(targets, position=meas.position[at], q=meas.q[at], joint_names=np.array(meas.joint_names))
    argv = ["compensate", "--calibration", str(cal), "--targets", str(targets), "--out", str(tmp_path / "c.npz")]
    refused(capsys, argv, "from 2 sessions (a, b)", "--session NAME")
    refused(capsys, [*argv, "--session", "zz"], "no session 'zz'")
    assert main([*argv, "--session", "b"]) == 0
    res = np.load(tmp_path / "c.npz")
    # the measured joints put the calibrated point on the targets: compensation finds them again
    assert res["converged"].all() and np.abs(res["q"] - meas.q[at]).max() < 1e-3


@pytest.fixture(scope="module")
def compliant(tmp_path_factory):
    """A UR10 calibration with compliance (simulated 0 .. 5 kg) and one with harmonics alone."""
    ur10 = calib.load_robot(robot="ur10", tool="tool0")
    d = tmp_path_factory.mktemp("terms")
    meas = calib.simulate(ur10, 100, noise=2e-5, seed=3, compliance={"shoulder_lift_joint": 5e-6,
                                                                     "elbow_joint": 8e-6}, payload_range=(0.0, 5.0))
    calib.save_calibration(d / "cal", ur10, calib.identify(ur10, meas, model="full", terms="compliance"))
    calib.save_calibration(d / "harm", ur10, calib.identify(ur10, meas, model="full", terms="harmonics"))
    calib.save_measurements(d / "m.npz", meas)
    return ur10, meas, d


def test_compensate_reads_every_payload_and_says_what_it_ignores(compliant, tmp_path, capsys):
    """Round 3, items 9 and 16: `--nominal-joints` ignored its file's payload array; a misspelt one
    (`payloads`, `payload_mass`: a 408 um miss instead of 7.5) was ignored silently; `--payload` on a
    harmonics-only calibration said nothing; payload columns of a targets CSV were "unknown joint names"."""
    ur10, meas, d = compliant
    q = meas.q[:4]
    cal = calib.load_calibration(d / "cal")
    expected = calib.compensate(cal, calib.compensation.correction.nominal_targets(cal, ur10, meas.joint_names, q),
                                q_seed=q, joint_names=meas.joint_names, trajectory=True, payload=3.0).q
    names = np.array(meas.joint_names)
    np.savez(tmp_path / "traj.npz", q=q, joint_names=names, payload=np.tile([3.0, 0, 0, 0], (4, 1)))
    argv = ["compensate", "--calibration", str(d / "cal"), "--out", str(tmp_path / "c.npz")]
    assert main([*argv, "--nominal-joints", str(tmp_path / "traj.npz")]) == 0
    np.testing.assert_allclose(np.load(tmp_path / "c.npz")["q"], expected, rtol=0, atol=1e-9)
    refused(capsys, [*argv, "--nominal-joints", str(tmp_path / "traj.npz"), "--payload", "3", "--force"],
            "holds a payload per target and --payload is given too")
    for key in ("payloads", "payload_mass"):
        np.savez(tmp_path / "t.npz", position=meas.position[:4], q=q, joint_names=names, **{key: np.full(4, 3.0)})
        assert main([*argv, "--targets", str(tmp_path / "t.npz"), "--force"]) == 0
        assert f"warning: {tmp_path / 't.npz'}: ignored array(s) {key}: the payload is read from the array " \
               "'payload'" in capsys.readouterr().err
    assert main(["compensate", "--calibration", str(d / "harm"), "--targets", str(tmp_path / "t.npz"), "--payload",
                 "3", "--out", str(tmp_path / "h.npz")]) == 0
    assert "change nothing: the calibration has no compliance (joint-space terms without a compliance)" in \
        capsys.readouterr().err
    csv = tmp_path / "t.csv"
    rows = [",".join(repr(float(v)) for v in (*meas.position[i], *q[i], 3.0, 0, 0, 0)) for i in range(4)]
    csv.write_text(",".join(["x", "y", "z", *names, "payload_mass", "payload_x", "payload_y", "payload_z"]) + "\n"
                   + "\n".join(rows) + "\n")
    assert main([*argv, "--targets", str(csv), "--force"]) == 0
    targets_q = np.load(tmp_path / "c.npz")["q"]
    np.testing.assert_allclose(targets_q, calib.compensate(cal, meas.position[:4], q_seed=q, joint_names=names,
                                                           payload=3.0).q, rtol=0, atol=1e-9)
