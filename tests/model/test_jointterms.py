"""The joint-space terms' model (calib.model.jointterms): the physical sign of the compliance, which
terms a campaign covers, the payload and gravity a robot can have, and where a calibration's terms
extrapolate."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import calib

NOISE = 20e-6


@pytest.fixture(scope="module")
def ur10():
    return calib.load_robot(robot="ur10", tool="tool0")


def test_a_positive_compliance_makes_a_loaded_arm_sag(ur10):
    """Round 3, item 3: the term multiplied the torque that *holds* the arm, so a stretched UR10
    (q = 0) with shoulder compliance 1e-4 rad/(N m) and 10 kg rose by 27 mm. Independent answer: the
    shoulder turned by -C g(q) (g Pinocchio's generalized gravity), the tool's height from forward
    kinematics."""
    q = np.zeros((1, 6))
    truth = dict(errors=np.zeros(calib.ParameterLayout.for_robot(ur10).size), instrument_T_base=pin.SE3.Identity(),
                 joints=q, payload=10.0)
    rigid = calib.simulate(ur10, **truth).position[0]
    loaded = calib.simulate(ur10, compliance={"shoulder_lift_joint": 1e-4}, **truth).position[0]
    model = ur10.model.copy()
    frame = model.frames[ur10.tool_frame_id]
    model.appendBodyToJoint(frame.parentJoint, pin.Inertia(10.0, np.zeros(3), np.zeros((3, 3))), frame.placement)
    g = pin.computeGeneralizedGravity(model, model.createData(), ur10.configurations(ur10.chain_names, q)[0])
    k = ur10.chain_names.index("shoulder_lift_joint")
    dq = np.zeros((1, 6))
    dq[0, k] = -1e-4 * g[model.idx_vs[ur10.chain[k].joint_id]]
    ev = calib.KinematicEvaluator(ur10)
    ev.set_parameters(np.zeros(ev.layout.size), pin.SE3.Identity())
    expected = ev.positions(ur10.configurations(ur10.chain_names, q + dq))[0]
    assert loaded[2] < rigid[2] - 0.02  # it sags by more than 2 cm
    np.testing.assert_allclose(loaded, expected, rtol=0, atol=1e-12)


def test_terms_beyond_their_campaign_warn_and_refuse_where_undetermined(tmp_path):
    """Round 3, item 5: a compliance fitted on a 0 kg campaign (the shipped TIAGo session, forced)
    turned arm_7 by degrees at a 1 kg payload without a word. Within the campaign: silent; a payload
    it never carried: a warning (CalibWarning, and a warning line of compensate); where the
    extrapolated std exceeds 10 times the noise (1 kg 5 cm off the flange): refused, by positions and
    by compensate alike."""
    import warnings

    from conftest import ROOT, benchmark

    case = benchmark("vs_figaroh").tiago_case(ROOT / "data" / "tiago-mocap", tmp_path)
    robot = case.robot
    meas = calib.load_measurements(case.whole_csv, robot=robot)
    res = calib.identify(robot, meas, model="full", terms="compliance")
    assert all(t["range"][0] <= t["range"][1] for t in res.joint_terms)
    cal = calib.Calibration.of(robot, res)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cal.positions(meas.joint_names, meas.q)  # the campaign's own poses and payload: silent
    with pytest.warns(calib.exceptions.CalibWarning, match="a payload of 0.2 kg where the campaign carried 0 kg"):
        cal.positions(meas.joint_names, meas.q, payload=0.2)
    off = [1.0, 0.05, 0.0, 0.0]
    with pytest.raises(calib.DataError, match="more than 10 times the calibration's noise"):
        cal.positions(meas.joint_names, meas.q, payload=off)
    targets = cal.positions(meas.joint_names, meas.q[:3])
    with pytest.raises(calib.DataError, match="the campaign did not determine them there"):
        calib.compensate(cal, targets, q_seed=meas.q[:3], joint_names=meas.joint_names, payload=off)
    out = calib.compensate(cal, targets, q_seed=meas.q[:3], joint_names=meas.joint_names, payload=0.2)
    assert len(out.warnings) == 1 and "predicted by extrapolation" in out.warnings[0]
