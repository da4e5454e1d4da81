"""CSV input: the real UR10 file as it is, conventions, units, and CSV == npz."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT, held_out_joints, identified_positions

import calib
from calib.data.csvread import load_csv

UR10_CSV = ROOT / "data" / "ur10-camera" / "calibration.csv"


def test_ur10_file_loads_as_it_is():
    meas = load_csv(UR10_CSV)
    assert len(meas) == 23 and meas.n_markers == 1
    assert meas.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                                "wrist_2_joint", "wrist_3_joint")
    first = np.array(UR10_CSV.read_text().splitlines()[1].split(","), float)
    np.testing.assert_allclose(meas.pose[0, :3, 3], first[:3])
    # phix1, phiy1, phiz1 = roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)
    np.testing.assert_allclose(meas.pose[0, :3, :3], pin.rpy.rpyToMatrix(*first[3:6]), atol=1e-15)
    np.testing.assert_allclose(meas.q[0], first[6:])


def _write_csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")


def test_csv_and_npz_identical(tmp_path, ur5):
    meas = calib.simulate(ur5, 30, noise=1e-4, seed=4)
    calib.save_measurements(tmp_path / "m.npz", meas)
    header = ["x", "y", "z", *meas.joint_names]
    _write_csv(tmp_path / "m.csv", header, np.hstack([1e3 * meas.position, np.rad2deg(meas.q)]))
    a = calib.identify(ur5, calib.load_measurements(tmp_path / "m.npz"))
    b = calib.identify(ur5, calib.load_measurements(tmp_path / "m.csv", units="mm", angles="deg", robot=ur5))
    # the same fit: same residuals and the same predictions (the values of the parameters in the
    # complete model's 2 exact dependencies are not unique, so they are not compared)
    assert abs(a.rms_after - b.rms_after) < 1e-12
    qt = held_out_joints(ur5, 20, 4)
    np.testing.assert_allclose(identified_positions(ur5, a, qt), identified_positions(ur5, b, qt), atol=1e-9)


@pytest.mark.parametrize("kind", ["quaternion", "rotvec", "rpy", "rpy_deg"])
def test_orientation_conventions(tmp_path, kind, ur5):
    rng = np.random.default_rng(0)
    R = [pin.exp3(rng.uniform(-1, 1, 3)) for _ in range(3)]
    if kind == "quaternion":
        o, cols = [pin.Quaternion(r).coeffs() for r in R], ["qx", "qy", "qz", "qw"]  # scalar last
    elif kind == "rotvec":
        o, cols = [pin.log3(r) for r in R], ["rx", "ry", "rz"]
    else:
        o, cols = [pin.rpy.matrixToRpy(r) for r in R], ["phix", "phiy", "phiz"]
    deg = kind == "rpy_deg"
    rows = [np.r_[1.0, 2.0, 3.0, np.rad2deg(v) if deg else v, 10.0 if deg else 0.1] for v in o]
    _write_csv(tmp_path / "p.csv", ["x", "y", "z", *cols, "shoulder_pan_joint"], rows)
    meas = load_csv(tmp_path / "p.csv", angles="deg" if deg else "rad", robot=ur5)
    for a, b in zip(meas.pose[:, :3, :3], R, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    assert meas.q[0, 0] == pytest.approx(np.deg2rad(10.0) if deg else 0.1)
    if deg:
        with pytest.raises(calib.DataError, match="needs the robot"):
            load_csv(tmp_path / "p.csv", angles="deg")


def test_markers_with_blank_cells(tmp_path):
    header = ["x1", "y1", "z1", "x2", "y2", "z2", "j1"]
    (tmp_path / "m.csv").write_text(",".join(header) + "\n1,2,3,,,,0.1\n1,2,3,4,5,6,0.2\n")
    meas = load_csv(tmp_path / "m.csv")
    assert meas.position.shape == (2, 2, 3) and np.isnan(meas.position[0, 1]).all()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("a,b\n1,2\n", "no point columns"),
        ("x,y,z,j1\n1,2,3,abc\n", r"line 2, column 4 \(D, 'j1'\): 'abc' is not a number"),
        ("x,y,z,j1\n", "at least one data row"),
        ("x,y,j1\n1,2,3\n", "no point columns|needs x"),
    ],
)
def test_malformed_csv_refused(tmp_path, text, match):
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(calib.DataError, match=match):
        load_csv(tmp_path / "bad.csv")
