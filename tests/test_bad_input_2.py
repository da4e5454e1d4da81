"""Bad input, round 2 (issue 19): what a new user broke in the new commands.

Same contract as tests/test_bad_input.py: a refusal is exit code 2 and one line ``error: ...``; a
result that may be wrong gets one line ``warning: ...``, kept in result.json's ``warnings``.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import refused, snapshot

import calib
from calib.cli.entry import main

SCARA = calib.robot.ROBOTS_DIR / "scara.urdf"


# -- 1. --force never replaces a user's file derived from a calib file ----------------------------------------


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_force_never_replaces_a_changed_copy_of_a_calib_file(suffix, tmp_path, capsys):
    out = tmp_path / f"plan{suffix}"
    argv = ["simulate", "--robot", "scara", "--poses", "8", "--out", str(out)]
    assert main(argv) == 0
    assert main([*argv, "--seed", "3", "--force"]) == 0  # calib's own, unchanged: replaced
    day1 = tmp_path / f"day1{suffix}"
    if suffix == ".npz":
        d = dict(np.load(out))
        d["position"] = d["position"] + 1e-3  # the user's measurements, the mark copied along
        np.savez(day1, **d)
    else:
        lines = out.read_text().splitlines(keepends=True)
        lines[2] = lines[2].replace(",", ",1", 1)  # a row edited by hand
        day1.write_text("".join(lines))
    before = snapshot(tmp_path)
    capsys.readouterr()
    refused(capsys, ["simulate", "--robot", "scara", "--out", str(day1), "--force"],
            "does not match its content", "whatever --force")
    assert snapshot(tmp_path) == before


# -- 9. float16, contradictory distances; 10. zero poses ----------------------------------------------------


@pytest.fixture(scope="module")
def scara_camp():
    robot = calib.load_robot(SCARA)
    return robot, calib.simulate(robot, 30, noise=2e-5, seed=1)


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


# -- 11. typed API errors --------------------------------------------------------------------------------


def test_api_mistakes_are_typed_and_say_what_to_pass(tmp_path, scara_camp):
    from calib.exceptions import ArgumentError, OutputExistsError, UnknownSessionError

    robot, meas = scara_camp
    with pytest.raises(ArgumentError, match=r"calib.load_measurements\(path"):
        calib.identify(robot, "file.npz")
    with pytest.raises(ArgumentError, match="tool_offset must be 3 finite numbers"):
        calib.plan_poses(robot, 10, 1e-5, candidates=200, workspace=50, tool_offset=[1, 2])
    with pytest.raises(ArgumentError, match="tool_offset must be 3"):
        calib.build_problem(robot, meas, tool_offset=[0.1, 0.2])
    with pytest.raises(ArgumentError, match="the path comes first"):
        calib.save_measurements(meas, tmp_path / "x.csv")
    calib.save_measurements(tmp_path / "x.npz", meas)
    with pytest.raises(OutputExistsError, match="pass force=True") as e:
        calib.save_measurements(tmp_path / "x.npz", meas)
    assert "--force" not in str(e.value)
    result = calib.identify(robot, meas)
    calib.save_calibration(tmp_path / "cal", robot, result)
    cal = calib.load_calibration(tmp_path / "cal")
    with pytest.raises(UnknownSessionError, match="no session 'zz'") as e:
        cal.positions(meas.joint_names, meas.q, session="zz")
    assert isinstance(e.value, KeyError) and isinstance(e.value, calib.CalibError)


# -- 6. session labels are text, compared exactly -----------------------------------------------------------


def _scara_csv(meas, labels) -> str:
    rows = [",".join([*meas.joint_names, "x", "y", "z", "session"])]
    for i in range(len(meas)):
        rows.append(",".join([*(repr(float(v)) for v in meas.q[i]), *(repr(float(v)) for v in meas.position[i]),
                              labels[i]]))
    return "\n".join(rows) + "\n"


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


# -- 14. a .csv named .csv is read; 15. negative first values; 17. smaller ----------------------------------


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


def test_negative_first_values_are_values(tmp_path, capsys):
    data = tmp_path / "s.npz"
    assert main(["simulate", "--robot", "scara", "--poses", "20", "--out", str(data)]) == 0
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(tmp_path / "o"), "--model", "full",
                 "--tool-offset", "-0.03,0.02,0.05"]) == 0
    assert main(["plan", "--robot", "scara", "--poses", "5", "--noise", "1e-5", "--candidates", "300", "--workspace",
                 "100", "--home", "-1.0,0.5,-0.1", "--joint-range", "0.5", "--box", "-1,-1,-1,1,1,1", "--out",
                 str(tmp_path / "p.npz")]) == 0


@pytest.mark.parametrize("value", ["0", "-1"])
@pytest.mark.parametrize("option", [["identify", "--sigma"], ["sockets", "--distance"], ["compensate", "--tol"]])
def test_positive_options_say_the_same_for_zero_and_negative(option, value, capsys):
    with pytest.raises(SystemExit):
        main([option[0], option[1], value])
    assert f"argument {option[1]}: expected a finite number > 0, got '{value}'" in capsys.readouterr().err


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


# -- 2. orientation conventions; 3. the wrong robot; 13. robust fits judged robustly ----------------------------

LASER = calib.robot.ROBOTS_DIR.parent / "data" / "ur10-laser-tracker" / "measurements_grid.csv"
TRACKER_COLUMNS = {"x": "measurement_x", "y": "measurement_y", "z": "measurement_z", "rx": "measurement_rx",
                   "ry": "measurement_ry", "rz": "measurement_rz"}


@pytest.fixture(scope="module")
def ur10_tracker():
    return calib.load_robot(robot="ur10", tool="tool0")


@pytest.mark.parametrize("wrong", [{"euler": "xyz"}, {"angles": "rad"}])
def test_orientation_read_in_the_wrong_convention_is_refused(wrong, ur10_tracker):
    opts = {"units": "mm", "angles": "deg", "joint_angles": "rad", "euler": "XYZ", "columns": TRACKER_COLUMNS,
            **wrong}
    meas = calib.load_measurements(LASER, robot=ur10_tracker, **opts).subset(np.arange(0, 600, 15))
    with pytest.raises(calib.IdentificationError, match="orientation residuals are .* mrad RMS .* Euler order"):
        calib.identification.checked.identify_checked(ur10_tracker, meas, model="base-tool")


def test_a_quaternion_written_w_first_warns(tmp_path, ur10_tracker):
    import pinocchio as pin

    opts = {"units": "mm", "angles": "deg", "joint_angles": "rad", "euler": "XYZ", "columns": TRACKER_COLUMNS}
    meas = calib.load_measurements(LASER, robot=ur10_tracker, **opts).subset(np.arange(0, 600, 15))
    rows = [",".join([*meas.joint_names, "x", "y", "z", "qx", "qy", "qz", "qw"])]
    for q, T in zip(meas.q, meas.pose, strict=True):
        qu = pin.Quaternion(T[:3, :3].copy())
        rows.append(",".join(repr(float(v)) for v in [*q, *T[:3, 3], qu.w, qu.x, qu.y, qu.z]))  # w first
    (tmp_path / "w.csv").write_text("\n".join(rows) + "\n")
    result = calib.identification.checked.identify_checked(ur10_tracker, calib.load_measurements(tmp_path / "w.csv",
                                                                                    robot=ur10_tracker))
    assert any("wrist_3_joint" in w and "quaternion written w first" in w for w in result.warnings), result.warnings


def test_identified_as_the_wrong_robot_warns(ur5):
    meas = calib.simulate(ur5, 60, noise=20e-6, seed=1)
    result = calib.identification.checked.identify_checked(calib.load_robot(robot="ur10"), meas, model="full")
    warned = [w for w in result.warnings if "beyond manufacturing tolerances" in w]
    assert len(warned) == 1 and "elbow_joint 187" in warned[0], result.warnings


@pytest.fixture(scope="module")
def gross_outlier(ur5):
    meas = calib.simulate(ur5, 40, noise=20e-6, seed=3)
    p = meas.position.copy()
    p[7] += [0.3, 0.2, 0.1]
    return calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=p)


def test_a_robust_fit_is_judged_robustly(ur5, gross_outlier):
    result = calib.identification.checked.identify_checked(ur5, gross_outlier, loss="soft_l1", model="full")
    assert any("judged by the median pose" in w and "--drop-outliers" in w for w in result.warnings), result.warnings
    with pytest.raises(calib.IdentificationError, match=r"1 outlier pose\(s\) .*7\) may pull the whole fit: "
                                                        "--drop-outliers"):
        calib.identification.checked.identify_checked(ur5, gross_outlier, model="full")


# -- 4. calib sockets keeps every placement; 16. refusals name the likely cause --------------------------------

PANDA_SOCKETS = calib.robot.ROBOTS_DIR.parent / "data" / "panda-ball-socket"


def test_sockets_never_drop_placements(tmp_path, capsys):
    import shutil

    top = tmp_path / "plate"
    for name in ("high", "mid_left"):
        shutil.copytree(PANDA_SOCKETS / name, top / name)
    (top / "stray.csv").write_text("0,0,0,0,0,0,0\n0,0,0,0,0,0,0\n")
    argv = ["sockets", "--urdf", str(PANDA_SOCKETS / "panda.urdf"), "--tool", "ball_link", str(top), "--out",
            str(tmp_path / "s.npz")]
    refused(capsys, argv, "holds both socket files (stray.csv) and placement folders", "high, mid_left")
    (top / "stray.csv").unlink()
    upper = top / "high" / "HOLE_0.CSV"
    (top / "high" / "hole_0.csv").rename(upper)
    assert main(argv) == 0
    assert "4 fixed points" in capsys.readouterr().out
    refused(capsys, [*argv[:-2], "--distance", "50", "--out", str(tmp_path / "d.npz")], "--distance 50 m",
            "millimetres given for metres")


def test_refusals_name_the_likely_cause(tmp_path, ur5, monkeypatch):
    meas = calib.simulate(ur5, 40, noise=20e-6, seed=3)
    q = meas.q.copy()
    q[:, 4] *= -1
    flipped = calib.Measurements(q=q, joint_names=meas.joint_names, position=meas.position)
    far = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position + [2.0, 0, 0])
    with pytest.raises(calib.DataError, match="with --fix-base .* in the instrument's frame; leave out --fix-base"):
        calib.identification.checked.identify_checked(ur5, far, fix_base=True)
    from calib.identification.diagnosis import likely_causes

    # on the error line of a refusal (here the solver's "did not converge"), as identify_checked puts it
    assert any("with joint 'wrist_2_joint' negated the nominal model fits" in c for c in likely_causes(ur5, flipped))
    from calib.exceptions import IdentificationError

    def refuse(*a, **k):
        raise IdentificationError("the solver did not converge")

    monkeypatch.setattr(calib.IdentificationProblem, "solve", refuse)
    with pytest.raises(IdentificationError, match=r"did not converge \(with joint 'wrist_2_joint' negated"):
        calib.identification.checked.identify_checked(ur5, flipped, model="full")

    tiny = calib.Measurements(q=np.deg2rad(meas.q), joint_names=meas.joint_names, position=meas.position)
    assert any("radians read as degrees" in c for c in likely_causes(ur5, tiny))
    assert not any("radians read as degrees" in c or "negated" in c for c in likely_causes(ur5, meas))
    single = calib.Measurements(q=meas.q, joint_names=meas.joint_names, point_id=np.zeros(40, int))
    assert any("single socket" in c for c in likely_causes(ur5, single))
    from calib.data.sockets import load_sockets

    panda = calib.load_robot(PANDA_SOCKETS / "panda.urdf", tool="ball_link")
    socks = load_sockets(PANDA_SOCKETS, panda.chain_names)
    assert not likely_causes(panda, socks)
    ids = socks.point_id.copy()
    ids[ids == 2] = 0  # placement 2's first socket given placement 1's id
    reused = calib.Measurements(q=socks.q, joint_names=socks.joint_names, point_id=ids)
    assert any("point id 0's configurations" in c and "reused across placements" in c
               for c in likely_causes(panda, reused))


# -- 12. one definition of the multi-marker RMS --------------------------------------------------------------


def test_multi_marker_rms_is_identifys_in_the_report(tmp_path, capsys, ur5, monkeypatch):
    from test_bad_input import _pose_campaign

    _no_plots(monkeypatch)
    meas = _pose_campaign(ur5, 40, seed=3, n_markers=2)
    pos = meas.position + np.random.default_rng(4).normal(0, 30e-6, meas.position.shape)
    meas = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=pos)
    result = calib.identify(ur5, meas, model="full")
    data, cal = tmp_path / "m.npz", tmp_path / "cal"
    calib.save_measurements(data, meas)
    calib.save_calibration(cal, ur5, result)
    assert main(["report", "--calibration", str(cal), "--data", str(data), "--out", str(tmp_path / "rep")]) == 0
    out = capsys.readouterr().out
    r = calib.report.data.compute(cal, data)
    after = r.pose_norm(r.error_after)
    assert float(np.sqrt(np.mean(after**2))) == pytest.approx(result.rms_after, rel=1e-9)
    assert float(after.max()) == pytest.approx(result.max_after, rel=1e-9)
    from calib._util.text import length

    assert f"after {length(result.rms_after)} (max {length(result.max_after)})" in out


# -- 5. report: the calibration's nominal URDF and the data's units ------------------------------------------


def _no_plots(monkeypatch):
    """The report's PNGs are not what these tests check: draw none (each costs about 0.3 s)."""
    for name in calib.report.page.PLOTS:
        monkeypatch.setitem(calib.report.page._PLOTTERS, name, lambda d: b"")


def test_report_refuses_another_robot_and_another_unit(tmp_path, capsys, ur5, monkeypatch):
    _no_plots(monkeypatch)
    meas = calib.simulate(ur5, 30, noise=20e-6, seed=2)
    mm = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position * 1e3)
    calib.save_measurements(tmp_path / "mm.csv", mm)
    calib.save_measurements(tmp_path / "m.csv", meas)
    cal = tmp_path / "cal"
    assert main(["identify", "--robot", "ur5", "--data", str(tmp_path / "mm.csv"), "--units", "mm", "--model", "full",
                 "--out", str(cal)]) == 0
    capsys.readouterr()
    ur10 = calib.robot.known_robots()["ur10"]
    base = ["report", "--calibration", str(cal), "--data", str(tmp_path / "mm.csv")]
    refused(capsys, [*base, "--urdf", str(ur10), "--out", str(tmp_path / "r1")],
            "is not the calibration's nominal URDF", "--other-urdf")
    assert main([*base, "--urdf", str(ur10), "--other-urdf", "--out", str(tmp_path / "r2")]) == 0
    assert main([*base, "--urdf", str(cal / "nominal.urdf"), "--out", str(tmp_path / "r3")]) == 0
    capsys.readouterr()
    refused(capsys, ["report", "--calibration", str(cal), "--data", str(tmp_path / "m.csv"), "--out",
                     str(tmp_path / "r4")], "metres read as millimetres", "--units mm")
    assert not (tmp_path / "r1").exists() and not (tmp_path / "r4").exists()


# -- 8. compensate in the targets' session ---------------------------------------------------------------


def test_compensate_uses_the_targets_session(tmp_path, capsys, ur5):
    from test_sessions import _campaign

    meas, _, _, _ = _campaign(ur5, 40, seed=6, sessions=["a", "b"])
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


# -- Docs: outputs named for another kind ----------------------------------------------------------------


def test_outputs_are_what_their_names_say(tmp_path, capsys):
    refused(capsys, ["simulate", "--robot", "scara", "--poses", "5", "--out", f"{tmp_path / 'newdir'}/"],
            "names a folder; simulate writes one file")
    assert not (tmp_path / "newdir").exists()
    refused(capsys, ["plan", "--robot", "scara", "--poses", "5", "--noise", "1e-5", "--out", str(tmp_path / "p.csv")],
            "plan writes an .npz")
    assert list(tmp_path.iterdir()) == []


def test_an_edited_copy_of_an_exported_urdf_is_the_users(tmp_path, capsys, scara_camp):
    robot, meas = scara_camp
    cal = tmp_path / "cal"
    calib.save_calibration(cal, robot, calib.identify(robot, meas))
    out = tmp_path / "r.urdf"
    argv = ["export", "--calibration", str(cal), "--format", "urdf", "--out", str(out)]
    assert main(argv) == 0 and main([*argv, "--force"]) == 0  # calib's own, unchanged: replaced
    out.write_text(out.read_text().replace("<robot", "<!-- my tweak --><robot", 1))
    capsys.readouterr()
    refused(capsys, [*argv, "--force"], "does not match its content")
