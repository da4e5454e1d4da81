"""Experiment design (calib plan): D-optimal selection against random designs, the predicted accuracy
against simulated campaigns and an independent pseudo-inverse computation, constraints, the CLI."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, held_out_rms, planning_campaign, refused, snapshot

import calib
from calib.cli.entry import main
from calib.data.npz import read_npz
from calib.planning import doptimal
from calib.planning.design import Constraints, DesignModel, sample_configurations, tool_points

SIGMA = 20e-6  # [m], a laser tracker
TOOL = np.array([0.03, -0.02, 0.05])  # [m], the marker on the tool, known to the planner


def _campaign(robot, q, seed, noise=SIGMA):
    """A simulated real robot (1 mm / 1 mrad errors, marker at TOOL, instrument 2 m away) measured at q."""
    return planning_campaign(robot, q, seed, TOOL, noise)


# -- the selection algorithm --------------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_rank_k_updates_match_the_direct_determinant(k):
    """Woodbury-updated G_c, log det and exchange gains equal their direct computation, through the
    ridge phase (M singular but for eps), additions and a swap (k measured rows per pose)."""
    rng = np.random.default_rng(k)
    A = rng.standard_normal((60, k, 3 * k - 1))
    st = doptimal.DesignState(A)
    for j in (3, 17, 42, 5):
        st.add(j)
    st.swap(17, 30)
    assert st.chosen == [3, 30, 42, 5]
    M = st.eps * np.eye(A.shape[2]) + sum(A[j].T @ A[j] for j in st.chosen)
    assert st.logdet() == pytest.approx(np.linalg.slogdet(M)[1], abs=1e-10)
    G = np.einsum("ckp,pq,clq->ckl", A, np.linalg.inv(M), A)
    np.testing.assert_allclose(st.G.transpose(2, 0, 1), G, atol=1e-10)  # stored k x k x C
    gains = st.exchange_gains(42)
    for j in (0, 9, 59):
        M2 = M - A[42].T @ A[42] + A[j].T @ A[j]
        assert gains[j] == pytest.approx(np.linalg.slogdet(M2)[1] - np.linalg.slogdet(M)[1], abs=1e-9)
    assert np.isneginf(gains[st.chosen]).all()


@pytest.mark.parametrize("name", ["scara", "ur5"])
def test_greedy_d_optimal_never_scores_below_random(robots, name):
    """On the same budget and candidates, the planned design's D-criterion beats each of 100 random
    designs, exchange never lowers the greedy one, and its predicted error is below the random median."""
    robot = robots[name]
    cq = sample_configurations(robot, 1500, seed=3)
    model = DesignModel(robot, cq[:500])
    A = model.blocks(cq)
    n = model.r // 3 + 4
    greedy, ld_greedy = doptimal.select(A, n, max_passes=0)
    chosen, ld = doptimal.select(A, n)
    assert len(set(chosen.tolist())) == n and ld >= ld_greedy - 1e-9
    Bw = model.blocks(cq[:500]).reshape(-1, model.r)

    def rms(rows):  # sigma sqrt(mean trace J_w (J^T J)^-1 J_w^T), directly
        J = A[rows].reshape(-1, model.r)
        return SIGMA * np.sqrt(np.trace(Bw @ np.linalg.solve(J.T @ J, Bw.T)) / 500)

    rng = np.random.default_rng(1)
    random_ld, random_rms = [], []
    for _ in range(100):
        rows = rng.choice(len(A), n, replace=False)
        J = A[rows].reshape(-1, model.r)
        random_ld.append(np.linalg.slogdet(J.T @ J)[1])
        random_rms.append(rms(rows))
    J = A[chosen].reshape(-1, model.r)
    assert np.linalg.slogdet(J.T @ J)[1] > max(random_ld)
    assert rms(chosen) < np.median(random_rms)
    planned = calib.predict_accuracy(robot, cq[chosen], SIGMA, workspace=cq[:500])
    assert planned.rms == pytest.approx(rms(chosen), rel=1e-6)
    assert planned.d_optimality > 0 and planned.condition_number >= 1


def test_tour_is_a_permutation_and_shortens_the_motion():
    rng = np.random.default_rng(2)
    q = rng.uniform(-2, 2, (40, 6))
    order = doptimal.tour(q)
    assert sorted(order.tolist()) == list(range(40))
    assert doptimal.path_length(q[order]) < 0.6 * doptimal.path_length(q)


# -- the prediction --------------------------------------------------------------------------------
def test_prediction_equals_the_pseudo_inverse_at_a_perturbed_geometry(ur5):
    """Independent answer: sigma sqrt(mean trace J_w (J^T J)^+ J_w^T) over every solved column of the
    identification problem, at a 1 mm / 1 mrad geometry (pinv, rcond 1e-9), as in test_crb."""
    q = sample_configurations(ur5, 25, seed=5)
    wq = sample_configurations(ur5, 300, seed=6)
    acc = calib.predict_accuracy(ur5, q, SIGMA, workspace=wq, tool_offset=TOOL)
    truth, meas = _campaign(ur5, q, 0)
    problem = calib.build_problem(ur5, meas)
    cols, scale = problem.solved, problem.col_scale[problem.solved]
    _, J = truth.positions_and_jacobian(problem.Q)
    _, Jw = truth.positions_and_jacobian(ur5.configurations(ur5.chain_names, wq))
    A = J.reshape(-1, J.shape[-1])[:, cols] * scale
    B = Jw.reshape(-1, Jw.shape[-1])[:, cols] * scale
    Ap = np.linalg.pinv(A, rcond=1e-9)
    expected = SIGMA * np.sqrt(np.trace(B @ Ap @ Ap.T @ B.T) / len(wq))
    assert acc.rms == pytest.approx(expected, rel=0.02)
    assert acc.max >= acc.rms and len(acc.point_std) == 300


def test_a_design_that_does_not_determine_the_model_predicts_inf(ur5):
    """4 poses (12 values) for 27 directions, or 30 poses with a joint that never moves while the
    workspace moves it: the error there is not bounded."""
    wq = sample_configurations(ur5, 200, seed=3)
    assert np.isinf(calib.predict_accuracy(ur5, wq[:4], SIGMA, workspace=wq).rms)
    q = sample_configurations(ur5, 30, seed=4)
    q[:, 0] = 0.5
    acc = calib.predict_accuracy(ur5, q, SIGMA, workspace=wq, tool_offset=TOOL)
    assert np.isinf(acc.rms) and acc.condition_number > 1e12
    # moving it by 1 mrad determines the axis, badly: finite, but 500 times the noise
    q[:, 0] += 1e-3 * np.random.default_rng(0).standard_normal(30)
    acc = calib.predict_accuracy(ur5, q, SIGMA, workspace=wq, tool_offset=TOOL)
    assert 500 * SIGMA < acc.rms < np.inf


@pytest.mark.parametrize(("name", "n_poses"), [("scara", 12), ("panda", 40)])
def test_prediction_matches_simulated_campaigns(robots, name, n_poses):
    """Planned and random campaigns identified by calib.identify (complete model) on simulated robots
    with known errors: the held-out error (measured point, instrument frame, noise-free truth)
    averaged over seeds is the predicted one within 15 %."""
    robot = robots[name]
    wq = sample_configurations(robot, 300, seed=7)
    plan = calib.plan_poses(robot, n_poses, SIGMA, candidates=1500, workspace=wq, tool_offset=TOOL, seed=1)
    q_random = sample_configurations(robot, n_poses, seed=8)
    predicted_random = calib.predict_accuracy(robot, q_random, SIGMA, workspace=wq, tool_offset=TOOL)
    for q, predicted in ((plan.q, plan.accuracy.rms), (q_random, predicted_random.rms)):
        achieved = []
        for seed in range(8):
            truth, meas = _campaign(robot, q, seed)
            achieved.append(held_out_rms(robot, truth, calib.identify(robot, meas, model="full"), wq))
        ratio = np.sqrt(np.mean(np.square(achieved))) / predicted
        assert abs(ratio - 1) < 0.15, (name, ratio, predicted)
    assert plan.accuracy.rms < predicted_random.rms


# -- constraints ---------------------------------------------------------------------------------
def test_limits_and_constraints_are_honoured(ur5):
    home = np.array([0.3, -1.2, 1.0, -1.4, -1.57, 0.2])
    box = (np.array([-0.2, -0.8, 0.0]), np.array([0.9, 0.8, 1.0]))
    instrument = np.array([2.0, 0.0, 0.5])
    c = Constraints(home=home, joint_range=0.3, box=box, instrument=instrument, min_distance=1.6)
    plan = calib.plan_poses(ur5, 20, SIGMA, candidates=1000, constraints=c, workspace=300, tool_offset=TOOL)
    lo, hi = ur5.joint_limits(ur5.chain_names)
    # the targets default to the whole workspace; the prediction where poses may be measured is beside
    region = plan.predictions["planned"]["region"]
    assert len(plan.accuracy.workspace_q) == 300 and plan.accuracy.rms > region.rms
    for q in (plan.q, region.workspace_q):
        assert np.all(q >= np.maximum(lo, home - 0.3)) and np.all(q <= np.minimum(hi, home + 0.3))
        p = tool_points(ur5, q, TOOL)
        assert np.all((p >= box[0]) & (p <= box[1]))
        assert np.all(np.linalg.norm(p - instrument, axis=1) >= 1.6)
    np.testing.assert_allclose(plan.pose_points, tool_points(ur5, plan.q, TOOL))
    # a narrow campaign determines less well than the full workspace
    free = calib.plan_poses(ur5, 20, SIGMA, candidates=1000, workspace=300, tool_offset=TOOL)
    assert plan.accuracy.condition_number > free.accuracy.condition_number


def test_components_and_fixed_base_change_what_is_predicted(scara):
    """Planar x-y data in the base frame (the seed paper's setting): 2 rows per pose; the quill's
    direction is never measured, so fewer parameters are identifiable than with xyz."""
    xy = calib.plan_poses(scara, 15, SIGMA, candidates=800, workspace=300, components="xy", fix_base=True)
    xyz = calib.plan_poses(scara, 15, SIGMA, candidates=800, workspace=300)
    assert len(xy.parameters) < len(xyz.parameters)
    assert "base.tx" not in xy.parameters and "base.tx" in xyz.parameters


def test_sequential_planning_adds_the_poses_that_help_most(ur5):
    """Poses measured in a narrow box, then 10 more: planned beats random, and both beat none."""
    c = Constraints(home=np.array([0.0, -1.5, 1.5, -1.5, -1.5, 0.0]), joint_range=0.4)
    measured = sample_configurations(ur5, 15, c, seed=9)
    plan = calib.plan_poses(ur5, 10, SIGMA, candidates=1000, measured=measured, workspace=300)
    assert plan.q.shape == (10, 6) and plan.measured is not None
    assert plan.accuracy.rms < plan.random.rms < plan.measured.rms
    # the combined prediction is the prediction of the combined campaign
    both = calib.predict_accuracy(ur5, np.vstack([measured, plan.q]), SIGMA, workspace=plan.accuracy.workspace_q)
    assert both.rms == pytest.approx(plan.accuracy.rms, rel=1e-6)


# -- command line --------------------------------------------------------------------------------
def test_cli_plan_round_trips_into_identify(tmp_path, capsys, ur5):
    out = tmp_path / "plan.npz"
    png = tmp_path / "map.png"
    argv = ["plan", "--robot", "ur5", "--poses", "25", "--candidates", "1500", "--workspace", "300",
            "--noise", "20e-6", "--tool-offset", "0.03,-0.02,0.05", "--out", str(out), "--map", str(png)]
    assert main(argv) == 0
    stdout = capsys.readouterr().out
    assert "25 planned" in stdout and "25 random" in stdout and "wrote" in stdout
    plan = read_npz(out)
    assert plan["q"].shape == (25, 6) and list(plan["joint_names"]) == ur5.chain_names
    assert float(plan["predicted_rms"]) < float(plan["random_rms"])
    assert png.read_bytes().startswith(b"\x89PNG")
    # measure the plan on a simulated robot, identify it with the CLI
    truth, meas = _campaign(ur5, plan["q"], 0)
    calib.save_measurements(tmp_path / "meas.npz", meas)
    assert main(["identify", "--robot", "ur5", "--data", str(tmp_path / "meas.npz"), "--model", "full",
                 "--out", str(tmp_path / "cal")]) == 0
    result = calib.CalibrationResult.load(tmp_path / "cal" / "result.json")
    wq = sample_configurations(ur5, 200, seed=11)
    assert held_out_rms(ur5, truth, result, wq) < 3 * float(plan["predicted_rms"])
    # never overwritten without --force
    before = snapshot(tmp_path)
    refused(capsys, argv, "already exists", "--force")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--noise", "0"], ["noise must be a positive"]),
        (["--noise", "20e-6", "--box", "0,0,0,1,1"], ["--box needs 6 values"]),
        (["--noise", "20e-6", "--box", "5,5,5,6,6,6"], ["relax the constraints"]),
        (["--noise", "20e-6", "--min-distance", "1"], ["--min-distance needs --instrument"]),
        (["--noise", "20e-6", "--home", "0,0"], ["home needs 6 finite values"]),
        (["--noise", "20e-6", "--home", "9,0,0,0,0,0"], ["outside its limits"]),
        (["--noise", "20e-6", "--joint-range", "0.1,0.2"], ["joint range needs"]),
    ],
)
def test_cli_plan_bad_input(tmp_path, capsys, extra, needles):
    out = tmp_path / "plan.npz"
    refused(capsys, ["plan", "--robot", "ur5", "--poses", "20", "--candidates", "300", "--workspace", "100",
                     "--out", str(out), *extra], *needles)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_plan_too_few_poses_and_bad_measured_file(tmp_path, capsys):
    refused(capsys, ["plan", "--robot", "ur5", "--poses", "5", "--candidates", "300", "--workspace", "100",
                     "--noise", "2e-5", "--out", str(tmp_path / "p.npz")], "plan at least")
    np.savez(tmp_path / "m.npz", q=np.zeros((3, 2)), joint_names=np.array(["shoulder_pan_joint", "nope"]))
    refused(capsys, ["plan", "--robot", "ur5", "--poses", "20", "--candidates", "300", "--workspace", "100",
                     "--noise", "2e-5", "--measured", str(tmp_path / "m.npz"), "--out", str(tmp_path / "p.npz")],
            "'nope'")


def test_benchmark_runs_small():
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "plan.py"), "--small"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rows = [line.split("|") for line in r.stdout.splitlines() if line.startswith("scara ")]
    assert len(rows) == 6  # everywhere and region, x random, D-optimal, workspace
    for row in rows:
        design, predicted, _, achieved, _, ratio, spread, fail = row[1].split()
        assert design in ("random", "D-optimal", "workspace") and float(predicted) > 0 and float(achieved) > 0
        assert int(fail) == 0 and int(row[2]) > 0  # every campaign identified; poses needed found
        assert 0 < float(spread) < 0.5
    assert "plan time" in r.stdout and "workspace / D-optimal" in r.stdout


def test_plan_measured_says_when_the_model_does_not_fit(tmp_path, capsys):
    """Round 3, item 9: `plan --measured` predicted micrometres for a campaign its model misses by
    hundreds (the Cramér-Rao prediction assumes the model fits): a warning says so; a campaign
    that fits at the stated noise gets none."""
    ur5 = calib.load_robot(robot="ur5")
    argv = ["plan", "--robot", "ur5", "--poses", "5", "--candidates", "300", "--workspace", "100", "--noise", "2e-5",
            "--out", str(tmp_path / "p.npz"), "--force", "--measured"]
    for transmission, warned in ((0.0, False), (2e-3, True)):
        meas = calib.simulate(ur5, 40, noise=2e-5, seed=3, transmission=transmission)
        calib.save_measurements(tmp_path / "m.npz", meas, force=True)
        assert main([*argv, str(tmp_path / "m.npz")]) == 0
        err = capsys.readouterr().err
        assert ("the model does not fit these data" in err and "is optimistic" in err) == warned, err


def test_plan_shows_its_progress(ur5, monkeypatch):
    """Round 3, item 15: `calib plan` printed nothing for 36 s (200 000 candidates); it draws the
    same progress as identify: bars on a terminal (the candidates' Jacobians, the greedy steps, the
    exchange passes), timed stage lines elsewhere."""
    import io

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    calib.plan_poses(ur5, 12, 2e-5, candidates=6000, workspace=100)
    drawn = term.getvalue()
    for label in ("the candidates' Jacobians [", "D-optimal poses [", "exchange passes"):
        assert label in drawn, drawn[-500:]
    assert "the candidates' Jacobians [##############################] 2/2" in drawn
