"""Several measurement sessions in one calibration (issue 13, item 4): each session its own
instrument frame (and, with ``tool_per_session``, its own tool), the robot shared."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import sessions_campaign

import calib
from calib.cli.entry import main
from calib.data.npz import load_measurements, save_measurements
from calib.exceptions import DataError
from calib.model.evaluator import KinematicEvaluator
from calib.model.registration import kabsch
from calib.model.sampling import sample_joints
from calib.report.text import summary
from calib.simulation.campaigns import random_errors, random_instrument

NOISE = 20e-6


def _base_positions(cal: calib.Calibration, robot, qv) -> np.ndarray:
    """The exported URDF's measured point in the robot base frame."""
    return np.array([cal.instrument_T_base.actInv(p) for p in cal.positions(robot.chain_names, qv)])


def test_sessions_recover_the_robot_of_one_session(ur5, tmp_path):
    """3 sessions with very different instrument frames give the same robot (the exported URDF's
    predictions in its base frame) as the same poses measured in one session, to noise level."""
    meas, x_true, frames, truth = sessions_campaign(ur5, 90, seed=5, sessions=["a", "b", "c"])
    # the same poses measured from one instrument (the first session's)
    T_a = frames["a"]
    label = meas.session
    one_pos = meas.position.copy()
    for s, T in frames.items():
        one_pos[label == s] = [T_a.act(T.actInv(p)) for p in meas.position[label == s]]
    one = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=one_pos)
    r1 = calib.identify(ur5, one)
    r3 = calib.identify(ur5, meas)
    calib.save_calibration(tmp_path / "one", ur5, r1)
    calib.save_calibration(tmp_path / "three", ur5, r3)
    c1, c3 = calib.load_calibration(tmp_path / "one"), calib.load_calibration(tmp_path / "three")
    qv = sample_joints(ur5, 50, np.random.default_rng(11))
    b1, b3 = _base_positions(c1, ur5, qv), _base_positions(c3, ur5, qv)
    assert np.abs(b3 - b1).max() < NOISE  # measured: 8 um
    # and the truth up to a rigid motion (joint 1's error frame is the instruments', by the gauge)
    p_true = truth.base_positions(ur5.configurations(ur5.chain_names, qv))
    M = kabsch(p_true, b3)
    assert np.abs(np.array([M.act(p) for p in p_true]) - b3).max() < 3 * NOISE
    # every session's residual at noise level, and its frame where the instrument was
    assert [s["name"] for s in r3.sessions] == ["a", "b", "c"]
    for s in r3.sessions:
        assert s["n_poses"] == 30
        assert 0.5 * NOISE < s["rms_after"] < 2 * NOISE
        assert s["rms_before"] > 10 * s["rms_after"]
        assert np.linalg.norm(np.asarray(s["instrument_T_base"])[:3, 3] - frames[s["name"]].translation) < 0.02
        at = meas.session == s["name"]
        pred = c3.positions(meas.joint_names, meas.q[at], session=s["name"])
        rms = np.sqrt(np.mean(np.sum((pred - meas.position[at]) ** 2, axis=1)))
        assert rms == pytest.approx(s["rms_after"], rel=1e-6)
    assert r3.parameter("base@b.tx").unit == "m"
    with pytest.raises(KeyError, match="no session 'z'"):
        c3.positions(meas.joint_names, meas.q[:2], session="z")
    text = summary(r3)
    assert "session b: 30 poses" in text
    saved = json.loads((tmp_path / "three" / "result.json").read_text())
    assert len(saved["sessions"]) == 3 and np.shape(saved["sessions"][1]["instrument_T_base"]) == (4, 4)


def test_tool_per_session_recovers_both_offsets(ur5, tmp_path):
    """2 sessions with different probe mounts: ``tool_per_session`` recovers both tool offsets (and
    without it the shared tool cannot fit both: residual far above the noise)."""
    tools = [np.array([0.05, 0.02, 0.10]), np.array([-0.03, 0.06, 0.08])]
    meas, _, _, _ = sessions_campaign(ur5, 60, seed=8, sessions=[1, 2], tools=tools)
    path = tmp_path / "m.npz"
    save_measurements(path, meas)
    assert main(["identify", "--robot", "ur5", "--data", str(path), "--out", str(tmp_path / "out"),
                 "--model", "full", "--tool-per-session"]) == 0
    cal = calib.load_calibration(tmp_path / "out")
    got = [np.asarray(s["tool_offset"]) for s in cal.result.sessions]
    for t_est, t_true in zip(got, tools, strict=True):
        assert np.abs(t_est - t_true).max() < 1e-4
    assert cal.result.tool_per_session and cal.result.parameter("tool@2.x").value == pytest.approx(got[1][0])
    for s in cal.result.sessions:
        assert s["rms_after"] < 2 * NOISE
        at = meas.session == int(s["name"])
        pred = cal.positions(meas.joint_names, meas.q[at], session=s["name"])
        assert np.sqrt(np.mean(np.sum((pred - meas.position[at]) ** 2, axis=1))) == pytest.approx(s["rms_after"],
                                                                                                 rel=1e-6)
    shared = calib.identify(ur5, meas, model="full")
    assert shared.rms_after > 20 * NOISE


def test_session_round_trips_npz_and_csv(tmp_path):
    rng = np.random.default_rng(0)
    q, p = rng.standard_normal((7, 2)), rng.standard_normal((7, 3))
    for label in (np.array([3, 3, 3, 5, 5, 5, 5]), np.array(["day1"] * 3 + ["day 2"] * 4)):
        meas = calib.Measurements(q=q, joint_names=("j1", "j2"), position=p, session=label)
        assert meas.session_names == (str(label[0]), str(label[-1]))
        assert meas.session_index.tolist() == [0, 0, 0, 1, 1, 1, 1]
        for name in ("m.npz", "m.csv"):
            save_measurements(tmp_path / name, meas, force=True)
            back = load_measurements(tmp_path / name)
            assert back.session.tolist() == label.tolist()
            assert back.joint_names == ("j1", "j2")  # the session column is not a joint
        assert meas.subset([0, 1, 2, 4, 5, 6]).session.tolist() == label[[0, 1, 2, 4, 5, 6]].tolist()


def test_a_session_with_two_poses_is_refused(tmp_path, capsys):
    rng = np.random.default_rng(0)
    q, p = rng.standard_normal((6, 2)), rng.standard_normal((6, 3))
    with pytest.raises(DataError, match=r"^session b has 2 poses \(first at pose 5 \(index 4\)\); a session needs "
                                        r"at least 3"):
        calib.Measurements(q=q, joint_names=("j1", "j2"), position=p, session=np.array(list("aaaabb")))
    (tmp_path / "m.csv").write_text("j1,j2,x,y,z,session\n" + "".join(
        f"{a},{b},{c},{d},{e},{s}\n" for (a, b), (c, d, e), s in zip(q, p, "aaaabb", strict=True)))
    with pytest.raises(DataError, match=r"m.csv: session b has 2 poses \(first at line 6\)"):
        load_measurements(tmp_path / "m.csv")


def test_sessions_with_a_known_instrument_refused(ur5):
    meas, *_ = sessions_campaign(ur5, 12, seed=1, sessions=["a", "b"])
    with pytest.raises(DataError, match="fix_base and instrument_T_base apply to one session"):
        calib.build_problem(ur5, meas, fix_base=True)


def test_session_jacobian_matches_finite_differences(ur5):
    """The session bases' (and tools') columns: finite differences on the manifold (h = 1e-6)."""
    tools = [np.array([0.05, 0.02, 0.10]), np.array([-0.03, 0.06, 0.08])]
    meas, *_ = sessions_campaign(ur5, 20, seed=2, sessions=["a", "b"], tools=tools)
    pr = calib.build_problem(ur5, meas, tool_per_session=True)
    x = pr.x0 + 1e-3 * np.random.default_rng(3).standard_normal(len(pr.x0))
    J = pr.full_jacobian(x)
    r0 = pr.evaluate(x, pr.all_rows, jacobian=False)[0]
    h = 1e-6
    for i in [*pr.layout.session_base(1), *pr.layout.session_tool(1), 0, 7]:
        xh = x.copy()
        xh[i] += h
        fd = (pr.evaluate(xh, pr.all_rows, jacobian=False)[0] - r0) / h
        assert np.abs(fd - J[:, i]).max() < 1e-5, pr.layout.names[i]
    rows_a = np.repeat(meas.session == "a", 3)
    assert np.abs(J[rows_a][:, pr.layout.session_base(1)]).max() == 0.0


@pytest.mark.parametrize("tool_per_session", [False, True])
def test_report_of_a_calibration_of_several_sessions(ur5, tmp_path, capsys, tool_per_session):
    """calib report registers and predicts every session in its own instrument frame: after
    calibration every session's errors are at the noise, and the per-session rows say so; data
    without session labels, or with a session the calibration does not know, are refused."""
    from calib.cli.entry import main
    from calib.report.data import compute

    tools = [np.array([0.05, 0.02, 0.10]), np.array([-0.03, 0.06, 0.08])] if tool_per_session else None
    meas, *_ = sessions_campaign(ur5, 40, seed=2, sessions=["a", "b"], tools=tools)
    result = calib.identify(ur5, meas, tool_per_session=tool_per_session)
    calib.save_calibration(tmp_path / "cal", ur5, result)
    calib.save_measurements(tmp_path / "m.npz", meas)
    d = compute(tmp_path / "cal", tmp_path / "m.npz")
    after, before = d.norm(d.error_after), d.norm(d.error_before)
    assert np.sqrt(np.mean(after**2)) < 3 * NOISE < 1e-3 < np.sqrt(np.mean(before**2))
    for s in result.sessions:  # the report's after-errors are the identification's own, per session
        at = np.asarray(meas.session) == s["name"]
        assert abs(np.sqrt(np.mean(after[at] ** 2)) - s["rms_after"]) < 1e-9
    assert [name for name, _ in d.sessions] == ["a", "b"]
    assert main(["report", "--calibration", str(tmp_path / "cal"), "--data", str(tmp_path / "m.npz"),
                 "--out", str(tmp_path / "rep")]) == 0
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "session a: RMS before / after (20 points)" in page and "each session's own" in page

    calib.save_measurements(tmp_path / "none.npz", dataclasses.replace(meas, session=None))
    with pytest.raises(calib.DataError, match="2 sessions .a, b.*session column"):
        compute(tmp_path / "cal", tmp_path / "none.npz")
    other = np.where(np.asarray(meas.session) == "b", "c", "a")
    calib.save_measurements(tmp_path / "other.npz", dataclasses.replace(meas, session=other))
    with pytest.raises(calib.DataError, match="session.s. c are not the calibration's"):
        compute(tmp_path / "cal", tmp_path / "other.npz")


def test_dropping_outliers_never_empties_a_session(ur5):
    """A 4-pose session whose poses are all flagged (one 10 mm glitch there): refused with the
    session named, instead of reporting an instrument frame no kept pose determines."""
    meas, *_ = sessions_campaign(ur5, 60, seed=4, sessions=["a"] * 14 + ["c"])
    p = meas.position.copy()
    p[14] += 0.01
    bad = dataclasses.replace(meas, position=p)
    try:
        result = calib.identify(ur5, bad, drop_outliers=True)
    except calib.DataError as e:
        assert "session c" in str(e), e
    else:  # not all flagged: then the session kept its 3 poses and is fitted
        c = next(s for s in result.sessions if s["name"] == "c")
        assert c["n_poses"] >= 3 and c["rms_after"] < 1e-3, c


def test_tangent_to_coordinates_maps_the_tangent_jacobian_to_the_coordinates_one(ur5):
    """The natural report derives the exp6-coordinate Jacobian (and back) from the tangent one by
    the chain rule; with sessions each session's instrument twist has its own Jexp6."""
    tools = [np.array([0.05, 0.02, 0.10]), np.array([-0.03, 0.06, 0.08])]
    meas, *_ = sessions_campaign(ur5, 20, seed=4, sessions=["a", "b"], tools=tools)
    pr = calib.build_problem(ur5, meas, tool_per_session=True)
    x = pr.x0 + 3e-2 * np.random.default_rng(5).standard_normal(len(pr.x0))
    T, J = pr.tangent_jacobian(x), pr.full_jacobian(x)
    assert np.abs(T - J).max() > 1e-3  # the chain rule matters at this x
    scale = np.abs(J).max()
    np.testing.assert_allclose(pr.tangent_to_coordinates(T, x), J, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(pr.tangent_to_coordinates(J, x, inverse=True), T, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("tool_per_session", [False, True])
def test_report_of_pose_data_from_several_sessions(ur5, tmp_path, tool_per_session):
    """Pose data from two sessions (with a tool per session: each its own measured frame, offset and
    rotated): the report's errors are at the noise in position and rotation, every session
    predicted in its own instrument frame with its own tool (``tool@b.*`` of the result)."""
    from calib.report.data import compute

    rng = np.random.default_rng(1)
    ev = KinematicEvaluator(ur5, tool_rotation=True)
    lay0 = calib.ParameterLayout.for_robot(ur5)
    x0, x = random_errors(ur5, rng), np.zeros(ev.layout.size)
    for k in range(lay0.n_joints - 1):  # the last joint's errors would move into the tools
        x[ev.layout.joint_slice(k)] = x0[lay0.joint_slice(k)]
    qv = sample_joints(ur5, 60, rng)
    Q = ur5.configurations(ur5.chain_names, qv)
    label = np.array(["a", "b"] * 30)
    T = np.tile(np.eye(4), (60, 1, 1))
    tools = {"a": ([0.02, 0.01, 0.05], [0.2, 0.1, -0.3]), "b": ([-0.03, 0.04, 0.07], [0.3, -0.2, 0.5])}
    for s in ("a", "b"):
        t, r = tools[s] if tool_per_session else tools["a"]
        x[ev.layout.marker_slice(0)], x[ev.layout.tool_rotation_slice()] = t, r
        ev.set_parameters(x, random_instrument(rng))
        p, R, _, _ = ev.measure(Q[label == s], jacobian=False)
        T[label == s, :3, :3], T[label == s, :3, 3] = R, p[:, 0]
    T[:, :3, 3] += NOISE * rng.standard_normal((60, 3))
    meas = calib.Measurements(q=qv, joint_names=ur5.chain_names, pose=T, session=label)
    calib.save_measurements(tmp_path / "m.npz", meas)
    result = calib.identify(ur5, meas, tool_per_session=tool_per_session)
    calib.save_calibration(tmp_path / "cal", ur5, result)
    d = compute(tmp_path / "cal", tmp_path / "m.npz")
    after, before = d.norm(d.error_after), d.norm(d.error_before)
    assert np.sqrt(np.mean(after**2)) < 3 * NOISE < 1e-3 < np.sqrt(np.mean(before**2))
    assert d.rotation_after.max() < 1e-6 < 1e-3 < d.rotation_before.max()
    # before and after, per session and pose, are the identification's own (its start and solution)
    problem = calib.build_problem(ur5, meas, tool_per_session=tool_per_session)
    x = np.array([p.value for p in result.parameters])
    for at_x, pos, rot in ((problem.x0, before, d.rotation_before), (x, after, d.rotation_after)):
        pos_ref, rot_ref = problem.errors(at_x)
        assert np.abs(pos - pos_ref).max() < 1e-9 and np.abs(rot - rot_ref).max() < 1e-9
    for s in result.sessions:
        at = label == s["name"]
        assert abs(np.sqrt(np.mean(after[at] ** 2)) - s["rms_after"]) < 1e-9


def test_report_sessions_refused_or_drawn_right(ur5, tmp_path, monkeypatch):
    """A calibration from one named session refuses data of another (its instrument frame is that
    session's); with several sessions measured in x and y only, the workspace plot draws the
    measured points where the calibrated model puts them (their z is the model's)."""
    from calib.report.data import compute
    from calib.report.page import plot_workspace

    meas, *_ = sessions_campaign(ur5, 30, seed=5, sessions=["a"])
    calib.save_calibration(tmp_path / "one", ur5, calib.identify(ur5, meas))
    calib.save_measurements(tmp_path / "b.npz", dataclasses.replace(meas, session=np.full(len(meas), "b")))
    with pytest.raises(calib.DataError, match=r"session\(s\) b are not the calibration's \(a\)"):
        compute(tmp_path / "one", tmp_path / "b.npz")

    meas, *_ = sessions_campaign(ur5, 40, seed=6, sessions=["a", "b"])
    flat = meas.position.copy()
    flat[:, 2] = 0.0  # a planar instrument holds nothing in z
    planar = dataclasses.replace(meas, position=flat)
    calib.save_calibration(tmp_path / "xy", ur5, calib.identify(ur5, planar, components="xy"))
    calib.save_measurements(tmp_path / "xy.npz", planar)
    d = compute(tmp_path / "xy", tmp_path / "xy.npz")
    assert np.sqrt(np.mean(d.norm(d.error_after) ** 2)) < 3 * NOISE
    import calib.report.page as report

    figures = []
    monkeypatch.setattr(report, "_png", lambda fig: figures.append(fig) or b"")
    plot_workspace(d)
    drawn = {line.get_label(): np.asarray(line.get_xydata()) for line in figures[0].axes[0].get_lines()}
    gap = np.linalg.norm(drawn["measured"] - drawn["calibrated model"], axis=1)
    assert gap.max() < 5 * NOISE


def test_session_tools_of_every_marker(ur5, tmp_path):
    """Two markers, a tool per session: the report's errors are the identification's, and
    ``positions(session=)`` of a calibrated URDF loaded with the second marker link as its tool is
    that marker's own point in the session (it took the first marker's offset)."""
    from calib.report.data import compute

    rng = np.random.default_rng(2)
    ev = KinematicEvaluator(ur5, n_markers=2)
    lay0 = calib.ParameterLayout.for_robot(ur5)
    x0, x = random_errors(ur5, rng), np.zeros(ev.layout.size)
    for k in range(lay0.n_joints - 1):
        x[ev.layout.joint_slice(k)] = x0[lay0.joint_slice(k)]
    qv = sample_joints(ur5, 60, rng)
    Q = ur5.configurations(ur5.chain_names, qv)
    label, P = np.array(["a", "b"] * 30), np.empty((60, 2, 3))
    tools = {"a": ([0.02, 0.01, 0.05], [0.06, 0.0, 0.05]), "b": ([-0.03, 0.04, 0.07], [0.0, 0.05, 0.09])}
    for s in "ab":
        x[ev.layout.marker_slice(0)], x[ev.layout.marker_slice(1)] = tools[s]
        ev.set_parameters(x, random_instrument(rng))
        P[label == s] = ev.measure(Q[label == s], jacobian=False)[0]
    P += NOISE * rng.standard_normal(P.shape)
    meas = calib.Measurements(q=qv, joint_names=ur5.chain_names, position=P, session=label)
    result = calib.identify(ur5, meas, tool_per_session=True)
    calib.save_calibration(tmp_path / "cal", ur5, result)
    calib.save_measurements(tmp_path / "m.npz", meas)
    d = compute(tmp_path / "cal", tmp_path / "m.npz")
    assert abs(np.sqrt(np.mean(d.norm(d.error_after) ** 2)) - result.rms_after) < 1e-12
    cal = calib.load_calibration(tmp_path / "cal")
    second = calib.robot.robot_from_xml((tmp_path / "cal" / "calibrated.urdf").read_text(), tool="measured_point_2")
    cal2 = calib.Calibration(second, cal.instrument_T_base, cal.result)
    for s in ("a", "b"):
        np.testing.assert_allclose(cal2.positions(meas.joint_names, qv[:5], session=s),
                                   cal.measure(meas.joint_names, qv[:5], session=s)[0][:, 1], rtol=0, atol=1e-12)
