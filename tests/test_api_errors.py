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


def test_api_shapes_and_values_are_typed_errors(tmp_path, ur5):
    """Round 3, item 11: `cal.positions(names, q[:, :5])` raised IndexError, `plan_poses(...,
    targets=NaN)` LinAlgError; predict_accuracy on NaN a RuntimeError, plan_poses with measured
    poses of the wrong width a ValueError, save_calibration of a UR10 with a UR5's result wrote a
    wrong calibrated URDF, summary("x") an AttributeError. Each is a one-line calib error now."""
    import numpy as np

    meas = calib.simulate(ur5, 30, seed=0)
    res = calib.identify(ur5, meas)
    cal = calib.Calibration.of(ur5, res)
    cases = [
        (lambda: cal.positions(meas.joint_names, meas.q[:, :5]), calib.DataError, "joint values must be N x 6"),
        (lambda: cal.measure(meas.joint_names, meas.q[:2] * np.nan), calib.DataError, "contain NaN or inf"),
        (lambda: calib.plan_poses(ur5, 30, 20e-6, candidates=200, workspace=50, targets=np.full((3, 6), np.nan)),
         calib.DataError, "targets contain NaN or inf"),
        (lambda: calib.plan_poses(ur5, 30, 20e-6, candidates=200, workspace=50,
                                  target_positions=np.full((3, 3), np.nan)), calib.DataError, "with NaN or inf"),
        (lambda: calib.plan_poses(ur5, 5, 20e-6, candidates=200, workspace=50, measured=np.zeros((3, 5))),
         calib.DataError, "measured needs 6 columns"),
        (lambda: calib.plan_poses(ur5, 5, 20e-6, candidates=200, workspace=50, measured=np.full((3, 6), np.nan)),
         calib.DataError, "measured contains NaN"),
        (lambda: calib.predict_accuracy(ur5, np.full((30, 6), np.nan), 2e-5), calib.DataError, "q contains NaN"),
        (lambda: calib.save_calibration(tmp_path / "c", calib.load_robot(robot="ur10"), res), calib.DataError,
         "is not the URDF this calibration was made on"),
        (lambda: calib.summary("x"), calib.ArgumentError, "needs a calib.CalibrationResult"),
    ]
    for call, error, needle in cases:
        with pytest.raises(error, match=needle) as e:
            call()
        assert "\n" not in str(e.value)
    assert not (tmp_path / "c").exists()
