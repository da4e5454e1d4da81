"""Each residual block's Jacobian against central finite differences of its own residual, on every
parameter block of the full vector (issue 17): markers with masked rows and planar axes, pose
rotations, fixed points, known distances, several sessions with a tool each."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import calib
from calib.identification.residuals import MarkerRows, RotationRows
from calib.model.sampling import sample_joints
from calib.simulation.campaigns import random_instrument, simulate_fixed_points

H = 1e-6


def _markers(robot, n, rng, K=3):
    ev = calib.KinematicEvaluator(robot, n_markers=K)
    ev.set_parameters(1e-2 * rng.standard_normal(ev.layout.size), random_instrument(rng))
    qv = sample_joints(robot, n, rng)
    p = ev.measure(robot.configurations(robot.chain_names, qv), jacobian=False)[0]
    p[1, 2] = np.nan  # a marker not seen
    return calib.Measurements(q=qv, joint_names=robot.chain_names, position=p)


def _poses(robot, n, rng):
    ev = calib.KinematicEvaluator(robot, tool_rotation=True)
    ev.set_parameters(1e-2 * rng.standard_normal(ev.layout.size), random_instrument(rng))
    qv = sample_joints(robot, n, rng)
    p, R, _, _ = ev.measure(robot.configurations(robot.chain_names, qv), jacobian=False)
    H4 = np.tile(np.eye(4), (n, 1, 1))
    H4[:, :3, :3], H4[:, :3, 3] = R, p[:, 0]
    return calib.Measurements(q=qv, joint_names=robot.chain_names, pose=H4)


def _sessions(robot, n, rng):
    meas = calib.simulate(robot, n, seed=int(rng.integers(100)))
    label = np.array(["a", "b", "c"] * n)[:n]
    return calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position, session=label)


def _fixed_points(robot, rng):
    meas, pts = simulate_fixed_points(robot, 1e-3 * rng.standard_normal(6 * (len(robot.chain) + 1) + 3), 3, 4, rng)
    return calib.Measurements(q=meas.q, joint_names=meas.joint_names, point_id=meas.point_id,
                              distances=np.array([[0, 2, np.linalg.norm(pts[0] - pts[2])]]))


CASES = {
    "markers, xz axes": (lambda r, g: _markers(r, 8, g), {"components": "xz"}),
    "poses": (lambda r, g: _poses(r, 8, g), {}),
    "sessions, a tool each": (lambda r, g: _sessions(r, 24, g), {"tool_per_session": True}),
    "fixed points and a distance": (lambda r, g: _fixed_points(r, g), {}),
}


#: per case and residual block, the parameter blocks (kind@session) its rows depend on
TOUCHED = {
    "markers, xz axes": {"MarkerRows": {"instrument", "joints", "tool"}},
    "poses": {"MarkerRows": {"instrument", "joints", "tool"}, "RotationRows": {"instrument", "joints", "tool"}},
    "sessions, a tool each": {"MarkerRows": {"instrument", "joints", "tool", "instrument@1", "tool@1",
                                             "instrument@2", "tool@2"}},
    # the instrument block is the identity, held (not identified), but the rows still move with it
    "fixed points and a distance": {"FixedPointRows": {"instrument", "joints", "tool", "points"}},
}


@pytest.mark.parametrize("case", list(CASES))
def test_every_residual_block_matches_finite_differences(case, ur5):
    rng = np.random.default_rng(list(CASES).index(case))
    make, options = CASES[case]
    problem = calib.build_problem(ur5, make(ur5, rng), **options)
    rows = problem.all_rows
    x = problem.x0 + 1e-3 * rng.standard_normal(problem.layout.size)
    kinds = {type(b) for b in problem.pose_blocks}
    assert kinds == {MarkerRows, RotationRows} if case == "poses" else len(kinds) == 1
    for b in problem.pose_blocks:
        valid = b.valid[rows]
        J = b.jacobian(x, *problem.kinematics.measure(x, rows), rows)[valid]

        def res(z, b=b, valid=valid):
            p, R, _, _ = problem.kinematics.measure(z, rows, jacobian=False)
            return b.residual(z, p, R, rows)[valid]

        fd = np.empty_like(J)
        for i in range(problem.layout.size):
            e = np.zeros(problem.layout.size)
            e[i] = H
            fd[:, i] = (res(x + e) - res(x - e)) / (2 * H)
        np.testing.assert_allclose(J, fd, rtol=0, atol=1e-7 * max(np.abs(fd).max(), 1.0), err_msg=type(b).__name__)
        # not vacuous: the parameter blocks the rows move are those the block touches
        touched = {f"{pb.kind}{'@' + str(pb.session) if pb.session else ''}" for pb in problem.layout.blocks
                   if np.abs(J[:, pb.indices]).max() > 1e-6}
        assert touched == TOUCHED[case][type(b).__name__], touched
    if len(problem.distances):
        d = problem.distances
        _, J = d.rows(x, problem.layout.size)
        fd = np.stack([(d.residual(x + H * e) - d.residual(x - H * e)) / (2 * H) for e in np.eye(len(x))], axis=1)
        np.testing.assert_allclose(J, fd, rtol=0, atol=1e-7)
        assert np.flatnonzero(np.abs(J).max(axis=0)).tolist() == sorted(
            [c + a for c in (d.pairs[0][0], d.pairs[0][1]) for a in range(3)])


def test_the_stacked_problem_is_its_blocks_whitened(ur5):
    """The assembled residual and Jacobian are the blocks' rows, pose by pose, times the whitening
    weights, then the known distances: checked on pose data with per-measurement std columns."""
    rng = np.random.default_rng(7)
    meas = _poses(ur5, 6, rng)
    std = np.full((6, 3), 2e-5)
    std[2] = 6e-5
    meas = calib.Measurements(q=meas.q, joint_names=meas.joint_names, pose=meas.pose,
                              extras={"position_std": std, "orientation_std": np.full((6, 3), 1e-4)})
    problem = calib.build_problem(ur5, meas)
    x = problem.x0 + 1e-3 * rng.standard_normal(problem.layout.size)
    rows = problem.all_rows
    r, J = problem.evaluate(x, rows)
    pas = problem.kinematics.measure(x, rows)
    pos, rot = problem.pose_blocks
    w_pos, w_rot = 2e-5 / std, np.full((6, 3), 2e-5 / 1e-4)
    expected_r = np.concatenate([pos.residual(x, *pas[:2], rows) * w_pos, rot.residual(x, *pas[:2], rows) * w_rot],
                                axis=1).reshape(-1)
    np.testing.assert_allclose(r, expected_r, rtol=1e-15, atol=0)
    pas = problem.kinematics.measure(x, rows)
    Jb = [pos.jacobian(x, *pas, rows) * w_pos[:, :, None]]
    Jb.append(rot.jacobian(x, *problem.kinematics.measure(x, rows), rows) * w_rot[:, :, None])
    np.testing.assert_allclose(J, np.concatenate(Jb, axis=1).reshape(len(r), -1), rtol=1e-14, atol=1e-18)
    assert pin.SE3(problem.base0).isApprox(problem.kinematics.session_base0[0])
