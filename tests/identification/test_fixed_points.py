"""Fixed-point (ball-in-socket) data: simulated campaigns with a known truth, the gauge of the rigid
motion and of the scale, the npz contract, bad input, the socket files as they come."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, without_progress

import calib
from calib.cli.entry import main
from calib.data.measurements import Measurements
from calib.data.npz import load_measurements, save_measurements
from calib.data.sockets import load_sockets
from calib.exceptions import DataError
from calib.identification.selection.folds import fold_indices
from calib.simulation.campaigns import random_errors, simulate_fixed_points

DATA = ROOT / "data" / "panda-ball-socket"
NOISE = 1e-4  # the ball's play in the socket, per axis [m]


@pytest.fixture(scope="module")
def panda():
    return calib.load_robot(str(DATA / "panda.urdf"), tool="ball_link")


@pytest.fixture(scope="module")
def campaign(panda):
    """Truth, a training campaign (5 fixed points x 30) and a held-out one (4 new points x 20)."""
    rng = np.random.default_rng(7)
    x_true = random_errors(panda, rng, 5e-4, 5e-4, tool_offset=0.0)
    x_true[calib.model.layout.ParameterLayout.for_robot(panda).tool_slice()] = [0.002, -0.001, 0.003]  # the ball is off
    train, pts = simulate_fixed_points(panda, x_true, 5, 30, rng, noise=NOISE)
    test, pts_test = simulate_fixed_points(panda, x_true, 4, 20, rng, noise=NOISE)
    return x_true, train, pts, test, pts_test


def with_distances(meas: Measurements, pts: np.ndarray, pairs) -> Measurements:
    d = [[a, b, float(np.linalg.norm(pts[a] - pts[b]))] for a, b in pairs]
    return Measurements(q=meas.q, joint_names=meas.joint_names, point_id=meas.point_id, distances=np.array(d))


def predicted_points(robot, result, meas):
    ev = calib.calibration.identified_evaluator(robot, result)
    return ev.base_positions(robot.configurations(meas.joint_names, meas.q))


def held_out(robot, result, test, pts_test):
    """Spread of held-out configurations around their mean point [m RMS], and the largest error of
    the distances between their points [m]."""
    p = predicted_points(robot, result, test)
    c = np.array([p[test.point_id == i].mean(axis=0) for i in range(len(pts_test))])
    spread = np.sqrt(np.mean(np.sum((p - c[test.point_id]) ** 2, axis=1)))
    dd = lambda v: np.linalg.norm(v[:, None] - v[None], axis=2)  # noqa: E731
    return spread, float(np.abs(dd(c) - dd(pts_test)).max())


def test_jacobian_matches_finite_differences(panda, campaign):
    _, train, pts, _, _ = campaign
    problem = calib.build_problem(panda, with_distances(train, pts, [(0, 1), (2, 3)]))
    rng = np.random.default_rng(0)
    x = problem.x0.copy()
    x[problem.solved] += 1e-3 * rng.standard_normal(len(problem.solved))
    J = problem.full_jacobian(x)
    h = 1e-6
    for i in problem.solved:
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        rp, rm = problem.evaluate(xp, problem.all_rows, False)[0], problem.evaluate(xm, problem.all_rows, False)[0]
        fd = (rp - rm) / (2 * h)
        assert np.abs(fd - J[:, i]).max() < 1e-7, problem.layout.names[i]
    assert J.shape[0] == 3 * len(train) + 2  # 3 rows per pose, one per known distance


def test_gauge_holds_joint1_and_the_rotation_about_it(panda, campaign):
    _, train, pts, _, _ = campaign
    problem = calib.build_problem(panda, with_distances(train, pts, [(0, 1)]))
    held = set(problem.names(problem.unresolved)) | set(problem.names(problem.aliases))
    assert {f"panda_joint1.{c}" for c in ("tx", "ty", "tz", "rx", "ry", "rz")} <= held
    assert {"panda_joint2.ty", "panda_joint2.ry"} <= held  # joint 1's axial translation and rotation
    assert problem.names(problem.identifiable)[:3] == ["point0.x", "point0.y", "point0.z"]
    assert problem.scale_gauge is None


def test_with_a_known_distance_recovers_the_robot(panda, campaign):
    x_true, train, pts, test, pts_test = campaign
    result = calib.identify(panda, with_distances(train, pts, [(0, 1), (2, 3), (1, 4)]))
    assert result.solver_success and result.measurement == "fixed-point"
    assert result.instrument_identified is False and np.allclose(result.instrument_T_base, np.eye(4))
    assert result.rms_after < 2 * np.sqrt(3) * NOISE < result.rms_before
    spread, dist_err = held_out(panda, result, test, pts_test)
    assert spread < 1.5 * np.sqrt(3) * NOISE
    assert dist_err < 3e-4  # noise level: 20 configurations of 0.1 mm per point
    # the nominal model misses the same distances by millimetres
    ev = calib.model.evaluator.KinematicEvaluator(panda)
    p0 = ev.base_positions(panda.configurations(test.joint_names, test.q))
    c0 = np.array([p0[test.point_id == i].mean(axis=0) for i in range(len(pts_test))])
    dd = lambda v: np.linalg.norm(v[:, None] - v[None], axis=2)  # noqa: E731
    assert np.abs(dd(c0) - dd(pts_test)).max() > 5 * dist_err
    # result.json: the fixed points with their std, the distances before and after
    assert [p["id"] for p in result.fixed_points] == [0, 1, 2, 3, 4]
    assert all(len(p["std"]) == 3 and max(p["std"]) > 0 for p in result.fixed_points)
    d01 = result.fixed_point_distances[0]
    assert abs(d01["after"] - d01["known"]) < 1e-4
    assert not any("scale" in u for u in result.identifiability["undetermined"])
    assert any("base placement" in u for u in result.identifiability["undetermined"])


def test_without_a_distance_the_scale_is_undetermined_and_held(panda, campaign):
    _, train, pts, test, pts_test = campaign
    problem = calib.build_problem(panda, train)
    assert problem.scale_gauge is not None
    result = problem.solve()
    assert result.solver_success
    assert result.rms_after < 2 * np.sqrt(3) * NOISE
    undetermined = result.identifiability["undetermined"]
    assert any(u.startswith("scale: undetermined without a known distance") for u in undetermined)
    assert "scale: undetermined" in calib.summary(result)
    a, b, d0 = problem.scale_gauge
    c = {p["id"]: np.array(p["xyz"]) for p in result.fixed_points}
    assert abs(np.linalg.norm(c[a] - c[b]) - d0) < 1e-6  # held by the convention
    spread, _ = held_out(panda, result, test, pts_test)
    assert spread < 1.5 * np.sqrt(3) * NOISE  # the shape is recovered, the size is the URDF's


def test_result_and_calibration_round_trip(panda, campaign, tmp_path):
    _, train, pts, _, _ = campaign
    result = calib.identify(panda, with_distances(train, pts, [(0, 1)]))
    calib.save_calibration(tmp_path / "out", panda, result)
    cal = calib.load_calibration(tmp_path / "out")
    assert cal.result.fixed_points == result.fixed_points
    assert cal.result.instrument_identified is False
    p = cal.positions(train.joint_names, train.q)
    c = np.array([f["xyz"] for f in result.fixed_points])
    assert np.sqrt(np.mean(np.sum((p - c[train.point_id]) ** 2, axis=1))) < 2 * np.sqrt(3) * NOISE


def test_npz_round_trip(campaign, tmp_path):
    _, train, pts, _, _ = campaign
    meas = with_distances(train, pts, [(0, 1), (3, 4)])
    save_measurements(tmp_path / "fp.npz", meas)
    back = load_measurements(tmp_path / "fp.npz")
    assert back.kind == "fixed-point" and back.position is None
    assert np.array_equal(back.point_id, meas.point_id) and np.array_equal(back.distances, meas.distances)
    assert np.array_equal(back.q, meas.q)


def test_bad_input_is_refused_in_one_line(campaign, tmp_path, capsys):
    _, train, _, _, _ = campaign
    ids = train.point_id.copy()
    ids[0] = 99
    with pytest.raises(DataError, match="point_id 99 has 1 configuration"):
        Measurements(q=train.q, joint_names=train.joint_names, point_id=ids)
    with pytest.raises(DataError, match="point id 7 is not a point_id"):
        Measurements(q=train.q, joint_names=train.joint_names, point_id=train.point_id,
                     distances=np.array([[0, 7, 0.05]]))
    with pytest.raises(DataError, match="distance > 0"):
        Measurements(q=train.q, joint_names=train.joint_names, point_id=train.point_id,
                     distances=np.array([[0, 1, -0.05]]))
    with pytest.raises(DataError, match="different kinds"):
        Measurements(q=train.q, joint_names=train.joint_names, point_id=train.point_id,
                     position=np.zeros((len(train), 3)))
    np.savez(tmp_path / "bad.npz", q=train.q, joint_names=np.array(train.joint_names), point_id=ids)
    code = main(["identify", "--urdf", str(DATA / "panda.urdf"), "--tool", "ball_link", "--data",
                 str(tmp_path / "bad.npz"), "--out", str(tmp_path / "out")])
    err = without_progress(capsys.readouterr().err)
    assert code == 2 and len(err) == 1 and "point_id 99 has 1 configuration" in err[0]


def test_folds_keep_every_fixed_point_in_training():
    ids = np.repeat(np.arange(6), [2, 3, 5, 30, 30, 31])
    for seed in range(5):
        parts = fold_indices(len(ids), 5, seed, strata=ids)
        assert sorted(np.concatenate(parts).tolist()) == list(range(len(ids)))
        for test in parts:
            train = np.setdiff1d(np.arange(len(ids)), test)
            assert set(ids[train].tolist()) == set(range(6))


def test_socket_files_as_they_come(panda, tmp_path):
    meas = load_sockets(DATA, panda.chain_names, distance=0.05)
    assert len(meas) == 559 and len(np.unique(meas.point_id)) == 18 and len(meas.distances) == 9
    assert np.all(meas.distances[:, 2] == 0.05) and np.all(meas.distances[:, 1] == meas.distances[:, 0] + 1)
    code = main(["sockets", "--urdf", str(DATA / "panda.urdf"), "--tool", "ball_link", str(DATA / "high"),
                 "--distance", "0.05", "--out", str(tmp_path / "high.npz")])
    assert code == 0
    high = load_measurements(tmp_path / "high.npz")
    assert high.kind == "fixed-point" and high.distances.tolist() == [[0.0, 1.0, 0.05]]
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "hole_0.csv").write_text("0.1,0.2\n0.3,0.4\n")
    with pytest.raises(DataError, match="line 1 has 2 values, expected 7"):
        load_sockets(tmp_path / "p", panda.chain_names)


def test_ball_socket_benchmark_runs_small(capsys):
    from conftest import benchmark

    assert benchmark("ball_socket").main(["--small"]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: [float(v) for v in line.split()[1:4]] for line in out.splitlines()
            if line.split() and line.split()[0] in ("nominal", "base-tool", "full")}
    assert rows["full"][0] < rows["nominal"][0] / 3  # held-out spread around the socket centres


def test_the_gauge_does_not_follow_the_solver_path(panda, campaign):
    """Moving the joint values by 1e-12 rad moves the exported model by the solver's tolerance only (no flat
    direction is left to the solver: the rigid motion and the scale are held by the convention)."""
    _, train, pts, _, _ = campaign
    for pairs in ([(0, 1)], []):
        meas = with_distances(train, pts, pairs) if pairs else train
        moved = Measurements(q=meas.q + 1e-12, joint_names=meas.joint_names, point_id=meas.point_id,
                             distances=meas.distances)
        a, b = calib.identify(panda, meas), calib.identify(panda, moved)
        # a drift along a flat direction would move parameters by millimetres; a strongly correlated
        # pair (joint 7's ty ~ rx, rho 0.999) moves by the solver's stopping tolerance only
        assert np.abs(a.values - b.values).max() < 1e-6
        assert np.abs(predicted_points(panda, a, meas) - predicted_points(panda, b, meas)).max() < 1e-9
        assert "panda_joint1.rx" not in a.identifiability["weakly_determined"]


def test_fixed_point_csv_with_a_point_column_equals_the_npz(tmp_path):
    """The CSV form of fixed-point data (joint columns and a `point` column) reads as the npz does,
    in a `;`/decimal-comma dialect too."""
    robot = calib.load_robot(robot="panda")
    rng = np.random.default_rng(2)
    meas, _ = simulate_fixed_points(robot, random_errors(robot, rng), 3, 6, rng, noise=1e-4)
    for sep, dec in ((",", "."), (";", ",")):
        path = tmp_path / f"fp{sep == ';'}.csv"
        rows = [sep.join([*meas.joint_names, "point"])]
        rows += [sep.join([repr(float(v)).replace(".", dec) for v in q] + [str(int(i))])
                 for q, i in zip(meas.q, meas.point_id, strict=True)]
        path.write_text("\n".join(rows) + "\n")
        back = calib.load_measurements(path, robot=robot)
        assert back.point_id.tolist() == meas.point_id.tolist()
        np.testing.assert_array_equal(back.q, meas.q)


def test_report_on_fixed_point_data(panda, campaign, tmp_path):
    """calib report on a fixed-point calibration: after, each configuration's distance from its
    identified fixed point (the identification's own residual); before, the nominal model's spread
    around its own centre, larger; the HTML and plots are written."""
    from calib.report.data import compute
    from calib.report.page import write_report

    _, train, pts, _, _ = campaign
    meas = with_distances(train, pts, [(0, 1)])
    result = calib.identify(panda, meas)
    calib.save_calibration(tmp_path / "cal", panda, result)
    save_measurements(tmp_path / "m.npz", meas)
    d = compute(tmp_path / "cal", tmp_path / "m.npz")
    after = np.linalg.norm(d.error_after, axis=1)
    np.testing.assert_allclose(after, result.residuals, rtol=1e-6, atol=1e-9)
    assert np.sqrt(np.mean(np.sum(d.error_before**2, axis=1))) > 5 * np.sqrt(np.mean(after**2))
    write_report(tmp_path / "rep", tmp_path / "cal", tmp_path / "m.npz")
    assert (tmp_path / "rep" / "report.html").is_file()


def test_offsets_model_keeps_joint_1_at_the_urdf(panda, campaign):
    """For fixed-point data joint 1's rotation about its axis turns the robot and the points together
    (the base-placement gauge): the offsets model does not free it."""
    _, train, pts, _, _ = campaign
    meas = with_distances(train, pts, [(0, 1)])
    problem = calib.build_problem(panda, meas)
    names = problem.names(problem.model_columns("offsets"))
    assert not any(n.startswith(panda.chain_names[0]) for n in names), names
    result = problem.solve(model="offsets")
    assert all(p.value == p.initial for p in result.parameters if p.name.startswith(panda.chain_names[0]))


def test_dropping_outliers_never_empties_a_fixed_point(panda):
    """Two configurations per point, one of them off by 20 mm: if dropping the flagged ones would
    leave a point with fewer than 2 configurations, that is refused with the point named."""
    rng = np.random.default_rng(3)
    meas, _ = simulate_fixed_points(panda, random_errors(panda, rng, 5e-4, 5e-4, tool_offset=0.0), 12, 2, rng,
                                    noise=NOISE)
    q = meas.q.copy()
    q[0, 0] += 0.02  # a configuration logged wrong
    bad = Measurements(q=q, joint_names=meas.joint_names, point_id=meas.point_id)
    try:
        result = calib.identify(panda, bad, drop_outliers=True)
    except DataError as e:
        assert "fixed point" in str(e), e
    else:
        assert not result.dropped, result.dropped


@pytest.mark.parametrize("known_distance", [False, True])
def test_chunked_r_counts_the_distance_rows_once_and_is_not_stale(panda, campaign, monkeypatch, known_distance):
    """The block-wise R behind every rank test has the Gram matrix of the whole tangent Jacobian:
    the known-distance (or scale-gauge) rows once, however many chunks the poses take, and the
    scale-gauge row included although the gauge's own rank tests ran before it was set."""
    import calib.identification.gauge as problem_module

    _, train, pts, _, _ = campaign
    meas = with_distances(train, pts, [(0, 3)]) if known_distance else train
    monkeypatch.setattr(problem_module, "CHUNK", 40)  # 150 configurations: 4 chunks
    problem = calib.build_problem(panda, meas)
    assert len(problem.distance_pairs) == 1
    x = problem.x0 + 1e-3 * np.random.default_rng(3).standard_normal(problem.layout.size)
    xp = problem.x0.copy()  # the perturbed geometry of the gauge's rank tests (cached before the scale row)
    xp[problem.solved] += problem_module.PERTURBATION * np.random.default_rng(problem.seed).standard_normal(
        len(problem.solved))
    for at in (x, xp):
        J = problem.tangent_jacobian(at) * problem.col_scale
        R = problem.tangent_r(at)
        G, G_R = J.T @ J, R.T @ R
        assert np.abs(G_R - G).max() <= 1e-9 * np.abs(G).max()
