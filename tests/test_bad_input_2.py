"""Bad input, round 2 (issue 19): what a new user broke in the new commands.

Same contract as tests/test_bad_input.py: a refusal is exit code 2 and one line ``error: ...``; a
result that may be wrong gets one line ``warning: ...``, kept in result.json's ``warnings``.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import refused, snapshot

import calib
from calib.cli import main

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
        calib.validation.identify_checked(calib.load_robot(SCARA), empty)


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
