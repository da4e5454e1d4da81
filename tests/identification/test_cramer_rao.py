"""Noisy recovery against the Cramér–Rao bound (docs/error-model.md, "What is solved for").

For an efficient estimator in a *complete* model, the held-out prediction error is
sigma * sqrt(trace(J_t (J^T J)^+ J_t^T) / n_t), with J the training Jacobian and J_t the test one,
both at the true parameters and restricted to the solved columns. The prediction variance does not
depend on how exact dependencies are resolved, so the pseudo-inverse over the solved columns is
right. A model that deletes columns dependent only at the nominal geometry cannot represent the
real robot and misses this by a factor of about 3 (40 um against 13 um on a UR5).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import held_out_joints, identified_positions, true_evaluator

import calib

SIGMA = 20e-6  # [m] per axis, a laser tracker
N_TRAIN, N_TEST = 100, 100
SEEDS = range(16)  # per-seed ratios scatter by 15-20 %; 16 seeds bring the mean's scatter to ~5 %
REL_TOL = 0.15


def _crb_and_error(robot: calib.Robot, seed: int) -> tuple[float, float]:
    meas = calib.simulate(robot, N_TRAIN, errors="random", noise=SIGMA, seed=seed)
    problem = calib.build_problem(robot, meas)
    result = problem.solve()
    qt = held_out_joints(robot, N_TEST, seed)
    truth = true_evaluator(robot, meas)
    p_true, Jt = truth.positions_and_jacobian(robot.configurations(robot.chain_names, qt))
    _, J = truth.positions_and_jacobian(problem.Q)
    cols = problem.solved
    scale = problem.col_scale[cols]  # conditioning only: the prediction variance is scale-invariant
    A = J.reshape(-1, J.shape[-1])[:, cols] * scale
    B = Jt.reshape(-1, Jt.shape[-1])[:, cols] * scale
    A_pinv = np.linalg.pinv(A, rcond=1e-9)
    crb = SIGMA * np.sqrt(np.trace(B @ A_pinv @ A_pinv.T @ B.T) / N_TEST)
    err = identified_positions(robot, result, qt) - p_true
    rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    return rms, float(crb)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_noisy_recovery_reaches_cramer_rao(robots, name):
    robot = robots[name]
    rms, crb = np.array([_crb_and_error(robot, s) for s in SEEDS]).T
    ratio = rms.mean() / crb.mean()
    # sanity of the bound itself: it is well below the noise (many poses), yet nonzero
    assert 0.2 * SIGMA < crb.mean() < SIGMA
    assert abs(ratio - 1.0) <= REL_TOL, f"held-out RMS {rms.mean():.3g} m vs CRB {crb.mean():.3g} m: ratio {ratio:.3f}"


def test_crb_rank_is_the_complete_models(ur5):
    """The training Jacobian at the true (non-nominal) geometry has rank 27 over the 29 solved
    columns of a UR5 (2 exact dependencies), the full 45 columns have the same rank: the solved
    set loses nothing the data could determine."""
    meas = calib.simulate(ur5, N_TRAIN, errors="random", seed=0)
    problem = calib.build_problem(ur5, meas)
    _, J = true_evaluator(ur5, meas).positions_and_jacobian(problem.Q)
    Jf = J.reshape(-1, J.shape[-1]) * problem.col_scale

    def rank(M):
        s = np.linalg.svd(M, compute_uv=False)
        return int(np.sum(s > 1e-9 * s[0]))

    assert rank(Jf[:, problem.solved]) == 27
    assert rank(Jf) == 27


def test_crb_test_catches_an_incomplete_model(robots, monkeypatch):
    """The check above has teeth: deleting the columns that are dependent only at the *nominal*
    geometry (the identifiability trap) leaves a systematic error far above the bound."""
    import calib.identification.gauge as ci

    robot = robots["ur5"]
    meas = calib.simulate(robot, N_TRAIN, errors="random", seed=0)
    monkeypatch.setattr(ci, "PERTURBATION", 0.0)  # rank test at the nominal geometry
    nominal_dependent = set(calib.build_problem(robot, meas).unresolved.tolist())
    monkeypatch.undo()
    assert len(nominal_dependent) == 4  # 2 exact dependencies + 2 due to parallel nominal axes
    complete = ci.structural_parameters

    def incomplete(layout, rob, fix_base=False):
        return np.array([i for i in complete(layout, rob, fix_base) if i not in nominal_dependent])

    monkeypatch.setattr(ci, "structural_parameters", incomplete)
    rms, crb = np.array([_crb_and_error(robot, s) for s in range(4)]).T
    assert rms.mean() / crb.mean() > 1.5
