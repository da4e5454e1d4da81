"""Per-measurement standard deviations weigh the residual rows (issue 13, item 2): the weighted fit
reaches the Cramér-Rao bound computed with the weights, the unweighted one does not, and the
chi-square per degree of freedom says whether the stated noise is right."""

from __future__ import annotations

import dataclasses

import numpy as np
from conftest import held_out_joints, identified_positions, true_evaluator

import calib

N_TRAIN, N_TEST = 80, 100
SEEDS = range(8)
PRECISE, NOISY = 10e-6, 100e-6  # [m]: alternate poses measured by a better and a worse instrument


def _campaign(robot, seed):
    meas = calib.simulate(robot, N_TRAIN, errors="random", seed=seed)  # noise-free, noise added below
    rng = np.random.default_rng(100 + seed)
    sigma = np.where(np.arange(N_TRAIN) % 2 == 0, PRECISE, NOISY)[:, None] * np.ones(3)
    noisy = meas.position + sigma * rng.standard_normal(sigma.shape)
    weighted = dataclasses.replace(meas, position=noisy, extras={**meas.extras, "position_std": sigma})
    return weighted, dataclasses.replace(weighted, extras=meas.extras), sigma


def test_weighted_fit_reaches_the_weighted_cramer_rao_bound(robots):
    robot = robots["ur5"]
    rms_w, rms_u, crb, chi2 = [], [], [], []
    for seed in SEEDS:
        weighted, unweighted, sigma = _campaign(robot, seed)
        problem = calib.build_problem(robot, weighted)
        res_w = problem.solve()
        res_u = calib.identify(robot, unweighted)
        qt = held_out_joints(robot, N_TEST, seed)
        truth = true_evaluator(robot, weighted)
        p_true, Jt = truth.positions_and_jacobian(robot.configurations(robot.chain_names, qt))
        _, J = truth.positions_and_jacobian(problem.Q)
        cols, scale = problem.solved, problem.col_scale[problem.solved]
        A = (J / sigma[:, :, None]).reshape(-1, J.shape[-1])[:, cols] * scale  # rows whitened by 1/sigma_i
        B = Jt.reshape(-1, Jt.shape[-1])[:, cols] * scale
        A_pinv = np.linalg.pinv(A, rcond=1e-9)
        crb.append(np.sqrt(np.trace(B @ A_pinv @ A_pinv.T @ B.T) / N_TEST))
        for res, out in ((res_w, rms_w), (res_u, rms_u)):
            d = identified_positions(robot, res, qt) - p_true
            out.append(np.sqrt(np.mean(np.sum(d**2, axis=1))))
        chi2.append(res_w.chi2_per_dof)
        assert res_u.chi2_per_dof is None  # no stated noise, no chi-square
    ratio = np.mean(rms_w) / np.mean(crb)
    assert abs(ratio - 1) <= 0.15, (ratio, np.mean(rms_w), np.mean(crb))
    assert np.mean(rms_u) > 1.3 * np.mean(rms_w), (np.mean(rms_u), np.mean(rms_w))
    assert abs(np.mean(chi2) - 1) < 0.15, chi2


def test_stated_sigma_gives_the_chi_square(robots):
    """A single stated instrument noise (--sigma): chi-square ~1 when right, ~4 when half the truth."""
    robot = robots["ur5"]
    meas = calib.simulate(robot, 100, errors="random", noise=20e-6, seed=3)
    right = calib.identify(robot, meas, position_sigma=20e-6).chi2_per_dof
    low = calib.identify(robot, meas, position_sigma=10e-6).chi2_per_dof
    assert abs(right - 1) < 0.2 and abs(low / right - 4) < 1e-6, (right, low)


def test_bad_std_refused(robots):
    robot = robots["ur5"]
    meas = calib.simulate(robot, 30, errors="random", seed=1)
    try:  # refused when the campaign is made (naming the pose), or at the latest when the problem is built
        bad = dataclasses.replace(meas, extras={**meas.extras, "position_std": np.zeros((30, 3))})
        calib.build_problem(robot, bad)
    except calib.DataError as e:
        assert "position_std" in str(e)
    else:
        raise AssertionError("a zero std was accepted")


def test_prediction_std_is_in_metres_with_weights(robots):
    """The predicted position std at the measured poses is in metres whatever the weights: with the
    std all scaled by 3 (the same weights, the noise estimated from the residual) it is unchanged;
    at equal weights it is the unweighted fit's; half the poses at 10 um and half at 100 um give
    about 10 um (the weighted rows taken as metres gave 34 um)."""
    robot = robots["ur5"]
    weighted, _, sigma = _campaign(robot, 0)
    a = calib.identify(robot, weighted)
    b = calib.identify(robot, dataclasses.replace(weighted, extras={**weighted.extras, "position_std": 3 * sigma}))
    np.testing.assert_allclose(b.prediction_std_rms, a.prediction_std_rms, rtol=1e-6)
    assert 3e-6 < a.prediction_std_rms < 15e-6, a.prediction_std_rms
    flat = dataclasses.replace(weighted, extras={**weighted.extras, "position_std": np.full_like(sigma, 5e-5)})
    plain = dataclasses.replace(weighted, extras={k: v for k, v in weighted.extras.items() if k != "position_std"})
    r_flat, r_plain = calib.identify(robot, flat), calib.identify(robot, plain)
    # equal weights: the same fit, and the noise is estimated from the residual either way
    np.testing.assert_allclose(r_flat.prediction_std_rms, r_plain.prediction_std_rms, rtol=1e-6)


def test_std_columns_survive_a_csv_round_trip(robots, tmp_path):
    """save_measurements(.csv) writes the std columns that weigh the fit (it dropped them: the
    campaign read back was fitted unweighted); position and pose data, values to the last bit, and
    the weighted fit of the file read back is the same fit."""
    import pinocchio as pin

    robot = robots["ur5"]
    weighted, _, _ = _campaign(robot, 0)
    rng = np.random.default_rng(1)
    T = np.tile(np.eye(4), (len(weighted), 1, 1))
    T[:, :3, 3] = weighted.position
    for i in range(len(T)):
        T[i, :3, :3] = pin.exp3(rng.standard_normal(3))
    pose = calib.Measurements(q=weighted.q, joint_names=weighted.joint_names, pose=T, extras={
        "position_std": weighted.extras["position_std"], "orientation_std": rng.uniform(1e-4, 1e-3, (len(T), 3))})
    for name, meas in (("position", weighted), ("pose", pose)):
        path = tmp_path / f"{name}.csv"
        calib.save_measurements(path, meas)
        back = calib.load_measurements(path)
        stds = [k for k in ("position_std", "orientation_std") if k in meas.extras]
        assert sorted(k for k in back.extras if k.endswith("_std")) == sorted(stds)
        for k in stds:
            np.testing.assert_array_equal(back.extras[k], meas.extras[k])
    a = calib.identify(robot, weighted, model="full")
    b = calib.identify(robot, calib.load_measurements(tmp_path / "position.csv"), model="full")
    assert abs(a.rms_after - b.rms_after) < 1e-12 and a.chi2_per_dof is not None
    assert abs(a.chi2_per_dof - b.chi2_per_dof) < 1e-9
