"""Joint-space error terms (issue 18): compliance under gravity and payload, harmonics of the joint
angle; their Jacobian, their recovery and std, their choice by cross-validation, and everything that
predicts with them (the calibration, the compensation, the URDF alone)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pinocchio as pin
import pytest

import calib
from calib.cli.entry import main
from calib.model.jointterms import GRAVITY, JointTerms, gravity_torques
from calib.model.sampling import sample_joints

NOISE = 20e-6
COMPLIANCE = {"shoulder_lift_joint": 5e-6, "elbow_joint": 8e-6, "wrist_1_joint": 1e-5}


@pytest.fixture(scope="module")
def ur10():
    return calib.load_robot(robot="ur10", tool="tool0")


def _loaded(n: int) -> np.ndarray:
    """Half the poses unloaded, half carrying 5 kg 5 cm along the tool's z."""
    pl = np.zeros((n, 4))
    pl[n // 2 :] = [5.0, 0.0, 0.0, 0.05]
    return pl


def test_gravity_torques_are_pinocchios_with_the_payload_as_a_point_mass(ur10):
    """The payload's torque is J_c^T m g of its centre of mass (an independent formula)."""
    qv = sample_joints(ur10, 5, np.random.default_rng(0))
    Q = ur10.configurations(ur10.chain_names, qv)
    com = np.array([0.01, -0.02, 0.05])
    with_load = gravity_torques(ur10, Q, np.tile([3.0, *com], (5, 1)))
    without = gravity_torques(ur10, Q, np.zeros((5, 4)))
    model = ur10.model.copy()
    frame = model.frames[ur10.tool_frame_id]
    fid = model.addFrame(pin.Frame("com", frame.parentJoint, ur10.tool_frame_id,
                                   frame.placement * pin.SE3(np.eye(3), com), pin.FrameType.OP_FRAME))
    data = model.createData()
    v = [model.idx_vs[j.joint_id] for j in ur10.chain]
    for i, q in enumerate(Q):
        Jc = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        expected = -Jc.T @ (3.0 * np.array(GRAVITY))
        np.testing.assert_allclose(with_load[i] - without[i], expected[v], rtol=0, atol=1e-10)
    assert np.abs(without[:, 0]).max() < 1e-12  # a vertical first axis: no torque but for round-off,
    phi = JointTerms.for_campaign(ur10, Q, ("compliance",), np.zeros((5, 4))).phi
    assert np.all(phi[:, 0] == 0.0)  # which the features set to zero


@pytest.mark.parametrize("payload", [None, 4.0])
def test_term_columns_match_finite_differences(ur10, payload):
    """The terms' Jacobian (the joint's own-axis column times the feature) against central
    differences of the residual, with and without a payload."""
    meas = calib.simulate(ur10, 12, seed=2, payload=payload)
    problem = calib.build_problem(ur10, meas, terms="compliance,harmonics")
    terms = problem.layout.terms_indices()
    assert len(terms) == 6 * 5  # every revolute joint: compliance, sin1, cos1, sin2, cos2
    held = set(terms.tolist()) - set(problem.identifiable_terms.tolist())
    assert problem.layout.index("shoulder_pan_joint.compliance") in held  # no torque about a vertical axis
    rng = np.random.default_rng(3)
    x = problem.x0.copy()
    x[terms] = 1e-3 * rng.standard_normal(len(terms)) * problem.col_scale[terms] * ur10.reach
    J = problem.full_jacobian(x)[:, terms]
    h = 1e-6 * problem.col_scale[terms] * ur10.reach  # a deflection of about 1e-6 rad
    for k, i in enumerate(terms):
        e = np.zeros_like(x)
        e[i] = h[k]
        fd = (problem.evaluate(x + e, problem.all_rows, jacobian=False)[0].copy()
              - problem.evaluate(x - e, problem.all_rows, jacobian=False)[0]) / (2 * h[k])
        assert np.abs(J[:, k] - fd).max() <= 1e-6 * np.abs(fd).max() + 1e-12, problem.layout.names[i]


def _compliant_campaign(ur10, seed, n=300):
    return calib.simulate(ur10, n, noise=NOISE, seed=seed, compliance=COMPLIANCE, payload=_loaded(n))


def test_compliance_recovered_and_its_std_is_the_spread(ur10):
    """Forced compliance on simulated truth: each recovered within 3 std, and the std the spread of
    20 noise draws on the same poses (Monte-Carlo) within 35 %."""
    truth = calib.simulate(ur10, 150, noise=0.0, seed=0, compliance=COMPLIANCE, payload=_loaded(150))
    values, stds = [], []
    for seed in range(20):
        noise = NOISE * np.random.default_rng(100 + seed).standard_normal(truth.position.shape)
        meas = calib.Measurements(q=truth.q, joint_names=truth.joint_names, payload=truth.payload,
                                  position=truth.position + noise)
        got = {t["joint"]: t for t in calib.identify(ur10, meas, terms="compliance").joint_terms}
        values.append([got[j]["value"] for j in COMPLIANCE])
        stds.append([got[j]["std"] for j in COMPLIANCE])
    values, stds = np.array(values), np.array(stds)
    assert np.all(np.abs(values - np.array(list(COMPLIANCE.values()))) <= 3 * stds)
    spread, predicted = values.std(axis=0, ddof=1), stds.mean(axis=0)
    assert np.all(np.abs(spread / predicted - 1) < 0.35), (spread, predicted)


def test_harmonics_recovered_within_three_std(ur10):
    h = {"elbow_joint.sin1": 4e-4, "wrist_1_joint.cos2": -3e-4, "shoulder_lift_joint.cos1": 2e-4}
    meas = calib.simulate(ur10, 300, noise=NOISE, seed=4, harmonics=h)
    res = calib.identify(ur10, meas, terms="harmonics")
    got = {f"{t['joint']}.{t['term']}": t for t in res.joint_terms}
    for name, value in h.items():
        assert abs(got[name]["value"] - value) <= 3 * got[name]["std"], (name, got[name])
    others = [t for n, t in got.items() if n not in h]
    assert sum(abs(t["value"]) > 3 * t["std"] for t in others) <= 1  # noise: at most one 3-sigma of ~17


@pytest.mark.parametrize("name, seed", [("ur5", 0), ("ur5", 1), ("panda", 2), ("ur10", 3)])
def test_geometric_truth_keeps_no_term(name, seed):
    robot = calib.load_robot(robot=name)
    meas = calib.simulate(robot, 120, noise=NOISE, seed=seed)
    res = calib.identify(robot, meas, model="auto")
    assert res.model_selection["terms"] == [] and res.joint_terms == [] and res.urdf_geometry is None


def test_candidates_only_where_the_campaign_covers_the_feature(ur10):
    """The default's term candidates: a harmonic of order k only where the campaign's range of the
    joint spans 2 pi / k (or 80 % of the joint's range when shorter: the elbow's +-pi), a compliance
    only where the campaign's torques span half their range over the joint limits (both computed
    here independently of calib's term list); forced terms keep every one."""
    q = sample_joints(ur10, 80, np.random.default_rng(5))
    q[:, 1] = np.random.default_rng(6).uniform(-1.8, -1.4, 80)  # shoulder lift over 0.4 rad
    q[:, 3] = np.random.default_rng(7).uniform(-1.0, 1.5, 80)  # wrist 1 over 2.5 rad: pi > 2.5
    Q = ur10.configurations(ur10.chain_names, q)
    payload = np.zeros((80, 4))
    got = JointTerms.for_campaign(ur10, Q, ("compliance", "harmonics"), payload, covered=True)
    every = JointTerms.for_campaign(ur10, Q, ("compliance", "harmonics"), payload)
    names = set(zip(got.joint.tolist(), got.term, strict=True))
    tau = gravity_torques(ur10, Q, payload)
    lo, hi = ur10.joint_limits(ur10.chain_names)
    q_w = np.random.default_rng(11).uniform(lo, hi, size=(2000, 6))
    tau_w = gravity_torques(ur10, ur10.configurations(ur10.chain_names, q_w), np.zeros((2000, 4)))
    for k in range(6):
        span = np.ptp(q[:, k])
        for t in ("sin1", "cos1", "sin2", "cos2"):  # the period, or 80 % of a shorter joint range
            need = min(2 * np.pi / int(t[-1]), 0.8 * (hi[k] - lo[k]))
            assert ((k, t) in names) == (span >= need), (k, t, span)
        if np.ptp(tau_w[:, k]) == 0:  # a vertical axis: no torque anywhere (the gauge holds it)
            continue
        ratio = np.ptp(tau[:, k]) / np.ptp(tau_w[:, k])
        if abs(ratio - 0.5) > 0.05:  # clear of the threshold (calib samples the limits with 256 poses)
            assert ((k, "compliance") in names) == (ratio >= 0.5), (k, ratio)
    assert (1, "compliance") not in names and (1, "sin2") not in names and (3, "sin2") not in names
    assert len(every.term) == 6 * 5


def test_workspace_variance_is_the_spread_of_the_fit(ur10):
    """Test 3 of the terms' choice: the linearised variance of the predicted point over the joint
    ranges (calib.identification.selection.terms) against the spread of the predicted points when the candidate's
    parameters are drawn from its covariance (Monte-Carlo through the nonlinear model), within 15 %."""
    from calib.identification.selection.crossval import cross_validate
    from calib.identification.selection.folds import Folds
    from calib.identification.selection.terms import prediction_variance, workspace_moments
    from calib.model.jointterms import workspace_configurations

    meas = _compliant_campaign(ur10, seed=3, n=120)
    problem = calib.build_problem(ur10, meas, terms="compliance")
    cols = np.concatenate([problem.model_columns("full"), problem.term_columns(("compliance",))])
    x_bt = problem.fit(problem.model_columns("base-tool"), 0.0, problem.all_rows)
    x = problem.fit(cols, 0.0, problem.all_rows, start=x_bt)
    fd = Folds(problem, problem.all_rows, 5, 0)
    c = cross_validate(problem, [("full", 0.0)], 5, 0, None, problem.model_columns("full"), {"full": x},
                       extra_columns=problem.term_columns(("compliance",)), fold_data=fd)[0]
    Q = workspace_configurations(ur10, 64)
    phi = problem.terms.at(ur10, Q, np.zeros((64, 4)))
    predicted = prediction_variance(workspace_moments(problem, x, Q, phi), c)
    C = c.scoring.sigma2 * np.linalg.pinv(c.scoring.gram, hermitian=True)
    draws = np.random.default_rng(0).multivariate_normal(np.zeros(len(c.scoring.cols)), C, size=400)
    ev = problem.evaluator
    p = []
    for d in draws:
        z = x.copy()
        z[c.scoring.cols] += d
        ev.set_parameters(z, problem.kinematics.session_base0[0])
        p.append(ev.measure(Q, jacobian=False, phi=phi)[0][:, 0])
    spread = float(np.mean(np.sum(np.var(np.array(p), axis=0), axis=1)))
    assert abs(spread / predicted - 1) < 0.15, (spread, predicted)


def test_narrow_campaign_with_unmodelled_error_keeps_geometry(ur10):
    """A narrow campaign (+-0.3 rad), mm noise and an unmodelled sin(2q) error: the default keeps no
    term (the campaign covers neither a harmonic's period nor the torque ranges), so it predicts the
    whole joint ranges as geometry alone does."""
    meas = calib.simulate(ur10, 60, noise=5e-4, seed=2, joint_span=0.3, transmission=2e-3)
    res = calib.identify(ur10, meas, model="auto")
    geo = calib.identify(ur10, meas, model="auto", terms="none")
    assert res.model_selection["terms"] == [] and res.joint_terms == []
    np.testing.assert_allclose(res.values, geo.values, rtol=0, atol=1e-12)


def test_compliance_truth_keeps_compliance_and_predicts_another_payload(ur10, tmp_path):
    """Fitted at 0 and 5 kg, predicting other poses carrying 8 kg: the default within 25 um RMS of
    the truth (issue 18's goal), the geometric fit beyond 300 um; calibrated.urdf alone predicts
    (unloaded) like the geometric fit of the same data."""
    meas = _compliant_campaign(ur10, seed=0)
    res = calib.identify(ur10, meas, model="auto")
    assert res.model_selection["terms"] == ["compliance"]
    geo = calib.identify(ur10, meas, model="full")
    calib.save_calibration(tmp_path / "terms", ur10, res)
    calib.save_calibration(tmp_path / "geo", ur10, geo)
    cal, cal_geo = calib.load_calibration(tmp_path / "terms"), calib.load_calibration(tmp_path / "geo")
    qt = sample_joints(ur10, 200, np.random.default_rng(7))
    test = calib.simulate(ur10, noise=0.0, seed=0, compliance=COMPLIANCE, payload=8.0, joints=qt)

    def rms(p):
        return float(np.sqrt(np.mean(np.sum((p - test.position) ** 2, axis=1))))

    with pytest.warns(calib.exceptions.CalibWarning, match="8 kg where the campaign carried 0 .. 5 kg"):
        assert rms(cal.positions(test.joint_names, test.q, payload=8.0)) < 25e-6
    assert rms(cal_geo.positions(test.joint_names, test.q)) > 300e-6
    # the URDF alone (in its own instrument frame) against the geometric calibration, unloaded
    unloaded = calib.simulate(ur10, noise=0.0, seed=0, compliance=COMPLIANCE, joints=qt)
    alone = cal.positions(test.joint_names, test.q, terms=False)
    plain = cal_geo.positions(test.joint_names, test.q)
    e_alone = np.sqrt(np.mean(np.sum((alone - unloaded.position) ** 2, axis=1)))
    e_plain = np.sqrt(np.mean(np.sum((plain - unloaded.position) ** 2, axis=1)))
    assert e_alone < 1.1 * e_plain, (e_alone, e_plain)
    d = json.loads((tmp_path / "terms" / "result.json").read_text())
    assert {t["joint"] for t in d["joint_terms"]} >= set(COMPLIANCE) and d["rms_after_urdf"] > d["rms_after"]
    # held in memory (Calibration.of), the calibration predicts as the folder loaded back
    mem = calib.Calibration.of(ur10, res)
    for kw in ({"payload": 8.0}, {"terms": False}):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", calib.exceptions.CalibWarning)  # 8 kg: said above
            np.testing.assert_allclose(mem.positions(test.joint_names, test.q, **kw),
                                       cal.positions(test.joint_names, test.q, **kw), rtol=0, atol=1e-12)


def test_compensation_at_a_payload_lands_the_loaded_tool(ur10, tmp_path):
    """Compensated commands for targets carrying 8 kg, played on the simulated true robot carrying
    8 kg: within the noise of the targets (the same commands without the payload miss by more)."""
    res = calib.identify(ur10, _compliant_campaign(ur10, seed=1), terms="compliance")
    calib.save_calibration(tmp_path / "cal", ur10, res)
    cal = calib.load_calibration(tmp_path / "cal")
    qt = sample_joints(ur10, 40, np.random.default_rng(9))
    targets = calib.simulate(ur10, noise=0.0, seed=1, compliance=COMPLIANCE, payload=8.0, joints=qt).position
    out = calib.compensate(cal, targets, q_seed=qt, joint_names=ur10.chain_names, payload=8.0)
    reached = calib.simulate(ur10, noise=0.0, seed=1, compliance=COMPLIANCE, payload=8.0, joints=out.q).position
    miss = np.linalg.norm(reached - targets, axis=1)
    assert out.all_converged and np.sqrt(np.mean(miss**2)) < 2 * NOISE, miss.max()
    unloaded = calib.compensate(cal, targets, q_seed=qt, joint_names=ur10.chain_names)
    reached0 = calib.simulate(ur10, noise=0.0, seed=1, compliance=COMPLIANCE, payload=8.0, joints=unloaded.q).position
    assert np.sqrt(np.mean(np.sum((reached0 - targets) ** 2, axis=1))) > 5 * np.sqrt(np.mean(miss**2))


def test_command_line_terms_payload_and_csv(ur10, tmp_path, capsys):
    """simulate --compliance --payload-range writes the payload (CSV columns payload_mass ...),
    identify --terms compliance reads it back, the summary says what the URDF alone gives up."""
    data = tmp_path / "m.csv"
    assert main(["simulate", "--robot", "ur10", "--tool", "tool0", "--poses", "200", "--noise", "2e-5", "--seed", "5",
                 "--compliance", ",".join(f"{k}={v}" for k, v in COMPLIANCE.items()), "--payload-range", "0,6",
                 "--out", str(data)]) == 0
    header = data.read_text().splitlines()[1]
    assert header.endswith("payload_mass,payload_x,payload_y,payload_z")
    assert main(["identify", "--robot", "ur10", "--tool", "tool0", "--data", str(data), "--terms", "compliance",
                 "--model", "full", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "calibrated.urdf alone (geometric" in out and "elbow_joint.compliance" in out
    d = json.loads((tmp_path / "o" / "result.json").read_text())
    assert d["payloads"] and all(0 <= p["mass"] <= 6 for p in d["payloads"])
    got = {t["joint"]: t for t in d["joint_terms"]}
    for j, v in COMPLIANCE.items():
        assert abs(got[j]["value"] - v) <= 4 * got[j]["std"]


def test_terms_refused_where_they_cannot_be(tmp_path):
    """Compliance on a URDF without inertias is refused by name; an unknown kind too."""
    scara = calib.load_robot("robots/scara.urdf")
    meas = calib.simulate(scara, 40, seed=0)
    if not np.any(JointTerms.for_campaign(scara, scara.configurations(scara.chain_names, meas.q), ("compliance",),
                                          np.zeros((40, 4))).phi):
        with pytest.raises(calib.DataError, match="no mass"):
            calib.identify(scara, meas, terms="compliance")
    with pytest.raises(calib.DataError, match="terms must be"):
        calib.identify(scara, meas, terms="backlash")


def test_report_with_terms_agrees_with_identify(ur10, tmp_path, capsys):
    """calib report on a calibration with compliance: after (with the terms, at the campaign's
    payloads) and the URDF alone are identify's rms_after and rms_after_urdf; the page lists the terms."""
    pytest.importorskip("matplotlib")
    meas = _compliant_campaign(ur10, seed=2, n=120)
    calib.save_measurements(tmp_path / "m.npz", meas)
    res = calib.identify(ur10, meas, terms="compliance")
    calib.save_calibration(tmp_path / "cal", ur10, res)
    from calib.report.data import compute

    d = compute(tmp_path / "cal", tmp_path / "m.npz")
    assert np.sqrt(np.mean(d.pose_norm(d.error_after) ** 2)) == pytest.approx(res.rms_after, rel=1e-6)
    assert np.sqrt(np.mean(d.pose_norm(d.urdf_alone - d.measured) ** 2)) == pytest.approx(res.rms_after_urdf, rel=1e-6)
    assert main(["report", "--calibration", str(tmp_path / "cal"), "--data", str(tmp_path / "m.npz"),
                 "--out", str(tmp_path / "rep")]) == 0
    assert "calibrated.urdf alone" in capsys.readouterr().out
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "joint-space terms" in page and "elbow_joint.compliance" in page
    # round 3, item 13: with the campaign's payloads and the gravity
    assert "payloads of the campaign: 0 kg (60 poses), 5 kg at (0, 0, 0.05) m (60 poses); gravity 0,0,-9.81" in page


def test_the_payloads_line_is_bounded(ur10):
    """Round 3, item 16: a campaign whose 300 poses each carry their own mass printed a payloads line
    of 6661 characters; beyond 6 distinct payloads it gives their number and range."""
    meas = calib.simulate(ur10, 300, noise=NOISE, seed=0, compliance=COMPLIANCE, payload_range=(0.0, 5.0))
    res = calib.identify(ur10, meas, model="full", terms="compliance")
    (line,) = [x for x in calib.summary(res).splitlines() if x.startswith("payloads of the campaign")]
    assert len(res.payloads) == 300 and len(line) < 200
    assert line.startswith("payloads of the campaign: 300 distinct over 300 poses, 0.0")


def test_flipped_gravity_gives_a_negative_compliance_and_both_warn(ur10):
    """Round 3, item 3: `--gravity 0,0,9.81` flipped every compliance without a word. The default
    gravity recovers the positive simulated ones; the flipped one warns twice (the gravity up the
    base z, the compliance significantly negative), each kept in result.json's warnings."""
    from calib.identification.checked import identify_checked

    meas = _compliant_campaign(ur10, seed=2, n=120)
    kept = [w for w in identify_checked(ur10, meas, model="full", terms="compliance").warnings
            if "gravity" in w or "below zero" in w]
    assert kept == []
    res = identify_checked(ur10, meas, model="full", terms="compliance", gravity=(0.0, 0.0, 9.81))
    got = {t["joint"]: t["value"] for t in res.joint_terms}
    assert all(got[j] < 0 for j in COMPLIANCE)
    assert any("points up the URDF base frame's z axis" in w for w in res.warnings)
    negative = [w for w in res.warnings if "std below zero" in w and "gravity direction or its sign" in w]
    assert {"shoulder_lift_joint", "elbow_joint"} <= {w.split()[3] for w in negative} <= set(COMPLIANCE)


def test_payload_and_gravity_no_robot_has_are_refused(ur10, tmp_path, capsys):
    """Round 3, item 8: a payload in grams, x 1e6 or of 1e9 kg, a centre of mass 100 m away, a
    gravity in g, and --payload over the data's own payloads (it replaced them silently) are refused
    before any fit; a Moon gravity with --any-gravity, and legitimate ones, are not."""
    from conftest import refused

    from calib.identification.checked import identify_checked

    meas = calib.simulate(ur10, 40, noise=NOISE, seed=3)
    for payload, what in ((5000.0, "more than the robot's own mass in its URDF (32.7 kg)"), (1e9, "grams"),
                          ([5.0, 0.0, 0.0, 100.0], "centre of mass 100 m")):
        with pytest.raises(calib.DataError, match=what.replace("(", r"\(").replace(")", r"\)")):
            calib.build_problem(ur10, meas, terms="compliance", payload=payload)
    with pytest.raises(calib.DataError, match="leave out one of the two"):
        calib.build_problem(ur10, _compliant_campaign(ur10, seed=0, n=40), payload=5.0)
    with pytest.raises(calib.DataError, match="not the Earth's 9.81 m/s"):
        identify_checked(ur10, meas, gravity=(0, 0, -1.0))
    identify_checked(ur10, meas, model="full", terms="compliance", payload=10.0, gravity=(0, 0, -1.62),
                     any_gravity=True)
    data = tmp_path / "m.npz"
    calib.save_measurements(data, meas)
    base = ["identify", "--robot", "ur10", "--tool", "tool0", "--data", str(data), "--out", str(tmp_path / "o")]
    refused(capsys, [*base, "--payload", "5000"], "payload mass 5000 kg", "grams given for kilograms")
    refused(capsys, [*base, "--gravity", "0,0,-1"], "is 1 m/s^2 long", "given in g?")
    refused(capsys, ["simulate", "--robot", "ur10", "--tool", "tool0", "--payload", "1e9", "--out",
                     str(tmp_path / "s.npz")], "no robot arm carries that")
    assert not (tmp_path / "o").exists() and not (tmp_path / "s.npz").exists()


def _tiago(tmp_path, session: str):
    """The TIAGo of FIGAROH's example (tools/vs_figaroh.py builds its URDF) and one shipped session."""
    from conftest import ROOT, benchmark

    vf = benchmark("vs_figaroh")
    case = vf.tiago_case(ROOT / "data" / "tiago-mocap", tmp_path)
    return case.robot, calib.load_measurements(ROOT / "data" / "tiago-mocap" / session, robot=case.robot)


def test_the_default_keeps_no_undetermined_compliance(tmp_path):
    """Round 3, item 5: on a shipped TIAGo session (63 postures, 4 markers, 0 kg) the default kept
    arm_5's compliance 0.016 +- 0.027 and arm_7's -15 +- 26 rad/(N m). A term kept is now at least 2
    std from zero (test 4 of calib.identification.selection.terms): a compliance alone, a harmonic
    as its pair (sin_k, cos_k of a joint, kept or not as a set: its amplitude 2 std from zero, the
    std of the amplitude linearised), since the phase of a real harmonic puts one of the two near 0."""
    robot, meas = _tiago(tmp_path, "qualisys_2021-11-30-1403_static_postures.csv")
    res = calib.identify(robot, meas, model="auto")
    terms = {(t["joint"], t["term"]): (t["value"], t["std"]) for t in res.joint_terms}
    for (joint, term), (value, std) in terms.items():
        if term == "compliance":
            assert abs(value) >= 2 * std, (joint, value, std)
        else:  # sin_k or cos_k: the pair's amplitude
            k = term[-1]
            (s, ss), (c, sc) = terms[(joint, f"sin{k}")], terms[(joint, f"cos{k}")]
            amplitude = np.hypot(s, c)
            assert amplitude >= 2 * np.hypot(s * ss, c * sc) / amplitude, (joint, k, s, ss, c, sc)
    assert not {"arm_5_joint", "arm_7_joint"} & {t["joint"] for t in res.joint_terms if t["term"] == "compliance"}


def test_a_first_harmonic_is_kept_on_a_joint_limited_to_pi(ur10):
    """Round 3, item 10: the coverage rule asked a campaign to span 2 pi whatever the joint's limits,
    so the UR10 elbow's (+-pi) first harmonic was never a candidate. Now judged against the joint's
    own range: kept, and the held-out error against the simulated truth is the noise's."""
    h = {"elbow_joint.sin1": 4e-4, "elbow_joint.cos1": -3e-4}
    meas = calib.simulate(ur10, 150, noise=NOISE, seed=4, harmonics=h)
    res = calib.identify(ur10, meas, model="auto")
    got = {f"{t['joint']}.{t['term']}": t for t in res.joint_terms}
    for name, value in h.items():
        assert abs(got[name]["value"] - value) <= 3 * got[name]["std"], (name, got.get(name))
    qt = sample_joints(ur10, 200, np.random.default_rng(9))
    test = calib.simulate(ur10, noise=0.0, seed=4, harmonics=h, joints=qt)
    e = calib.Calibration.of(ur10, res).positions(test.joint_names, test.q) - test.position
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < NOISE


def test_the_terms_not_tried_are_said_and_forced_ones_uncovered_warn(ur10, capsys, tmp_path):
    """Round 3, items 10 and 9: one line says which terms the default did not try and why; forced
    terms the campaign does not cover (a +-0.2 rad campaign: they doubled the whole-workspace error)
    warn, and the warning is kept in result.json."""
    from calib.identification.checked import identify_checked

    meas = calib.simulate(ur10, 60, noise=NOISE, seed=5, joint_span=0.2)
    lines = []
    identify_checked(ur10, meas, model="auto", warn=lines.append)
    (note,) = [w for w in lines if w.startswith("note: joint-space terms not tried")]
    assert "harmonics of q of shoulder_pan_joint" in note and "less than their period" in note
    assert "compliance of shoulder_lift_joint" in note and "span less than 50 % of their range" in note
    res = identify_checked(ur10, meas, model="full", terms="harmonics")
    (w,) = [w for w in res.warnings if w.startswith("forced joint-space terms the campaign does not cover")]
    assert "harmonics of 2q of shoulder_pan_joint" in w and "extrapolate over the rest of the joint ranges" in w
    covered = identify_checked(ur10, calib.simulate(ur10, 200, noise=NOISE, seed=5), model="full", terms="harmonics")
    assert not [w for w in covered.warnings if "does not cover" in w]


def test_outliers_are_judged_against_the_final_model(ur10):
    """Round 3, item 4: with compliance kept, a clean simulated UR10 (20 um noise, 0 .. 5 kg, largest
    final residual near 3 sigma) had 18 "outliers": its heaviest poses, judged against the geometric
    model, which --drop-outliers then threw away. Judged against the final model: none, and a real
    one (a pose moved by 1 mm) is still flagged and dropped alone."""
    meas = calib.simulate(ur10, 300, noise=NOISE, seed=0, compliance=COMPLIANCE, payload_range=(0.0, 5.0))
    res = calib.identify(ur10, meas, model="auto")
    assert res.joint_terms and res.outliers == [] and float(np.max(res.residuals)) < 4 * NOISE
    position = meas.position.copy()
    position[7] += [1e-3, 0.0, 0.0]
    bad = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=position, payload=meas.payload)
    res = calib.identify(ur10, bad, model="auto", drop_outliers=True)
    assert res.outliers == [7] and res.dropped == [7] and res.joint_terms
