"""calib.verify: a calibration checked on later measurements (issue 25). Simulated truths: a drift of
one joint found and named, no drift held; the error and what the calibration promised against
independent answers (a Kabsch re-registration, the spread of many checks, scipy's chi-square); the
prediction is the calibration's own (terms, payloads, sessions with their tools); bad input refused."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from conftest import benchmark, pose_campaign

import calib
from calib.exceptions import DataError
from calib.verification.check import chi2_survival
from calib.verification.prediction import predict

NOISE = 20e-6


@pytest.fixture(scope="module")
def ur10():
    return calib.load_robot(robot="ur10", tool="tool0")


@pytest.fixture(scope="module")
def calibrated(ur10):
    """A UR10 with 1 mm / 2 mrad joint errors (benchmarks/verify.py's), 150 poses, the default model."""
    bench = benchmark("verify")
    x = bench.truth(ur10, 0)
    result = calib.identify(ur10, calib.simulate(ur10, 150, errors=x, noise=NOISE, seed=0), model="auto")
    return x, calib.Calibration.of(ur10, result)


def _moved(seed: int) -> pin.SE3:
    rng = np.random.default_rng(seed)
    return pin.SE3(pin.exp3(rng.uniform(-1, 1, 3)), rng.uniform(-1.5, 1.5, 3))


@pytest.mark.parametrize("joint", ["elbow_joint", "wrist_2_joint"])
def test_a_zero_offset_drift_is_found_and_named(ur10, calibrated, joint):
    """30 check poses from a moved instrument: the same robot holds; 0.2 mrad more on one joint's
    zero offset (50-120 um at the point) is 'changed', that joint's offset first, within 25 %.
    (wrist_2's offset is a near-alias of wrist_3's tilt about the same axis: the tie goes to the offset.)"""
    bench = benchmark("verify")
    x, cal = calibrated
    same = calib.simulate(ur10, 30, errors=x, noise=NOISE, seed=7, instrument_T_base=_moved(7))
    v = calib.verify(cal, same)
    assert v.verdict == "holds" and v.suspects == [] and v.p_value > 1e-3
    drift = calib.simulate(ur10, 30, errors=bench.drifted(ur10, x, joint), noise=NOISE, seed=7,
                           instrument_T_base=_moved(7))
    v = calib.verify(cal, drift)
    assert v.verdict == "changed" and v.rms > 1.3 * v.expected.rms
    first = v.suspects[0]
    assert first.joint == joint and first.zero_offset, v.suspects
    assert abs(abs(first.offset) - bench.DRIFT) <= 0.25 * bench.DRIFT
    assert first.rms_after < 1.2 * v.expected.rms  # that one change explains the check


def test_rms_is_a_kabsch_re_registration_and_expected_rms_the_spread_of_checks(ur10, calibrated):
    """rms: the calibration's own prediction (Calibration.measure) re-registered by an independent SVD
    Kabsch, to round-off. expected_rms: over 40 independent checks of the same robot, the mean squared
    error is what the calibration promised, within 15 % (noise estimate from 150 poses, the covariance
    propagated to the check poses, the frame's six degrees of freedom taken out)."""
    bench = benchmark("verify")
    x, cal = calibrated
    squares, promised = [], []
    for seed in range(40):
        check = calib.simulate(ur10, 30, errors=x, noise=NOISE, seed=100 + seed, instrument_T_base=_moved(seed))
        v = calib.verify(cal, check)
        if seed == 0:
            p = cal.measure(check.joint_names, check.q)[0][:, 0]
            assert v.rms == pytest.approx(bench.kabsch_rms(p, check.points), rel=1e-9)
        squares.append(v.rms**2)
        promised.append(v.expected.rms**2)
    assert np.mean(squares) == pytest.approx(np.mean(promised), rel=0.15)
    assert v.expected.noise > v.expected.prediction > 0


def test_chi_square_tail_is_scipys_within_a_few_percent():
    from scipy.stats import chi2

    for dof, tol in ((10, 0.07), (84, 0.015), (1000, 0.002)):  # at the verdict's 1e-3 and above
        for q in (0.5, 1e-2, 1e-3):
            x = float(chi2.isf(q, dof))
            assert chi2_survival(x, dof) == pytest.approx(q, rel=tol), (dof, q)
    assert chi2_survival(0.0, 10) == 1.0 and chi2_survival(np.inf, 10) == 0.0


def test_the_prediction_is_the_calibrations_own_with_terms_and_session_tools(tmp_path):
    """With compliance under payloads and sessions of their own tool, verify predicts what
    Calibration.measure predicts (the model's geometry turned by the deflections at the check's
    payloads, in each session's own frame and tool); its Jacobian's point columns are finite
    differences of that prediction."""
    ur10 = calib.load_robot(robot="ur10")
    meas = calib.simulate(ur10, 90, noise=2e-5, seed=4, compliance={"shoulder_lift_joint": 2e-5, "elbow_joint": 2e-5},
                          payload_range=(0.0, 5.0), payload=1.0)
    meas = dataclasses.replace(meas, session=np.where(np.arange(len(meas)) % 2, "b", "a"))
    result = calib.identify(ur10, meas, model="full", terms="compliance", tool_per_session=True)
    cal = calib.Calibration.of(ur10, result)
    q, payload = meas.q[:12], meas.payload[:12]
    groups = [(0, np.arange(6)), (1, np.arange(6, 12))]
    got = predict(cal, ur10, meas.joint_names, q, groups, payload)
    for s, rows in groups:
        want = cal.measure(meas.joint_names, q[rows], session="ab"[s], payload=payload[rows])[0]
        np.testing.assert_allclose(got.points[rows], want, rtol=0, atol=1e-12)
    i = got.names.index("elbow_joint.tz")
    h = 1e-7
    bumped = dataclasses.replace(result, parameters=[dataclasses.replace(p, value=p.value + h)
                                                      if p.name == "elbow_joint.tz" else p for p in result.parameters])
    ahead = predict(calib.Calibration.of(ur10, bumped), ur10, meas.joint_names, q, groups, payload)
    fd = (ahead.points - got.points).reshape(12, -1) / h
    np.testing.assert_allclose(got.jacobian[:, :, i], fd, rtol=0, atol=1e-6)


@pytest.mark.parametrize("kind", ["pose", "markers"])
def test_pose_and_marker_data_hold_on_the_same_robot(ur5, kind):
    meas = pose_campaign(ur5, 80, seed=3, n_markers=2 if kind == "markers" else 1, pose=kind == "pose")
    rng = np.random.default_rng(1)
    if kind == "pose":
        T = meas.pose.copy()
        T[:, :3, 3] += 1e-5 * rng.standard_normal((80, 3))
        noisy = dataclasses.replace(meas, pose=T)
    else:
        noisy = dataclasses.replace(meas, position=meas.position + 1e-5 * rng.standard_normal(meas.position.shape))
    result = calib.identify(ur5, noisy.subset(np.arange(60)), model="auto")
    v = calib.verify(calib.Calibration.of(ur5, result), noisy.subset(np.arange(60, 80)))
    assert v.verdict == "holds" and v.n_poses == 20
    assert (v.rotation_rms is not None) == (kind == "pose")


def test_sessions_of_the_check_each_fit_their_frame(ur10, calibrated):
    x, cal = calibrated
    a = calib.simulate(ur10, 15, errors=x, noise=NOISE, seed=21, instrument_T_base=_moved(1))
    b = calib.simulate(ur10, 15, errors=x, noise=NOISE, seed=22, instrument_T_base=_moved(2))
    both = calib.Measurements(q=np.vstack([a.q, b.q]), joint_names=a.joint_names,
                              position=np.vstack([a.points, b.points]), session=np.repeat(["mon", "tue"], 15))
    v = calib.verify(cal, both)
    assert v.verdict == "holds" and [s["name"] for s in v.sessions] == ["mon", "tue"]
    # one frame for both: far off
    one = dataclasses.replace(both, session=None)
    assert calib.verify(cal, one).verdict == "changed"


def test_poses_outside_the_calibrated_ranges_are_named(ur10, calibrated):
    x, cal = calibrated
    check = calib.simulate(ur10, 30, errors=x, noise=NOISE, seed=31)
    lo, hi = cal.result.joint_ranges["elbow_joint"]
    q = check.q.copy()
    q[[3, 8], list(check.joint_names).index("elbow_joint")] = hi + 0.05
    v = calib.verify(cal, dataclasses.replace(check, q=q, position=check.position))
    assert [o["pose"] for o in v.outside if o["joint"] == "elbow_joint"] == [3, 8]
    assert all(o["value"] > o["range"][1] or o["value"] < o["range"][0] for o in v.outside)


def test_bad_checks_are_refused_with_the_reason(ur10, calibrated, tmp_path):
    x, cal = calibrated
    check = calib.simulate(ur10, 30, errors=x, noise=NOISE, seed=41)
    fixed = calib.Measurements(q=check.q, joint_names=check.joint_names, point_id=np.arange(30) % 5)
    with pytest.raises(DataError, match="fixed-point data .* cannot check a calibration"):
        calib.verify(cal, fixed)
    T = np.tile(np.eye(4), (30, 1, 1))
    T[:, :3, 3] = check.points
    with pytest.raises(DataError, match="pose data .* calibration was made from position data"):
        calib.verify(cal, calib.Measurements(q=check.q, joint_names=check.joint_names, pose=T))
    with pytest.raises(DataError, match="at least 3"):
        calib.verify(cal, check.subset(np.arange(2)))


def test_same_instrument_needs_the_session_of_a_calibration_of_several(ur10, calibrated, tmp_path):
    x, _ = calibrated
    meas = calib.simulate(ur10, 60, errors=x, noise=NOISE, seed=51)
    meas = dataclasses.replace(meas, session=np.repeat(["mon", "tue"], 30))
    result = calib.identify(ur10, meas, model="full")
    cal = calib.Calibration.of(ur10, result)
    check = calib.simulate(ur10, 20, errors=x, noise=NOISE, seed=52)  # from the calibration's (first) frame
    with pytest.raises(DataError, match="give the check a session column naming the one it was measured from"):
        calib.verify(cal, check, same_instrument=True)
    v = calib.verify(cal, dataclasses.replace(check, session=np.repeat(["mon"], 20)), same_instrument=True)
    assert v.verdict == "holds" and not v.instrument_fitted
    folder = calib.save_calibration(tmp_path / "cal", ur10, result)
    (folder / "nominal.urdf").unlink()
    cal = dataclasses.replace(calib.load_calibration(folder), nominal_path=None)  # and result.json's urdf_path gone
    with pytest.raises(calib.InputFileError, match="nominal URDF"):
        calib.verify(cal, check)
