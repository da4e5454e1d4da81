"""Plans for where the robot works (issue 20): the workspace (I-optimal) criterion against a direct
evaluation, the workspace design against the D-optimal one in a region (achieved on simulated
campaigns), targets as tool positions, Jacobians at an identified geometry, what cannot be planned,
and ``simulate --joints`` into ``identify``."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import held_out_rms, planning_campaign, refused, snapshot

import calib
from calib.calibration import identified_evaluator
from calib.cli.entry import main
from calib.data.npz import read_npz
from calib.model.evaluator import KinematicEvaluator
from calib.planning import doptimal, ioptimal
from calib.planning.design import Constraints, DesignModel, Geometry, sample_configurations, tool_points
from calib.planning.targets import read_targets

SIGMA = 20e-6  # [m], a laser tracker
TOOL = np.array([0.03, -0.02, 0.05])  # [m], the marker on the tool, known to the planner
UR5_HOME = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
SCARA_HOME = np.array([0.5, 1.0, -0.1])
SCARA_REGION = Constraints(home=SCARA_HOME, joint_range=np.array([0.3, 0.3, 0.05]))


def _campaign(robot, q, seed, noise=SIGMA):
    """A simulated real robot (1 mm / 1 mrad errors, marker at TOOL, instrument 2 m away) measured at q."""
    return planning_campaign(robot, q, seed, TOOL, noise)


# -- the criterion -------------------------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 2, 3])
def test_workspace_state_updates_match_the_direct_computation(k):
    """Rank-k updated H_c, phi, addition and exchange gains equal their direct computation
    (additions through the ridge phase, then a swap)."""
    rng = np.random.default_rng(k)
    r = 3 * k + 1
    A = rng.standard_normal((70, k, r))
    B = rng.standard_normal((40, k, r))
    Z = np.einsum("tki,tkj->ij", B, B) / 40
    st = ioptimal.WorkspaceState(A, Z)
    for j in range(r + 2):
        st.add(j)
    st.swap(2, 50)
    M = st.eps * np.eye(r) + sum(A[j].T @ A[j] for j in st.chosen)
    P = np.linalg.inv(M)
    assert st.criterion() == pytest.approx(np.trace(Z @ P), rel=1e-9)
    H = np.einsum("ckp,pq,clq->klc", A, P @ Z @ P, A)  # stored k x k x C
    np.testing.assert_allclose(st.H, H, rtol=0, atol=1e-9 * np.abs(H).max())
    add, swap = st.add_gains(), st.exchange_gains(st.chosen[0])
    for j in (0, 61, 69):
        if j not in st.chosen:
            assert add[j] == pytest.approx(np.trace(Z @ P) - np.trace(Z @ np.linalg.inv(M + A[j].T @ A[j])), rel=1e-7)
        a = A[st.chosen[0]]
        expected = np.trace(Z @ P) - np.trace(Z @ np.linalg.inv(M - a.T @ a + A[j].T @ A[j]))
        assert (np.isneginf(swap[j]) if j in st.chosen else swap[j] == pytest.approx(expected, rel=1e-7, abs=1e-12))


def test_workspace_criterion_equals_the_prediction_of_the_chosen_poses(ur5):
    """The criterion the selection minimises is the predicted mean squared error over the targets:
    phi sigma^2 equals sigma^2 trace(J_T (J_D^T J_D)^+ J_T^T) / |T| computed directly from the raw
    identification Jacobian (every column of the complete parametrisation, pseudo-inverse), and the
    plan's printed prediction; and it is below the D-optimal and every random design's there."""
    cq = sample_configurations(ur5, 800, seed=3)
    tq = sample_configurations(ur5, 200, Constraints(home=UR5_HOME, joint_range=0.3), seed=4)
    model = DesignModel(ur5, np.vstack([sample_configurations(ur5, 300, seed=5), tq]), tool_offset=TOOL)
    A = model.blocks(cq)
    Bt = model.blocks(tq).reshape(-1, model.r)
    chosen, phi = ioptimal.select(A, 15, Bt.T @ Bt / len(tq))
    ev = KinematicEvaluator(ur5)
    x = np.zeros(ev.layout.size)
    x[ev.layout.tool_slice()] = TOOL
    ev.set_parameters(x, pin.SE3.Identity())

    def raw(q):
        _, J = ev.positions_and_jacobian(ur5.configurations(ur5.chain_names, q))
        return J.reshape(-1, J.shape[-1])[:, model.columns] * model.scale

    JD, JT = raw(cq[chosen]), raw(tq)
    direct = np.trace(JT @ np.linalg.pinv(JD.T @ JD, rcond=1e-10, hermitian=True) @ JT.T) / len(tq)
    assert phi == pytest.approx(direct, rel=1e-6)
    plan = calib.plan_poses(ur5, 15, SIGMA, candidates=cq, workspace=300, targets=tq, tool_offset=TOOL, seed=5)
    assert plan.settings["criterion"] == "workspace"
    assert sorted(map(tuple, plan.q)) == sorted(map(tuple, cq[chosen]))
    assert plan.accuracy.rms == pytest.approx(SIGMA * np.sqrt(direct), rel=1e-6)

    def phi_of(rows):
        J = A[rows].reshape(-1, model.r)
        return np.trace(np.linalg.solve(J.T @ J, Bt.T @ Bt)) / len(tq)

    assert phi < phi_of(doptimal.select(A, 15)[0])
    rng = np.random.default_rng(0)
    assert phi < min(phi_of(rng.choice(len(cq), 15, replace=False)) for _ in range(30))
    assert plan.accuracy.rms < plan.predictions["D-optimal"]["targets"].rms < plan.random.rms


def test_in_a_region_the_workspace_design_beats_the_d_optimal_one_achieved(ur5):
    """UR5, accuracy wanted within 0.3 rad of a working pose, poses free anywhere: campaigns at the
    workspace design, identified by calib.identify (complete model) on 6 simulated robots, miss less
    in the region (held-out configurations, noise-free truth) than those at the D-optimal design,
    by a margin; each as predicted within 20 %."""
    region = Constraints(home=UR5_HOME, joint_range=0.3)
    tq = sample_configurations(ur5, 400, region, seed=21)
    check = sample_configurations(ur5, 150, region, seed=22)
    cq = sample_configurations(ur5, 1500, seed=23)
    plan = calib.plan_poses(ur5, 25, SIGMA, candidates=cq, workspace=300, targets=tq, tool_offset=TOOL, seed=2)
    d_plan = calib.plan_poses(ur5, 25, SIGMA, candidates=cq, workspace=300, criterion="d", tool_offset=TOOL, seed=2)
    achieved = {}
    for name, q in (("workspace", plan.q), ("d", d_plan.q)):
        errors = [held_out_rms(ur5, t, calib.identify(ur5, m, model="full"), check)
                  for t, m in (_campaign(ur5, q, seed) for seed in range(6))]
        achieved[name] = float(np.sqrt(np.mean(np.square(errors))))
        predicted = calib.predict_accuracy(ur5, q, SIGMA, workspace=check, tool_offset=TOOL).rms
        assert abs(achieved[name] / predicted - 1) < 0.2, (name, achieved[name], predicted)
    assert achieved["workspace"] < 0.75 * achieved["d"], achieved


# -- targets ------------------------------------------------------------------------------------
def test_targets_as_tool_positions_reach_the_same_design_as_the_configurations(scara):
    """SCARA targets in a region (one elbow branch): their tool positions, turned into configurations
    by IK from the home, give back the configurations and the same planned poses."""
    tq = sample_configurations(scara, 150, SCARA_REGION, seed=31)
    positions = tool_points(scara, tq, TOOL)
    c = Constraints(home=SCARA_HOME)
    args = {"candidates": 600, "workspace": 200, "constraints": c, "tool_offset": TOOL, "seed": 3}
    by_q = calib.plan_poses(scara, 12, SIGMA, targets=tq, **args)
    by_p = calib.plan_poses(scara, 12, SIGMA, target_positions=positions, **args)
    np.testing.assert_allclose(by_p.target_q, tq, atol=1e-8)
    np.testing.assert_array_equal(by_p.q, by_q.q)
    assert by_p.accuracy.rms == pytest.approx(by_q.accuracy.rms, rel=1e-7)
    assert "positions of the measured point" in by_p.regions["targets"]
    assert by_q.regions["targets"] == "150 configurations"


def test_target_files_npz_and_csv(tmp_path, scara):
    names = scara.chain_names
    q = sample_configurations(scara, 5, SCARA_REGION, seed=1)
    np.savez(tmp_path / "t.npz", q=q, joint_names=np.array(names), position=np.zeros((5, 3)))
    tf = read_targets(tmp_path / "t.npz", scara)
    np.testing.assert_array_equal(tf.q, q)
    assert tf.position is None and tf.measured  # configurations win; the positions are measurements
    rows = "\n".join(";".join(f"{v:.17g}".replace(".", ",") for v in r) + ";note" for r in q)
    (tmp_path / "t.csv").write_text(f"# a comment\n{';'.join(names)};label\n{rows}\n")
    tf = read_targets(tmp_path / "t.csv", scara)
    np.testing.assert_allclose(tf.q, q, rtol=1e-15)
    assert tf.joint_names == tuple(names) and tf.ignored == ("label",)
    (tmp_path / "p.csv").write_text("x,y,z\n0.5,0.2,0.1\n0.4,-0.2,0.1\n")
    tf = read_targets(tmp_path / "p.csv", scara)
    assert tf.q is None and tf.position.shape == (2, 3)


# -- at the right geometry ----------------------------------------------------------------------
def test_prediction_at_an_identified_geometry_is_the_pseudo_inverse_there(ur5):
    """Geometry.from_result puts the Jacobians at the identified geometry: the prediction equals the
    pseudo-inverse computed with the identified model's own Jacobian (calib.calibration.identified_evaluator)
    over the identification's solved columns."""
    q = sample_configurations(ur5, 30, seed=41)
    wq = sample_configurations(ur5, 200, seed=42)
    truth, meas = _campaign(ur5, q, 3)
    result = calib.identify(ur5, meas, model="full")
    geometry = Geometry.from_result(ur5, result, "test")
    acc = calib.predict_accuracy(ur5, q, SIGMA, workspace=wq, geometry=geometry)
    problem = calib.build_problem(ur5, meas)
    cols, scale = problem.solved, problem.col_scale[problem.solved]
    ev = identified_evaluator(ur5, result)
    _, J = ev.positions_and_jacobian(problem.Q)
    _, Jw = ev.positions_and_jacobian(ur5.configurations(ur5.chain_names, wq))
    Ap = np.linalg.pinv(J.reshape(-1, J.shape[-1])[:, cols] * scale, rcond=1e-9)
    B = Jw.reshape(-1, Jw.shape[-1])[:, cols] * scale
    assert acc.rms == pytest.approx(SIGMA * np.sqrt(np.trace(B @ Ap @ Ap.T @ B.T) / len(wq)), rel=1e-3)
    nominal = calib.predict_accuracy(ur5, q, SIGMA, workspace=wq, tool_offset=result.tool_offset())
    assert acc.rms != pytest.approx(nominal.rms, rel=1e-6)  # the geometry is used


def test_cli_plan_at_the_geometry_of_a_campaign_or_a_calibration(tmp_path, capsys, ur5):
    q = sample_configurations(ur5, 30, seed=51)
    _, meas = _campaign(ur5, q, 4)
    calib.save_measurements(tmp_path / "m.npz", meas)
    assert main(["identify", "--robot", "ur5", "--data", str(tmp_path / "m.npz"), "--model", "full",
                 "--out", str(tmp_path / "cal")]) == 0
    base = ["plan", "--robot", "ur5", "--poses", "10", "--candidates", "400", "--workspace", "150", "--noise", "2e-5"]
    capsys.readouterr()
    assert main([*base, "--measured", str(tmp_path / "m.npz"), "--out", str(tmp_path / "a.npz")]) == 0
    out = capsys.readouterr().out
    assert "Jacobians at the identified geometry of" in out and "30 + 10 planned" in out
    calib.save_measurements(tmp_path / "m5.npz", meas.subset(np.arange(5)))  # too few poses to identify
    assert main([*base, "--measured", str(tmp_path / "m5.npz"), "--out", str(tmp_path / "a5.npz")]) == 0
    out, err = capsys.readouterr()
    assert "Jacobians at the nominal geometry (" in out and "could not be identified" in out
    assert err.startswith("warning: ") and "planning at the nominal geometry" in err and "Traceback" not in err
    assert main([*base, "--calibration", str(tmp_path / "cal"), "--out", str(tmp_path / "b.npz")]) == 0
    assert f"Jacobians at the geometry of the calibration {tmp_path / 'cal'}" in capsys.readouterr().out
    assert str(read_npz(tmp_path / "b.npz")["geometry"]).startswith("the geometry of the calibration")
    before = snapshot(tmp_path)
    refused(capsys, [*base, "--calibration", str(tmp_path / "cal"), "--out", str(tmp_path / "cal" / "x.npz")],
            "inside the input folder")
    refused(capsys, ["plan", "--robot", "ur10", *base[3:], "--calibration", str(tmp_path / "cal"),
                     "--out", str(tmp_path / "c.npz")], "not a calibration of this robot")
    assert snapshot(tmp_path) == before


# -- what cannot be planned ---------------------------------------------------------------------
@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--joint-range", "0"], ["every candidate is the same configuration", "--joint-range"]),
        (["--joint-range", "1e-6"], ["vary too little", "widen --joint-range"]),
        (["--joint-range", "0,0.5,0.5,0.5,0.5,0.5"], ["'shoulder_pan_joint' never move"]),
        (["--box", "5,5,5,6,6,6"], ["relax the constraints"]),
    ],
)
def test_cli_plan_refuses_what_cannot_be_planned(tmp_path, capsys, extra, needles):
    out = tmp_path / "plan.npz"
    refused(capsys, ["plan", "--robot", "ur5", "--poses", "25", "--candidates", "300", "--workspace", "100",
                     "--noise", "2e-5", "--out", str(out), *extra], *needles)
    assert list(tmp_path.iterdir()) == []


def test_a_joint_held_in_the_candidates_and_the_targets_is_planned(scara):
    """Poses measured with the quill held (a planar campaign): refused for the whole workspace, whose
    configurations move the quill, planned for targets at the same quill height (their prediction is
    finite, the whole workspace's infinite)."""
    c = Constraints(home=SCARA_HOME, joint_range=np.array([1.5, 2.0, 0.0]))
    with pytest.raises(calib.DataError, match="'joint3' never move"):
        calib.plan_poses(scara, 12, SIGMA, candidates=300, workspace=100, constraints=c)
    tq = sample_configurations(scara, 100, c, seed=2)
    plan = calib.plan_poses(scara, 12, SIGMA, candidates=300, workspace=100, constraints=c, targets=tq)
    assert np.isfinite(plan.accuracy.rms) and np.isinf(plan.predictions["planned"]["workspace"].rms)


def test_cli_plan_refuses_bad_targets(tmp_path, capsys, ur5):
    base = ["plan", "--robot", "ur5", "--poses", "25", "--candidates", "300", "--workspace", "100", "--noise",
            "2e-5", "--out", str(tmp_path / "p.npz")]
    q = np.zeros((3, 6))
    q[1, 2] = 4.0  # elbow_joint limits +-pi
    np.savez(tmp_path / "lim.npz", q=q, joint_names=np.array(ur5.chain_names))
    np.savez(tmp_path / "far.npz", position=np.array([[0.3, 0.1, 0.4], [5.0, 0.0, 0.0]]))
    np.savez(tmp_path / "none.npz", x=np.zeros(3))
    (tmp_path / "bad.csv").write_text("x,y,z\n0.3,0.1,abc\n")
    (tmp_path / "cols.csv").write_text("a,b\n1,2\n")
    inputs = snapshot(tmp_path)
    for name, needles in (("lim.npz", ["'elbow_joint' = 4", "target 2 (index 1)"]),
                          ("far.npz", ["1 of 2 target positions cannot be reached", "target 2"]),
                          ("none.npz", ["needs q and joint_names", "has: x"]),
                          ("bad.csv", ["line 2, column 3 ('z')", "'abc' is not a number"]),
                          ("cols.csv", ["no joint columns", "no x, y, z"]),
                          ("missing.npz", ["no such file"])):
        refused(capsys, [*base, "--targets", str(tmp_path / name)], *needles)
    assert snapshot(tmp_path) == inputs  # inputs unchanged, nothing written


# -- simulate --joints -> identify ----------------------------------------------------------------
def test_cli_plan_simulate_joints_identify_round_trip(tmp_path, capsys, scara):
    """calib plan, then calib simulate --joints plan.npz measures exactly the planned configurations
    (the simulated robot is the one the seed gives), calib identify calibrates from them, and the
    calibration misses the noise-free truth at the targets by about the prediction."""
    tq = sample_configurations(scara, 200, SCARA_REGION, seed=61)
    np.savez(tmp_path / "region.npz", q=tq, joint_names=np.array(scara.chain_names))
    assert main(["plan", "--robot", "scara", "--poses", "14", "--candidates", "800", "--workspace", "200", "--noise",
                 "20e-6", "--targets", str(tmp_path / "region.npz"), "--out", str(tmp_path / "plan.npz")]) == 0
    assert "workspace criterion" in capsys.readouterr().out
    plan = read_npz(tmp_path / "plan.npz")
    np.testing.assert_array_equal(plan["target_q"], tq)
    sim = ["simulate", "--robot", "scara", "--noise", "20e-6", "--seed", "5", "--joints", str(tmp_path / "plan.npz")]
    assert main([*sim, "--out", str(tmp_path / "meas.npz")]) == 0
    assert "at the configurations of" in capsys.readouterr().out
    meas = calib.load_measurements(tmp_path / "meas.npz")
    np.testing.assert_array_equal(meas.q, plan["q"])
    random = calib.simulate(scara, 14, noise=20e-6, seed=5)  # same seed: the same simulated robot
    np.testing.assert_array_equal(meas.extras["true_parameters"], random.extras["true_parameters"])
    assert main(["identify", "--robot", "scara", "--data", str(tmp_path / "meas.npz"), "--model", "full",
                 "--out", str(tmp_path / "cal")]) == 0
    result = calib.CalibrationResult.load(tmp_path / "cal" / "result.json")
    truth = KinematicEvaluator(scara)
    truth.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
    # the simulated marker is not the planner's (a random point within 5 cm): the prediction is approximate
    err = held_out_rms(scara, truth, result, tq)
    assert err < 2 * float(plan["predicted_rms"]), (err, float(plan["predicted_rms"]))
    # a CSV of joint values measures the same configurations
    lines = ",".join(scara.chain_names) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in plan["q"])
    (tmp_path / "joints.csv").write_text(lines + "\n")
    assert main([*sim[:-1], str(tmp_path / "joints.csv"), "--out", str(tmp_path / "m2.npz")]) == 0
    np.testing.assert_array_equal(calib.load_measurements(tmp_path / "m2.npz").position, meas.position)


def test_cli_simulate_joints_bad_input(tmp_path, capsys, scara):
    np.savez(tmp_path / "p.npz", position=np.zeros((2, 3)))
    q = np.array([[0.0, 0.0, -0.1], [0.0, 3.0, -0.1]])
    np.savez(tmp_path / "lim.npz", q=q, joint_names=np.array(scara.chain_names))
    base = ["simulate", "--robot", "scara", "--out", str(tmp_path / "m.npz")]
    inputs = snapshot(tmp_path)
    refused(capsys, [*base, "--joints", str(tmp_path / "lim.npz"), "--poses", "5"], "leave out --poses")
    refused(capsys, [*base, "--joints", str(tmp_path / "p.npz")], "needs joint values")
    refused(capsys, [*base, "--joints", str(tmp_path / "lim.npz")], "'joint2' = 3", "pose 2")
    refused(capsys, [*base[:-1], str(tmp_path / "lim.npz"), "--joints", str(tmp_path / "lim.npz")], "holds the input")
    assert snapshot(tmp_path) == inputs
