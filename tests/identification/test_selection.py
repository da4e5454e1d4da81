"""Model selection by cross-validation, the prior, robust losses, outliers and uncertainty.

Synthetic campaigns where the answer is known: many precise samples need the complete model
(the choice keeps it and matches the unregularised fit); few noisy samples of small errors do not
support it (the choice shrinks toward base+tool and beats the unregularised fit on held-out data).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, held_out_joints, identified_positions, true_positions

import calib
from calib.identification.selection.choice import select_model
from calib.simulation.campaigns import random_errors


def _held_out_rms(robot, meas, result, seed):
    qt = held_out_joints(robot, 60, seed)
    d = identified_positions(robot, result, qt) - true_positions(robot, meas, qt)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def test_many_precise_samples_keep_the_full_model(ur5):
    meas = calib.simulate(ur5, 100, noise=20e-6, seed=5)
    auto = calib.identify(ur5, meas, model="auto")
    full = calib.identify(ur5, meas)
    assert auto.model == "full" and auto.prior <= 1e-2  # a weak prior: its held-out RMS within 1 % of none
    assert auto.model_selection["candidates"][0]["model"] == "base-tool"
    a, f = _held_out_rms(ur5, meas, auto, 5), _held_out_rms(ur5, meas, full, 5)
    assert a <= 1.05 * f, (a, f)


def test_noise_free_auto_is_exact(scara):
    meas = calib.simulate(scara, errors="seed", grid=(6, 6, 1))
    res = calib.identify(scara, meas, model="auto")
    assert (res.model, res.prior) == ("full", 0.0) and res.rms_after < 1e-9


def test_few_noisy_samples_shrink_and_beat_the_unregularised_fit(ur5):
    """Small joint errors (0.1 mm / 0.1 mrad), 2 mm noise, 20 poses: the data do not support 29
    parameters. Mean over seeds of the noise-free held-out error against the true robot."""
    auto_rms, full_rms, chosen = [], [], []
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        x = random_errors(ur5, rng, translation=1e-4, rotation=1e-4)
        meas = calib.simulate(ur5, 20, errors=x, noise=2e-3, seed=seed)
        auto = calib.identify(ur5, meas, model="auto")
        full = calib.identify(ur5, meas)
        auto_rms.append(_held_out_rms(ur5, meas, auto, seed))
        full_rms.append(_held_out_rms(ur5, meas, full, seed))
        chosen.append((auto.model, auto.prior))
    assert all(m != "full" or p >= 1.0 for m, p in chosen), chosen  # base-tool, offsets or a strong prior
    assert np.mean(auto_rms) < 0.8 * np.mean(full_rms), (auto_rms, full_rms)


def test_model_columns(ur5):
    meas = calib.simulate(ur5, 30, seed=1)
    problem = calib.build_problem(ur5, meas)
    bt, off, full = (problem.model_columns(m) for m in ("base-tool", "offsets", "full"))
    # full: the complete set (29) less the gauge's two (motions of the shoulder that are motions of
    # the instrument)
    assert len(bt) == 9 and len(off) == 9 + 4 and len(full) == 27
    assert full.tolist() == problem.identifiable.tolist() and set(full) < set(problem.solved)
    assert set(bt) < set(off)
    # the offsets: rotation about the own axis of each joint but the first (the base's) and the last
    # (the tool's), exact aliases of the complete model
    names = problem.names(np.setdiff1d(off, bt))
    assert names == [f"{n}.r{'xyz'[int(np.argmax(np.abs(j.axis)))]}" for n, j in
                     zip(ur5.chain_names[1:-1], ur5.chain[1:-1], strict=True)]
    assert set(np.setdiff1d(off, bt)) <= set(problem.aliases)
    with pytest.raises(calib.DataError, match="model must be"):
        problem.model_columns("everything")


def test_strong_prior_tends_to_base_tool(ur5):
    meas = calib.simulate(ur5, 30, noise=1e-3, seed=2)
    problem = calib.build_problem(ur5, meas)
    bt = problem.solve(model="base-tool")
    strong = problem.solve(model="full", prior=1e8)
    assert abs(strong.rms_after - bt.rms_after) < 1e-3 * bt.rms_after
    weak = problem.solve(model="full", prior=1e-12)
    assert abs(weak.rms_after - problem.solve().rms_after) < 1e-6 * bt.rms_after
    joints = [p for p in bt.parameters if not p.name.startswith(("base.", "tool."))]
    assert all(not p.free and p.value == 0.0 and p.std is None for p in joints)


def test_outliers_flagged_and_dropped(ur5):
    meas = calib.simulate(ur5, 60, noise=1e-4, seed=3)
    p = meas.position.copy()
    p[[7, 31]] += np.array([0.004, -0.003, 0.002])  # ~ 40 sigma
    bad = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=p)
    res = calib.identify(ur5, bad)
    assert res.outliers == [7, 31] and res.dropped == []
    dropped = calib.identify(ur5, bad, drop_outliers=True)
    assert dropped.dropped == [7, 31]
    robust = calib.identify(ur5, bad, loss="soft_l1")
    clean = calib.identify(ur5, meas)
    e = {k: _held_out_rms(ur5, meas, r, 3) for k, r in
         [("linear", res), ("dropped", dropped), ("soft_l1", robust), ("clean", clean)]}
    assert e["dropped"] < 0.5 * e["linear"] and e["soft_l1"] < 0.7 * e["linear"], e
    assert e["dropped"] < 1.5 * e["clean"], e


@pytest.mark.parametrize("n, size, share, noise, span", [(25, 30e-3, 0.05, 5e-4, 0.6), (60, 4e-3, 0.05, 5e-4, 0.6),
                                                      (300, 5e-3, 0.05, 5e-4, 0.6), (60, 0.2, 0.25, 1e-4, None)])
def test_linearised_robust_fit_flags_what_the_nonlinear_one_flags(ur5, n, size, share, noise, span):
    """The outliers' robust fit is linearised at the complete fit (and again where that is not
    accurate): on narrow, mm-noise campaigns with planted outliers (4 to 30 mm per axis), and on a
    campaign a quarter of whose poses are 20 cm off (the complete fit is pulled far from the robust
    one: a single linearisation missed one), it flags the planted poses, the same ones as the
    nonlinear robust fit, and its parameters agree with that fit's to a fraction of its step."""
    from calib.identification import analysis
    from calib.identification.pipeline import complete_fit
    from calib.identification.solver import fit_linearised

    meas = calib.simulate(ur5, n, noise=noise, seed=n, joint_span=span)
    rng = np.random.default_rng(n)
    planted = np.sort(rng.choice(n, max(2, int(share * n)), replace=False))
    p = meas.position.copy()
    p[planted] += size * rng.choice([-1.0, 1.0], (len(planted), 3))
    problem = calib.build_problem(ur5, calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=p))
    rows = problem.all_rows
    cols, x_full, _, _ = complete_fit(problem, rows)
    sigma = analysis.robust_sigma(problem, x_full, rows)
    x_nl = problem.fit(cols, 0.0, rows, start=x_full, loss="soft_l1", f_scale=2 * sigma)
    x_li = fit_linearised(problem, x_full, cols, rows, "soft_l1", 2 * sigma, tol=0.01 * sigma)

    def flagged(x):
        return analysis.outliers(problem, x, rows, analysis.robust_sigma(problem, x, rows), 4.0)

    assert flagged(x_li) == flagged(x_nl) == planted.tolist()
    step = np.abs((x_nl - x_full) / problem.col_scale)[cols].max()
    assert np.abs((x_li - x_nl) / problem.col_scale)[cols].max() < 0.1 * step


def test_uncertainty_correlations_and_prediction_std(ur5):
    meas = calib.simulate(ur5, 100, noise=20e-6, seed=6)
    res = calib.identify(ur5, meas)
    # predicted position std at the measured poses: below the noise (100 poses), close to the
    # CRB scale sigma sqrt(p / m)
    n_par = res.n_identifiable
    expected = res.noise_estimate * np.sqrt(n_par / len(meas))
    assert 0.5 * expected < res.prediction_std_rms < 1.5 * expected
    for c in res.correlations:
        assert abs(c["rho"]) > 0.95 and c["a"] != c["b"]
    d = res.to_dict()
    assert "correlations" in d and "prediction_std_rms" in d


def test_select_model_refuses_one_fold(ur5):
    meas = calib.simulate(ur5, 30, seed=1)
    with pytest.raises(calib.DataError, match="2 folds"):
        select_model(calib.build_problem(ur5, meas), folds=1)


@pytest.mark.parametrize("loss", ["soft_l1", "huber"])
def test_robust_loss_with_prior_on_clean_data(ur5, loss):
    """Robust losses leave the prior rows quadratic; on clean data they change little."""
    meas = calib.simulate(ur5, 40, noise=1e-4, seed=8)
    lin = calib.identify(ur5, meas, prior=1.0)
    rob = calib.identify(ur5, meas, prior=1.0, loss=loss)
    assert rob.loss == loss and rob.prior == 1.0
    assert _held_out_rms(ur5, meas, rob, 8) < 1.3 * _held_out_rms(ur5, meas, lin, 8)


def test_outliers_are_dropped_before_the_model_is_chosen(ur5):
    """Three poses off by 5 mm among 80 precise ones: with drop_outliers the default flags and drops
    exactly them before the cross-validated choice, and predicts as well as the same data with the
    three removed by hand (the choice made with them in picked a prior fitted to the outliers)."""
    meas = calib.simulate(ur5, 80, noise=20e-6, seed=21)
    bad = [5, 40, 77]
    pos = meas.position.copy()
    pos[bad] += 5e-3 * np.array([1.0, -1.0, 0.5]) / np.linalg.norm([1.0, -1.0, 0.5])
    dirty = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=pos, extras=meas.extras)
    res = calib.identify(ur5, dirty, model="auto", drop_outliers=True)
    assert res.dropped == bad and res.outliers == bad
    keep = np.setdiff1d(np.arange(80), bad)
    clean = calib.identify(ur5, meas.subset(keep), model="auto")
    a, c = _held_out_rms(ur5, meas, res, 21), _held_out_rms(ur5, meas, clean, 21)
    assert a <= 1.05 * c, (a, c)


def _refit_scores(problem, candidates, folds=5, seed=0):
    """Reference cross-validation: every candidate refitted from scratch on every fold."""
    from calib.identification.pipeline import complete_fit
    from calib.identification.selection.folds import fold_indices

    cols_full = complete_fit(problem)[0]
    out = {}
    for model, prior in candidates:
        sq = []
        for test in fold_indices(len(problem.Q), folds, seed):
            train = np.setdiff1d(problem.all_rows, test)
            x_bt = problem.fit(problem.model_columns("base-tool"), 0.0, train)
            cols = cols_full if model == "full" else problem.model_columns(model)
            x = x_bt if model == "base-tool" else problem.fit(cols, prior, train, start=x_bt)
            sq.append(problem.errors(x, test)[0] ** 2)
        out[(model, prior)] = float(np.sqrt(np.mean(np.concatenate(sq))))
    return out


@pytest.mark.parametrize("case", ["ur5-precise", "ur10-camera"])
def test_linearised_cross_validation_matches_refitting(ur5, case):
    """The fold fits are Gauss-Newton steps from each candidate's full-data solution: their scores
    agree with refitting every candidate on every fold to 2 % (and pick the same candidate)."""
    if case == "ur5-precise":
        robot, meas = ur5, calib.simulate(ur5, 60, noise=20e-6, seed=3)
    else:

        data = ROOT / "data" / "ur10-camera"
        robot = calib.load_robot(data / "ur10_robot.urdf", tool="wrist_3_link")
        m = calib.load_measurements(data / "calibration.csv")
        meas = calib.Measurements(q=m.q, joint_names=m.joint_names, position=m.points)
    problem = calib.build_problem(robot, meas)
    cands = [("base-tool", 0.0), ("offsets", 0.0), ("full", 0.0), ("full", 0.01), ("full", 1.0), ("full", 100.0)]
    from calib.identification.pipeline import complete_fit
    from calib.identification.selection.crossval import cross_validate

    lin = {(c.model, c.prior): c.cv_position_rms
           for c in cross_validate(problem, cands, full_columns=complete_fit(problem)[0])}
    ref = _refit_scores(problem, cands)
    for c in cands:
        assert abs(lin[c] - ref[c]) <= 0.02 * ref[c], (c, lin[c], ref[c])
    assert min(lin, key=lin.get) == min(ref, key=ref.get)


def test_duplicated_poses_stay_in_one_fold():
    """Every group of identical ids lands in one part; without repeats the parts are the plain ones."""
    from calib.identification.selection.folds import fold_indices

    groups = np.array([0, 1, 1, 2, 3, 3, 3, 4, 5, 6, 7, 7])
    parts = fold_indices(len(groups), 3, seed=2, groups=groups)
    assert sorted(np.concatenate(parts).tolist()) == list(range(len(groups)))
    for g in np.unique(groups):
        assert sum(np.isin(np.flatnonzero(groups == g), p).any() for p in parts) == 1
    plain = fold_indices(10, 3, seed=2)
    same = fold_indices(10, 3, seed=2, groups=np.arange(10))
    assert [p.tolist() for p in plain] == [p.tolist() for p in same]


def test_dropped_gross_outlier_does_not_fail_the_sanity_check(ur5):
    """One pose 0.3 m off among 60 precise ones: flagged, dropped, and the result (its RMS over
    the poses fitted) is accepted; the dropped pose keeps its residual in ``residuals``."""
    from calib.identification.checked import identify_checked

    meas = calib.simulate(ur5, 60, noise=20e-6, seed=2)
    pos = meas.position.copy()
    pos[5] += 0.3
    result = identify_checked(ur5, calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=pos),
                              model="full", drop_outliers=True)
    assert result.dropped == [5] and result.rms_after < 1e-4 and result.residuals[5] > 0.2


def test_generalised_cross_validation_is_leave_one_out_at_the_mean_leverage(ur5):
    """The default's score (generalised cross-validation) against an independent leave-one-out: every
    pose left out in turn (folds = the poses, each fold's fit refitted from the complete fit: exact for
    the linearised problem). On a random campaign the two agree within 10 % for every candidate, and
    both put the same candidates first."""
    meas = calib.simulate(ur5, 40, noise=2e-4, seed=8)
    problem = calib.build_problem(ur5, meas)
    gcv = select_model(problem)
    loo = select_model(problem, folds=len(meas))
    assert (gcv.scoring, loo.scoring, loo.folds) == ("gcv", "kfold", 40)
    a = {(c.model, c.prior): c.cv_position_rms for c in gcv.candidates}
    b = {(c.model, c.prior): c.cv_position_rms for c in loo.candidates}
    for key in a:
        assert a[key] == pytest.approx(b[key], rel=0.1), key
    assert sorted(a, key=a.get)[:3] == sorted(b, key=b.get)[:3]


def _days(robot, seed: int, narrow: int | None = None):
    """Three sessions and a fourth, new day of a UR10 whose elbow zero offset changes by 1 mrad (std)
    from day to day, each day its own instrument frame, 40 poses each, 50 um noise; with ``narrow``,
    that session's joints within 0.2 rad of their mean."""
    from calib.model.evaluator import KinematicEvaluator
    from calib.model.sampling import sample_joints
    from calib.simulation.campaigns import random_instrument

    rng = np.random.default_rng(seed)
    lay = calib.ParameterLayout.for_robot(robot)
    x = random_errors(robot, rng)
    x[lay.tool_slice()] = [0.02, -0.03, 0.1]
    ev = KinematicEvaluator(robot)
    days = []
    for s in range(4):
        xs = x.copy()
        xs[lay.joint_slice(2).start + 4] += 1e-3 * rng.standard_normal()  # the elbow's own axis: y
        qv = sample_joints(robot, 40, rng)
        if narrow == s:
            qv = qv.mean(axis=0) + 0.2 * (qv - qv.mean(axis=0)) / np.pi
        ev.set_parameters(xs, random_instrument(rng))
        p = ev.positions(robot.configurations(robot.chain_names, qv))
        days.append((qv, p + 5e-5 * rng.standard_normal((40, 3))))
    train = calib.Measurements(q=np.vstack([q for q, _ in days[:3]]), joint_names=robot.chain_names,
                               position=np.vstack([p for _, p in days[:3]]), session=np.repeat(["a", "b", "c"], 40))
    return train, calib.Measurements(q=days[3][0], joint_names=robot.chain_names, position=days[3][1])


@pytest.mark.parametrize("narrow", [None, 1])
def test_sessions_are_left_out_and_their_change_is_in_the_promise(narrow):
    """Data of three sessions of a robot whose elbow offset changes from day to day (one session narrow):
    the choice leaves each session out; on a fourth day the calibration predicts within 20 % of the best
    candidate there (an oracle: every candidate scored on the new day itself), and calib verify holds
    there, the model error measured across sessions (at least half the day-to-day change's effect,
    about 0.4 mm at the point) in what the calibration promised."""
    ur10 = calib.load_robot(robot="ur10", tool="tool0")
    train, new = _days(ur10, 2, narrow)
    problem = calib.build_problem(ur10, train, model="auto", terms="none")
    result = problem.solve()
    assert result.model_selection["scoring"] == "sessions"
    assert "leaving each of the 3 sessions out" in result.model_selection["scored_by"]

    def on_new_day(res):
        return calib.verify(calib.Calibration.of(ur10, res), new)

    oracle = min(on_new_day(problem.solve(model=m, prior=p)).rms
                 for m, p in [("base-tool", 0), ("offsets", 0)] + [("full", p) for p in (0, 1e-2, 1e-1, 1, 10, 100)])
    v = on_new_day(result)
    assert v.rms <= 1.2 * oracle, (v.rms, oracle)
    assert v.verdict == "holds" and v.expected.model_error > 2e-4
