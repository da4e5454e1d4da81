"""No flat direction is walked (issue 17): a measured point on the last joint's axis, and the
rank-revealing Gauss-Newton step (calib.identification.gauss_newton) against scipy on problems with a known answer."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import least_squares  # the independent answer

import calib
import calib.identification.gauss_newton as gn
from calib.model.layout import ParameterLayout


def _campaign(robot, off_axis: float, n: int = 300, seed: int = 0):
    """Joint errors of about 1 mm / 2 mrad, an instrument 1.2 m away turned 0.7 rad, 20 um noise,
    the measured point 0.1 m along the last joint's axis and ``off_axis`` [m] across it."""
    rng = np.random.default_rng(seed)
    lay = ParameterLayout.for_robot(robot)
    x = np.zeros(lay.size)
    for k in range(lay.n_joints):
        x[lay.joint_slice(k)] = np.concatenate([1e-3 * rng.standard_normal(3), 2e-3 * rng.standard_normal(3)])
    axis = np.asarray(robot.chain[-1].axis, float)
    across = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    tool_in_joint = robot.model.frames[robot.tool_frame_id].placement  # tool link in the last joint's frame
    x[lay.tool_slice()] = tool_in_joint.actInv(0.1 * axis + off_axis * across / np.linalg.norm(across))
    T = pin.SE3(pin.exp3(0.7 * np.array([0.6, 0.0, 0.8])), np.array([1.2, 0.0, 0.0]))
    return calib.simulate(robot, n, errors=x, noise=20e-6, seed=seed + 1, instrument_T_base=T)


@pytest.fixture
def fits(monkeypatch):
    """The evaluations of every least-squares fit of the identification."""
    spent = []

    def counted(*args, **kwargs):
        sol = solve(*args, **kwargs)
        spent.append(sol.nfev)
        return sol

    solve = gn.solve
    monkeypatch.setattr(gn, "solve", counted)
    return spent


@pytest.mark.parametrize("name, tool", [("panda", "panda_hand"), ("ur5", "tool0")])
def test_point_on_the_last_axis_converges_in_few_evaluations(name, tool, fits, robots):
    """On the last joint's axis its tilt and its shift across the axis are one motion (MINPACK's
    Levenberg-Marquardt took 294 (Panda) and 156 (UR5) evaluations for the complete fit of these
    300 poses at 0dea437). Every fit now takes a few, the tilts are held at their URDF value, and the
    parameters both campaigns determine agree with those of a point 3 cm off the axis within their std."""
    robot = calib.load_robot(robot=name, tool=tool)
    on = calib.identify(robot, _campaign(robot, 0.0), model="full")
    assert max(fits) <= 12 and on.nfev <= 40, fits
    last = robot.chain_names[-1]
    axis = int(np.argmax(np.abs(robot.chain[-1].axis)))
    tilts = [f"{last}.r{c}" for k, c in enumerate("xyz") if k != axis]
    for t in tilts:
        p = on.parameter(t)
        assert not p.free and p.value == p.initial, p
    assert on.rms_after < 40e-6  # the noise: 20 um per axis is 35 um of 3-D distance
    off = calib.identify(robot, _campaign(robot, 0.03), model="full")
    compared = 0
    for a in on.parameters:
        b = off.parameter(a.name)
        if a.name.split(".")[0] in robot.chain_names[1:-1] and a.free and b.free and a.std and b.std:
            assert abs(a.value - b.value) <= 4 * np.hypot(a.std, b.std), (a.name, a.value, b.value, a.std, b.std)
            compared += 1
    assert compared >= 3 * (len(robot.chain) - 2)


def _flat_on_arrival(y, noise):
    """r(y) = [(y0 - 1) a ; (y0 - 1) y1 b + noise]: y1's column vanishes where y0 arrives (y0 = 1)."""
    a = np.linspace(1.0, 2.0, len(noise))
    b = np.cos(np.arange(len(noise)))
    r = np.concatenate([(y[0] - 1.0) * a, (y[0] - 1.0) * y[1] * b + noise])
    J = np.zeros((len(r), 2))
    J[: len(a), 0] = a
    J[len(a) :, 0] = y[1] * b
    J[len(a) :, 1] = (y[0] - 1.0) * b
    return r, J


def test_a_direction_made_flat_during_the_fit_is_not_walked():
    """y1 is determined where the fit starts and flat where it arrives (y0 = 1, where the cost is
    |noise|^2 whatever y1). Beyond it lies a valley: with y0 - 1 = e and y1 = t / e, the noise's
    projection on b is fitted as e -> 0, y1 -> infinity. MINPACK's Levenberg-Marquardt walks down that
    valley; the rank-revealing step stops where y1's std exceeds what is usable."""
    noise = 1e-3 * np.random.default_rng(0).standard_normal(50)
    sol = gn.solve(lambda y: _flat_on_arrival(y, noise), 2, np.ones(2), usable_std=0.05)
    ref = least_squares(lambda y: _flat_on_arrival(y, noise)[0], np.zeros(2), method="lm",
                        jac=lambda y: _flat_on_arrival(y, noise)[1], ftol=1e-15, xtol=1e-15, gtol=1e-15)
    assert sol.success and sol.nfev <= 15 and ref.nfev > 3 * sol.nfev
    floor = float(noise @ noise)  # the cost where y1 is flat
    assert 2 * ref.cost < floor and floor * (1 - 1e-3) < sol.cost <= floor * (1 + 1e-9)
    assert abs(sol.y[0] - 1.0) < 1e-6
    assert abs(sol.y[1]) < 0.05 and abs(ref.x[1]) > 10 * abs(sol.y[1])


def _decay(y, obs, t):
    a, k, c = 1.0 + y[0], 1.0 + y[1], y[2]
    e = np.exp(-k * t)
    return a * e + c - obs, np.column_stack([e, -a * t * e, np.ones_like(t)])


@pytest.fixture
def decay():
    t = np.linspace(0.0, 4.0, 40)
    obs = 2.0 * np.exp(-1.3 * t) + 0.5 + 1e-3 * np.random.default_rng(1).standard_normal(len(t))
    return lambda y: _decay(y, obs, t)


def test_gauss_newton_matches_scipy_on_a_well_posed_fit(decay):
    """Exponential decay, 3 unknowns: the same minimum as MINPACK (both at tolerance 1e-15)."""
    sol = gn.solve(decay, 3, np.ones(3), tol=1e-15)
    ref = least_squares(lambda y: decay(y)[0], np.zeros(3), jac=lambda y: decay(y)[1], method="lm",
                        ftol=1e-15, xtol=1e-15, gtol=1e-15)
    assert sol.success and sol.nfev <= ref.nfev
    assert sol.cost == pytest.approx(2 * ref.cost, rel=1e-12)  # scipy's cost is half the sum of squares
    np.testing.assert_allclose(sol.y, ref.x, rtol=0, atol=1e-9)


def test_budget_spent_returns_the_best_point(decay):
    """A fit cut short keeps the best point it reached, with status 0 (the caller warns)."""
    start = float(decay(np.zeros(3))[0] @ decay(np.zeros(3))[0])
    sol = gn.solve(decay, 3, np.ones(3), max_nfev=3)
    assert sol.status == 0 and not sol.success and sol.nfev == 3
    r = decay(sol.y)[0]
    assert sol.cost == float(r @ r) and sol.cost < 0.5 * start


def test_what_the_campaign_cannot_determine_is_held_before_the_complete_fit(fits, ur5):
    """wrist_1 moves by +-0.1 mrad only: two of the directions it leaves are determined at
    the perturbed geometry of the gauge but far beyond a usable std here. They are held where the fit
    starts (after the base-tool fit, calib.identification.pipeline._determined), not walked (MINPACK spent 114
    evaluations on them at 0dea437), and the fit of the rest reaches the minimum scipy finds for it."""
    from calib.identification.pipeline import _determined, complete_fit

    meas = calib.simulate(ur5, 200, errors="random", seed=11, noise=20e-6)
    q = meas.q.copy()
    q[:, 3] = 0.3 + 1e-4 * np.random.default_rng(0).uniform(-1, 1, len(q))
    true = calib.KinematicEvaluator(ur5)
    true.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
    pos = true.positions(ur5.configurations(meas.joint_names, q))
    pos += 20e-6 * np.random.default_rng(1).standard_normal(pos.shape)
    problem = calib.build_problem(ur5, calib.Measurements(q=q, joint_names=meas.joint_names, position=pos))
    x_bt = problem.fit(problem.model_columns("base-tool"))
    held = sorted(set(problem.identifiable.tolist()) - set(_determined(problem, x_bt, problem.all_rows).tolist()))
    assert len(held) == 2, problem.names(held)
    fits.clear()
    cols, x, _, _ = complete_fit(problem)
    assert set(held).isdisjoint(cols.tolist()) and max(fits) <= 6, fits
    assert np.all(x[held] == problem.x0[held])

    def x_of(y):
        z = x_bt.copy()
        z[cols] += y
        return z

    ref = least_squares(lambda y: problem.evaluate(x_of(y), problem.all_rows)[0], np.zeros(len(cols)),
                        jac=lambda y: problem.evaluate(x_of(y), problem.all_rows)[1][:, cols], method="lm",
                        x_scale=1e-2 * problem.col_scale[cols], ftol=1e-14, xtol=1e-14, gtol=1e-14)
    r = problem.evaluate(x, problem.all_rows, jacobian=False)[0]
    assert float(r @ r) == pytest.approx(2 * ref.cost, rel=1e-9)
