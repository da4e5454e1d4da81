"""Mistakes in calls of the Python API are typed calib errors that say what to pass.
"""

from __future__ import annotations

import pytest

import calib
import calib._util.files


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
