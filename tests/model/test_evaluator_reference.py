"""The batched evaluator against a straightforward per-pose reference (issue 11).

``KinematicEvaluator.measure`` evaluates on an instrument-frame twin of the model, derives markers
2..K from the first one's regressor and applies the Jexp6 chain rule as block products. The reference
below does none of that: per pose and per marker it asks Pinocchio for the regressor of that
marker's frame on the base-frame model, and multiplies 3 x 6 blocks one joint at a time. Both are
analytic, so they must agree to rounding: TOL relative to the largest entry of each output.
The batched SO(3) log / Jlog are compared with ``pin.log3`` / ``pin.Jlog3`` the same way.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import calib
from calib.model.so3 import rotation_error_jacobians, rotation_errors
from calib.simulation.campaigns import random_instrument

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: relative agreement with the reference (observed: below 2e-15)
TOL = 1e-14


def reference_measure(ev: calib.KinematicEvaluator, x: np.ndarray, Q: np.ndarray, tangent: bool):
    """``measure(Q, tangent)`` computed pose by pose, marker by marker, joint by joint."""
    lay, model = ev.layout, ev.model
    data = model.createData()
    N, K, P = len(Q), len(ev.marker_ids), lay.size
    T = ev.instrument_T_base
    RI, tI = T.rotation, T.translation
    eye6 = np.eye(6)
    Jexp_b = eye6 if tangent else pin.Jexp6(x[lay.base_slice()])
    p, R = np.zeros((N, K, 3)), np.zeros((N, 3, 3))
    Jp, Jr = np.zeros((N, K, 3, P)), np.zeros((N, 3, P))
    for i, q in enumerate(Q):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        R_link = data.oMf[ev.robot.tool_frame_id].rotation
        for k, fid in enumerate(ev.marker_ids):
            W = pin.computeFrameKinematicRegressor(model, data, fid, LWA)
            p_base = data.oMf[fid].translation
            p[i, k] = RI @ p_base + tI
            for j, joint in enumerate(ev.robot.chain):
                c = 6 * (joint.joint_id - 1)
                Jexp = eye6 if tangent else pin.Jexp6(x[lay.joint_slice(j)])
                Jp[i, k, :, lay.joint_slice(j)] = RI @ W[:3, c : c + 6] @ Jexp
                if k == 0:
                    Jr[i, :, lay.joint_slice(j)] = RI @ W[3:, c : c + 6] @ Jexp
            Jp[i, k, :, lay.base_slice()] = RI @ np.hstack([np.eye(3), -pin.skew(p_base)]) @ Jexp_b
            Jp[i, k, :, lay.marker_slice(k)] = RI @ R_link
        R[i] = RI @ data.oMf[ev.frame_id].rotation
        Jr[i, :, lay.base_slice()] = RI @ Jexp_b[3:]
        if lay.tool_rotation:
            Jr[i, :, lay.tool_rotation_slice()] = R[i] @ pin.Jexp3(x[lay.tool_rotation_slice()])
    return p, R, Jp, Jr


def _evaluator(robot, seed, tool_rotation=False, n_markers=1, n_poses=40):
    rng = np.random.default_rng(seed)
    ev = calib.KinematicEvaluator(robot, tool_rotation, n_markers)
    x = 1e-2 * rng.standard_normal(ev.layout.size)
    for k in range(n_markers):  # markers a few cm apart on the tool
        x[ev.layout.marker_slice(k)] = 0.05 * rng.standard_normal(3)
    if tool_rotation:
        x[ev.layout.tool_rotation_slice()] = rng.standard_normal(3)
    T = random_instrument(rng)
    ev.set_parameters(x, T)
    lo, hi = robot.joint_limits(robot.chain_names)
    Q = robot.configurations(robot.chain_names, rng.uniform(lo, hi, size=(n_poses, len(lo))))
    return ev, x, Q


def _close(a, b):
    scale = np.abs(b).max()
    assert a.shape == b.shape
    assert scale > 0
    assert np.abs(a - b).max() <= TOL * scale, np.abs(a - b).max() / scale


CASES = [
    ("ur5", False, 3),  # three markers, position data
    ("ur5", True, 1),  # pose data
    ("ur5", True, 2),  # pose data and a second marker
    ("panda", False, 1),
    ("scara", False, 2),
    ("arm_continuous", True, 1),
]


@pytest.mark.parametrize(("name", "tool_rotation", "n_markers"), CASES)
@pytest.mark.parametrize("tangent", [False, True])
def test_measure_matches_per_pose_reference(robots, name, tool_rotation, n_markers, tangent):
    ev, x, Q = _evaluator(robots[name], 7, tool_rotation, n_markers)
    p, R, Jp, Jr = ev.measure(Q, tangent=tangent)
    p_ref, R_ref, Jp_ref, Jr_ref = reference_measure(ev, x, Q, tangent)
    _close(p, p_ref)
    _close(Jp, Jp_ref)
    if tool_rotation:
        _close(R, R_ref)
        _close(Jr, Jr_ref)
    else:
        assert R is None and Jr is None
    # forward kinematics only: the same points and rotations
    p2, R2, Jp2, Jr2 = ev.measure(Q, tangent=tangent, jacobian=False)
    _close(p2, p_ref)
    assert Jp2 is None and Jr2 is None
    if tool_rotation:
        _close(R2, R_ref)
    # the first marker through the single-point API
    p1, J1 = ev.positions_and_jacobian(Q, tangent=tangent)
    _close(p1, p_ref[:, 0])
    _close(J1, Jp_ref[:, 0])
    _close(ev.positions(Q), p_ref[:, 0])


@pytest.fixture(scope="module")
def tree_robots() -> dict[str, calib.Robot]:
    """Robots whose measured link is one branch of a tree: the twin locks the other joints."""
    return {"tiago": calib.load_robot(robot="tiago", tool="arm_7_link"),
            "talos": calib.load_robot(robot="talos_reduced", tool="arm_left_7_link")}


@pytest.mark.parametrize("name", ["tiago", "talos"])
@pytest.mark.parametrize("tangent", [False, True])
def test_measure_on_a_branch_of_a_tree_matches_the_full_model(tree_robots, name, tangent):
    """TIAGo's arm on its mobile base (49 joints in the model, 8 moving the tool) and TALOS's left
    arm: the reduced twin gives what the reference computes on the whole model, with the other
    joints at random values (they must not matter)."""
    robot = tree_robots[name]
    ev, x, Q = _evaluator(robot, 8, True, 2, n_poses=15)
    assert ev._model_I.njoints < robot.model.njoints
    chain_q = np.zeros(robot.model.nq, bool)
    for j in robot.chain:
        chain_q[robot.model.idx_qs[j.joint_id] : robot.model.idx_qs[j.joint_id] + robot.model.nqs[j.joint_id]] = True
    rng = np.random.default_rng(9)
    other = np.flatnonzero(~chain_q & np.isfinite(robot.model.lowerPositionLimit)
                           & np.isfinite(robot.model.upperPositionLimit))
    lo, hi = robot.model.lowerPositionLimit[other], robot.model.upperPositionLimit[other]
    Q[:, other] = rng.uniform(np.maximum(lo, -1.0), np.minimum(hi, 1.0), (len(Q), len(other)))
    p, R, Jp, Jr = ev.measure(Q, tangent=tangent)
    p_ref, R_ref, Jp_ref, Jr_ref = reference_measure(ev, x, Q, tangent)
    for a, b in ((p, p_ref), (R, R_ref), (Jp, Jp_ref), (Jr, Jr_ref)):
        _close(a, b)


def test_a_urdf_link_named_like_the_measured_frame(robots):
    """The evaluator adds its own frame ``calib_measured_point``: a URDF link of that name (a BODY
    frame) must not be taken for it in the instrument-frame twin."""
    from conftest import arm_urdf

    from calib.model.evaluator import MEASURED_FRAME

    urdf = arm_urdf(False).replace("</robot>", f"""  <link name="{MEASURED_FRAME}"/>
  <joint name="marker_mount" type="fixed"><parent link="base"/><child link="{MEASURED_FRAME}"/>
    <origin xyz="0.5 0 0"/></joint>
</robot>""")
    robot = calib.load_robot(urdf, tool="tip")
    ev, x, Q = _evaluator(robot, 10, True, 2, n_poses=6)
    p, R, Jp, Jr = ev.measure(Q)
    p_ref, R_ref, Jp_ref, Jr_ref = reference_measure(ev, x, Q, False)
    for a, b in ((p, p_ref), (R, R_ref), (Jp, Jp_ref), (Jr, Jr_ref)):
        _close(a, b)


def test_evaluation_follows_set_parameters(ur5):
    """A second set_parameters moves the outputs (no stale instrument-frame copy)."""
    ev, x, Q = _evaluator(ur5, 3, n_markers=2)
    first = ev.measure(Q)[2]
    rng = np.random.default_rng(4)
    y = x + 1e-2 * rng.standard_normal(x.size)
    ev.set_parameters(y, random_instrument(rng))
    p, _, Jp, _ = ev.measure(Q)
    p_ref, _, Jp_ref, _ = reference_measure(ev, y, Q, tangent=False)
    _close(p, p_ref)
    _close(Jp, Jp_ref)
    assert np.abs(Jp - first).max() > 1e-3


def _rotations(seed: int) -> np.ndarray:
    """Rotations of every regime: identity, tiny, small, generic, close to and at pi."""
    rng = np.random.default_rng(seed)
    axes = rng.standard_normal((60, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate(
        [[0.0, 1e-12, 1e-9, 3e-6, 7e-6, 1e-4, 2e-4], np.exp(rng.uniform(np.log(1e-3), np.log(3.1), 45)),
         [np.pi - 1e-3, np.pi - 1e-5, np.pi - 1e-7, np.pi - 1e-9, np.pi, np.pi, 2.0, 1.0]]
    )
    return np.array([pin.exp3(a * u) for a, u in zip(angles, axes, strict=True)])


def test_batched_log3_matches_pinocchio():
    rng = np.random.default_rng(8)
    E = _rotations(8)
    R_meas = np.array([pin.exp3(rng.standard_normal(3)) for _ in E])
    R_pred = E @ R_meas  # so that R_pred R_meas^T = E up to rounding
    w = rotation_errors(R_pred, R_meas)
    J = rotation_error_jacobians(R_pred, R_meas)
    for i, (a, b) in enumerate(zip(R_pred, R_meas, strict=True)):
        Ei = a @ b.T
        w_ref, J_ref = pin.log3(Ei), pin.Jlog3(Ei) @ Ei.T
        assert np.abs(w[i] - w_ref).max() <= TOL * np.abs(w_ref).max(), (i, np.abs(w[i] - w_ref).max())
        assert np.abs(J[i] - J_ref).max() <= TOL * np.abs(J_ref).max(), (i, np.abs(J[i] - J_ref).max())
