"""A campaign against its robot before anything is solved: arrays and CSV cells that are not numbers or not
finite, joint names, units that look wrong (degrees, millimetres), joint limits, the chain the data move,
mimic joints, pose matrices, repeated poses and session labels (docs/bad-input.md).

Every refusal: exit code 2, one line ``error: ...`` naming the reason, no traceback, nothing written;
a result that may be wrong gets one line ``warning: ...``, kept in result.json's ``warnings``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import SCARA, identify_refused, measure, pose_campaign, refused, save_npz

import calib
import calib._util.files
from calib.cli.entry import main
from calib.exceptions import JointLimitError


def _wide_limits_campaign(scara_robot, truth):
    """Joint 1 measured over +-1.9 rad, beyond the URDF's +-pi/2; positions from the true robot."""
    meas, ev = truth
    q = meas.q.copy()
    q[:, 0] = np.linspace(-1.9, 1.9, len(q))
    return q, measure(scara_robot, ev, q)


BRANCHED = """<?xml version="1.0"?>
<robot name="branched"><link name="base"/><link name="a"/><link name="b"/>
<joint name="ja" type="revolute"><parent link="base"/><child link="a"/><origin xyz="0.3 0 0"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
<joint name="jb" type="revolute"><parent link="base"/><child link="b"/><origin xyz="0.1 0 0"/><axis xyz="0 1 0"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>
"""


def _scara_csv(meas, labels) -> str:
    rows = [",".join([*meas.joint_names, "x", "y", "z", "session"])]
    for i in range(len(meas)):
        rows.append(",".join([*(repr(float(v)) for v in meas.q[i]), *(repr(float(v)) for v in meas.position[i]),
                              labels[i]]))
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("dtype", [complex, bool, str])
def test_non_numeric_q(dtype, tmp_path, capsys, truth):
    meas = truth[0]
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q.astype(dtype), meas.position), "numeric")


def test_object_joint_names(tmp_path, capsys, truth):
    meas = truth[0]

    def write(p):
        np.savez(p, q=meas.q, joint_names=np.array(["joint1", "joint2", "joint3"], dtype=object),
                 position=meas.position)

    identify_refused(capsys, tmp_path, write, "pickled or object arrays")


def test_nan_in_q(tmp_path, capsys, truth):
    meas = truth[0]
    q = meas.q.copy()
    q[4, 1] = np.nan
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, q, meas.position), "q contains NaN or inf",
                     "pose 5 (index 4), joint 'joint2'")


def test_inf_in_position(tmp_path, capsys, truth):
    meas = truth[0]
    pos = meas.position.copy()
    pos[7, 2] = -np.inf
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q, pos), "position contains NaN or inf",
                     "pose 8 (index 7)")


def test_row_count_mismatch(tmp_path, capsys, truth):
    meas = truth[0]
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q, meas.position[:-2]), "N x 3", "(28, 3)")


def test_wrong_q_width(tmp_path, capsys, truth):
    meas = truth[0]
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q[:, :2], meas.position),
                      "q has 2 columns but joint_names has 3 names")


def test_duplicated_joint_names(tmp_path, capsys, truth):
    meas = truth[0]
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q, meas.position, ("joint1", "joint2", "joint1")),
                      "duplicated", "'joint1'", "valid joint names: joint1, joint2, joint3")


def test_joint_limits_warn(tmp_path, capsys, scara_robot, truth):
    q, pos = _wide_limits_campaign(scara_robot, truth)
    data, out = tmp_path / "data.npz", tmp_path / "out"
    save_npz(data, q, pos)
    before = data.read_bytes()
    assert main(["identify", "--urdf", str(SCARA), "--data", str(data), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: joint 'joint1'" in err and "outside its limits [-1.5708, 1.5708] rad" in err
    assert "--strict" in err and "Traceback" not in err
    assert (out / "result.json").is_file() and data.read_bytes() == before
    # the warning is kept with the result, as printed (without its "warning: " prefix)
    kept = json.loads((out / "result.json").read_text())["warnings"]
    assert len(kept) == 1 and f"warning: {kept[0]}" in err and "outside its limits" in kept[0]


def test_joint_limits_strictrefused(tmp_path, capsys, scara_robot, truth):
    q, pos = _wide_limits_campaign(scara_robot, truth)
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, q, pos), "joint 'joint1' = -1.9 rad at pose 1 (index 0)",
                      "outside its limits [-1.5708, 1.5708] rad", extra=["--strict"])
    meas = calib.Measurements(q=q, joint_names=scara_robot.chain_names, position=pos)
    with pytest.raises(JointLimitError) as e:
        calib.data.checks.check_campaign(scara_robot, meas, strict=True)
    assert (e.value.joint, e.value.value, e.value.row) == ("joint1", -1.9, 0)
    assert e.value.lower == pytest.approx(-np.pi / 2) and e.value.upper == pytest.approx(np.pi / 2)


@pytest.mark.parametrize("fix_base", [False, True])
def test_all_poses_identical(fix_base, tmp_path, capsys, truth):
    """Before: kabsch's 'collinear' message, and with --fix-base a 'successful' fit of one point."""
    meas = truth[0]
    q, pos = np.tile(meas.q[3], (30, 1)), np.tile(meas.position[3], (30, 1))
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, q, pos), "all 30 poses have the same joint values",
                      extra=["--fix-base"] if fix_base else [])


def test_measured_point_does_not_move(tmp_path, capsys, truth):
    meas = truth[0]
    pos = np.tile(meas.position[0], (len(meas), 1))
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q, pos), "measured point is the same at all 30")


def test_positions_in_millimetres(tmp_path, capsys, truth):
    meas = truth[0]
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q, 1000 * meas.position), "look like millimetres",
                      "--units mm")


def test_prismatic_in_millimetres(tmp_path, capsys, truth):
    meas = truth[0]
    q = meas.q.copy()
    q[:, 2] *= 1000
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, q, meas.position), "prismatic joint 'joint3'",
                      "millimetres")


def test_angles_in_degrees(tmp_path, capsys, truth):
    meas = truth[0]
    q = meas.q.copy()
    q[:, :2] = np.degrees(q[:, :2])
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, q, meas.position), "look like degrees", "--angles deg")


def test_chain_joint_missing_from_data_warns(tmp_path, capsys, scara_robot, truth):
    meas, ev = truth
    q = meas.q[:, :2]
    data, out = tmp_path / "m.npz", tmp_path / "out"
    save_npz(data, q, measure(scara_robot, ev, q, ["joint1", "joint2"]), ("joint1", "joint2"))
    assert main(["identify", "--urdf", str(SCARA), "--data", str(data), "--out", str(out)]) == 0
    assert "warning: chain joint 'joint3' is not in the data" in capsys.readouterr().err


def test_tool_not_on_the_chain_of_the_data(tmp_path, capsys):
    urdf = tmp_path / "b.urdf"
    urdf.write_text(BRANCHED)
    rng = np.random.default_rng(0)
    identify_refused(
        capsys, tmp_path,
        lambda p: np.savez(p, q=rng.uniform(-1, 1, (20, 1)), joint_names=np.array(["ja"]),
                           position=rng.normal(size=(20, 3)) * 0.1),
        "move none of the joints", "tool 'b'", "chain: jb", "data: ja", "--tool",
        extra=["--tool", "b"], urdf=urdf,
    )


@pytest.mark.parametrize(
    "case, needle",
    [
        ("scaled", "pose 4 (index 3): the pose's rotation is not orthonormal"),
        ("bottom_row", "pose 4 (index 3): the pose's bottom row is [0.0, 0.0, 0.1, 1.0]"),
        ("noise", "not orthonormal (max |R^T R - I| ="),
        ("zero", "not orthonormal"),
        ("reflection", "pose 4 (index 3): the pose's rotation is a reflection (det = -1"),
        ("nan", "pose contains NaN or inf (at pose 4 (index 3))"),
    ],
)
def test_pose_matrices_are_validated(case, needle, tmp_path, capsys, ur5):
    meas = pose_campaign(ur5, 30, seed=4, pose=True)
    T = meas.pose.copy()
    if case == "scaled":
        T[3, :3, :3] *= 2
    elif case == "bottom_row":
        T[3, 3] = [0.0, 0.0, 0.1, 1.0]
    elif case == "noise":
        T[3:, :3, :3] += 1e-3 * np.random.default_rng(0).standard_normal((27, 3, 3))
    elif case == "zero":
        T[3, :3, :3] = 0.0
    elif case == "reflection":
        T[3, :3, 2] *= -1
    elif case == "nan":
        T[3, 0, 0] = np.nan
    identify_refused(capsys, tmp_path,
                     lambda p: np.savez(p, q=meas.q, joint_names=np.array(meas.joint_names), pose=T), needle,
                     urdf=ur5.urdf_path, extra=["--tool", "tool0"])
    T_ok = meas.pose.copy()
    T_ok[:, :3, :3] += 1e-9  # round-off of a file: accepted (tolerance 1e-6)
    calib.Measurements(q=meas.q, joint_names=meas.joint_names, pose=T_ok)


def test_duplicated_rows_warn_and_share_a_group(tmp_path, capsys, truth):
    meas = truth[0]
    rows = np.r_[np.arange(30), [4, 4, 9]]
    dup = meas.subset(rows)
    groups = dup.duplicate_groups()
    assert groups.tolist()[:30] == list(range(30)) and groups.tolist()[30:] == [4, 4, 9]
    assert len(np.unique(meas.duplicate_groups())) == 30
    data = tmp_path / "m.npz"
    calib.save_measurements(data, dup)
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(tmp_path / "o"),
                 "--model", "full"]) == 0
    err = capsys.readouterr().err
    assert "warning: 3 pose(s) repeat an earlier pose exactly (first: pose 31 (index 30) = pose 5 (index 4))" in err


def test_mimic_joint_follows_its_primary(tmp_path, capsys):
    """A <mimic> joint was calibrated as independent and held at 0 when not in the data, so a
    perfect robot logged without its mimic joint was refused."""
    from conftest import arm_urdf

    text = arm_urdf(continuous=False).replace(
        '<axis xyz="0 0.6 0.8"/>', '<axis xyz="0 0.6 0.8"/>\n    <mimic joint="j2" multiplier="-0.5" offset="0.1"/>')
    urdf, data = tmp_path / "arm.urdf", tmp_path / "m.npz"
    urdf.write_text(text)
    robot = calib.load_robot(urdf)
    assert robot.mimics == {"j3": ("j2", -0.5, 0.1)}
    assert main(["simulate", "--urdf", str(urdf), "--poses", "40", "--seed", "5", "--out", str(data)]) == 0
    meas = calib.load_measurements(data)
    assert np.allclose(meas.q[:, 2], -0.5 * meas.q[:, 1] + 0.1)
    logged = tmp_path / "logged.npz"  # the robot's log has no column for the mimic joint
    np.savez(logged, q=meas.q[:, :2], joint_names=np.array(["j1", "j2"]), position=meas.position)
    cal = tmp_path / "cal"
    assert main(["identify", "--urdf", str(urdf), "--data", str(logged), "--out", str(cal), "--model", "full"]) == 0
    out, err = capsys.readouterr()
    assert "'j3' is not in the data" not in err
    result = calib.CalibrationResult.load(cal / "result.json")
    assert result.rms_after < 1e-9
    # the mimic's column, when given, must agree with the coupling
    q = meas.q.copy()
    q[6, 2] += 0.05
    np.savez(tmp_path / "bad.npz", q=q, joint_names=np.array(["j1", "j2", "j3"]), position=meas.position)
    refused(capsys, ["identify", "--urdf", str(urdf), "--data", str(tmp_path / "bad.npz"), "--out",
                     str(tmp_path / "o")], "joint 'j3' mimics 'j2' (j3 = -0.5 j2 + 0.1", "pose 7 (index 6)")
    # compensation moves j1, j2; j3 follows
    c = calib.load_calibration(cal)
    qv = meas.q[:5, :2] + 0.05
    targets = c.positions(["j1", "j2"], qv)
    res = calib.compensate(c, targets, q_seed=meas.q[:5, :2], joint_names=["j1", "j2"])
    assert res.all_converged and res.residual.max() <= 1e-10
    assert np.abs(c.positions(["j1", "j2"], res.q) - targets).max() < 1e-9


def test_float16_joint_values_refused(tmp_path, capsys, scara_camp):
    _, meas = scara_camp
    data = tmp_path / "m.npz"
    np.savez(data, q=meas.q.astype(np.float16), joint_names=np.array(meas.joint_names), position=meas.position)
    refused(capsys, ["identify", "--urdf", str(SCARA), "--data", str(data), "--out", str(tmp_path / "o")],
            "q is float16", "float64")
    with pytest.raises(calib.DataError, match="position is float16"):
        calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position.astype(np.float16))
    assert not (tmp_path / "o").exists()


def test_contradictory_distances_refused(scara_camp):
    _, meas = scara_camp
    ids = np.repeat([0, 1, 2], 10)
    ok = calib.Measurements(q=meas.q, joint_names=meas.joint_names, point_id=ids,
                            distances=[[0, 1, 0.05], [1, 0, 0.05], [1, 2, 0.05]])  # a pair repeated, same value
    assert len(ok.distances) == 3
    with pytest.raises(calib.DataError, match=r"distances rows 1 and 2 give points 0 and 1 different distances"):
        calib.Measurements(q=meas.q, joint_names=meas.joint_names, point_id=ids,
                           distances=[[0, 1, 0.05], [1, 0, 0.06]])


def test_zero_poses_refused(tmp_path, capsys):
    data = tmp_path / "z.npz"
    np.savez(data, q=np.zeros((0, 3)), joint_names=np.array(["joint1", "joint2", "joint3"]), position=np.zeros((0, 3)))
    refused(capsys, ["identify", "--urdf", str(SCARA), "--data", str(data), "--out", str(tmp_path / "o")],
            "holds no poses")
    empty = calib.Measurements(q=np.zeros((0, 3)), joint_names=("joint1", "joint2", "joint3"),
                               position=np.zeros((0, 3)))
    assert len(empty.duplicate_groups()) == 0
    with pytest.raises(calib.DataError, match="no poses"):
        calib.identification.checked.identify_checked(calib.load_robot(SCARA), empty)


@pytest.mark.parametrize("pair", [("1", "01"), ("+1", "1"), (" a", "a")])
def test_session_labels_that_look_alike_are_refused(pair, tmp_path, capsys, scara_camp):
    robot, meas = scara_camp
    labels = [pair[0]] * 10 + [pair[1]] * 10 + ["b"] * 10
    (tmp_path / "m.csv").write_text(_scara_csv(meas, labels))
    refused(capsys, ["identify", "--urdf", str(SCARA), "--data", str(tmp_path / "m.csv"), "--out",
                     str(tmp_path / "o")], "session labels", "one way")


def test_session_labels_are_read_as_text(tmp_path, scara_camp):
    robot, meas = scara_camp
    (tmp_path / "m.csv").write_text(_scara_csv(meas, ["7"] * 15 + ["12"] * 15))
    m = calib.load_measurements(tmp_path / "m.csv", robot=robot)
    assert m.session_names == ("7", "12") and m.session.dtype.kind == "i"  # integers written plainly
    (tmp_path / "m.csv").write_text(_scara_csv(meas, ["007"] * 15 + ["12"] * 15))
    m = calib.load_measurements(tmp_path / "m.csv", robot=robot)
    assert m.session_names == ("007", "12") and m.session.dtype.kind == "U"  # text as written
    with pytest.raises(calib.DataError, match="empty session label"):
        calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position,
                           session=np.array(["a"] * 27 + [""] * 3))


def test_negative_first_values_are_values(tmp_path, capsys):
    data = tmp_path / "s.npz"
    assert main(["simulate", "--robot", "scara", "--poses", "20", "--out", str(data)]) == 0
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(tmp_path / "o"), "--model", "full",
                 "--tool-offset", "-0.03,0.02,0.05"]) == 0
    assert main(["plan", "--robot", "scara", "--poses", "5", "--noise", "1e-5", "--candidates", "300", "--workspace",
                 "100", "--home", "-1.0,0.5,-0.1", "--joint-range", "0.5", "--box", "-1,-1,-1,1,1,1", "--out",
                 str(tmp_path / "p.npz")]) == 0


def test_csv_cells_and_columns_are_named_as_they_are(tmp_path, capsys, scara_camp):
    robot, meas = scara_camp
    text = _scara_csv(meas, ["a"] * 30).replace(",session", ",session,")  # a trailing delimiter
    text = "\n".join(line + "," if i else line for i, line in enumerate(text.splitlines())) + "\n"
    (tmp_path / "m.csv").write_text(text)
    assert main(["identify", "--urdf", str(SCARA), "--data", str(tmp_path / "m.csv"), "--out", str(tmp_path / "o"),
                 "--model", "full"]) == 0
    assert "ignored columns" not in capsys.readouterr().err
    lines = _scara_csv(meas, ["a"] * 30).splitlines()
    lines[3] = "," + lines[3].split(",", 1)[1]  # joint1 empty at line 4
    (tmp_path / "e.csv").write_text("\n".join(lines) + "\n")
    refused(capsys, ["identify", "--urdf", str(SCARA), "--data", str(tmp_path / "e.csv"), "--out",
                     str(tmp_path / "o2")], "line 4, column 1 (A, 'joint1'): empty cell")
    std = dict(meas.extras, position_std=np.full((30, 3), 2e-5))
    std["position_std"][6, 1] = 1e-15
    with pytest.raises(calib.DataError, match=r"position_std at pose 7 \(index 6\), component 2: 1e-15 m is below"):
        calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position, extras=std)


def test_a_misspelt_joint_is_named_on_the_error_line(tmp_path, capsys, scara_camp):
    robot, meas = scara_camp
    text = _scara_csv(meas, ["a"] * 30).replace("joint2", "jiont2", 1)
    (tmp_path / "m.csv").write_text(text.replace(",session", ",sess", 1))
    refused(capsys, ["identify", "--urdf", str(SCARA), "--data", str(tmp_path / "m.csv"), "--out",
                     str(tmp_path / "o"), "--model", "full"], "ignored columns jiont2, sess")
