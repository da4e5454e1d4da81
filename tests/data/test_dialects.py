"""CSV dialects, column mappings, Euler orders and the UR10 laser-tracker export read as it is."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT

import calib
from calib.cli.entry import main
from calib.data.columns import euler_matrix
from calib.data.csvread import load_csv
from calib.data.dialect import parse_column_map, sniff

LASER = ROOT / "data" / "ur10-laser-tracker" / "measurements_grid.csv"
MAPPING = {"x": "measurement_x", "y": "measurement_y", "z": "measurement_z",
           "rx": "measurement_rx", "ry": "measurement_ry", "rz": "measurement_rz"}
UR_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint")


@pytest.fixture(scope="module")
def ur10():
    return calib.load_robot(robot="ur10", tool="tool0")


def _write(path, header, rows, delimiter=";", decimal=","):
    """A CSV in the given dialect, every number with repr precision (17 significant digits)."""
    cell = (lambda v: repr(float(v)).replace(".", decimal)) if decimal == "," else (lambda v: repr(float(v)))
    path.write_text("\n".join([delimiter.join(header), *(delimiter.join(map(cell, r)) for r in rows)]) + "\n")


@pytest.mark.parametrize(("delimiter", "decimal"), [(";", ","), ("\t", ","), ("\t", "."), (",", ".")])
@pytest.mark.parametrize("given", [False, True])
def test_round_trip_exact(tmp_path, delimiter, decimal, given):
    rng = np.random.default_rng(1)
    q = rng.uniform(-3, 3, (40, 3)) * 10.0 ** rng.integers(-9, 2, (40, 3))
    p = rng.normal(size=(40, 3)) * 10.0 ** rng.integers(-12, 1, (40, 3))
    std = rng.uniform(1e-6, 1e-4, (40, 3))
    _write(tmp_path / "m.csv", ["j1", "j2", "j3", "x", "y", "z", "x_std", "y_std", "z_std"], np.hstack([q, p, std]),
           delimiter, decimal)
    opts = {"delimiter": delimiter, "decimal": decimal} if given else {}
    meas = load_csv(tmp_path / "m.csv", **opts)
    assert meas.joint_names == ("j1", "j2", "j3")
    assert np.array_equal(meas.q, q) and np.array_equal(meas.position, p)  # to the last digit
    assert np.array_equal(meas.extras["position_std"], std)
    assert np.array_equal(meas.subset(np.arange(5, 9)).extras["position_std"], std[5:9])


def test_sniffer():
    assert sniff(["a;b;c", "1,5;2;3"]).decimal == ","
    assert sniff(["a;b;c", "1.5;2;3"]).decimal == "."
    assert sniff(["a,b,c", "1.5,2,3"]).delimiter == ","
    assert sniff(["a\tb", "1,5\t2"]).describe() == "delimiter tab, decimal ','"
    assert sniff(["abc", "1"]).delimiter == ","  # nothing splits: the default, the reader then reports


def _elementary(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "xyz", "xzy", "yxz", "yzx", "zxy", "zyx"]


@pytest.mark.parametrize("order", ORDERS)
def test_euler_orders_against_elementary_products(order):
    """Intrinsic ABC: R = R_A R_B R_C (each about the moved axes); extrinsic abc: R = R_c R_b R_a."""
    rng = np.random.default_rng(len(order) + ORDERS.index(order))
    angles = rng.uniform(-np.pi, np.pi, (6, 3))  # about x, y, z
    for a, R in zip(angles, euler_matrix(order, angles), strict=True):
        factors = [_elementary(ax, a["xyz".index(ax)]) for ax in order.lower()]
        expected = np.linalg.multi_dot(factors if order.isupper() else factors[::-1])
        np.testing.assert_allclose(R, expected, atol=1e-14)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_orders_against_scipy(order):
    """The same matrices as scipy's Rotation.from_euler (an independent implementation)."""
    from scipy.spatial.transform import Rotation

    angles = np.random.default_rng(ORDERS.index(order)).uniform(-np.pi, np.pi, (50, 3))  # about x, y, z
    seq = ["xyz".index(a) for a in order.lower()]
    np.testing.assert_allclose(euler_matrix(order, angles), Rotation.from_euler(order, angles[:, seq]).as_matrix(),
                               rtol=0, atol=1e-14)


def test_euler_columns_in_a_file(tmp_path, ur5):
    rng = np.random.default_rng(3)
    deg = rng.uniform(-170, 170, (5, 3))
    rows = np.hstack([np.ones((5, 3)), deg, rng.uniform(-1, 1, (5, 1))])
    _write(tmp_path / "p.csv", ["px", "py", "pz", "ax", "ay", "az", "shoulder_pan_joint"], rows)
    cols = {"x": "px", "y": "py", "z": "pz", "rx": "ax", "ry": "ay", "rz": "az"}
    for order in ("XYZ", "zyx"):
        meas = load_csv(tmp_path / "p.csv", columns=cols, euler=order, angles="deg", joint_angles="rad", robot=ur5)
        np.testing.assert_allclose(meas.pose[:, :3, :3], euler_matrix(order, np.deg2rad(deg)), atol=1e-15)
        np.testing.assert_array_equal(meas.q[:, 0], rows[:, 6])  # joints stayed in rad
    # calib's own phix, phiy, phiz default stays roll-pitch-yaw, which is extrinsic xyz
    r = np.deg2rad(deg[0])
    np.testing.assert_allclose(pin.rpy.rpyToMatrix(*r), euler_matrix("xyz", r[None])[0], atol=1e-15)


def test_laser_tracker_file_loads_as_it_is(ur10):
    meas = load_csv(LASER, units="mm", angles="deg", joint_angles="rad", euler="XYZ", columns=MAPPING, robot=ur10)
    assert len(meas) == 11_911 and meas.pose.shape == (11_911, 4, 4) and meas.joint_names == UR_JOINTS
    assert meas.ignored_columns == ("Timestamp", "Goal x", "Goal y", "Goal z", "Goal roll", "Goal pitch", "Goal yaw",
                                    "measurement_temperature")
    dist = np.linalg.norm(meas.points, axis=1)
    assert 1.0 < dist.min() and dist.max() < 4.0  # the tracker 1-4 m away, in metres
    R = meas.pose[:, :3, :3]
    assert np.abs(np.einsum("nba,nbc->nac", R, R) - np.eye(3)).max() < 1e-14
    # first data row (line 2): 2361,9831;-1368,5474;119,39713 mm; -90,409151;-59,885105;-90,887438 deg
    np.testing.assert_array_equal(meas.pose[0, :3, 3], np.array([2361.9831, -1368.5474, 119.39713]) * 1e-3)
    a = np.deg2rad([-90.409151, -59.885105, -90.887438])
    Rx, Ry, Rz = (_elementary(ax, v) for ax, v in zip("xyz", a, strict=True))
    np.testing.assert_allclose(R[0], Rx @ Ry @ Rz, atol=1e-15)
    np.testing.assert_array_equal(meas.q[0], [-1.5708, -1.5708, 0.0, -1.5708, 0.0, 0.0])
    assert meas.lines[0] == 2 and meas.lines[-1] == 11_912


def test_identify_laser_tracker_subset(tmp_path, capsys):
    """The recipe of docs/real-data.md on 300 rows: completes with a sub-millimetre RMS after."""
    lines = LASER.read_text().splitlines()
    (tmp_path / "lt.csv").write_text("\n".join(lines[:301]) + "\n")
    (tmp_path / "lt.map").write_text("# laser tracker\n" + "".join(f"{k} = {v}\n" for k, v in MAPPING.items()))
    out = tmp_path / "cal"
    argv = ["identify", "--robot", "ur10", "--tool", "tool0", "--data", str(tmp_path / "lt.csv"), "--units", "mm",
            "--angles", "deg", "--joint-angles", "rad", "--euler", "XYZ", "--columns", str(tmp_path / "lt.map"),
            "--out", str(out)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "note: ignored columns Timestamp, Goal x" in err and err.count("note: ignored") == 1
    result = json.loads((out / "result.json").read_text())
    assert result["n_poses"] == 300 and result["measurement"] == "pose"
    assert result["rms_after"] < 1e-3 < result["rms_before"]
    assert result["data_options"] == {"units": "mm", "angles": "deg", "joint_angles": "rad", "columns": MAPPING,
                                      "euler": "XYZ"}
    from calib.report.data import compute

    d = compute(out, tmp_path / "lt.csv")  # report reads the file as identify did
    assert len(d.measurements) == 300
    assert np.sqrt(np.mean(d.norm(d.error_after) ** 2)) == pytest.approx(result["rms_after"], rel=1e-6)


def test_mapping_file_syntax():
    assert parse_column_map("# c\n\nx = a b\n y=c \n") == {"x": "a b", "y": "c"}
    bad = [("x a\n", "line 1: expected 'key = column name'"), ("x=a\nx=b\n", "line 2: key 'x' given twice")]
    for text, match in bad:
        with pytest.raises(calib.DataError, match=match):
            parse_column_map(text)


@pytest.mark.parametrize(
    ("text", "options", "match"),
    [
        ("a;b;c;j\n1;2;3;0,1\n", {"columns": {"x": "a", "y": "b", "w": "c"}}, r"unknown column key\(s\) 'w'"),
        ("a;b;c;j\n1;2;3;0,1\n", {"columns": {"x": "a", "y": "b", "z": "nope"}},
         r"column 'nope' \(mapped to 'z'\) is not in the header; header: a, b, c, j"),
        ("a;b;c;j\n1;2;3;0,1\n", {"columns": {"x": "a", "y": "a", "z": "c"}}, "mapped to both 'x' and 'y'"),
        ("x;y;z;j\n1;2;3;0,1\n1;2;3;zz\n", {}, r"line 3, column 4 \(D, 'j'\): 'zz' is not a number"),
        ("x;y;z;j\n1;2;3;0,1\n1;2;3;1.5\n", {}, r"line 3, column 4 \(D, 'j'\): '1.5' has a '.' but the decimal mark"),
        ("x,y,z,j\n1,2,3,4\n", {"decimal": ",", "delimiter": ","}, "a decimal comma needs another delimiter"),
        ("x;y;z;rx;ry;rz;j\n1;2;3;0;0;0;1\n", {"euler": "ZYZ"}, "proper Euler orders such as ZYZ"),
        ("x;y;z;qx;qy;qz;qw;j\n1;2;3;0;0;0;1;1\n", {"euler": "XYZ"}, "these are a quaternion"),
    ],
    ids=["unknown_key", "missing_column", "two_keys", "bad_cell", "dot_in_comma_file", "comma_comma", "proper_euler",
         "euler_quaternion"],
)
def test_bad_dialect_input_refused(tmp_path, text, options, match):
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(calib.DataError, match=match):
        load_csv(tmp_path / "bad.csv", **options)


def test_cli_errors_are_one_line(tmp_path, capsys, ur5):
    (tmp_path / "m.csv").write_text("a;b;c;shoulder_pan_joint\n1;2;3;0,1\n1;2;4;0,2\n")
    base = ["identify", "--robot", "ur5", "--data", str(tmp_path / "m.csv"), "--out", str(tmp_path / "o")]
    assert main([*base, "--column", "x=a", "--column", "y=b", "--column", "zz=c"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "unknown column key(s) 'zz'" in err
    assert main([*base, "--column", "x=a", "--column", "y=b", "--column", "z=C"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error: " in err and "column 'C' (mapped to 'z') is not in the header" in err
    assert main([*base, "--columns", str(tmp_path / "missing.map")]) == 2
    assert "missing.map: no such file" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main([*base, "--euler", "ZYZ"])
    assert e.value.code == 2 and "proper Euler orders such as ZYZ" in capsys.readouterr().err
    calib.save_measurements(tmp_path / "m.npz", calib.simulate(ur5, 5, seed=0))
    assert main(["identify", "--robot", "ur5", "--data", str(tmp_path / "m.npz"), "--out", str(tmp_path / "o"),
                 "--delimiter", ";"]) == 2
    assert "--delimiter apply to CSV files" in capsys.readouterr().err
