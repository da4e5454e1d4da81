"""Camera data's residual block (calib.identification.corners) and its start (handeye): the Jacobian of the
reprojection rows through the kinematics, the projection and the intrinsics against central differences, the
robot-world hand-eye against the truth and OpenCV's, and identifications against the true robot (no images:
the true corners plus Gaussian noise)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import corner_campaign, predicted_frames

import calib
from calib.exceptions import DataError, IdentificationError
from calib.identification.checked import identify_checked
from calib.identification.handeye import robot_world_hand_eye

MOUNTS = ("eye-to-hand", "eye-in-hand")


@pytest.mark.parametrize("mount", MOUNTS)
def test_reprojection_jacobian_matches_central_differences(ur5, mount):
    meas, *_ = corner_campaign(ur5, mount, 6, 0.3, seed=1, n_test=0)
    problem = calib.build_problem(ur5, meas, refine_intrinsics="all")
    cam = problem.layout.camera_indices()
    assert len(cam) == 9 and set(cam) <= set(problem.identifiable)  # fx fy cx cy k1 k2 p1 p2 k3, all solved for
    rng = np.random.default_rng(2)
    y = 1e-3 * rng.standard_normal(len(problem.identifiable)) * problem.col_scale[problem.identifiable] ** -1 * 1e-2
    J = problem.jacobian(y)
    scale = np.abs(J).max(axis=0)
    h = 1e-3 / scale  # a step moving the corners by 1e-3 px at most
    Jn = np.stack([(problem.residual(y + h[k] * e) - problem.residual(y - h[k] * e)) / (2 * h[k])
                   for k, e in enumerate(np.eye(len(y)))], axis=1)
    assert np.abs((J - Jn) / scale).max() < 1e-6


def _opencv(A, B):
    """OpenCV's robot-world hand-eye (Shah) of B_i = Y A_i X: OpenCV's cTw = cTg gTb bTw."""
    cv2 = pytest.importorskip("cv2")
    Ai, Bi = np.linalg.inv(A), np.linalg.inv(B)

    def rt(H):
        return [np.ascontiguousarray(h[:3, :3]) for h in H], [np.ascontiguousarray(h[:3, 3:]) for h in H]

    R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(*rt(Bi), *rt(Ai))
    return pin.SE3(np.asarray(R_bw), np.asarray(t_bw).reshape(3)), \
        pin.SE3(np.asarray(R_gc), np.asarray(t_gc).reshape(3)).inverse()


def test_robot_world_hand_eye_is_exact_and_as_good_as_opencv_s():
    """Exact without noise (as OpenCV's); with 1 mm / 1 mrad of noise on B, within the noise of the truth and
    as close to it as OpenCV's (which solves the translations another way)."""
    rng = np.random.default_rng(3)
    Y, X = pin.SE3.Random(), pin.SE3.Random()
    A = np.array([pin.SE3.Random().homogeneous for _ in range(12)])
    B = np.array([(Y * pin.SE3(a) * X).homogeneous for a in A])
    y, x = robot_world_hand_eye(A, B)
    assert np.abs(y.homogeneous - Y.homogeneous).max() < 1e-12 and np.abs(x.homogeneous - X.homogeneous).max() < 1e-12
    yo, xo = _opencv(A, B)
    assert np.abs(yo.homogeneous - Y.homogeneous).max() < 1e-9 and np.abs(xo.homogeneous - X.homogeneous).max() < 1e-9
    noisy = np.array([(pin.SE3(b) * pin.exp6(1e-3 * rng.standard_normal(6))).homogeneous for b in B])
    errs = [max(np.linalg.norm(pin.log6(a.inverse() * b).vector) for a, b in ((Y, y_), (X, x_)))
            for y_, x_ in (robot_world_hand_eye(A, noisy), _opencv(A, noisy))]
    assert errs[0] < 3e-3 and errs[0] < 1.5 * errs[1]


def _held_out(mount, H, T_true, board_centre):
    if mount == "eye-to-hand":
        got, want = H[:, :3, :3] @ board_centre + H[:, :3, 3], T_true[:, :3, :3] @ board_centre + T_true[:, :3, 3]
    else:
        got, want = H[:, :3, 3], np.linalg.inv(T_true)[:, :3, 3]
    return float(np.sqrt(np.mean(np.sum((got - want) ** 2, axis=1))))


@pytest.mark.parametrize("mount", MOUNTS)
def test_identified_camera_and_robot_predict_the_truth(ur5, mount):
    """24 views, 0.3 px per coordinate: the reprojection RMS is the noise's; held-out frames within 3 times the
    predicted std of the true ones (the nominal robot with the hand-eye start misses them by millimetres); eye in
    hand the camera frame on the tool is the true one within 5 std."""
    sigma = 0.3
    meas, scene, q_test, T_test = corner_campaign(ur5, mount, 24, sigma, seed=4, n_test=6)
    result = identify_checked(ur5, meas, model="full")
    cam = result.camera
    assert result.measurement == "corners" and cam["mount"] == mount
    n_rows, n_par = 2 * cam["corners"], result.n_identifiable
    expected = sigma * np.sqrt(2 * (n_rows - n_par) / n_rows)  # RMS distance of a corner after the fit
    assert abs(cam["reprojection_rms"] / expected - 1) < 0.1
    centre = np.array([*(np.array(scene.board.extent) / 2), 0.0])
    err = _held_out(mount, predicted_frames(ur5, result, q_test), T_test, centre)
    nominal = calib.identify(ur5, meas, model="base-tool")
    assert 1e-5 < result.prediction_std_rms < 1e-3
    assert err < 3 * result.prediction_std_rms and err < 0.2 * _held_out(mount, predicted_frames(ur5, nominal, q_test),
                                                                           T_test, centre)
    if mount == "eye-in-hand":  # the tool block is the camera's frame on tool0, gauge-free
        lay = calib.ParameterLayout.for_robot(ur5, tool_rotation=True)
        f = cam["tool_T_camera"]
        d = np.array(f["xyz"]) - scene.x[lay.tool_slice()]
        assert np.all(np.abs(d) < 5 * np.array(f["std_xyz"]) + 1e-6)


def test_refined_intrinsics_recover_the_truth(ur5):
    meas, scene, q_test, T_test = corner_campaign(ur5, "eye-to-hand", 24, 0.2, seed=5, n_test=0)
    t = meas.corners.camera.intrinsics.copy()
    t[:2] *= 1.01
    t[2:4] += 2.0
    from calib.data.corners import CornerObservations

    c = meas.corners
    off = CornerObservations(c.pixels, c.board_points, c.camera.with_intrinsics(t), c.mount, c.images, c.board,
                             c.pnp_rms)
    wrong = calib.Measurements(q=meas.q, joint_names=meas.joint_names, pose=meas.pose, corners=off)
    result = calib.identify(ur5, wrong, model="full", refine_intrinsics=True)
    intr = result.camera["intrinsics"]
    K, std = np.array(intr["camera_matrix"]), intr["std"]
    true = scene.camera.matrix
    for name, got, want in (("fx", K[0, 0], true[0, 0]), ("cx", K[0, 2], true[0, 2]), ("cy", K[1, 2], true[1, 2])):
        assert abs(got - want) < 5 * std[name], (name, got, want, std[name])
    assert result.camera["reprojection_rms"] < 0.35


def test_a_board_that_moved_does_not_close(ur5):
    meas, *_ = corner_campaign(ur5, "eye-to-hand", 14, 0.2, seed=6, n_test=0)
    pose = meas.pose.copy()
    c = meas.corners
    moved = c.pixels.copy()
    moved[7:] += [6.0, -4.0]  # the board slid on the flange after image 7
    from calib.data.corners import CornerObservations

    bad = calib.Measurements(q=meas.q, joint_names=meas.joint_names, pose=pose, corners=CornerObservations(
        moved, c.board_points, c.camera, c.mount, c.images, c.board, c.pnp_rms))
    with pytest.raises(IdentificationError, match="does not close.*moved"):
        identify_checked(ur5, bad, model="full")


def test_camera_options_that_do_not_apply_are_refused(ur5):
    meas, *_ = corner_campaign(ur5, "eye-to-hand", 8, 0.2, seed=7, n_test=0)
    for options, needle in ((dict(fix_base=True), "hand-eye"), (dict(components="xy"), "components"),
                            (dict(tool_offset=[0, 0, 0.1]), "hand-eye")):
        with pytest.raises(DataError, match=needle):
            calib.build_problem(ur5, meas, **options)
    pose = calib.Measurements(q=meas.q, joint_names=meas.joint_names, pose=meas.pose)
    with pytest.raises(DataError, match="camera data"):
        calib.build_problem(ur5, pose, refine_intrinsics=True)


def test_a_misdetected_corner_flags_its_image_and_a_noisy_image_weighs_less(ur5):
    meas, *_ = corner_campaign(ur5, "eye-to-hand", 16, 0.2, seed=8, n_test=0)
    from calib.data.corners import CornerObservations

    c = meas.corners
    uv, rms = c.pixels.copy(), c.pnp_rms.copy()
    uv[5, 7] += [4.0, -3.0]  # one corner 5 px off (25 sigma)
    uv[9] += 0.8 * np.random.default_rng(1).standard_normal(uv[9].shape)  # a blurred image: 4 times the noise
    rms[9] *= 4.0  # as its own PnP says
    bad = calib.Measurements(q=meas.q, joint_names=meas.joint_names, pose=meas.pose, corners=CornerObservations(
        uv, c.board_points, c.camera, c.mount, c.images, c.board, rms))
    problem = calib.build_problem(ur5, bad, model="full")
    w = problem.whitening.image_weights
    assert abs(w[9] - 0.25) < 0.01 and np.all(np.delete(w, 9) == 1.0)
    result = problem.solve()
    assert result.outliers == [5] and result.camera["images"][5]["outlier"]
    dropped = problem.solve(drop_outliers=True)
    assert dropped.dropped == [5] and dropped.camera["reprojection_rms"] < result.camera["reprojection_rms"]
