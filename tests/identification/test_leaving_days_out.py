"""The model choice on data of several days in one instrument frame (``Measurements.day``): each day left out in
turn, the whole model fitted on the other days (calib.identification.selection.folds), judged against what a new
day shows; sessions take precedence; a day that holds nearly every pose leaves the others too few to fit on."""

from __future__ import annotations

import numpy as np
import pytest

import calib
from calib.identification.selection.choice import PRIORS
from calib.identification.selection.folds import DAYS, GCV, KFOLD, SESSIONS, Folds
from calib.model.evaluator import KinematicEvaluator
from calib.model.sampling import sample_joints
from calib.simulation.campaigns import random_errors, random_instrument

#: the candidates of the default's choice (terms aside), each solved for the oracle
CANDIDATES = [("base-tool", 0.0), ("offsets", 0.0)] + [("full", p) for p in PRIORS]


@pytest.fixture(scope="module")
def ur10():
    return calib.load_robot(robot="ur10", tool="tool0")


def _days(robot, seed: int, sizes=(40, 40, 40), new: int = 60, change: float = 1e-3, noise: float = 5e-5):
    """Days of a UR10 seen from one instrument frame whose elbow zero offset changes by ``change`` [rad] (std)
    from day to day, ``noise`` [m] per axis, ``sizes`` poses a day, and a new day of ``new`` poses."""
    rng = np.random.default_rng(seed)
    lay = calib.ParameterLayout.for_robot(robot)
    x = random_errors(robot, rng)
    x[lay.tool_slice()] = [0.02, -0.03, 0.1]
    ev = KinematicEvaluator(robot)
    instrument = random_instrument(rng)  # one frame: the tracker was not moved
    days = []
    for n in (*sizes, new):
        xs = x.copy()
        xs[lay.joint_slice(2).start + 4] += change * rng.standard_normal()  # the elbow's own axis: y
        qv = sample_joints(robot, n, rng)
        ev.set_parameters(xs, instrument)
        p = ev.positions(robot.configurations(robot.chain_names, qv))
        days.append((qv, p + noise * rng.standard_normal((n, 3))))
    label = np.concatenate([np.full(n, f"2024-03-{11 + k}") for k, n in enumerate(sizes)])
    train = calib.Measurements(q=np.vstack([q for q, _ in days[:-1]]), joint_names=robot.chain_names,
                               position=np.vstack([p for _, p in days[:-1]]), day=label)
    return train, calib.Measurements(q=days[-1][0], joint_names=robot.chain_names, position=days[-1][1])


def _without_days(meas):
    return calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position)


def _on(robot, result, new) -> float:
    """The 3-D RMS error [m] of a calibration on the new day, in the one instrument frame (nothing refitted)."""
    p, _ = calib.Calibration.of(robot, result).measure(new.joint_names, new.q)
    return float(np.sqrt(np.mean(np.sum((p[:, 0] - new.points) ** 2, axis=1))))


def _scored(result) -> float:
    """The held-out RMS [m] the choice measured for the candidate it chose."""
    sel = result.model_selection
    return next(c["cv_position_rms"] for c in sel["candidates"] if (c["model"], c["prior"]) == (sel["model"],
                                                                                                   sel["prior"]))


def test_the_folds_are_the_days(ur5):
    """Interleaved day labels: one fold per day (sorted: dates by date), its poses exactly; of a subset of the
    poses, positions into it; sessions take precedence (said); ``folds=K`` is K-fold."""
    meas = calib.simulate(ur5, 90, noise=1e-4, seed=3)
    day = np.random.default_rng(1).choice(["2024-03-12", "2024-03-11", "2024-03-13"], 90)
    m = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position, day=day)
    problem = calib.build_problem(ur5, m)
    fd = Folds(problem, problem.all_rows, None, 0)
    assert fd.kind == DAYS and fd.names == ["2024-03-11", "2024-03-12", "2024-03-13"] and fd.own == []
    assert [p.tolist() for p in fd.parts] == [np.flatnonzero(day == d).tolist() for d in fd.names]
    assert fd.describe().startswith("leaving each of the 3 days out (the whole model, its instrument frame included")
    rows = np.flatnonzero(day != "2024-03-12")
    sub = Folds(problem, rows, None, 0)
    assert sub.names == ["2024-03-11", "2024-03-13"]
    assert [rows[p].tolist() for p in sub.parts] == [np.flatnonzero(day == d).tolist() for d in sub.names]
    assert Folds(problem, problem.all_rows, 5, 0).kind == KFOLD
    two = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position, day=day,
                             session=np.repeat(["a", "b"], [40, 50]))
    fs = Folds(calib.build_problem(ur5, two), np.arange(90), None, 0)
    assert fs.kind == SESSIONS and len(fs.parts) == 2 and "sessions take precedence" in fs.describe()


def test_leaving_days_out_measures_a_new_day(ur10):
    """Three days of 40 poses in one instrument frame, the elbow's zero offset changing by 1 mrad (std) a day
    (about 1 mm at the point), 50 um noise; a new day of 60 poses; 10 seeds, pooled.

    The choice leaves each day out. Independent answers: (1) on the new day the model it chose is within 10 % of
    the oracle (per seed, the best of every candidate solved on the three days, scored on the new day itself);
    (2) what it measured predicts the new day's error: a model fitted on k - 1 days misses another day by
    (1 + 1/(k - 1)) times the day-to-day variance, one fitted on all k days misses a new day by (1 + 1/k), so the
    score is sqrt(9/8) = 1.06 times the new-day RMS for k = 3 (here within 30 %), where generalised
    cross-validation of the same poses without their days sees only the spread about the days' mean, (k - 1)/k,
    inflated by its mean leverage 1/(1 - h)^2 (h = 27/360): about 0.76 times (here below 0.85)."""
    chosen, oracle, scored, gcv, new_day = [], [], [], [], []
    for seed in range(10):
        train, new = _days(ur10, seed)
        problem = calib.build_problem(ur10, train, model="auto", terms="none")
        result = problem.solve()
        assert result.model_selection["scoring"] == DAYS
        assert "leaving each of the 3 days out" in result.model_selection["scored_by"]
        chosen.append(_on(ur10, result, new))
        oracle.append(min(_on(ur10, problem.solve(model=m, prior=p), new) for m, p in CANDIDATES))
        scored.append(_scored(result))
        g = calib.identify(ur10, _without_days(train), model="auto", terms="none")
        assert g.model_selection["scoring"] == GCV
        gcv.append(_scored(g))
        new_day.append(_on(ur10, g, new))
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    assert rms(chosen) <= 1.1 * rms(oracle), (rms(chosen), rms(oracle))
    assert 0.85 <= rms(scored) / rms(chosen) <= 1.3, (rms(scored), rms(chosen))
    assert rms(gcv) / rms(new_day) < 0.85, (rms(gcv), rms(new_day))


def test_a_day_of_a_few_poses(ur10):
    """A day of 3 poses beside two of 40 is left out as any other (3 poses of 83 in the pooled score): the model
    chosen predicts the new day within 5 % of the choice on the two large days alone. A day of 60 poses beside
    one of 4 would leave 12 measured values to fit the complete model's parameters on: the days are not left
    out, the choice is generalised cross-validation's, said, and the calibration is the one without days, bit
    for bit."""
    train, new = _days(ur10, 4, sizes=(40, 40, 3))
    result = calib.identify(ur10, train, model="auto", terms="none")
    assert result.model_selection["scoring"] == DAYS and result.model_selection["folds"] == 3
    big = calib.identify(ur10, train.subset(np.arange(80)), model="auto", terms="none")
    assert big.model_selection["folds"] == 2
    assert _on(ur10, result, new) <= 1.05 * _on(ur10, big, new), (_on(ur10, result, new), _on(ur10, big, new))
    train, _ = _days(ur10, 5, sizes=(60, 4))
    lopsided = calib.identify(ur10, train, model="auto", terms="none")
    sel = lopsided.model_selection
    assert sel["scoring"] == GCV and "without day 2024-03-11 (60 of 64 poses) the other days hold 12 measured " \
                                      "values, fewer than 2 per parameter" in sel["scored_by"]
    plain = calib.identify(ur10, _without_days(train), model="auto", terms="none")
    assert (lopsided.model, lopsided.prior, lopsided.rms_after) == (plain.model, plain.prior, plain.rms_after)
    assert [p.value for p in lopsided.parameters] == [p.value for p in plain.parameters]
