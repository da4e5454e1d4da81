"""The calibrated URDF (Pinocchio and yourdfpy reload it identically) and the result.json schema."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy
from conftest import SCARA_TEXT, benchmark, held_out_joints, identified_positions

import calib
from calib.calibration import MEASURED_LINK
from calib.cli import main

ROUND_TRIP_TOL = 1e-12  # [m]


@pytest.fixture(scope="module")
def calibrations(robots, tmp_path_factory):
    """Per robot: (robot, result, output folder), noisy so that every parameter moves."""
    out = {}
    for name in ["scara", "ur5", "panda", "arm_continuous"]:
        robot = robots[name]
        if name == "scara":
            meas = calib.simulate(robot, errors="seed", grid=(6, 6, 1), noise=1e-5)
        else:
            meas = calib.simulate(robot, 60, errors="random", noise=2e-5, seed=31)
        result = calib.identify(robot, meas)
        folder = calib.save_calibration(tmp_path_factory.mktemp(name) / "out", robot, result)
        out[name] = (robot, result, folder)
    return out


NAMES = ["scara", "ur5", "panda", "arm_continuous"]


@pytest.mark.parametrize("name", NAMES)
def test_calibrated_urdf_reproduces_model_in_pinocchio(calibrations, name):
    robot, result, folder = calibrations[name]
    assert sorted(p.name for p in folder.iterdir()) == ["calib-manifest.json", "calibrated.urdf", "nominal.urdf",
                                                        "result.json"]
    assert (folder / "nominal.urdf").read_text() == robot.urdf_xml
    cal = calib.load_calibration(folder)
    assert cal.robot.tool == MEASURED_LINK
    assert cal.robot.chain_names == robot.chain_names
    qv = held_out_joints(robot, 30, 5)
    d = np.abs(cal.positions(robot.chain_names, qv) - identified_positions(robot, result, qv)).max()
    assert d <= ROUND_TRIP_TOL, d


@pytest.mark.parametrize("name", NAMES)
def test_calibrated_urdf_agrees_with_yourdfpy(calibrations, name):
    robot, result, folder = calibrations[name]
    urdf = yourdfpy.URDF.load(str(folder / "calibrated.urdf"), build_scene_graph=True, load_meshes=False)
    cal = calib.load_calibration(folder)
    model, data = cal.robot.model, cal.robot.model.createData()
    root = robot.model.frames[1].name  # the URDF root link, Pinocchio's first frame after 'universe'
    assert root == urdf.base_link
    qv = held_out_joints(robot, 10, 6)
    Q = cal.robot.configurations(robot.chain_names, qv)
    worst = 0.0
    for qi, q in zip(qv, Q, strict=True):
        cfg = {n: float(v) for n, v in zip(robot.chain_names, qi, strict=True)}
        urdf.update_cfg(cfg)
        T = urdf.get_transform(MEASURED_LINK, urdf.base_link)
        pin.forwardKinematics(model, data, q)
        M = pin.updateFramePlacement(model, data, cal.robot.tool_frame_id)
        worst = max(worst, np.abs(T[:3, 3] - M.translation).max())
    assert worst <= ROUND_TRIP_TOL, worst


def test_calibrated_urdf_changes_only_chain_origins(calibrations):
    """Nominal model vs calibrated URDF: same joints and links, plus the measured point."""
    robot, result, folder = calibrations["ur5"]
    text = (folder / "calibrated.urdf").read_text()
    cal = calib.load_calibration(folder)
    assert cal.robot.model.njoints == robot.model.njoints
    assert set(robot.links) | {MEASURED_LINK} == set(cal.robot.links)
    # values are written at full precision (repr), not rounded
    assert "<!DOCTYPE" not in text and "measured_point_joint" in text
    t = result.tool_offset()
    frame = cal.robot.model.frames[cal.robot.tool_frame_id]
    tool = robot.model.frames[robot.tool_frame_id]
    np.testing.assert_allclose((tool.placement.inverse() * frame.placement).translation, t, atol=1e-15)


def test_calibrated_urdf_refused_twice(calibrations):
    """Calibrating a calibrated URDF with the default tool would nest measured points: refused."""
    _, result, folder = calibrations["ur5"]
    cal = calib.load_calibration(folder)
    again = calib.load_robot(folder / "calibrated.urdf", tool="tool0")
    with pytest.raises(calib.URDFError, match=MEASURED_LINK):
        calib.calibrated_urdf(again, result)
    assert cal.robot.tool == MEASURED_LINK


@pytest.mark.parametrize("name", ["scara", "ur5"])
def test_result_json_schema(calibrations, name):
    robot, result, folder = calibrations[name]
    d = json.loads((folder / "result.json").read_text())
    for key in ("instrument_T_base", "parameters", "rms_before", "rms_after", "max_before", "max_after",
                "n_poses", "condition_number", "solver_status"):
        assert key in d, key
    T = np.array(d["instrument_T_base"], dtype=float)
    assert T.shape == (4, 4)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1], atol=0)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    layout = calib.ParameterLayout.for_robot(robot)
    assert [p["name"] for p in d["parameters"]] == list(layout.names)
    for p, unit in zip(d["parameters"], layout.units, strict=True):
        assert {"name", "value", "unit", "std", "identifiable"} <= set(p)
        assert p["unit"] == unit and p["unit"] in {"m", "rad"}
        assert isinstance(p["value"], float) and np.isfinite(p["value"])
        assert isinstance(p["identifiable"], bool)
        assert (p["std"] is None) == (not p["identifiable"])
        if p["std"] is not None:
            assert p["std"] > 0
    assert d["n_poses"] == result.n_poses and isinstance(d["n_poses"], int)
    assert 0 <= d["rms_after"] <= d["max_after"]
    assert 0 < d["rms_before"] <= d["max_before"]
    assert d["rms_after"] < d["rms_before"]
    assert d["condition_number"] >= 1 and np.isfinite(d["condition_number"])
    assert isinstance(d["solver_status"], int)
    # the numbers are the result's
    assert d["rms_after"] == result.rms_after and d["rms_before"] == result.rms_before


def test_result_load_round_trip(calibrations):
    robot, result, folder = calibrations["panda"]
    loaded = calib.CalibrationResult.load(folder / "result.json")
    assert loaded.to_dict() == result.to_dict()
    np.testing.assert_array_equal(loaded.values, result.values)
    np.testing.assert_array_equal(loaded.instrument_T_base, result.instrument_T_base)
    assert loaded.parameters == result.parameters
    assert loaded.weak_directions == result.weak_directions


def test_result_load_rejects_other_json(tmp_path):
    path = tmp_path / "result.json"
    path.write_text(json.dumps({"schema": "something/else"}))
    with pytest.raises(calib.InputFileError):
        calib.CalibrationResult.load(path)
    with pytest.raises(calib.InputFileError, match="no such file"):
        calib.CalibrationResult.load(tmp_path / "missing.json")


def test_save_calibration_refuses_existing_folder(calibrations):
    robot, result, folder = calibrations["scara"]
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    with pytest.raises(calib.OutputExistsError):
        calib.save_calibration(folder, robot, result)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    calib.save_calibration(folder, robot, result, force=True)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # deterministic output
    assert [p.name for p in folder.parent.iterdir()] == [folder.name]  # no temporary left behind


def test_outputs_get_ordinary_permissions(tmp_path):
    """Temporary files and folders are private (0600/0700); the renamed outputs must not be."""
    import os

    from calib._util.output import write_file, write_folder

    old = os.umask(0o022)
    try:
        folder = write_folder(tmp_path / "out", lambda d: (d / "a.txt").write_text("x"), kind="report")
        file = write_file(tmp_path / "f.npz", lambda p: p.write_bytes(b"x"), kind="campaign")
    finally:
        os.umask(old)
    assert folder.stat().st_mode & 0o777 == 0o755
    assert file.stat().st_mode & 0o777 == 0o644


def test_api_calibration_from_urdf_text_is_self_contained(tmp_path, capsys, truth):
    """load_robot(text) treated the text as a path; a calibration from a URDF string could not be
    reported (the nominal URDF was not saved)."""
    robot = calib.load_robot(SCARA_TEXT)
    assert robot.urdf_path is None and calib.robot_from_xml is calib.robot.robot_from_xml
    meas = truth[0]
    result = calib.identify(robot, meas, model="full")
    calib.save_calibration(tmp_path / "cal", robot, result)
    data = tmp_path / "m.npz"
    calib.save_measurements(data, meas)
    assert main(["report", "--calibration", str(tmp_path / "cal"), "--data", str(data), "--out",
                 str(tmp_path / "rep")]) == 0
    assert (tmp_path / "cal" / "nominal.urdf").read_text() == SCARA_TEXT


# -- the instrument frame beside calibrated.urdf --------------------------------------------------------------------
def _real_split(name, tmp_path):
    """(robot, training, held-out) of a shipped real data set where the default keeps joint-space terms:
    1 200 rows of the UR10 laser-tracker series (seeded 70/30), or FIGAROH's TIAGo session of 2021-11-30
    15:44 fitted and its three other sessions held out (marker 1, the base-fixed mocap frame)."""
    if name == "tracker":
        robot, meas = benchmark("laser_tracker").load("position")
        rng = np.random.default_rng(0)
        meas = meas.subset(np.sort(rng.choice(len(meas), 1200, replace=False)))
        perm = rng.permutation(len(meas))
        return robot, meas.subset(np.sort(perm[:840])), meas.subset(np.sort(perm[840:]))
    robot, sessions = benchmark("scenarios").tiago_sessions(tmp_path)
    train, *others = sessions.values()
    test = calib.Measurements(q=np.vstack([m.q for m in others]), joint_names=train.joint_names,
                              position=np.vstack([m.points for m in others]))
    return robot, train, test


@pytest.mark.parametrize("name", ["tracker", "tiago"])
def test_instrument_frame_beside_the_urdf_predicts_as_a_geometric_calibration(name, tmp_path):
    """With joint-space terms kept, calibrated.urdf holds a refitted geometry with its own instrument
    frame: result.json's instrument_T_base is that one, so that calibrated.urdf + instrument_T_base
    (what a ROS user publishes) predicts held-out poses within 5 % of the --terms none calibration's,
    where calibrated.urdf with the model's own frame (instrument_T_base_with_terms, which earlier
    versions called instrument_T_base) misses by more (10 % on these 1 200 tracker rows, 70 % on
    TIAGo). Checked through the files, read by Pinocchio alone."""
    robot, train, test = _real_split(name, tmp_path)
    result = calib.identify(robot, train, model="auto")
    geometric = calib.identify(robot, train, model="auto", terms="none")
    assert result.joint_terms and result.instrument_T_base_with_terms is not None  # the case in question
    folder = calib.save_calibration(tmp_path / "cal", robot, result)
    d = json.loads((folder / "result.json").read_text())
    model = pin.buildModelFromUrdf(str(folder / "calibrated.urdf"))
    data, fid = model.createData(), model.getFrameId(MEASURED_LINK)

    def urdf_with(T):  # the measured point of calibrated.urdf seen from the instrument T (4 x 4)
        M = pin.SE3(np.asarray(T)[:3, :3], np.asarray(T)[:3, 3])
        names = [model.names[j] for j in range(1, model.njoints)]
        out = []
        for qi in test.q:
            q = pin.neutral(model)
            for k, n in enumerate(test.joint_names):
                q[model.joints[names.index(n) + 1].idx_q] = qi[k]
            pin.framesForwardKinematics(model, data, q)
            out.append(M.act(data.oMf[fid].translation))
        return np.array(out)

    def rms(p):
        return float(np.sqrt(np.mean(np.sum((p - test.points) ** 2, axis=1))))

    urdf = urdf_with(d["instrument_T_base"])
    np.testing.assert_allclose(urdf, calib.load_calibration(folder).positions(test.joint_names, test.q, terms=False),
                               rtol=0, atol=1e-9)
    reference = rms(calib.Calibration.of(robot, geometric).positions(test.joint_names, test.q))
    assert rms(urdf) <= 1.05 * reference, (rms(urdf), reference)
    # not vacuous: the model's own frame is another one, and beside the URDF it misses by more
    assert np.linalg.norm(np.subtract(d["instrument_T_base_with_terms"], d["instrument_T_base"])[:3, 3]) > 1e-4
    assert rms(urdf_with(d["instrument_T_base_with_terms"])) > 1.05 * rms(urdf)


def test_result_json_of_calib_0_2_names_its_frames_as_today(tmp_path):
    """A result.json written before the frames were renamed (instrument_T_base the model's own,
    urdf_instrument_T_base the URDF's, every session's frame the model's) loads with today's names:
    the same transforms, each session's URDF frame from its instrument twists."""
    ur10 = calib.load_robot(robot="ur10")
    meas = calib.simulate(ur10, 80, noise=2e-5, seed=4, compliance={"shoulder_lift_joint": 2e-5, "elbow_joint": 2e-5},
                          payload_range=(0.0, 5.0), payload=1.0)
    meas = dataclasses.replace(meas, session=np.arange(len(meas)) % 2)
    result = calib.identify(ur10, meas, model="full", terms="compliance")
    assert result.joint_terms and len(result.sessions) == 2
    new = result.to_dict()
    old = json.loads(json.dumps(new))
    old["instrument_T_base"] = new["instrument_T_base_with_terms"]
    old["urdf_instrument_T_base"] = new["instrument_T_base"]
    del old["instrument_T_base_with_terms"]
    for s in old["sessions"]:
        s["instrument_T_base"] = s.pop("instrument_T_base_with_terms")
    again = calib.CalibrationResult.from_dict(old)
    for session in (None, *[s["name"] for s in new["sessions"]]):
        for terms in (False, True):
            np.testing.assert_allclose(again.instrument_T_base_se3(session, terms=terms).homogeneous,
                                       result.instrument_T_base_se3(session, terms=terms).homogeneous,
                                       rtol=0, atol=1e-12)
    # the two frames differ (the test would not see a swap otherwise)
    assert np.abs(result.instrument_T_base - np.asarray(result.instrument_T_base_with_terms)).max() > 1e-6


def test_a_calibration_refuses_a_nominal_or_calibrated_urdf_edited_since(tmp_path, capsys):
    """Round 3, item 6: with nominal.urdf missing, a terms calibration rebuilt its predictions from
    result.json's urdf_path, so lengthening a link there by 10 mm moved them by 10 mm and the
    commands by 100 mrad; a hand-edited calibrated.urdf was exported and compensated with; and
    Calibration.of(ur5, ur10_result) predicted. result.json now records the nominal chain
    (nominal_origins): each is refused naming the joint; meshes added to calibrated.urdf pass."""
    from conftest import refused

    ur10 = calib.load_robot(robot="ur10", tool="tool0")
    urdf = tmp_path / "ur10.urdf"
    urdf.write_text(ur10.urdf_xml)
    ur10 = calib.load_robot(urdf, tool="tool0")
    meas = calib.simulate(ur10, 80, noise=2e-5, seed=3, compliance={"elbow_joint": 8e-6}, payload_range=(0.0, 5.0))
    res = calib.identify(ur10, meas, model="full", terms="compliance")
    assert list(res.nominal_origins["joints"]) == ur10.chain_names
    with pytest.raises(calib.DataError, match="robot 'ur5' given is not the URDF this calibration was made on"):
        calib.Calibration.of(calib.load_robot(robot="ur5"), res)
    cal = tmp_path / "cal"
    calib.save_calibration(cal, ur10, res)
    (cal / "nominal.urdf").unlink()  # predictions now rebuilt from urdf_path, which the user edits
    text = urdf.read_text()
    i = text.index('<joint name="elbow_joint"')
    j = text.index("</joint>", i)
    urdf.write_text(text[:i] + text[i:j].replace('xyz="0.0 -0.1719 0.612"', 'xyz="0.0 -0.1719 0.622"') + text[j:])
    assert urdf.read_text() != text
    loaded = calib.load_calibration(cal)
    with pytest.raises(calib.DataError, match=r"joint 'elbow_joint''s origin differs by 10 mm"):
        loaded.positions(meas.joint_names, meas.q[:3], payload=1.0)
    np.savez(tmp_path / "t.npz", position=meas.position[:3], q=meas.q[:3], joint_names=np.array(meas.joint_names))
    refused(capsys, ["compensate", "--calibration", str(cal), "--targets", str(tmp_path / "t.npz"), "--out",
                     str(tmp_path / "c.npz")], "is not the URDF this calibration was made on")
    urdf.write_text(text)
    for ok in (True, False):  # a gripper link added; an origin moved
        folder = tmp_path / f"copy_{ok}"
        folder.mkdir()
        for f in cal.iterdir():
            (folder / f.name).write_bytes(f.read_bytes())
        body = (folder / "calibrated.urdf").read_text()
        if ok:
            body = body.replace("</robot>", '<link name="my_gripper"><visual><geometry><box size="0.1 0.1 0.1"/>'
                                '</geometry></visual></link><joint name="gripper" type="fixed"><parent link="tool0"/>'
                                '<child link="my_gripper"/></joint></robot>')
        else:  # wrist_2's origin x moved by 5 mm
            k = body.index('xyz="', body.index('<joint name="wrist_2_joint"')) + len('xyz="')
            x = body[k:].split()[0]
            body = body[:k] + repr(float(x) + 0.005) + body[k + len(x):]
        (folder / "calibrated.urdf").write_text(body)
        if ok:  # predicts as the folder calib wrote (its frames are numbered otherwise: they were read out of range)
            got = calib.load_calibration(folder).positions(meas.joint_names, meas.q[:3], payload=1.0)
            np.testing.assert_allclose(got, loaded.positions(meas.joint_names, meas.q[:3], payload=1.0), rtol=0,
                                       atol=1e-12)
        else:
            with pytest.raises(calib.InputFileError, match=r"joint 'wrist_2_joint''s origin differs by 5 mm .* edited "
                                                           "by hand"):
                calib.load_calibration(folder)
