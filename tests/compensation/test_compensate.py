"""Compensation: IK on the calibrated model, checked against simulated robots with a known truth."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT

import calib
from calib.cli.entry import main
from calib.compensation.correction import compensate, nominal_targets
from calib.compensation.ik import MAX_ITERATIONS, PointIK
from calib.model.evaluator import KinematicEvaluator
from calib.model.sampling import sample_joints

SCARA = ROOT / "robots" / "scara.urdf"


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


class Setup:
    """A nominal robot, its calibration from a simulated campaign, and the true robot."""

    def __init__(self, robot, meas, out: Path, **options) -> None:
        self.robot = robot
        calib.save_calibration(out, robot, calib.identify(robot, meas, **options))
        self.cal = calib.load_calibration(out)
        self.truth = KinematicEvaluator(robot)
        self.truth.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
        self.names = robot.chain_names
        self.nominal_ik = PointIK.for_nominal(self.cal, robot)

    def true_positions(self, q: np.ndarray) -> np.ndarray:
        return self.truth.positions(self.robot.configurations(self.names, q))

    def nominal_ik_commands(self, targets: np.ndarray, seeds: np.ndarray) -> np.ndarray:
        sols = [self.nominal_ik.solve(p, s) for p, s in zip(targets, seeds, strict=True)]
        return np.array([s[0] for s in sols])


@pytest.fixture(scope="module")
def ur5(tmp_path_factory):
    robot = calib.load_robot(robot="ur5")
    meas = calib.simulate(robot, 100, errors="random", noise=20e-6, seed=3)
    return Setup(robot, meas, tmp_path_factory.mktemp("ur5") / "cal")


@pytest.fixture(scope="module")
def scara(tmp_path_factory):
    robot = calib.load_robot(SCARA)
    meas = calib.simulate(robot, errors="seed", grid=(6, 6, 1))
    return Setup(robot, meas, tmp_path_factory.mktemp("scara") / "cal")


def _scara_joints(rng, n, sign=None):
    """SCARA joints within 90 % of the limits, quill at the campaign's mid height, |joint2| > 0.3."""
    q = np.column_stack([rng.uniform(-1.4, 1.4, n), rng.uniform(0.3, 2.1, n), np.full(n, -0.1)])
    q[:, 1] *= rng.choice([-1, 1], n) if sign is None else sign
    return q


def _within_limits(ik: PointIK, q: np.ndarray) -> bool:
    return bool(np.all(q >= ik.lower - 1e-12) and np.all(q <= ik.upper + 1e-12))


# -- the IK problem ------------------------------------------------------------------------------
def test_jacobian_matches_finite_differences(ur5):
    ik = PointIK.for_calibration(ur5.cal)
    rng = np.random.default_rng(0)
    h = 1e-6
    for q in sample_joints(ur5.robot, 5, rng):
        J = ik.jacobian(q)
        target = np.zeros(3)
        fd = np.column_stack([
            (ik.error(q + h * np.eye(6)[k], target) - ik.error(q - h * np.eye(6)[k], target)) / (2 * h)
            for k in range(6)
        ])
        assert np.abs(J - fd).max() < 1e-8


def test_error_is_the_calibration_prediction(ur5):
    ik = PointIK.for_calibration(ur5.cal)
    q = sample_joints(ur5.robot, 4, np.random.default_rng(1))
    p = ur5.cal.positions(ur5.names, q)
    assert max(np.linalg.norm(ik.error(qi, pi)) for qi, pi in zip(q, p, strict=True)) < 1e-14


# -- simulated truth ---------------------------------------------------------------------------
def test_ur5_true_robot_reaches_targets_within_identification_error(ur5):
    rng = np.random.default_rng(7)
    held_q = sample_joints(ur5.robot, 200, rng)
    held = np.linalg.norm(ur5.cal.positions(ur5.names, held_q) - ur5.true_positions(held_q), axis=1)
    q_true = sample_joints(ur5.robot, 100, rng)
    targets = ur5.true_positions(q_true)  # reachable by the real robot
    q_nominal = ur5.nominal_ik_commands(targets, q_true)

    res = compensate(ur5.cal, targets, q_seed=q_nominal, joint_names=ur5.names)
    assert res.all_converged
    assert res.residual.max() <= 1e-10
    miss = np.linalg.norm(ur5.true_positions(res.q) - targets, axis=1)
    assert _rms(miss) <= 1.2 * _rms(held) + 1e-6
    assert miss.max() <= 1.2 * held.max() + 1e-6

    # without compensation: the nominal commands miss by the raw (joint-error) error
    miss_nominal = np.linalg.norm(ur5.true_positions(q_nominal) - targets, axis=1)
    nominal_at_q_true = np.array([ur5.nominal_ik.position(ur5.nominal_ik.configuration(q)) for q in q_true])
    raw = np.linalg.norm(ur5.true_positions(q_true) - nominal_at_q_true, axis=1)
    assert _rms(miss_nominal) > 1e-3
    assert 0.5 < _rms(miss_nominal) / _rms(raw) < 2.0
    assert _rms(miss_nominal) > 50 * _rms(miss)


def test_scara_seed_errors_compensated_exactly(scara):
    q_true = _scara_joints(np.random.default_rng(2), 60)
    targets = scara.true_positions(q_true)
    q_nominal = scara.nominal_ik_commands(targets, q_true)
    before = np.linalg.norm(scara.true_positions(q_nominal) - targets, axis=1)
    assert 3e-3 < _rms(before) < 5e-2

    res = compensate(scara.cal, targets, q_seed=q_nominal, joint_names=scara.names)
    assert res.all_converged
    after = np.linalg.norm(scara.true_positions(res.q) - targets, axis=1)
    assert after.max() <= 1e-9


def test_seed_from_nominal_model_without_q(scara):
    q_true = _scara_joints(np.random.default_rng(3), 20)
    targets = scara.true_positions(q_true)
    res = compensate(scara.cal, targets, nominal=scara.robot)
    assert res.all_converged
    assert np.linalg.norm(scara.true_positions(res.q) - targets, axis=1).max() <= 1e-9
    # the seeds are the nominal model's solutions: the nominal model puts the point on the target
    seeds_miss = [np.linalg.norm(scara.nominal_ik.error(s, p)) for s, p in zip(res.seed, targets, strict=True)]
    assert max(seeds_miss) < 1e-9


# -- branches ----------------------------------------------------------------------------------
def test_scara_arm_side_is_kept(scara):
    rng = np.random.default_rng(4)
    for sign in (-1, 1):
        q_true = _scara_joints(rng, 20, sign=sign)
        targets = scara.true_positions(q_true)
        q_nominal = scara.nominal_ik_commands(targets, q_true)
        res = compensate(scara.cal, targets, q_seed=q_nominal, joint_names=scara.names)
        assert res.all_converged
        assert np.all(np.sign(res.q[:, 1]) == sign)
        assert np.abs(res.q - q_true).max() < 1e-8  # the true robot's own solution, on its branch


def test_scara_both_arms_reach_the_same_target(scara):
    """The same targets from a left-arm and a right-arm seed: two different exact solutions."""
    rng = np.random.default_rng(5)
    q_true = _scara_joints(rng, 10, sign=1)
    targets = scara.true_positions(q_true)
    q_nominal = scara.nominal_ik_commands(targets, q_true)
    # the other arm of the nominal model: mirror joint 2, rotate joint 1 (planar 2R identity)
    other = q_nominal.copy()
    other[:, 0] += 2 * np.arctan2(
        0.40 * np.sin(q_nominal[:, 1]), 0.45 + 0.40 * np.cos(q_nominal[:, 1]))
    other[:, 1] = -q_nominal[:, 1]
    keep = np.abs(other[:, 0]) < 1.5  # the mirrored arm must be within joint 1's limits
    other = scara.nominal_ik_commands(targets[keep], other[keep])
    right = compensate(scara.cal, targets[keep], q_seed=q_nominal[keep], joint_names=scara.names)
    left = compensate(scara.cal, targets[keep], q_seed=other, joint_names=scara.names)
    assert keep.sum() >= 3
    assert right.all_converged and left.all_converged
    assert np.all(right.q[:, 1] > 0) and np.all(left.q[:, 1] < 0)
    for r in (right, left):
        assert np.linalg.norm(scara.true_positions(r.q) - targets[keep], axis=1).max() <= 1e-9


def test_ur5_elbow_branch_is_kept(ur5):
    rng = np.random.default_rng(6)
    q_up = sample_joints(ur5.robot, 30, rng)
    q_up[:, 2] = rng.uniform(0.5, 2.5, 30)
    targets = ur5.true_positions(q_up)
    # the elbow-down solution of the same wrist position: mirror the elbow in the shoulder-elbow plane
    a2, a3 = 0.425, 0.39225
    q_down = q_up.copy()
    q_down[:, 1] = q_up[:, 1] + 2 * np.arctan2(a3 * np.sin(q_up[:, 2]), a2 + a3 * np.cos(q_up[:, 2]))
    q_down[:, 2] = -q_up[:, 2]
    q_down[:, 3] = q_up[:, 3] - (q_down[:, 1] + q_down[:, 2] - q_up[:, 1] - q_up[:, 2])
    seeds = {1: ur5.nominal_ik_commands(targets, q_up), -1: ur5.nominal_ik_commands(targets, q_down)}
    for sign, seed in seeds.items():
        assert np.all(np.sign(seed[:, 2]) == sign)
        res = compensate(ur5.cal, targets, q_seed=seed, joint_names=ur5.names)
        assert res.all_converged
        assert np.all(np.sign(res.q[:, 2]) == sign)
        assert np.abs(res.q - seed).max() < 0.2  # a correction of the seed, not another solution


# -- limits and unreachable targets ------------------------------------------------------------
def test_target_only_reachable_outside_limits_is_not_converged(scara):
    ik = PointIK.for_calibration(scara.cal)
    # stretched arm (the only solution at that radius) with joint 1 beyond its upper limit
    q_out = np.array([[np.pi / 2 + 0.3, -0.07, -0.1]])
    target = scara.cal.positions(scara.names, q_out)
    res = compensate(scara.cal, target, q_seed=np.array([[1.5, 0.0, -0.1]]), joint_names=scara.names)
    assert not res.converged[0]
    assert res.at_limit[0]
    assert res.residual[0] > 1e-3
    assert _within_limits(ik, res.q)
    assert res.q[0, 0] == pytest.approx(ik.upper[0])
    # the reported residual is the calibrated model's distance at the returned command
    assert np.linalg.norm(ik.error(res.q[0], target[0])) == pytest.approx(res.residual[0], rel=1e-9)


def test_target_next_to_a_limit_is_reached_within_limits(scara):
    ik = PointIK.for_calibration(scara.cal)
    q_in = np.array([[np.pi / 2 - 1e-4, 1.0, -0.1]])
    target = scara.cal.positions(scara.names, q_in)
    res = compensate(scara.cal, target, q_seed=np.array([[1.5707963, 1.1, -0.1]]), joint_names=scara.names)
    assert res.converged[0]
    assert _within_limits(ik, res.q)


def test_unreachable_targets_reported_others_solved(scara):
    rng = np.random.default_rng(8)
    q_true = _scara_joints(rng, 6)
    targets = scara.true_positions(q_true)
    targets[[1, 4]] = [[2.0, 0.0, 0.25], [0.0, -3.0, 0.25]]
    res = compensate(scara.cal, targets, q_seed=q_true, joint_names=scara.names)
    assert list(res.failed) == [1, 4]
    assert res.converged[[0, 2, 3, 5]].all()
    # the distance left: from the target to the workspace boundary (reach about 0.85 m)
    assert 1.1 < res.residual[1] < 1.2
    assert 2.1 < res.residual[4] < 2.2
    assert _within_limits(PointIK.for_calibration(scara.cal), res.q)
    assert "target 1: not reached" in res.report() and "target 4" in res.report()


def test_mid_range_seed_with_restarts(scara):
    q_true = _scara_joints(np.random.default_rng(9), 30)
    targets = scara.true_positions(q_true)
    res = compensate(scara.cal, targets)
    assert res.all_converged
    assert np.linalg.norm(scara.true_positions(res.q) - targets, axis=1).max() <= 1e-9


# -- the batch solve ---------------------------------------------------------------------------
def _same_as_solve(ik: PointIK, targets: np.ndarray, seeds: np.ndarray, **options):
    """solve_many, checked against solve target by target: the same operations on every target, so
    the same accept/reject decisions (iterations, converged: equal) and the same values (observed
    bit for bit; 1e-9 leaves room for a BLAS that sums a stack in another order)."""
    batch = ik.solve_many(targets, seeds, **options)
    rows = np.broadcast_to(seeds, (len(targets), len(ik.joint_names)))
    sols = [ik.solve(p, s, **options) for p, s in zip(targets, rows, strict=True)]
    q, converged, residual, iterations, at_limit = (np.array([s[k] for s in sols]) for k in range(5))
    assert batch[0].shape == q.shape and batch[3].dtype.kind == "i"
    np.testing.assert_array_equal(batch[1], converged)
    np.testing.assert_array_equal(batch[3], iterations)
    np.testing.assert_array_equal(batch[4], at_limit)
    np.testing.assert_allclose(batch[0], q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(batch[2], residual, rtol=1e-9, atol=1e-15)
    return batch


def test_solve_many_equals_solve_ur5(ur5):
    """Nominal seeds at reachable targets (a few iterations each), then the same targets from
    mid-range (tens of iterations) with a looser acceptance than the tolerance."""
    ik = PointIK.for_calibration(ur5.cal)
    q_true = sample_joints(ur5.robot, 150, np.random.default_rng(20))
    targets = ur5.true_positions(q_true)
    seeds = ur5.nominal_ik_commands(targets, q_true)
    _, converged, residual, iterations, _ = _same_as_solve(ik, targets, seeds)
    assert converged.all() and residual.max() <= 1e-10 and iterations.min() >= 1
    _, converged, _, iterations, _ = _same_as_solve(ik, targets, ik.mid_range(), tol=1e-10, accept=1e-6)
    assert converged.all() and iterations.mean() > 10


def test_solve_many_equals_solve_beyond_reach_and_limits(ur5):
    """Targets beyond the arm's reach, and targets only reachable outside narrowed limits: not
    converged, the distance left, a joint on its limit."""
    rng = np.random.default_rng(21)
    ik = PointIK.for_calibration(ur5.cal)
    q = sample_joints(ur5.robot, 40, rng)
    far = ur5.cal.positions(ur5.names, q) * 3.0 + np.array([0.0, 0.0, 1.0])
    _, converged, residual, _, _ = _same_as_solve(ik, far, q)
    assert not converged.any() and residual.min() > 0.1

    model = pin.Model(ur5.cal.robot.model)  # limits 0.1 rad around q_mid, targets at q_mid + 0.4
    q_mid = np.array([0.3, -1.2, 1.5, -1.0, 1.2, 0.4])
    lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    lo[:6], hi[:6] = q_mid - 0.1, q_mid + 0.1
    model.lowerPositionLimit, model.upperPositionLimit = lo, hi
    narrow = PointIK(model, ur5.cal.robot.tool_frame_id, ur5.cal.instrument_T_base, ur5.names)
    q_out = q_mid + rng.uniform(0.3, 0.5, (30, 6)) * rng.choice([-1, 1], (30, 6))
    targets = ur5.cal.positions(ur5.names, q_out)
    q, converged, residual, _, at_limit = _same_as_solve(narrow, targets, q_mid + rng.uniform(-0.1, 0.1, (30, 6)))
    assert not converged.any() and at_limit.all() and residual.min() > 1e-3
    assert _within_limits(narrow, q)


def test_solve_many_equals_solve_held_joint(ur5):
    """A held joint: targets the others reach with it at its seed (first stage only) and targets
    that need it (second stage, weighted, iterations added)."""
    ik = PointIK.for_calibration(ur5.cal, hold=["shoulder_pan_joint"])
    rng = np.random.default_rng(22)
    q_true = sample_joints(ur5.robot, 60, rng)
    seeds = q_true + rng.normal(0.0, 0.02, q_true.shape)
    q, converged, _, _, _ = _same_as_solve(ik, ur5.true_positions(q_true), seeds)
    moved = q[:, 0] != seeds[:, 0]
    assert moved.any() and (~moved).any()  # both stages are compared
    assert converged[~moved].all()


def test_solve_many_equals_solve_continuous_and_mimic_joints(arm_continuous):
    """The continuous joint (nq = 2: pin.integrate, angles on the seed's turn) and a mimic joint
    (coupled after every step, its column folded into its primary's)."""
    from conftest import arm_urdf

    rng = np.random.default_rng(23)
    instrument_T_base = pin.SE3(pin.rpy.rpyToMatrix(0.1, -0.2, 0.3), np.array([0.5, -0.2, 0.1]))
    arm = arm_continuous
    ik = PointIK(arm.model, arm.tool_frame_id, instrument_T_base, arm.chain_names)
    assert not ik.joints.vector_space
    q_true = sample_joints(arm, 60, rng)
    targets = np.array([ik.position(ik.configuration(x)) for x in q_true])
    seeds = q_true + rng.normal(0.0, 0.3, q_true.shape)
    seeds[::3, 1] += 2 * np.pi  # the continuous joint a turn away: the result stays on that turn
    q, converged, _, _, _ = _same_as_solve(ik, targets, seeds)
    assert converged.mean() > 0.8
    assert np.abs(q[::3, 1] - q_true[::3, 1] - 2 * np.pi)[converged[::3]].max() < 0.5

    mimic = calib.load_robot(arm_urdf(continuous=False).replace(
        '<axis xyz="0 0.6 0.8"/>', '<axis xyz="0 0.6 0.8"/>\n    <mimic joint="j2" multiplier="-0.5" offset="0.1"/>'))
    ik = PointIK(mimic.model, mimic.tool_frame_id, instrument_T_base, ["j1", "j2"], mimics=mimic.mimics)
    assert ik.joints.vector_space and ik.joints.mimics
    q_true = rng.uniform(-1.5, 1.5, (60, 2))
    targets = np.array([ik.position(ik.configuration(x)) for x in q_true])
    _, converged, _, _, _ = _same_as_solve(ik, targets, q_true + rng.normal(0.0, 0.2, q_true.shape))
    assert converged.mean() > 0.8


def test_solve_many_equals_solve_one_joint(ur5):
    """One joint (nv = 1: Pinocchio's Jacobian is a 6-vector): the UR5 with all but its base
    joint locked; targets on and off its circle."""
    model = ur5.cal.robot.model
    locked = [model.getJointId(n) for n in ur5.names[1:]]
    reduced = pin.buildReducedModel(model, locked, pin.neutral(model) + 0.4)
    frame = reduced.getFrameId(model.frames[ur5.cal.robot.tool_frame_id].name)
    ik = PointIK(reduced, frame, ur5.cal.instrument_T_base, ur5.names[:1])
    rng = np.random.default_rng(25)
    q_true = rng.uniform(-3.0, 3.0, (20, 1))
    targets = np.array([ik.position(ik.configuration(x)) for x in q_true])
    targets[1::2] += rng.normal(0.0, 1e-3, (10, 3))
    _, converged, _, _, _ = _same_as_solve(ik, targets, q_true + 0.3)
    assert converged[::2].all() and not converged[1::2].any()


def test_solve_many_bad_shapes(ur5):
    ik = PointIK.for_calibration(ur5.cal)
    with pytest.raises(calib.DataError, match="N x 3"):
        ik.solve_many(np.zeros(3), ik.mid_range())
    with pytest.raises(calib.DataError, match="seeds must be 2 x 6"):
        ik.solve_many(np.zeros((2, 3)), np.zeros((3, 6)))


def test_compensate_in_batches_equals_target_by_target(scara, monkeypatch):
    """compensate solves independent targets in batches; its results are those of the per-target
    calls it replaces: solve from a given seed; no seed: solve_with_restarts from mid-range with
    rng_seed the target's index; nominal seeds: the nominal model's solve_with_restarts. Batches of
    7 targets, so the indices of later batches are checked too."""
    import calib.compensation.correction

    monkeypatch.setattr(calib.compensation.correction, "BATCH", 7)
    rng = np.random.default_rng(24)
    q_true = _scara_joints(rng, 30)
    targets = scara.true_positions(q_true)
    targets[3::8] += [0.7, 0.0, 0.0]  # beyond reach: every restart is tried
    tol, accept, hold = 1e-10, 1e-7, ["joint3"]
    ik = PointIK.for_calibration(scara.cal, hold=hold)
    nominal_ik = PointIK.for_nominal(scara.cal, scara.robot, hold=hold)
    mid = ik.mid_range()

    def check(res, sols, seeds):
        for k, name in enumerate(["q", "converged", "residual", "iterations", "at_limit"]):
            want = np.array([s[k] for s in sols])
            if name in ("q", "residual"):
                np.testing.assert_allclose(getattr(res, name), want, rtol=1e-9, atol=1e-15)
            else:
                np.testing.assert_array_equal(getattr(res, name), want)
        np.testing.assert_array_equal(res.seed, seeds)

    given = q_true + 0.05
    res = compensate(scara.cal, targets, q_seed=given, tol=accept, hold=hold)
    check(res, [ik.solve(p, s, tol, MAX_ITERATIONS, accept) for p, s in zip(targets, given, strict=True)], given)
    assert res.converged.sum() == 26

    res = compensate(scara.cal, targets, tol=accept, hold=hold)
    check(res, [ik.solve_with_restarts(p, mid, tol, rng_seed=i, accept=accept) for i, p in enumerate(targets)],
          np.tile(mid, (30, 1)))
    assert res.converged.sum() == 26

    res = compensate(scara.cal, targets, nominal=scara.robot, tol=accept, hold=hold)
    seeds = np.array([nominal_ik.solve_with_restarts(p, mid, tol, rng_seed=i, accept=accept)[0]
                      for i, p in enumerate(targets)])
    check(res, [ik.solve(p, s, tol, MAX_ITERATIONS, accept) for p, s in zip(targets, seeds, strict=True)], seeds)


# -- trajectories ------------------------------------------------------------------------------
def test_trajectory_stays_continuous(ur5):
    s = np.linspace(0.0, 1.0, 150)[:, None]
    q0 = np.array([0.3, -1.2, 1.5, -1.0, 1.2, 0.4])
    q1 = np.array([1.4, -0.6, 0.9, -2.0, 0.6, -0.8])
    q_nominal = q0 + s * (q1 - q0) + 0.1 * np.sin(6 * s)
    targets = nominal_targets(ur5.cal, ur5.robot, ur5.names, q_nominal)
    res = compensate(ur5.cal, targets, q_seed=q_nominal, joint_names=ur5.names, trajectory=True)
    assert res.all_converged
    step_nominal = np.abs(np.diff(q_nominal, axis=0)).max()
    step = np.abs(np.diff(res.q, axis=0)).max()
    assert step <= 1.2 * step_nominal
    assert np.abs(res.q - q_nominal).max() < 0.1
    # the real robot traces the nominal Cartesian path
    miss = np.linalg.norm(ur5.true_positions(res.q) - targets, axis=1)
    assert miss.max() < 1e-4


# -- input errors ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("targets", "q", "names", "match"),
    [
        (np.zeros((2, 2)), None, None, "N x 3"),
        (np.full((1, 3), np.nan), None, None, "NaN"),
        (np.zeros((2, 3)), np.zeros((3, 3)), None, "rows"),
        (np.zeros((1, 3)), np.zeros((1, 2)), ["joint1", "joint2"], "missing: joint3"),
        (np.zeros((1, 3)), np.zeros((1, 3)), ["joint1", "joint2", "nope"], "unknown joint"),
    ],
)
def test_bad_input_raises_data_error(scara, targets, q, names, match):
    with pytest.raises(calib.DataError, match=match):
        compensate(scara.cal, targets, q_seed=q, joint_names=names)


def test_result_arrays_are_read_only(scara):
    res = compensate(scara.cal, scara.cal.positions(scara.names, np.array([[0.2, 0.5, -0.1]])))
    with pytest.raises(ValueError):
        res.q[0, 0] = 1.0


# -- command line ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cli_calibration(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    assert main(["simulate", "--urdf", str(SCARA), "--errors", "seed", "--grid", "6x6x1",
                 "--out", str(d / "m.npz")]) == 0
    assert main(["identify", "--urdf", str(SCARA), "--data", str(d / "m.npz"), "--out", str(d / "result")]) == 0
    return d / "result"


def test_cli_end_to_end(cli_calibration, tmp_path, capsys, scara):
    q = _scara_joints(np.random.default_rng(10), 5)
    targets = scara.true_positions(q)
    np.savez(tmp_path / "t.npz", position=targets, q=q, joint_names=np.array(scara.names))
    out = tmp_path / "commands.npz"
    args = ["compensate", "--calibration", str(cli_calibration), "--targets", str(tmp_path / "t.npz"),
            "--out", str(out)]
    assert main(args) == 0
    with np.load(out, allow_pickle=False) as f:
        assert f["q"].shape == (5, 3)
        assert list(f["joint_names"]) == scara.names
        assert f["converged"].all() and f["residual"].max() <= 1e-10
        assert f["iterations"].shape == (5,)
        assert np.linalg.norm(scara.true_positions(f["q"]) - targets, axis=1).max() <= 1e-9
    assert main(args) == 2  # exists, no --force
    assert "already exists" in capsys.readouterr().err
    assert main([*args, "--force"]) == 0


def test_cli_unreachable_and_strict(cli_calibration, tmp_path, capsys):
    np.savez(tmp_path / "t.npz", position=np.array([[0.5, 0.3, 0.25], [3.0, 0.0, 0.25]]))
    base = ["compensate", "--calibration", str(cli_calibration), "--targets", str(tmp_path / "t.npz")]
    assert main([*base, "--out", str(tmp_path / "a.npz")]) == 0
    assert "target 1: not reached" in capsys.readouterr().out
    with np.load(tmp_path / "a.npz") as f:
        assert list(f["converged"]) == [True, False]
        assert f["residual"][1] > 2.0
    assert main([*base, "--out", str(tmp_path / "b.npz"), "--strict"]) == 1
    assert not (tmp_path / "b.npz").exists()
    assert "nothing written" in capsys.readouterr().err


def test_cli_nominal_joints(cli_calibration, tmp_path, scara):
    s = np.linspace(0, 1, 40)[:, None]
    q = np.array([0.2, 0.8, -0.1]) + s * np.array([0.6, -0.3, 0.0])
    np.savez(tmp_path / "traj.npz", q=q, joint_names=np.array(scara.names))
    out = tmp_path / "c.npz"
    assert main(["compensate", "--calibration", str(cli_calibration), "--nominal-joints",
                 str(tmp_path / "traj.npz"), "--urdf", str(SCARA), "--out", str(out)]) == 0
    with np.load(out) as f:
        assert f["converged"].all()
        # the calibrated model, and the real robot, trace the nominal model's path; the real robot
        # only to 1 um: the nominal path's height differs from the campaign's single quill height by
        # 70 um (calibrated tool point), and the quill's axis is not identifiable from one height
        path = nominal_targets(scara.cal, scara.robot, scara.names, q)
        assert np.linalg.norm(scara.cal.positions(scara.names, f["q"]) - path, axis=1).max() <= 1e-9
        assert np.linalg.norm(scara.true_positions(f["q"]) - path, axis=1).max() <= 1e-6
        assert np.abs(np.diff(f["q"], axis=0)).max() <= 1.2 * np.abs(np.diff(q, axis=0)).max()


def test_cli_bad_files_exit_2(cli_calibration, tmp_path, capsys):
    np.savez(tmp_path / "t.npz", q=np.zeros((2, 3)))
    base = ["compensate", "--calibration", str(cli_calibration), "--out", str(tmp_path / "o.npz")]
    assert main([*base, "--targets", str(tmp_path / "t.npz")]) == 2
    assert "missing array 'position'" in capsys.readouterr().err
    assert main([*base, "--targets", str(tmp_path / "none.npz")]) == 2
    np.savez(tmp_path / "obj.npz", position=np.array([object()], dtype=object))
    assert main([*base, "--targets", str(tmp_path / "obj.npz")]) == 2
    assert "pickle" in capsys.readouterr().err
    assert not (tmp_path / "o.npz").exists()


def test_benchmark_runs_small():
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "compensation_speed.py"), "--small"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "targets/s" in r.stdout


def test_trajectory_of_targets_only_is_continuous(ur5):
    """Without joint values, each target is seeded from the previous solution: no branch jumps."""
    s = np.linspace(0.0, 1.0, 100)[:, None]
    q_nominal = np.array([0.3, -1.2, 1.5, -1.0, 1.2, 0.4]) + s * np.array([0.8, 0.4, -0.5, -0.6, -0.4, -0.9])
    targets = nominal_targets(ur5.cal, ur5.robot, ur5.names, q_nominal)
    res = compensate(ur5.cal, targets, trajectory=True)
    assert res.all_converged
    assert np.abs(np.diff(res.q, axis=0)).max() <= 2.0 * np.abs(np.diff(q_nominal, axis=0)).max()


def test_planar_calibration_compensates_the_measured_axes_only(tmp_path):
    """After an x-y calibration the quill's axis is unknown: compensating in x-y (the calibration's
    own components, the default) leaves the quill where the seed has it and reaches the true x-y to
    1e-9 m. What x-y data cannot see is held at nominal (the gauge), so the calibrated model's z is
    the URDF's, right here (the seed's errors are planar): even an x-y-z request leaves the quill."""
    robot = calib.load_robot(robot="scara")
    meas = calib.simulate(robot, errors="seed", grid=(6, 6, 1))
    res = calib.identify(robot, meas, components="xy", fix_base=True)
    calib.save_calibration(tmp_path / "cal", robot, res)
    cal = calib.load_calibration(tmp_path / "cal")
    truth = KinematicEvaluator(robot)
    truth.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
    rng = np.random.default_rng(5)
    q = np.column_stack([rng.uniform(-1.2, 1.2, 30), rng.uniform(0.4, 2.0, 30), np.full(30, -0.1)])
    targets = truth.positions(robot.configurations(robot.chain_names, q))
    out = calib.compensate(cal, targets, q_seed=q)
    assert out.converged.all()
    reached = truth.positions(robot.configurations(robot.chain_names, out.q))
    assert np.abs(reached - targets)[:, :2].max() < 1e-9
    assert np.abs(out.q[:, 2] - q[:, 2]).max() < 1e-9  # the unmeasured quill stays put
    assert all(p.value == p.initial for p in res.parameters if p.name in ("joint3.rx", "joint3.ry", "tool.z"))
    full = calib.compensate(cal, targets, q_seed=q, components="xyz")
    assert full.converged.all()
    assert np.abs(full.q[:, 2] - q[:, 2]).max() < 1e-9
