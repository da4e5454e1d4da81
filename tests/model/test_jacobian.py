"""The identification Jacobian against central finite differences on the manifold.

Parameters are exp6 coordinates around the nominal placements, so a coordinate step is a manifold
step through exp6; the ``tangent=True`` columns are checked against right-multiplied steps
``M_j exp6(x_j) exp6(h e_i)`` on the joint placements (and on instrument_T_base), i.e. against
``x_j <- log6(exp6(x_j) exp6(h e_i))``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import calib
from calib.simulation.campaigns import random_instrument

H = 1e-6
RTOL = 1e-7
ROBOTS = ["scara", "ur5", "panda", "arm_continuous"]


def _setup(robot: calib.Robot, seed: int):
    rng = np.random.default_rng(seed)
    ev = calib.KinematicEvaluator(robot)
    x = 1e-2 * rng.standard_normal(ev.layout.size)
    T = random_instrument(rng)
    lo, hi = robot.joint_limits(robot.chain_names)
    qv = rng.uniform(lo, hi, size=(5, len(lo)))
    Q = robot.configurations(robot.chain_names, qv)
    return ev, x, T, Q


def _fd_columns(ev, x, T, Q, step) -> np.ndarray:
    """Central differences of the positions: column i from step(x, i, +-H)."""
    cols = []
    for i in range(ev.layout.size):
        ev.set_parameters(step(x, i, H), T)
        plus = ev.positions(Q)
        ev.set_parameters(step(x, i, -H), T)
        minus = ev.positions(Q)
        cols.append((plus - minus) / (2 * H))
    ev.set_parameters(x, T)
    return np.stack(cols, axis=-1)


def _coordinate_step(x, i, h):
    y = x.copy()
    y[i] += h
    return y


def _make_tangent_step(layout: calib.ParameterLayout):
    twist_slices = [layout.base_slice()] + [layout.joint_slice(k) for k in range(layout.n_joints)]

    def step(x, i, h):
        y = x.copy()
        for s in twist_slices:
            if s.start <= i < s.stop:
                e = np.zeros(6)
                e[i - s.start] = h
                y[s] = pin.log6(pin.exp6(x[s]) * pin.exp6(e)).vector
                return y
        y[i] += h  # the tool point is a vector: its tangent step is a coordinate step
        return y

    return step


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("seed", [0, 1])
def test_jacobian_matches_finite_differences(robots, name, seed):
    robot = robots[name]
    ev, x, T, Q = _setup(robot, seed)
    ev.set_parameters(x, T)
    p, J = ev.positions_and_jacobian(Q)
    np.testing.assert_allclose(p, ev.positions(Q), rtol=0, atol=1e-14)
    J_fd = _fd_columns(ev, x, T, Q, _coordinate_step)
    scale = np.abs(J).max()
    assert J.shape == (Q.shape[0], 3, ev.layout.size)
    assert np.abs(J - J_fd).max() <= RTOL * scale, np.abs(J - J_fd).max()


@pytest.mark.parametrize("name", ROBOTS)
def test_tangent_jacobian_matches_right_multiplied_steps(robots, name):
    robot = robots[name]
    ev, x, T, Q = _setup(robot, 2)
    ev.set_parameters(x, T)
    _, J = ev.positions_and_jacobian(Q, tangent=True)
    J_fd = _fd_columns(ev, x, T, Q, _make_tangent_step(ev.layout))
    assert np.abs(J - J_fd).max() <= RTOL * np.abs(J).max(), np.abs(J - J_fd).max()
    # at x = 1e-2 the exp6 chain rule matters: the two Jacobians must differ (else the test is void)
    _, J_coord = ev.positions_and_jacobian(Q)
    assert np.abs(J - J_coord).max() > 1e3 * RTOL * np.abs(J).max()


def test_continuous_joint_columns_are_not_trivial(arm_continuous):
    """The continuous joint's error columns exist and are nonzero (nq = 2, nv = 1 handled)."""
    robot = arm_continuous
    assert [j.kind for j in robot.chain] == ["revolute", "continuous", "revolute"]
    assert robot.model.nq == 4
    ev, x, T, Q = _setup(robot, 3)
    ev.set_parameters(x, T)
    _, J = ev.positions_and_jacobian(Q)
    cols = J[:, :, ev.layout.joint_slice(1)]
    assert np.linalg.matrix_rank(cols.reshape(-1, 6), tol=1e-9) >= 4


@pytest.mark.parametrize("name", ["scara", "ur5", "panda", "arm_continuous"])
def test_problem_jacobian_matches_finite_differences_of_residual(robots, name):
    robot = robots[name]
    if name == "scara":
        meas = calib.simulate(robot, errors="seed", grid=(6, 6, 1))
    else:
        meas = calib.simulate(robot, 30, errors="random", seed=4)
    problem = calib.build_problem(robot, meas)
    rng = np.random.default_rng(5)
    y = 1e-2 * rng.standard_normal(len(problem.identifiable))
    J = problem.jacobian(y).copy()
    r = problem.residual(y).copy()
    assert J.shape == (r.size, len(problem.identifiable))
    J_fd = np.empty_like(J)
    for i in range(len(y)):
        e = np.zeros_like(y)
        e[i] = H
        J_fd[:, i] = (problem.residual(y + e) - problem.residual(y - e)) / (2 * H)
    # the cache must not serve stale values after other evaluations
    np.testing.assert_array_equal(problem.residual(y), r)
    np.testing.assert_array_equal(problem.jacobian(y), J)
    assert np.abs(J - J_fd).max() <= RTOL * np.abs(J).max(), np.abs(J - J_fd).max()


def test_problem_jacobian_planar_components(scara):
    """With components='xy' the residual and Jacobian hold two rows per pose."""
    meas = calib.simulate(scara, errors="seed", grid=(6, 6, 1))
    problem = calib.build_problem(scara, meas, components="xy")
    y = np.zeros(len(problem.identifiable))
    assert problem.residual(y).shape == (2 * len(meas),)
    J = problem.jacobian(y)
    J_fd = np.empty_like(J)
    for i in range(len(y)):
        e = np.zeros_like(y)
        e[i] = H
        J_fd[:, i] = (problem.residual(y + e) - problem.residual(y - e)) / (2 * H)
    assert np.abs(J - J_fd).max() <= RTOL * np.abs(J).max()


@pytest.mark.parametrize("kind", ["point", "markers", "pose"])
def test_jacobian_without_joint_columns_keeps_the_others(robots, kind):
    """``joints=False`` (fits of the instrument and tool frames: no regressor) gives the same
    markers, rotation and non-joint columns as the full Jacobian and zero joint columns, in
    exp6 and tangent coordinates; the problem's cached value never serves a request for joints."""
    robot = robots["ur5"]
    ev = calib.KinematicEvaluator(robot, tool_rotation=kind == "pose", n_markers=3 if kind == "markers" else 1)
    rng = np.random.default_rng(7)
    ev.set_parameters(1e-2 * rng.standard_normal(ev.layout.size), random_instrument(rng))
    lo, hi = robot.joint_limits(robot.chain_names)
    Q = robot.configurations(robot.chain_names, rng.uniform(lo, hi, size=(6, len(lo))))
    joint = np.array([ev.layout.is_joint(i) for i in range(ev.layout.size)])
    for tangent in (False, True):
        full = ev.measure(Q, tangent=tangent)
        part = ev.measure(Q, tangent=tangent, joints=False)
        for a, b in zip(full[:2], part[:2], strict=True):
            np.testing.assert_array_equal(a, b)
        for a, b in zip(full[2:], part[2:], strict=True):
            if a is None:
                assert b is None
                continue
            assert np.abs(a[..., joint]).max() > 0 and not b[..., joint].any()
            np.testing.assert_allclose(b[..., ~joint], a[..., ~joint], rtol=0, atol=1e-14)

    meas = calib.simulate(robot, 12, errors="random", seed=6)
    problem = calib.build_problem(robot, meas)
    x, rows = problem.x0 + 1e-3, problem.all_rows
    r0, J0 = problem.evaluate(x, rows, joints=False)
    r, J = problem.evaluate(x, rows)  # not the cached joint-free Jacobian
    lay = problem.layout
    joint = np.array([lay.is_joint(i) for i in range(lay.size)])
    np.testing.assert_array_equal(r0, r)
    assert np.abs(J[:, joint]).max() > 0
